"""µDWA, the model-based dynamic window algorithm of RHINO's collision avoidance (paper §4.1, Figs. 14-19).

Every cycle (0.25 s, §4.1.1) the robot picks a translational and rotational velocity (v, w):
  1. the dynamic window: the velocities reachable within the cycle under the torque limits;
  2. hard constraints: outside the window is ruled out (torque), and so is every pair whose circular
     arc the robot could not stop on before the nearest obstacle point (safety);
  3. soft constraints: alpha * heading toward the target + beta * forward clearance + gamma * speed;
     the best admissible pair wins.
Obstacle points come from the real sensors (laser, sonar, infrared, tactile) and from virtual sensors
(§4.1.2): for each virtual beam the largest distance that, with 99 % probability under the belief,
underestimates the true distance to the nearest map obstacle no sensor sees (eqs. 21-24), and the
operational boundary as a virtual obstacle too. Without virtual sensors this is the purely
sensor-based DWA, the baseline.

Frames: the robot frame has x forward, y left (metres, radians, counter-clockwise positive).
Pure: arrays and dataclasses in and out; the hot loops are in `services.colli.kernels`.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, replace
from typing import Protocol

import numpy as np

from services.colli import kernels
from shared.geometry import GridSpec, inverse, relative, transform_points
from shared.gridmaps import clearance_window
from shared.museum import CadMap
from shared.robot import DEFAULT_ROBOT

# Kinds of obstacle points (ColliState.obstacle_kind).
LASER, SONAR, INFRARED, TACTILE, VIRTUAL, BOUNDARY, PREDICTED = range(7)
KIND_NAMES = ("laser", "sonar", "infrared", "tactile", "virtual", "boundary", "predicted")
MIN_TARGET = 0.3          # m: the nearest a target on the path may lie
_COS_FREE = math.cos(math.radians(45.0))   # a target this far off straight ahead does not slow the robot


# --------------------------------------------------------------------------------------------------
# Errors

class ColliError(ValueError):
    """Base of colli's typed errors; `code` is stable (messages, HTTP)."""

    code = "colli_error"


class InvalidParameters(ColliError):
    """A parameter set that cannot be used (non-positive limits, empty grids, weights out of range)."""

    code = "invalid_parameters"


class InvalidReading(ColliError):
    """Sensor readings, poses or hypotheses of the wrong shape or with NaN where numbers are needed."""

    code = "invalid_reading"


# --------------------------------------------------------------------------------------------------
# Parameters

@dataclass(frozen=True)
class DwaParams:
    """µDWA's parameters (§4.1.1); units m, s, rad. The defaults are RHINO's B21 (shared.robot)."""

    radius: float = DEFAULT_ROBOT.radius
    margin: float = 0.06                  # added to the radius around every obstacle point
    boundary_clearance: float = 0.2       # how close the centre may come to the operational boundary
    pose_slack: float = 0.075             # half a belief cell: the true pose lies anywhere in its cell
    v_max: float = DEFAULT_ROBOT.v_max
    w_max: float = DEFAULT_ROBOT.w_max
    acc_trans: float = DEFAULT_ROBOT.acc_trans
    acc_rot: float = DEFAULT_ROBOT.acc_rot
    dt: float = 0.25                      # the cycle: the window is what the torque limits reach in it
    reaction: float = 0.25                # s driven at the chosen velocity before braking could begin
    brake_factor: float = 0.8             # the safety constraint plans braking at this share of the torque limit
    comfort_decel: float = 0.35           # m/s^2: speed beyond a stop this gentle within the free arc scores less
    window_n_v: int = 31
    window_n_w: int = 31
    space_n_v: int = 13                   # the whole velocity space, for the collgraph picture (Fig. 17)
    space_n_w: int = 25
    clearance_cap: float = 2.5            # m of free arc beyond which clearance counts as full
    heading_weight: float = 1.0           # alpha
    clearance_weight: float = 0.1         # beta
    velocity_weight: float = 0.5          # gamma
    people_slow: float = 3.5              # m from the robot's rim within which people ahead slow it
    people_margin: float = 0.05           # m the robot keeps from a person on top of its stopping distance
    people_cone: float = math.radians(88.0)   # people within this of straight ahead slow it
    people_corridor: float = 0.8          # m either side of the line ahead: the nearest person "ahead"
    people_turn: float = 0.0              # m/s a person ahead, standing or walking away, may turn back toward it at
    #                                       (0.3 held the robot among the corridor museum's crowd: 180 s, not 38 s)
    people_space: float = 0.0             # m of personal space kept round people at a standstill (§5.3) ...
    people_space_gain: float = 0.25       # ... plus this many m per m/s of the robot's speed toward them ...
    people_space_side: float = 0.5        # ... and this share of it beside the robot (none straight behind)
    predict_noise: float = 0.3            # m/s: a person tracked slower than this is standing (no sweep)
    predict_speed: float = 1.6            # m/s: the fastest a person is predicted to walk
    predict_step: float = 0.25            # s between the predicted positions of a walking person
    goal_creep: float = 0.12              # m/s the robot may still creep at when almost at its goal
    touch_tolerance: float = 0.01         # m a point already inside its radius may still come closer
    spacing: float = 0.08                 # m between obstacle points kept along one contour
    brace: float = 1.5                    # m from the boundary within which any push toward it is braced
    brace_range: float = 6.0              # m: a push toward a boundary this near (along the push) is braced
    press: float = 0.15                   # m from the rim within which a reading counts as pressing
    pushed_speed: float = 0.05            # m/s (odometry) below which the robot stands still
    push_speed: float = 0.15              # m/s backwards (odometry) at which it is being pushed
    brace_hold: float = 2.0               # s a brace lasts after the last press
    yield_after: float = 3.0              # s standing still with people pressing before it makes way
    yield_hold: float = 4.0               # s it drives away from them ...
    yield_speed: float = 0.3              # ... at most this fast (m/s): people stand all round it
    yield_clear: float = 1.0              # m toward its target free of people: it goes on rather than makes way

    def __post_init__(self) -> None:
        positive = ("radius", "v_max", "w_max", "acc_trans", "acc_rot", "dt", "clearance_cap", "people_slow",
                    "comfort_decel", "people_cone", "predict_step")
        for name in positive:
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise InvalidParameters(f"{name}: expected a positive number, got {v!r}")
        for name in ("margin", "boundary_clearance", "pose_slack", "reaction", "spacing", "brace", "brace_range",
                     "press", "pushed_speed", "push_speed", "brace_hold", "yield_after", "yield_hold", "yield_speed",
                     "yield_clear", "heading_weight",
                     "clearance_weight", "velocity_weight", "people_margin", "people_corridor",
                     "goal_creep", "touch_tolerance", "people_space", "people_space_gain", "predict_noise",
                     "people_space_side", "people_turn",
                     "predict_speed"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise InvalidParameters(f"{name}: expected a number >= 0, got {v!r}")
        for name in ("window_n_v", "window_n_w", "space_n_v", "space_n_w"):
            v = getattr(self, name)
            if not (isinstance(v, int) and 2 <= v <= 401):
                raise InvalidParameters(f"{name}: expected an int in [2, 401], got {v!r}")
        if not (math.isfinite(self.brake_factor) and 0.1 <= self.brake_factor <= 1.0):
            raise InvalidParameters(f"brake_factor: expected a fraction in [0.1, 1], got {self.brake_factor!r}")
        if self.people_space_side > 1.0:
            raise InvalidParameters(f"people_space_side: expected a share in [0, 1], got {self.people_space_side!r}")
        if self.people_cone > math.pi / 2:
            raise InvalidParameters(f"people_cone: expected an angle up to 90 degrees, got {self.people_cone!r}")

    @property
    def obstacle_radius(self) -> float:
        """How close the centre may come to an obstacle point: the robot's radius plus the margin."""
        return self.radius + self.margin

    def personal_space(self, v: float) -> float:
        """The room (m, beyond the margin) kept round a person when driving at v (§5.3: people are slowed
        for, never touched): people_space at a standstill, growing with the speed."""
        return self.people_space + self.people_space_gain * max(float(v), 0.0)

    def personal_space_at(self, xy: np.ndarray, v: float) -> np.ndarray:
        """The personal space (m, beyond the margin) kept round each person point (N, 2, robot frame) when
        driving at v: personal_space(v) straight ahead, people_space_side of its speed share straight beside
        (s + (1 - s) cos(bearing) in between), fading to the standstill room straight behind (s (1 + cos)).
        Beside the robot, driving on approaches nobody, but the robot passes them at its speed and a person
        who sways or steps out would meet it at that speed: the faster it passes, the wider (an escort
        walking half a metre beside a robot at 0.8 m/s keeps 0.1 m more and does not make it brake)."""
        q = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        rho = np.hypot(q[:, 0], q[:, 1])
        c = np.clip(q[:, 0] / np.maximum(rho, 1e-9), -1.0, 1.0)
        side = self.people_space_side
        share = np.where(c >= 0.0, side + (1.0 - side) * c, side * (1.0 + c))
        return self.people_space + self.people_space_gain * max(float(v), 0.0) * share

    def stopping_time(self, v: float) -> float:
        """s until the robot, driving at v now, could stand still: the reaction plus braking as planned."""
        return self.reaction + max(float(v), 0.0) / (self.brake_factor * self.acc_trans)

    def braking_need(self, v: float, w: float) -> float:
        """Arc length needed to stop from (v, w) after the reaction time (the safety constraint)."""
        b = self.brake_factor
        t_stop = max(v / (b * self.acc_trans), abs(w) / (b * self.acc_rot))
        return v * self.reaction + 0.5 * v * t_stop


# --------------------------------------------------------------------------------------------------
# The dynamic window (§4.1.1, Fig. 17)

@dataclass(frozen=True)
class Window:
    """The velocities reachable within the next cycle: [v_lo, v_hi] x [w_lo, w_hi]."""

    v_lo: float
    v_hi: float
    w_lo: float
    w_hi: float

    def as_array(self) -> np.ndarray:
        return np.array([self.v_lo, self.v_hi, self.w_lo, self.w_hi], dtype=np.float64)

    def contains(self, v: float, w: float, tol: float = 1e-9) -> bool:
        return self.v_lo - tol <= v <= self.v_hi + tol and self.w_lo - tol <= w <= self.w_hi + tol


def dynamic_window(v: float, w: float, params: DwaParams, v_limit: float | None = None) -> Window:
    """The torque constraint: what the accelerations reach within dt, clipped to 0 <= v <= limit, |w| <= w_max.

    A robot moving faster than the limit (the mode changed, or it was pushed) cannot get below it in
    one cycle: its window then holds only the hardest braking, v - acc * dt.
    """
    if not (math.isfinite(v) and math.isfinite(w)):
        raise InvalidReading(f"current velocity must be finite, got v={v!r}, w={w!r}")
    p = params
    limit = p.v_max if v_limit is None else min(max(v_limit, 0.0), p.v_max)
    dv, dw = p.acc_trans * p.dt, p.acc_rot * p.dt
    v_lo = max(0.0, v - dv)
    v_hi = max(v_lo, min(v + dv, limit))
    # A robot spun beyond w_max (by a push) can only brake toward it: the window shrinks to its edge.
    w = min(max(w, -p.w_max - dw), p.w_max + dw)
    w_lo = max(-p.w_max, w - dw)
    w_hi = min(p.w_max, w + dw)
    return Window(v_lo, v_hi, w_lo, w_hi)


def _linspace(lo: float, hi: float, n: int) -> np.ndarray:
    """np.linspace(lo, hi, n) for n >= 2, the same values without its generality (it costs 10-20 µs a call)."""
    y = np.arange(n, dtype=np.float64)
    delta = float(hi) - float(lo)
    step = delta / (n - 1)
    if step == 0:
        y /= n - 1
        y *= delta
    else:
        y *= step
    y += lo
    y[-1] = hi
    return y


def window_grid(window: Window, params: DwaParams) -> tuple[np.ndarray, np.ndarray]:
    """The velocities evaluated inside the window: window_n_v x window_n_w, edges included."""
    return (_linspace(window.v_lo, window.v_hi, params.window_n_v),
            _linspace(window.w_lo, window.w_hi, params.window_n_w))


@functools.lru_cache(maxsize=8)
def _space_grid(params: DwaParams) -> tuple[np.ndarray, np.ndarray]:
    vs, ws = _linspace(0.0, params.v_max, params.space_n_v), _linspace(-params.w_max, params.w_max, params.space_n_w)
    vs.setflags(write=False)
    ws.setflags(write=False)
    return vs, ws


def space_grid(params: DwaParams) -> tuple[np.ndarray, np.ndarray]:
    """The whole velocity space 0..v_max x -w_max..w_max (the collgraph picture, Fig. 17); read-only arrays,
    one pair per parameter set."""
    return _space_grid(params)


def controlled_stop(v: float, w: float, params: DwaParams) -> tuple[float, float]:
    """The next command of a stop at the torque limits: both velocities one cycle's braking closer to 0."""
    dv, dw = params.acc_trans * params.dt, params.acc_rot * params.dt
    v_next = max(0.0, v - dv) if v >= 0 else min(0.0, v + dv)
    w_next = max(0.0, w - dw) if w >= 0 else min(0.0, w + dw)
    return v_next, w_next


# --------------------------------------------------------------------------------------------------
# Obstacle points from real readings (§4.1.2)

@dataclass(frozen=True)
class Obstacles:
    """Obstacle points in the robot frame: xy (N, 2), how close the centre may come to each (N,), kind (N,)."""

    xy: np.ndarray
    radius: np.ndarray
    kind: np.ndarray

    @staticmethod
    def empty() -> Obstacles:
        return Obstacles(np.zeros((0, 2)), np.zeros(0), np.zeros(0, dtype=np.uint8))

    def __len__(self) -> int:
        return int(self.xy.shape[0])

    def count(self, kind: int) -> int:
        return int(np.count_nonzero(self.kind == kind))


def _points(xy: np.ndarray, radius: float, kind: int) -> Obstacles:
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    return Obstacles(xy, np.full(len(xy), float(radius)), np.full(len(xy), kind, dtype=np.uint8))


def merge(parts: list[Obstacles], reach: float) -> Obstacles:
    """All points in one set, without those farther than `reach` plus their radius (they cannot matter)."""
    parts = [p for p in parts if len(p)]
    if not parts:
        return Obstacles.empty()
    xy = np.vstack([p.xy for p in parts])
    radius = np.concatenate([p.radius for p in parts])
    kind = np.concatenate([p.kind for p in parts])
    keep = np.empty(len(radius), dtype=np.bool_)
    if kernels.within_reach(xy, radius, float(reach), keep) == len(keep):
        return Obstacles(xy, radius, kind)       # all of them: the new arrays above as they are
    return Obstacles(np.ascontiguousarray(xy[keep]), radius[keep], kind[keep])


def with_people(obstacles: Obstacles, is_person: np.ndarray, predicted: Obstacles, space: float | np.ndarray
                ) -> tuple[Obstacles, np.ndarray]:
    """The obstacle points the safety check uses near people (§5.3): every point of a person keeps `space`
    more room (the personal space: one for all, or one per point, DwaParams.personal_space_at), and the
    predicted positions of walking people are obstacles too. Returns the points and which of them are people
    (predicted ones included)."""
    mask = np.asarray(is_person, dtype=bool).ravel()
    if mask.shape[0] != len(obstacles):
        raise InvalidReading(f"is_person: {mask.shape[0]} flags for {len(obstacles)} points")
    room = np.maximum(np.broadcast_to(np.asarray(space, dtype=np.float64), (len(obstacles),)), 0.0)
    radius = np.where(mask, obstacles.radius + room, obstacles.radius)
    if not len(predicted):
        return Obstacles(obstacles.xy, radius, obstacles.kind), mask
    return (Obstacles(np.ascontiguousarray(np.vstack([obstacles.xy, predicted.xy])),
                      np.concatenate([radius, predicted.radius]), np.concatenate([obstacles.kind, predicted.kind])),
            np.concatenate([mask, np.ones(len(predicted), dtype=bool)]))


def _check_ring(ranges: np.ndarray, angles: np.ndarray, what: str) -> tuple[np.ndarray, np.ndarray]:
    r = np.asarray(ranges, dtype=np.float64).ravel()
    a = np.asarray(angles, dtype=np.float64).ravel()
    if r.shape != a.shape:
        raise InvalidReading(f"{what}: {r.shape[0]} ranges but {a.shape[0]} angles")
    if not np.isfinite(a).all():
        raise InvalidReading(f"{what}: beam angles must be finite")
    return r, a


def thin(xy: np.ndarray, spacing: float) -> np.ndarray:
    """Points in scan order thinned to about `spacing` along each contour (kernels.thin_contour)."""
    if spacing <= 0 or len(xy) < 3:
        return xy
    keep = np.empty(len(xy), dtype=np.bool_)
    kernels.thin_contour(np.ascontiguousarray(xy[:, 0]), np.ascontiguousarray(xy[:, 1]), float(spacing), keep)
    return xy[keep]


def _motion3(motion: np.ndarray | None) -> tuple[float, float, float]:
    if motion is None:
        return 0.0, 0.0, 0.0
    mx, my, mth = (float(v) for v in motion)
    if not (math.isfinite(mx) and math.isfinite(my) and math.isfinite(mth)):
        raise InvalidReading(f"motion must be finite, got {motion!r}")
    return mx, my, mth


def laser_points(ranges: np.ndarray, angles: np.ndarray, range_max: float, params: DwaParams,
                 motion: np.ndarray | None = None, isolated_jump: float = 0.1, reach: float | None = None
                 ) -> Obstacles:
    """Laser endpoints (the laser sits at the centre) moved into the current robot frame by `motion`.

    No return (>= range_max), NaN and readings inside the robot's own body are no obstacle. A return
    that neither beam beside it confirms (within isolated_jump + 5 %) is a spurious short reading
    (dust, reflections): real obstacles within reach span several 1-degree beams. Beyond reach the
    points are dropped (reach: by default the farthest an obstacle can matter to the evaluation), and along
    each contour they are thinned to params.spacing (kernels.laser_endpoints).
    """
    r, a = _check_ring(ranges, angles, "laser")
    out = np.empty((len(r), 2))
    reach = params.clearance_cap + params.obstacle_radius if reach is None else float(reach)
    n = kernels.laser_endpoints(np.ascontiguousarray(r), np.ascontiguousarray(a), float(range_max),
                                params.radius, reach, float(isolated_jump), params.spacing, *_motion3(motion), out)
    return _points(out[:n], params.obstacle_radius, LASER)


@functools.lru_cache(maxsize=16)
def _cone_offsets(cone: float, n_arc: int) -> np.ndarray:
    """The n_arc bearings across a sonar cone (read-only; one array per cone)."""
    offsets = np.linspace(-cone / 2, cone / 2, n_arc) if cone > 0 and n_arc > 1 else np.zeros(1)
    offsets.setflags(write=False)
    return offsets


def ring_points(ranges: np.ndarray, angles: np.ndarray, range_max: float, params: DwaParams, kind: int,
                cone: float = 0.0, n_arc: int = 5, motion: np.ndarray | None = None) -> Obstacles:
    """Sonar or infrared echoes: sensors on the rim measure from it; a sonar echo may come from anywhere
    in its cone, so it becomes n_arc points across the cone at the measured range (conservative)."""
    r, a = _check_ring(ranges, angles, KIND_NAMES[kind])
    offsets = _cone_offsets(float(cone), int(n_arc))
    out = np.empty((len(r) * len(offsets), 2))
    n = kernels.rim_echo_points(np.ascontiguousarray(r), np.ascontiguousarray(a), float(range_max), params.radius,
                                offsets, *_motion3(motion), out)
    return _points(out[:n], params.obstacle_radius, kind)


def tactile_points(pressed: np.ndarray, angles: np.ndarray, params: DwaParams) -> Obstacles:
    """A pressed bumper segment is an obstacle touching the rim in its direction."""
    p = np.asarray(pressed, dtype=bool).ravel()
    a = np.asarray(angles, dtype=np.float64).ravel()
    if p.shape != a.shape:
        raise InvalidReading(f"tactile: {p.shape[0]} segments but {a.shape[0]} angles")
    if not p.any():
        return Obstacles.empty()          # nothing pressed (most cycles)
    a = a[p]
    return _points(np.column_stack([params.radius * np.cos(a), params.radius * np.sin(a)]),
                   params.obstacle_radius, TACTILE)


# --------------------------------------------------------------------------------------------------
# Virtual sensors from the map and the belief (§4.1.2, eqs. 21-24)

def conservative_reading(dists: np.ndarray, weights: np.ndarray, confidence: float = 0.99) -> np.ndarray:
    """Eq. 24 for every beam: o* = sup{o : P(X > o) >= confidence} under P(X = o) = sum_k w_k [o = d_k].

    dists (K, B): the ideal reading dist(xi_k) of each beam from each pose hypothesis (eq. 21);
    weights (K,): P(xi_k), normalised here (eq. 22).
    """
    d = np.ascontiguousarray(dists, dtype=np.float64)
    w = np.asarray(weights, dtype=np.float64).ravel()
    if d.ndim != 2 or d.shape[0] != w.shape[0] or d.shape[0] == 0:
        raise InvalidReading(f"expected dists (K, B) and weights (K,), K >= 1; got {d.shape} and {w.shape}")
    if not (np.isfinite(d).all() and np.isfinite(w).all() and (w >= 0).all()):
        raise InvalidReading("distances and weights must be finite, weights >= 0")
    if not 0.0 < confidence < 1.0:
        raise InvalidParameters(f"confidence: expected a probability in (0, 1), got {confidence!r}")
    total = w.sum()
    w = w / total if total > 0 else np.full(len(w), 1.0 / len(w))
    out = np.empty(d.shape[1])
    kernels.conservative_readings(d, w, 1.0 - confidence, out)
    return out


@dataclass(frozen=True)
class VirtualReadings:
    """One virtual scan: per beam (robot-frame angle) the reading o* to unseen solids and to the boundary."""

    angles: np.ndarray
    solid: np.ndarray
    boundary: np.ndarray
    max_range: float

    def obstacles(self, params: DwaParams) -> Obstacles:
        """Readings below max_range as obstacle points; a reading of 0 (a hypothesis inside a solid) sits
        just off the centre so that it still blocks motion toward it. The hypotheses are cells of the
        belief's grid (eq. 22 sums over them): the true pose may lie pose_slack from a cell's centre, so
        unseen solids keep that much more room."""
        parts = []
        for ranges, radius, kind in ((self.solid, params.obstacle_radius + params.pose_slack, VIRTUAL),
                                     (self.boundary, params.boundary_clearance, BOUNDARY)):
            ok = ranges < self.max_range
            r = np.maximum(ranges[ok], 1e-3)
            a = self.angles[ok]
            parts.append(_points(thin(np.column_stack([r * np.cos(a), r * np.sin(a)]), params.spacing),
                                 radius, kind))
        return merge(parts, math.inf)


class VirtualSensors(Protocol):
    """Where virtual proximity readings come from (the µDWA / sensor-only DWA choice, STYLE lesson 5)."""

    name: str

    def readings(self, hypotheses: np.ndarray) -> VirtualReadings | None:
        """Readings for pose hypotheses (K, 4: x, y, theta, weight) in the map frame; None if there are none."""
        ...


class NoVirtualSensors:
    """The purely sensor-based DWA: no map, no boundary (the baseline of §4.1)."""

    name = "none"

    def readings(self, hypotheses: np.ndarray) -> VirtualReadings | None:
        return None


def _layer(occ: np.ndarray, resolution: float, cap: float) -> tuple[np.ndarray, np.ndarray]:
    """Occupancy (ny, nx) and each cell's distance (m) to the nearest occupied centre, the grid's rim occupied,
    up to `cap` (shared.gridmaps: the one clearance transform)."""
    padded = np.ones((occ.shape[0] + 2, occ.shape[1] + 2), dtype=np.bool_)
    padded[1:-1, 1:-1] = occ
    clear = np.empty(padded.shape)
    m = int(math.ceil(cap / resolution + 0.5))
    clearance_window(padded, 0, 0, padded.shape[1] - 1, padded.shape[0] - 1, m, resolution, cap, clear, False)
    return np.ascontiguousarray(occ, dtype=np.bool_), np.ascontiguousarray(clear[1:-1, 1:-1])


@dataclass
class CadVirtualSensors:
    """Virtual sensors on a circular array (§4.1.2), ray-traced in the CAD map of Fig. 18.

    `solid`: what no real sensor sees (glass cases, metal plates; with include_visible also walls and
    exhibits); `outside`: beyond the operational boundary. Cells beyond the grid count as solid.
    """

    grid: GridSpec
    solid_occ: np.ndarray = field(repr=False)
    outside_occ: np.ndarray | None = field(repr=False)
    beams: int = 180
    max_range: float = 4.0
    confidence: float = 0.99
    name: str = "cad"
    _solid_clear: np.ndarray = field(init=False, repr=False)
    _outside_clear: np.ndarray | None = field(init=False, repr=False)
    angles: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if self.solid_occ.shape != self.grid.shape:
            raise InvalidParameters(f"solid layer {self.solid_occ.shape} does not match the grid {self.grid.shape}")
        if not (isinstance(self.beams, int) and 4 <= self.beams <= 3600):
            raise InvalidParameters(f"beams: expected an int in [4, 3600], got {self.beams!r}")
        if not (math.isfinite(self.max_range) and self.max_range > 0):
            raise InvalidParameters(f"max_range: expected a positive number, got {self.max_range!r}")
        if not 0.0 < self.confidence < 1.0:
            raise InvalidParameters(f"confidence: expected a probability in (0, 1), got {self.confidence!r}")
        # the clearance is read to jump through free space and to know a pose far from everything: up to
        # a little beyond the range
        cap = self.max_range + 2 * self.grid.resolution
        self.solid_occ, self._solid_clear = _layer(self.solid_occ, self.grid.resolution, cap)
        self._outside_clear = None
        if self.outside_occ is not None:
            self.outside_occ, self._outside_clear = _layer(self.outside_occ, self.grid.resolution, cap)
        self.angles = -math.pi + (np.arange(self.beams) + 0.5) * (2 * math.pi / self.beams)

    @classmethod
    def from_cad(cls, cad: CadMap, boundary: bool = True, include_visible: bool = False, **kw) -> CadVirtualSensors:
        solid = cad.invisible | cad.visible if include_visible else cad.invisible
        return cls(cad.grid, solid, cad.outside if boundary else None, **kw)

    def with_boundary(self, outside: np.ndarray) -> CadVirtualSensors:
        """The same sensors with another operational boundary (cells beyond it True), e.g. one the operator drew."""
        outside = np.asarray(outside, dtype=bool)
        if outside.shape != self.grid.shape:
            raise InvalidParameters(f"boundary layer {outside.shape} does not match the grid {self.grid.shape}")
        return replace(self, outside_occ=outside)

    def cast(self, poses: np.ndarray, occ: np.ndarray, clear: np.ndarray) -> np.ndarray:
        """dist(xi) of eq. 21 for every pose (K, 3) and beam: (K, B)."""
        g = self.grid
        out = np.empty((poses.shape[0], self.beams))
        kernels.cast_beams(occ, clear, g.origin_x, g.origin_y, g.resolution, poses, self.angles,
                           self.max_range, out)
        return out

    def boundary_along(self, pose: np.ndarray, bearing: float, max_range: float) -> float:
        """How far the operational boundary lies from `pose` (map frame) along `bearing` (robot frame), at most
        max_range; max_range without a boundary layer."""
        if self._outside_clear is None:
            return max_range
        g = self.grid
        out = np.empty((1, 1))
        kernels.cast_beams(self.outside_occ, self._outside_clear, g.origin_x, g.origin_y, g.resolution,
                           np.ascontiguousarray(np.asarray(pose, dtype=np.float64).reshape(1, 3)),
                           np.array([float(bearing)]), float(max_range), out)
        return float(out[0, 0])

    def readings(self, hypotheses: np.ndarray) -> VirtualReadings | None:
        h = check_hypotheses(hypotheses)
        if h is None:
            return None
        poses = np.ascontiguousarray(h[:, :3])
        solid = conservative_reading(self.cast(poses, self.solid_occ, self._solid_clear), h[:, 3], self.confidence)
        boundary = np.full(self.beams, self.max_range)
        if self.outside_occ is not None:
            d = self.cast(poses, self.outside_occ, self._outside_clear)
            inside = d.max(axis=1) > 0.0
            # A hypothesis already beyond the boundary says nothing about where it is: leave it out, so a
            # robot pushed across can still drive back.
            if inside.any():
                boundary = conservative_reading(d[inside], h[inside, 3], self.confidence)
        return VirtualReadings(self.angles, solid, boundary, self.max_range)


@dataclass
class KnownSolids:
    """What the map explains (§5.3): a reading far from every solid of the CAD map is an unexpected obstacle,
    most likely a person (or a stool a visitor moved)."""

    grid: GridSpec
    occ: np.ndarray = field(repr=False)
    reach: float = 2.0          # m: clearance known up to here (unexpected() tolerances must stay below)
    _clear: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if self.occ.shape != self.grid.shape:
            raise InvalidParameters(f"solid layer {self.occ.shape} does not match the grid {self.grid.shape}")
        self.occ, self._clear = _layer(self.occ, self.grid.resolution, self.reach)

    @classmethod
    def from_cad(cls, cad: CadMap) -> KnownSolids:
        return cls(cad.grid, cad.visible | cad.invisible)

    def unexpected(self, world_xy: np.ndarray, tolerance: float) -> np.ndarray:
        """Points (N, 2, world frame) farther than `tolerance` from every known solid (beyond the map: no)."""
        return self.unexpected_from(None, world_xy, tolerance)

    def unexpected_from(self, pose: np.ndarray | None, xy: np.ndarray, tolerance: float) -> np.ndarray:
        """unexpected() of points (N, 2) given in the frame of `pose` (None: the world frame), without the
        transform's arrays: shared.geometry.transform_points's arithmetic in kernels.far_from_solids."""
        if tolerance + self.grid.resolution >= self.reach:
            raise InvalidParameters(f"tolerance {tolerance} m: the known solids' clearance reaches {self.reach} m")
        q = np.ascontiguousarray(np.asarray(xy, dtype=np.float64).reshape(-1, 2))
        g = self.grid
        if pose is None:
            x, y, c, s, moved = 0.0, 0.0, 1.0, 0.0, False
        else:
            x, y, t = pose
            x, y, t = float(x), float(y), float(t)
            c, s, moved = math.cos(t), math.sin(t), True
        out = np.empty(len(q), dtype=np.bool_)
        kernels.far_from_solids(self._clear, g.origin_x, g.origin_y, g.resolution, x, y, c, s, moved, q,
                                tolerance + g.resolution, out)
        return out


def check_hypotheses(hypotheses: np.ndarray) -> np.ndarray | None:
    """Hypotheses as a float64 (K, 4) array with finite rows and weights >= 0; None if K = 0."""
    h = np.asarray(hypotheses, dtype=np.float64)
    if h.size == 0:
        return None
    if h.ndim != 2 or h.shape[1] != 4:
        raise InvalidReading(f"hypotheses: expected (K, 4) x, y, theta, weight; got shape {h.shape}")
    if not np.isfinite(h).all() or (h[:, 3] < 0).any():
        raise InvalidReading("hypotheses: every x, y, theta, weight must be finite, weights >= 0")
    return h


def move_hypotheses(hypotheses: np.ndarray, motion: np.ndarray) -> np.ndarray:
    """Each hypothesis xi_k carried along by the motion (odometry, robot frame) since the belief: xi_k + motion."""
    h = np.array(hypotheses, dtype=np.float64, copy=True)
    dx, dy, dth = (float(v) for v in motion)
    c, s = np.cos(h[:, 2]), np.sin(h[:, 2])
    h[:, 0] += c * dx - s * dy
    h[:, 1] += s * dx + c * dy
    h[:, 2] = (h[:, 2] + dth + math.pi) % (2 * math.pi) - math.pi
    return h


# --------------------------------------------------------------------------------------------------
# Target and speed limits

def visible_target(path: np.ndarray, obstacles: Obstacles, lookahead: float) -> np.ndarray | None:
    """The target on the planned path (robot frame): the farthest path point up to `lookahead` beyond the
    point nearest the robot that it can drive to in a straight line, clear of every obstacle point.

    Aiming past a corner of something no sensor sees would hold the DWA in front of it (its heading
    points into the obstacle); a target in plain view never does.
    """
    p = np.asarray(path, dtype=np.float64)
    if p.size == 0:
        return None
    if p.ndim != 2 or p.shape[1] != 2 or not np.isfinite(p).all():
        raise InvalidReading(f"path: expected finite points (N, 2), got shape {p.shape}")
    d = np.hypot(p[:, 0], p[:, 1])
    i0 = int(np.argmin(d))
    beyond = np.flatnonzero(d[i0:] >= lookahead)
    last = i0 + int(beyond[0]) if len(beyond) else len(p) - 1
    # A target under the robot's feet has no bearing: look at least a little ahead (or at the goal).
    cand = p[i0:last + 1][d[i0:last + 1] >= min(MIN_TARGET, d[last])]
    if len(obstacles):
        xy, r = obstacles.xy, obstacles.radius
        free = np.hypot(xy[:, 0], xy[:, 1]) > r            # points already touching do not hide anything
        clear = np.empty(len(cand), dtype=np.bool_)
        kernels.segments_clear(np.ascontiguousarray(xy[free, 0]), np.ascontiguousarray(xy[free, 1]),
                               np.ascontiguousarray(r[free]), np.ascontiguousarray(cand[:, 0]),
                               np.ascontiguousarray(cand[:, 1]), clear)
        ok = np.flatnonzero(clear)
        if len(ok):
            return cand[int(ok[-1])].copy()
        return cand[0].copy()
    return cand[-1].copy()


def route_target(points: np.ndarray, goal_xy: np.ndarray | None, pose: np.ndarray, static: Obstacles,
                 lookahead: float) -> tuple[np.ndarray | None, float]:
    """The target on a route (world points (N, 2)) in the frame of the robot at `pose` (visible_target,
    with only what people do not hide: `static`), and the distance to the route's goal (its last point
    when goal_xy is None)."""
    path = world_to_robot(pose, points)
    target = visible_target(path, static, lookahead)
    goal = np.asarray(goal_xy, dtype=np.float64) if goal_xy is not None else np.asarray(points, np.float64)[-1]
    return target, float(math.hypot(goal[0] - pose[0], goal[1] - pose[1]))


def same_route(a: np.ndarray, b: np.ndarray, length: float, tolerance: float) -> bool:
    """Whether path b (N, 2) follows path a (M, 2) over `length` metres of a from its point nearest b's start
    (where the robot was for b), no point of that stretch farther than `tolerance` from b's points: the
    same way round, not a different detour."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 2)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 2)
    if not len(a) or not len(b):
        return False
    a = a[int(np.argmin(np.hypot(a[:, 0] - b[0, 0], a[:, 1] - b[0, 1]))):]
    run = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(a, axis=0).T))])
    head = a[run <= length]
    d = np.hypot(head[:, None, 0] - b[None, :, 0], head[:, None, 1] - b[None, :, 1]).min(axis=1)
    return bool((d <= tolerance).all())


class RouteLike(Protocol):
    """What route commitment reads of a planned path (shared.messages.PlanPath has it all)."""

    t: float
    state: str
    points: np.ndarray
    cost: float
    label: str
    goal: object          # with .x, .y, or None
    goals: list           # of objects with .x, .y
    # (optional) detour: bool, the route followed so far crosses cells the planner now finds impassable


FOLLOW_STATES = ("ok", "stale_map", "planning")   # plan states with a path to follow (any-time, §4.2)


def same_goal(last: RouteLike, now: RouteLike) -> bool:
    """Whether `now` still pursues the goal `last` led to (same request, that goal among its goals)."""
    if last.goal is None or last.label != now.label:
        return False
    goals = now.goals or ([now.goal] if now.goal is not None else [])
    return any(math.hypot(g.x - last.goal.x, g.y - last.goal.y) < 1e-6 for g in goals)


@dataclass
class RouteCommitment:
    """The route followed (§4.2, §5.3): kept while the planner offers a different, costlier way round for
    less than switch_s seconds (visitors who escort the robot enter and leave the map, and every change
    would otherwise swing it about); the same route (its cost refreshed), a new request, a cheaper route
    (by more than `tolerance`), a detour round a way now closed (PlanPath.detour) or a different one planned
    that long is taken. When the planner calls the goal unreachable the last route to the same goal stays
    good to follow for hold_s seconds."""

    switch_s: float = 3.0
    tolerance: float = 1.0         # m: routes this close over `length` are one; cost margin of "cheaper"
    length: float = 3.0
    hold_s: float = 300.0
    followed: RouteLike | None = None
    followed_t: float = -math.inf  # when a path to follow last came
    candidate: RouteLike | None = None
    candidate_t: float = -math.inf
    switches: int = 0

    def offer(self, path: RouteLike) -> None:
        """A new plan.path: commit to it, refresh the route, or remember it as a candidate."""
        if path.state not in FOLLOW_STATES or not np.asarray(path.points).size:
            return
        self.followed_t = path.t
        route = self.followed
        same = route is not None and same_goal(route, path) and same_route(
            route.points, path.points, self.length, self.tolerance)
        # A cheaper way round is taken at once: the expensive detours are the ones people cause for a moment.
        cheaper = route is not None and math.isfinite(path.cost) and path.cost < route.cost - self.tolerance
        # So is a detour the planner makes because the way followed is closed for good (its cells impassable:
        # something stood there for the map's persistence, §3.2): waiting would only lead into it.
        closed = route is not None and bool(getattr(path, "detour", False))
        if route is None or same or cheaper or closed or not same_goal(route, path):
            self.switches += int((cheaper or closed) and not same)
            self.followed, self.candidate = path, None
            return
        if self.candidate is not None and same_route(self.candidate.points, path.points, self.length,
                                                     self.tolerance):
            self.candidate = path
            if path.t - self.candidate_t >= self.switch_s:
                self.followed, self.candidate = path, None
                self.switches += 1
            return
        self.candidate, self.candidate_t = path, path.t

    def route_for(self, plan: RouteLike, now: float) -> tuple[RouteLike | None, bool, str]:
        """The route to follow given the latest plan: (route, held, why not). held: the plan is unreachable
        and this is the last route to its goal (within hold_s); route None: stand still, and why."""
        if plan.state == "arrived":
            return None, False, "arrived"
        if plan.state in FOLLOW_STATES and np.asarray(plan.points).size and self.followed is not None:
            return self.followed, False, ""
        last = self.followed
        if (plan.state == "unreachable" and last is not None and same_goal(last, plan)
                and now - self.followed_t <= self.hold_s):
            return last, True, ""
        return None, False, "plan without points" if plan.state in FOLLOW_STATES else f"plan {plan.state}"


def first_blocked(path: np.ndarray, xy: np.ndarray, clearance: float, reach: float) -> int | None:
    """The index of the first point of a route (robot frame, (N, 2)), from its point nearest the robot on and
    at most `reach` metres along it, that lies within `clearance` of an obstacle point (xy (M, 2), robot
    frame); None if that stretch is clear."""
    p = np.asarray(path, dtype=np.float64).reshape(-1, 2)
    q = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    if not len(p) or not len(q):
        return None
    i0 = int(np.argmin(np.hypot(p[:, 0], p[:, 1])))
    run = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p[i0:], axis=0).T))])
    head = p[i0:][run <= reach]
    near = q[np.hypot(q[:, 0], q[:, 1]) <= reach + clearance + math.hypot(*p[i0])]
    if not len(head) or not len(near):
        return None
    d = np.hypot(head[:, None, 0] - near[None, :, 0], head[:, None, 1] - near[None, :, 1]).min(axis=1)
    hit = np.flatnonzero(d <= clearance)
    return i0 + int(hit[0]) if len(hit) else None


def back_along(path: np.ndarray, i: int, back: float) -> int:
    """The index of the route point `back` metres (along the route) before point i, not before the point
    nearest the robot (robot frame: the origin)."""
    p = np.asarray(path, dtype=np.float64).reshape(-1, 2)
    i0 = int(np.argmin(np.hypot(p[:, 0], p[:, 1])))
    if i <= i0:
        return i0
    run = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p[i0:i + 1], axis=0).T))])
    ok = np.flatnonzero(run <= run[-1] - back)
    return i0 + int(ok[-1]) if len(ok) else i0


def passage_width(path: np.ndarray, i: int, solid: np.ndarray, other: np.ndarray, slab: float,
                  half_width: float) -> float:
    """The widest gap (m) across a route (N, 2) at its point i between the obstacle points within `slab` of
    the line through point i across the route and within half_width either side of it. solid (M, 2): points
    the map explains (walls: nothing lies beyond them for the robot); other (K, 2): points it does not
    (people, stools: there may be floor beyond them). Where the outermost point on a side is not a wall,
    or there is none, that side counts as open out to half_width."""
    p = np.asarray(path, dtype=np.float64).reshape(-1, 2)
    a, b = p[max(i - 1, 0)], p[min(i + 1, len(p) - 1)]
    d = b - a
    n = float(math.hypot(*d))
    if n < 1e-9:
        return 2.0 * half_width
    d /= n

    def across(q: np.ndarray) -> np.ndarray:
        rel = np.asarray(q, dtype=np.float64).reshape(-1, 2) - p[i]
        off = rel[:, 0] * -d[1] + rel[:, 1] * d[0]
        return off[(np.abs(rel @ d) <= slab) & (np.abs(off) < half_width)]

    walls, rest = across(solid), across(other)
    cut = [walls, rest]
    for side in (-1.0, 1.0):
        w = walls[walls * side > 0]
        r = rest[rest * side > 0]
        outer_wall = float(np.abs(w).max()) if len(w) else -1.0
        outer_rest = float(np.abs(r).max()) if len(r) else -1.0
        if outer_rest > outer_wall or outer_wall < 0:
            cut.append(np.array([side * half_width]))
    return float(np.diff(np.sort(np.concatenate(cut))).max()) if sum(map(len, cut)) > 1 else 2.0 * half_width


@dataclass
class PassageWait:
    """Waiting for a blocked passage to open (§5.3; issue 17's single corridor). When the planner finds no
    way to the goal and the route last followed is blocked ahead by something the CAD map does not explain
    (seen at least first_m away), the robot drives no closer than `back` metres (along the route) before it,
    stops there and says why and for how long; it does not nose about in front of it. When the way opens
    (the planner has a path again, or nothing blocks the route for `forget_s` seconds) it goes on. People
    may stand there because the robot does (visitors who follow it or block it on purpose): it waits for
    people_wait_s, then follows the route as before (slowly, making way) for retry_s before it waits for
    them again; an obstacle that stays put it waits for as long as the route is held."""

    clearance: float = 0.36        # m: a route point this close to an obstacle point is blocked (the radius and
                                   # the margin the DWA keeps, and 4 cm)
    reach: float = 4.0             # m along the route watched
    back: float = 1.0              # m before the blockage where it waits
    arrive: float = 0.25           # m from the waiting place at which it stops
    forget_s: float = 2.0          # s without seeing the blockage before it counts as gone
    same_m: float = 1.0            # m: a blockage seen this near the last one is the same one
    first_m: float = 1.5           # m from the robot: a blockage first seen nearer is not a passage's
    passable: float = 0.7          # m: a gap this wide across the route lets it by (2 (radius + margin) + 6 cm)
    slab: float = 0.3              # m along the route either side of the blockage where the gap is measured
    half_width: float = 2.0        # m either side of the route watched for a way past
    people_wait_s: float = 10.0
    retry_s: float = 10.0
    since: float = -math.inf       # when the current blockage was first seen
    seen: float = -math.inf        # when it was last seen
    where: np.ndarray | None = None   # world frame
    by_people: bool = False
    retry_until: float = -math.inf
    waits: int = 0                 # blockages waited for

    def update(self, now: float, held: bool, points: np.ndarray, pose: np.ndarray, xy: np.ndarray,
               moved: np.ndarray | None = None, walls: np.ndarray | None = None
               ) -> tuple[np.ndarray | None, str] | None:
        """None: not blocked (follow the route). Else (target, reason): target the waiting place (robot
        frame) or None (stand still there). points: the route (world); pose: the robot's; xy: points no
        solid explains (robot frame); moved (N,): which of them belong to people seen walking; walls: laser
        points the map explains (robot frame), between which the gap past the blockage is measured."""
        if not held:
            self.retry_until = -math.inf      # the blockage itself is remembered: the plan may flip back
            return None
        if now < self.retry_until:
            return None
        path = world_to_robot(pose, points)
        i = self._blockage(now, path, pose, xy, moved, walls)
        if i is None:
            return None
        if self.by_people and now - self.since > self.people_wait_s:
            self.where, self.retry_until = None, now + self.retry_s
            return None
        reason = self._reason(now)
        j = back_along(path, i, self.back)
        spot = path[j]
        i0 = int(np.argmin(np.hypot(path[:, 0], path[:, 1])))
        if j <= i0 or math.hypot(*spot) <= self.arrive:
            return None, reason + ": waiting for it to clear"
        return spot.copy(), reason + ": driving to a place to wait"

    def explain(self, now: float, points: np.ndarray, pose: np.ndarray, xy: np.ndarray,
                moved: np.ndarray | None = None, walls: np.ndarray | None = None) -> str:
        """Why a robot that has a path but stands still does not get on ('' if its route is clear): people or
        an obstacle on the route, for how long (the planner may flip between a path and none meanwhile)."""
        path = world_to_robot(pose, points)
        if self._blockage(now, path, pose, xy, moved, walls) is None:
            return ""
        return self._reason(now)

    def _blockage(self, now: float, path: np.ndarray, pose: np.ndarray, xy: np.ndarray,
                  moved: np.ndarray | None, walls: np.ndarray | None) -> int | None:
        """The index of the route point (robot frame) first blocked with no gap past it the robot fits
        through, remembering the blockage (where, since when, by whom) for forget_s after it was last seen;
        None if there is none."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        moved = np.zeros(len(xy), dtype=bool) if moved is None else np.asarray(moved, dtype=bool).ravel()
        i = first_blocked(path, xy, self.clearance, self.reach)
        if i is not None:
            # The gap past it, measured across the route where the blockage stands.
            c = xy[np.hypot(xy[:, 0] - path[i, 0], xy[:, 1] - path[i, 1]) <= self.clearance].mean(axis=0)
            ic = int(np.argmin(np.hypot(path[:, 0] - c[0], path[:, 1] - c[1])))
            solid = np.zeros((0, 2)) if walls is None else walls
            if passage_width(path, ic, solid, xy, self.slab, self.half_width) >= self.passable:
                i = None                   # something on the route, but a way past it: the DWA takes it
        if i is None:
            if self.where is None or now - self.seen > self.forget_s:
                self.where = None
                return None
            w = world_to_robot(pose, self.where.reshape(1, 2))[0]
            return int(np.argmin(np.hypot(path[:, 0] - w[0], path[:, 1] - w[1])))
        near = np.hypot(xy[:, 0] - path[i, 0], xy[:, 1] - path[i, 1]) <= self.clearance
        w = transform_points(pose, xy[near]).mean(axis=0)        # where the blockage is (world)
        people = bool(moved[near].any())
        new = self.where is None or math.hypot(*(w - self.where)) > self.same_m
        if new and float(np.hypot(xy[near, 0], xy[near, 1]).min()) < self.first_m:
            # Met at the robot's elbows, not seen ahead: visitors crowding it (the DWA and making way deal
            # with them); a passage's blockage is seen from afar.
            return None
        if new or people != self.by_people:
            self.since, self.by_people = now, people
            self.waits += 1
        self.where, self.seen = w, now
        return i

    def _reason(self, now: float) -> str:
        what = "people" if self.by_people else "an obstacle"
        return f"passage blocked by {what} at ({self.where[0]:.1f}, {self.where[1]:.1f}) for {now - self.since:.0f} s"


def speed_limit(mode_limit: float, params: DwaParams, people_v: float = math.inf,
                goal_dist: float = math.inf, target: np.ndarray | None = None, making_way: bool = False) -> float:
    """The mode's limit, lowered for people (§5.3: slow down rather than collide; people_v from
    people.stop_short_speed), near the goal, and for a target off to the side: a synchro drive turns on
    the spot, so beyond 45 degrees off straight ahead the farther the target the slower it drives
    (nothing beyond 90 degrees), instead of circling round it at speed. Making way for people who press on
    it (PeopleWatch.make_way), it edges away at params.yield_speed at most: they stand all round it."""
    v = min(mode_limit, params.v_max, max(people_v, 0.0))
    if making_way:
        v = min(v, params.yield_speed)
    if math.isfinite(goal_dist):
        # Braking at half the torque limit ends at the goal.
        v = min(v, max(params.goal_creep, math.sqrt(params.acc_trans * max(goal_dist, 0.0))))
    if target is not None and (target[0] != 0.0 or target[1] != 0.0):
        v = min(v, params.v_max * max(0.0, float(target[0]) / math.hypot(target[0], target[1])) / _COS_FREE)
    return max(v, 0.0)


def people_hold(people_v: float, people_dist: float, v_now: float, params: DwaParams) -> str:
    """What to say while people ahead hold the robot (§5.3: it slows for them and says so instead of
    standing mute): '' unless the speed that stops short of them (people.stop_short_speed) is below
    params.goal_creep and the robot is nearly stopped."""
    if not (people_v < params.goal_creep and abs(v_now) < params.goal_creep):
        return ""
    where = f" {people_dist:.1f} m ahead" if math.isfinite(people_dist) else " ahead"
    return f"waiting for people{where} to make way"


# --------------------------------------------------------------------------------------------------
# Evaluation and choice

def effective_radius(obstacles: Obstacles, params: DwaParams) -> np.ndarray:
    """How close the centre may come to each point: its radius, but for a point already closer (a visitor
    leaning on the robot, a bumper pressed, a margin entered) only a little closer than it is now, so that
    motion along or away from it stays possible. A point within half the robot's radius of the centre (a
    belief hypothesis inside a solid) keeps its radius: every motion toward it is ruled out."""
    rho = np.hypot(obstacles.xy[:, 0], obstacles.xy[:, 1])
    touching = (rho < obstacles.radius) & (rho > 0.5 * params.radius)
    return np.where(touching, rho - params.touch_tolerance, obstacles.radius)


@dataclass(frozen=True)
class Evaluation:
    """A grid of velocity pairs: free arc length dist (nv, nw) and score (nv, nw), NaN = inadmissible."""

    vs: np.ndarray
    ws: np.ndarray
    dist: np.ndarray
    score: np.ndarray

    @property
    def admissible(self) -> np.ndarray:
        return np.isfinite(self.score)


def sorted_points(obstacles: Obstacles, params: DwaParams) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The points as kernels.evaluate_grid takes them: x, y, effective radius and |p| - radius, nearest first
    (so that each arc's scan can stop early, see kernels.arc_distance)."""
    radius = effective_radius(obstacles, params)
    near = np.hypot(obstacles.xy[:, 0], obstacles.xy[:, 1]) - radius
    order = np.argsort(near, kind="stable")
    return (np.ascontiguousarray(obstacles.xy[order, 0]), np.ascontiguousarray(obstacles.xy[order, 1]),
            np.ascontiguousarray(radius[order], dtype=np.float64), np.ascontiguousarray(near[order]))


def evaluate(vs: np.ndarray, ws: np.ndarray, obstacles: Obstacles, target: np.ndarray | None,
             params: DwaParams, points: tuple | None = None, grids_checked: bool = False) -> Evaluation:
    """Hard and soft constraints for every pair (vs[i], ws[j]) (§4.1.1); target in the robot frame or None.
    points: sorted_points(obstacles, params) when the caller has them already (one cycle's two grids);
    grids_checked: vs and ws are float64 grids known finite with v >= 0 (decide's own)."""
    if not grids_checked:
        vs = np.ascontiguousarray(vs, dtype=np.float64).ravel()
        ws = np.ascontiguousarray(ws, dtype=np.float64).ravel()
        if not (np.isfinite(vs).all() and np.isfinite(ws).all()) or (vs < 0).any():
            raise InvalidReading("velocity grid: expected finite values, v >= 0")
    has_target = target is not None
    tx, ty = (float(target[0]), float(target[1])) if has_target else (0.0, 0.0)
    if not (math.isfinite(tx) and math.isfinite(ty)):
        raise InvalidReading(f"target must be finite, got {target!r}")
    px, py, pr, pn = sorted_points(obstacles, params) if points is None else points
    dist = np.empty((len(vs), len(ws)))
    score = np.empty((len(vs), len(ws)))
    p = params
    b = p.brake_factor
    kernels.evaluate_grid(vs, ws, px, py, pr, pn, p.clearance_cap, tx, ty, has_target, p.dt, p.reaction,
                          b * p.acc_trans, b * p.acc_rot, p.v_max, p.heading_weight, p.clearance_weight,
                          p.velocity_weight, p.comfort_decel, dist, score)
    return Evaluation(vs, ws, dist, score)


@dataclass(frozen=True)
class Decision:
    """One cycle's outcome: the command, the window, the evaluations and why."""

    v: float
    w: float
    window: Window
    local: Evaluation
    space: Evaluation | None
    reason: str
    clearance: float

    @property
    def admissible_fraction(self) -> float:
        return float(self.local.admissible.mean())


def choose(ev: Evaluation) -> tuple[int, int] | None:
    """The index of the best admissible pair (the cross of Fig. 17), None if every pair is ruled out."""
    flat = kernels.best_pair(ev.score)       # np.nanargmax's pair (the first of equal maxima), -1: none
    if flat < 0:
        return None
    i, j = divmod(flat, ev.score.shape[1])
    return i, j


def decide(v_now: float, w_now: float, obstacles: Obstacles, target: np.ndarray | None, v_limit: float,
           params: DwaParams, whole_space: bool = True) -> Decision:
    """One µDWA cycle: window, evaluation, choice. Without a target the robot stops under control (a cycle's
    braking a cycle). With no admissible velocity it commands v = 0, and the drive brakes toward it at its
    torque limit: the window's lowest speed is the measured one less a cycle's braking, and commanded, a robot
    that people push toward someone would drive on with the push instead of braking against it."""
    window = dynamic_window(v_now, w_now, params, v_limit)
    vs, ws = window_grid(window, params)
    points = sorted_points(obstacles, params)
    # the window's grid: finite (dynamic_window checks the velocity), v >= 0; the space's: the parameters'
    local = evaluate(vs, ws, obstacles, target, params, points, grids_checked=True)
    space = evaluate(*space_grid(params), obstacles, target, params, points, grids_checked=True) \
        if whole_space else None
    if target is None:
        v, w = controlled_stop(v_now, w_now, params)
        v, w = min(max(v, window.v_lo), window.v_hi), min(max(w, window.w_lo), window.w_hi)
        return Decision(v, w, window, local, space, "no target", _clearance_at(local, v, w))
    best = choose(local)
    if best is None:
        # Everything in reach is unsafe: brake as hard as the torque allows (command 0), on the arc that is
        # freest at the speed the braking reaches within the cycle.
        j = int(np.argmax(local.dist[0]))
        return Decision(0.0, float(ws[j]), window, local, space, "no admissible velocity: braking",
                        float(local.dist[0, j]))
    i, j = best
    return Decision(float(vs[i]), float(ws[j]), window, local, space, "", float(local.dist[i, j]))


def _clearance_at(ev: Evaluation, v: float, w: float) -> float:
    i = int(np.argmin(np.abs(ev.vs - v)))
    j = int(np.argmin(np.abs(ev.ws - w)))
    return float(ev.dist[i, j])


# --------------------------------------------------------------------------------------------------
# Frames

def motion_between(odom_then: tuple[float, float, float], odom_now: tuple[float, float, float]) -> np.ndarray:
    """The pose of the robot frame at `then` expressed in the frame at `now` (moves old points to now)."""
    return relative(odom_now, odom_then)


def world_to_robot(pose: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """World points (N, 2) in the frame of the robot at `pose`."""
    return transform_points(inverse(pose), np.asarray(pts, dtype=np.float64).reshape(-1, 2))


# --------------------------------------------------------------------------------------------------
# Turning on the spot (GOLEX's robotTurnToPoint, §4.3 Table 5)

def turn_on_spot(v: float, w: float, error: float, tolerance: float, params: DwaParams) -> tuple[float, float]:
    """The next (v, w) of a turn on the spot by `error` rad: v brakes to 0, w heads for the wanted heading as
    fast as the window allows and slow enough to stop on it (braking at brake_factor of the torque limit);
    within `tolerance` / 2 the turn stops."""
    window = dynamic_window(v, w, params, v_limit=0.0)
    if abs(error) <= 0.5 * tolerance:
        w_want = 0.0
    else:
        brake = params.brake_factor * params.acc_rot
        w_want = math.copysign(min(params.w_max, math.sqrt(2.0 * brake * abs(error)), abs(error) / params.dt), error)
    return window.v_lo, min(max(w_want, window.w_lo), window.w_hi)
