"""Markov localization (§3.1) in a real building's occupancy map instead of a museum's CAD map.

A map learned from a real robot's log (services.map.logmap, or any ROS map_server pair) stands in for the
CAD map: its occupied cells are the solids the laser sees and dist(ξ) is ray-traced in them at the map's
own resolution. Free space for the state grid (§3.1.4) is what the map knows to be free: cells whose
centre lies in an observed free cell, clear of every occupied cell by `min_clearance`, 4-connected to the
robot's start (or, without one, the largest such region). Unknown cells are never free space.

`replay` runs a recorded log through the same operations as the localize node (odometry_delta, predict,
correct, summary), one scan after the other, and returns the estimated pose at every scan's stamp.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from services.localize import kernels
from services.localize.assets import MODELS_DIR, Assembly, GridParams, sensor_setup
from services.localize.core import LocalizerConfig, MarkovLocalizer, odometry_delta
from services.localize.errors import InvalidScan, OdometryJump, OutsideMap
from services.localize.motion import MotionModel
from services.localize.sensor_model import BeamModel
from services.localize.state_space import MapLayers, StateGrid, connected_free, state_grid_over
from shared.geometry import GridSpec, compose, relative
from shared.logs import ScanRecord
from shared.mapio import OccupancyMap
from shared.museum import CadMap
from shared.robot import DEFAULT_ROBOT

# Settings for real buildings' logs, measured on Intel and MIT CSAIL (bench/real_data.py). The state grid is
# 10 cm x 2°, and the estimate inside the belief's mode is the scan matched to the map's distance field
# (scan_match_*: up to 3 cells and 3 heading cells from the mode, from the last estimate carried by
# odometry). On the first 1500 scans: Intel 0.0183 m / 0.20° (5 cm grid with the match: 0.0180 m at 3x the
# time; 5 cm without it, the quadratic refinement and pose_gain 0.3: 0.0333 m / 0.31°), CSAIL 0.0289 m /
# 0.39° (before: 0.0388 m / 0.56°). The grid's own sub-cell estimate moves with the mode (a cell or two
# scan to scan along a corridor): matched within one cell only, Intel was 0.0260 m, within 2.5 cells 0.0233.
# Real odometry needs a much wider rotational error than the simulator's: scans are stamped when logged,
# not when taken, so while the robot turns on the spot the odometry interpolated at a scan's stamp is off by
# up to ~20° (Intel), with the sign alternating.
REAL_GRID = GridParams(resolution=0.1, angular_resolution_deg=2.0, raytrace_resolution=0.05, min_clearance=0.15)
REAL_MOTION = MotionModel(trans_per_m=0.03, rot_per_rad=0.4, rot_per_m=0.01, jitter_xy=0.1, jitter_theta=0.03)
# beam_weight 0.1 (was 0.2): along Intel's corridors a stretch of scans fits the map best up to 0.6 m behind
# where the relations put the robot (raw 13298-13309: at most 46 % of the endpoints within 5 cm there, 84 % a
# few scans on), and at 0.2 they pulled the belief back by 0.35-0.57 m, where the selective update then held
# it (the place ahead stays at the floor); at 0.1 odometry carries the belief through: Intel 0.0248 -> 0.0236 m,
# CSAIL 0.0306 -> 0.0300 m (0.08: 0.0244, 0.14: 0.0252 on Intel)
REAL_BEAM_WEIGHT = 0.1
# a sparse log's metre between scans spreads the belief wide: at most 100,000 node deposits per motion update
# (every 5th Intel scan, ~1 m apart: 21 ms of CPU per scan, 3.8 cm median error against the corrected poses;
# 20,000: 7 ms, 4.9 cm; the default 1,000,000, which re-localization's samples need in the simulator: ~0.4 s)
# stats_mass 0.999: the beam statistics leave out the states at a trace of mass (exploration's 2,000 random
# states after a global start: CSAIL 60 -> 2 ms CPU per scan; a tracked belief of a few states is untouched)
# explore_sure_scans 10: exploring stops after 10 sure scans (30 in the simulator): on Intel a random state
# won the belief 45 scans into a global start from raw 739 (people took most readings away), sure for 26;
# global p90 against the truth over 10 starts: Intel 61 -> 33, CSAIL 69 -> 4 scans
# scan_match_hold: a scan that matches nowhere (Intel's fast on-the-spot turns, raw 6132 and 7727: the mode a
# cell off, its refined pose 0.23-0.27 m from the scans before and after) leaves the estimate where odometry
# carries it: Intel 0.0236 -> 0.0233 m, CSAIL 0.0300 -> 0.0299 m
REAL_CONFIG = LocalizerConfig(pose_gain=1.0, motion_deposits=100_000, global_sample=8000, stats_mass=0.999,
                              scan_match_iters=20, scan_match_huber=0.02, scan_match_cutoff=0.2,
                              scan_match_radius=3.0, explore_sure_scans=10, scan_match_hold=True)
REAL_MODEL_PATH = MODELS_DIR / "real_laser.json"    # SICK LMS, fitted on Intel (rhino fit-map-model)


def occupancy_layers(occ: OccupancyMap, resolution: float) -> MapLayers:
    """The map as the localizer's two rasters: the state grid's (covering the same area) and the map's own,
    in which rays are traced. Real maps hold no glass and no boundary: those layers are empty."""
    g = occ.grid
    if not (math.isfinite(resolution) and resolution >= g.resolution):
        raise ValueError(f"resolution: expected at least the map's {g.resolution} m, got {resolution}")
    solid = occ.occupied
    empty = np.zeros(g.shape, dtype=bool)
    fine = CadMap(g, solid, empty, empty)
    x0, x1, y0, y1 = g.extent
    coarse_grid = GridSpec.covering(x0, y0, x1, y1, resolution)
    ix, iy = np.nonzero(solid.T)
    cx, cy = g.cell_to_world(ix, iy)
    cix, ciy = coarse_grid.world_to_cell(np.asarray(cx), np.asarray(cy))
    coarse_solid = np.zeros(coarse_grid.shape, dtype=bool)
    coarse_solid[np.asarray(ciy), np.asarray(cix)] = True
    coarse_empty = np.zeros(coarse_grid.shape, dtype=bool)
    coarse = CadMap(coarse_grid, coarse_solid, coarse_empty, coarse_empty)
    return MapLayers(coarse, fine, empty)


def known_free_states(occ: OccupancyMap, layers: MapLayers, min_clearance: float) -> np.ndarray:
    """(ny, nx) bool on the state grid: centre in an observed free map cell and clear of occupied cells."""
    grid = layers.coarse.grid
    xs, ys = grid.cell_centers()
    fg = layers.fine.grid
    clear = np.zeros(xs.size, dtype=np.bool_)
    kernels.clearance_ok(layers.fine.visible, fg.origin_x, fg.origin_y, fg.resolution,
                         xs.ravel().astype(np.float64), ys.ravel().astype(np.float64), float(min_clearance), clear)
    fx, fy = fg.world_to_cell(xs.ravel(), ys.ravel())
    inside = fg.contains_cell(fx, fy)
    free = np.zeros(xs.size, dtype=bool)
    free[inside] = occ.free[fy[inside], fx[inside]]
    return (clear & free).reshape(grid.shape)


def _largest_region(ok: np.ndarray) -> np.ndarray:
    """The largest 4-connected region of `ok` (flood fills from unvisited cells until none can beat it)."""
    left = ok.copy()
    best = np.zeros_like(ok)
    best_n = 0
    while int(left.sum()) > best_n:
        iy, ix = np.argwhere(left)[0]
        region = kernels.flood_fill(left, int(ix), int(iy))
        n = int(region.sum())
        if n > best_n:
            best, best_n = region, n
        left &= ~region
    return best


def occupancy_state_grid(occ: OccupancyMap, layers: MapLayers, n_theta: int, min_clearance: float,
                         home: tuple[float, float] | None = None) -> StateGrid:
    """The x-y-θ grid over the map's known free space connected to `home` (default: the largest region)."""
    if not (isinstance(n_theta, int) and 4 <= n_theta <= 3600):
        raise ValueError(f"n_theta: expected 4..3600 heading cells, got {n_theta!r}")
    grid = layers.coarse.grid
    ok = known_free_states(occ, layers, min_clearance)
    if not ok.any():
        raise OutsideMap("the map has no known free space the robot fits in")
    free = _largest_region(ok) if home is None else connected_free(ok, grid, home)
    return state_grid_over(grid, n_theta, free)


def build_occupancy_localizer(occ: OccupancyMap, model: BeamModel, params: GridParams, config: LocalizerConfig,
                              motion: MotionModel, rng: np.random.Generator, beam_weight: float,
                              cache_dir: Path | None, home: tuple[float, float] | None = None) -> Assembly:
    """A MarkovLocalizer for the laser in an occupancy map (the same core and tables as on a CAD map)."""
    if model.sensor != "laser":
        raise ValueError(f"model: expected a laser model, got a {model.sensor} model")
    layers = occupancy_layers(occ, params.resolution)
    states = occupancy_state_grid(occ, layers, params.n_theta, params.min_clearance, home)
    setup = sensor_setup("laser", model, beam_weight, states, layers, cache_dir, config.short_margin,
                         config.long_margin, config.margin_per_m, config.scan_match_iters > 0)
    return Assembly(MarkovLocalizer(states, {"laser": setup}, motion, config, rng), layers, params)


# --------------------------------------------------------------------------------------------------
# replaying a log
# --------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Replay:
    """What replaying a log produced: the pose estimate after every scan, and what it cost."""

    stamps: np.ndarray           # (N,) scan stamps, s
    poses: np.ndarray            # (N, 3) most likely pose (refined inside its cell) after each scan
    ms: np.ndarray               # (N,) wall time of predict + correct + summary per scan, ms
    cpu_ms: np.ndarray           # (N,) the same updates' CPU time (every thread of the process), ms: the work
    #                              itself, which a loaded machine's wall time hides (2 cores at load 15: ~10x)
    rejected: int                # scans not incorporated (invalid readings, stamps going back)
    odometry_jumps: int          # odometry re-synchronised after an impossible jump
    relocalizations: int
    reinitializations: int


def stamps_broken(stamps: np.ndarray) -> str:
    """Why a log's scan stamps cannot order or time its scans ('' if they can): all equal (often all zero),
    or going back more often than forward."""
    t = np.asarray(stamps, dtype=np.float64)
    if len(t) < 2:
        return ""
    if np.ptp(t) == 0:
        return f"all {len(t)} scan stamps are {t[0]:g}"
    d = np.diff(t)
    if int((d <= 0).sum()) > len(d) // 2:
        return f"{int((d <= 0).sum())} of {len(d)} scan stamps do not advance"
    return ""


NOMINAL_DT = 0.2        # s between scans assumed when a log's stamps are unusable (a SICK's 5 Hz in CARMEN)
# an odometry jump within this much is followed, not ignored. 3 m (was 1.5): replaying every 5th CSAIL scan,
# the 0.95 m catch-up after four frozen scans (raw 737-741) falls into one 2.2 m step; left behind, the belief
# was 4-6 m off for 25 sparse scans (mean error 0.42 m over the corrected poses, 1 re-localization); followed,
# 1.6 cm mean, 8.4 cm max. No step of the full-rate logs is beyond 0.95 m, so they are unchanged
FOLLOW_M, FOLLOW_RAD = 3.0, math.pi / 2


def _mounted(pose: tuple[float, float, float], mount: tuple[float, float, float], sign: float) -> tuple:
    """The laser's position (sign +1) or, from it, the robot's (sign -1); the heading stays the robot's."""
    if not (mount[0] or mount[1]):
        return tuple(pose)
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return (pose[0] + sign * (c * mount[0] - s * mount[1]), pose[1] + sign * (s * mount[0] + c * mount[1]), pose[2])


THAW_SCANS = 6          # a stretch of at most this many scans with frozen odometry is thawed (thaw_frozen)
THAW_MOVING = 0.02      # ... after a step of at least this much (m, or rad turned): the robot was moving
THAW_STILL = 1e-6       # frozen: within this much (m, rad) of the pose before (1e-3 took in slow turns
#                         too: Intel 0.0239 -> 0.0248 m)


def thaw_frozen(scans: list[ScanRecord]) -> tuple[list[ScanRecord], int]:
    """The scans with each short stretch of frozen odometry (the same pose within THAW_STILL, right after a
    step of at least THAW_MOVING, for at most THAW_SCANS scans, then a jump) given the odometry interpolated
    by time between the poses before and after it: real odometry stalls and then catches up (CSAIL, raw
    1519-1523: 0.14 m per scan, four scans of nothing, then 0.47 m and 85° at once) while the scans keep
    showing the robot move. Without it those scans pull the belief along as far as the motion model lets
    it, and the catch-up then carries it past the robot. Returns (scans, number of scans thawed)."""
    out = list(scans)
    n = 0
    j = 2

    def still(a: ScanRecord, b: ScanRecord) -> bool:
        d = relative(a.odom, b.odom)
        return math.hypot(d[0], d[1]) < THAW_STILL and abs(d[2]) < THAW_STILL

    while j < len(out):
        if not still(scans[j - 1], scans[j]):
            j += 1
            continue
        d0 = relative(scans[j - 2].odom, scans[j - 1].odom)
        k = j
        while k < len(out) and still(scans[j - 1], scans[k]):
            k += 1
        moving = math.hypot(d0[0], d0[1]) >= THAW_MOVING or abs(d0[2]) >= THAW_MOVING
        if moving and k < len(out) and k - j <= THAW_SCANS:
            a, b = out[j - 1], out[k]
            d = relative(a.odom, b.odom)
            span = b.t - a.t
            for i in range(j, k):
                f = (out[i].t - a.t) / span if span > 0 else (i - j + 1) / (k - j + 1)
                f = min(1.0, max(0.0, f))
                out[i] = replace(out[i], odom=tuple(compose(a.odom, (f * d[0], f * d[1], f * d[2]))))
                n += 1
        j = k + 1
    return out, n


def replay(loc: MarkovLocalizer, scans: Iterable[ScanRecord], start: tuple[float, float, float] | None = None,
           progress: Callable[[int, float], None] | None = None, v_max: float = DEFAULT_ROBOT.v_max,
           w_max: float = DEFAULT_ROBOT.w_max, slack_m: float = 0.5, slack_rad: float = 0.5,
           record_order: bool = False) -> Replay:
    """Localize every scan in turn from `start` (a Dirac, eq. 3) or, without it, a uniform belief (§3.1.1).

    The odometry pose recorded with each scan gives the action since the previous scan (§3.1.3), as in the
    localize node; an impossible jump re-synchronises odometry, moving the belief by it (with the spread of
    the time the motion needs) when it is within a stride (FOLLOW_M, FOLLOW_RAD), not at all beyond. The
    slack is wider
    than the node's: real logs stamp some scans a millisecond apart although odometry moved between them
    (messages queued and logged together), so only jumps of decimetres count as impossible.

    The state is the laser's position (with the robot's heading), so a laser mounted off the robot's centre
    (ScanRecord.laser: ROBOTLASER1's laser pose, a bag's /tf_static) sees the map from where it is; the poses
    returned are the robot's. Short stretches of frozen odometry are thawed first (thaw_frozen).
    `record_order`: the stamps are unusable (stamps_broken), so the scans come in the order recorded,
    NOMINAL_DT apart, and no odometry step counts as a jump."""
    scans = list(scans)
    if not record_order:
        scans, _ = thaw_frozen(scans)
    mount = scans[0].laser if scans else (0.0, 0.0, 0.0)
    if start is None:
        loc.reset_global()
    else:
        loc.reset_pose(*_mounted(start, mount, 1.0))
    stamps, poses, ms, cpu = [], [], [], []
    rejected = jumps = reloc = reinit = 0
    prev: ScanRecord | None = None
    still_since: float | None = None      # stamp since which odometry has not changed (a frozen stretch)
    for k, s in enumerate(scans):
        t0 = time.perf_counter()
        c0 = time.process_time()
        if prev is not None:
            dt = NOMINAL_DT if record_order else s.t - prev.t
            if dt < 0:
                rejected += 1
                continue
            # odometry that froze for a while and then catches up moved over the whole stretch
            span = s.t - still_since if still_since is not None and not record_order else dt
            a, b = _mounted(prev.odom, prev.laser, 1.0), _mounted(s.odom, s.laser, 1.0)
            try:
                if record_order:
                    delta = odometry_delta(a, b, 1.0, math.inf, math.inf)
                else:
                    delta = odometry_delta(a, b, max(dt, span), v_max, w_max, slack_m, slack_rad)
                reinit += not loc.predict(delta, max(dt, span))
            except OdometryJump:
                jumps += 1
                d = relative(a, b)
                trans = math.hypot(d[0], d[1])
                if trans <= FOLLOW_M and abs(d[2]) <= FOLLOW_RAD:
                    # too fast for its stamps, but within a stride: real logs queue messages and stamp a
                    # burst of them when logged (Intel: scans ~3 s late, the next one on time, 0.86 m
                    # back), or odometry catches up after a stretch it barely moved (CSAIL: 0.83 m in one
                    # scan); the odometry still belongs to its scan, so the belief follows it, spread as
                    # over the time the robot needs for that motion at its limits
                    need = max(dt, span, trans / v_max, abs(d[2]) / w_max)
                    reinit += not loc.predict(np.asarray(d, dtype=np.float64), need)
            if s.odom == prev.odom:
                still_since = prev.t if still_since is None else still_since
            else:
                still_since = None
        prev = s
        try:
            corr = loc.correct("laser", s.ranges, s.angles, s.range_max)
        except InvalidScan:
            rejected += 1
            continue
        reloc += corr.relocalize
        reinit += corr.reinitialized
        pose = _mounted(loc.summary().pose, s.laser, -1.0)
        ms.append((time.perf_counter() - t0) * 1000.0)
        cpu.append((time.process_time() - c0) * 1000.0)
        stamps.append(s.t)
        poses.append(pose)
        if progress is not None:
            progress(k, ms[-1])
    return Replay(np.asarray(stamps, dtype=np.float64), np.asarray(poses, dtype=np.float64).reshape(-1, 3),
                  np.asarray(ms), np.asarray(cpu), rejected, jumps, reloc, reinit)


def labelled_pairs(loc: MarkovLocalizer, scans: Iterable[ScanRecord],
                   poses: Iterable[tuple[float, float, float]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(measured range, dist at the labelled state, its within-cell spread) for scans at known poses, the
    data the maximum-likelihood fit of §3.1.2 needs. The label is the state containing the pose, as in the
    bootstrapped fit (rhino fit-sensor-model), so the fitted noise covers the grid's discretisation.
    Scans whose pose is not in free space are left out."""
    setup = loc.sensors["laser"]
    os_, ds, ss = [], [], []
    for s, p in zip(scans, poses, strict=True):
        try:
            st = loc.grid.state_of(*p)
        except OutsideMap:
            continue
        c, k = divmod(st, loc.grid.n_theta)
        di = setup.dir_index(loc.grid, s.angles)[k]
        os_.append(np.minimum(np.asarray(s.ranges, dtype=np.float64), setup.model.max_range))
        ds.append(setup.dist_cm[c, di].astype(np.float64) / 100.0)
        ss.append(setup.spread[c, di].astype(np.float64))
    if not os_:
        return np.zeros(0), np.zeros(0), np.zeros(0)
    return np.concatenate(os_), np.concatenate(ds), np.concatenate(ss)
