"""Grid-based Markov localization (§3.1.4, Table 2) with selective update (§3.1.5) and filters (§3.1.6).

The belief P(ξ) over the state grid (state_space.StateGrid) is stored selectively: the states at or above
the threshold θ = selective_threshold / N (0.1 % of the a-priori probability 1/N) are listed with their
probability; every other state has one shared value, `floor`, and is not updated by perception. The
robot's motion (`predict`, eq. 7) moves the listed states' mass above the floor through the motion
model; a scan (`correct`, eq. 4) multiplies the listed states by P(o | ξ) of the readings the filter
lets through and renormalises. Uniform initialisation lists every state (global localization, §3.1.1).

Pure: arrays and dataclasses in, arrays out. Randomness comes from the Generator passed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from services.localize import kernels
from services.localize.errors import InvalidScan, OdometryJump
from services.localize.filters import (
    BeamFilter,
    BeamStats,
    ConsistencyMonitor,
    beam_labels,
    make_filter,
)
from services.localize.motion import MotionModel, quadrature
from services.localize.sensor_model import BeamModel, BeamTables
from services.localize.state_space import THETA0, StateGrid, direction_index
from shared.geometry import GridSpec, compose, normalize_angle, relative

N_CHUNKS = 16                 # parallel partial sums of the per-beam statistics
SEARCH_UNIFORM = 2000         # states of a sampled global start's uniform sample per scan
SEARCH_BEAMS = 12             # beams its coarse heading search per cell uses
REFINE_LIMIT = 0.5            # cells: the refined pose stays inside the most likely state's cell


@dataclass(frozen=True)
class LocalizerConfig:
    """How the localizer runs; see LocalizeSettings for each field's meaning."""

    filter: str = "distance"
    entropy_random_fraction: float = 0.1
    entropy_relative: float = 0.01
    distance_threshold: float = 0.6
    short_margin: float = 0.15
    long_margin: float = 0.3
    margin_per_m: float = 0.05
    unexpected_gamma: float = 1e-5
    selective_threshold: float = 0.001
    global_states: int = 200_000
    global_beams: int = 60
    stats_states: int = 50_000
    stats_mass: float = 0.999        # per-beam statistics over the states holding this much of the mass
    hypotheses: int = 500
    hypothesis_mass: float = 0.99
    hypothesis_angle: float = math.radians(10.0)
    motion_states: int = 30_000
    nms_radius: float = 0.5
    nms_angle: float = math.radians(30.0)
    relocalize: bool = True
    inject_mass: float = 0.01
    inject_states: int = 30_000
    inject_radius: float = 1.0
    inject_angle: float = 0.3
    motion_deposits: int = 1_000_000
    pose_gain: float = 1.0
    beam_budget: int = 4_000_000
    inject_repeat: int = 20
    explore_states: int = 2000
    explore_scans: int = 200
    explore_mass: float = 1e-4
    explore_sure_mass: float = 0.95  # exploring stops once this much mass is near the most likely state ...
    explore_sure_scans: int = 30     # ... for this many scans in a row (0: explore for explore_scans)
    monitor_long_prob: float = 0.9
    monitor_fraction: float = 0.3
    monitor_scans: int = 6
    global_sample: int = 0           # > 0: a global start searches this many cells per scan (a bounded update)
    global_sample_scans: int = 20    # ... for this many scans (the belief is uniform but for what they found)
    people_radius: float = 0.6       # m: a reading ending this close to a tracked person's centre is the person
    people_max_fraction: float = 0.5  # people may take at most this fraction of the readings a scan would use
    people_short_min: float = 0.1    # ... those of them shorter than the map allows under more than this mass
    scan_match_iters: int = 0        # > 0: the estimate inside the mode's cell is the scan matched to the map
    scan_match_huber: float = 0.05   # m: Huber width of the match's distances
    scan_match_cutoff: float = 0.3   # m: endpoints farther than this from any solid are left out of the match
    scan_match_radius: float = 2.0   # cells (and heading cells): a matched pose farther from the mode is refused
    scan_match_all: bool = True      # match every reading of something (False: only those incorporated)
    scan_match_hold: bool = False    # no match: the estimate carried by odometry, if near the mode


@dataclass
class SensorSetup:
    """One range sensor as the localizer sees it: its model, tables and dist(ξ) in the model's bins."""

    name: str
    model: BeamModel
    tables: BeamTables
    dist: np.ndarray                 # (n_free, n_dirs) uint16 expected codes: spread level and distance bin
    n_dirs: int
    dist_cm: np.ndarray | None = field(default=None, repr=False)   # dist in cm (fits, diagnostics)
    spread: np.ndarray | None = field(default=None, repr=False)    # its spread inside each cell, m
    distance: np.ndarray | None = field(default=None, repr=False)  # (ny, nx) distance to its solids, m
    distance_grid: GridSpec | None = None                          # ... on this grid
    _dirs: dict = field(default_factory=dict, repr=False)

    def dir_index(self, grid: StateGrid, angles: np.ndarray) -> np.ndarray:
        key = (len(angles), np.asarray(angles, dtype=np.float64).round(9).tobytes())
        d = self._dirs.get(key)
        if d is None:
            if len(self._dirs) > 8:
                self._dirs.clear()
            d = direction_index(grid, self.n_dirs, angles)
            self._dirs[key] = d
        return d


@dataclass(frozen=True)
class Correction:
    """What one sensor update did (§3.1.2, §3.1.6)."""

    sensor: str
    labels: np.ndarray               # uint8 per beam (filters.LABEL_*)
    used: np.ndarray                 # bool per beam: incorporated into the belief
    stats: BeamStats
    mode: str                        # "global" (beam subset, every listed state) or "tracking"
    updated_states: int
    n_used: int
    relocalize: bool = False         # the belief was found inconsistent: mass re-injected
    reinitialized: bool = False      # every state vanished: re-initialised uniformly
    predictive: float = float("nan")  # mean log P(o_i) of the incorporated readings under the prior
    on_people: int = 0               # readings left out because they end on a tracked person


@dataclass(frozen=True)
class BeliefSummary:
    """The belief reduced to what other modules read (localize.belief)."""

    pose: np.ndarray                 # most likely pose, refined inside its cell
    cell_pose: np.ndarray            # centre of the most likely state
    mean: np.ndarray
    cov: np.ndarray
    entropy: float
    active_states: int
    updated_states: int
    hypotheses: np.ndarray           # (K, 4) x, y, theta, weight
    residual: float                  # mass not in any hypothesis
    max_probability: float
    peak_mass: float = 1.0           # mass within nms_radius / nms_angle of the most likely state


_SCRATCH: dict[int, tuple] = {}


def _scratch(n_states: int, deposits: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Zeroed accumulators over every state for the motion update (acc, mom, mark) and a touched list long
    enough for `deposits`; one set per grid size, shared by the localizers of a process (each update leaves
    them clean)."""
    sc = _SCRATCH.get(n_states)
    if sc is None:
        if len(_SCRATCH) > 2:
            _SCRATCH.clear()
        sc = (np.zeros(n_states), np.zeros((n_states, 3)), np.zeros(n_states, dtype=np.bool_),
              np.empty(0, dtype=np.int64))
        # written once here, so that the pages are mapped now: np.zeros leaves them to the first write, and
        # a motion update that first scatters a belief over the whole map (the end of a global search on a
        # real log's 9.5 million states, 315 MB of scratch) took a page fault per deposit, 0.7-0.85 s
        for a in sc[:3]:
            a.fill(0)
    acc, mom, mark, touched = sc
    need = min(n_states, deposits)
    if len(touched) < need:
        touched = np.empty(max(need, 2 * len(touched)), dtype=np.int64)
    _SCRATCH[n_states] = (acc, mom, mark, touched)
    return acc, mom, mark, touched


def validate_scan(ranges: np.ndarray, angles: np.ndarray, range_max: float,
                  expected_beams: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The scan as float64 arrays, or InvalidScan saying what is wrong with it."""
    r = np.asarray(ranges)
    a = np.asarray(angles)
    if r.ndim != 1 or r.size == 0:
        raise InvalidScan(f"expected a 1-d array of ranges, got shape {r.shape}")
    if expected_beams is not None and r.size != expected_beams:
        raise InvalidScan(f"expected {expected_beams} ranges, got {r.size}")
    if a.shape != r.shape:
        raise InvalidScan(f"expected one angle per range ({r.size}), got shape {a.shape}")
    r = r.astype(np.float64)
    a = a.astype(np.float64)
    bad = ~np.isfinite(r)
    if bad.any():
        raise InvalidScan(f"{int(bad.sum())} ranges are NaN or infinite (first at beam {int(np.argmax(bad))})")
    if (r < 0).any():
        raise InvalidScan(f"{int((r < 0).sum())} ranges are negative (first at beam {int(np.argmax(r < 0))})")
    if not np.isfinite(a).all():
        raise InvalidScan("beam angles must be finite")
    if not (math.isfinite(range_max) and range_max > 0):
        raise InvalidScan(f"expected a positive range_max, got {range_max!r}")
    return r, a


def odometry_delta(prev: tuple[float, float, float], pose: tuple[float, float, float], dt: float,
                   v_max: float, w_max: float, slack_m: float = 0.05,
                   slack_rad: float = 0.05) -> np.ndarray:
    """The motion (dx, dy, dθ) from `prev` to `pose`, in the frame of `prev` (§3.1.3).

    OdometryJump if it implies more than 1.5 times the robot's speed limits (plus slack) over dt.
    """
    if not all(math.isfinite(v) for v in (*prev, *pose)):
        raise OdometryJump("odometry pose is not finite")
    d = relative(prev, pose)
    trans = math.hypot(d[0], d[1])
    dt = max(dt, 0.0)
    if trans > 1.5 * v_max * dt + slack_m or abs(d[2]) > 1.5 * w_max * dt + slack_rad:
        raise OdometryJump(f"odometry moved {trans:.3f} m and {math.degrees(d[2]):.1f} deg in {dt:.3f} s, "
                           f"beyond the robot's limits ({v_max} m/s, {math.degrees(w_max):.0f} deg/s)")
    return d


class MarkovLocalizer:
    """The belief over the state grid and the three operations of Table 2: initialise, sense, move."""

    def __init__(self, grid: StateGrid, sensors: dict[str, SensorSetup], motion: MotionModel,
                 config: LocalizerConfig, rng: np.random.Generator) -> None:
        self.grid = grid
        self.sensors = sensors
        self.motion = motion
        self.config = config
        self.rng = rng
        self.filter: BeamFilter = make_filter(config.filter, config.entropy_random_fraction,
                                              config.distance_threshold, config.entropy_relative)
        self.monitor = ConsistencyMonitor(config.monitor_long_prob, config.monitor_fraction, config.monitor_scans)
        n = grid.n_states
        self.threshold = config.selective_threshold / n
        self._all = np.arange(n, dtype=np.int64)
        _scratch(n, config.motion_deposits)       # the motion update's scratch, mapped before the first update
        self.off: np.ndarray | None = None     # (listed, 3) centroid offsets from the cell centres; None: all 0
        self._carried: np.ndarray | None = None   # the last pose estimate, carried along by odometry
        self._last: tuple | None = None     # (setup, zbins, dir_idx, used beams, weight) of the last scan
        self.updated_states = 0
        self.scans = 0
        self.reset_global()

    # --- initialisation (§3.1.1) --------------------------------------------------------------------
    def reset_global(self) -> None:
        """Uniform over free space: the robot does not know where it is.

        With `global_sample` set (and a grid larger than it), no state is listed: every state holds the
        floor 1/N, and each of the next `global_sample_scans` scans lists a fresh random sample of that
        many states (sampled_search), so that each update costs a bounded tracking update, not one over
        the whole grid (§3.1.5's selective update applied to the start as well)."""
        n = self.grid.n_states
        self.monitor.reset()
        self._searching = 0
        self._carried = None
        self._exploring = self.config.explore_scans
        self._sure = 0
        self._fresh = None
        self.off = None
        k = self.config.global_sample
        if 0 < k < n // 4:
            self.states = np.zeros(0, dtype=np.int64)
            self.p = np.zeros(0)
            self.floor = 1.0 / n
            self.uniform = False
            self._global_search = self.config.global_sample_scans
            self._draw_search_sample()
            self._fresh = None
            return
        self._global_search = 0
        self.states = self._all
        self.p = np.full(n, 1.0 / n)
        self.floor = 0.0
        self.uniform = True

    @property
    def searching(self) -> int:
        """Scans left of a sampled global start (0: none under way)."""
        return self._global_search

    @property
    def lost(self) -> bool:
        """A global start or a re-localization is under way: the estimate may be anywhere."""
        return self._global_search > 0 or self._searching > 0 or self.uniform

    def _draw_search_sample(self, scan: tuple | None = None) -> None:
        """List fresh states at the floor's value (the belief is unchanged) for the scan about to be
        incorporated to weigh: a uniform sample of at most SEARCH_UNIFORM states, whose mean likelihood
        stands for that of every unlisted state (an unbiased estimate), so mass flows from the floor to the
        states that fit; and, coarse to fine, `global_sample` random cells each at its best heading under a
        few of the scan's beams (kernels.best_headings: one cached row of dist per cell, every heading), so
        that a cell near the robot is found with its heading rather than one state in n_theta."""
        n = self.grid.n_states
        k_uniform = min(SEARCH_UNIFORM, self.config.global_sample)
        parts = [np.unique(self.rng.integers(0, n, k_uniform))]
        if scan is not None:
            setup, zbins, dir_idx = scan
            uni = kernels.uniform_offsets(dir_idx, setup.n_dirs)
            cells = self.rng.integers(0, self.grid.n_free, self.config.global_sample)
            beams = np.linspace(0, len(zbins) - 1, SEARCH_BEAMS).round().astype(np.int64)
            best = np.empty(len(cells), dtype=np.int64)
            if uni is not None:
                kernels.best_headings(cells, self.grid.n_theta, setup.dist, uni[0], uni[1], zbins, beams,
                                      setup.tables.logp, best)
            else:                            # beam directions off the table's lattice (a real laser's angles)
                kernels.best_headings_idx(cells, self.grid.n_theta, setup.dist, dir_idx, zbins, beams,
                                          setup.tables.logp, best)
            parts.append(np.unique(best))
        uniform = parts[0]
        draw = np.unique(np.concatenate(parts))
        if len(self.states):
            draw = draw[~np.isin(draw, self.states, assume_unique=True)]
            uniform = uniform[~np.isin(uniform, self.states, assume_unique=True)]
        states = np.concatenate([self.states, draw])
        p = np.concatenate([self.p, np.full(len(draw), self.floor)])
        off = np.concatenate([self._offsets(), np.zeros((len(draw), 3))])
        order = np.argsort(states)
        self.states, self.p, self.off = states[order], p[order], off[order]
        self._fresh = np.isin(self.states, uniform, assume_unique=True)

    def reset_pose(self, x: float, y: float, theta: float) -> None:
        """A Dirac at the state containing the pose (eq. 3); OutsideMap if the pose is not in free space."""
        s = self.grid.state_of(x, y, theta)
        self.states = np.array([s], dtype=np.int64)
        self.p = np.ones(1)
        centre = self.grid.poses(self.states)[0]
        self.off = np.array([[x - centre[0], y - centre[1], float(normalize_angle(theta - centre[2]))]])
        self.floor = 0.0
        self.uniform = False
        self.monitor.reset()
        self._searching = 0
        self._carried = None
        self._exploring = 0
        self._sure = 0
        self._global_search = 0
        self._fresh = None

    def inject(self, mass: float, k: int | None = None, near: bool = True) -> bool:
        """P <- (1 - mass) P + mass / N: re-open the state space for the scans to search (recovery, §3.1.6).

        On a grid of at most `inject_states` unlisted states every state is listed (the next update is a
        global one). On a larger one the added mass stays uniform, in the floor, and a fresh random sample
        of `inject_states` states is listed just above the floor's value, so the scans weigh them against the
        belief: a re-localization costs a tracking update, not a global one, and repeated for
        `inject_repeat` scans it searches the space as the sensor-resetting of particle filters does.
        `k` states instead of inject_states; `near`: half of them around the estimate. Returns True when it
        sampled."""
        n = self.grid.n_states
        cfg = self.config
        k = cfg.inject_states if k is None else k
        if n - len(self.states) <= k:
            p = np.full(n, (1.0 - mass) * self.floor + mass / n)
            p[self.states] += (1.0 - mass) * (self.p - self.floor)
            if self.off is not None:
                off = np.zeros((n, 3))
                off[self.states] = self.off
                self.off = off
            self.states = self._all
            self.p = p / p.sum()
            self.floor = 0.0
            return False
        floor = (1.0 - mass) * self.floor + mass / n
        listed = (1.0 - mass) * self.p + mass / n
        k_near = k // 2 if near else 0
        draw = np.unique(np.concatenate([self._near_states(k_near), self.rng.integers(0, n, k - k_near)]))
        draw = draw[~np.isin(draw, self.states, assume_unique=True)]
        # the drawn states are listed at twice the floor's value, at least the threshold (a listed state is
        # never below it): above the floor, so that the motion update carries them too; the listed ones give
        # up what that takes
        v = max(2.0 * floor, self.threshold)
        rest = n - len(self.states) - len(draw)
        keep = 1.0 - v * len(draw) - floor * rest
        if keep <= 0 or float(listed.sum()) <= 0:
            return True
        listed *= keep / float(listed.sum())
        states = np.concatenate([self.states, draw])
        p = np.concatenate([listed, np.full(len(draw), v)])
        off = np.concatenate([self._offsets(), np.zeros((len(draw), 3))])
        order = np.argsort(states)
        self.states, self.p, self.off = states[order], p[order], off[order]
        self.floor = floor
        return True

    def _near_states(self, k: int) -> np.ndarray:
        """k states drawn around the most likely pose (σ inject_radius, inject_angle), those in free space:
        a belief the scans contradict is most often off by a little (a slip, a bad stretch of odometry)."""
        g, cfg = self.grid, self.config
        c = self.poses(slice(int(np.argmax(self.p)), int(np.argmax(self.p)) + 1))[0]
        x = c[0] + cfg.inject_radius * self.rng.standard_normal(k)
        y = c[1] + cfg.inject_radius * self.rng.standard_normal(k)
        th = c[2] + cfg.inject_angle * self.rng.standard_normal(k)
        ix, iy = g.grid.world_to_cell(x, y)
        ok = (ix >= 0) & (iy >= 0) & (ix < g.grid.nx) & (iy < g.grid.ny)
        cell = g.index[iy[ok], ix[ok]]
        k_th = np.floor((normalize_angle(th[ok]) - THETA0) / g.dtheta).astype(np.int64) % g.n_theta
        return (cell.astype(np.int64) * g.n_theta + k_th)[cell >= 0]

    @property
    def n_inactive(self) -> int:
        return self.grid.n_states - len(self.states)

    # --- motion (§3.1.3, eq. 7) -----------------------------------------------------------------------
    def predict(self, delta: np.ndarray, dt: float = 0.0) -> bool:
        """Convolve the belief with the motion model for a robot-frame motion (dx, dy, dθ) over dt seconds.

        Each state's mass moves from its centroid (the sub-cell remainder of earlier motions) and spreads
        over the model's quadrature nodes only (kernels.motion_deposit), so n small steps spread the belief
        as one step of the same total variance would. Only the mass above a level u moves: u is the floor
        (the uniform part stays uniform) or, when more than `motion_states` states are listed (after a
        global update or a re-localization), the probability of the motion_states-th most likely one, so
        that the update stays within the tracking budget; the nearly uniform rest stays where it is. When
        the moving states times the nodes exceed `motion_deposits` (a long step's wide kernel), the nodes
        thin out first, then the moving mass is resampled onto fewer states.
        Returns False when every state's mass left free space (the belief was re-initialised)."""
        dx, dy, dth = (float(v) for v in delta)
        if self._carried is not None:
            self._carried = np.asarray(compose(tuple(self._carried), (dx, dy, dth)), dtype=np.float64)
        trans = math.hypot(dx, dy)
        sig_t, sig_l, sig_r = self.motion.widths(trans, dth, dt)
        if self.uniform or (trans < 1e-6 and abs(dth) < 1e-7 and sig_t < 1e-6 and sig_r < 1e-7):
            return True
        g = self.grid
        # a long step's wide kernel on few nodes (still of the model's variance) when every node would cost
        # more than the update's budget: the belief becomes a comb of the nodes' spacing, which the next
        # updates fill in, rather than a slow update. Up to 161 nodes a side while the budget allows: a
        # belief of a few states turning fast (odometry catching up 85°, σ 34° over 2° heading cells) keeps
        # a node per heading cell or two instead of a comb 7° apart the scan falls between
        for k in (161, 81, 41, 21, 11, 5, 3):
            nodes_t, w_t = quadrature(sig_t, g.resolution, k)
            nodes_l, w_l = quadrature(sig_l, g.resolution, k)
            nodes_r, w_r = quadrature(sig_r, g.dtheta, k)
            moving = min(len(self.states), self.config.motion_states)
            if moving * len(nodes_t) * len(nodes_l) * len(nodes_r) <= self.config.motion_deposits:
                break
        tx, ty = (dx / trans, dy / trans) if trans > 1e-9 else (1.0, 0.0)
        off = self._offsets()
        excess = self.p - self.floor
        if not len(excess) or float(excess.max()) <= 0.0:
            return True                      # nothing above the uniform floor: a uniform belief stays uniform
        per_state = len(nodes_t) * len(nodes_l) * len(nodes_r)
        n = len(self.states)
        cap = self.config.motion_states
        stay = None
        if n > cap:
            part = np.argpartition(excess, n - cap - 1)
            top = part[n - cap:]
            level = float(excess[part[n - cap - 1]])
            move = excess[top] - level
            stay = excess.copy()
            stay[top] = level
            states_m, off_m = self.states[top], off[top]
        else:
            move, states_m, off_m = excess, self.states, off
        budget = max(1, self.config.motion_deposits // per_state)
        if len(states_m) > budget:
            # more mass to move than nodes to move it on: a systematic resample of it onto `budget` states
            # (each state drawn in proportion to its mass, the total unchanged), as a particle filter would
            cum = np.cumsum(move)
            pick = np.searchsorted(cum, (self.rng.random() + np.arange(budget)) * (cum[-1] / budget), side="right")
            pick = np.minimum(pick, len(move) - 1)
            states_m, off_m = states_m[pick], off_m[pick]
            move = np.full(budget, cum[-1] / budget)
        acc, mom, mark, touched = _scratch(g.n_states, len(states_m) * per_state + (n if stay is not None else 0))
        n_t, lost = kernels.motion_deposit(states_m, move, off_m, g.n_theta, g.cell_x, g.cell_y, g.index,
                                           g.grid.origin_x, g.grid.origin_y, g.resolution, THETA0, g.dtheta, tx, ty,
                                           trans, dth, nodes_t, w_t, nodes_l, w_l, nodes_r, w_r, acc, mom, mark,
                                           touched)
        sent = float(move.sum())
        if stay is not None and sent - lost > 0:
            # the part that stays, scaled as the moved part will be when the loss is renormalised away
            n_t = kernels.deposit_in_place(self.states, stay * ((sent - lost) / sent), off, acc, mom, mark,
                                           touched, n_t)
        out_s = touched[:n_t].copy()
        out_p = np.empty(n_t)
        out_off = np.empty((n_t, 3))
        kernels.gather_moments(out_s, acc, mom, mark, out_p, out_off)
        total = float(out_p.sum())
        target = 1.0 - self.floor * g.n_states
        if not (total > 0 and math.isfinite(total) and sent - lost > 0) or target <= 0:
            self.reset_global()
            return False
        out_p *= target / total
        self._keep(out_s, out_p + self.floor, out_off)
        return True

    def _offsets(self) -> np.ndarray:
        return np.zeros((len(self.states), 3)) if self.off is None else self.off

    def _keep(self, states: np.ndarray, p: np.ndarray, off: np.ndarray | None) -> None:
        """List the states at or above the threshold; the rest share the floor (§3.1.5)."""
        keep = p >= self.threshold
        if not keep.all():
            states, p = states[keep], p[keep]
            off = None if off is None else off[keep]
        if len(states) < self.grid.n_states and len(states) < self.config.global_states:
            order = np.argsort(states)
            states, p = states[order], p[order]
            off = None if off is None else off[order]
        self.states, self.p, self.off = states, p, off
        rest = self.grid.n_states - len(states)
        self.floor = max(0.0, (1.0 - float(p.sum())) / rest) if rest else 0.0
        self.uniform = False

    def poses(self, pick: np.ndarray | slice = slice(None)) -> np.ndarray:
        """(listed, 3) the centroid of each listed state's mass: its cell centre plus the sub-cell remainder."""
        ps = self.grid.poses(self.states[pick])
        if self.off is not None:
            ps += self.off[pick]
            ps[:, 2] = normalize_angle(ps[:, 2])
        return ps

    # --- perception (§3.1.2, eq. 4) -------------------------------------------------------------------
    def correct(self, sensor: str, ranges: np.ndarray, angles: np.ndarray, range_max: float,
                stride: int = 1, people: np.ndarray | None = None) -> Correction:
        """Incorporate one scan: filter its readings (§3.1.6), multiply by P(o | ξ), normalise (Table 2).

        `people` (M, 2): where people tracked over time stand at the scan's time (world frame); a reading
        that ends on one of them is a person, not the map, however well it fits some place of the belief
        (a visitor can read like a wall end seen from farther away), and is not incorporated (§3.1.6)."""
        setup = self.sensors[sensor]
        r, a = validate_scan(ranges, angles, range_max)
        nb = len(r)
        cfg = self.config
        zbins = setup.tables.measured_bins(r, min(range_max, setup.model.max_range))
        dir_idx = setup.dir_index(self.grid, a)
        sampled = self._global_search > 0
        if sampled:
            self._draw_search_sample((setup, zbins, dir_idx))
        global_mode = sampled or len(self.states) > cfg.global_states
        candidates = np.zeros(nb, dtype=np.bool_)
        if global_mode:
            step = max(1, int(math.ceil(nb / max(1, cfg.global_beams))))
        else:
            # at most `beam_budget` likelihood lookups per update (a belief spread by a long step)
            step = max(1, int(stride), int(math.ceil(len(self.states) * nb / cfg.beam_budget)))
        candidates[(self.scans % step)::step] = True
        self.scans += 1
        stats, ss = self._beam_stats(setup, zbins, dir_idx, candidates, r, range_max, global_mode)
        if ss is not None:
            used, probe = self.filter.select(stats, candidates, self.rng)
        else:
            used, probe = candidates.copy(), candidates
        n_people = 0
        if people is not None and not global_mode and not self.lost and self.filter.name != "none":
            on_person = self._people_gate(r, a, range_max, people, stats.p_short) & candidates
            n_people = int((on_person & used).sum())
            if n_people and n_people <= cfg.people_max_fraction * int(used.sum()):
                used = used & ~on_person
                probe = probe & ~on_person
            else:
                n_people = 0
        labels = beam_labels(candidates, used, stats, cfg.unexpected_gamma)
        beams = np.flatnonzero(used).astype(np.int64)
        n_updated = len(self.states)
        self.updated_states = n_updated
        weight = setup.tables.weight * (nb / max(1, int(candidates.sum())))
        with np.errstate(divide="ignore"):
            predictive = float(np.mean(np.log(stats.predictive[used]))) if ss is not None and len(beams) else math.nan
        if len(beams) == 0:
            return Correction(sensor, labels, used, stats, "global" if global_mode else "tracking", 0, 0,
                              predictive=predictive, on_people=n_people)
        ll = np.empty(len(self.states))
        uniform = kernels.uniform_offsets(dir_idx, setup.n_dirs) if self.states is self._all else None
        if uniform is not None:
            kernels.scan_loglik_all(self.grid.n_free, self.grid.n_theta, setup.dist, uniform[0], uniform[1], zbins,
                                    beams, setup.tables.logp, ll)
        else:
            kernels.scan_loglik(self.states, self.grid.n_theta, setup.dist, dir_idx, zbins, beams, setup.tables.logp,
                                ll)
        self._last = (setup, zbins, dir_idx, beams, weight, r, a)
        reinit = not self._posterior(ll, weight)
        if sampled:
            self._global_search -= 1
            self._fresh = None
        relocalize = False
        if not reinit and ss is not None and cfg.relocalize and not global_mode:
            relocalize = self.monitor.observe(stats, probe)
            if relocalize:
                self.monitor.reset()
                self._searching = cfg.inject_repeat
        if not reinit and cfg.relocalize and self._searching > 0:
            self._searching -= 1
            if not self.inject(cfg.inject_mass):
                self._searching = 0              # every state is listed: one global update searches them all
        elif not reinit and cfg.relocalize and self._exploring > 0 and not global_mode \
                and self.n_inactive > cfg.explore_states:
            # while the robot has not been found for sure (after a global start or a re-localization), a
            # few random states at a trace of mass every scan: a place the belief lost early (the mirror
            # image of a corridor, which the grid's discretisation may fit a little better scan after
            # scan) can win back as soon as the scans tell the two apart
            self._exploring -= 1
            if self._found():
                self._exploring = 0
            else:
                self.inject(cfg.explore_mass, cfg.explore_states, near=False)
        if relocalize:
            self._exploring = cfg.explore_scans
            self._sure = 0
        return Correction(sensor, labels, used, stats, "global" if global_mode else "tracking", n_updated,
                          len(beams), relocalize, reinit, predictive, n_people)

    def _found(self) -> bool:
        """The robot is found for sure: explore_sure_mass of the mass near the most likely state, scan after
        scan for explore_sure_scans. Then exploring stops: its random states at a trace of mass are there to
        win back a place the belief lost early, but once the belief has held one place for that long, a
        stretch the scans fit badly (odometry frozen while the robot moves, as real logs have) would
        otherwise hand the belief to whichever random state fits that stretch best."""
        cfg = self.config
        if cfg.explore_sure_scans <= 0:
            return False
        j = int(np.argmax(self.p))
        near = self.peak_mass(self.poses(slice(j, j + 1))[0]) / max(float(self.p.sum()), 1e-300)
        self._sure = self._sure + 1 if near >= cfg.explore_sure_mass else 0
        return self._sure >= cfg.explore_sure_scans

    def _people_gate(self, r: np.ndarray, a: np.ndarray, range_max: float, people: np.ndarray,
                     p_short: np.ndarray) -> np.ndarray:
        """The readings the people gate leaves out (§3.1.6): those ending on a tracked person that part of the
        belief's mass (P_short > people_short_min) finds shorter than the map allows. A person can read like
        a wall end seen from farther away, and such a reading, expected under some of the mass only, pulls
        the belief toward that part (the crowd's slide along a wall); one the belief expects under nearly
        all of its mass (a wall right behind the person) cannot pull it and stays. In a crowd most readings
        end near someone (300 of 360 at 40 visitors): gating them all left too few to judge by, and the
        gate was switched off exactly where it is needed."""
        on = self._on_people(r, a, range_max, people)
        with np.errstate(invalid="ignore"):
            sure = np.asarray(p_short) <= self.config.people_short_min     # NaN (not computed): gated
        return on & ~sure

    def _on_people(self, r: np.ndarray, a: np.ndarray, range_max: float, people: np.ndarray) -> np.ndarray:
        """Which readings end within people_radius of a person (M, 2), seen from the pose the belief had
        before this scan (the last estimate carried by odometry); none without one."""
        q = np.asarray(people, dtype=np.float64).reshape(-1, 2)
        if self._carried is None or not len(q):
            return np.zeros(len(r), dtype=np.bool_)
        return kernels.ends_near(r, a, float(range_max), self._carried, q, self.config.people_radius)

    def _posterior(self, loglik: np.ndarray, weight: float) -> bool:
        """P <- α P(o | ξ) P over the listed states (the floor is not updated); False if it degenerated."""
        m, total = kernels.posterior(self.p, loglik, weight, self.uniform)
        mass = 1.0 - self.floor * self.n_inactive
        if not (math.isfinite(m) and total > 0 and math.isfinite(total)):
            self.reset_global()
            return False
        if self._fresh is not None and self._fresh.any():
            # a sampled global start: the unlisted states are weighed by the fresh sample's mean (each held
            # the floor, as every unlisted state does), so the floor gives up mass to the states that fit
            rest = loglik[self._fresh].mean() * self.n_inactive
            loglik *= 1.0 / (total + rest)
            self._keep(self.states, loglik, self.off)
            return True
        if mass <= 0:
            self.reset_global()
            return False
        loglik *= mass / total
        self._keep(self.states, loglik, self.off)
        return True

    def _beam_stats(self, setup: SensorSetup, zbins: np.ndarray, dir_idx: np.ndarray, candidates: np.ndarray,
                    r: np.ndarray, range_max: float, global_mode: bool) -> tuple[BeamStats, np.ndarray | None]:
        """Per-beam statistics under the belief, over the listed states (or, in global mode, the most
        probable `stats_states` of them if they hold most of the mass); None where not computable."""
        nb = len(zbins)
        nan = np.full(nb, np.nan)
        is_max = zbins == setup.tables.n_bins
        states, p = self.states, self.p
        if global_mode or len(states) > self.config.stats_states:
            m = self.config.stats_states
            if self.uniform or len(states) <= m:
                return BeamStats(nan, nan.copy(), nan.copy(), nan.copy(), is_max), None
            top = np.argpartition(p, len(p) - m)[len(p) - m:]
            if float(p[top].sum()) < 0.5:
                return BeamStats(nan, nan.copy(), nan.copy(), nan.copy(), is_max), None
            states, p = states[top], p[top]
        if len(states) > 256 and self.config.stats_mass < 1.0:
            # the states holding all but 1 - stats_mass of the mass: the statistics are expectations under P,
            # and the states at a trace of mass (those exploring, §3.1.6) change them by no more than that
            order = np.argsort(-p, kind="stable")
            cum = np.cumsum(p[order])
            k = min(len(p), int(np.searchsorted(cum, self.config.stats_mass * cum[-1])) + 1)
            if k < len(p):
                states, p = states[order[:k]], p[order[:k]]
        p = p / p.sum()
        beams = np.flatnonzero(candidates)
        acc = kernels.beam_stats(states, p, self.grid.n_theta, setup.dist, dir_idx, zbins, setup.tables.stats,
                                 N_CHUNKS, beams)
        acc = acc.sum(axis=0)
        with np.errstate(divide="ignore", invalid="ignore"):
            h0 = float(-np.sum(p * np.log(p)))
            z = acc[:, 0]
            h_post = np.log(z) - acc[:, 1] / z
        out = [nan.copy() for _ in range(4)]
        out[0][beams] = z
        out[1][beams] = h_post - h0
        out[2][beams] = acc[:, 2]
        out[3][beams] = acc[:, 3]
        return BeamStats(out[0], out[1], out[2], out[3], is_max, h0), states

    # --- summaries ------------------------------------------------------------------------------------
    def entropy(self) -> float:
        """H(P) = -Σ P log P over all states, in nats (eq. 9; the floor's states counted too)."""
        p = self.p[self.p > 0]
        h = float(-np.sum(p * np.log(p)))
        if self.floor > 0:
            h -= self.n_inactive * self.floor * math.log(self.floor)
        return h

    def marginal_xy(self) -> np.ndarray:
        """P(x, y) = Σ_θ P(x, y, θ) on the spatial grid, (ny, nx); NaN outside free space."""
        g = self.grid
        c = self.states // g.n_theta
        per_cell = np.bincount(c, weights=self.p - self.floor, minlength=g.n_free) + self.floor * g.n_theta
        out = np.full(g.grid.shape, np.nan)
        out[g.free] = per_cell[g.index[g.free]]
        return out

    def summary(self) -> BeliefSummary:
        """Most likely pose (refined inside its cell), mean, covariance, entropy and K hypotheses."""
        g = self.grid
        j = int(np.argmax(self.p))
        s_best = int(self.states[j])
        cell_pose = g.poses(np.array([s_best]))[0]
        pose = self._matched(None, cell_pose)          # from the carried estimate, if near the mode
        if pose is None:
            refined = self._refine(s_best, cell_pose)
            pose = self._matched(refined, cell_pose)
            if pose is None:
                # no match (most readings far from the map's solids: a person close by, a scan taken while
                # turning fast) from either start: the estimate carried by odometry, if near the mode, is
                # a better answer than the mode's cell (Intel raw 6132: the mode one cell off, refined
                # 0.27 m from where the scans before and after place the robot)
                pose = self._carried.copy() if self.config.scan_match_hold and self._near_mode(
                    self._carried, cell_pose) else refined
        pose = self._smoothed(pose)
        w = self.p / self.p.sum()
        every = len(self.states) <= 2_000_000
        if not every:
            pick = np.argpartition(w, len(w) - 200_000)[len(w) - 200_000:]
        else:
            pick = slice(None)
        ps = self.poses(pick)
        ww = w[pick] / w[pick].sum()
        mx, my = float(ww @ ps[:, 0]), float(ww @ ps[:, 1])
        mt = float(math.atan2(ww @ np.sin(ps[:, 2]), ww @ np.cos(ps[:, 2])))
        dev = np.column_stack([ps[:, 0] - mx, ps[:, 1] - my, normalize_angle(ps[:, 2] - mt)])
        cov = (dev * ww[:, None]).T @ dev
        # every listed state's pose, computed once for the mean, the hypotheses and the peak's mass
        hyp = self._hypotheses(ps if every and len(self.states) <= 200_000 else None)
        peak = self.peak_mass(cell_pose, ps if every else None) if every else float(self.p[j])
        return BeliefSummary(pose, cell_pose, np.array([mx, my, mt]), cov, self.entropy(), len(self.states),
                             self.updated_states, hyp, max(0.0, 1.0 - float(hyp[:, 3].sum())), float(self.p[j]),
                             peak)

    def _hypotheses(self, poses: np.ndarray | None = None) -> np.ndarray:
        """The belief as a compact sample for the virtual sensors (§4.1.2, eq. 22): its mass gathered per
        spatial cell of the grid and heading sector of `hypothesis_angle`, at each bin's centroid, the
        heaviest bins first until they hold `hypothesis_mass` of all the mass (at most `hypotheses` bins).
        A belief spread over a metre is hundreds of bins, not one cluster: it reads as uncertain.
        `poses`: every listed state's pose (self.poses()), if at hand (at most 200,000 states)."""
        cfg, g = self.config, self.grid
        n = len(self.states)
        m = min(n, 200_000)
        pick = np.argpartition(self.p, n - m)[n - m:] if m < n else slice(None)
        p = self.p[pick]
        sectors = max(1, int(round(cfg.hypothesis_angle / g.dtheta)))
        c, k = np.divmod(self.states[pick], g.n_theta)
        n_sec = -(-g.n_theta // sectors)
        key = c * n_sec + k // sectors
        uniq, inv = np.unique(key, return_inverse=True)
        w = np.bincount(inv, weights=p)
        ps = self.poses(pick) if poses is None else poses
        # headings: the mean offset from each sector's first heading centre (a sector spans under 180°)
        ref = g.theta((uniq % n_sec) * sectors)
        dth = normalize_angle(ps[:, 2] - ref[inv])
        out = np.empty((len(uniq), 4))
        out[:, 0] = np.bincount(inv, weights=p * ps[:, 0]) / w
        out[:, 1] = np.bincount(inv, weights=p * ps[:, 1]) / w
        out[:, 2] = normalize_angle(ref + np.bincount(inv, weights=p * dth) / w)
        out[:, 3] = w
        order = np.argsort(-w, kind="stable")
        need = cfg.hypothesis_mass * (float(self.p.sum()) + self.floor * self.n_inactive)
        k_max = int(np.searchsorted(np.cumsum(w[order]), need) + 1)
        return out[order[:min(k_max, cfg.hypotheses, len(order))]]

    def peak_mass(self, pose: np.ndarray, poses: np.ndarray | None = None) -> float:
        """The mass within nms_radius and nms_angle of a pose (how concentrated the belief is around it);
        `poses`: every listed state's pose (self.poses()), if at hand."""
        ps = self.poses() if poses is None else poses
        near = ((ps[:, 0] - pose[0]) ** 2 + (ps[:, 1] - pose[1]) ** 2 <= self.config.nms_radius ** 2) & \
            (np.abs(normalize_angle(ps[:, 2] - pose[2])) <= self.config.nms_angle)
        return float(self.p[near].sum())

    def _smoothed(self, refined: np.ndarray) -> np.ndarray:
        """The refined position blended with the last estimate carried by odometry (gain pose_gain; 1: off):
        the refinement of one scan is noisy within its cell, odometry over one step is not (its heading is,
        on real robots: the heading is the refined one). A refined pose more than a cell or a heading cell
        from the carried one starts afresh."""
        k = self.config.pose_gain
        prev = self._carried
        if k >= 1.0 or prev is None or math.hypot(refined[0] - prev[0], refined[1] - prev[1]) > self.grid.resolution \
                or abs(float(normalize_angle(refined[2] - prev[2]))) > self.grid.dtheta:
            out = np.array(refined, dtype=np.float64)
        else:
            out = np.array([prev[0] + k * (refined[0] - prev[0]), prev[1] + k * (refined[1] - prev[1]), refined[2]])
        self._carried = out
        return out

    def _matched(self, start: np.ndarray | None, cell_pose: np.ndarray) -> np.ndarray | None:
        """The pose near the belief's mode where the last scan's readings lie closest to the map's solids
        (kernels.scan_match on the sensor's distance field), from `start` or (None) from the last estimate
        carried by odometry: the grid's cell is the belief's answer, the scan says where inside it. None
        (no match) when off, without a start near the mode, beyond scan_match_radius cells or heading
        cells from the mode's centre, or with fewer than half the readings near a solid."""
        cfg = self.config
        if cfg.scan_match_iters <= 0 or self._last is None:
            return None
        setup, zbins, _, beams, _, r, a = self._last
        if setup.distance is None or setup.distance_grid is None:
            return None
        start = self._carried if start is None else start
        if not self._near_mode(start, cell_pose):
            return None
        use = np.flatnonzero(zbins < setup.tables.n_bins) if cfg.scan_match_all else \
            beams[zbins[beams] < setup.tables.n_bins]     # readings of something, not max range
        if len(use) < 3:
            return None
        fg = setup.distance_grid
        lx, ly = r[use] * np.cos(a[use]), r[use] * np.sin(a[use])
        out = np.empty(5)
        kernels.scan_match(setup.distance, fg.origin_x, fg.origin_y, fg.resolution, lx, ly, float(start[0]),
                           float(start[1]), float(start[2]), cfg.scan_match_huber, cfg.scan_match_cutoff,
                           cfg.scan_match_iters, out)
        if not (self._near_mode(out, cell_pose) and out[4] >= 0.5 * len(use)):
            return None
        return np.array([out[0], out[1], float(normalize_angle(out[2]))])

    def _near_mode(self, p: np.ndarray | None, cell_pose: np.ndarray) -> bool:
        """A pose within scan_match_radius cells and heading cells of the mode's centre."""
        g = self.grid
        lim, lim_t = self.config.scan_match_radius * g.resolution, self.config.scan_match_radius * g.dtheta
        return p is not None and bool(np.all(np.isfinite(p[:3])) and abs(p[0] - cell_pose[0]) <= lim
                                      and abs(p[1] - cell_pose[1]) <= lim
                                      and abs(float(normalize_angle(p[2] - cell_pose[2]))) <= lim_t)

    def _refine(self, s_best: int, cell_pose: np.ndarray) -> np.ndarray:
        """Sub-cell estimate: the peak of a quadratic fitted to the last scan's log-likelihood over the
        3 x 3 x 3 states around the most likely one (clipped to that state's cell)."""
        if self._last is None:
            return cell_pose
        setup, zbins, dir_idx, beams, weight = self._last[:5]
        g = self.grid
        ix, iy, k = (int(v[0]) for v in g.cells(np.array([s_best])))
        # the stencil's states at once (dk, dy, dx order, as _STENCIL): -1 outside the free space
        x, y = ix + _STENCIL[:, 0], iy + _STENCIL[:, 1]
        inside = (x >= 0) & (y >= 0) & (x < g.grid.nx) & (y < g.grid.ny)
        c = np.full(len(_STENCIL), -1, dtype=np.int64)
        c[inside] = g.index[y[inside], x[inside]]
        ok = c >= 0
        if int(ok.sum()) < 15:
            return cell_pose
        sts = c[ok] * g.n_theta + (k + _STENCIL[ok, 2]) % g.n_theta
        ll = np.empty(len(sts))
        kernels.scan_loglik(sts, g.n_theta, setup.dist, dir_idx, zbins, beams, setup.tables.logp, ll)
        peak = _quadratic_peak(_STENCIL_F[ok], ll - ll.max(), _STENCIL_PINV if ok.all() else None)
        if peak is None:
            return cell_pose
        return np.array([cell_pose[0] + peak[0] * g.resolution, cell_pose[1] + peak[1] * g.resolution,
                         float(normalize_angle(cell_pose[2] + peak[2] * g.dtheta))])


def _design(u: np.ndarray) -> np.ndarray:
    """The quadratic's design matrix at offsets u (N, 3): 1, x, y, t, x², y², t², xy, xt, yt."""
    x, y, t = u[:, 0], u[:, 1], u[:, 2]
    return np.column_stack([np.ones(len(u)), x, y, t, x * x, y * y, t * t, x * y, x * t, y * t])


# the 3 x 3 x 3 stencil of _refine (dk outermost, then dy, dx) and, for the full stencil, the least-squares
# solution's matrix (the design has full rank: lstsq's answer to a few ulp, without its per-call cost)
_STENCIL = np.array([(dx, dy, dk) for dk in (-1, 0, 1) for dy in (-1, 0, 1) for dx in (-1, 0, 1)], dtype=np.int64)
_STENCIL_F = _STENCIL.astype(np.float64)
_STENCIL_PINV = np.linalg.pinv(_design(_STENCIL_F))


def _peak3(bx: float, by: float, bt: float, cxx: float, cyy: float, ctt: float, cxy: float, cxt: float,
           cyt: float) -> tuple[float, float, float] | None:
    """The stationary point -H⁻¹ b of the quadratic b·u + ½ uᵀ H u (H from the coefficients of x², y², t²,
    xy, xt, yt) when H is negative definite (Sylvester's criterion), by the adjugate; None otherwise (also
    for NaN). The 3 x 3 case in closed form: numpy's eigvalsh and solve cost ~40 µs a call in Python."""
    a11, a22, a33, a12, a13, a23 = 2.0 * cxx, 2.0 * cyy, 2.0 * ctt, cxy, cxt, cyt
    m11, m12, m13 = a22 * a33 - a23 * a23, a13 * a23 - a12 * a33, a12 * a23 - a13 * a22
    det = a11 * m11 + a12 * m12 + a13 * m13
    if not (a11 < 0.0 and a11 * a22 - a12 * a12 > 0.0 and det < 0.0):
        return None
    m22, m23, m33 = a11 * a33 - a13 * a13, a12 * a13 - a11 * a23, a11 * a22 - a12 * a12
    return (-(m11 * bx + m12 * by + m13 * bt) / det, -(m12 * bx + m22 * by + m23 * bt) / det,
            -(m13 * bx + m23 * by + m33 * bt) / det)


def _quadratic_peak(u: np.ndarray, f: np.ndarray, pinv: np.ndarray | None = None) -> np.ndarray | None:
    """Offset (in cells, clipped to ±0.5) of the maximum of a quadratic fitted to f at offsets u (N, 3).

    The full quadratic when its Hessian is negative definite; otherwise, axis by axis, a parabola along
    each axis where it is concave (no offset along the others). `pinv`: the design's pseudo-inverse, if known."""
    coef = pinv @ f if pinv is not None else np.linalg.lstsq(_design(u), f, rcond=None)[0]
    b = coef[1:4]
    peak = _peak3(*(float(v) for v in coef[1:]))
    if peak is not None:
        return np.clip(np.array(peak), -REFINE_LIMIT, REFINE_LIMIT)
    diag = np.array([2 * coef[4], 2 * coef[5], 2 * coef[6]])
    if not np.all(np.isfinite(diag)):
        return None
    out = np.zeros(3)
    for a in range(3):
        if diag[a] < 0:
            out[a] = np.clip(-b[a] / diag[a], -REFINE_LIMIT, REFINE_LIMIT)
    return out
