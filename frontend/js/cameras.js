// Both camera images (on-board and scene camera, taken at one instant by pic_server) at the rate each
// visitor chooses (frame.cgi; default 15 s). The chosen period goes with every fetch, so pic_server takes
// pictures at the fastest rate anyone watches; unchanged images come back as 304 (ETag) and are kept.
import { el } from "./dom.js";

const RATES = [[2, "2 s"], [5, "5 s"], [15, "15 s"], [30, "30 s"], [60, "1 min"], [0, "off"]];

function viewerId() {
  let id = sessionStorage.getItem("rhino-viewer");
  if (!id) { id = "web-" + Math.random().toString(36).slice(2, 12); sessionStorage.setItem("rhino-viewer", id); }
  return id;
}

export class CamerasView {
  constructor(root) {
    this.viewer = viewerId();
    this.cams = ["onboard", "scene"].map((k) => {
      const img = el("img", { id: `cam-${k}`, alt: "", width: "320", height: "240" });
      const cap = el("figcaption", { text: k === "onboard" ? "the robot's camera" : "the scene camera" });
      const fig = el("figure", { class: "missing" }, img, cap);
      return { k, img, fig, cap, etag: null, url: null };
    });
    this.rate = el("select", { id: "cam-rate", "aria-label": "image refresh" });
    for (const [v, t] of RATES) this.rate.append(el("option", { value: String(v), text: t, selected: v === 15 }));
    this.rate.addEventListener("change", () => { this.schedule(); this.refresh(); });
    root.append(el("div", { class: "cams" }, ...this.cams.map((c) => c.fig)),
      el("label", { class: "rate" }, "refresh every ", this.rate));
    this.timer = null;
    this.refresh();
    this.schedule();
  }
  async refresh() {
    const period = Number(this.rate.value) || 15;
    for (const c of this.cams) {
      try {
        const r = await fetch(`/api/images/${c.k}/latest.jpg?viewer=${this.viewer}&period=${period}`, { cache: "no-cache" });
        if (!r.ok) { c.fig.classList.add("missing"); continue; }
        const tag = r.headers.get("etag");
        if (tag && tag === c.etag) continue;
        c.etag = tag;
        const url = URL.createObjectURL(await r.blob());
        if (c.url) URL.revokeObjectURL(c.url);
        c.url = url; c.img.src = url;
        c.fig.classList.remove("missing");
      } catch { c.fig.classList.add("missing"); }
    }
  }
  schedule() {
    clearInterval(this.timer);
    const s = Number(this.rate.value);
    if (s > 0) this.timer = setInterval(() => this.refresh(), s * 1000);
  }
}
