"""rhino deploy: the whole system through a simulated day in the museum, with Table 6 (paper §6)."""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import time
from pathlib import Path


async def deploy(museum: str, hours: float, seed: int, progress: bool = True, mcap: str | None = None,
                 report: str | None = None, **params) -> dict:
    """Run the day; the JSON's every section but `timing` is a function of the inputs (same seed, same JSON)."""
    from compose.deploy.runner import Deployment
    from compose.deploy.scenario import ScenarioParams

    dep = Deployment(museum, ScenarioParams(hours=hours, **params), seed, mcap=mcap)
    result = await dep.run(progress=progress)
    if report:
        from compose.deploy.report import write_report

        result["report"] = str(write_report(dep, result, Path(report)))
    return result


def _run(args: argparse.Namespace) -> int:
    from compose.commands.check_museum import refuse_bad_museum

    if refuse_bad_museum(args.museum):       # the checks `rhino check-museum` and `rhino up` make first
        return 2
    if not 0 < args.hours <= 200:
        print(f"rhino deploy: --hours: expected a number in (0, 200], got {args.hours}", file=sys.stderr)
        return 2
    if args.mcap and not args.mcap.endswith(".mcap"):
        print(f"rhino deploy: --mcap: expected a file name ending in .mcap, got {args.mcap}", file=sys.stderr)
        return 2
    params = {}
    try:
        if args.battery_at is not None:
            params["battery_at_h"] = tuple(float(h) for h in args.battery_at.split(",") if h.strip())
    except ValueError:
        print(f"rhino deploy: --battery-at: expected hours separated by commas, got {args.battery_at!r}",
              file=sys.stderr)
        return 2
    if args.battery_minutes is not None:
        if not args.battery_minutes > 0:
            print(f"rhino deploy: --battery-minutes: expected > 0, got {args.battery_minutes}", file=sys.stderr)
            return 2
        params["battery_s"] = args.battery_minutes * 60.0
    t0 = time.monotonic()
    result = asyncio.run(deploy(args.museum, args.hours, args.seed, progress=not args.quiet, mcap=args.mcap,
                                report=args.report, **params))
    wall = time.monotonic() - t0
    text = json.dumps(result, indent=1, sort_keys=True)
    if args.json:
        Path(args.json).write_text(text + "\n")
    else:
        print(text)
    s = result["statistics"]
    print(f"deployed {args.hours:g} h in {wall / 60:.1f} min wall time ({args.hours * 3600 / wall:.1f}x real time): "
          f"{s['distance_km']:.3f} km, requests served {s['requests']['served']}/"
          f"{s['requests']['served'] + s['requests']['failed']}, collisions {s['collisions_total']}",
          file=sys.stderr)
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("deploy", help="the whole system through simulated opening hours: Table 6 of the paper")
    p.add_argument("--museum", default="bonn", help="museum name in sim/museums or path to a museum file")
    p.add_argument("--hours", type=float, default=8.0, help="simulated hours (the last eighth: the Internet night)")
    p.add_argument("--seed", type=int, default=0, help="random seed (same seed, same JSON but its timing)")
    p.add_argument("--json", default=None, help="write the result to this file instead of stdout")
    p.add_argument("--report", default=None, help="write a static HTML report with plots into this directory")
    p.add_argument("--mcap", default=None, help="also record the bus to this MCAP file (Foxglove schemas)")
    p.add_argument("--battery-at", default=None,
                   help="battery changes at these hours from the opening, e.g. 2.5,5 (the default)")
    p.add_argument("--battery-minutes", type=float, default=None, help="how long a battery change takes (10)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_run)
