// The queue with the visitors' names (§5.2): the task control's schedule, then the requests it has not listed yet.
import { clear, el } from "./dom.js";

export class QueueView {
  constructor(root) { this.root = root; this.last = ""; }

  update(queue, current) {
    const key = JSON.stringify([queue, current && current.exhibit]);
    if (key === this.last) return;
    this.last = key;
    clear(this.root);
    const now = current && current.users && current.users.length ? [{ ...current, now: true }] : [];
    const rows = [...now, ...(queue.schedule || []), ...(queue.waiting || [])];
    if (!rows.length) { this.root.append(el("li", { class: "empty", text: "nothing queued: pick an exhibit" })); return; }
    for (const it of rows) {
      const who = it.users && it.users.length ? it.users.join(", ") : "anonymous";
      const vp = it.viewpoint !== null && it.viewpoint !== undefined ? ` (view ${it.viewpoint + 1})` : "";
      const eta = it.eta ? ` · ${Math.max(0, Math.round((it.eta - Date.now() / 1000) / 60))} min` : "";
      this.root.append(el("li", { class: it.now ? "now" : it.waiting ? "waiting" : "" },
        el("span", { class: "qname", text: it.name + vp }),
        el("span", { class: "quser", text: ` — ${who}` }),
        el("span", { class: "qeta", text: it.now ? " · now" : it.waiting ? " · sent" : eta })));
    }
  }
}
