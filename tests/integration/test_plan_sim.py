"""The planner in the simulator (lockstep, simulated time): the robot reaches an exhibit along plan.path
without touching anything, and takes the other way round when a stool blocks a passage (Fig. 13).

The planner with the map module but without localization and collision avoidance, so that a failure
here is the planner's or the map's: the pose comes from sim.truth as a sharp localize.belief, a
pure-pursuit follower drives instead of colli, and stools are put into the simulator and seen by the
laser and sonar (the map's own evidence). The same with every real module is
tests/integration/test_navigation_stack.py."""

import math

import numpy as np
import pytest

from compose.lockstep import Lockstep
from services.base.node import BaseNode, BaseSettings
from services.laser.node import LaserNode, LaserSettings
from services.map.node import MapNode, MapSettings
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


def deployment(start, settings: PlanSettings | None = None, mapper: bool = False, visitors: int = 0,
               mix: dict | None = None):
    clock = SimClock()
    bus = InMemoryBus(clock=clock)
    sim = SimNode(bus, clock, SimSettings(museum="bonn", seed=3, visitors=visitors, start=list(start),
                                          **({"mix": mix} if mix else {})))
    plan = PlanNode(bus, clock, settings or PlanSettings())
    truth, follower = TruthPose(bus, clock), Follower(bus, clock)
    nodes = [sim, BaseNode(bus, clock, BaseSettings()), LaserNode(bus, clock, LaserSettings()), truth, plan, follower]
    if mapper:
        nodes.insert(4, MapNode(bus, clock, MapSettings()))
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


async def first_time(ls, pred, limit: float, step: float = 0.25) -> float:
    """Simulated seconds until pred() holds (checked every `step`), inf if not within `limit`."""
    t0 = ls.clock.now()
    while ls.clock.now() - t0 < limit + 1e-9:
        if pred():
            return ls.clock.now() - t0
        await ls.run_for(step)
    return math.inf


def through_passage(path: PlanPath | None) -> bool:
    """The path goes east through the east gallery's 1.6 m passage (not round the gallery's north end)."""
    return (path is not None and path.state == "ok" and len(path.points) > 1 and path.points[:, 1].max() < 12.5
            and path.points[:, 0].max() > 24.0)


async def test_a_stool_seen_in_the_gallery_passage_makes_the_robot_go_round_and_the_way_reopens():
    """Fig. 13 with the map's own evidence: the passage is open with nothing in it (the sonar's wide cones
    do not close it); a stool put into it on the robot's route closes it once it has stood there for the
    map's persistence, and the plan goes round by the gallery's north end within 10 s of the robot seeing
    it; taken away, the way reopens within 60 s and the robot drives through."""
    start, goal = (17.0, 11.0, 0.0), (26.5, 8.5, 0.0)
    ls, bus, clock, sim, plan, truth, follower = deployment(start, mapper=True)
    await ls.start()
    await bus.publish("plan.goal", PlanGoal(t=clock.now(), goals=[Pose(x=goal[0], y=goal[1], theta=0.0)],
                                            source="test"))
    await ls.run_for(2.0)
    assert through_passage(follower.path) and follower.path.map_source == "map"
    stool = (23.65, 11.0)
    sim.world.move_stool("s3", *stool)               # in sight: 5.6 m straight ahead along the passage's axis
    took = await first_time(ls, lambda: follower.path.state == "ok" and follower.path.points[:, 1].max() > 18.5,
                            10.0)
    assert took <= 10.0, f"no detour 10 s after the stool was put in sight: {follower.path.state}"
    g = plan.planner.grid
    xs, ys = g.cell_centers()
    footprint = np.hypot(xs - stool[0], ys - stool[1]) <= 0.2 + 0.5 * g.resolution
    assert plan.planner.costmap.occupied[footprint].any()          # in the planner's C-space: it closes the way
    p = truth.truth.pose
    assert math.hypot(p.x - stool[0], p.y - stool[1]) > 1.0 and truth.contacts == []
    sim.world.move_stool("s3", 21.5, 14.6)             # taken back to its place
    reopened = await first_time(ls, lambda: through_passage(follower.path), 60.0)
    assert reopened <= 60.0, "the way did not reopen within 60 s after the stool was taken away"
    took = await run_until_arrived(ls, follower, 60.0)
    assert took < 60.0
    p = truth.truth.pose
    assert math.hypot(p.x - goal[0], p.y - goal[1]) < 0.45 and truth.contacts == []


async def test_escorts_walking_with_the_robot_never_make_its_goal_unreachable():
    """Four visitors following the robot are seen by its sensors all the way; they are people (they move),
    so the map never lets them close the way or enclose the robot (§3.2, §5.3)."""
    start, goal = (12.0, 10.0, 0.0), MUSEUM.exhibit("8").approach
    ls, bus, clock, sim, plan, truth, follower = deployment(start, mapper=True, visitors=4, mix={"follow": 1.0})
    await ls.start()
    await bus.publish("plan.goal", PlanGoal(t=clock.now(), goals=[Pose(x=goal[0], y=goal[1], theta=0.0)],
                                            source="test"))
    took = await run_until_arrived(ls, follower, 90.0)
    assert took < 90.0, f"not arrived; last state {follower.path.state}"
    assert "unreachable" not in follower.states and "planning" not in follower.states[5:]
    p = truth.truth.pose
    near = [math.hypot(v[0] - p.x, v[1] - p.y) for v in truth.truth.visitors]
    assert min(near) < 2.5                                # they did escort it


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
