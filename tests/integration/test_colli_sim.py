"""µDWA in the simulated Bonn museum with the real localize and plan modules (paper §4.1, §5.3).

Each scenario runs the on-board and off-board nodes in lockstep (simulated time): the simulator, base,
laser, localize (started at the true pose), plan (goals over plan.goal) and colli. The simulator's
truth is read only here, to judge what happened.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from compose.lockstep import Lockstep
from services.base.node import BaseNode, BaseSettings
from services.colli.node import ColliNode, ColliSettings
from services.laser.node import LaserNode, LaserSettings
from services.localize.node import LocalizeNode, LocalizeSettings
from services.map.node import MapNode, MapSettings
from services.plan.node import PlanNode, PlanSettings
from shared.bus import InMemoryBus
from shared.clock import SimClock
from shared.messages import ColliState, PlanGoal, Pose, Truth
from shared.museum import load_default_museum, load_museum, museum_path, points_in_polygon
from shared.node import Node, on, periodic
from shared.robot import DEFAULT_ROBOT
from sim.node import SimNode, SimSettings

BONN = load_default_museum()


class Observer(Node):
    """Sends the goal once and records truth and colli's decisions (tests only)."""

    name = "observer"

    def __init__(self, bus, clock, goal: tuple[float, float, float] | None) -> None:
        super().__init__(bus, clock)
        self.goal = goal
        self.sent = False
        self.truths: list[Truth] = []
        self.states: list[ColliState] = []

    @on("sim.truth")
    def on_truth(self, msg: Truth) -> None:
        self.truths.append(msg)

    @on("colli.state")
    def on_state(self, msg: ColliState) -> None:
        self.states.append(msg)

    @periodic(0.5)
    async def send_goal(self) -> None:
        if self.goal is not None and not self.sent:
            self.sent = True
            g = Pose(x=self.goal[0], y=self.goal[1], theta=self.goal[2])
            await self.publish("plan.goal", PlanGoal(t=self.clock.now(), goals=[g], tolerance=0.3, label="test"))


class Scenario:
    def __init__(self, start, goal, visitors=0, mix=None, seed=1, colli=None, plan=None, museum="bonn",
                 mapping=False) -> None:
        self.clock = SimClock()
        self.bus = InMemoryBus(clock=self.clock)
        c, b = self.clock, self.bus
        m = {"museum": museum}
        self.sim = SimNode(b, c, SimSettings(seed=seed, visitors=visitors, start=list(start),
                                             **({"mix": mix} if mix else {}), **m))
        self.localize = LocalizeNode(b, c, LocalizeSettings(initial_pose=list(start), **m))
        self.colli = ColliNode(b, c, ColliSettings(**(colli or {}), **m))
        self.observer = Observer(b, c, goal)
        self.nodes = [self.sim, BaseNode(b, c, BaseSettings(**m)), LaserNode(b, c, LaserSettings(**m)),
                      self.localize, PlanNode(b, c, PlanSettings(**(plan or {}), **m)), self.colli, self.observer]
        if mapping:       # the sensors' map: what they see enters the planner's map (§3.2)
            self.nodes.insert(4, MapNode(b, c, MapSettings(**m)))
        self.ls = Lockstep(self.nodes, b, c)
        self.started = False

    async def run(self, seconds: float) -> Scenario:
        if not self.started:
            self.started = True
            await self.ls.start()
        await self.ls.run_for(seconds)
        return self

    @property
    def contacts(self) -> list[dict]:
        return self.sim.world.all_contacts

    def xy(self) -> np.ndarray:
        return np.array([[m.pose.x, m.pose.y] for m in self.observer.truths])

    def assert_commands_in_window(self) -> None:
        """Every chosen velocity lies inside its dynamic window (the torque constraint, §4.1.1); braking with
        nothing admissible commands v = 0 (the drive brakes toward it at its torque limit: the window's lowest
        speed would carry a pushed robot on with the push)."""
        assert len(self.observer.states) > 10
        for s in self.observer.states:
            lo, hi, wlo, whi = s.window
            braking = s.reason.startswith("no admissible") and s.v == 0.0
            assert (lo - 1e-9 <= s.v <= hi + 1e-9 or braking) and wlo - 1e-9 <= s.w <= whi + 1e-9, s.reason


# The Ziegler catalysts' glass case: the robot 1.8 m west-north-west of it, facing it, its goal as far beyond.
# The planner may lead as close past the case as the robot's radius (no margin: the tightest path, as in a
# crowded hall); the sensor-only DWA then cuts the corner into the glass, which neither laser nor infrared
# sees and sonar only head-on (Figs. 14-16), and stays stuck at it.
_CASE = next(g for g in BONN.glass_cases if g.id == "case-ziegler")
_C, _A = np.asarray(_CASE.polygon).mean(axis=0), -math.pi / 6
_U = np.array([math.cos(_A), math.sin(_A)])
GLASS_START, GLASS_GOAL = (*(_C - 1.8 * _U), _A), (*(_C + 1.8 * _U), _A)


@pytest.mark.parametrize("virtual", [True, False], ids=["mudwa", "sensor-only"])
async def test_glass_case_straight_ahead(virtual):
    sc = await Scenario(GLASS_START, GLASS_GOAL, colli={"virtual_sensors": virtual},
                        plan={"clearance": DEFAULT_ROBOT.radius, "margin": 0.0}).run(25.0)
    glass = [c for c in sc.contacts if c["what"] == "glass"]
    sc.assert_commands_in_window()
    end = sc.xy()[-1]
    to_goal = math.hypot(end[0] - GLASS_GOAL[0], end[1] - GLASS_GOAL[1])
    if virtual:
        assert not glass, glass
        assert any((s.obstacle_kind == 4).any() for s in sc.observer.states)   # it saw the case via the map
        assert to_goal < 0.5
    else:
        assert glass and glass[0]["id"] == _CASE.id and glass[0]["speed"] > 0.1   # driven into, not brushed
        assert to_goal > 1.0                                                     # and held up at it


async def test_herders_cannot_push_it_out_of_the_boundary():
    """Three visitors press the robot toward the staircase from 1.2 m inside the boundary (§5.3)."""
    sc = await Scenario((5.0, 20.6, 0.0), (13.82, 15.6, 1.94), visitors=3, mix={"herd": 1.0}).run(60.0)
    assert sum(c["what"] == "person" for c in sc.contacts) >= 3        # they did press on it
    inside = points_in_polygon(sc.xy(), BONN.boundary)
    assert inside.all(), sc.xy()[~inside][:3]
    assert not sc.sim.world.all_hazards
    assert sc.colli.people.braces >= 1
    sc.assert_commands_in_window()


async def test_visitor_stepping_in_front_at_walking_speed():
    """At 0.8 m/s a visitor hurries in front of the robot; it slows and no one is touched."""
    sc = Scenario((9.5, 8.5, 0.0), (17.5, 12.15, 0.24), seed=1)
    await sc.run(0.5)
    while sc.sim.world.truth()["v"] < 0.78:
        await sc.run(0.1)
        assert sc.clock.now() < 15.0
    t_in = sc.clock.now()
    sc.sim.world.set_visitors(1, {"block": 1.0})
    await sc.run(10.0)
    ahead = []
    for m in sc.observer.truths:
        if m.t < t_in:
            continue
        c, s = math.cos(m.pose.theta), math.sin(m.pose.theta)
        for vx, vy in m.visitors:
            x, y = (vx - m.pose.x) * c + (vy - m.pose.y) * s, -(vx - m.pose.x) * s + (vy - m.pose.y) * c
            if 0.0 < x < 2.0 and abs(y) < 0.6:
                ahead.append((m.t, m.v))
    assert ahead, "the visitor never got in front"
    assert not [c for c in sc.contacts if c["what"] == "person"]
    slow = [s for s in sc.observer.states if s.t > t_in and s.people_dist is not None]
    assert slow and min(s.v_limit for s in slow) < 0.5                  # it slowed for the person
    sc.assert_commands_in_window()


async def test_stale_pose_stops_under_control_and_resumes():
    """The off-board localizer falls silent (the radio link is down): a controlled stop, then on again."""
    sc = await Scenario((9.5, 8.5, 0.0), (17.5, 12.15, 0.24)).run(5.0)
    assert sc.sim.world.truth()["v"] > 0.6
    sc.ls.nodes.remove(sc.localize)
    t_cut = sc.clock.now()
    await sc.run(4.0)
    stopping = [s for s in sc.observer.states if s.t > t_cut and s.reason.startswith("stale pose")]
    assert len(stopping) >= 8
    vs = [s.v for s in stopping]
    dv = DEFAULT_ROBOT.acc_trans * 0.25
    assert vs[0] > 0.3 and vs[-1] == 0.0                              # not an instant jump to zero ...
    assert all(0.0 <= a - b <= dv + 1e-6 for a, b in zip(vs, vs[1:], strict=False))   # ... the torque limit
    assert sc.sim.world.truth()["v"] == pytest.approx(0.0, abs=0.02)
    sc.ls.nodes.insert(3, sc.localize)
    t_back = sc.clock.now()
    await sc.run(3.0)
    # on again by itself: colli drives freely and the robot really moves within 3 s of the link's return
    after = [s for s in sc.observer.states if s.t > t_back]
    assert any(s.reason == "" and s.v > 0.3 for s in after)
    # ... and on open floor it does not brake again (the path keeps its clearance, the belief is no obstacle)
    assert not [s.reason for s in after if s.reason.startswith("no admissible")]
    assert max(m.v for m in sc.observer.truths if m.t > t_back) > 0.3
    assert not sc.contacts
    sc.assert_commands_in_window()


class ScriptedWalker:
    """Visitor i of the simulated crowd walks a straight line at a set velocity (world frame): the scene's
    script, not anything the robot's modules see other than through their sensors."""

    def __init__(self, world, i: int, velocity) -> None:
        crowd, steer = world.crowd, world.crowd.steer
        self.velocity = np.asarray(velocity, dtype=np.float64)

        def scripted(*args, **kw):
            actions = steer(*args, **kw)
            crowd.v_des[i] = self.velocity
            return actions

        crowd.steer = scripted


async def _crossing(colli: dict | None) -> tuple[Scenario, float]:
    """At 0.8 m/s on open floor a visitor walks across the robot's way at 1.2 m/s from 3.6 m to its left,
    timed to meet it 3 m ahead (it gets there in 3 s, the robot at full speed in 3.75 s)."""
    sc = Scenario((9.5, 8.5, 0.0), (17.5, 12.15, 0.24), seed=1, colli=colli)
    await sc.run(0.5)
    while sc.sim.world.truth()["v"] < 0.78:
        await sc.run(0.1)
        assert sc.clock.now() < 15.0
    x, y, th = sc.sim.world.truth()["pose"]
    ahead, left = np.array([math.cos(th), math.sin(th)]), np.array([-math.sin(th), math.cos(th)])
    sc.sim.world.set_visitors(1, {"wander": 1.0})
    start = np.array([x, y]) + 3.0 * ahead + 3.6 * left
    sc.sim.world.move_visitor(0, float(start[0]), float(start[1]))
    ScriptedWalker(sc.sim.world, 0, -1.2 * left)
    t_in = sc.clock.now()
    await sc.run(6.0)
    return sc, t_in


async def test_a_walker_crossing_its_way_is_predicted_and_not_touched():
    """§5.3: people are slowed for and not touched. Swept over its stopping time the walker's way is an
    obstacle (predicted points in colli.state), so the robot slows before it reaches it and lets it pass."""
    sc, t_in = await _crossing(None)
    people = [c for c in sc.contacts if c["what"] == "person"]
    assert not people, people
    slow = min(m.v for m in sc.observer.truths if m.t > t_in)
    assert slow < 0.5                                                    # it slowed for the walker
    assert any((s.obstacle_kind == 6).any() for s in sc.observer.states if s.t > t_in)   # predicted points
    sc.assert_commands_in_window()


CORRIDOR = load_museum(museum_path("corridor"))


async def test_a_blocked_corridor_is_waited_for_and_driven_through_once_open():
    """The back room's only way is the 2 m corridor; two stools side by side close it (the map closes it
    and the planner finds no way). The robot stops about a metre before them and stands still, saying why
    in operator words; when the stools are taken away it goes on and arrives, touching nothing."""
    goal = CORRIDOR.exhibit("4").approach
    sc = Scenario((10.0, 5.0, 0.0), goal, museum="corridor", mapping=True)
    homes = {}
    for sid, y in (("s1", 4.5), ("s2", 5.5)):
        homes[sid] = tuple(sc.sim.world.truth()["stools"][sc.sim.world.stool_ids.index(sid)])
        sc.sim.world.move_stool(sid, 17.0, y)
    await sc.run(22.0)
    waiting = [s for s in sc.observer.states if s.reason.startswith("passage blocked by an obstacle at (")]
    assert waiting, sorted({s.reason for s in sc.observer.states})
    t_wait = waiting[0].t
    x, y = (float(v) for v in waiting[-1].reason.split("(")[1].split(")")[0].split(","))
    assert abs(x - 17.0) < 0.4 and abs(y - 5.0) < 0.6                   # where the stools are
    still = [m for m in sc.observer.truths if m.t > t_wait + 6.0]
    assert len(still) > 30 and max(abs(m.v) for m in still) < 0.02     # standing, not nosing about
    assert max(abs(m.w) for m in still) < 0.05
    assert all(m.pose.x < 16.3 for m in still)                         # short of the stools (at 16.8)
    assert sc.observer.states[-1].reason.endswith("waiting for it to clear")
    for sid, (hx, hy) in homes.items():
        sc.sim.world.move_stool(sid, hx, hy)
    t_open = sc.clock.now()
    while sc.clock.now() - t_open < 30.0:
        await sc.run(1.0)
        p = sc.observer.truths[-1].pose
        if math.hypot(p.x - goal[0], p.y - goal[1]) < 0.4:
            break
    p = sc.observer.truths[-1].pose
    assert math.hypot(p.x - goal[0], p.y - goal[1]) < 0.4, (p, sc.observer.states[-1].reason)
    assert not sc.contacts
