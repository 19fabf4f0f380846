"""The motion planner of §4.2: the values of value iteration over the integrated occupancy map, with
selective reset (step 4) and a bounding box (step 5), the path from the robot (step 3) and clearance
post-processing (Fig. 20), plus the cost between poses for the task planner.

One search gives every value (kernels.search, label-setting from the goals: value iteration's fixed point,
exactly): for the path, a search that stops when the robot's cell is final; for the whole value function
(pictures, a robot inside an obstacle or enclosed, the task planner's distances) one over every cell,
resumed after a selective reset only from the values round what changed.

Cost model: a step into cell n costs its length (resolution, or sqrt(2) * resolution diagonally) times
(1 + alpha * P(n)), so free paths cost their geometric length and uncertain cells are avoided (§4.2:
"the cost for traversing a grid cell is proportional to its occupancy value"). Cells whose centre lies
closer than the robot's radius to an occupied cell (P > threshold, taken as a square) are impassable:
the configuration space of a circular robot. V(x) is the cost from x to the nearest goal; inf means
no path.

Pure: arrays and dataclasses in, arrays out; no bus, no clock. The hot loops are in kernels.py.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np

from services.plan import kernels
from shared.geometry import GridSpec
from shared.gridmaps import clearance_window
from shared.polygons import points_in_polygon
from shared.robot import DEFAULT_ROBOT

SQRT2 = math.sqrt(2.0)
UNREACHABLE = "no path from the robot to any goal: passages blocked or the robot is enclosed"
SMOOTH_SPACING = 0.1     # m; the post-processing pulls the string over descent points about this far apart
APPROACH_BAND = 0.3      # m: a blocked goal's free cells this much farther than its nearest are tried first


# --- errors ----------------------------------------------------------------------------------------

class PlanError(ValueError):
    """Base of the planner's typed errors; `code` is stable (it becomes the HTTP error code)."""

    code = "plan_error"


class OutsideMap(PlanError):
    code = "outside_map"


class OutsideBoundary(PlanError):
    code = "outside_boundary"


class GoalOccupied(PlanError):
    code = "goal_occupied"


class InvalidGoal(PlanError):
    code = "invalid_goal"


class InvalidMap(PlanError):
    """A map update that does not fit the planner's grid or holds no probabilities."""

    code = "invalid_map"


# --- boxes -----------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Box:
    """An inclusive box of cells [x0..x1] x [y0..y1]; empty when x0 > x1 or y0 > y1."""

    x0: int = 1
    y0: int = 1
    x1: int = 0
    y1: int = 0

    @property
    def empty(self) -> bool:
        return self.x0 > self.x1 or self.y0 > self.y1

    @property
    def cells(self) -> int:
        return 0 if self.empty else (self.x1 - self.x0 + 1) * (self.y1 - self.y0 + 1)

    def union(self, o: Box) -> Box:
        if self.empty:
            return o
        if o.empty:
            return self
        return Box(min(self.x0, o.x0), min(self.y0, o.y0), max(self.x1, o.x1), max(self.y1, o.y1))

    def grow(self, k: int, nx: int, ny: int) -> Box:
        if self.empty:
            return self
        return Box(max(self.x0 - k, 0), max(self.y0 - k, 0), min(self.x1 + k, nx - 1), min(self.y1 + k, ny - 1))

    def as_array(self) -> np.ndarray:
        return np.array([self.x0, self.y0, self.x1, self.y1], dtype=np.int64)

    @staticmethod
    def of_mask(mask: np.ndarray, ox: int = 0, oy: int = 0) -> Box:
        """The box around the True cells of a mask whose cell [0, 0] is (ox, oy)."""
        rows = np.flatnonzero(mask.any(axis=1))
        if rows.size == 0:
            return Box()
        cols = np.flatnonzero(mask.any(axis=0))
        return Box(ox + int(cols[0]), oy + int(rows[0]), ox + int(cols[-1]), oy + int(rows[-1]))

    def slices(self) -> tuple[slice, slice]:
        return slice(self.y0, self.y1 + 1), slice(self.x0, self.x1 + 1)


# --- parameters ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class PlannerParams:
    """Parameters of the planner (units in the comments)."""

    robot_radius: float = DEFAULT_ROBOT.radius   # m; closer than this to an occupied cell is impassable
    alpha: float = 20.0                # cost per metre = 1 + alpha * P(occupied)
    occupied_threshold: float = 0.6    # P above this is an obstacle for the configuration space
    clearance: float = 0.6             # m; the side clearance post-processing tries to give the path
    deadband: float = 0.02             # changes of P smaller than this do not change the costs
    path_spacing: float = 0.25         # m; published points are at most this far apart
    escape_radius: float = 0.45        # m; a robot inside the C-space obstacle plans from the nearest free cell
    near_field: float = 1.2            # m; mapped (non-CAD) obstacles this close cannot enclose the robot
    max_reset_fraction: float = 0.1    # a selective reset larger than this part of the grid starts over instead
    smooth_near: float = 2.0           # m of the path from the robot that the post-processing pushes for clearance
    clearance_cost: float = 1.0        # per metre more at the robot's radius from an obstacle, none at `clearance`
    margin: float = 0.0                # m more than the radius kept from mapped (not static) obstacles: colli's margin

    def __post_init__(self) -> None:
        checks = [(self.robot_radius > 0, "robot_radius > 0"), (self.alpha >= 0, "alpha >= 0"),
                  (0 < self.occupied_threshold < 1, "0 < occupied_threshold < 1"),
                  (self.clearance >= self.robot_radius, "clearance >= robot_radius"),
                  (0 <= self.deadband < 0.5, "0 <= deadband < 0.5"), (self.path_spacing > 0, "path_spacing > 0"),
                  (self.escape_radius >= 0, "escape_radius >= 0"), (self.near_field >= 0, "near_field >= 0"),
                  (0 < self.max_reset_fraction <= 1, "0 < max_reset_fraction <= 1"),
                  (self.smooth_near > 0, "smooth_near > 0"), (self.clearance_cost >= 0, "clearance_cost >= 0"),
                  (self.margin >= 0, "margin >= 0")]
        for ok, what in checks:
            if not (ok and all(math.isfinite(v) for v in (self.robot_radius, self.alpha, self.clearance))):
                raise ValueError(f"PlannerParams: expected {what}")


# --- the cost map ----------------------------------------------------------------------------------

def tile_cells(reach: int) -> int:
    """Cells per side of the tiles the smoothing's clearance field is computed in, on demand (those within
    the clearance's reach of the path): twice the reach, so that a tile's computation window (the tile
    grown by the reach) is not much larger than the tile."""
    return max(8, 2 * int(reach))


class CostMap:
    """The integrated map as step costs: P, the clearance field (each cell centre's distance to the nearest
    occupied cell, capped a cell beyond the clearance the path seeks), the configuration space read from it
    (cells closer than the robot's radius to an occupied cell are impassable), c (axis step) and cd
    (diagonal). Within `clearance` of an obstacle a step costs clearance_cost per metre more, rising
    linearly from nothing at `clearance` to all of it at the robot's radius: paths keep off walls where
    there is room (Fig. 20), so the post-processing's push toward clearance makes them cheaper, not dearer.

    `step_costs`: a precomputed configuration-space grid (the c an earlier CostMap made of the same map),
    so that nothing is computed twice (the clearance field is computed when an update first needs it)."""

    def __init__(self, grid: GridSpec, occupancy: np.ndarray, params: PlannerParams | None = None,
                 step_costs: np.ndarray | None = None, static: np.ndarray | None = None) -> None:
        self.grid = grid
        self.params = params or PlannerParams()
        p = self.params
        res = grid.resolution
        self.cap = p.clearance + res                       # the clearance is only needed up to here
        self.reach = int(math.ceil(self.cap / res + 0.5))  # cells within which it can change
        self.P = _check_cells(occupancy, grid.shape).copy()
        self.occupied = (self.P > p.occupied_threshold).astype(np.uint8)
        # What the sensors mapped (occupied, not static): kept radius + margin from, the margin colli keeps
        # (a stool seen from one side is mapped thinner than it is; a gap beside it that leaves the robot
        # less than colli's margin is one it will not drive through).
        self.static = None if static is None or p.margin <= 0 else \
            (_check_cells(static, grid.shape) > p.occupied_threshold)
        self.m_cap = p.robot_radius + p.margin + res
        self.m_reach = int(math.ceil(self.m_cap / res + 0.5))
        self._mclear: np.ndarray | None = None
        self._clear = np.zeros(grid.shape, dtype=np.float64)
        self.tile = tile_cells(self.reach)
        # the smoothing's tiles (kernels.smooth_descent): all computed once the whole field is
        self._tiles = np.zeros((-(-grid.ny // self.tile), -(-grid.nx // self.tile)), dtype=np.bool_)
        self._whole = False
        if step_costs is None:
            self.c = np.empty(grid.shape, dtype=np.float64)
            self.cd = np.empty(grid.shape, dtype=np.float64)
            self._costs(Box(0, 0, grid.nx - 1, grid.ny - 1))
        else:
            c = np.asarray(step_costs, dtype=np.float64)
            if c.shape != grid.shape:
                raise InvalidMap(f"step costs of shape {c.shape} for a grid of shape {grid.shape}")
            self.c = c.copy()
            self.cd = SQRT2 * self.c
        self.version = 0            # every change of a step cost
        self.cspace_version = 0     # only when a cell became passable or impassable

    @property
    def clearance(self) -> np.ndarray:
        """Distance (m) of each cell centre to the nearest occupied cell's square, capped at clearance +
        resolution (the whole field, computed when first read)."""
        if not self._whole:
            g = self.grid
            self._tiles[:] = False
            kernels.clearance_tiles(self.occupied, np.ones(self._tiles.shape, dtype=np.bool_), self._tiles,
                                    self.tile, self.reach, g.resolution, self.cap, self._clear)
            self._whole = True
        return self._clear

    @property
    def mapped_clearance(self) -> np.ndarray | None:
        """Distance to the nearest mapped (occupied, not static) cell's square, capped at radius + margin +
        resolution; None without a static map or margin."""
        if self.static is None:
            return None
        if self._mclear is None:
            g = self.grid
            self._mclear = np.empty(g.shape, dtype=np.float64)
            clearance_window(self.occupied & ~self.static, 0, 0, g.nx - 1, g.ny - 1, self.m_reach, g.resolution,
                             self.m_cap, self._mclear)
        return self._mclear

    @property
    def cspace_clearance(self) -> np.ndarray:
        """The clearance field the configuration space is read from (the same field)."""
        return self.clearance

    @property
    def passable(self) -> np.ndarray:
        return np.isfinite(self.c)

    def cost_per_m(self) -> np.ndarray:
        """Cost per metre of travel in each cell (inf where impassable)."""
        return self.c / self.grid.resolution

    def _costs(self, box: Box) -> None:
        ys, xs = box.slices()
        p = self.params
        per_m = 1.0 + p.alpha * self.P[ys, xs].astype(np.float64)
        d = self.clearance[ys, xs]
        if p.clearance_cost > 0 and p.clearance > p.robot_radius:
            per_m += p.clearance_cost * np.clip((p.clearance - d) / (p.clearance - p.robot_radius), 0.0, 1.0)
        c = self.grid.resolution * per_m
        c[d < p.robot_radius] = np.inf
        mc = self.mapped_clearance
        if mc is not None:
            c[mc[ys, xs] < p.robot_radius + p.margin] = np.inf
        self.c[ys, xs] = c
        self.cd[ys, xs] = SQRT2 * c

    def update(self, ix0: int, iy0: int, ix1: int, iy1: int, cells: np.ndarray) -> Box:
        """Apply the integrated map's cells [iy0:iy1, ix0:ix1]; returns the box of cells whose step cost
        changed (empty if none). Raises InvalidMap for a region off the grid or cells that are no
        probabilities."""
        g = self.grid
        if not (0 <= ix0 < ix1 <= g.nx and 0 <= iy0 < iy1 <= g.ny):
            raise InvalidMap(f"region [{ix0}:{ix1}] x [{iy0}:{iy1}] is not inside the {g.nx} x {g.ny} grid")
        cells = _check_cells(cells, (iy1 - iy0, ix1 - ix0))
        p = self.params
        old = self.P[iy0:iy1, ix0:ix1]
        occ_new = cells > p.occupied_threshold
        flips = occ_new != self.occupied[iy0:iy1, ix0:ix1].astype(bool)
        moved = (np.abs(cells - old) > p.deadband) | flips
        changed = Box.of_mask(moved, ix0, iy0)
        if changed.empty:
            return changed
        old[moved] = cells[moved]
        region = changed
        flip_box = Box.of_mask(flips, ix0, iy0)
        if not flip_box.empty:
            cs = self.clearance                             # (built from the old occupancy if it was not yet)
            self.occupied[iy0:iy1, ix0:ix1] = occ_new
            near = flip_box.grow(self.reach, g.nx, g.ny)
            kernels.clearance_window(self.occupied, near.x0, near.y0, near.x1, near.y1, self.reach,
                                     g.resolution, self.cap, cs)
            if self._mclear is not None:
                mb = flip_box.grow(self.m_reach, g.nx, g.ny)
                clearance_window(self.occupied & ~self.static, mb.x0, mb.y0, mb.x1, mb.y1, self.m_reach,
                                 g.resolution, self.m_cap, self._mclear)
            region = region.union(near)
        ys, xs = region.slices()
        before = self.c[ys, xs].copy()
        self._costs(region)
        self.version += 1
        if not np.array_equal(np.isinf(before), np.isinf(self.c[ys, xs])):
            self.cspace_version += 1
        return Box.of_mask(before != self.c[ys, xs], region.x0, region.y0)

    def replace(self, occupancy: np.ndarray) -> Box:
        """A whole new map on the same grid (a full map.update): only what changed is re-planned."""
        g = self.grid
        return self.update(0, 0, g.nx, g.ny, occupancy)


def _check_cells(cells: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    a = np.asarray(cells)
    if a.shape != tuple(shape):
        raise InvalidMap(f"expected cells of shape {tuple(shape)}, got {a.shape}")
    if a.dtype.kind not in "biuf":
        raise InvalidMap(f"expected occupancy probabilities, got dtype {a.dtype}")
    a = a.astype(np.float32, copy=False)
    if a.size and not (np.isfinite(a).all() and a.min() >= 0.0 and a.max() <= 1.0):
        raise InvalidMap("expected occupancy probabilities in [0, 1], got values outside it (or NaN)")
    return a


# --- the value function ----------------------------------------------------------------------------

@dataclass
class IterationStats:
    sweeps: int = 0
    touched: int = 0          # cells visited by sweeps (bounding box, step 5)
    changed: int = 0
    reset: int = 0            # values reset by step 4
    reset_checked: int = 0

    def as_dict(self) -> dict:
        return dict(vars(self))


class ValueFunction:
    """V over a cost map for a set of goal cells (§4.2 steps 1, 2 and 4): the planner's one search
    (kernels.search) from the goals over every reachable cell gives value iteration's fixed point;
    after a selective reset (step 4) the search resumes only from the kept values round the reset and
    changed cells (the bounding box of step 5), so a change far from every path touches few cells."""

    def __init__(self, costmap: CostMap, goal_cells: list[tuple[int, int]]) -> None:
        self.costmap = costmap
        g = costmap.grid
        self.goal_cells = list(goal_cells)
        self.is_goal = np.zeros(g.shape, dtype=np.bool_)
        for ix, iy in self.goal_cells:
            self.is_goal[iy, ix] = True
        n = g.nx * g.ny
        self.V = np.empty(g.shape, dtype=np.float64)
        self._nxt = np.empty(n, dtype=np.int64)
        self._key = np.empty(n, dtype=np.float64)
        self._heap = np.empty(n, dtype=np.int64)
        self._pos = np.empty(n, dtype=np.int64)
        self._stamp = np.ones(n, dtype=np.int32)        # every cell valid (generation 1): V is kept whole
        self.stats = IterationStats()
        self._seeds: np.ndarray | None = None           # cells the search resumes from (None: up to date)
        self._queued: np.ndarray | None = None
        self._stack: np.ndarray | None = None
        self.restarts = 0
        self.initialize()

    @property
    def converged(self) -> bool:
        return self._seeds is None

    @property
    def pending(self) -> Box:
        """Cells the next search starts from (empty when V is up to date)."""
        if self._seeds is None or not len(self._seeds):
            return Box()
        nx = self.costmap.grid.nx
        ys, xs = self._seeds // nx, self._seeds % nx
        return Box(int(xs.min()), int(ys.min()), int(xs.max()), int(ys.max()))

    def initialize(self) -> None:
        """Step 1: 0 at the goals, inf everywhere else; the search from the goals is due."""
        self.V.fill(np.inf)
        g = self.costmap.grid
        self._seeds = np.array([iy * g.nx + ix for ix, iy in self.goal_cells], dtype=np.int64)
        self.stats = IterationStats()

    def iterate(self, max_sweeps: int = 1_000_000) -> bool:
        """Steps 2 and 5: the search from the pending cells until every value is final (one call; exact,
        so there is no any-time budget left to spend: `max_sweeps` is kept for the callers)."""
        if self._seeds is None:
            return True
        seeds = self._seeds
        vals = np.where(self.is_goal.ravel()[seeds], 0.0, self.V.ravel()[seeds])
        self._pos.fill(-1)
        _, settled = kernels.search(self.costmap.c, seeds, vals, -1, self.costmap.grid.resolution, self._stamp, 1,
                                    self.V.reshape(-1), self._nxt, self._key, self._heap, self._pos)
        self.stats.sweeps += 1
        self.stats.touched += int(settled)
        self.stats.changed += int(settled)
        self._seeds = None
        return True

    def values_at(self, cells: list[tuple[int, int]]) -> np.ndarray:
        """V from a fresh start (step 1) with the search stopped once every cell of `cells` (ix, iy) is final:
        V as `iterate` leaves it where final, NaN where not yet known (inf: unreachable). The same values
        as the whole search: the label-setting search run as a target search without its heuristic
        (resolution 0) settles cells in the same order, and is resumed from its open cells for the next
        cell still open; a final value does not depend on the order ties are settled in (costs > 0)."""
        g = self.costmap.grid
        nx = g.nx
        flat_v, pos = self.V.reshape(-1), self._pos
        seeds = self._seeds if self._seeds is not None else np.zeros(0, dtype=np.int64)
        vals = np.where(self.is_goal.ravel()[seeds], 0.0, flat_v[seeds])
        pos.fill(-1)
        complete = False
        c = self.costmap.c
        resume = None
        for ix, iy in cells:
            t = iy * nx + ix
            if pos[t] == -2 or not math.isfinite(c[iy, ix]):    # settled on the way; never entered (V inf)
                continue
            if resume is not None:           # open again, the next call takes them up as its seeds
                seeds = resume
                pos[seeds] = -1
                vals = flat_v[seeds]
            cost, settled = kernels.search(c, seeds, vals, t, 0.0, self._stamp, 1, flat_v, self._nxt, self._key,
                                           self._heap, pos)
            self.stats.touched += int(settled)
            if not math.isfinite(cost):      # the search ran dry: every reachable cell is final
                complete = True
                break
            # the open cells, and the target (the search stopped before it relaxed its neighbours)
            resume = np.append(_heap_cells(self._heap, pos), t)
        self._seeds = None
        if complete:
            return self.V.copy()
        known = (pos == -2).reshape(g.shape) | ~np.isfinite(c)          # settled, or never entered (inf)
        return np.where(known, self.V, np.nan)

    def selective_reset(self, changed: Box, max_fraction: float = 0.1) -> Box:
        """Step 4 after the costs in `changed` moved: reset the values that became too small, keep the
        rest, and resume the search from the kept values round the reset and changed cells. Returns the
        box of reset cells.

        When more than `max_fraction` of the grid would be reset, starting over (step 1) is cheaper than
        resetting cell by cell; both give the same values."""
        if changed.empty:
            return changed
        g = self.costmap.grid
        if self._queued is None:
            self._queued = np.zeros(g.shape, dtype=np.uint8)
            self._stack = np.empty(g.nx * g.ny, dtype=np.int64)
        seeds = changed.grow(1, g.nx, g.ny)
        out = np.zeros(6, dtype=np.int64)
        cm = self.costmap
        limit = max(int(max_fraction * g.nx * g.ny), 1)
        kernels.selective_reset(self.V, cm.c, cm.cd, self.is_goal, seeds.x0, seeds.y0, seeds.x1, seeds.y1,
                                limit, self._queued, self._stack, out)
        self.stats.reset_checked += int(out[5])
        if out[4] < 0:
            self.restarts += 1
            stats = self.stats
            self.initialize()
            self.stats = stats
            return Box(0, 0, g.nx - 1, g.ny - 1)
        reset = Box(*(int(v) for v in out[:4]))
        self.stats.reset += int(out[4])
        # Every kept value that could lower a neighbour now: those next to a reset cell or to a cell whose
        # step cost changed (elsewhere the values already satisfy the update rule).
        box = reset.union(changed).grow(1, g.nx, g.ny)
        ys, xs = box.slices()
        yy, xx = np.nonzero(np.isfinite(self.V[ys, xs]))
        new = (yy + box.y0) * g.nx + (xx + box.x0)
        goals = np.array([iy * g.nx + ix for ix, iy in self.goal_cells], dtype=np.int64)
        self._seeds = np.unique(np.concatenate([new.astype(np.int64), goals] +
                                               ([] if self._seeds is None else [self._seeds])))
        return reset

    def at(self, ix: int, iy: int) -> float:
        return float(self.V[iy, ix])


# --- goals, paths and the planner ------------------------------------------------------------------

@dataclass(frozen=True)
class Goal:
    x: float
    y: float
    theta: float
    cell: tuple[int, int]


@dataclass
class PlanResult:
    """What the planner says for one robot pose (the content of plan.path)."""

    state: str                      # ok | unreachable | no_goal | planning | arrived
    points: np.ndarray              # (N, 2) world coordinates from the robot to the goal
    goal: int | None = None         # index of the goal the path leads to
    cost: float = math.inf          # V at the robot's cell
    converged: bool = False
    direction: float | None = None  # world angle of the first step, rad
    cells: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), dtype=np.int64))
    reason: str = ""
    goal_blocked: bool = False      # the goal is occupied on the map: the path leads beside it, then straight on


class MotionPlanner:
    """The plan module's core: a cost map, the goals, their value function, paths and distances."""

    def __init__(self, grid: GridSpec, occupancy: np.ndarray, boundary: np.ndarray | None = None,
                 params: PlannerParams | None = None, static: np.ndarray | None = None,
                 step_costs: np.ndarray | None = None) -> None:
        self.params = params or PlannerParams()
        self.costmap = CostMap(grid, occupancy, self.params, step_costs, static)
        # The obstacles that never move (CAD solids, beyond the boundary): where the robot can be at all.
        # Without them given, the first map stands in (a planner built from the CAD map, as the node does).
        self.static_passable = (self.costmap.passable.copy() if static is None
                                else CostMap(grid, static, self.params).passable)
        self.boundary = None if boundary is None else np.asarray(boundary, dtype=np.float64)
        self.goals: list[Goal] = []
        self.tolerance = 0.3
        self.vf: ValueFunction | None = None
        self.query = QueryPlanner(self.params)
        # The cost between poses for the task planner, one value function per target, kept until the
        # configuration space changes (a cell becomes passable or impassable): a map.update that only moves
        # probabilities (people walking about, uncertain cells) changes costs by little, and the tasks
        # rank tours with them; recomputing each per map.update would answer every query from scratch.
        self._distance_cache: OrderedDict[tuple[int, int, int], np.ndarray] = OrderedDict()
        self.distance_computed = 0

    @property
    def grid(self) -> GridSpec:
        return self.costmap.grid

    # goals ---------------------------------------------------------------------------------------
    def check_goal(self, k: int, x: float, y: float, theta: float = 0.0) -> Goal:
        """A goal pose validated against the map: inside the grid, the operational boundary and free space of
        the static map (CAD solids; the first map without one)."""
        if not all(math.isfinite(v) for v in (x, y, theta)):
            raise InvalidGoal(f"goal {k}: expected finite numbers, got ({x}, {y}, {theta})")
        g = self.grid
        ix, iy = g.world_to_cell(x, y)
        if not g.contains_cell(ix, iy):
            x0, x1, y0, y1 = g.extent
            raise OutsideMap(f"goal {k} ({x:.2f}, {y:.2f}) lies outside the map "
                             f"[{x0:.2f}, {x1:.2f}] x [{y0:.2f}, {y1:.2f}]")
        if self.boundary is not None and not points_in_polygon(np.array([[x, y]]), self.boundary)[0]:
            raise OutsideBoundary(f"goal {k} ({x:.2f}, {y:.2f}) lies outside the operational boundary")
        cm = self.costmap
        if not cm.passable[iy, ix] and not self.static_passable[iy, ix]:
            # Only what never moves makes a goal invalid. Mapped obstacles (visitors standing at the exhibit,
            # a stool) leave it a goal: plan leads as near as the map allows (approach_cells) and colli, the
            # horn and the visitors do the rest (§5.3); they move on, and the map with them.
            p = self.params
            what = "inside an obstacle" if cm.occupied[iy, ix] else (
                f"{cm.cspace_clearance[iy, ix]:.2f} m from an obstacle, closer than the robot's radius "
                f"{p.robot_radius:g} m"
                + (f" (plus {p.margin:g} m from what the sensors mapped)" if p.margin > 0 else ""))
            raise GoalOccupied(f"goal {k} ({x:.2f}, {y:.2f}) lies {what}; choose a pose in free space")
        return Goal(float(x), float(y), float(theta), (ix, iy))

    def set_goals(self, poses: list[tuple[float, float, float]], tolerance: float = 0.3) -> list[Goal]:
        """Replace the goals (one or more poses; the path leads to the nearest). Raises a PlanError and
        keeps the old goals if any pose is invalid."""
        if not poses:
            raise InvalidGoal("expected at least one goal pose")
        if not (math.isfinite(tolerance) and tolerance > 0):
            raise InvalidGoal(f"tolerance: expected a positive distance in metres, got {tolerance}")
        goals = [self.check_goal(k, *p) for k, p in enumerate(poses)]
        self.goals = goals
        self.tolerance = float(tolerance)
        self.vf = ValueFunction(self.costmap, [gl.cell for gl in goals])
        return goals

    def clear_goals(self) -> None:
        self.goals = []
        self.vf = None

    # the map -------------------------------------------------------------------------------------
    def update_map(self, ix0: int, iy0: int, ix1: int, iy1: int, cells: np.ndarray) -> tuple[Box, Box]:
        """A changed region of the integrated map: new costs, then selective reset (step 4) of the goals'
        value function and of nothing else. Returns (cells whose cost changed, cells reset)."""
        changed = self.costmap.update(ix0, iy0, ix1, iy1, cells)
        reset = (self.vf.selective_reset(changed, self.params.max_reset_fraction) if self.vf is not None
                 else Box())
        return changed, reset

    def iterate(self, max_sweeps: int = 1_000_000) -> bool:
        return True if self.vf is None else self.vf.iterate(max_sweeps)

    @property
    def converged(self) -> bool:
        """Always: every answer comes from an exact search (the whole value function is brought up to date
        when it is read)."""
        return True

    # paths ---------------------------------------------------------------------------------------
    def start_cell(self, x: float, y: float) -> tuple[int, int] | None:
        """The robot's cell, or (inside the C-space obstacle, e.g. pushed to a wall) the nearest cell with a
        finite value within escape_radius; None if there is none."""
        g = self.grid
        ix, iy = g.world_to_cell(x, y)
        if not g.contains_cell(ix, iy):
            return None
        V = self.vf.V
        if np.isfinite(V[iy, ix]) or self.costmap.passable[iy, ix]:
            return ix, iy
        r = int(math.ceil(self.params.escape_radius / g.resolution))
        x0, y0, x1, y1 = max(ix - r, 0), max(iy - r, 0), min(ix + r, g.nx - 1), min(iy + r, g.ny - 1)
        win = V[y0:y1 + 1, x0:x1 + 1]
        ok = np.isfinite(win)
        if not ok.any():
            return None
        yy, xx = np.nonzero(ok)
        d2 = (xx + x0 - ix) ** 2 + (yy + y0 - iy) ** 2
        best = np.flatnonzero(d2 == d2.min())
        k = best[np.argmin(win[yy[best], xx[best]])]
        if d2[k] * g.resolution ** 2 > self.params.escape_radius ** 2:
            return None
        return int(xx[k] + x0), int(yy[k] + y0)

    def values(self) -> ValueFunction | None:
        """The goals' whole value function, brought up to date (for pictures, and where the robot stands
        in an obstacle or is enclosed); None without goals."""
        if self.vf is not None:
            self.vf.iterate()
        return self.vf

    def plan(self, x: float, y: float) -> PlanResult:
        """Step 3: the path from the robot's position, post-processed for clearance. From a passable cell,
        one search from the goals that stops at the robot (QueryPlanner on this cost map, its clearance
        tiles kept); otherwise the whole value function decides where to start (escape, near field)."""
        empty = np.zeros((0, 2))
        if self.vf is None or not self.goals:
            return PlanResult("no_goal", empty, converged=True)
        d = [math.hypot(gl.x - x, gl.y - y) for gl in self.goals]
        k_near = int(np.argmin(d))
        if d[k_near] <= self.tolerance:
            return PlanResult("arrived", np.array([[x, y], [self.goals[k_near].x, self.goals[k_near].y]]),
                              goal=k_near, cost=0.0, converged=True)
        g, cm = self.grid, self.costmap
        ix, iy = g.world_to_cell(x, y)
        if g.contains_cell(ix, iy) and cm.passable[iy, ix]:
            res = self.query.plan(g, cm.c, cm.occupied, (x, y), [(gl.x, gl.y) for gl in self.goals],
                                  tiles=(cm._clear, cm._tiles, cm.tile))
            if res.state == "ok":
                return res
            if any(not cm.passable[gl.cell[1], gl.cell[0]] for gl in self.goals):
                res = self._plan_to_blocked(x, y)
                if res is not None:
                    return res
        vf = self.values()
        start = self.start_cell(x, y)
        lead: tuple[int, int] | None = None
        if start is None or not np.isfinite(vf.V[start[1], start[0]]):
            lead = self.near_field_escape(x, y)
            if lead is not None:
                start = lead
        if start is None or not np.isfinite(vf.V[start[1], start[0]]):
            why = ("the robot is outside the map" if not g.contains_cell(ix, iy) else UNREACHABLE)
            return PlanResult("unreachable", empty, converged=True, reason=why)
        cells = descend_cells(vf, start)
        if cells is None:
            return PlanResult("unreachable", empty, converged=True, reason="steepest descent did not end")
        ix, iy = cells[-1]
        k_goal = next(k for k, gl in enumerate(self.goals) if gl.cell == (int(ix), int(iy)))
        gl = self.goals[k_goal]
        cost = float(vf.V[start[1], start[0]])
        reason = ""
        if lead is None:
            pts = smooth_path(self.costmap, cells, (x, y), (gl.x, gl.y), self.params)
        else:
            # Straight across the near field to the escape cell: colli steers round what is really there.
            gx, gy = (float(v) for v in self.grid.cell_to_world(lead[0], lead[1]))
            pts = resample(np.vstack([[x, y], smooth_path(self.costmap, cells, (gx, gy), (gl.x, gl.y), self.params)]),
                           self.params.path_spacing)
            cells = np.vstack([np.array([self.grid.world_to_cell(x, y)], dtype=np.int64), cells])
            cost += math.hypot(gx - x, gy - y)
            reason = (f"enclosed by mapped obstacles within {self.params.near_field:g} m (people?); planning "
                      f"across them from ({gx:.2f}, {gy:.2f})")
        direction = math.atan2(pts[1, 1] - pts[0, 1], pts[1, 0] - pts[0, 0]) if len(pts) > 1 else None
        return PlanResult("ok", pts, goal=k_goal, cost=cost, converged=True,
                          direction=direction, cells=cells, reason=reason)

    def approach_cells(self, x: float, y: float) -> tuple[np.ndarray, np.ndarray]:
        """Where to stand for a pose that mapped (non-static) obstacles make impassable, e.g. visitors at an
        exhibit (§5.3): the passable cells within near_field of it from which the straight line to it crosses
        no static obstacle, as (K, 2) cells (ix, iy) and their distances to the pose, nearest first (empty
        when the static map itself rules the pose out)."""
        g, cm = self.grid, self.costmap
        none = np.zeros((0, 2), dtype=np.int64), np.zeros(0)
        ix, iy = g.world_to_cell(x, y)
        if not g.contains_cell(ix, iy) or not self.static_passable[iy, ix] or self.params.near_field <= 0:
            return none
        r = int(math.ceil(self.params.near_field / g.resolution))
        x0, y0, x1, y1 = max(ix - r, 0), max(iy - r, 0), min(ix + r, g.nx - 1), min(iy + r, g.ny - 1)
        yy, xx = np.nonzero(cm.passable[y0:y1 + 1, x0:x1 + 1])
        xx, yy = xx + x0, yy + y0
        cx, cy = g.cell_to_world(xx, yy)
        d = np.hypot(np.atleast_1d(cx) - x, np.atleast_1d(cy) - y)
        near = d <= self.params.near_field
        xx, yy, d = xx[near], yy[near], d[near]
        if not len(xx):
            return none
        n = max(int(math.ceil(self.params.near_field / (0.5 * g.resolution))), 2)
        t = np.linspace(0.0, 1.0, n + 1)[None, :]
        cx, cy = (np.atleast_1d(v).astype(np.float64) for v in g.cell_to_world(xx, yy))
        sx, sy = g.world_to_cell(x + t * (cx - x)[:, None], y + t * (cy - y)[:, None])
        clear = self.static_passable[np.clip(sy, 0, g.ny - 1), np.clip(sx, 0, g.nx - 1)].all(axis=1)
        order = np.argsort(d[clear], kind="stable")
        return np.column_stack([xx[clear], yy[clear]])[order].astype(np.int64), d[clear][order]

    def _plan_to_blocked(self, x: float, y: float) -> PlanResult | None:
        """The path toward goals mapped obstacles block: to the free cells nearest each blocked goal
        (APPROACH_BAND of the nearest first, then any within near_field), then straight on to the goal,
        where colli meets what is really there. None when no such cell can be reached either."""
        g, cm = self.grid, self.costmap
        near: list[tuple[np.ndarray, np.ndarray]] = []
        for gl in self.goals:
            if cm.passable[gl.cell[1], gl.cell[0]]:
                near.append((np.array([gl.cell], dtype=np.int64), np.zeros(1)))
            else:
                near.append(self.approach_cells(gl.x, gl.y))
        for band in (APPROACH_BAND, math.inf):
            owner, xy, dist = [], [], []
            for k, (cells, d) in enumerate(near):
                keep = d <= d[0] + band if len(d) else d > 0
                cx, cy = g.cell_to_world(cells[keep, 0], cells[keep, 1])
                xy += list(zip(np.atleast_1d(cx).tolist(), np.atleast_1d(cy).tolist(), strict=True))
                owner += [k] * int(keep.sum())
                dist += d[keep].tolist()
            if not xy:
                return None
            res = self.query.plan(g, cm.c, cm.occupied, (x, y), xy, tiles=(cm._clear, cm._tiles, cm.tile))
            if res.state != "ok":
                continue
            k = owner[res.goal]
            gl = self.goals[k]
            if dist[res.goal] == 0.0:
                return PlanResult("ok", res.points, goal=k, cost=res.cost, converged=True, direction=res.direction,
                                  cells=res.cells)
            pts = resample(np.vstack([res.points, [[gl.x, gl.y]]]), self.params.path_spacing)
            direction = math.atan2(pts[1, 1] - pts[0, 1], pts[1, 0] - pts[0, 0]) if len(pts) > 1 else None
            return PlanResult("ok", pts, goal=k, cost=res.cost + dist[res.goal], converged=True, direction=direction,
                              cells=res.cells, reason=f"goal {k} occupied on the map (people?): the path leads to "
                              f"{dist[res.goal]:.2f} m from it, then straight on", goal_blocked=True)
        return None

    def near_field_escape(self, x: float, y: float) -> tuple[int, int] | None:
        """Where to plan from when mapped obstacles near the robot cut it off (§3.2, §4.1): the cell within
        near_field with a finite value that minimises V + straight-line distance, reached by a straight line
        free of static obstacles. People escorting the robot get mapped all round it; they move, and the
        collision avoidance deals with them from live readings, so they must not make the goal unreachable.
        None when the static map itself encloses the robot, or nothing in reach has a value."""
        g, vf = self.grid, self.vf
        if vf is None or self.params.near_field <= 0:
            return None
        ix, iy = g.world_to_cell(x, y)
        if not g.contains_cell(ix, iy):
            return None
        r = int(math.ceil(self.params.near_field / g.resolution))
        x0, y0, x1, y1 = max(ix - r, 0), max(iy - r, 0), min(ix + r, g.nx - 1), min(iy + r, g.ny - 1)
        win = vf.V[y0:y1 + 1, x0:x1 + 1]
        yy, xx = np.nonzero(np.isfinite(win) & self.static_passable[y0:y1 + 1, x0:x1 + 1])
        if len(xx) == 0:
            return None
        cx, cy = g.cell_to_world(xx + x0, yy + y0)
        cx, cy = np.atleast_1d(cx).astype(np.float64), np.atleast_1d(cy).astype(np.float64)
        d = np.hypot(cx - x, cy - y)
        near = d <= self.params.near_field
        xx, yy, cx, cy, d = xx[near], yy[near], cx[near], cy[near], d[near]
        if len(xx) == 0:
            return None
        # Straight lines sampled every half cell; every sample must be a cell the robot could stand in
        # on the static map (the robot's own cell excepted: it may be pressed against a wall).
        n = max(int(math.ceil(self.params.near_field / (0.5 * g.resolution))), 2)
        t = np.linspace(0.0, 1.0, n + 1)[None, 1:]
        px, py = x + t * (cx - x)[:, None], y + t * (cy - y)[:, None]
        sx, sy = g.world_to_cell(px, py)
        sx, sy = np.clip(sx, 0, g.nx - 1), np.clip(sy, 0, g.ny - 1)
        ok = self.static_passable[sy, sx] | ((sx == ix) & (sy == iy))
        clear = ok.all(axis=1)
        if not clear.any():
            return None
        score = np.where(clear, win[yy, xx] + d, np.inf)
        k = int(np.argmin(score))
        return int(xx[k] + x0), int(yy[k] + y0)

    # distances -----------------------------------------------------------------------------------
    def blocked(self, poses: list[tuple[float, float, float]]) -> list[bool]:
        """Per pose: impassable on the current map although free on the static one (people standing there)."""
        g, cm = self.grid, self.costmap
        out = []
        for p in poses:
            ix, iy = g.world_to_cell(float(p[0]), float(p[1]))
            out.append(bool(g.contains_cell(ix, iy) and not cm.passable[iy, ix] and self.static_passable[iy, ix]))
        return out

    def distances(self, poses: list[tuple[float, float, float]], max_cache: int = 64) -> np.ndarray:
        """Cost from each pose to every other (matrix[i, j]: from i to j; inf when unreachable), one value
        function per target (the planner's search, as far as the poses need), kept while the configuration
        space stays the same (CostMap.cspace_version)."""
        g = self.grid
        cells = []
        for k, p in enumerate(poses):
            x, y = float(p[0]), float(p[1])
            if not (math.isfinite(x) and math.isfinite(y)):
                raise InvalidGoal(f"pose {k}: expected finite numbers, got ({p[0]}, {p[1]})")
            ix, iy = g.world_to_cell(x, y)
            if not g.contains_cell(ix, iy):
                raise OutsideMap(f"pose {k} ({x:.2f}, {y:.2f}) lies outside the map")
            cells.append((ix, iy))
        n = len(cells)
        out = np.full((n, n), np.inf)
        cm = self.costmap
        version = cm.cspace_version
        # A pose mapped obstacles make impassable (visitors at an exhibit, people round the robot) stands in
        # by the free cells near it (approach_cells): from it, the best of them plus the straight way there;
        # to it, the search starts from all of them, plus the way from the nearest (plan leads the same way).
        near: dict[int, tuple[np.ndarray, np.ndarray]] = {}

        def near_cells(i: int) -> tuple[np.ndarray, np.ndarray]:
            if i not in near:
                near[i] = self.approach_cells(float(poses[i][0]), float(poses[i][1]))
            return near[i]

        blocked = [i for i, (ix, iy) in enumerate(cells) if not cm.passable[iy, ix]]
        extra = [tuple(c) for i in blocked for c in near_cells(i)[0].tolist()]
        for j, (jx, jy) in enumerate(cells):
            if cm.passable[jy, jx]:
                seeds, offset = [(jx, jy)], 0.0
            else:
                ac, ad = near_cells(j)
                if not len(ac):
                    continue
                seeds, offset = [tuple(c) for c in ac.tolist()], float(ad[0])
            key = (version, *seeds[0], len(seeds)) if len(seeds) > 1 else (version, jx, jy)
            V = self._distance_cache.get(key)
            want = cells + extra
            if V is None or any(math.isnan(V[iy, ix]) for ix, iy in want):
                # searched only as far as these poses need (NaN beyond): the same values as the whole search
                V = ValueFunction(cm, seeds).values_at(want)
                self.distance_computed += 1
                self._distance_cache[key] = V
                while len(self._distance_cache) > max_cache:
                    self._distance_cache.popitem(last=False)
            for i, (ix, iy) in enumerate(cells):
                v = V[iy, ix]
                if i == j:
                    v = 0.0
                elif not math.isfinite(v) and (i in blocked or v == math.inf):
                    # blocked, or enclosed by mapped obstacles (a finished search: V is known round it)
                    ac, ad = near_cells(i)
                    vals = V[ac[:, 1], ac[:, 0]] + ad if len(ac) else np.zeros(0)
                    vals = vals[np.isfinite(vals)]
                    v = float(vals.min()) if len(vals) else math.inf
                out[i, j] = v + offset if i != j else 0.0
        return out


def _heap_cells(heap: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """The cells still in a search's heap when it returned: the prefix of `heap` whose positions agree
    (a slot past the heap's end holds a cell since settled (pos -2), one moved to a slot before the end,
    or, never used, anything)."""
    n, chunk, size = 0, 1024, len(pos)
    while n < len(heap):
        part = heap[n:n + chunk]
        valid = (part >= 0) & (part < size)
        bad = np.flatnonzero(~valid | (pos[np.where(valid, part, 0)] != np.arange(n, n + len(part))))
        if len(bad):
            return heap[:n + int(bad[0])].copy()
        n += len(part)
        chunk *= 4
    return heap.copy()


def descend_cells(vf: ValueFunction, start: tuple[int, int]) -> np.ndarray | None:
    """Steepest descent over V from a cell to a goal (step 3) as (N, 2) cells (ix, iy); None if it does not end."""
    g = vf.costmap.grid
    buf = np.empty((g.nx * g.ny, 2), dtype=np.int64)      # V falls strictly along the path: no cell twice
    cm = vf.costmap
    n = kernels.descend(vf.V, cm.c, cm.cd, vf.is_goal, start[0], start[1], len(buf), buf)
    if n <= 0:
        return None
    return buf[:n].copy()


def cell_path_cost(cm: CostMap, cells: np.ndarray) -> float:
    """Sum of the step costs along a cell path (what V at its start should equal once converged)."""
    if len(cells) < 2:
        return 0.0
    d = np.abs(np.diff(cells, axis=0)).sum(axis=1)
    nxt = cells[1:]
    step = np.where(d == 2, cm.cd[nxt[:, 1], nxt[:, 0]], cm.c[nxt[:, 1], nxt[:, 0]])
    total = 0.0
    for s in step:                  # summed in path order, as V accumulates it
        total = s + total
    return float(total)


def smooth_path(cm: CostMap, cells: np.ndarray, start: tuple[float, float], goal: tuple[float, float],
                params: PlannerParams) -> np.ndarray:
    """Fig. 20's post-processing of a descent on a cost map (see smooth_cells); its clearance tiles are
    kept until the map changes near them."""
    return smooth_cells(cm.grid, cm.c, cm.occupied, cells, start, goal, params, cm._clear, cm._tiles, cm.tile)


def smooth_cells(grid: GridSpec, c: np.ndarray, occupied: np.ndarray, cells: np.ndarray,
                 start: tuple[float, float], goal: tuple[float, float], params: PlannerParams,
                 clearance: np.ndarray | None = None, done: np.ndarray | None = None,
                 tile: int | None = None) -> np.ndarray:
    """Fig. 20's post-processing: over the first smooth_near metres (what the robot drives before it plans
    again) the descent's cell centres pushed toward `clearance` from obstacles and the string pulled tight
    where the straight line keeps that clearance and costs no more; beyond, the string pulled where it
    costs no more; then resampled every path_spacing. The robot's own position and the goal's are the
    ends. Never crosses an impassable cell (c = inf) that the cell path did not cross itself, and never
    costs more (`path_cost`, the line integral of the step-cost field) than the descent's polyline it
    replaces: when the pushed points would, the string is pulled over the unpushed ones. On fine grids the
    string is pulled over every k-th cell (about every SMOOTH_SPACING m), checked for impassable cells,
    with every cell as the fallback. The clearance field (capped at clearance + resolution) is computed
    only on the tiles round the near cells (`done` marks tiles already computed in `clearance`, which
    holds 0 elsewhere: nothing is shortcut through where it was not computed)."""
    res = grid.resolution
    cap = params.clearance + res
    reach = int(math.ceil(cap / res + 0.5))
    if tile is None:
        tile = tile_cells(reach)
    if clearance is None:
        clearance = np.zeros(grid.shape, dtype=np.float64)
    if done is None:
        done = np.zeros((-(-grid.ny // tile), -(-grid.nx // tile)), dtype=np.bool_)
    cells = np.ascontiguousarray(cells, dtype=np.int64)
    stride = max(1, int(round(SMOOTH_SPACING / res)))
    length = SQRT2 * res * len(cells) + 2 * res           # at least the descent's length (pushed: a little more)
    size = int(length / params.path_spacing) + 2 * len(cells) // stride + 16
    for _ in range(3):
        out = np.empty((size, 2))
        n = kernels.smooth_descent(cells, float(start[0]), float(start[1]), float(goal[0]), float(goal[1]), c,
                                   occupied, clearance, done, tile, reach, cap, grid.origin_x, grid.origin_y, res,
                                   params.clearance, stride, params.path_spacing, params.smooth_near, out)
        if n > 0:
            return out[:n].copy()
        size = -n
    raise PlanError("path post-processing: the resampled path does not fit its buffer")


def path_cost(cm: CostMap, pts: np.ndarray) -> float:
    """The cost of a polyline in world coordinates: the line integral of the cost per metre (inf through
    an impassable cell)."""
    g = cm.grid
    return float(kernels.path_cost(np.ascontiguousarray(pts, dtype=np.float64), cm.cost_per_m(), g.origin_x,
                                   g.origin_y, g.resolution))


def crosses_impassable(cm: CostMap, pts: np.ndarray, x: float, y: float, skip: float) -> bool:
    """Whether a path (world (N, 2), from the robot on) enters an impassable cell beyond its first `skip`
    metres from (x, y), where the robot stands (it may itself be inside the C-space margin there): the way
    it followed is closed."""
    p = np.asarray(pts, dtype=np.float64).reshape(-1, 2)
    far = np.flatnonzero(np.hypot(p[:, 0] - x, p[:, 1] - y) > skip)
    if len(far) < 2:
        return False
    return not math.isfinite(path_cost(cm, p[far[0]:]))


def resample(pts: np.ndarray, spacing: float) -> np.ndarray:
    """The polyline with points added so that consecutive points are at most `spacing` apart."""
    pts = np.asarray(pts, dtype=np.float64)
    if len(pts) < 2:
        return pts.copy()
    seg = np.diff(pts, axis=0)
    n = np.maximum(np.ceil(np.hypot(seg[:, 0], seg[:, 1]) / spacing).astype(np.int64), 1)
    k = np.repeat(np.arange(len(seg)), n)                       # the segment of each new point
    first = np.cumsum(n) - n
    t = (np.arange(int(n.sum())) - first[k] + 1) / n[k]
    out = np.empty((len(k) + 1, 2))
    out[0] = pts[0]
    out[1:] = pts[k] + t[:, None] * seg[k]
    return out


def occupancy_from_cad(solid: np.ndarray, outside: np.ndarray) -> np.ndarray:
    """The CAD map as the planner's occupancy before the first map.update: solids and everything beyond
    the operational boundary occupied (P = 1), the rest free (P = 0)."""
    return (np.asarray(solid, dtype=bool) | np.asarray(outside, dtype=bool)).astype(np.float32)


# --- one query on a new map ------------------------------------------------------------------------

def configuration_space(grid: GridSpec, occupancy: np.ndarray, params: PlannerParams | None = None
                        ) -> tuple[np.ndarray, np.ndarray]:
    """The configuration-space grid of a map: the axis step cost into each cell (inf where the robot's
    centre would come closer than its radius to an occupied cell) and the occupied cells (uint8)."""
    cm = CostMap(grid, occupancy, params)
    return cm.c, cm.occupied


class QueryPlanner:
    """A path from one pose on a map given as its configuration-space grid (§4.2 without keeping V):
    the values are value iteration's, found from the goals toward the robot (exact A* on the reversed
    graph, stopping when the robot's cell is final), the path follows them, and Fig. 20's post-processing
    reads a clearance field computed only by the tiles round the path. The scratch arrays are kept
    between queries on grids of one shape."""

    def __init__(self, params: PlannerParams | None = None) -> None:
        self.params = params or PlannerParams()
        self._shape: tuple[int, int] | None = None
        self.settled = 0
        self._goal_key: tuple | None = None
        self._goal_cells: tuple | None = None

    def _scratch(self, shape: tuple[int, int]) -> None:
        if self._shape != shape:
            n = shape[0] * shape[1]
            self._shape = shape
            self._stamp = np.zeros(n, dtype=np.int32)
            self._gen = 0
            self._V = np.empty(n, dtype=np.float64)
            self._key = np.empty(n, dtype=np.float64)
            self._nxt = np.empty(n, dtype=np.int32)
            self._heap = np.empty(n, dtype=np.int32)
            self._pos = np.empty(n, dtype=np.int32)
            self._clear = np.zeros(shape, dtype=np.float64)
            self._done: np.ndarray | None = None
            self._tile = 0
            self._cells: np.ndarray | None = None
            self._pts = np.empty((4096, 2))
        self._gen += 1
        if self._gen >= 2 ** 31 - 1:
            self._stamp[:] = 0
            self._gen = 1

    def plan(self, grid: GridSpec, c: np.ndarray, occupied: np.ndarray, start: tuple[float, float],
             goals: list[tuple[float, float]], tiles: tuple[np.ndarray, np.ndarray, int] | None = None
             ) -> PlanResult:
        """The path from `start` to the nearest goal on the map (c, occupied) of `configuration_space`.
        `tiles`: a clearance field kept with the map (clearance, tiles done, tile size: a CostMap's), read
        and filled where the path needs it; without, each query is on a new map."""
        empty = np.zeros((0, 2))
        if c.shape != grid.shape or occupied.shape != grid.shape:
            raise InvalidMap(f"expected grids of shape {grid.shape}, got {c.shape} and {occupied.shape}")
        if not goals:
            return PlanResult("no_goal", empty, converged=True)
        x, y = (float(v) for v in start)
        ox, oy, res = grid.origin_x, grid.origin_y, grid.resolution
        sx, sy = math.floor((x - ox) / res), math.floor((y - oy) / res)
        if not (0 <= sx < grid.nx and 0 <= sy < grid.ny):
            raise OutsideMap(f"start ({x:.2f}, {y:.2f}) lies outside the map")
        key = (tuple(goals), ox, oy, res, grid.nx, grid.ny)
        if key != self._goal_key:                  # the goals' cells, kept while the goals and grid stay
            cells = []
            for k, (gx, gy) in enumerate(goals):
                ix, iy = math.floor((float(gx) - ox) / res), math.floor((float(gy) - oy) / res)
                if not (0 <= ix < grid.nx and 0 <= iy < grid.ny):
                    raise OutsideMap(f"goal {k} ({gx:.2f}, {gy:.2f}) lies outside the map")
                cells.append((ix, iy))
            self._goal_key = key
            self._goal_cells = (cells, np.array(cells, dtype=np.int64),
                                np.array([(float(gx), float(gy)) for gx, gy in goals]))
        cells, cells_arr, goal_xy = self._goal_cells
        self._scratch(grid.shape)
        p = self.params
        cap = p.clearance + res
        reach = int(math.ceil(cap / res + 0.5))
        tile = tile_cells(reach)
        near = p.smooth_near
        if tiles is not None:
            clear, done, tile = tiles
            fresh = False
            if done.all():          # the whole field is there: every part of the path pushed for clearance
                near = math.inf
        else:
            if self._done is None or self._tile != tile:
                self._tile = tile
                self._clear[:] = 0.0
                self._done = np.zeros((-(-grid.ny // tile), -(-grid.nx // tile)), dtype=np.bool_)
            clear, done, fresh = self._clear, self._done, True
        if self._cells is None or len(self._cells) < 1024:
            self._cells = np.empty((4096, 2), dtype=np.int64)
        stride = max(1, int(round(SMOOTH_SPACING / res)))
        for _ in range(3):
            cost, n, npts, self.settled = kernels.query(
                c, occupied, cells_arr, sx, sy, x, y, goal_xy, res, ox, oy, self._stamp,
                self._gen, self._V, self._nxt, self._key, self._heap, self._pos, clear, done, fresh, tile, reach,
                cap, p.clearance, stride, p.path_spacing, near, self._cells, self._pts)
            if not math.isfinite(cost):
                return PlanResult("unreachable", empty, converged=True, reason=UNREACHABLE)
            if n >= len(self._cells):                         # the path did not fit: a longer buffer, again
                self._cells = np.empty((2 * self.settled + 2, 2), dtype=np.int64)
            elif npts < 0:
                self._pts = np.empty((-npts + 16, 2))
            else:
                break
            self._gen += 1
        else:
            raise PlanError("query: the path does not fit its buffers")
        path = self._cells[:n].copy()
        pts = self._pts[:npts].copy()
        k_goal = cells.index((int(path[-1, 0]), int(path[-1, 1])))
        direction = math.atan2(pts[1, 1] - pts[0, 1], pts[1, 0] - pts[0, 0]) if len(pts) > 1 else None
        return PlanResult("ok", pts, goal=k_goal, cost=float(cost), converged=True, direction=direction,
                          cells=path)
