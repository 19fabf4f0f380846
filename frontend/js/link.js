// The radio link on the operator page (§2): the router's figures per topic and direction (router.link, served
// by web_position at /api/operator/link about once a second) and the operator's outage and bandwidth controls.
import { api } from "./client.js";
import { $, clear, el } from "./dom.js";

const fmt = (v, digits = 1) => (v === null || v === undefined ? "–" : Number(v).toFixed(digits));
const kb = (bps) => (bps >= 1e6 ? `${(bps / 1e6).toFixed(2)} Mbit/s` : `${(bps / 1e3).toFixed(0)} kbit/s`);

function render(link) {
  const down = link.up ? "up" : (link.down_until ? `down for ${Math.max(0, link.down_until - Date.now() / 1000).toFixed(0)} s` : "down");
  const state = $("link-state");
  state.textContent = `${down} · ${kb(link.bandwidth_bps)} · latency ${(link.latency_s * 1000).toFixed(0)} ms` +
    (link.jitter_s ? ` ± ${(link.jitter_s * 1000).toFixed(0)} ms` : "") + ` · loss ${(link.loss * 100).toFixed(1)} %` +
    ` · utilisation ${(link.utilisation * 100).toFixed(0)} % · outages ${link.outages}` +
    (link.received_age_s > 3 ? ` · figures ${link.received_age_s.toFixed(0)} s old (is the router running?)` : "");
  state.className = link.up && link.received_age_s <= 3 ? "ok" : "bad";
  state.dataset.up = String(link.up);
  const tb = clear($("link-topics"));
  const rows = [...link.topics].sort((a, b) => a.direction.localeCompare(b.direction) || a.priority - b.priority ||
    a.topic.localeCompare(b.topic));
  for (const t of rows) {
    tb.append(el("tr", { dataset: { topic: t.topic, direction: t.direction } },
      el("td", { text: t.direction === "to_offboard" ? "↓ off" : "↑ on" }),
      el("td", { text: t.topic, title: `${t.kind}, class ${t.priority}` }),
      el("td", { class: "num", text: fmt(t.bytes_per_s / 1000, 1) }),
      el("td", { class: "num", text: fmt(t.msgs_per_s, 1) }),
      el("td", { class: "num", text: String(t.queue) }),
      el("td", { class: "num", text: String(t.drops) }),
      el("td", { class: "num", text: t.age_s === null ? "–" : fmt(t.age_s * 1000, 0) })));
  }
  if (link.last_error) $("link-msg").textContent = `refused: ${link.last_error}`;
}

export function startLink() {
  const msg = (t) => { $("link-msg").textContent = t; };
  async function poll() {
    try { render(await api.get("/api/operator/link")); }
    catch (e) { $("link-state").textContent = e.message; $("link-state").className = "muted"; }
  }
  async function send(body, what) {
    try { await api.post("/api/operator/link", body); msg(what); setTimeout(poll, 300); }
    catch (e) { msg(`refused: ${e.message}`); }
  }
  $("outage-start").addEventListener("click", () => {
    const s = Number($("outage-s").value);
    send(s > 0 ? { outage: true, outage_s: s } : { outage: true }, s > 0 ? `outage for ${s} s` : "outage until stopped");
  });
  $("outage-stop").addEventListener("click", () => send({ outage: false }, "link back"));
  $("link-bw").addEventListener("change", () => send({ bandwidth_bps: Number($("link-bw").value) }, `bandwidth ${kb(Number($("link-bw").value))}`));
  poll();
  setInterval(poll, 1000);
}
