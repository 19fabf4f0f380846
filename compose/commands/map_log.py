"""rhino map-log: an occupancy map from a log with corrected poses, written as PGM + YAML."""

from __future__ import annotations

import argparse
import sys
import time


def _run(args: argparse.Namespace) -> int:
    from services.map.logmap import LogMapParams, map_from_scans
    from shared.logs import read_records
    from shared.mapio import write_map

    if not args.resolution > 0:
        print(f"rhino map-log: --resolution: expected a positive number, got {args.resolution}", file=sys.stderr)
        return 2
    t0 = time.monotonic()
    try:
        kw = {"beam_angles": args.beam_angles} if not str(args.log).endswith(".bag") else {}
        records, problems = read_records(args.log, **kw)
    except (OSError, ValueError) as e:
        print(f"rhino map-log: {e}", file=sys.stderr)
        return 2
    scans = [r for r in records if getattr(r, "sensor", "") == "laser"]
    if not scans:
        print(f"rhino map-log: {args.log}: no laser scans in the log", file=sys.stderr)
        return 2
    print(f"{len(scans)} scans read ({len(problems)} malformed lines skipped) in {time.monotonic() - t0:.1f} s",
          file=sys.stderr)
    params = LogMapParams(resolution=args.resolution, max_beam=args.max_beam, no_return=args.no_return)
    m = map_from_scans(scans, params)
    pgm, yaml = write_map(args.out, m)
    known = int((~m.unknown).sum())
    print(f"map {m.grid.nx} x {m.grid.ny} cells at {m.grid.resolution} m, {known} observed "
          f"({int(m.occupied.sum())} occupied), in {time.monotonic() - t0:.1f} s: {yaml}, {pgm}", file=sys.stderr)
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("map-log", help="occupancy map (PGM + YAML) from a log with corrected poses")
    p.add_argument("log", help="CARMEN log (.log, .clf, .gz) or ROS 1 bag (.bag)")
    p.add_argument("--resolution", type=float, default=0.05, help="cell size, m (default 0.05)")
    p.add_argument("--max-beam", type=float, default=30.0, help="use beams up to this length, m")
    p.add_argument("--no-return", type=float, default=80.0, help="readings at or beyond this are no return, m")
    p.add_argument("--out", required=True, help="output map: NAME.yaml (and NAME.pgm beside it)")
    p.add_argument("--beam-angles", choices=("spread", "step"), default="spread",
                   help="CARMEN FLASER beam convention without PARAMs (see shared/logs.py)")
    p.set_defaults(func=_run)
