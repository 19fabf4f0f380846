"""rhino simulate: every node in one process, in simulated time, reproducibly (DESIGN §3)."""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import time
from pathlib import Path


async def simulate(museum: str, minutes: float, seed: int, visitors: int | None = None,
                   progress: bool = True, mcap: str | None = None) -> dict:
    """Run the whole deployment for `minutes` of simulated time; the summary is a function of the inputs."""
    from compose.lockstep import Lockstep, ProgressBar
    from compose.stats import Statistics

    overrides: dict = {"museum": museum, "seed": seed}
    if visitors is not None:
        overrides["visitors"] = visitors
    ls = Lockstep.from_deployment(overrides=overrides)
    stats = Statistics(ls.bus)
    ls.nodes.append(stats)
    recorder = None
    if mcap:
        from services.recorder.node import RecorderNode, RecorderSettings

        recorder = RecorderNode(ls.bus, ls.clock, RecorderSettings(museum=museum, seed=seed, live=False))
        ls.nodes.append(recorder)
    await ls.start()
    if recorder is not None:
        recorder.start_recording(mcap)
    total = minutes * 60.0
    bar = ProgressBar(total) if progress else None
    await ls.run_until(total, progress=bar, progress_every=1.0)
    await ls.stop()
    extra = {"recording": recorder.recordings[-1]} if recorder is not None and recorder.recordings else {}
    return {**extra, "museum": museum, "seed": seed, "minutes": minutes, "simulated_s": round(ls.clock.now(), 6),
            "statistics": stats.summary(),
            "nodes": {n.name: n.report() for n in ls.nodes if n is not stats and n is not recorder}}


def _run(args: argparse.Namespace) -> int:
    from shared.museum import MuseumError, load_museum, museum_path

    try:
        load_museum(museum_path(args.museum))
    except MuseumError as e:
        print(f"rhino simulate: {e}", file=sys.stderr)
        return 2
    if not args.minutes > 0:
        print(f"rhino simulate: --minutes: expected a positive number, got {args.minutes}", file=sys.stderr)
        return 2
    t0 = time.monotonic()
    if args.mcap and not args.mcap.endswith(".mcap"):
        print(f"rhino simulate: --mcap: expected a file name ending in .mcap, got {args.mcap}", file=sys.stderr)
        return 2
    result = asyncio.run(simulate(args.museum, args.minutes, args.seed, args.visitors,
                                  progress=not args.quiet, mcap=args.mcap))
    wall = time.monotonic() - t0
    text = json.dumps(result, indent=1, sort_keys=True)
    if args.json:
        Path(args.json).write_text(text + "\n")
    else:
        print(text)
    print(f"simulated {args.minutes:g} min in {wall:.1f} s wall time "
          f"({args.minutes * 60 / wall:.1f}x real time)", file=sys.stderr)
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help="run every node in one process in simulated time, reproducibly")
    p.add_argument("--museum", default="bonn", help="museum name in sim/museums or path to a museum file")
    p.add_argument("--minutes", type=float, default=1.0, help="simulated minutes")
    p.add_argument("--seed", type=int, default=0, help="random seed (same seed, same JSON)")
    p.add_argument("--visitors", type=int, default=None, help="number of visitors (default: the sim's)")
    p.add_argument("--json", default=None, help="write the summary to this file instead of stdout")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--mcap", default=None, help="also record the bus to this MCAP file (Foxglove schemas)")
    p.set_defaults(func=_run)
