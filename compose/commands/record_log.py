"""rhino record-log: drive the simulated robot through the museum and write a CARMEN log (shared.logs).

The robot is steered by a scripted exploration harness, like a person pushing it around with a
joystick: it visits the exhibits' approach poses in a seeded random order along shortest paths on a
coarse clearance grid, slowing down for visitors. The harness reads the simulator's ground truth for
steering only; the log holds what the robot itself records: laser scans, sonar scans and raw odometry
(and, with --truth, CARMEN TRUEPOS lines for evaluation).
"""

from __future__ import annotations

import argparse
import asyncio
import heapq
import math
import sys
import time
from pathlib import Path

import numpy as np

from shared.bus import Bus
from shared.clock import Clock
from shared.geometry import GridSpec, angle_diff
from shared.logs import LogWriter, OdomRecord, ScanRecord, TruthRecord
from shared.messages import LaserScan, Odometry, RangeScan, Tactile, Truth, VelocityCommand
from shared.museum import Museum, solid_clearance
from shared.node import Node, on, periodic
from shared.polygons import points_in_polygon
from shared.robot import DEFAULT_ROBOT

PLAN_RES = 0.2          # m, the harness's planning grid
CLEARANCE = 0.5         # m from every solid the harness's paths keep
LOOKAHEAD = 1.0         # m along the path to the point the harness steers at


class PathField:
    """Shortest-path distances to one goal on a coarse clearance grid (8-connected Dijkstra)."""

    def __init__(self, museum: Museum, resolution: float = PLAN_RES, clearance: float = CLEARANCE) -> None:
        self.grid = GridSpec.covering(*museum.bounds, resolution=resolution)
        xs, ys = self.grid.cell_centers()
        clear = solid_clearance(museum, np.column_stack([xs.ravel(), ys.ravel()])).reshape(self.grid.shape)
        self.walkable = (clear >= clearance) & self._inside(museum, xs, ys)
        self.clear = clear
        self.dist: np.ndarray | None = None

    @staticmethod
    def _inside(museum: Museum, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        return points_in_polygon(np.column_stack([xs.ravel(), ys.ravel()]), museum.boundary).reshape(xs.shape)

    def nearest_walkable(self, x: float, y: float) -> tuple[int, int] | None:
        ix, iy = self.grid.world_to_cell(x, y)
        cand = np.argwhere(self.walkable)
        if len(cand) == 0:
            return None
        j = int(np.argmin((cand[:, 0] - iy) ** 2 + (cand[:, 1] - ix) ** 2))
        return int(cand[j, 1]), int(cand[j, 0])

    def plan_to(self, x: float, y: float, obstacles: np.ndarray | None = None) -> bool:
        """Distances to the goal (x, y), around the static map and `obstacles` (K, 2) of radius 0.25 m."""
        goal = self.nearest_walkable(x, y)
        if goal is None:
            return False
        ny, nx = self.grid.shape
        dist = np.full((ny, nx), np.inf)
        dist[goal[1], goal[0]] = 0.0
        heap = [(0.0, goal[0], goal[1])]
        steps = [(1, 0, 1.0), (-1, 0, 1.0), (0, 1, 1.0), (0, -1, 1.0), (1, 1, math.sqrt(2)), (1, -1, math.sqrt(2)),
                 (-1, 1, math.sqrt(2)), (-1, -1, math.sqrt(2))]
        walk = self.walkable.copy()
        if obstacles is not None and len(obstacles):
            xs, ys = self.grid.cell_centers()
            for ox, oy in np.asarray(obstacles).reshape(-1, 2):
                walk &= np.hypot(xs - ox, ys - oy) > 0.6
            walk[goal[1], goal[0]] = True
        while heap:
            d, ix, iy = heapq.heappop(heap)
            if d > dist[iy, ix]:
                continue
            for sx, sy, c in steps:
                jx, jy = ix + sx, iy + sy
                if 0 <= jx < nx and 0 <= jy < ny and walk[jy, jx]:
                    nd = d + c * self.grid.resolution
                    if nd < dist[jy, jx]:
                        dist[jy, jx] = nd
                        heapq.heappush(heap, (nd, jx, jy))
        self.dist = dist
        return True

    def carrot(self, x: float, y: float, lookahead: float = LOOKAHEAD) -> tuple[float, float] | None:
        """A point about `lookahead` metres down the path from (x, y)."""
        if self.dist is None:
            return None
        ix, iy = self.grid.world_to_cell(x, y)
        ny, nx = self.grid.shape
        if not (0 <= ix < nx and 0 <= iy < ny) or not np.isfinite(self.dist[iy, ix]):
            # off the path's grid (too close to something): head for the cheapest way back onto it
            xs, ys = self.grid.cell_centers()
            cost = self.dist + 2.0 * np.hypot(xs - x, ys - y)
            j = int(np.argmin(np.where(np.isfinite(cost), cost, np.inf)))
            if not np.isfinite(cost.flat[j]):
                return None
            return float(xs.flat[j]), float(ys.flat[j])
        travelled = 0.0
        for _ in range(int(lookahead / self.grid.resolution) + 1):
            best, bx, by = self.dist[iy, ix], ix, iy
            for sx in (-1, 0, 1):
                for sy in (-1, 0, 1):
                    jx, jy = ix + sx, iy + sy
                    if 0 <= jx < nx and 0 <= jy < ny and self.dist[jy, jx] < best:
                        best, bx, by = self.dist[jy, jx], jx, jy
            if (bx, by) == (ix, iy):
                break
            travelled += math.hypot(bx - ix, by - iy) * self.grid.resolution
            ix, iy = bx, by
            if travelled >= lookahead:
                break
        return self.grid.cell_to_world(ix, iy)

    def remaining(self, x: float, y: float) -> float:
        ix, iy = self.grid.world_to_cell(x, y)
        if self.dist is None or not self.grid.contains_cell(ix, iy):
            return math.inf
        return float(self.dist[iy, ix])


class Explorer(Node):
    """The exploration harness: steers from the truth (sim.truth) to exhibit after exhibit via base.cmd."""

    name = "explorer"

    def __init__(self, bus: Bus, clock: Clock, museum: Museum, seed: int = 0, v_max: float = 0.7,
                 period: float = 0.25) -> None:
        super().__init__(bus, clock)
        self.museum = museum
        self.rng = np.random.default_rng(np.random.SeedSequence([seed, 0xE8]))
        self.field = PathField(museum)
        self.v_max = min(v_max, DEFAULT_ROBOT.v_max)
        self.period = period
        self.goals = [e.approach for e in museum.exhibits]
        self.order: list[int] = []
        self.goal: tuple[float, float, float] | None = None
        self.truth: Truth | None = None
        self.progress_t = 0.0
        self.progress_d = math.inf
        self.reached = 0
        self.backing_until = -1.0
        self.replan = False

    @on("sim.truth", latest_only=True, start="latest")
    def on_truth(self, msg: Truth) -> None:
        self.truth = msg

    @on("tactile", latest_only=True)
    def on_tactile(self, msg: Tactile) -> None:
        if msg.pressed.any() and self.clock.now() > self.backing_until:
            self.backing_until = self.clock.now() + 1.5      # back off, then find a way round
            self.replan = True

    def _next_goal(self, x: float, y: float) -> None:
        for _ in range(len(self.goals) + 1):
            if not self.order:
                self.order = list(self.rng.permutation(len(self.goals)))
            g = self.goals[self.order.pop()]
            stools = self.truth.stools if self.truth is not None else None
            if math.hypot(g[0] - x, g[1] - y) > 1.5 and self.field.plan_to(g[0], g[1], stools):
                self.goal = g
                self.progress_t = self.clock.now()
                self.progress_d = self.field.remaining(x, y)
                return
        self.goal = None

    @periodic("period")
    async def steer(self) -> None:
        if self.truth is None:
            return
        p = self.truth.pose
        now = self.clock.now()
        if self.goal is None or self.field.remaining(p.x, p.y) < 0.4:
            if self.goal is not None:
                self.reached += 1
            self._next_goal(p.x, p.y)
            if self.goal is None:
                return
        d = self.field.remaining(p.x, p.y)
        if d < self.progress_d - 0.3:
            self.progress_d, self.progress_t = d, now
        elif now - self.progress_t > 15.0:           # stuck: back off a little, then try the next exhibit
            self.backing_until = now + 1.5
            self._next_goal(p.x, p.y)
        if now < self.backing_until:
            v, w = -0.15, 0.6
        else:
            if self.replan and self.goal is not None:
                self.replan = False
                self.field.plan_to(self.goal[0], self.goal[1], self.truth.stools)
            v, w = self._command(p.x, p.y, p.theta)
        await self.publish("base.cmd", VelocityCommand(t=now, v=v, w=w))

    def _command(self, x: float, y: float, th: float) -> tuple[float, float]:
        target = self.field.carrot(x, y)
        if target is None:
            return 0.0, 0.5
        err = float(angle_diff(math.atan2(target[1] - y, target[0] - x), th))
        w = float(np.clip(2.0 * err, -DEFAULT_ROBOT.w_max * 0.8, DEFAULT_ROBOT.w_max * 0.8))
        v = self.v_max * max(0.0, math.cos(err)) ** 3
        if abs(err) > math.radians(50):
            v = 0.0
        # people and stools ahead: slow down, stop when close (a careful joystick, not colli)
        vis = np.vstack([self.truth.visitors, self.truth.stools]) if self.truth is not None else np.zeros((0, 2))
        if len(vis):
            rel = vis - np.array([x, y])
            dist = np.hypot(rel[:, 0], rel[:, 1])
            ahead = np.abs(angle_diff(np.arctan2(rel[:, 1], rel[:, 0]), np.full(len(vis), th))) < math.radians(40)
            near = dist[ahead].min() if ahead.any() else math.inf
            if near < 0.55:                  # closer than ~5 cm between bodies: wait for them to step aside
                v = 0.0
            elif near < 1.2:                 # creep, so that people see where the robot is going
                v = min(v, 0.05 + 0.3 * (near - 0.55) / 0.65)
        if self._clearance(x, y) < 0.35:
            v = min(v, 0.25)
        return v, w

    def _clearance(self, x: float, y: float) -> float:
        ix, iy = self.field.grid.world_to_cell(x, y)
        if not self.field.grid.contains_cell(ix, iy):
            return 0.0
        return float(self.field.clear[iy, ix])

    def figures(self) -> dict:
        return {"goals_reached": self.reached}


class Recorder(Node):
    """Writes what the robot records (laser.scan, sonar, odom; sim.truth with --truth) to a LogWriter."""

    name = "recorder"

    def __init__(self, bus: Bus, clock: Clock, writer: LogWriter, sonar: bool = True, truth: bool = False) -> None:
        super().__init__(bus, clock)
        self.writer = writer
        self.counts = {"laser": 0, "sonar": 0, "odom": 0, "truth": 0}
        if sonar:
            self.subscribe("sonar", self.on_sonar)
        if truth:
            self.subscribe("sim.truth", self.on_truth)

    @on("laser.scan")
    def on_scan(self, msg: LaserScan) -> None:
        angles = msg.angle_min + np.arange(len(msg.ranges)) * msg.angle_increment
        o = msg.odom
        self.writer.write(ScanRecord("laser", msg.t, msg.ranges, angles, msg.range_max, (o.x, o.y, o.theta)))
        self.counts["laser"] += 1

    def on_sonar(self, msg: RangeScan) -> None:
        if msg.odom is None:
            return
        o = msg.odom
        self.writer.write(ScanRecord("sonar", msg.t, msg.ranges, msg.angles.astype(np.float64), msg.range_max,
                                     (o.x, o.y, o.theta), cone=msg.cone))
        self.counts["sonar"] += 1

    @on("odom")
    def on_odom(self, msg: Odometry) -> None:
        self.writer.write(OdomRecord(msg.t, msg.x, msg.y, msg.theta, msg.v, msg.w))
        self.counts["odom"] += 1

    def on_truth(self, msg: Truth) -> None:
        p = msg.pose
        self.writer.write(TruthRecord(msg.t, (p.x, p.y, p.theta)))
        self.counts["truth"] += 1


async def record(museum: str, minutes: float, seed: int, visitors: int, out: Path, sonar: bool = True,
                 truth: bool = False, progress: bool = True) -> dict:
    """Run the simulator with the harness for `minutes` of simulated time and write the log."""
    from compose.lockstep import Lockstep, ProgressBar
    from services.base.node import BaseNode, BaseSettings
    from services.laser.node import LaserNode, LaserSettings
    from shared.bus import InMemoryBus
    from shared.clock import SimClock
    from sim.node import SimNode, SimSettings

    clock = SimClock()
    bus = InMemoryBus(clock=clock)
    sim = SimNode(bus, clock, SimSettings(museum=museum, seed=seed, visitors=visitors))
    with LogWriter(out) as writer:
        writer.header(f"rhino record-log --museum {museum} --minutes {minutes:g} --seed {seed} "
                      f"--visitors {visitors}")
        writer.laser_params(DEFAULT_ROBOT.laser.angles(), DEFAULT_ROBOT.laser.max_range)
        recorder = Recorder(bus, clock, writer, sonar=sonar, truth=truth)
        explorer = Explorer(bus, clock, sim.museum, seed=seed)
        nodes = [sim, BaseNode(bus, clock, BaseSettings()), LaserNode(bus, clock, LaserSettings()), explorer,
                 recorder]
        ls = Lockstep(nodes, bus, clock)
        await ls.start()
        total = minutes * 60.0
        await ls.run_until(total, progress=ProgressBar(total) if progress else None)
        await ls.stop()
    return {"out": str(out), "records": dict(recorder.counts), "goals_reached": explorer.reached,
            "distance_m": round(float(sim.world.truth()["odometer"]), 2)}


def _run(args: argparse.Namespace) -> int:
    from shared.museum import MuseumError, load_museum, museum_path

    try:
        load_museum(museum_path(args.museum))
    except MuseumError as e:
        print(f"rhino record-log: {e}", file=sys.stderr)
        return 2
    if not args.minutes > 0:
        print(f"rhino record-log: --minutes: expected a positive number, got {args.minutes}", file=sys.stderr)
        return 2
    if args.visitors < 0:
        print(f"rhino record-log: --visitors: expected a count >= 0, got {args.visitors}", file=sys.stderr)
        return 2
    t0 = time.monotonic()
    res = asyncio.run(record(args.museum, args.minutes, args.seed, args.visitors, Path(args.out),
                             sonar=not args.no_sonar, truth=args.truth, progress=not args.quiet))
    r = res["records"]
    truth = f", {r['truth']} true poses" if args.truth else ""
    print(f"wrote {res['out']}: {r['laser']} laser scans, {r['sonar']} sonar scans, {r['odom']} odometry "
          f"records{truth}; the robot drove "
          f"{res['distance_m']} m and reached {res['goals_reached']} exhibits "
          f"({time.monotonic() - t0:.1f} s wall time)", file=sys.stderr)
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("record-log", help="drive the simulated robot around and write a CARMEN log")
    p.add_argument("--museum", default="bonn", help="museum name in sim/museums or path to a museum file")
    p.add_argument("--minutes", type=float, default=5.0, help="simulated minutes to record")
    p.add_argument("--seed", type=int, default=1, help="random seed of the simulator and the harness")
    p.add_argument("--visitors", type=int, default=10, help="visitors in the museum")
    p.add_argument("--out", default="sim.log.gz", help="log file to write (.gz: gzip)")
    p.add_argument("--no-sonar", action="store_true", help="do not record the sonar ring")
    p.add_argument("--truth", action="store_true", help="also write the true pose (CARMEN TRUEPOS lines)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_run)
