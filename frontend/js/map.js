// The map view (§5.2's map-applet): walls, exhibits, glass cases drawn as glass, the robot animated smoothly
// between the 0.3 s updates with its uncertainty ellipse, its path and the people; exhibit and viewpoint picking.

const GLASS_FILL = "rgba(150, 210, 255, 0.28)";
const GLASS_EDGE = "rgba(60, 140, 210, 0.9)";
const ANIM_MS = 300;      // one update period: the marker glides from where it is to the newest belief
const MAX_LAG = 0.25;     // m; the marker never trails the belief by more (a late or bunched update snaps closer)
const JUMP = 2.0;         // m; a relocalization jumps rather than glides across the hall

function pointInPolygon(x, y, poly) {
  let inside = false;
  for (let i = 0, j = poly.length - 1; i < poly.length; j = i++) {
    const [xi, yi] = poly[i], [xj, yj] = poly[j];
    if ((yi > y) !== (yj > y) && x < ((xj - xi) * (y - yi)) / (yj - yi) + xi) inside = !inside;
  }
  return inside;
}

function angleDiff(a, b) {
  let d = a - b;
  while (d > Math.PI) d -= 2 * Math.PI;
  while (d < -Math.PI) d += 2 * Math.PI;
  return d;
}

export class MapView {
  constructor(canvas, museum, { onPick, showViewpoints = true } = {}) {
    this.canvas = canvas;
    this.museum = museum;
    this.onPick = onPick;
    this.showViewpoints = showViewpoints;
    this.selected = new Map();      // exhibit id -> viewpoint index or null
    this.state = null;
    this.from = null; this.to = null; this.t0 = 0; this.shown = null;
    this.overlays = [];             // functions (ctx, view) drawn on top (operator page)
    this.drawing = null;            // [[x, y], ...] while the operator draws a polygon
    this.static = document.createElement("canvas");
    this.resize();
    new ResizeObserver(() => this.resize()).observe(canvas);
    canvas.addEventListener("click", (e) => this.click(e));
    const frame = () => { this.draw(); requestAnimationFrame(frame); };
    requestAnimationFrame(frame);
  }

  resize() {
    const c = this.canvas, dpr = window.devicePixelRatio || 1;
    const w = Math.max(200, c.clientWidth || 600);
    const [x0, y0, x1, y1] = this.museum.bounds;
    const h = Math.round(w * (y1 - y0 + 1) / (x1 - x0 + 1));
    c.style.height = h + "px";
    c.width = Math.round(w * dpr); c.height = Math.round(h * dpr);
    this.s = (w / (x1 - x0 + 1)) * dpr;
    this.ox = x0 - 0.5; this.oy = y1 + 0.5;
    this.static.width = c.width; this.static.height = c.height;
    this.drawStatic();
  }

  X(x) { return (x - this.ox) * this.s; }
  Y(y) { return (this.oy - y) * this.s; }
  toWorld(px, py) { return [px / this.s + this.ox, this.oy - py / this.s]; }

  path2d(ctx, pts, close = true) {
    ctx.beginPath();
    pts.forEach(([x, y], i) => (i ? ctx.lineTo(this.X(x), this.Y(y)) : ctx.moveTo(this.X(x), this.Y(y))));
    if (close) ctx.closePath();
  }

  drawStatic() {
    const m = this.museum, ctx = this.static.getContext("2d");
    ctx.clearRect(0, 0, this.static.width, this.static.height);
    ctx.fillStyle = "#fbf8f1"; ctx.fillRect(0, 0, this.static.width, this.static.height);
    for (const h of m.hazards) { this.path2d(ctx, h.polygon); ctx.fillStyle = "rgba(230,145,56,0.35)"; ctx.fill(); }
    ctx.save(); ctx.setLineDash([6, 4]); ctx.lineWidth = 1.5; ctx.strokeStyle = "#c0392b";
    this.path2d(ctx, m.boundary); ctx.stroke(); ctx.restore();
    for (const p of m.plates) { this.path2d(ctx, p.polygon); ctx.fillStyle = "rgba(140,140,140,0.35)"; ctx.fill(); }
    ctx.lineCap = "round"; ctx.lineJoin = "round"; ctx.strokeStyle = "#2f2f2f";
    ctx.lineWidth = Math.max(2, m.wall_thickness * this.s);
    for (const w of m.walls) { this.path2d(ctx, w, false); ctx.stroke(); }
    for (const e of m.exhibits) {
      if (e.footprint.length) { this.path2d(ctx, e.footprint); ctx.fillStyle = "#7a6a58"; ctx.fill(); }
    }
    // glass: translucent blue with a bright reflection along one edge
    for (const g of m.glass_cases) {
      this.path2d(ctx, g.polygon); ctx.fillStyle = GLASS_FILL; ctx.fill();
      ctx.lineWidth = 2; ctx.strokeStyle = GLASS_EDGE; ctx.stroke();
      const [a, b] = [g.polygon[0], g.polygon[1]];
      ctx.beginPath(); ctx.moveTo(this.X(a[0]), this.Y(a[1])); ctx.lineTo(this.X(b[0]), this.Y(b[1]));
      ctx.strokeStyle = "rgba(255,255,255,0.9)"; ctx.lineWidth = 1; ctx.stroke();
    }
    const fs = Math.max(10, Math.round(0.45 * this.s));
    ctx.font = `bold ${fs}px system-ui, sans-serif`; ctx.textAlign = "center"; ctx.textBaseline = "middle";
    for (const e of m.exhibits) {
      const x = this.X(e.position[0]), y = this.Y(e.position[1]);
      ctx.fillStyle = "rgba(255,255,255,0.85)"; ctx.beginPath(); ctx.arc(x, y, fs * 0.9, 0, 2 * Math.PI); ctx.fill();
      ctx.fillStyle = "#1d3557"; ctx.fillText(e.id === "crew" ? "C" : e.id, x, y);
    }
    const [hx, hy] = m.home;
    ctx.strokeStyle = "#2a9d8f"; ctx.lineWidth = 1; ctx.strokeRect(this.X(hx) - 5, this.Y(hy) - 5, 10, 10);
  }

  setState(st) {
    this.state = st;
    if (!st.pose) return;
    const now = performance.now(), to = st.pose;
    let from = this.shown ? { ...this.shown } : { ...to };
    const d = Math.hypot(from.x - to.x, from.y - to.y);
    if (d > JUMP) from = { ...to };
    else if (d > MAX_LAG) {
      const k = MAX_LAG / d;
      from = { x: to.x + (from.x - to.x) * k, y: to.y + (from.y - to.y) * k, theta: from.theta };
    }
    this.from = from;
    this.to = to;
    this.t0 = now;
  }

  // the marker's pose now: from the last shown pose toward the newest belief over one update period
  marker(now = performance.now()) {
    if (!this.to) return null;
    const u = Math.min(1, (now - this.t0) / ANIM_MS);
    const th = this.from.theta + angleDiff(this.to.theta, this.from.theta) * u;
    return { x: this.from.x + (this.to.x - this.from.x) * u, y: this.from.y + (this.to.y - this.from.y) * u, theta: th };
  }

  viewpointExhibits() { return this.museum.exhibits.filter((e) => e.viewpoints.length); }

  // what a click at world (x, y) picks: an exhibit, or one of an exhibit's viewpoints (the region around it)
  pickAt(x, y) {
    let best = null;
    for (const e of this.museum.exhibits) {
      const d = Math.hypot(x - e.position[0], y - e.position[1]);
      const inside = e.footprint.length ? pointInPolygon(x, y, e.footprint) : false;
      if (inside || d < 0.8) {
        if (!best || d < best.d) best = { exhibit: e.id, viewpoint: null, d };
      }
    }
    if (best) return best;
    for (const e of this.viewpointExhibits()) {
      const d = Math.hypot(x - e.position[0], y - e.position[1]);
      const reach = Math.max(...e.viewpoints.map((v) => Math.hypot(v[0] - e.position[0], v[1] - e.position[1]))) + 0.7;
      if (d > reach) continue;
      const bearing = Math.atan2(y - e.position[1], x - e.position[0]);
      let k = 0, kd = Infinity;
      e.viewpoints.forEach((v, i) => {
        const dd = Math.abs(angleDiff(Math.atan2(v[1] - e.position[1], v[0] - e.position[0]), bearing));
        if (dd < kd) { kd = dd; k = i; }
      });
      const score = d / reach;
      if (!best || score < best.d) best = { exhibit: e.id, viewpoint: k, d: score };
    }
    return best;
  }

  click(ev) {
    const r = this.canvas.getBoundingClientRect(), dpr = window.devicePixelRatio || 1;
    const [x, y] = this.toWorld((ev.clientX - r.left) * dpr, (ev.clientY - r.top) * dpr);
    if (this.drawing) { this.drawing.push([Math.round(x * 100) / 100, Math.round(y * 100) / 100]); return; }
    const p = this.pickAt(x, y);
    if (p && this.onPick) this.onPick(p);
  }

  // world coordinates of a pixel position relative to the canvas (tests click exhibits this way)
  pixelOf(x, y) { const dpr = window.devicePixelRatio || 1; return [this.X(x) / dpr, this.Y(y) / dpr]; }

  draw() {
    const ctx = this.canvas.getContext("2d");
    ctx.drawImage(this.static, 0, 0);
    const st = this.state;
    // selection and viewpoints
    for (const e of this.museum.exhibits) {
      const sel = this.selected.has(e.id);
      if (sel) {
        ctx.beginPath(); ctx.arc(this.X(e.position[0]), this.Y(e.position[1]), 0.9 * this.s, 0, 2 * Math.PI);
        ctx.strokeStyle = "#e63946"; ctx.lineWidth = 3; ctx.stroke();
      }
      if (this.showViewpoints && e.viewpoints.length) {
        const chosen = sel ? this.selected.get(e.id) : null;
        e.viewpoints.forEach((v, i) => {
          const x = this.X(v[0]), y = this.Y(v[1]), r = 0.22 * this.s;
          ctx.beginPath();
          ctx.moveTo(x + r * Math.cos(-v[2]), y + r * Math.sin(-v[2]));
          ctx.lineTo(x + r * Math.cos(-v[2] + 2.5), y + r * Math.sin(-v[2] + 2.5));
          ctx.lineTo(x + r * Math.cos(-v[2] - 2.5), y + r * Math.sin(-v[2] - 2.5));
          ctx.closePath();
          ctx.fillStyle = chosen === i ? "#e63946" : "rgba(29,53,87,0.35)"; ctx.fill();
        });
      }
    }
    if (st) {
      if (st.path && st.path.length > 1) {
        ctx.save(); ctx.setLineDash([5, 4]); ctx.strokeStyle = "#457b9d"; ctx.lineWidth = 2;
        this.path2d(ctx, st.path, false); ctx.stroke(); ctx.restore();
      }
      for (const [, x, y] of st.people || []) {
        ctx.beginPath(); ctx.arc(this.X(x), this.Y(y), 0.25 * this.s, 0, 2 * Math.PI);
        ctx.fillStyle = "rgba(231,111,81,0.85)"; ctx.fill();
      }
    }
    const m = this.marker();
    if (m) {
      this.shown = m;
      const p = this.to;
      // the uncertainty: the 1-sigma ellipse of the belief (at least visible), drawn at the marker
      ctx.save(); ctx.translate(this.X(m.x), this.Y(m.y)); ctx.rotate(-p.angle);
      ctx.beginPath(); ctx.ellipse(0, 0, Math.max(2, 2 * p.a * this.s), Math.max(2, 2 * p.b * this.s), 0, 0, 2 * Math.PI);
      ctx.fillStyle = "rgba(42,157,143,0.18)"; ctx.fill(); ctx.strokeStyle = "rgba(42,157,143,0.8)"; ctx.lineWidth = 1; ctx.stroke();
      ctx.restore();
      const R = 0.26 * this.s;
      ctx.beginPath(); ctx.arc(this.X(m.x), this.Y(m.y), R, 0, 2 * Math.PI); ctx.fillStyle = "#2a9d8f"; ctx.fill();
      ctx.beginPath(); ctx.moveTo(this.X(m.x), this.Y(m.y));
      ctx.lineTo(this.X(m.x + 0.45 * Math.cos(m.theta)), this.Y(m.y + 0.45 * Math.sin(m.theta)));
      ctx.strokeStyle = "#fff"; ctx.lineWidth = 2; ctx.stroke();
      const d = this.canvas.dataset;
      d.robotX = m.x.toFixed(3); d.robotY = m.y.toFixed(3);
      d.beliefX = p.x.toFixed(3); d.beliefY = p.y.toFixed(3);
    }
    for (const f of this.overlays) f(ctx, this);
    if (this.drawing && this.drawing.length) {
      ctx.strokeStyle = "#d62828"; ctx.lineWidth = 2; this.path2d(ctx, this.drawing, false); ctx.stroke();
      for (const [x, y] of this.drawing) { ctx.fillStyle = "#d62828"; ctx.fillRect(this.X(x) - 3, this.Y(y) - 3, 6, 6); }
    }
  }
}
