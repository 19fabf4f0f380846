"""Occupancy grids learned on the fly (§3.2): the odds update of Table 3, map integration (eq. 19), decay.

Each sensor has its own grid (§3.2.3: laser and sonar see different obstacles at different heights).
A grid keeps log-odds l = log(P / (1 - P)); Table 3's update

    P(c) <- 1 - (1 + P(c|o) / (1 - P(c|o)) * P(c) / (1 - P(c)))^-1

multiplies the odds, so in log-odds it adds logit(P(c|o)) (the prior 0.5 of eq. 18 drops out).
Changing environments (stools moved, crowds gone): l is clamped to [l_min, l_max] so that fresh
evidence can always overturn old evidence within a few scans, cells that are not observed decay
toward their prior with time constant tau, and a reading the localizer classified as a person
(§3.1.7) can lift a cell only up to a cap, so people are never burned in for good.

Everything here is pure: arrays and dataclasses in, arrays out; the node owns the clock and the bus.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from services.map import kernels
from services.map.interpretation import InverseSensorModel, RingGeometry
from shared.geometry import GridSpec, compose, relative
from shared.gridmaps import clearance_window
from shared.history import PoseEstimate, PoseHistory  # noqa: F401  (re-exported for the map's users)


class MapError(ValueError):
    """Base of the map's typed errors; `code` is stable and reaches HTTP and logs."""

    code = "map_error"


class InvalidScan(MapError):
    code = "invalid_scan"


class UnknownLayer(MapError, KeyError):
    code = "unknown_layer"

    def __str__(self) -> str:   # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


Region = tuple[int, int, int, int]   # ix0, iy0, ix1, iy1, half-open


def logit(p: float | np.ndarray) -> float | np.ndarray:
    return np.log(p / (1.0 - p)) if isinstance(p, np.ndarray) else math.log(p / (1.0 - p))


def odds_update(p_prior: float | np.ndarray, p_obs: float | np.ndarray) -> float | np.ndarray:
    """One step of Table 3 (2), literally: the new P(c_xy) from the old one and P(c_xy | o)."""
    return 1.0 - 1.0 / (1.0 + (p_obs / (1.0 - p_obs)) * (p_prior / (1.0 - p_prior)))


def union(a: Region | None, b: Region | None) -> Region | None:
    """The smallest region holding both (None is empty)."""
    if a is None or a[0] >= a[2] or a[1] >= a[3]:
        return b if b is not None and b[0] < b[2] and b[1] < b[3] else None
    if b is None or b[0] >= b[2] or b[1] >= b[3]:
        return a
    return (min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3]))


@dataclass(frozen=True)
class GridParams:
    """Limits of one learned grid (probabilities; stored as log-odds)."""

    p_min: float = 0.02
    p_max: float = 0.98
    people_cap: float = 0.8        # a person's reading lifts a cell at most to this (§3.1.7)
    decay_tau: float = 30.0        # s, time constant of the decay toward the prior where not observed

    def __post_init__(self) -> None:
        if not (0.0 < self.p_min < 0.5 < self.p_max < 1.0):
            raise MapError(f"need 0 < p_min < 0.5 < p_max < 1, got {self.p_min}, {self.p_max}")
        if not (0.5 < self.people_cap <= self.p_max):
            raise MapError(f"people_cap must lie in (0.5, p_max], got {self.people_cap}")
        if not (self.decay_tau > 0 and math.isfinite(self.decay_tau)):
            raise MapError(f"decay_tau must be a positive number of seconds, got {self.decay_tau}")


@dataclass
class OccupancyGrid:
    """One learned map P(c_xy | o^(1..t)) of §3.2.1, in log-odds, with its per-cell prior (decay target)."""

    grid: GridSpec
    params: GridParams = field(default_factory=GridParams)
    prior: np.ndarray | None = None      # P per cell the map starts at and decays toward; default 0.5

    def __post_init__(self) -> None:
        shape = self.grid.shape
        if self.prior is None:
            self.prior = np.full(shape, 0.5, dtype=np.float32)
        prior = np.asarray(self.prior, dtype=np.float64)
        if prior.shape != shape or not np.all((prior > 0) & (prior < 1)):
            raise MapError(f"prior must be a {shape} array of probabilities in (0, 1)")
        p = self.params
        self.l_min, self.l_max = logit(p.p_min), logit(p.p_max)
        self.l_people = logit(p.people_cap)
        self.target = np.clip(logit(prior), self.l_min, self.l_max).astype(np.float32)
        self.logodds = self.target.copy()
        self.touched = np.zeros(shape, dtype=bool)       # observed since the last decay
        self.updates = 0

    # --- reading -------------------------------------------------------------------------------
    def probability(self) -> np.ndarray:
        """P(c_xy) for every cell, float32."""
        return (1.0 / (1.0 + np.exp(-self.logodds))).astype(np.float32)

    def reset(self) -> None:
        self.logodds[:] = self.target
        self.touched[:] = False

    # --- Table 3 -------------------------------------------------------------------------------
    def update_cells(self, iy: np.ndarray, ix: np.ndarray, p_obs: np.ndarray,
                     people: np.ndarray | None = None) -> Region | None:
        """Table 3 (2) for the cells (iy, ix) with inverse-model outputs p_obs; returns the changed region.

        Cells flagged in `people` take positive evidence only up to the people cap.
        """
        p = np.clip(np.asarray(p_obs, dtype=np.float64), 1e-6, 1 - 1e-6)
        dl = np.log(p / (1.0 - p)).astype(np.float32)
        cap = np.full(dl.shape, np.inf, dtype=np.float32)
        if people is not None:
            cap[np.asarray(people, dtype=bool)] = self.l_people
        return self.apply_logodds(np.asarray(iy, np.int64), np.asarray(ix, np.int64), dl, cap)

    def apply_logodds(self, iy: np.ndarray, ix: np.ndarray, dl: np.ndarray, cap: np.ndarray) -> Region | None:
        if iy.shape[0] == 0:
            return None
        self.updates += 1
        box = kernels.apply_evidence(self.logodds, self.touched, iy, ix, dl, cap, self.l_min, self.l_max)
        return box if box[2] > box[0] else None

    # --- changing environments -----------------------------------------------------------------
    def decay(self, dt: float) -> None:
        """Cells not observed since the last call relax toward their prior: l <- l0 + (l - l0) exp(-dt / tau)."""
        if dt > 0:      # l0 + (l - l0) f in float32 where not touched, in one pass (kernels.decay_toward)
            kernels.decay_toward(self.logodds, self.target, self.touched,
                                 self.logodds.dtype.type(math.exp(-dt / self.params.decay_tau)))
        self.touched[:] = False


def integrate_maps(*layers: np.ndarray) -> np.ndarray:
    """Eq. (19), the conservative rule: P_int = max(P_CAD, P_laser, P_sonar, ...), cell by cell."""
    if not layers:
        raise MapError("integrate_maps needs at least one layer")
    out = np.asarray(layers[0], dtype=np.float32).copy()
    for layer in layers[1:]:
        np.maximum(out, layer, out=out)
    return out


def changed_region(new: np.ndarray, old: np.ndarray, eps: float) -> Region | None:
    """Bounding box (half-open) of the cells where |new - old| > eps, or None."""
    diff = np.abs(new - old) > eps
    rows = np.flatnonzero(diff.any(axis=1))
    if rows.size == 0:
        return None
    cols = np.flatnonzero(diff[rows[0]:rows[-1] + 1].any(axis=0))
    return (int(cols[0]), int(rows[0]), int(cols[-1]) + 1, int(rows[-1]) + 1)


# --------------------------------------------------------------------------------------------------
# Sensor interpretation on the grid
# --------------------------------------------------------------------------------------------------


SMALL_DILATION = 4     # cells: up to this radius `dilate` shifts the mask instead of a clearance transform


def dilate(mask: np.ndarray, radius_cells: int) -> np.ndarray:
    """`mask` grown by a disc of `radius_cells`: the cells whose centre lies within radius_cells (in cells) of
    a True cell's centre (shared.gridmaps' clearance transform, to cell centres)."""
    m = np.ascontiguousarray(mask, dtype=np.bool_)
    r = int(radius_cells)
    if r <= 0 or not m.any():
        return m.copy()
    ny, nx = m.shape
    if r <= SMALL_DILATION:        # the disc's few offsets, OR-ed: the same cells, ~100x faster on a museum grid
        out = m.copy()
        for dy in range(-r, r + 1):
            for dx in range(-r, r + 1):
                if (dx or dy) and dx * dx + dy * dy <= r * r and abs(dy) < ny and abs(dx) < nx:
                    out[max(dy, 0):ny + min(dy, 0), max(dx, 0):nx + min(dx, 0)] |= \
                        m[max(-dy, 0):ny + min(-dy, 0), max(-dx, 0):nx + min(-dx, 0)]
        return out
    clear = np.empty(m.shape)
    clearance_window(m, 0, 0, nx - 1, ny - 1, r + 2, 1.0, r + 1.0, clear, False)
    return clear <= r + 1e-9


def unexplained_readings(explains: np.ndarray, grid: GridSpec, pose: tuple[float, float, float],
                         angles: np.ndarray, ranges: np.ndarray, range_max: float,
                         half_cone: float = 0.0, rays: int = 1, rim: float = 0.0) -> np.ndarray:
    """Readings whose echo no static obstacle explains (§3.1.7's "unexpected" readings, geometrically):
    every point of the echo's arc (the cone sampled by `rays` rays) lies outside `explains`, the CAD
    solids grown by a margin. Such echoes are people or things people move (stools); the map lets them
    make a way dearer but never close it. Max-range readings (no echo) are never unexplained. Ranges count
    from `rim` m off the centre (sonars sit on the rim)."""
    x, y, theta = (float(v) for v in pose)
    a = np.ascontiguousarray(angles, dtype=np.float64).reshape(-1)
    r = np.ascontiguousarray(ranges, dtype=np.float64).reshape(-1)
    offs = np.linspace(-half_cone, half_cone, rays) if rays > 1 else np.zeros(1)
    if explains.dtype == np.bool_ and explains.ndim == 2 and a.shape == r.shape:     # one numba pass
        return kernels.unexplained(explains, grid.origin_x, grid.origin_y, grid.resolution, x, y, theta, a, r,
                                   float(range_max), offs, float(rim))
    echo = np.isfinite(r) & (r < range_max - 1e-6)
    phi = theta + a[:, None] + offs[None, :]
    rr = np.where(echo, r + rim, 0.0)[:, None]
    ix, iy = grid.world_to_cell(x + rr * np.cos(phi), y + rr * np.sin(phi))
    inside = (ix >= 0) & (iy >= 0) & (ix < grid.nx) & (iy < grid.ny)
    hit = np.ones(ix.shape, dtype=bool)               # beyond the grid: not ours to judge
    hit[inside] = explains[iy[inside], ix[inside]]
    return echo & ~hit.any(axis=1)


def arcs_on_laser(lo: np.ndarray, l_occ: np.floating, grid: GridSpec, pose: tuple[float, float, float],
                  angles: np.ndarray, ranges: np.ndarray, range_max: float, half_cone: float, rays: int,
                  rim: float) -> tuple[np.ndarray, np.ndarray]:
    """Per reading, whether its echo's arc lies on the laser's obstacles (lo > l_occ) and on what may be a
    person (0 < lo <= l_occ), each mask grown by one cell: exactly ~unexplained_readings(dilate(mask, 1),
    ...) for the two masks (non-echoes: True), in one pass over the arcs instead of two over the grid."""
    x, y, theta = (float(v) for v in pose)
    a = np.ascontiguousarray(angles, dtype=np.float64).reshape(-1)
    r = np.ascontiguousarray(ranges, dtype=np.float64).reshape(-1)
    offs = np.linspace(-half_cone, half_cone, rays) if rays > 1 else np.zeros(1)
    return kernels.arcs_on_laser(lo, l_occ, grid.origin_x, grid.origin_y, grid.resolution, x, y, theta, a, r,
                                 float(range_max), offs, float(rim))


@dataclass(frozen=True)
class LaserRayModel:
    """The hand-made laser model the beam walker applies (cf. interpretation.HandLaserModel)."""

    p_occ: float = 0.9
    p_free: float = 0.3
    max_range: float = 10.0        # m; beams are walked at most this far


class Persistence:
    """How long each cell has been seen occupied without a break (§3.2 changing environments): what
    tells an obstacle that stays put (a stool, a crowd standing for good) from people, who move.

    A run begins at the first scan whose beam ends in the cell; it continues while every later scan that
    sees the cell ends a beam there or in one of its 8 neighbours (the echo stayed in the same cells; a
    beam through the cell with no echo beside it breaks the run: the view is not consistent) and no more
    than `gap_s` passes between such scans (occlusion by a passer-by). A cell is persistent once its run
    is `persist_s` long; readings in persistent cells are mapped at full confidence even when no CAD
    solid explains them or the localizer labelled them as people. The neighbours keep the rim of a stool
    (grazed by beams that pass it) in the run; a person walking at 0.5 m/s leaves a cell's neighbourhood
    within a second."""

    def __init__(self, shape: tuple[int, int], persist_s: float = 3.0, gap_s: float = 1.0) -> None:
        if not (persist_s > 0 and gap_s > 0 and math.isfinite(persist_s) and math.isfinite(gap_s)):
            raise MapError(f"persist_s and gap_s must be positive seconds, got {persist_s}, {gap_s}")
        self.persist_s = float(persist_s)
        self.gap_s = float(gap_s)
        self.since = np.full(shape, np.nan)        # start of the current run of hits (nan: none)
        self.last = np.full(shape, -np.inf)        # time of the last hit
        self._hits = np.zeros((shape[0] + 2, shape[1] + 2), dtype=np.int64)   # scratch: echoes of scan _hit_id
        self._seen = np.zeros(shape, dtype=np.int64)
        self._hit_id = 0

    def observe(self, t: float, iy: np.ndarray, ix: np.ndarray, hit: np.ndarray) -> np.ndarray:
        """One scan at time t: cells (iy, ix) it saw, `hit` where a beam ended there. Returns, per cell,
        whether it is persistent after this scan."""
        iy, ix = np.ascontiguousarray(iy, dtype=np.int64), np.ascontiguousarray(ix, dtype=np.int64)
        hit = np.ascontiguousarray(hit, dtype=np.bool_)
        self._hit_id += 1
        out, ok = kernels.persistence_observe(float(t), iy, ix, hit, self.since, self.last, self.gap_s,
                                              self.persist_s, self._hits, self._seen, self._hit_id)
        return out if ok else self._observe_numpy(t, iy, ix, hit)   # the kernel works cell by cell

    def _observe_numpy(self, t: float, iy: np.ndarray, ix: np.ndarray, hit: np.ndarray) -> np.ndarray:
        """observe for a list that names a cell twice (every cell reads the values from before the scan)."""
        ny, nx = self.since.shape
        hits = np.zeros((ny + 2, nx + 2), dtype=bool)       # this scan's echoes, padded by one cell
        hits[iy[hit] + 1, ix[hit] + 1] = True
        near = np.zeros(iy.shape, dtype=bool)
        for dy in (0, 1, 2):
            for dx in (0, 1, 2):
                near |= hits[iy + dy, ix + dx]
        since = self.since[iy, ix]
        going = near & ~np.isnan(since) & (t - self.last[iy, ix] <= self.gap_s)
        since = np.where(going, since, np.where(hit, t, np.nan))
        self.since[iy, ix] = since
        self.last[iy[near], ix[near]] = t
        return hit & (t - since >= self.persist_s - 1e-9)

    def forget_near(self, xy: np.ndarray, radius: float, grid: GridSpec) -> None:
        """End the runs of the cells whose centre lies within radius + half a cell of the points xy (K, 2),
        where tracked people move: people never become obstacles."""
        kernels.forget_discs(self.since, np.ascontiguousarray(xy, dtype=np.float64), float(radius),
                             grid.origin_x, grid.origin_y, grid.resolution)

    def persistent(self, t: float) -> np.ndarray:
        """Cells whose run is at least persist_s long and still going at time t."""
        with np.errstate(invalid="ignore"):
            return (t - self.since >= self.persist_s - 1e-9) & (t - self.last <= self.gap_s)


class Movers:
    """Tracked people who got somewhere (§3.2, §5.3): farther than `dist_m` from where they were seen within the
    last `window_s`, per track id, counting only positions seen at `confidence` (a track coasting unseen on the
    velocity of a jump of its centre is not seen to move). A mover is a track that got somewhere, not one whose
    filtered speed jumped: two visitors side by side seen as one cluster, then two, would reset it at every jump."""

    def __init__(self, window_s: float, dist_m: float, confidence: float) -> None:
        self.window_s, self.dist_m, self.confidence = window_s, dist_m, confidence
        self._hist: dict[int, deque[tuple[float, float, float]]] = {}     # id -> (t, x, y) seen

    def update(self, t: float, xy: np.ndarray, conf: np.ndarray, ids: np.ndarray) -> np.ndarray:
        """Which of the tracks (positions (K, 2), confidences (K,), ids (K,)) at time t are movers (bool (K,));
        a track first seen counts from then on, tracks no longer reported are forgotten."""
        hist: dict[int, deque[tuple[float, float, float]]] = {}
        moving = np.zeros(len(xy), dtype=bool)
        for k, (i, (x, y), c) in enumerate(zip(ids.tolist(), xy.tolist(), conf.tolist(), strict=True)):
            h = self._hist.get(int(i)) or deque()
            hist[int(i)] = h
            if not (math.isfinite(x) and math.isfinite(y) and c >= self.confidence):
                continue
            h.append((t, x, y))
            while len(h) > 1 and h[1][0] <= t - self.window_s:     # one sample at the window's start stays
                h.popleft()
            moving[k] = max(math.hypot(x - hx, y - hy) for _, hx, hy in h) > self.dist_m
        self._hist = hist
        return moving


class LaserMapper:
    """Integrates laser scans into a grid by walking each beam's cells (`kernels.laser_evidence`); with
    a `Persistence`, readings capped as people reach full confidence where they stay put."""

    def __init__(self, grid: OccupancyGrid, model: LaserRayModel | None = None,
                 persistence: Persistence | None = None) -> None:
        self.grid = grid
        self.model = model or LaserRayModel()
        self.persistence = persistence
        g = grid.grid
        self._stamp = np.zeros(g.shape, dtype=np.int32)
        self._slot = np.zeros(g.shape, dtype=np.int32)
        self._scan_id = 0
        self._cap = 0
        self._bufs: tuple[np.ndarray, ...] = ()

    def _buffers(self, n_beams: int, r_limit: float) -> tuple[np.ndarray, ...]:
        need = n_beams * (2 * int(math.ceil(r_limit / self.grid.grid.resolution)) + 4)
        need = min(need, self.grid.grid.nx * self.grid.grid.ny + 1)
        if need > self._cap:
            self._cap = need
            self._bufs = (np.empty(need, np.int64), np.empty(need, np.int64), np.empty(need, np.int8),
                          np.empty(need, np.float32), np.empty(need, np.float32))
        return self._bufs

    def integrate(self, pose: tuple[float, float, float], ranges: np.ndarray, angle_min: float,
                  angle_increment: float, range_min: float, range_max: float,
                  people: np.ndarray | None = None, t: float | None = None) -> Region | None:
        """One laser scan at a world pose (§3.2.1: the most likely pose), taken at time t (needed for the
        persistence); returns the changed region."""
        x, y, theta = (float(v) for v in pose)
        r = np.ascontiguousarray(ranges, dtype=np.float64).reshape(-1)
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(theta)):
            raise InvalidScan(f"pose must be finite, got {pose}")
        if not (math.isfinite(angle_min) and math.isfinite(angle_increment) and range_max > 0):
            raise InvalidScan("angle_min, angle_increment and range_max must be finite (range_max > 0)")
        ppl = np.zeros(r.shape[0], dtype=np.bool_) if people is None else np.asarray(people, dtype=np.bool_)
        if ppl.shape != r.shape:
            raise InvalidScan(f"{r.shape[0]} ranges but {ppl.shape[0]} people flags")
        r_limit = min(self.model.max_range, float(range_max))
        ix, iy, kind, dl, cap = self._buffers(r.shape[0], r_limit)
        self._scan_id += 1
        g = self.grid.grid
        n = kernels.laser_evidence(x, y, theta, r, float(angle_min), float(angle_increment), float(range_min),
                                   float(range_max), r_limit, ppl, g.origin_x, g.origin_y, g.resolution,
                                   g.nx, g.ny, self._stamp, self._slot, self._scan_id, ix, iy, kind)
        m = self.model
        kernels.kinds_to_evidence(kind[:n], logit(m.p_free), logit(m.p_occ), logit(m.p_occ),
                                  self.grid.l_people, dl[:n], cap[:n])
        if self.persistence is not None and t is not None:
            stays = self.persistence.observe(float(t), iy[:n], ix[:n], kind[:n] >= kernels.PEOPLE)
            cap[:n][stays] = np.inf
        return self.grid.apply_logodds(iy[:n], ix[:n], dl[:n], cap[:n])


VETO_P = 0.4     # P(c | o) of a cell on a sonar arc the laser explains and sees free: the arc's echo is elsewhere


class RingMapper:
    """Integrates a ring of readings through an inverse sensor model evaluated for every cell within
    the model's perceptual range (§3.2.2), in one batch per scan."""

    def __init__(self, grid: OccupancyGrid, model: InverseSensorModel, hidden_margin: float | None = None,
                 echo_depth: float | None = None) -> None:
        self.grid = grid
        self.model = model
        self.ring: RingGeometry = model.ring
        # Cells farther than this behind both closest readings are hidden from the sensor: they are not
        # updated, so that what lies behind a wall is not re-inferred (and accumulated) on every scan.
        self.hidden_margin = hidden_margin
        # Occupancy only on an echo's arc: a cell gets positive evidence only within echo_depth (m) of the
        # echo of one of its two closest readings. The learned sonar model puts P 0.8-0.98 up to 1.7 m behind
        # a visitor's echo 0.5 m off the rim, and beside it where both closest readings had no echo at all:
        # trained among crowds round the robot, it learnt that more people stand behind a near one — a prior,
        # which the log-odds sum over scans (each taken as independent evidence) turned into certainty. A
        # visitor at the robot's side burned a 1.5 m patch of floor the laser saw free into the sonar map at
        # P 0.98 (bench/tasks.py: exhibit 12's viewpoint 6 without a path for 180 s, issue 12). Cells on an
        # arc keep the model's output, so what only the sonar sees (glass) is still mapped. None: the model's
        # output everywhere.
        self.echo_depth = echo_depth
        g = grid.grid
        reach = int(math.ceil(self.ring.perceptual_range / g.resolution)) + 1
        # Offsets of a square window of cells around the robot's cell; masked by distance per scan.
        oy, ox = np.mgrid[-reach:reach + 1, -reach:reach + 1]
        self._ox, self._oy = ox.ravel(), oy.ravel()

    def cells_in_range(self, x: float, y: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(iy, ix, dx, dy) of the grid cells whose centres lie within the perceptual range of (x, y)."""
        g = self.grid.grid
        cx, cy = g.world_to_cell(x, y)
        ix = cx + self._ox
        iy = cy + self._oy
        inside = (ix >= 0) & (ix < g.nx) & (iy >= 0) & (iy < g.ny)
        ix, iy = ix[inside], iy[inside]
        dx = g.origin_x + (ix + 0.5) * g.resolution - x
        dy = g.origin_y + (iy + 0.5) * g.resolution - y
        near = dx * dx + dy * dy <= self.ring.perceptual_range ** 2
        return iy[near], ix[near], dx[near], dy[near]

    def on_an_arc(self, feats: np.ndarray) -> np.ndarray:
        """Per encoded cell: whether it lies within echo_depth of the echo of one of its two closest readings
        (ranges count from the rim; a reading at range_max has no echo)."""
        ring = self.ring
        rho = feats[:, 0] * ring.perceptual_range
        out = np.zeros(feats.shape[0], dtype=bool)
        for col in (3, 4):
            z = feats[:, col].astype(np.float64) * ring.range_max
            out |= (z < ring.range_max - 1e-6) & (np.abs(rho - (z + ring.rim_radius)) <= self.echo_depth)
        return out

    def integrate(self, pose: tuple[float, float, float], ranges: np.ndarray,
                  people: np.ndarray | None = None, explained: np.ndarray | None = None,
                  seen_free: np.ndarray | None = None) -> Region | None:
        """One scan of the ring at a world pose; returns the changed region.

        With `explained` (per reading: its echo lies on an obstacle another sensor sees, e.g. the laser)
        and `seen_free` (cells that sensor sees as free), a cell whose occupancy comes from an explained
        reading (the one of its two nearest whose range matches the cell's distance) takes weak free
        evidence (VETO_P) where it is seen free, as the echo belongs to what the other sensor sees: the
        wide cone's arc is not spread over free space the laser sees through (a 1.6 m passage between two
        wall ends), while echoes nothing else explains (glass at normal incidence) keep their full weight."""
        x, y, theta = (float(v) for v in pose)
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(theta)):
            raise InvalidScan(f"pose must be finite, got {pose}")
        r = np.asarray(ranges, dtype=np.float64).reshape(-1)
        if r.shape[0] != self.ring.count:
            raise InvalidScan(f"the {self.ring.sensor} model reads {self.ring.count} readings, got {r.shape[0]}")
        if not np.isfinite(r).all() or (r < 0).any():
            raise InvalidScan("readings must be finite and non-negative")
        g, ring = self.grid.grid, self.ring
        # cells_in_range, encode_cells and the hidden cells' filter in one numba pass (the same arithmetic)
        iy, ix, feats, k0 = kernels.ring_cells(
            x, y, theta, np.ascontiguousarray(r), g.origin_x, g.origin_y, g.resolution, g.nx, g.ny, self._ox,
            self._oy, ring.perceptual_range, ring.angle0, ring.spacing, ring.range_max,
            0.0 if self.hidden_margin is None else float(self.hidden_margin), self.hidden_margin is not None)
        if iy.shape[0] == 0:
            return None
        p = self.model.predict(feats)
        if self.echo_depth is not None:
            p = np.where(self.on_an_arc(feats), p, np.minimum(p, np.float32(0.5)))
        if explained is not None and seen_free is not None:
            ex = np.asarray(explained, dtype=bool)
            if ex.shape != r.shape:
                raise InvalidScan(f"{r.shape[0]} readings but {ex.shape[0]} explained flags")
            rho = feats[:, 0] * self.ring.perceptual_range
            z0, z1 = feats[:, 3] * self.ring.range_max, feats[:, 4] * self.ring.range_max
            k = np.where(np.abs(rho - z0) <= np.abs(rho - z1), k0, (k0 + 1) % self.ring.count)
            veto = ex[k] & seen_free[iy, ix] & (p > VETO_P)
            p = np.where(veto, np.float32(VETO_P), p)
        flags = None
        if people is not None:
            ppl = np.asarray(people, dtype=bool)
            if ppl.shape != r.shape:
                raise InvalidScan(f"{r.shape[0]} readings but {ppl.shape[0]} people flags")
            flags = ppl[k0] | ppl[(k0 + 1) % self.ring.count]
        return self.grid.update_cells(iy, ix, p, flags)


# --------------------------------------------------------------------------------------------------
# Where the robot was when it took a scan (§3.2.1: the maximum likelihood pose, eq. 14)
# --------------------------------------------------------------------------------------------------

def scan_pose(belief: PoseEstimate, odom_at_belief: tuple[float, float, float] | None,
              odom_at_scan: tuple[float, float, float] | None) -> tuple[float, float, float]:
    """The world pose of a scan: the belief's most likely pose moved by the odometry between the two
    instants (belief ⊕ (odom_b⁻¹ ⊕ odom_s)); without odometry, the belief's pose itself."""
    if odom_at_belief is None or odom_at_scan is None:
        return (belief.x, belief.y, belief.theta)
    p = compose((belief.x, belief.y, belief.theta), relative(odom_at_belief, odom_at_scan))
    return (float(p[0]), float(p[1]), float(p[2]))
