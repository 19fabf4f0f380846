"""Real robot logs (issues 8, 16): map from the corrected log, localize the raw log in it, score (SLAM benchmark).

For Intel Research Lab (map from intel-corrected.log.gz, localize intel.orig.bag) and MIT CSAIL (map from
csail-corrected.log.gz, localize mit-csail.clf), all in this one run, on the 5 cm / 2° grid (REAL_GRID):

- the laser model is fitted by EM at each log's corrected poses in its own map (rhino fit-map-model);
- tracking: the belief starts at the first corrected pose (at the raw scan with the same stamp) and every
  later raw scan and raw odometry step goes through the localize core (realmap.replay: odometry_delta,
  predict, correct, summary); the track is scored against the Kümmerle relations (absolute translational
  and rotational error, mean over every relation), once with the log's own model and once with the model
  fitted on the other log (cross-fitted). Baseline, same relations: raw odometry alone (in the JSON);
- global localization against the ground truth: a uniform belief at --starts random scans of each log,
  WINDOW scans each; the number of scans until the estimate is within 0.3 m / 10° of the corrected poses
  and stays there (the median and the 90th percentile over the starts; WINDOW + 1 if never);
- milliseconds per scan: median over every scan of both own-model tracking runs, and the longest single
  update of all four tracking runs and of every global run (a re-localization and each global start's first
  update included); on stderr also a sparse replay (every 5th scan, about a metre apart). The JSON's figures
  are CPU time (time.process_time, every thread of the process): the work of an update. Wall time, on
  stderr beside them, is what the machine's load leaves of it (2 cores shared at a load of 15: ~10x).

Stamps: Intel's corrected stamps are relative (+ 976052857.337284) and printed with 6 significant digits,
so each is matched to the nearest raw scan within 5 ms; CSAIL's corrected stamps are cut to 6 digits, so
the k-th corrected scan takes the stamp of the k-th LASER_READING of csail.corrected.gfs. Each match is then
moved to the neighbouring raw scan (within 3) whose ranges equal the corrected scan's (by_ranges: Intel's
raw scans come in bursts stamped milliseconds apart). No scans are subsampled.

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

from services.localize import kernels  # noqa: E402
from services.localize.assets import load_model  # noqa: E402
from services.localize.realmap import (  # noqa: E402
    REAL_BEAM_WEIGHT,
    REAL_CONFIG,
    REAL_GRID,
    REAL_MODEL_PATH,
    REAL_MOTION,
    build_occupancy_localizer,
    labelled_pairs,
    replay,
)
from services.localize.sensor_model import BeamModel, fit_beam_model, initial_model  # noqa: E402
from services.map.logmap import LogMapParams, map_from_scans  # noqa: E402
from shared.logs import ScanRecord, read_records  # noqa: E402
from shared.relations import read_relations, score_relations  # noqa: E402

DATA = Path(os.environ.get("RHINO_REAL_DATA", Path(__file__).resolve().parents[2] / "shared" / "data" / "real"))
INTEL_OFFSET = 976052857.337284
MATCH_S = 0.005
GLOBAL_POS, GLOBAL_ANG = 0.3, math.radians(10.0)
WINDOW = 150
WARM = 3                    # scans of each warm-up replay (not measured)
TRUTH_NEAR, TRUTH_BETTER, TRUTH_TURN = 0.1, 0.15, 20   # m, fraction of endpoints, degrees (truth_outlier)
CACHE = Path("var") / "cache"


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


def by_ranges(raw: list[ScanRecord], corrected: list[ScanRecord], idx: np.ndarray, ok: np.ndarray,
              reach: int = 3) -> np.ndarray:
    """The stamp matches refined by the readings: each corrected scan's raw scan is the one within `reach`
    of its stamp match whose ranges are closest to its own (identical in these logs). Intel's raw scans
    come in bursts stamped within milliseconds of each other, so the nearest stamp is the wrong scan for
    174 of its 910 corrected ones (up to 3 scans off, ranges 0.75 m apart at the median)."""
    out = idx.copy()
    for k in np.flatnonzero(ok):
        cr = np.asarray(corrected[k].ranges)
        best, pick = math.inf, int(idx[k])
        for i in range(max(0, int(idx[k]) - reach), min(len(raw), int(idx[k]) + reach + 1)):
            r = np.asarray(raw[i].ranges)
            if r.shape == cr.shape:
                e = float(np.median(np.abs(r - cr))) + 1e-6 * abs(i - int(idx[k]))
                if e < best:
                    best, pick = e, i
        out[k] = pick
    return out


def pose_errors(est: np.ndarray, ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return (np.hypot(est[:, 0] - ref[:, 0], est[:, 1] - ref[:, 1]),
            np.abs((est[:, 2] - ref[:, 2] + math.pi) % (2 * math.pi) - math.pi))


def scans_to_converge(ok: np.ndarray) -> int | None:
    """1 + the index of the first scan from which every later one is ok (None if the last one is not)."""
    if len(ok) == 0 or not ok[-1]:
        return None
    bad = np.flatnonzero(~ok)
    return 1 if len(bad) == 0 else int(bad[-1]) + 2


def fit_model(ds: Dataset, occ, base) -> BeamModel:
    """The laser model fitted by EM at the corrected poses of this log, in its own map (fit-map-model)."""
    init = initial_model("laser", base.max_range, base.bin_size)
    asm = build_occupancy_localizer(occ, init, REAL_GRID, REAL_CONFIG, REAL_MOTION, np.random.default_rng(0),
                                    REAL_BEAM_WEIGHT, CACHE, home=ds.corrected[0].odom[:2])
    scans = ds.corrected[::2]
    o, d, spread = labelled_pairs(asm.localizer, scans, [s.odom for s in scans])
    del asm
    gc.collect()
    return fit_beam_model(o, d, init, rng=np.random.default_rng(0), spread=spread)


def warm_up(occ, model: BeamModel, scans: list[ScanRecord], start) -> None:
    """Not measured: WARM scans tracked from `start` and WARM from a uniform belief on a throwaway localizer of
    the same map and model (nothing shared with the measured run), so the numba kernels' one-time load from
    their on-disk cache, a process start's cost, is not counted as an update (as in global_vs_truth)."""
    asm = build_occupancy_localizer(occ, model, REAL_GRID, REAL_CONFIG, REAL_MOTION, np.random.default_rng(0),
                                    REAL_BEAM_WEIGHT, CACHE, home=start[:2])
    c0 = time.process_time()
    first = replay(asm.localizer, scans[:WARM], start).cpu_ms
    replay(asm.localizer, scans[:WARM], None)
    log(f"  warm-up (not measured): {2 * WARM} updates in {(time.process_time() - c0) * 1000:.0f} ms CPU, "
        f"the first {first[0]:.1f} ms")
    del asm
    gc.collect()


def track(ds: Dataset, occ, model: BeamModel, scans: list[ScanRecord], start, label: str):
    """Tracking from the first corrected pose: (replay, relation score)."""
    warm_up(occ, model, scans, start)
    t1 = time.perf_counter()
    asm = build_occupancy_localizer(occ, model, REAL_GRID, REAL_CONFIG, REAL_MOTION, np.random.default_rng(0),
                                    REAL_BEAM_WEIGHT, CACHE, home=start[:2])
    loc = asm.localizer
    log(f"{ds.name} ({label}): state grid {loc.grid.grid.nx} x {loc.grid.grid.ny} x {loc.grid.n_theta} = "
        f"{loc.grid.n_states} states, ready in {time.perf_counter() - t1:.1f} s; tracking {len(scans)} raw scans")
    every = max(1, len(scans) // 5)
    t1 = time.perf_counter()
    rep = replay(loc, scans, start, lambda k, ms: (k + 1) % every == 0 and log(f"  {k + 1}/{len(scans)} scans"))
    sc = score_relations(rep.stamps, rep.poses, ds.relations)
    log(f"{ds.name} ({label}): tracking in {time.perf_counter() - t1:.1f} s, {np.median(rep.cpu_ms):.2f} ms CPU per "
        f"scan (median; max {rep.cpu_ms.max():.1f}; wall {np.median(rep.ms):.2f}, max {rep.ms.max():.1f}), "
        f"{rep.relocalizations} re-localizations, {rep.odometry_jumps} odometry "
        f"jumps; relations {sc.n}/{len(ds.relations)}: {sc.trans_abs[0]:.4f} ± {sc.trans_abs[1]:.4f} m, "
        f"{sc.rot_abs[0]:.3f} ± {sc.rot_abs[1]:.3f} deg; longest update: scan {int(np.argmax(rep.cpu_ms))} "
        f"(CPU), scan {int(np.argmax(rep.ms))} (wall)")
    return rep, sc, asm


def _fit(setup, lx, ly, x, y, th) -> float:
    """The fraction of endpoints (sensor frame lx, ly) from laser pose (x, y, th) within TRUTH_NEAR of a solid."""
    fg = setup.distance_grid
    ex, ey = x + math.cos(th) * lx - math.sin(th) * ly, y + math.sin(th) * lx + math.cos(th) * ly
    ix, iy = fg.world_to_cell(ex, ey)
    inside = fg.contains_cell(ix, iy)
    d = np.full(len(ex), np.inf)
    d[inside] = setup.distance[iy[inside], ix[inside]]
    return float(np.mean(d <= TRUTH_NEAR))


def truth_outlier(setup, scan: ScanRecord) -> bool:
    """A corrected pose is no reference where its own scan fits the map built from the corrected scans
    clearly better (TRUTH_BETTER more of its endpoints within TRUTH_NEAR of a solid) at a pose beyond the
    convergence tolerance: scan_match as the localizer runs it, from the corrected pose turned by up to
    ±TRUTH_TURN. In CSAIL's fast turns some corrected headings are 11-20° off (raw 1672: half its endpoints
    within 10 cm at the corrected pose, 92 % 20° from it; at the other corrected poses 97-100 %)."""
    r, a = np.asarray(scan.ranges, dtype=np.float64), np.asarray(scan.angles, dtype=np.float64)
    u = (r > 0) & (r < scan.range_max - 0.01)
    if int(u.sum()) < 10 or setup.distance is None:
        return False
    x, y, th = scan.odom
    mx, my = scan.laser[0], scan.laser[1]
    px, py = x + math.cos(th) * mx - math.sin(th) * my, y + math.sin(th) * mx + math.cos(th) * my
    lx, ly = r[u] * np.cos(a[u]), r[u] * np.sin(a[u])
    here = _fit(setup, lx, ly, px, py, th)
    fg = setup.distance_grid
    out = np.empty(5)
    for turn in np.radians(np.arange(-TRUTH_TURN, TRUTH_TURN + 1, 5)):
        kernels.scan_match(setup.distance, fg.origin_x, fg.origin_y, fg.resolution, lx, ly, px, py, th + turn,
                           REAL_CONFIG.scan_match_huber, REAL_CONFIG.scan_match_cutoff, REAL_CONFIG.scan_match_iters,
                           out)
        if not np.all(np.isfinite(out[:3])):
            continue
        far = math.hypot(out[0] - px, out[1] - py) > GLOBAL_POS or \
            abs((out[2] - th + math.pi) % (2 * math.pi) - math.pi) > GLOBAL_ANG
        if far and _fit(setup, lx, ly, out[0], out[1], out[2]) >= here + TRUTH_BETTER:
            return True
    return False


def global_vs_truth(ds: Dataset, loc, scans: list[ScanRecord], starts: int,
                    rng: np.random.Generator) -> tuple[list[int], list[float], list[float]]:
    """From `starts` random scans: a uniform belief, WINDOW scans; the number of scans until the estimate is
    within GLOBAL_POS / GLOBAL_ANG of the next corrected pose and stays there (WINDOW + 1: never)."""
    st = np.array([s.t for s in scans])
    idx, ok = match(st, ds.corrected_t)
    idx = by_ranges(scans, ds.corrected, idx, ok)
    setup = loc.sensors["laser"]
    good = ok & ~np.array([truth_outlier(setup, c) for c in ds.corrected])
    left = sorted(idx[ok & ~good].tolist())
    log(f"{ds.name}: {len(left)} of {int(ok.sum())} corrected poses left out of the global checks: their own scan "
        f"fits the map built from them {TRUTH_BETTER:.0%} better beyond the tolerance (raw scans {left})")
    truth_at = {int(i): ds.corrected[k].odom for k, i in enumerate(idx) if good[k]}
    counts, ms, wall = [], [], []
    # not measured: the global search's numba kernels load from their on-disk cache on first use (a process
    # start's cost: 120-380 ms CPU in the first window otherwise), as the tracking runs' kernels did before
    replay(loc, scans[:3], None)
    for g0 in sorted(rng.integers(0, max(1, len(scans) - WINDOW), starts).tolist()):
        window = scans[g0:g0 + WINDOW]
        rep = replay(loc, window, None)
        checks = []
        at = np.searchsorted(st[g0:g0 + WINDOW], rep.stamps) + g0   # each pose's raw scan (stamps are sorted)
        for m, k in enumerate(at.tolist()):
            if k in truth_at:
                c = truth_at[k]
                e = rep.poses[m]
                checks.append((m, math.hypot(e[0] - c[0], e[1] - c[1]) <= GLOBAL_POS
                               and abs((e[2] - c[2] + math.pi) % (2 * math.pi) - math.pi) <= GLOBAL_ANG))
        oks = np.array([c[1] for c in checks], dtype=bool)
        first = scans_to_converge(oks)
        n = WINDOW + 1 if first is None else checks[first - 1][0] + 1
        counts.append(n)
        ms.append(float(rep.cpu_ms.max()))
        wall.append(float(rep.ms.max()))
        log(f"{ds.name}: global from raw scan {g0}: within {GLOBAL_POS} m / {math.degrees(GLOBAL_ANG):.0f} deg of "
            f"the corrected poses, staying, after {n} scans ({len(checks)} corrected poses in the window); CPU: "
            f"first (global) update {rep.cpu_ms[0]:.0f} ms, longest {rep.cpu_ms.max():.0f} ms, median "
            f"{np.median(rep.cpu_ms[1:]):.1f} ms (wall: first {rep.ms[0]:.0f}, longest {rep.ms.max():.0f})")
    return counts, ms, wall


def run(ds: Dataset, models: dict[str, BeamModel], quick: bool, starts: int) -> dict:
    t0 = time.perf_counter()
    occ = map_from_scans(ds.corrected, LogMapParams(resolution=0.05))
    log(f"{ds.name}: map {occ.grid.nx} x {occ.grid.ny} at 5 cm from {len(ds.corrected)} corrected scans "
        f"in {time.perf_counter() - t0:.1f} s")
    raw_t = np.array([s.t for s in ds.raw])
    idx, ok = match(raw_t, ds.corrected_t)
    stamp_idx = idx
    idx = by_ranges(ds.raw, ds.corrected, idx, ok)
    log(f"{ds.name}: {int(ok.sum())}/{len(ok)} corrected scans matched to raw scans within {MATCH_S * 1000:g} ms, "
        f"{int((idx != stamp_idx)[ok].sum())} of them moved to a neighbour with their ranges")
    i0 = int(idx[np.argmax(ok)])
    start = ds.corrected[int(np.argmax(ok))].odom
    scans = ds.raw[i0:]
    if quick:
        scans = scans[:1500]
    own, other = models[ds.name], models["csail" if ds.name == "intel" else "intel"]
    rep_x, sc_x, asm = track(ds, occ, other, scans, start, "cross-fitted model")
    del asm
    gc.collect()
    rep, sc, asm = track(ds, occ, own, scans, start, "own model")
    odo = score_relations(np.array([s.t for s in scans]), np.array([s.odom for s in scans]), ds.relations)
    log(f"{ds.name}: raw odometry on the same relations: {odo.trans_abs[0]:.4f} m, {odo.rot_abs[0]:.3f} deg")
    # sparse: every 5th scan (about a metre apart where the robot drives)
    sparse = scans[:3000:5]
    moved = np.hypot(*np.diff(np.array([s.odom for s in sparse])[:, :2], axis=0).T)
    srep = replay(asm.localizer, sparse, start)
    log(f"{ds.name}: every 5th scan ({len(sparse)}, median {np.median(moved):.2f} m, max {moved.max():.2f} m apart): "
        f"{np.median(srep.cpu_ms):.2f} ms CPU per scan median, max {srep.cpu_ms.max():.1f} ms (wall "
        f"{np.median(srep.ms):.2f}, max {srep.ms.max():.1f})")
    counts, gms, gwall = global_vs_truth(ds, asm.localizer, scans, 2 if quick else starts,
                                  np.random.default_rng(7))
    del asm
    gc.collect()
    return {"trans": sc.trans_abs[0], "rot": sc.rot_abs[0], "ms": rep.cpu_ms, "trans_x": sc_x.trans_abs[0],
            "rot_x": sc_x.rot_abs[0], "ms_x": rep_x.cpu_ms, "wall": np.concatenate([rep.ms, rep_x.ms]),
            "wall_own": rep.ms, "wall_x": rep_x.ms,
            "global_p90": float(np.percentile(counts, 90)),
            "global_median": float(np.median(counts)), "global_first_ms": gms, "global_wall_ms": gwall,
            "odo_trans": odo.trans_abs[0],
            "odo_rot": odo.rot_abs[0], "relations": sc.n}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="1500 scans per dataset, two global starts")
    ap.add_argument("--starts", type=int, default=10, help="random global-localization starts per log")
    args = ap.parse_args()
    base = load_model(REAL_MODEL_PATH, "laser")
    t0 = time.perf_counter()
    data = {"intel": load_intel(), "csail": load_csail()}
    models = {}
    for name, ds in data.items():
        log(f"{name}: {len(ds.corrected)} corrected scans, {len(ds.raw)} raw scans, {len(ds.relations)} relations")
        occ = map_from_scans(ds.corrected, LogMapParams(resolution=0.05))
        models[name] = fit_model(ds, occ, base)
        m = models[name]
        log(f"{name}: laser model fitted at the corrected poses: z_hit {m.z_hit:.3f} z_short {m.z_short:.3f} "
            f"z_rand {m.z_rand:.3f} z_max {m.z_max:.3f} sigma {m.sigma0 * 100:.2f} cm + {m.sigma1 * 100:.2f} cm/m")
    # the logs in memory are millions of tracked objects: a full (generation 2) collection then takes tens of
    # milliseconds and lands inside whichever update triggers it; the harness's objects are not the localizer's
    # work, so they are frozen out of the collector (gc.freeze), and the collections that remain are timed
    c0 = time.process_time()
    gc.collect()
    full_ms = (time.process_time() - c0) * 1000.0
    gc.freeze()
    c0 = time.process_time()
    gc.collect()
    log(f"a full collection: {full_ms:.1f} ms CPU with the logs tracked, {(time.process_time() - c0) * 1000.0:.1f} ms "
        f"with them frozen (gc.freeze)")
    gen2: list[float] = []
    gc_t0 = [0.0]

    def on_gc(phase: str, info: dict) -> None:
        if info.get("generation") == 2:
            if phase == "start":
                gc_t0[0] = time.process_time()
            else:
                gen2.append((time.process_time() - gc_t0[0]) * 1000.0)

    gc.callbacks.append(on_gc)
    out = {}
    for name, ds in data.items():
        out[name] = run(ds, models, args.quick, args.starts)
        gc.collect()
    ms = np.concatenate([out["intel"]["ms"], out["csail"]["ms"]])
    ms_all = np.concatenate([ms, out["intel"]["ms_x"], out["csail"]["ms_x"], out["intel"]["global_first_ms"],
                             out["csail"]["global_first_ms"]])
    wall = np.concatenate([out["intel"]["wall"], out["csail"]["wall"]])
    wall_all = np.concatenate([wall, out["intel"]["global_wall_ms"], out["csail"]["global_wall_ms"]])
    log(f"CPU per scan: median {np.median(ms):.2f} ms, longest update {ms_all.max():.1f} ms; wall: tracking median "
        f"{np.median(wall):.2f} ms, longest tracking update {wall.max():.1f} ms, longest update of all runs "
        f"{wall_all.max():.1f} ms (load {os.getloadavg()[0]:.1f})")
    gc.callbacks.remove(on_gc)
    log(f"full collections during the runs (the explicit ones between runs included): {len(gen2)}, longest "
        f"{max(gen2, default=0.0):.1f} ms CPU")
    for k in out:
        o = out[k]
        log(f"{k}: longest update, CPU / wall: tracking {o['ms'].max():.1f} / {o['wall_own'].max():.1f} ms (own "
            f"model), {o['ms_x'].max():.1f} / {o['wall_x'].max():.1f} ms (cross-fitted); global runs "
            f"{max(o['global_first_ms']):.1f} / {max(o['global_wall_ms']):.1f} ms")
    for k in out:
        log(f"{k}: own model {out[k]['trans']:.4f} m / {out[k]['rot']:.3f} deg, cross-fitted "
            f"{out[k]['trans_x']:.4f} m / {out[k]['rot_x']:.3f} deg ({out[k]['trans_x'] / out[k]['trans']:.2f}x); "
            f"raw odometry {out[k]['odo_trans']:.4f} m / {out[k]['odo_rot']:.3f} deg; global median "
            f"{out[k]['global_median']:.0f}, p90 {out[k]['global_p90']:.0f} scans, longest update of a global run "
            f"(median) {np.median(out[k]['global_first_ms']):.0f} ms CPU")
    log("published (Cartographer / graph mapping): intel 0.0229 / 0.031 m, csail 0.0319 / 0.004 m")
    log(f"total {time.perf_counter() - t0:.0f} s{' (--quick: a subset, not the benchmark)' if args.quick else ''}")
    print(json.dumps({"intel_trans_err_m": round(out["intel"]["trans"], 4),
                      "intel_rot_err_deg": round(out["intel"]["rot"], 3),
                      "csail_trans_err_m": round(out["csail"]["trans"], 4),
                      "csail_rot_err_deg": round(out["csail"]["rot"], 3),
                      "intel_global_scans_to_converge": out["intel"]["global_median"],
                      "csail_global_scans_to_converge": out["csail"]["global_median"],
                      "ms_per_scan_p50": round(float(np.median(ms)), 3),
                      "intel_global_scans_p90_vs_truth": out["intel"]["global_p90"],
                      "csail_global_scans_p90_vs_truth": out["csail"]["global_p90"],
                      "intel_trans_err_m_crossfit": round(out["intel"]["trans_x"], 4),
                      "csail_trans_err_m_crossfit": round(out["csail"]["trans_x"], 4),
                      "update_ms_max": round(float(ms_all.max()), 1),
                      "baseline_odometry": {k: {"trans_err_m": round(out[k]["odo_trans"], 4),
                                                "rot_err_deg": round(out[k]["odo_rot"], 3)} for k in out}}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
