// Both camera images (on-board and scene camera) at the rate each visitor chooses (frame.cgi; default 15 s).
import { el } from "./dom.js";

const RATES = [[2, "2 s"], [5, "5 s"], [15, "15 s"], [30, "30 s"], [60, "1 min"], [0, "off"]];

export class CamerasView {
  constructor(root) {
    this.imgs = ["onboard", "scene"].map((k) => {
      const img = el("img", { id: `cam-${k}`, alt: k === "onboard" ? "the robot's camera" : "the scene camera", width: "320", height: "240" });
      img.addEventListener("error", () => { img.classList.add("missing"); });
      img.addEventListener("load", () => { img.classList.remove("missing"); });
      return [k, img];
    });
    this.rate = el("select", { id: "cam-rate", "aria-label": "image refresh" });
    for (const [v, t] of RATES) this.rate.append(el("option", { value: String(v), text: t, selected: v === 15 }));
    this.rate.addEventListener("change", () => this.schedule());
    root.append(el("div", { class: "cams" }, ...this.imgs.map(([k, img]) => el("figure", {}, img, el("figcaption", { text: img.alt })))),
      el("label", { class: "rate" }, "refresh every ", this.rate));
    this.timer = null;
    this.refresh();
    this.schedule();
  }
  refresh() {
    const t = Date.now();
    for (const [k, img] of this.imgs) img.src = `/api/images/${k}/latest.jpg?t=${t}`;
  }
  schedule() {
    clearInterval(this.timer);
    const s = Number(this.rate.value);
    if (s > 0) this.timer = setInterval(() => this.refresh(), s * 1000);
  }
}
