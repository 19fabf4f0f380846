// The current exhibit: its background text and links (§5.2), shown when the robot heads for or explains it.
import { clear, el, safeLink } from "./dom.js";

export class ExhibitView {
  constructor(root) { this.root = root; this.key = null; }
  update(current) {
    const key = current ? current.exhibit : "";
    if (key === this.key) return;
    this.key = key;
    clear(this.root);
    if (!current) { this.root.append(el("p", { class: "muted", text: "The robot is not at an exhibit right now." })); return; }
    this.root.append(el("h3", { text: current.name }), el("p", { text: current.text || "" }));
    if (current.long_text) this.root.append(el("p", { class: "long", text: current.long_text }));
    if (current.links && current.links.length) {
      const ul = el("ul", { class: "links" });
      for (const l of current.links) ul.append(el("li", {}, safeLink(l)));
      this.root.append(ul);
    }
  }
}
