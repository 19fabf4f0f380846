// The control part of the page (tour_select.cgi): the exhibit list with checkboxes, the name box, "select".
import { api } from "./client.js";
import { $, clear, el } from "./dom.js";

export class SelectView {
  constructor(root, exhibits, map) {
    this.root = root; this.exhibits = exhibits; this.map = map;
    this.list = el("ul", { class: "exhibits", id: "exhibit-list" });
    this.name = el("input", { id: "name", type: "text", maxlength: "40", placeholder: "your name", autocomplete: "nickname" });
    this.button = el("button", { id: "select", type: "button", text: "Select", onclick: () => this.submit() });
    this.msg = el("div", { id: "select-msg", class: "msg", role: "status" });
    root.append(el("label", { class: "namebox" }, "Name ", this.name), this.list,
      el("div", { class: "row" }, this.button, this.msg));
    this.render();
  }

  toggle(exhibit, viewpoint) {
    const sel = this.map.selected;
    if (sel.has(exhibit) && sel.get(exhibit) === viewpoint) sel.delete(exhibit);
    else sel.set(exhibit, viewpoint);
    this.render();
  }

  render() {
    clear(this.list);
    for (const e of this.exhibits) {
      const sel = this.map.selected.has(e.id);
      const vp = sel ? this.map.selected.get(e.id) : null;
      const box = el("input", { type: "checkbox", id: `ex-${e.id}`, checked: sel,
        onchange: () => { if (box.checked) this.map.selected.set(e.id, null); else this.map.selected.delete(e.id); this.render(); } });
      const label = el("label", { for: `ex-${e.id}` }, `${e.id === "crew" ? "" : e.id + ". "}${e.name}`);
      const extra = e.viewpoints.length ? el("span", { class: "vp", text: vp !== null && vp !== undefined ? ` (view ${vp + 1} of ${e.viewpoints.length})` : ` (${e.viewpoints.length} views: click around it on the map)` }) : null;
      this.list.append(el("li", { class: sel ? "sel" : "" }, box, label, extra));
    }
  }

  async submit() {
    const items = [...this.map.selected.entries()].map(([exhibit, viewpoint]) => ({ exhibit, viewpoint }));
    if (!items.length) { this.msg.textContent = "Pick exhibits on the map or in the list first."; return; }
    this.button.disabled = true;
    try {
      const r = await api.post("/api/requests", { user: this.name.value.slice(0, 40), items });
      this.msg.textContent = `Queued ${r.items.length} item${r.items.length > 1 ? "s" : ""}.`;
      this.map.selected.clear();
      this.render();
    } catch (e) {
      this.msg.textContent = e.status === 429 ? "Too many requests: please wait a little." : `Not queued: ${e.message}`;
    } finally {
      this.button.disabled = false;
    }
  }
}
