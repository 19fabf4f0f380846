"""rhino fit-map-model: fit the laser's P(o | dist) (§3.1.2) in a real building's map from a corrected log.

A SLAM-corrected log gives each scan's pose, so no bootstrapping is needed (compare rhino fit-sensor-model,
which labels the scans by localizing them first): every scan is labelled with the state-grid cell containing
its corrected pose, dist(ξ) is looked up there, and the mixture is fitted by maximum likelihood (EM). The
state grid is the one `rhino localize-log` uses, so the fitted noise covers its discretisation.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np


def _run(args: argparse.Namespace) -> int:
    from services.localize.assets import save_model
    from services.localize.core import LocalizerConfig
    from services.localize.errors import LocalizeError
    from services.localize.realmap import (
        REAL_BEAM_WEIGHT,
        REAL_GRID,
        REAL_MOTION,
        build_occupancy_localizer,
        labelled_pairs,
    )
    from services.localize.sensor_model import fit_beam_model, initial_model
    from shared.logs import ScanRecord, read_records
    from shared.mapio import MapFileError, read_map

    def fail(msg: str) -> int:
        print(f"rhino fit-map-model: {msg}", file=sys.stderr)
        return 2

    if not (math.isfinite(args.max_range) and 1 <= args.max_range <= 100):
        return fail(f"--max-range: expected 1..100 m, got {args.max_range}")
    t0 = time.monotonic()
    try:
        occ = read_map(args.map)
        records, problems = read_records(args.log)
        init = initial_model("laser", args.max_range, args.bin_size)
    except (OSError, ValueError) as e:
        return fail(str(e))
    scans = [r for r in records if isinstance(r, ScanRecord) and r.sensor == "laser"]
    if len(scans) < 20:
        return fail(f"{args.log}: expected at least 20 laser scans with corrected poses, got {len(scans)}")
    scans = scans[::max(1, args.every)]
    grid = replace(REAL_GRID, resolution=args.resolution)
    try:
        asm = build_occupancy_localizer(occ, init, grid, LocalizerConfig(), REAL_MOTION, np.random.default_rng(0),
                                        REAL_BEAM_WEIGHT, Path(args.cache_dir), home=scans[0].odom[:2])
    except (MapFileError, LocalizeError, ValueError) as e:
        return fail(str(e))
    o, d, spread = labelled_pairs(asm.localizer, scans, [s.odom for s in scans])
    if len(o) < 1000:
        return fail(f"{args.log}: only {len(o)} readings at poses inside the map's free space; is it the map's log?")
    model = fit_beam_model(o, d, init, rng=np.random.default_rng(0), spread=spread)
    model = replace(model, info={"fitted": True, "method": "EM at corrected poses (rhino fit-map-model)",
                                 "log": Path(args.log).name, "map": Path(args.map).name, "scans": len(scans),
                                 "pairs": model.info.get("pairs"), "grid_m": grid.resolution,
                                 "grid_deg": grid.angular_resolution_deg,
                                 "mean_log_likelihood": model.info.get("mean_log_likelihood"),
                                 "skipped_lines": len(problems)})
    save_model(model, args.out)
    print(f"{len(scans)} scans, {len(o)} readings: z_hit {model.z_hit:.3f} z_short {model.z_short:.3f} "
          f"z_rand {model.z_rand:.3f} z_max {model.z_max:.3f} sigma {model.sigma0 * 100:.2f} cm + "
          f"{model.sigma1 * 100:.2f} cm/m, lambda {model.lambda_short:.3f}/m; wrote {args.out} "
          f"in {time.monotonic() - t0:.1f} s", file=sys.stderr)
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("fit-map-model", help="fit the laser model P(o | dist) in a map from a corrected log (EM)")
    p.add_argument("map", help="occupancy map (map_server YAML), e.g. from rhino map-log")
    p.add_argument("log", help="log with corrected poses (the map's own, e.g. *-corrected.log.gz)")
    p.add_argument("--out", required=True, help="model file to write (JSON)")
    p.add_argument("--max-range", type=float, default=20.0, help="model range, m; longer readings count as max")
    p.add_argument("--bin-size", type=float, default=0.02, help="range bin of the lookup tables, m")
    p.add_argument("--resolution", type=float, default=0.10, help="state grid cell, m (as for localize-log)")
    p.add_argument("--every", type=int, default=1, help="use every n-th scan")
    p.add_argument("--cache-dir", default="var/cache", help="where dist(ξ) tables are cached")
    p.set_defaults(func=_run)
