"""deployment benchmark (paper §6, Table 6): a seeded day of the whole system in each museum, and its wall time.

`rhino deploy` in-process for the default museum (bonn) and for carnegie: every node, the router, tasks,
web requests, visitors arriving and leaving, blockers, herders, walls of people, battery changes, kidnappings
and radio outages (compose/deploy/scenario.py), through `--hours` simulated hours each (default 8, the
opening hours of a day; the last eighth the Internet night). Figures come from the simulator's truth
(distance, speed, collisions, hazard entries, localization error) and the task control's journal (requests).
Baseline in the same run: the first `--baseline-minutes` of the bonn day again with the old lockstep that
steps every node at every round (`Lockstep.poll_all`), for the speed-up of the scheduling alone (simulated
s per CPU s; CPU time because the machine is shared); the paper's Table 6 figures on stderr beside ours.
One day per museum (a day is one long run, not repeated). `chaos_requests_lost`: acknowledged requests lost
in a short `rhino chaos` run (`--chaos-minutes`, services killed with SIGKILL, Redis restarted, the link cut,
under `rhino up` on offset ports); null when it is skipped (0) or fails. `requests_served_ratio`: served over
served and failed, the failures for battery changes left out (the target: served >= 99.75 %, failures only for
battery changes; requests still open at the end of a day count neither way); the ratio with every failure
(Table 6 counted its five battery-change failures among six: 2,394 of 2,400) and the failures by reason on
stderr. Last line: one JSON object.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from compose.deploy.runner import Deployment  # noqa: E402
from compose.deploy.scenario import ScenarioParams  # noqa: E402
from compose.deploy.statistics import served_ratio  # noqa: E402

PAPER = {"hours": 47, "distance_km": 18.6, "collisions": 6, "served": 0.9975, "mean_speed_mps": 0.366}


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


async def day(museum: str, hours: float, seed: int, poll_all: bool = False, report: str | None = None,
              progress: bool = False, battery_at: tuple[float, ...] | None = None) -> dict:
    params = ScenarioParams(hours=hours) if battery_at is None else ScenarioParams(hours=hours, battery_at_h=battery_at)
    dep = Deployment(museum, params, seed)
    dep.ls.poll_all = poll_all
    t0 = time.monotonic()
    result = await dep.run(progress=progress)
    result["timing"]["wall_total_s"] = round(time.monotonic() - t0, 2)
    if report:
        from compose.deploy.report import write_report

        write_report(dep, result, Path(report))
    return result


def run_day(museum: str, hours: float, seed: int, report: str | None, battery_at: tuple[float, ...] | None) -> dict:
    """One museum's day in this process (the unit of --parallel)."""
    return asyncio.run(day(museum, hours, seed, report=report, progress=True, battery_at=battery_at))


def chaos_lost(minutes: float, seed: int) -> int | None:
    """Requests lost in a `rhino chaos` run of `minutes` (None if it could not run); its collisions on stderr, each
    with the services that were down then (the robot must stop safely without colli, base or localize)."""
    root = Path(__file__).resolve().parents[1]
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "chaos.json"
        cmd = [sys.executable, "-m", "compose.cli", "chaos", "--minutes", str(minutes), "--seed", str(seed),
               "--json", str(out), "--port-offset", "2600"]
        try:
            p = subprocess.run(cmd, cwd=root, env=dict(os.environ, PYTHONPATH=str(root)), capture_output=True,
                               text=True, timeout=1800 + 60 * minutes)
        except subprocess.TimeoutExpired:
            log("== chaos: timed out")
            return None
        if not out.exists():
            log(f"== chaos: no report (exit {p.returncode}): {p.stderr[-1500:]}")
            return None
        r = json.loads(out.read_text())
        log(f"== chaos {minutes:g} min: {({k: v for k, v in r.items() if k.startswith('requests')})}")
        log(f"   collisions {r.get('collisions')} {r.get('collisions_by_kind')}, hazard entries "
            f"{r.get('hazard_entries')}, kills {r.get('restart_s')}, first drive {r.get('first_drive')}")
        for c in r.get("collision_list", []):
            log(f"   collision {c}")
        return r.get("chaos_requests_lost", r.get("requests_lost"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=8.0, help="simulated hours per museum")
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--museums", default="bonn,carnegie")
    ap.add_argument("--baseline-minutes", type=float, default=3.0, help="0: no baseline run")
    ap.add_argument("--chaos-minutes", type=float, default=2.0, help="length of the rhino chaos run (0: none)")
    ap.add_argument("--json", default=None, help="also write every museum's full result here")
    ap.add_argument("--report", default=None, help="write each museum's HTML report into DIR/<museum>")
    ap.add_argument("--battery-at", default=None,
                    help="battery changes at these hours from the opening, e.g. 0.5 (default: the scenario's 2.5,5)")
    ap.add_argument("--parallel", action="store_true",
                    help="each museum's day in its own process at once (wall_minutes stays the sum of the days)")
    a = ap.parse_args()
    battery_at = tuple(float(h) for h in a.battery_at.split(",")) if a.battery_at else None
    results = {}
    museums = a.museums.split(",")
    reports = {m: f"{a.report}/{m}" if a.report else None for m in museums}
    log(f"== {', '.join(museums)}: {a.hours:g} h each, seed {a.seed}{' (in parallel)' if a.parallel else ''}, "
        f"battery changes at {battery_at or ScenarioParams().battery_at_h} h")
    # progress on stderr: a line every 5 % of the day (simulated hours, speed-up, counts, peak memory)
    if a.parallel:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=len(museums)) as pool:
            futures = {m: pool.submit(run_day, m, a.hours, a.seed, reports[m], battery_at) for m in museums}
            days = {m: f.result() for m, f in futures.items()}
    else:
        days = {m: run_day(m, a.hours, a.seed, reports[m], battery_at) for m in museums}
    for m, r in days.items():
        log(f"== {m}:")
        results[m] = r
        s, t = r["statistics"], r["timing"]
        log(f"   {t['wall_total_s'] / 60:.1f} min wall ({t['speed_up']}x real time, {t['speed_up_cpu']}x per CPU s): "
            f"{s['distance_km']} km, collisions {s['collisions']}, served {s['requests']['served']}"
            f"/{s['requests']['served'] + s['requests']['failed']} {s['requests']['failed_reasons']}, "
            f"mean speed {s['mean_speed_mps']} m/s (by colli's mode {s['speed_by_mode']}), "
            f"loc {s['localization']}, local/global detours "
            f"{s['local_detours']}/{s['global_detours']}, tours on board {s['tours_onboard']}")
        r_ = s["requests"]
        log(f"   requests served {r_['served_ratio']} of all done, {r_['served_ratio_excused']} but battery changes "
            f"({r_['failed_excused']} failed for them, {r_['refused_before_tasks']} of those by web_position's 409), "
            f"{r_['open_at_end']} open at the end; battery changes {s['scenario']['battery_changes']}")
        log(f"   time per module (s): {t['module_s']}")
    if a.baseline_minutes > 0:
        hb = a.baseline_minutes / 60.0
        new = asyncio.run(day("bonn", hb, a.seed))["timing"]
        old = asyncio.run(day("bonn", hb, a.seed, poll_all=True))["timing"]
        log(f"== scheduling, bonn {a.baseline_minutes:g} min: every node every round {old['speed_up_cpu']}x per CPU s "
            f"({old['node_steps']} steps), only nodes with work {new['speed_up_cpu']}x ({new['node_steps']} steps): "
            f"{new['speed_up_cpu'] / old['speed_up_cpu']:.2f} times as fast")
    lost = chaos_lost(a.chaos_minutes, a.seed) if a.chaos_minutes > 0 else None
    if a.json:
        Path(a.json).write_text(json.dumps(results, indent=1, sort_keys=True) + "\n")
    stats = [r["statistics"] for r in results.values()]
    km = sum(s["distance_km"] for s in stats)
    moving = sum(r["nodes"]["sim"]["distance_m"] / s["mean_speed_mps"] for r, s in zip(results.values(), stats,
                                                                                        strict=True)
                 if s["mean_speed_mps"])
    cols = sum(s["collisions_total"] for s in stats)
    served = sum(s["requests"]["served"] for s in stats)
    failed = sum(s["requests"]["failed"] for s in stats)
    excused = sum(s["requests"]["failed_excused"] for s in stats)
    log(f"== requests: served {served}, failed {failed} ({excused} for battery changes): served ratio "
        f"{served_ratio(served, failed)} with every failure (Table 6's way), {served_ratio(served, failed, excused)} "
        f"with those for battery changes left out (the target's)")
    errs = [(s["localization"]["mean_cm"], s["localization"]["samples"]) for s in stats if s["localization"]["samples"]]
    wall = sum(r["timing"]["wall_total_s"] for r in results.values()) / 60.0
    log(f"== paper (Table 6): {PAPER}")
    out = {"sim_hours": round(sum(r["simulated_s"] for r in results.values()) / 3600.0, 4),
           "wall_minutes": round(wall, 2),
           "distance_km": round(km, 4),
           "collisions_per_km": round(cols / km, 4) if km > 0 else None,
           "invisible_collisions": sum(s["invisible_collisions"] for s in stats),
           "hazard_entries": sum(s["hazard_entries"] for s in stats),
           "requests_served_ratio": served_ratio(served, failed, excused),
           "mean_speed_mps": round(km * 1000.0 / moving, 4) if moving > 0 else None,
           "loc_err_cm_mean": round(sum(m * n for m, n in errs) / sum(n for _, n in errs), 3) if errs else None,
           "times_lost": sum(s["localization"]["times_lost"] for s in stats),
           "chaos_requests_lost": lost}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
