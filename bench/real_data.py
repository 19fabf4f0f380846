"""Real robot logs (issue 8): map from the corrected log, localize the raw log in it, score with the SLAM benchmark.

For Intel Research Lab (map from intel-corrected.log.gz, localize intel.orig.bag) and MIT CSAIL (map from
csail-corrected.log.gz, localize mit-csail.clf), all in this one run:

- tracking: the belief starts at the first corrected pose (at the raw scan with the same stamp) and every
  later raw scan and raw odometry step goes through the localize core (realmap.replay: odometry_delta,
  predict, correct, summary); the track is scored against the Kümmerle relations (absolute translational
  and rotational error, mean over every relation). Baseline, same relations: raw odometry alone.
- global localization: a uniform belief at several starts along the log (median over the starts), run for
  WINDOW scans; converged at the first scan from which the estimate stays within 15 cm and 5° of the
  reference to the end of the window. The reference is the tracking run's estimate at the same scan
  (the corrected poses exist only for every ~15th (Intel) or ~5th (CSAIL) raw scan; the tracking track's
  own distance from them is printed); the count against the corrected poses alone is printed too.
- milliseconds per scan: median over every scan of both tracking runs (predict + correct + summary).

Stamps: Intel's corrected stamps are relative (+ 976052857.337284) and printed with 6 significant digits,
so each is matched to the nearest raw scan within 5 ms; CSAIL's corrected stamps are cut to 6 digits, so
the k-th corrected scan takes the stamp of the k-th LASER_READING of csail.corrected.gfs. No scans are
subsampled.

Run from the project root: .venv/bin/python bench/real_data.py [--quick]. Progress on stderr; the last line
of stdout is one JSON object.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from services.localize.assets import load_model  # noqa: E402
from services.localize.core import LocalizerConfig  # noqa: E402
from services.localize.realmap import (  # noqa: E402
    REAL_BEAM_WEIGHT,
    REAL_GRID,
    REAL_MODEL_PATH,
    REAL_MOTION,
    build_occupancy_localizer,
    replay,
)
from services.map.logmap import LogMapParams, map_from_scans  # noqa: E402
from shared.logs import ScanRecord, read_records  # noqa: E402
from shared.relations import read_relations, score_relations  # noqa: E402

DATA = Path(os.environ.get("RHINO_REAL_DATA", Path(__file__).resolve().parents[2] / "shared" / "data" / "real"))
INTEL_OFFSET = 976052857.337284
MATCH_S = 0.005
POS_OK, ANG_OK = 0.15, math.radians(5.0)
WINDOW = 150
STARTS = 3


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


@dataclass
class Dataset:
    name: str
    corrected: list[ScanRecord]       # scans at their corrected poses (map + start + reference)
    corrected_t: np.ndarray           # their absolute stamps
    raw: list[ScanRecord]             # raw scans with raw odometry, by stamp
    relations: np.ndarray


def _scans(path: Path) -> list[ScanRecord]:
    records, problems = read_records(path)
    if problems:
        log(f"{path.name}: {len(problems)} malformed records skipped")
    return sorted((r for r in records if isinstance(r, ScanRecord) and r.sensor == "laser"), key=lambda r: r.t)


def load_intel() -> Dataset:
    d = DATA / "intel"
    corrected = _scans(d / "intel-corrected.log.gz")
    raw = _scans(d / "intel.orig.bag")
    return Dataset("intel", corrected, np.array([s.t for s in corrected]) + INTEL_OFFSET, raw,
                   read_relations(d / "intel.relations"))


def load_csail() -> Dataset:
    d = DATA / "mit-csail"
    corrected = _scans(d / "csail-corrected.log.gz")
    gfs = _scans(d / "csail.corrected.gfs")
    if len(gfs) != len(corrected):
        raise SystemExit(f"csail: {len(corrected)} corrected scans but {len(gfs)} LASER_READINGs")
    raw = _scans(d / "mit-csail.clf")
    return Dataset("csail", corrected, np.array([s.t for s in gfs]), raw, read_relations(d / "mit-csail.relations"))


def match(raw_t: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index of the nearest raw scan to each stamp, and whether it is within MATCH_S."""
    i = np.clip(np.searchsorted(raw_t, t), 1, len(raw_t) - 1)
    i = np.where(np.abs(raw_t[i - 1] - t) <= np.abs(raw_t[i] - t), i - 1, i)
    return i, np.abs(raw_t[i] - t) <= MATCH_S


def pose_errors(est: np.ndarray, ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return (np.hypot(est[:, 0] - ref[:, 0], est[:, 1] - ref[:, 1]),
            np.abs((est[:, 2] - ref[:, 2] + math.pi) % (2 * math.pi) - math.pi))


def scans_to_converge(ok: np.ndarray) -> int | None:
    """1 + the index of the first scan from which every later one is ok (None if the last one is not)."""
    if len(ok) == 0 or not ok[-1]:
        return None
    bad = np.flatnonzero(~ok)
    return 1 if len(bad) == 0 else int(bad[-1]) + 2


def run(ds: Dataset, model, quick: bool) -> dict:
    t0 = time.perf_counter()
    occ = map_from_scans(ds.corrected, LogMapParams(resolution=0.05))
    log(f"{ds.name}: map {occ.grid.nx} x {occ.grid.ny} at 5 cm from {len(ds.corrected)} corrected scans "
        f"in {time.perf_counter() - t0:.1f} s")
    raw_t = np.array([s.t for s in ds.raw])
    idx, ok = match(raw_t, ds.corrected_t)
    log(f"{ds.name}: {int(ok.sum())}/{len(ok)} corrected scans matched to raw scans within {MATCH_S * 1000:g} ms")
    i0 = int(idx[np.argmax(ok)])
    start = ds.corrected[int(np.argmax(ok))].odom
    scans = ds.raw[i0:]
    if quick:
        scans = scans[:1500]
    t1 = time.perf_counter()
    asm = build_occupancy_localizer(occ, model, REAL_GRID, LocalizerConfig(), REAL_MOTION, np.random.default_rng(0),
                                    REAL_BEAM_WEIGHT, Path("var") / "cache", home=start[:2])
    loc = asm.localizer
    log(f"{ds.name}: state grid {loc.grid.grid.nx} x {loc.grid.grid.ny} x {loc.grid.n_theta} = {loc.grid.n_states} "
        f"states, ready in {time.perf_counter() - t1:.1f} s; tracking {len(scans)} raw scans from {start}")
    every = max(1, len(scans) // 10)
    t1 = time.perf_counter()
    rep = replay(loc, scans, start, lambda k, ms: (k + 1) % every == 0 and log(f"  {k + 1}/{len(scans)} scans"))
    sc = score_relations(rep.stamps, rep.poses, ds.relations)
    odo = score_relations(np.array([s.t for s in scans]), np.array([s.odom for s in scans]), ds.relations)
    log(f"{ds.name}: tracking in {time.perf_counter() - t1:.1f} s, {np.median(rep.ms):.2f} ms per scan (median, "
        f"mean {np.mean(rep.ms):.2f}), {rep.relocalizations} re-localizations, {rep.odometry_jumps} odometry jumps; "
        f"relations {sc.n}/{len(ds.relations)}: {sc.trans_abs[0]:.4f} ± {sc.trans_abs[1]:.4f} m, "
        f"{sc.rot_abs[0]:.3f} ± {sc.rot_abs[1]:.3f} deg (raw odometry: {odo.trans_abs[0]:.4f} m, "
        f"{odo.rot_abs[0]:.3f} deg)")
    # the tracking estimate against the corrected poses at the matched scans
    track_at = {round(t, 6): p for t, p in zip(rep.stamps, rep.poses, strict=True)}
    ref_t = raw_t[idx[ok]]
    have = np.array([round(t, 6) in track_at for t in ref_t])
    est = np.array([track_at[round(t, 6)] for t in ref_t[have]])
    cor = np.array([ds.corrected[k].odom for k in np.flatnonzero(ok)[have]])
    e_xy, e_th = pose_errors(est, cor)
    log(f"{ds.name}: tracking vs the {len(cor)} corrected poses: median {np.median(e_xy) * 100:.1f} cm / "
        f"{math.degrees(np.median(e_th)):.2f} deg, {int((e_xy > POS_OK).sum())} beyond 15 cm")
    # global localization from several starts along the log
    ref = {round(t, 6): p for t, p in zip(rep.stamps, rep.poses, strict=True)}
    counts, counts_corr = [], []
    n_starts = 1 if quick else STARTS
    for j in range(n_starts):
        g0 = int(j * (len(scans) - WINDOW) / max(1, n_starts))
        window = scans[g0:g0 + WINDOW]
        t1 = time.perf_counter()
        grep = replay(loc, window, None)
        refp = np.array([ref.get(round(t, 6), (np.nan, np.nan, np.nan)) for t in grep.stamps])
        e_xy, e_th = pose_errors(grep.poses, refp)
        n = scans_to_converge((e_xy <= POS_OK) & (e_th <= ANG_OK))
        counts.append(n if n is not None else WINDOW + 1)
        # the same against the corrected poses only (sparser)
        cix = {round(raw_t[i], 6): k for k, i in enumerate(idx) if ok[k]}
        hit = [(m, cix[round(t, 6)]) for m, t in enumerate(grep.stamps) if round(t, 6) in cix]
        if hit:
            cp = np.array([ds.corrected[k].odom for _, k in hit])
            ce_xy, ce_th = pose_errors(grep.poses[[m for m, _ in hit]], cp)
            okc = (ce_xy <= POS_OK) & (ce_th <= ANG_OK)
            first = scans_to_converge(okc)
            counts_corr.append(None if first is None else hit[first - 1][0] + 1)
        log(f"{ds.name}: global from raw scan {i0 + g0}: converged after {n} scans (corrected poses: "
            f"{counts_corr[-1] if counts_corr else None}), {np.median(grep.ms):.1f} ms per scan median, "
            f"{time.perf_counter() - t1:.1f} s")
    del asm, loc
    gc.collect()
    return {"trans": sc.trans_abs[0], "rot": sc.rot_abs[0], "ms": rep.ms, "global": float(np.median(counts)),
            "odo_trans": odo.trans_abs[0], "odo_rot": odo.rot_abs[0], "relations": sc.n}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="1500 scans per dataset, one global start")
    args = ap.parse_args()
    model = load_model(REAL_MODEL_PATH, "laser")
    t0 = time.perf_counter()
    out = {}
    for name, loader in (("intel", load_intel), ("csail", load_csail)):
        ds = loader()
        log(f"{name}: {len(ds.corrected)} corrected scans, {len(ds.raw)} raw scans, {len(ds.relations)} relations")
        out[name] = run(ds, model, args.quick)
        del ds
        gc.collect()
    ms = np.concatenate([out["intel"]["ms"], out["csail"]["ms"]])
    log(f"baseline (raw odometry on the same relations): intel {out['intel']['odo_trans']:.4f} m / "
        f"{out['intel']['odo_rot']:.3f} deg, csail {out['csail']['odo_trans']:.4f} m / "
        f"{out['csail']['odo_rot']:.3f} deg; published (Cartographer / graph mapping): intel 0.0229 / 0.031 m, "
        "csail 0.0319 / 0.004 m")
    log(f"total {time.perf_counter() - t0:.0f} s{' (--quick: a subset, not the benchmark)' if args.quick else ''}")
    print(json.dumps({"baseline_odometry": {k: {"trans_err_m": round(out[k]["odo_trans"], 4),
                                                "rot_err_deg": round(out[k]["odo_rot"], 3)} for k in out},
                      "relations_scored": {k: out[k]["relations"] for k in out}, "subsampled": False,
                      "quick": args.quick}))
    print(json.dumps({"intel_trans_err_m": round(out["intel"]["trans"], 4),
                      "intel_rot_err_deg": round(out["intel"]["rot"], 3),
                      "csail_trans_err_m": round(out["csail"]["trans"], 4),
                      "csail_rot_err_deg": round(out["csail"]["rot"], 3),
                      "intel_global_scans_to_converge": out["intel"]["global"],
                      "csail_global_scans_to_converge": out["csail"]["global"],
                      "ms_per_scan_p50": round(float(np.median(ms)), 3)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
