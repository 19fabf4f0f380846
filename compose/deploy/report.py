"""The deployment's static report page (paper §6): the trajectory over the museum map (Fig. 9), speed and
localization error over time, the request timeline, the table. PNGs by matplotlib; no external resources."""

from __future__ import annotations

import html
from pathlib import Path
from typing import Any

import numpy as np

PAPER = {   # Table 6 and §6 of the paper, for comparison
    "hours": "47", "distance_km": "18.6", "max_speed_mps": "0.8", "mean_speed_mps": "0.366",
    "web_requests": "2,060 web visitors", "collisions_total": "6", "exhibits_explained": "2,400",
    "served_ratio": "99.75 %", "visitors_peak": "over 100 near the robot", "tours_onboard": "(2,000+ visitors)",
}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _museum_axes(ax, museum) -> None:
    for w in museum.walls:
        ax.plot(w[:, 0], w[:, 1], color="0.15", lw=2.2, solid_capstyle="butt")
    for e in museum.exhibits:
        if len(e.footprint):
            ax.fill(e.footprint[:, 0], e.footprint[:, 1], color="0.55")
        ax.annotate(e.id, e.position, fontsize=6, ha="center", va="center", color="white" if len(e.footprint)
                    else "0.3")
    for g in museum.glass_cases:
        ax.fill(g.polygon[:, 0], g.polygon[:, 1], facecolor="#bfe3ff", edgecolor="#2a7ab8", lw=0.8)
    for p in museum.plates:
        ax.fill(p.polygon[:, 0], p.polygon[:, 1], facecolor="#d9d9d9", edgecolor="#777", hatch="///", lw=0.6)
    for h in museum.hazards:
        ax.fill(h.polygon[:, 0], h.polygon[:, 1], facecolor="#ffcccc", edgecolor="#c00", lw=0.8)
    if len(museum.boundary):
        b = np.vstack([museum.boundary, museum.boundary[:1]])
        ax.plot(b[:, 0], b[:, 1], color="#c00", lw=0.6, ls="--")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def _save(fig, path: Path) -> str:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    _plt().close(fig)
    return path.name


def plot_trajectory(dep, out: Path) -> str:
    plt = _plt()
    m, d = dep.museum, dep.day
    fig, ax = plt.subplots(figsize=(8, 7))
    _museum_axes(ax, m)
    x, y = np.asarray(d.motion.x), np.asarray(d.motion.y)
    if len(x):
        # a break where the robot was kidnapped (no line across the museum)
        jump = np.flatnonzero(np.hypot(np.diff(x), np.diff(y)) > 1.0) + 1
        for seg_x, seg_y in zip(np.split(x, jump), np.split(y, jump), strict=True):
            ax.plot(seg_x, seg_y, color="#1f5fbf", lw=0.6, alpha=0.8)
        ax.plot(x[:1], y[:1], "o", color="green", ms=5, label="opening")
    for _t, kx, ky in d.kidnaps:
        ax.plot([kx], [ky], "*", color="purple", ms=9)
    cols = [c for c in dep.collisions if c["by"] == "robot" or c["what"] != "person"]
    if cols:
        ax.plot([c["x"] for c in cols], [c["y"] for c in cols], "x", color="red", ms=7, label="collision")
    ax.set_title(f"{m.name}: the robot's path over {dep.ls.clock.now() / 3600:.2f} h "
                 f"({d.motion.distance / 1000:.2f} km; stars: kidnapped to)")
    ax.legend(loc="lower right", fontsize=7)
    return _save(fig, out / "trajectory.png")


def _shade(ax, dep) -> None:
    d = dep.day
    for a, b in d.battery:
        ax.axvspan(a / 3600, b / 3600, color="#ffd27f", alpha=0.5, lw=0)
    for a, b in d.outages:
        ax.axvspan(a / 3600, b / 3600, color="#bbbbbb", alpha=0.5, lw=0)
    if d.night_t is not None:
        ax.axvspan(d.night_t / 3600, dep.ls.clock.now() / 3600, color="#1a237e", alpha=0.08, lw=0)


def plot_speed_error(dep, out: Path) -> str:
    plt = _plt()
    d = dep.day
    fig, (a1, a2, a3) = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    t, v = np.asarray(d.motion.t) / 3600, np.abs(np.asarray(d.motion.v))
    a1.plot(t, v, lw=0.4, color="#1f5fbf")
    a1.set_ylabel("speed (m/s)")
    _shade(a1, dep)
    lt, le = np.asarray(d.loc.times) / 3600, np.asarray(d.loc.errors) * 100
    a2.plot(lt, le, lw=0.4, color="#b8401f")
    a2.set_ylabel("localization error (cm)")
    if len(le) and le.max() > 300:          # lost for a while: keep the small errors readable
        a2.set_yscale("symlog", linthresh=100)
    a2.set_ylim(bottom=0)
    _shade(a2, dep)
    vt = [p[0] / 3600 for p in d.visitors] + [dep.ls.clock.now() / 3600]
    vn = [p[1] for p in d.visitors] + [d.visitors[-1][1] if d.visitors else 0]
    a3.step(vt, vn, where="post", color="#2e7d32")
    a3.set_ylabel("visitors")
    a3.set_xlabel("simulated hours (orange: battery change, grey: radio outage, blue: Internet night)")
    _shade(a3, dep)
    return _save(fig, out / "speed_error.png")


def plot_requests(dep, out: Path) -> str:
    plt = _plt()
    req = dep.day.requests
    fig, ax = plt.subplots(figsize=(9, 4))
    queued: dict[str, float] = {}
    done: dict[str, tuple[float, str]] = {}
    for t, rid, what in req.timeline:
        if what == "queued":
            queued.setdefault(rid, t)
        elif what in ("served", "failed", "refused"):
            done[rid] = (t, what)
    ids = sorted(set(queued) | set(done), key=lambda r: queued.get(r, done.get(r, (0, ""))[0]))
    colour = {"served": "#2e7d32", "failed": "#c62828", "refused": "#ef6c00", "open": "#9e9e9e"}
    end = dep.ls.clock.now()
    for k, rid in enumerate(ids):
        t0 = queued.get(rid, done.get(rid, (end, ""))[0])
        t1, what = done.get(rid, (end, "open"))
        ax.plot([t0 / 3600, t1 / 3600], [k, k], color=colour[what], lw=1.2)
        ax.plot([t1 / 3600], [k], "|", color=colour[what], ms=4)
    _shade(ax, dep)
    ax.set_xlabel("simulated hours")
    ax.set_ylabel("request (in order of arrival)")
    ax.set_title("requests: queued to done (green served, red failed, orange refused, grey still open)")
    return _save(fig, out / "requests.png")


def table_rows(result: dict) -> list[tuple[str, str, str]]:
    """(figure, this run, the paper's) rows of the report's table."""
    s = result["statistics"]
    r, loc = s["requests"], s["localization"]
    col = s["collisions"]

    def f(v: Any, nd: int = 3) -> str:
        return "–" if v is None else (f"{v:.{nd}f}" if isinstance(v, float) else str(v))

    return [
        ("hours of operation", f(s["hours"], 2), PAPER["hours"]),
        ("visitors (peak in the museum / visitor-hours)", f"{s['visitors_peak']} / {f(s['visitor_hours'], 1)}",
         PAPER["visitors_peak"]),
        ("on-board tours started / button presses", f"{s['tours_onboard']} / {s['button_presses']}",
         PAPER["tours_onboard"]),
        ("web requests / web users", f"{s['web_requests']} / {s['web_users']}", PAPER["web_requests"]),
        ("distance (km)", f(s["distance_km"]), PAPER["distance_km"]),
        ("maximum speed (m/s)", f(s["max_speed_mps"]), PAPER["max_speed_mps"]),
        ("mean speed while moving (m/s)", f(s["mean_speed_mps"]), PAPER["mean_speed_mps"]),
        ("collisions (all kinds)", f(s["collisions_total"]), PAPER["collisions_total"]),
        ("… glass / plate / person (robot moving) / wall / stool / exhibit",
         " / ".join(str(col[k]) for k in ("glass", "plate", "person", "wall", "stool", "exhibit")), ""),
        ("… people who walked into the robot / stools carried into it",
         f"{col['person_walked_into_robot']} / {col.get('stool_carried_into_robot', 0)}", ""),
        ("collisions per km (with people the robot drove into)",
         f"{f(s['collisions_per_km'])} ({f(s['collisions_people_per_km'])})", "0.32"),
        ("hazard entries", str(s["hazard_entries"]), "0"),
        ("exhibits explained", str(s["exhibits_explained"]), PAPER["exhibits_explained"]),
        ("requests served / failed / open at the end", f"{r['served']} / {r['failed']} / {r['open_at_end']}", ""),
        ("requests served",                        # every failure counted, as Table 6 did
         f"{r['served_ratio'] * 100:.2f} %" if r["served_ratio"] is not None else "–", PAPER["served_ratio"]),
        ("requests served, battery-change failures left out (the target)",
         f"{r['served_ratio_excused'] * 100:.2f} %" if r["served_ratio_excused"] is not None else "–", ">= 99.75 %"),
        ("… failed for battery changes / refused by web_position (409)",
         f"{r['failed_excused']} / {r['refused_before_tasks']}", "5 of the 6 failures"),
        ("failed, by reason", ", ".join(f"{k}: {v}" for k, v in r["failed_reasons"].items()) or "–",
         "battery changes"),
        ("localization error mean / p99 (cm)", f"{f(loc['mean_cm'], 1)} / {f(loc['p99_cm'], 1)}", ""),
        ("times lost / recovered", f"{loc['times_lost']} / {loc['recovered']}", ""),
        ("horns", str(s["horns"]), ""),
        ("local detours / global detours (planner)", f"{s['local_detours']} / {s['global_detours']}", ""),
        ("colli route switches / passage waits", f"{s['route_switches']} / {s['passage_waits']}", ""),
    ]


def write_report(dep, result: dict, out: Path) -> Path:
    """Write index.html and its PNGs into `out`; returns the page's path."""
    out.mkdir(parents=True, exist_ok=True)
    dep.collisions = _collisions(dep)
    images = [(plot_trajectory(dep, out), "The robot's path over the museum (cf. Fig. 9)"),
              (plot_speed_error(dep, out), "Speed, localization error and visitors over the day"),
              (plot_requests(dep, out), "The request timeline")]
    e = html.escape
    rows = "\n".join(f"<tr><th>{e(a)}</th><td>{e(b)}</td><td>{e(c)}</td></tr>" for a, b, c in table_rows(result))
    timing = result.get("timing", {})
    mods = "\n".join(f"<tr><th>{e(k)}</th><td>{v:.1f}</td></tr>" for k, v in timing.get("module_s", {}).items())
    figs = "\n".join(f'<figure><img src="{e(src)}" alt="{e(cap)}"><figcaption>{e(cap)}</figcaption></figure>'
                     for src, cap in images)
    sc = result["statistics"]["scenario"]
    title = f"RHINO deployment: {result['museum']}, {result['hours']:g} h, seed {result['seed']}"
    page = f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>{e(title)}</title>
<style>
body {{ font: 15px/1.45 system-ui, sans-serif; margin: 2em auto; max-width: 1000px; color: #222; }}
table {{ border-collapse: collapse; margin: 1em 0; }} th, td {{ padding: .25em .8em; border-bottom: 1px solid #ddd; }}
th {{ text-align: left; font-weight: normal; }} td {{ font-variant-numeric: tabular-nums; }}
thead th {{ font-weight: bold; }} figure {{ margin: 1.5em 0; }} img {{ max-width: 100%; }}
figcaption {{ color: #555; font-size: 90%; }}
</style></head><body>
<h1>{e(title)}</h1>
<p>Every node of the deployment in one process on simulated time, the radio link emulated between the two
buses (paper §6). Physical figures from the simulator's truth. Scenario: {e(str(sc["events"]))};
episodes {e(str(sc["episodes"]))}; {sc["kidnaps"]} kidnappings, {sc["battery_changes"]} battery changes,
{sc["outages"]} radio outages.</p>
<table id="table6"><thead><tr><th>figure</th><th>this run</th><th>paper (Table 6, §6)</th></tr></thead>
<tbody>
{rows}
</tbody></table>
{figs}
<h2>Time per module</h2>
<p>CPU time spent in each node's steps (s; this thread's CPU clock around a random 1 in 16 of the steps;
"lockstep": the rest), {e(str(timing.get("speed_up")))}x real time over the run.</p>
<table id="modules"><tbody>
{mods}
</tbody></table>
</body></html>
"""
    path = out / "index.html"
    path.write_text(page)
    return path


def _collisions(dep) -> list[dict]:
    from compose.deploy.statistics import collisions

    return collisions(dep.sim.world.all_contacts)
