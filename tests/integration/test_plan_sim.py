"""The planner in the simulator (lockstep, simulated time): the robot reaches an exhibit along plan.path
without touching anything, and takes the other way round when a stool blocks a passage (Fig. 13).

The planner in isolation, so that a failure here is the planner's: the pose comes from sim.truth as a
sharp localize.belief, a pure-pursuit follower drives instead of colli, and the stool is put into the
integrated map by the test (the map module's map.update contract). The same with every real module is
tests/integration/test_navigation_stack.py."""

import math

import numpy as np
import pytest

from compose.lockstep import Lockstep
from services.base.node import BaseNode, BaseSettings
from services.laser.node import LaserNode, LaserSettings
from services.plan.node import PlanNode, PlanSettings
from shared.bus import InMemoryBus
from shared.clock import SimClock
from shared.geometry import angle_diff
from shared.messages import Belief, MapUpdate, PlanGoal, PlanPath, Pose, Truth, VelocityCommand
from shared.museum import cad_map, load_default_museum
from shared.node import Node, on, periodic
from sim.node import SimNode, SimSettings

MUSEUM = load_default_museum()
SOLIDS = {"wall", "exhibit", "glass", "plate", "stool"}


class TruthPose(Node):
    """Test fixture: the true pose as a sharp belief."""

    name = "truthpose"

    def __init__(self, bus, clock) -> None:
        super().__init__(bus, clock)
        self.truth: Truth | None = None
        self.contacts: list = []

    @on("sim.truth")
    async def on_truth(self, msg: Truth) -> None:
        self.truth = msg
        self.contacts += [c for c in msg.contacts if c.what in SOLIDS]
        p = msg.pose
        await self.publish("localize.belief", Belief(
            t=msg.t, pose=p, mean=p, cov=np.eye(3) * 1e-4, entropy=0.0, updated_cells=0,
            hypotheses=np.array([[p.x, p.y, p.theta, 1.0]])))


class Follower(Node):
    """Test fixture: pure pursuit along plan.path."""

    name = "follower"

    def __init__(self, bus, clock, lookahead: float = 0.7, v: float = 0.5) -> None:
        super().__init__(bus, clock)
        self.path: PlanPath | None = None
        self.pose: Pose | None = None
        self.lookahead, self.v = lookahead, v
        self.states: list[str] = []

    @on("plan.path")
    def on_path(self, msg: PlanPath) -> None:
        self.path = msg
        self.states.append(msg.state)

    @on("localize.belief", latest_only=True)
    def on_belief(self, msg: Belief) -> None:
        self.pose = msg.pose

    @periodic(0.1)
    async def drive(self) -> None:
        p, path = self.pose, self.path
        if p is None or path is None or path.state not in ("ok", "stale_map") or len(path.points) < 2:
            await self.publish("base.cmd", VelocityCommand(t=self.clock.now(), v=0.0, w=0.0))
            return
        pts = path.points
        d = np.hypot(pts[:, 0] - p.x, pts[:, 1] - p.y)
        k0 = int(np.argmin(d))
        ahead = np.flatnonzero(d[k0:] >= self.lookahead)
        tx, ty = pts[k0 + ahead[0]] if len(ahead) else pts[-1]
        err = float(angle_diff(math.atan2(ty - p.y, tx - p.x), p.theta))
        w = max(-1.2, min(1.2, 2.0 * err))
        v = self.v * max(0.0, math.cos(err)) ** 3 if abs(err) < 1.0 else 0.0
        await self.publish("base.cmd", VelocityCommand(t=self.clock.now(), v=v, w=w))


def deployment(start, settings: PlanSettings | None = None):
    clock = SimClock()
    bus = InMemoryBus(clock=clock)
    sim = SimNode(bus, clock, SimSettings(museum="bonn", seed=3, visitors=0, start=list(start)))
    plan = PlanNode(bus, clock, settings or PlanSettings())
    truth, follower = TruthPose(bus, clock), Follower(bus, clock)
    nodes = [sim, BaseNode(bus, clock, BaseSettings()), LaserNode(bus, clock, LaserSettings()), truth, plan, follower]
    return Lockstep(nodes, bus, clock), bus, clock, sim, plan, truth, follower


async def run_until_arrived(ls, follower, limit_s: float) -> float:
    t0 = ls.clock.now()
    while ls.clock.now() - t0 < limit_s:
        await ls.run_for(1.0)
        if follower.path is not None and follower.path.state == "arrived":
            return ls.clock.now() - t0
    return math.inf


async def test_robot_reaches_exhibit_6_from_home_along_the_plan():
    goal = MUSEUM.exhibit("6").approach
    ls, bus, clock, sim, plan, truth, follower = deployment(MUSEUM.home)
    await ls.start()
    await ls.run_for(0.5)
    await bus.publish("plan.goal", PlanGoal(t=clock.now(), goals=[Pose(x=goal[0], y=goal[1], theta=goal[2])],
                                            label="6", source="test"))
    took = await run_until_arrived(ls, follower, 120.0)
    assert took < 120.0, f"not arrived; last state {follower.path.state if follower.path else None}"
    p = truth.truth.pose
    assert math.hypot(p.x - goal[0], p.y - goal[1]) < 0.45
    assert truth.contacts == []
    assert plan.stats["cycle"].errors == 0 and plan.stats["on_map"].errors == 0
    assert "ok" in follower.states and follower.path.label == "6"


def stools_map(stools: np.ndarray, radius: float, t: float) -> MapUpdate:
    """The integrated map with the stools where they stand, as the map module would publish it after
    seeing them (CAD plus stools), as a full map."""
    cad = cad_map(MUSEUM, 0.15)
    g = cad.grid
    occ = (cad.solid | cad.outside).astype(np.float32)
    xs, ys = g.cell_centers()
    for x, y in stools:
        occ[np.hypot(xs - x, ys - y) <= radius + 0.5 * g.resolution] = 0.95
    return MapUpdate(t=t, ix0=0, iy0=0, ix1=g.nx, iy1=g.ny, cells=occ, resolution=g.resolution,
                     origin_x=g.origin_x, origin_y=g.origin_y, nx=g.nx, ny=g.ny, full=True, source="map")


async def test_stool_in_the_gallery_passage_makes_the_robot_go_round():
    """Start west of the east gallery's narrow passage, goal inside the gallery: the short way is the
    passage; with a stool in it the robot must go round by the gallery's north end."""
    start, goal = (21.0, 11.0, 0.0), (26.5, 8.5, 0.0)
    ls, bus, clock, sim, plan, truth, follower = deployment(start)
    await ls.start()
    await ls.run_for(0.5)
    await bus.publish("map.update", stools_map(sim.world.truth()["stools"], 0.2, clock.now()))
    await bus.publish("plan.goal", PlanGoal(t=clock.now(), goals=[Pose(x=goal[0], y=goal[1], theta=0.0)],
                                            source="test"))
    await ls.run_for(0.5)
    direct = follower.path
    assert direct.state == "ok" and direct.cost < 7.5
    stool = (23.65, 11.0)
    sim.world.move_stool("s3", *stool)
    await bus.publish("map.update", stools_map(sim.world.truth()["stools"], 0.2, clock.now()))
    await ls.run_for(0.5)
    detour = follower.path
    assert detour.state == "ok" and detour.map_source == "map"
    assert detour.cost > direct.cost + 8.0
    assert np.hypot(detour.points[:, 0] - stool[0], detour.points[:, 1] - stool[1]).min() > 1.0
    assert detour.points[:, 1].max() > 18.5                      # round by the gallery's north end
    took = await run_until_arrived(ls, follower, 150.0)
    assert took < 150.0
    p = truth.truth.pose
    assert math.hypot(p.x - goal[0], p.y - goal[1]) < 0.45
    assert truth.contacts == []
    stools = dict(zip(sim.world.stool_ids, sim.world.truth()["stools"], strict=True))
    assert np.hypot(*(stools["s3"] - np.array(stool))) < 0.05     # nobody pushed the stool away


@pytest.mark.parametrize("blocked", [True])
async def test_enclosed_goal_is_unreachable_and_the_robot_stays(blocked):
    """A goal in the lobby with its only door blocked: `unreachable`, no path, no motion."""
    start, goal = (12.0, 10.0, 0.0), (5.3, 3.5, 0.0)
    ls, bus, clock, sim, plan, truth, follower = deployment(start)
    await ls.start()
    cad = cad_map(MUSEUM, 0.15)
    g = cad.grid
    occ = (cad.solid | cad.outside).astype(np.float32)
    ix0, iy0 = g.world_to_cell(6.9, 6.5)
    ix1, iy1 = g.world_to_cell(8.8, 7.5)
    occ[iy0:iy1, ix0:ix1] = 0.9
    await bus.publish("map.update", MapUpdate(t=clock.now(), ix0=0, iy0=0, ix1=g.nx, iy1=g.ny, cells=occ,
                                              resolution=g.resolution, origin_x=g.origin_x, origin_y=g.origin_y,
                                              nx=g.nx, ny=g.ny, full=True, source="map"))
    await bus.publish("plan.goal", PlanGoal(t=clock.now(), goals=[Pose(x=goal[0], y=goal[1], theta=0.0)],
                                            source="test"))
    await ls.run_for(5.0)
    assert follower.path.state == "unreachable" and len(follower.path.points) == 0
    p = truth.truth.pose
    assert math.hypot(p.x - start[0], p.y - start[1]) < 0.05
