// The operator page (the paper's commander): health of every service, the belief, colli's velocity space,
// tele-operation through colli's manual mode, and drawing the operational boundary and virtual obstacles.
import { api, live, setOperatorToken } from "./client.js";
import { $, clear, el } from "./dom.js";
import { startLink } from "./link.js";
import { MapView } from "./map.js";

const fromHash = new URLSearchParams(location.hash.slice(1)).get("token");
let token = fromHash || sessionStorage.getItem("rhino-operator") || "";
$("token").value = token;

async function enter() {
  token = $("token").value.trim();
  setOperatorToken(token);
  try {
    await api.get("/api/operator/check");
  } catch (e) {
    $("refused").hidden = false; $("op").hidden = true;
    $("refused").textContent = e.status === 401 ? `Refused: ${e.message}` : `Error: ${e.message}`;
    return;
  }
  sessionStorage.setItem("rhino-operator", token);
  $("refused").hidden = true; $("op").hidden = false;
  start();
}
$("login").addEventListener("click", enter);

let started = false;
async function start() {
  if (started) return;
  started = true;
  const museum = await api.get("/api/museum");
  const map = new MapView($("map"), museum, { showViewpoints: false });
  let belief = null, boundary = null;
  map.overlays.push((ctx, v) => {
    if (boundary) { ctx.save(); ctx.strokeStyle = "#6a00f4"; ctx.lineWidth = 2; v.path2d(ctx, boundary); ctx.stroke(); ctx.restore(); }
    if (!belief) return;
    const wmax = Math.max(...belief.hypotheses.map((h) => h[3] || 0), 1e-9);
    for (const [x, y, th, w] of belief.hypotheses) {
      if (x === null) continue;
      ctx.beginPath(); ctx.arc(v.X(x), v.Y(y), 2 + 6 * Math.sqrt((w || 0) / wmax), 0, 2 * Math.PI);
      ctx.fillStyle = "rgba(106,0,244,0.45)"; ctx.fill();
    }
  });
  live({ onState: (st) => map.setState(st) });

  async function health() {
    try {
      const r = await api.get("/api/operator/health");
      const tb = clear($("health"));
      for (const [name, s] of Object.entries(r.services)) {
        tb.append(el("tr", {}, el("td", { text: name }), el("td", { class: s.status === "ok" ? "ok" : "bad", text: s.status })));
      }
    } catch (e) { /* shown next time */ }
  }
  async function beliefPoll() {
    try { belief = await api.get("/api/operator/belief"); } catch { belief = null; }
    try { boundary = (await api.get("/api/operator/boundary")).polygon; } catch { boundary = null; }
  }
  async function velocity() {
    let vs;
    try { vs = await api.get("/api/operator/velocity"); } catch (e) { $("vinfo").textContent = e.message; return; }
    const c = $("vspace"), ctx = c.getContext("2d");
    const nv = vs.v_grid.length, nw = vs.w_grid.length;
    c.width = nw; c.height = nv;
    const img = ctx.createImageData(nw, nv);
    let lo = Infinity, hi = -Infinity;
    for (const row of vs.score) for (const s of row) if (s !== null) { lo = Math.min(lo, s); hi = Math.max(hi, s); }
    for (let i = 0; i < nv; i++) for (let j = 0; j < nw; j++) {
      const s = vs.score[i][j], k = ((nv - 1 - i) * nw + (nw - 1 - j)) * 4;
      const g = s === null ? 255 : Math.round(220 - 200 * (s - lo) / Math.max(1e-9, hi - lo));
      img.data[k] = g; img.data[k + 1] = s === null ? 235 : g; img.data[k + 2] = s === null ? 235 : g; img.data[k + 3] = 255;
    }
    ctx.putImageData(img, 0, 0);
    $("vinfo").textContent = `mode ${vs.mode} · v ${vs.v.toFixed(2)} m/s · w ${vs.w.toFixed(2)} rad/s · ${vs.reason}`;
  }
  health(); beliefPoll(); velocity(); startLink();
  setInterval(health, 3000); setInterval(beliefPoll, 1000); setInterval(velocity, 1000);

  // drawing the boundary or a virtual obstacle: click corners on the map, then "done"
  let drawingWhat = null;
  const msg = (t) => { $("draw-msg").textContent = t; };
  $("draw-boundary").addEventListener("click", () => { drawingWhat = "boundary"; map.drawing = []; msg("click the boundary's corners on the map"); });
  $("draw-obstacle").addEventListener("click", () => { drawingWhat = "obstacle"; map.drawing = []; msg("click the obstacle's corners on the map"); });
  $("draw-cancel").addEventListener("click", () => { map.drawing = null; drawingWhat = null; msg(""); });
  $("draw-done").addEventListener("click", async () => {
    const poly = map.drawing; map.drawing = null;
    if (!poly || poly.length < 3) { msg("need at least 3 corners"); return; }
    try {
      if (drawingWhat === "boundary") await api.put("/api/operator/boundary", { polygon: poly });
      else await api.post("/api/operator/obstacles", { polygon: poly, label: "drawn by the operator" });
      msg(`${drawingWhat} set`); obstacles(); beliefPoll();
    } catch (e) { msg(`refused: ${e.message}`); }
  });
  $("boundary-reset").addEventListener("click", async () => {
    try { await api.del("/api/operator/boundary"); msg("museum boundary again"); beliefPoll(); } catch (e) { msg(e.message); }
  });
  async function obstacles() {
    const ul = clear($("obstacles"));
    try {
      const r = await api.get("/api/operator/obstacles");
      for (const o of r.obstacles || []) {
        ul.append(el("li", {}, `${o.id} ${o.label || ""} `, el("button", { type: "button", text: "remove",
          onclick: async () => { await api.del(`/api/operator/obstacles/${encodeURIComponent(o.id)}`); obstacles(); } })));
      }
    } catch (e) { ul.append(el("li", { class: "muted", text: `obstacles: ${e.message}` })); }
  }
  obstacles();

  // tele-operation: pick manual, then hold an arrow (commands repeat at 4 Hz; the base stops when they stop)
  for (const b of document.querySelectorAll("[data-mode]")) {
    b.addEventListener("click", async () => {
      try { await api.post("/api/operator/mode", { mode: b.dataset.mode }); $("teleop-msg").textContent = `mode ${b.dataset.mode}`; }
      catch (e) { $("teleop-msg").textContent = e.message; }
    });
  }
  let driveTimer = null;
  const drive = async (v, w) => {
    try { await api.post("/api/operator/drive", { v, w }); } catch (e) { $("teleop-msg").textContent = e.message; stopDrive(); }
  };
  const stopDrive = () => { clearInterval(driveTimer); driveTimer = null; };
  for (const b of document.querySelectorAll("[data-drive]")) {
    const [v, w] = b.dataset.drive.split(",").map(Number);
    b.addEventListener("pointerdown", () => { stopDrive(); drive(v, w); driveTimer = setInterval(() => drive(v, w), 250); });
    for (const ev of ["pointerup", "pointerleave"]) b.addEventListener(ev, () => { if (driveTimer) { stopDrive(); drive(0, 0); } });
  }
}

enter();
