"""rhino localize-log: replay a robot log's raw scans and odometry through the localize core in a map (§3.1).

The map is a map_server pair (rhino map-log makes one from a corrected log); the log is a ROS 1 bag or a
CARMEN log whose scans carry raw odometry. The belief starts at a given pose (--start, or --start-from a
corrected log: its first pose, at the raw scan with the same stamp) or uniform (--global), and every scan
goes through odometry_delta / predict / correct / summary, as in the localize node. The most likely pose
after each scan is written as `stamp x y theta` (rhino score-relations reads it).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np


def _pose(text: str) -> tuple[float, float, float]:
    try:
        v = tuple(float(p) for p in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected x,y,theta (metres, radians), got {text!r}") from None
    if len(v) != 3 or not all(math.isfinite(x) for x in v):
        raise argparse.ArgumentTypeError(f"expected three finite numbers x,y,theta, got {text!r}")
    return v  # type: ignore[return-value]


def first_corrected(path: str, time_offset: float) -> tuple[float, tuple[float, float, float]]:
    """(stamp, pose) of the first scan of a corrected log, its stamp moved by `time_offset`."""
    from shared.logs import ScanRecord, read_records

    records, _ = read_records(path)
    for r in records:
        if isinstance(r, ScanRecord) and r.sensor == "laser":
            return r.t + time_offset, r.odom
    raise ValueError(f"{path}: no laser scans with corrected poses")


def _run(args: argparse.Namespace) -> int:
    from services.localize.assets import load_model
    from services.localize.errors import LocalizeError
    from services.localize.realmap import (
        NOMINAL_DT,
        REAL_BEAM_WEIGHT,
        REAL_CONFIG,
        REAL_GRID,
        REAL_MODEL_PATH,
        REAL_MOTION,
        build_occupancy_localizer,
        replay,
        stamps_broken,
    )
    from shared.logs import ScanRecord, read_records
    from shared.mapio import MapFileError, read_map
    from shared.relations import write_track

    def fail(msg: str) -> int:
        print(f"rhino localize-log: {msg}", file=sys.stderr)
        return 2

    def say(msg: str) -> None:
        if not args.quiet:
            print(msg, file=sys.stderr, flush=True)

    args.model = args.model or str(REAL_MODEL_PATH)
    args.beam_weight = REAL_BEAM_WEIGHT if args.beam_weight is None else args.beam_weight
    modes = sum(x is not None and x is not False for x in (args.start, args.start_from, args.global_))
    if modes != 1:
        return fail("expected exactly one of --start x,y,theta, --start-from CORRECTED_LOG or --global")
    if not (0 < args.beam_weight <= 1):
        return fail(f"--beam-weight: expected a number in (0, 1], got {args.beam_weight}")
    t0 = time.monotonic()
    kw = {"beam_angles": args.beam_angles} if not str(args.log).endswith(".bag") else {}
    try:
        occ = read_map(args.map)
        model = load_model(args.model, "laser")
        records, problems = read_records(args.log, **kw)
        start_t, start = (None, args.start)
        if args.start_from:
            start_t, start = first_corrected(args.start_from, args.time_offset)
    except (OSError, ValueError) as e:
        return fail(str(e))
    scans = [r for r in records if isinstance(r, ScanRecord) and r.sensor == "laser"]
    if not scans:
        return fail(f"{args.log}: no laser scans")
    if problems:
        say(f"{args.log}: {len(problems)} problems (malformed records skipped; first: {problems[0]})")
    broken = stamps_broken(np.array([s.t for s in scans]))
    if broken:
        # always said, even with --quiet: the track's stamps will be the log's, useless for scoring
        print(f"rhino localize-log: warning: {args.log}: {broken}; taking the scans in record order, "
              f"{NOMINAL_DT} s apart, without the odometry speed check", file=sys.stderr)
        if start_t is not None:
            return fail("--start-from needs the log's stamps to find the start; use --start x,y,theta")
    else:
        scans.sort(key=lambda r: r.t)
    if start_t is not None:
        ts = np.array([s.t for s in scans])
        k = int(np.argmin(np.abs(ts - start_t)))
        if abs(ts[k] - start_t) > args.match_s:
            return fail(f"--start-from: no scan of {args.log} within {args.match_s} s of the first corrected stamp "
                        f"{start_t:.6f} (nearest {ts[k] - start_t:+.3f} s); check --time-offset")
        scans = scans[k:]
    scans = scans[:args.max_scans] if args.max_scans else scans
    grid = replace(REAL_GRID, resolution=args.resolution, angular_resolution_deg=args.angular_resolution)
    config = replace(REAL_CONFIG, relocalize=not args.no_relocalize)
    home = start[:2] if start is not None else None
    try:
        asm = build_occupancy_localizer(occ, model, grid, config, REAL_MOTION, np.random.default_rng(args.seed),
                                        args.beam_weight, Path(args.cache_dir), home=home)
    except (MapFileError, LocalizeError, ValueError) as e:
        return fail(str(e))
    loc = asm.localizer
    say(f"{len(scans)} scans; state grid {loc.grid.grid.nx} x {loc.grid.grid.ny} x {loc.grid.n_theta} "
        f"({loc.grid.n_states} states) ready in {time.monotonic() - t0:.1f} s; "
        f"{'global localization' if start is None else f'start at {start}'}")
    every = max(1, len(scans) // 20)

    def progress(k: int, ms: float) -> None:
        if (k + 1) % every == 0:
            say(f"  {k + 1}/{len(scans)} scans")

    try:
        rep = replay(loc, scans, start, progress, record_order=bool(broken))
    except LocalizeError as e:
        return fail(str(e))
    header = (f"rhino localize-log {Path(args.log).name} in {Path(args.map).name}; "
              f"{'global' if start is None else 'from ' + ','.join(f'{v:.6f}' for v in start)}")
    if len(rep.stamps) == 0:
        return fail(f"{args.log}: no scan could be incorporated ({rep.rejected} rejected)")
    write_track(args.out, rep.stamps, rep.poses, header)
    say(f"wrote {len(rep.stamps)} poses to {args.out}: {np.median(rep.ms):.2f} ms per scan (median), "
        f"{rep.rejected} scans rejected, {rep.odometry_jumps} odometry jumps, {rep.relocalizations} "
        f"re-localizations, in {time.monotonic() - t0:.1f} s")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("localize-log", help="replay a log's raw scans and odometry through the localizer in a map")
    p.add_argument("log", help="ROS 1 bag (.bag) or CARMEN log (.log, .clf, .gfs, .gz) with raw odometry")
    p.add_argument("--map", required=True, help="map_server YAML (rhino map-log writes one)")
    p.add_argument("--out", required=True, help="track file to write: 'stamp x y theta' per scan")
    p.add_argument("--start", type=_pose, default=None, metavar="X,Y,THETA", help="start pose (m, m, rad)")
    p.add_argument("--start-from", default=None, metavar="CORRECTED_LOG",
                   help="start at the first pose of a corrected log, from the raw scan with its stamp")
    p.add_argument("--time-offset", type=float, default=0.0,
                   help="s added to the corrected log's stamps (Intel: 976052857.337284)")
    p.add_argument("--match-s", type=float, default=0.005, help="s within which --start-from's stamp must match")
    p.add_argument("--global", dest="global_", action="store_true", help="start from a uniform belief")
    p.add_argument("--model", default=None, help="laser model (default: services/localize/models/real_laser.json, "
                   "a SICK LMS fitted on Intel)")
    p.add_argument("--resolution", type=float, default=0.1, help="state grid cell, m (0.1, as realmap.REAL_GRID)")
    p.add_argument("--angular-resolution", type=float, default=2.0, help="heading cell, degrees")
    p.add_argument("--beam-weight", type=float, default=None, help="exponent on each beam's likelihood (0.2)")
    p.add_argument("--no-relocalize", action="store_true", help="never re-inject mass when scans contradict it")
    p.add_argument("--beam-angles", choices=("spread", "step"), default="spread",
                   help="CARMEN FLASER beam convention without PARAMs (see shared/logs.py)")
    p.add_argument("--max-scans", type=int, default=0, help="stop after this many scans (0: all)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--cache-dir", default="var/cache", help="where dist(ξ) tables are cached")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_run)
