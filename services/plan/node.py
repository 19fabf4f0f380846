"""plan node: map.update, localize.belief and plan.goal in; plan.path out, every cycle while it matters (§4.2).

Until the first map.update the planner plans on the museum's CAD map (solids and everything beyond the
operational boundary occupied), so the robot can move from the start. Each map.update is applied as a
changed region: new costs and C-space there, the goals' value function reset selectively. The planning
cycle (`period`) searches from the goals to the most likely pose (exact, stopping at the robot; the
clearance field kept with the map) and publishes the path when it changed, while the robot moves, and at
least every `heartbeat_s`. The whole value function is brought up to date only where it is read: plan.value
every `value_period`, a robot inside an obstacle or enclosed, the task planner's distances.
"""

from __future__ import annotations

import math
from typing import ClassVar, Literal

import numpy as np
from pydantic import Field

from services.plan.core import (
    InvalidMap,
    MotionPlanner,
    PlanError,
    PlannerParams,
    PlanResult,
    crosses_impassable,
    occupancy_from_cad,
)
from shared.bus import Bus
from shared.clock import Clock
from shared.config import Settings
from shared.geometry import GridSpec
from shared.messages import Belief, DistanceQuery, DistanceReply, MapUpdate, PlanGoal, PlanPath, PlanValue, Pose
from shared.museum import cad_map, load_museum, museum_path
from shared.node import Node, on, periodic
from shared.robot import DEFAULT_ROBOT


class PlanSettings(Settings):
    env_prefix: ClassVar[str] = "RHINO_PLAN_"
    side: Literal["onboard", "offboard"] = "offboard"
    resolution: float = Field(0.15, ge=0.02, le=1.0, description="grid of the CAD map planned on before map.update")
    alpha: float = Field(20.0, ge=0, le=1000, description="cost per metre = 1 + alpha * P(occupied)")
    occupied_threshold: float = Field(0.6, gt=0, lt=1, description="P above this is an obstacle (C-space)")
    clearance: float = Field(0.6, ge=DEFAULT_ROBOT.radius, le=3, description="side clearance the path seeks, m")
    margin: float = Field(0.06, ge=0, le=0.3, description="m more than the robot's radius kept from mapped (not "
                          "static) obstacles: the margin colli keeps (§4.1), so no path leads through a gap beside "
                          "a stool it will not drive through")
    deadband: float = Field(0.02, ge=0, lt=0.5, description="changes of P below this do not re-plan")
    period: float = Field(0.25, gt=0, le=5, description="planning cycle, s")
    heartbeat_s: float = Field(1.0, gt=0, le=30, description="publish plan.path at least this often, s")
    max_sweeps: int = Field(200, ge=1, le=100_000, description="kept for old deployments: the search is exact")
    stale_map_s: float = Field(30.0, gt=0, description="a map.update older than this makes the plan stale_map")
    tolerance: float = Field(0.3, gt=0, le=10, description="default goal tolerance, m")
    move_eps: float = Field(0.02, gt=0, description="the robot moved when its pose changed by this much, m")
    value_period: float = Field(5.0, gt=0, le=600, description="plan.value (V, for pictures) at most this often, s")
    value_cells: int = Field(400, ge=16, le=4000, description="plan.value is thinned to at most this many cells a side")


SETTINGS = PlanSettings


def value_thumbnail(V: np.ndarray, k: int) -> np.ndarray:
    """V in blocks of k x k cells, each the least finite value in it (NaN: no path from any of them)."""
    v = np.where(np.isfinite(V), V, np.inf).astype(np.float32)
    ny, nx = v.shape
    pad = np.full((-(-ny // k) * k, -(-nx // k) * k), np.inf, np.float32)
    pad[:ny, :nx] = v
    out = pad.reshape(pad.shape[0] // k, k, pad.shape[1] // k, k).min(axis=(1, 3))
    return np.where(np.isfinite(out), out, np.nan).astype(np.float32)


def _grid_of(msg: MapUpdate) -> GridSpec:
    return GridSpec(msg.origin_x, msg.origin_y, msg.resolution, msg.nx, msg.ny)


def _same_grid(a: GridSpec, b: GridSpec) -> bool:
    return (a.nx, a.ny) == (b.nx, b.ny) and all(
        math.isclose(u, v, abs_tol=1e-9) for u, v in ((a.origin_x, b.origin_x), (a.origin_y, b.origin_y),
                                                       (a.resolution, b.resolution)))


class PlanNode(Node):
    name = "plan"

    def __init__(self, bus: Bus, clock: Clock, settings: PlanSettings | None = None) -> None:
        super().__init__(bus, clock)
        self.settings = s = settings or PlanSettings()
        self.period = s.period
        self.value_period = s.value_period
        radius = DEFAULT_ROBOT.radius
        self.params = PlannerParams(robot_radius=radius, alpha=s.alpha, margin=s.margin,
                                    occupied_threshold=s.occupied_threshold, clearance=s.clearance,
                                    deadband=s.deadband)
        self.museum = load_museum(museum_path(s.museum))
        cad = cad_map(self.museum, s.resolution)
        static = occupancy_from_cad(cad.solid, cad.outside)
        self.planner = MotionPlanner(cad.grid, static, self.museum.boundary, self.params, static=static)
        self.map_source: Literal["cad", "map"] = "cad"
        self.map_t: float | None = None
        self.pose: Pose | None = None
        self.pose_t: float | None = None
        self.label = ""
        self.rejected_goal = ""          # reason of the last goal refused over the bus, until a new one
        self.latest: PlanPath | None = None
        self.result: PlanResult | None = None
        self._sig: tuple | None = None
        self._pub_pose: Pose | None = None
        self._pub_t = -math.inf
        self._own_goals: set[int] = set()    # seq of plan.goal messages this node published and not yet read
        self._detour_t = -math.inf
        self.counts = {"map_updates": 0, "map_rejected": 0, "map_regrids": 0, "goals": 0, "goals_rejected": 0,
                       "cells_changed": 0, "cells_reset": 0}

    # --- inputs --------------------------------------------------------------------------------
    @on("map.update")                  # replayed from the newest full map on start (shared.node)
    async def on_map(self, msg: MapUpdate) -> None:
        try:
            self.apply_map(msg)
        except PlanError as e:
            self.counts["map_rejected"] += 1
            self.log.warning("map.update %d rejected (the last valid map stays): %s", msg.seq, e)
            return
        if not self.resuming:          # restoring after a restart: one plan once all is restored
            await self.replan()

    def apply_map(self, msg: MapUpdate) -> None:
        grid = _grid_of(msg)
        if not _same_grid(grid, self.planner.grid):
            if not msg.full:
                raise InvalidMap(f"a partial update on grid {msg.nx} x {msg.ny} at {msg.resolution} m, but the "
                                 f"planner's grid is {self.planner.grid.nx} x {self.planner.grid.ny} at "
                                 f"{self.planner.grid.resolution} m; waiting for a full map")
            self._regrid(grid, msg.cells)
        else:
            changed, reset = self.planner.update_map(msg.ix0, msg.iy0, msg.ix1, msg.iy1, msg.cells)
            self.counts["cells_changed"] += changed.cells
            self.counts["cells_reset"] += reset.cells
        self.counts["map_updates"] += 1
        self.map_source = "map"
        self.map_t = msg.t

    def _regrid(self, grid: GridSpec, cells: np.ndarray) -> None:
        """A full map on another grid: plan on it from now on (goals re-validated on it)."""
        if cells.shape != grid.shape:
            raise InvalidMap(f"a full map of {grid.nx} x {grid.ny} cells must carry cells of shape {grid.shape}, "
                             f"got {cells.shape}")
        cad = cad_map(self.museum, grid.resolution)
        static = occupancy_from_cad(cad.solid, cad.outside) if _same_grid(cad.grid, grid) else None
        planner = MotionPlanner(grid, cells, self.museum.boundary, self.params, static=static)
        goals = [(g.x, g.y, g.theta) for g in self.planner.goals]
        if goals:
            try:
                planner.set_goals(goals, self.planner.tolerance)
            except PlanError as e:
                self.rejected_goal = f"the goals do not fit the new map: {e}"
        self.planner = planner
        self.counts["map_regrids"] += 1
        self.log.info("planning on the map's grid now: %d x %d at %g m", grid.nx, grid.ny, grid.resolution)

    @on("localize.belief", latest_only=True, start="latest")
    async def on_belief(self, msg: Belief) -> None:
        p = msg.pose
        if not all(math.isfinite(v) for v in (p.x, p.y, p.theta)):
            self.log.warning("belief with a non-finite pose skipped")
            return
        first = self.pose is None
        self.pose, self.pose_t = p, msg.t
        if first and self.planner.goals and not self.resuming:
            await self.replan()        # no_pose -> a path at once; later poses wait for the cycle

    @on("plan.goal", start="latest")
    async def on_goal(self, msg: PlanGoal) -> None:
        if msg.source == self.name and msg.seq in self._own_goals:
            self._own_goals.discard(msg.seq)      # a goal set over HTTP, already in force
            return
        if not msg.goals:
            self.clear_goals()
        else:
            try:
                self.set_goals([(g.x, g.y, g.theta) for g in msg.goals], msg.tolerance, msg.label)
            except PlanError as e:
                self.log.warning("plan.goal %r refused: %s", msg.label, e)
                self.planner.clear_goals()
                self.label = msg.label
                self.rejected_goal = str(e)
        if not self.resuming:
            await self.replan()

    @on("plan.distances.request")
    async def on_distances(self, msg: DistanceQuery) -> None:
        """The task planner's question (§4.3): the cost between every pair of poses on the current map, as
        POST /distances answers it; a bad query is answered with the reason instead of a matrix."""
        poses, error, m, blocked = msg.poses, "", np.zeros((0, 0)), []
        if poses.ndim != 2 or poses.shape[1] != 3 or not 1 <= len(poses) <= 64:
            error = f"poses must be (N, 3) with 1 <= N <= 64, got {poses.shape}"
        else:
            try:
                m = self.planner.distances([tuple(p) for p in poses])
                blocked = self.planner.blocked([tuple(p) for p in poses])
            except PlanError as e:
                error = f"{e.code}: {e}"
        if error:
            self.log.warning("plan.distances.request %s refused: %s", msg.query_id, error)
        await self.publish("plan.distances.reply", DistanceReply(t=self.clock.now(), query_id=msg.query_id,
                                                                 matrix=m, error=error, blocked=blocked))

    # --- commands (also used by the HTTP routes) -----------------------------------------------
    def set_goals(self, poses: list[tuple[float, float, float]], tolerance: float | None = None,
                  label: str = "") -> None:
        """Validate and set the goals; raises a PlanError (and keeps the old goals) when one is invalid."""
        try:
            self.planner.set_goals(poses, self.settings.tolerance if tolerance is None else tolerance)
        except PlanError:
            self.counts["goals_rejected"] += 1
            raise
        self.counts["goals"] += 1
        self.label = label
        self.rejected_goal = ""

    async def record_goal(self) -> None:
        """A goal set or cleared over HTTP goes on plan.goal too: the bus holds the goal in force, so a
        restarted planner (kill -9) takes it up again."""
        pl = self.planner
        msg = PlanGoal(t=self.clock.now(), goals=[Pose(x=g.x, y=g.y, theta=g.theta) for g in pl.goals],
                       tolerance=pl.tolerance, label=self.label)
        await self.publish("plan.goal", msg)
        self._own_goals.add(msg.seq)

    def clear_goals(self) -> None:
        self.planner.clear_goals()
        self.label = ""
        self.rejected_goal = ""

    # --- the planning cycle --------------------------------------------------------------------
    @periodic("period")
    async def cycle(self) -> None:
        """The path from the most likely pose, published (§4.2 step 3: at regular intervals)."""
        await self.replan()

    async def replan(self) -> PlanPath:
        msg = self.compose()
        now = self.clock.now()
        sig = (msg.state, msg.label, None if msg.goal is None else (msg.goal.x, msg.goal.y),
               round(msg.cost, 3) if math.isfinite(msg.cost) else None, msg.converged,
               np.round(msg.points, 2).tobytes())
        p, q = self.pose, self._pub_pose
        moved = p is not None and q is not None and math.hypot(p.x - q.x, p.y - q.y) > self.settings.move_eps
        if sig != self._sig or moved or now - self._pub_t >= self.settings.heartbeat_s - 1e-9:
            await self.publish("plan.path", msg)
            self._sig, self._pub_pose, self._pub_t = sig, self.pose, now
        self.latest = msg
        return msg

    def compose(self) -> PlanPath:
        """The plan.path message for the current goals, map and pose."""
        pl = self.planner
        now = self.clock.now()
        goals = [Pose(x=g.x, y=g.y, theta=g.theta) for g in pl.goals]
        base = dict(t=now, goals=goals, label=self.label, start=self.pose, map_source=self.map_source,
                    map_t=self.map_t, sweeps=0, points=np.zeros((0, 2)))
        if self.rejected_goal:
            return PlanPath(state="invalid_goal", reason=self.rejected_goal, **base)
        if not pl.goals:
            return PlanPath(state="no_goal", converged=True, reason="no goal: POST /goal or publish plan.goal",
                            **base)
        if self.pose is None:
            return PlanPath(state="no_pose", converged=pl.converged, reason="no localize.belief yet", **base)
        res = pl.plan(self.pose.x, self.pose.y)
        self.result = res
        state, reason = res.state, res.reason
        stale = self.map_t is not None and now - self.map_t > self.settings.stale_map_s
        if stale and state in ("ok", "unreachable", "planning"):
            reason = (f"the last map.update is {now - self.map_t:.0f} s old; planning on the last valid map"
                      + (f" ({state}: {res.reason})" if state != "ok" else ""))
            state = "stale_map"
        goal = goals[res.goal] if res.goal is not None else None
        base["points"] = res.points
        # The path published last (to the same request) now crosses impassable cells ahead: something stood
        # there for the map's persistence, and this path is a global detour round it (colli takes it at once).
        last = self.latest
        detour = bool(state == "ok" and last is not None and last.state == "ok" and last.label == self.label
                      and crosses_impassable(pl.costmap, last.points, self.pose.x, self.pose.y,
                                             self.params.robot_radius + pl.grid.resolution)
                      and not crosses_impassable(pl.costmap, res.points, self.pose.x, self.pose.y,
                                                 self.params.robot_radius + pl.grid.resolution))
        if detour:
            self._detour_t = now
        detour = state == "ok" and now - self._detour_t <= 1.0      # said for a second: no reader misses it
        return PlanPath(state=state, goal=goal, cost=res.cost, converged=res.converged,
                        direction=res.direction, reason=reason or ("detour: the way ahead is closed" if detour else ""),
                        goal_blocked=state == "ok" and res.goal_blocked,
                        detour=detour, **base)

    @periodic("value_period")
    async def publish_value(self) -> None:
        """V as a picture for recordings (Fig. 20), thinned by block minimum to `value_cells` a side."""
        g = self.planner.grid
        vf = self.planner.values() if self.planner.goals else None
        if vf is None:
            return
        k = max(1, math.ceil(max(g.nx, g.ny) / self.settings.value_cells))
        v = value_thumbnail(vf.V, k)
        await self.publish("plan.value", PlanValue(t=self.clock.now(), values=v, resolution=g.resolution * k,
                                                   origin_x=g.origin_x, origin_y=g.origin_y, label=self.label))

    # --- status --------------------------------------------------------------------------------
    def figures(self) -> dict:
        pl = self.planner
        g = pl.grid
        vf = pl.vf
        out = {"state": self.latest.state if self.latest else None, "map_source": self.map_source,
               "map_t": self.map_t, "grid": {"nx": g.nx, "ny": g.ny, "resolution": g.resolution},
               "map_version": pl.costmap.version, "cspace_version": pl.costmap.cspace_version,
               "goals": len(pl.goals), "converged": pl.converged, "pose_t": self.pose_t,
               "search_settled": pl.query.settled, "distance_functions": pl.distance_computed, **self.counts}
        if vf is not None:
            out["iteration"] = vf.stats.as_dict() | {"restarts": vf.restarts}
        return out

    def report(self) -> dict:
        r = super().report()
        r["plan"] = {k: v for k, v in self.counts.items()}
        r["plan"]["state"] = self.latest.state if self.latest else None
        return r


def make_node(bus: Bus, clock: Clock, settings: PlanSettings | None = None) -> PlanNode:
    return PlanNode(bus, clock, settings)
