"""rhino fit-sensor-model: fit P(o | dist) to a recorded log by maximum likelihood, bootstrapped (§3.1.2).

True positions are hard to come by, so, as the paper does, the log labels itself: localize the whole log
with an approximate model (starting with no idea where the robot is), take the most likely state at
every scan the localizer is sure of as its position label, refit the model by maximum likelihood (EM) on
the (measurement, dist at the labelled state) pairs, and repeat with the refitted model until the
parameters stop changing. The labels are state-grid cells, as in the localizer, so the fitted noise also
covers the grid's discretisation. A log with TRUEPOS lines (record-log --truth) lets each iteration
report how far its labels are from the truth; the truth is never used for fitting.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np


@dataclass
class Labelled:
    """The pairs one localization pass over the log produced."""

    o: np.ndarray
    d: np.ndarray
    spread: np.ndarray
    scans: int
    labelled: int
    label_error: float | None       # mean distance of labels from TRUEPOS, m (None without truth)


def _truth_at(truth: list, t: float) -> tuple[float, float] | None:
    if not truth:
        return None
    ts = np.array([r.t for r in truth])
    i = int(np.searchsorted(ts, t))
    i = min(max(i, 0), len(ts) - 1)
    if abs(ts[i] - t) > 0.2:
        return None
    return truth[i].pose[:2]


def localize_log(loc, sensor: str, scans: list, truth: list, confidence: float, settle: int,
                 every: int) -> Labelled:
    """One pass: localize every scan from a uniform belief; pairs from the confident scans of `sensor`
    (the scans may include another sensor's, which then helps to label)."""
    from services.localize.core import odometry_delta
    from services.localize.errors import InvalidScan, OdometryJump
    from shared.robot import DEFAULT_ROBOT

    loc.reset_global()
    setup = loc.sensors[sensor]
    cm = setup.dist_cm
    os_, ds, ss, errs = [], [], [], []
    prev = None
    labelled = own = 0
    for rec in scans:
        if prev is not None:
            try:
                delta = odometry_delta(prev.odom, rec.odom, rec.t - prev.t, DEFAULT_ROBOT.v_max, DEFAULT_ROBOT.w_max)
                loc.predict(delta, rec.t - prev.t)
            except OdometryJump:
                pass
        prev = rec
        try:
            loc.correct(rec.sensor, rec.ranges, rec.angles, rec.range_max)
        except InvalidScan:
            continue
        if rec.sensor != sensor:
            continue
        own += 1
        if own <= settle or own % every:
            continue
        summary = loc.summary()
        if summary.peak_mass < confidence:
            continue
        s = int(loc.states[int(np.argmax(loc.p))])
        c, k = divmod(s, loc.grid.n_theta)
        dir_idx = setup.dir_index(loc.grid, rec.angles)
        os_.append(np.minimum(rec.ranges.astype(np.float64), setup.model.max_range))
        ds.append(cm[c, dir_idx[k]].astype(np.float64) / 100.0)
        ss.append(setup.spread[c, dir_idx[k]].astype(np.float64))
        labelled += 1
        at = _truth_at(truth, rec.t)
        if at is not None:
            errs.append(math.hypot(summary.cell_pose[0] - at[0], summary.cell_pose[1] - at[1]))
    o = np.concatenate(os_) if os_ else np.zeros(0)
    d = np.concatenate(ds) if ds else np.zeros(0)
    sp = np.concatenate(ss) if ss else np.zeros(0)
    return Labelled(o, d, sp, len(scans), labelled, float(np.mean(errs)) if errs else None)


def fit(log_path: Path, sensor: str, museum: str, out: Path, iterations: int, tol: float, init_path: str | None,
        beam_weight: float, confidence: float, every: int, quiet: bool = False,
        with_laser: str | None = None) -> int:
    from services.localize.assets import GridParams, build_localizer, load_model, save_model, sensor_setup
    from services.localize.core import LocalizerConfig
    from services.localize.errors import ModelError
    from services.localize.motion import MotionModel
    from services.localize.sensor_model import fit_beam_model, initial_model, parameter_change
    from shared.logs import LogReader, ScanRecord, TruthRecord
    from shared.museum import MuseumError, load_museum, museum_path
    from shared.robot import DEFAULT_ROBOT

    def say(msg: str) -> None:
        if not quiet:
            print(msg, file=sys.stderr, flush=True)

    try:
        m = load_museum(museum_path(museum))
    except MuseumError as e:
        print(f"rhino fit-sensor-model: {e}", file=sys.stderr)
        return 2
    if not log_path.is_file():
        print(f"rhino fit-sensor-model: {log_path}: no such log file", file=sys.stderr)
        return 2
    reader = LogReader(log_path)
    scans, truth = [], []
    helpers = ("laser",) if with_laser and sensor != "laser" else ()
    for rec in reader:
        if isinstance(rec, ScanRecord) and (rec.sensor == sensor or rec.sensor in helpers):
            scans.append(rec)
        elif isinstance(rec, TruthRecord):
            truth.append(rec)
    if reader.problems:
        say(f"{log_path.name}: {len(reader.problems)} malformed lines skipped (first: {reader.problems[0]})")
    n_own = sum(1 for r in scans if r.sensor == sensor)
    if n_own < 20:
        print(f"rhino fit-sensor-model: {log_path}: expected at least 20 {sensor} scans, got {n_own}",
              file=sys.stderr)
        return 2
    scans.sort(key=lambda r: r.t)
    max_range = DEFAULT_ROBOT.laser.max_range if sensor == "laser" else DEFAULT_ROBOT.sonar.max_range
    try:
        model = load_model(init_path, sensor) if init_path else initial_model(sensor, max_range)
        models = {sensor: model}
        if helpers:
            models["laser"] = load_model(with_laser, "laser")
    except ModelError as e:
        print(f"rhino fit-sensor-model: {e}", file=sys.stderr)
        return 2
    say(f"{log_path.name}: {n_own} {sensor} scans over {scans[-1].t - scans[0].t:.0f} s"
        f"{f', {len(truth)} true poses (for reporting only)' if truth else ''}"
        f"{f'; labelling with the laser too ({with_laser})' if helpers else ''}")
    t0 = time.monotonic()
    params = GridParams()
    config = LocalizerConfig(filter="distance", relocalize=True)
    asm = build_localizer(m, models, params, config, MotionModel(), np.random.default_rng(1), beam_weight,
                          Path("var") / "cache")
    if helpers:
        loc0 = asm.localizer
        loc0.sensors["laser"] = sensor_setup("laser", models["laser"], 0.2, loc0.grid, asm.layers,
                                             Path("var") / "cache")
    loc = asm.localizer
    say(f"state grid ready in {time.monotonic() - t0:.1f} s ({loc.grid.n_states} states)")
    for it in range(1, iterations + 1):
        t1 = time.monotonic()
        loc.sensors[sensor] = sensor_setup(sensor, model, beam_weight, loc.grid, asm.layers, Path("var") / "cache")
        lab = localize_log(loc, sensor, scans, truth, confidence, settle=5, every=every)
        if len(lab.o) < 1000:
            print(f"rhino fit-sensor-model: iteration {it}: only {lab.labelled} scans localized with confidence "
                  f">= {confidence}; the log may be too short or the initial model too far off", file=sys.stderr)
            return 1
        new = fit_beam_model(lab.o, lab.d, model, rng=np.random.default_rng(0), spread=lab.spread)
        change = parameter_change(model, new)
        err = f", labels {lab.label_error * 100:.1f} cm from the truth" if lab.label_error is not None else ""
        say(f"iteration {it}: {lab.labelled}/{lab.scans} scans labelled{err}; z_hit {new.z_hit:.3f} "
            f"z_short {new.z_short:.3f} z_rand {new.z_rand:.3f} z_max {new.z_max:.3f} sigma {new.sigma0 * 100:.2f} cm "
            f"+ {new.sigma1 * 100:.2f} cm/m lambda {new.lambda_short:.3f}/m; mean log-likelihood "
            f"{new.info['mean_log_likelihood']:.4f}; change {change:.4f} ({time.monotonic() - t1:.1f} s)")
        model = new
        if change < tol:
            break
    model = replace(model, info={"fitted": True, "log": log_path.name, "museum": museum, "iterations": it,
                                 "labelled_with": sensor + ("+laser" if helpers else ""),
                                 "pairs": model.info.get("pairs"), "labelled_scans": lab.labelled,
                                 "mean_log_likelihood": model.info.get("mean_log_likelihood"),
                                 "label_error_m": None if lab.label_error is None else round(lab.label_error, 4),
                                 "converged": change < tol, "beam_weight": beam_weight})
    save_model(model, out)
    say(f"wrote {out}")
    return 0


def _run(args: argparse.Namespace) -> int:
    if args.iterations < 1:
        print("rhino fit-sensor-model: --iterations: expected >= 1", file=sys.stderr)
        return 2
    if not (0 < args.confidence <= 1):
        print("rhino fit-sensor-model: --confidence: expected a probability in (0, 1]", file=sys.stderr)
        return 2
    weight = args.beam_weight if args.beam_weight is not None else (0.2 if args.sensor == "laser" else 1.0)
    return fit(Path(args.log), args.sensor, args.museum, Path(args.out), args.iterations, args.tol, args.init,
               weight, args.confidence, max(1, args.every), args.quiet, args.with_laser)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("fit-sensor-model", help="fit the perceptual model P(o | dist) to a log (EM bootstrapping)")
    p.add_argument("log", help="CARMEN log (rhino record-log writes one)")
    p.add_argument("--sensor", choices=("laser", "sonar"), default="laser")
    p.add_argument("--museum", default="bonn", help="the museum the log was recorded in")
    p.add_argument("--out", required=True, help="model file to write (JSON)")
    p.add_argument("--init", default=None, help="model to start from (default: a wide approximate model)")
    p.add_argument("--iterations", type=int, default=10, help="most label-and-refit rounds")
    p.add_argument("--tol", type=float, default=0.01, help="stop when no parameter changes by more than this")
    p.add_argument("--beam-weight", type=float, default=None, help="likelihood exponent while labelling")
    p.add_argument("--confidence", type=float, default=0.9, help="label scans whose best hypothesis holds this")
    p.add_argument("--every", type=int, default=2, help="use every n-th labelled scan for the fit")
    p.add_argument("--with-laser", default=None, metavar="MODEL",
                   help="(sonar) localize with the laser too, with this laser model, to label positions")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_run)
