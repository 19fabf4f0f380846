"""The colli node on an in-memory bus and a simulated clock, fed by an ideal robot (no simulator)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from compose.lockstep import Lockstep
from services.colli import core
from services.colli.node import ColliNode, ColliSettings, ModeError
from shared.bus import InMemoryBus
from shared.clock import SimClock
from shared.messages import (
    Belief,
    BoundaryUpdate,
    ColliState,
    LaserScan,
    Odometry,
    PlanPath,
    Pose,
    VelocityCommand,
)
from shared.node import Node, on, periodic
from shared.robot import DEFAULT_ROBOT

DV = DEFAULT_ROBOT.acc_trans * 0.25
LASER = DEFAULT_ROBOT.laser


class IdealRobot(Node):
    """Drives exactly as commanded (ramped at the torque limits), with a perfect belief; feeds colli."""

    name = "robot"

    def __init__(self, bus, clock, start=(2.0, 10.0, 0.0), goal=(8.0, 10.0)) -> None:
        super().__init__(bus, clock)
        self.pose = np.array(start, dtype=float)
        self.v = self.w = 0.0
        self.cmd = (0.0, 0.0)
        self.goal = goal
        self.ranges = np.full(LASER.n_beams, LASER.max_range, np.float32)
        self.send = {"laser": True, "belief": True, "plan": True, "odom": True}
        self.hypotheses: np.ndarray | None = None
        self.commands: list[VelocityCommand] = []
        self.states: list[ColliState] = []

    @on("base.cmd")
    def on_cmd(self, msg: VelocityCommand) -> None:
        self.cmd = (msg.v, msg.w)
        self.commands.append(msg)

    @on("colli.state")
    def on_state(self, msg: ColliState) -> None:
        self.states.append(msg)

    @periodic(0.05)
    async def drive(self) -> None:
        dt = 0.05
        self.v += min(max(self.cmd[0] - self.v, -DEFAULT_ROBOT.acc_trans * dt), DEFAULT_ROBOT.acc_trans * dt)
        self.w += min(max(self.cmd[1] - self.w, -DEFAULT_ROBOT.acc_rot * dt), DEFAULT_ROBOT.acc_rot * dt)
        x, y, th = self.pose
        self.pose = np.array([x + self.v * dt * math.cos(th), y + self.v * dt * math.sin(th), th + self.w * dt])
        if self.send["odom"]:
            await self.publish("odom", Odometry(t=self.clock.now(), x=self.pose[0], y=self.pose[1],
                                                theta=self.pose[2], v=self.v, w=self.w))

    def _pose(self) -> Pose:
        return Pose(x=float(self.pose[0]), y=float(self.pose[1]), theta=float(self.pose[2]))

    @periodic(0.125)
    async def sense(self) -> None:
        now = self.clock.now()
        if self.send["laser"]:
            await self.publish("laser.scan", LaserScan(t=now, ranges=self.ranges, angle_min=float(LASER.angles()[0]),
                                                       angle_increment=math.radians(1.0), range_min=0.05,
                                                       range_max=LASER.max_range, odom=self._pose()))
        if self.send["belief"]:
            h = self.hypotheses if self.hypotheses is not None else np.array([[*self.pose, 1.0]])
            await self.publish("localize.belief", Belief(t=now, pose=self._pose(), mean=self._pose(), cov=np.eye(3),
                                                         entropy=0.0, updated_cells=1, hypotheses=h))

    @periodic(0.5)
    async def plan(self) -> None:
        if self.send["plan"]:
            pts = np.linspace(self.pose[:2], self.goal, 30)
            await self.publish("plan.path", PlanPath(t=self.clock.now(), state="ok", points=pts,
                                                     goal=Pose(x=self.goal[0], y=self.goal[1], theta=0.0)))


async def run(robot_kw=None, colli_kw=None, seconds=3.0):
    clock = SimClock()
    bus = InMemoryBus(clock=clock)
    robot = IdealRobot(bus, clock, **(robot_kw or {}))
    colli = ColliNode(bus, clock, ColliSettings(map_resolution=0.1, **(colli_kw or {})))
    ls = Lockstep([robot, colli], bus, clock)
    await ls.start()
    await ls.run_for(seconds)
    return ls, robot, colli


async def test_drives_toward_the_target_with_every_command_in_the_window():
    ls, robot, colli = await run(seconds=4.0)
    assert len(robot.commands) >= 15 and len(robot.states) == len(robot.commands)
    for s in robot.states[1:]:
        lo, hi, wlo, whi = s.window
        assert lo - 1e-9 <= s.v <= hi + 1e-9 and wlo - 1e-9 <= s.w <= whi + 1e-9
    assert robot.pose[0] > 4.0 and abs(robot.pose[1] - 10.0) < 0.3
    assert max(c.v for c in robot.commands) == pytest.approx(0.8, abs=1e-6)    # the guide mode's limit
    assert robot.states[-1].reason == "" and robot.states[-1].score.shape == (13, 25)


async def test_stale_laser_stops_under_control_and_resumes():
    ls, robot, colli = await run(seconds=4.0)
    robot.send["laser"] = False
    await ls.run_for(2.0)
    stopping = [s for s in robot.states if s.reason.startswith("stale laser")]
    assert len(stopping) >= 5
    vs = [s.v for s in stopping]
    # decelerating at the torque limit, not a jump to zero
    assert vs[0] > 0.4 and all(a - b <= DV + 1e-6 for a, b in zip(vs, vs[1:], strict=False)) and vs[-1] == 0.0
    assert all(b <= a + 1e-9 for a, b in zip(vs, vs[1:], strict=False))
    assert colli.stops["stale laser"] >= 5
    robot.send["laser"] = True
    await ls.run_for(1.5)
    assert robot.states[-1].reason == "" and robot.states[-1].v > 0.3


@pytest.mark.parametrize("what,reason", [("belief", "stale pose"), ("plan", "stale plan"), ("odom", "stale odometry")])
async def test_stale_pose_plan_or_odometry_stop(what, reason):
    ls, robot, colli = await run(seconds=2.0)
    robot.send[what] = False
    await ls.run_for(4.0)
    assert robot.states[-1].reason.startswith(reason)
    assert robot.commands[-1].v == 0.0 and robot.v == pytest.approx(0.0, abs=1e-9)


async def test_without_a_plan_it_stands_still_and_keeps_publishing():
    clock = SimClock()
    bus = InMemoryBus(clock=clock)
    robot = IdealRobot(bus, clock)
    robot.send["plan"] = False
    ls = Lockstep([robot, ColliNode(bus, clock, ColliSettings(map_resolution=0.1))], bus, clock)
    await ls.start()
    await ls.run_for(3.0)
    assert len(robot.commands) >= 12 and all(c.v == 0.0 and c.w == 0.0 for c in robot.commands)
    assert robot.states[-1].reason == "no plan yet"


async def test_modes_manual_and_stop():
    ls, robot, colli = await run(seconds=2.0)
    colli.set_mode("stop")
    await ls.run_for(2.0)
    assert robot.states[-1].reason == "mode stop" and robot.commands[-1].v == 0.0
    n = len(robot.commands)
    colli.set_mode("manual")
    await ls.run_for(1.0)
    assert len(robot.commands) == n and robot.states[-1].mode == "manual"   # colli is silent, still evaluating
    colli.set_mode("web", v_max=0.35)
    await ls.run_for(4.0)
    assert max(c.v for c in robot.commands[n:]) == pytest.approx(0.35, abs=1e-6)
    with pytest.raises(ModeError):
        colli.set_mode("web", v_max=0.8)
    with pytest.raises(ModeError):
        colli.set_mode("stop", v_max=0.3)
    with pytest.raises(ModeError):
        colli.set_mode("fast")
    assert colli.mode_info()["mode"] == "web"


async def test_virtual_sensors_see_the_glass_case_and_the_baseline_does_not():
    # 1.5 m south of the glass case case-ct-images (14.3, 4.9), heading for a point beyond it
    kw = {"start": (14.3, 3.0, math.pi / 2), "goal": (14.3, 7.0)}
    _, robot, colli = await run(robot_kw=kw, seconds=0.5)
    s = robot.states[-1]
    assert (s.obstacle_kind == core.VIRTUAL).any() and s.virtual_sensors
    ahead = int(np.argmin(np.abs(s.virtual_angles)))
    assert 1.0 < s.virtual_ranges[ahead] < 1.5
    _, robot, colli = await run(robot_kw=kw, colli_kw={"virtual_sensors": False}, seconds=0.5)
    s = robot.states[-1]
    assert not (s.obstacle_kind == core.VIRTUAL).any() and s.virtual_ranges.size == 0
    # driven on with the laser alone, the ideal robot (which cannot collide) drives through the case
    _, robot, _ = await run(robot_kw=kw, colli_kw={"virtual_sensors": False}, seconds=6.0)
    assert robot.pose[1] > 4.9
    # with virtual sensors it stops short of the case, whose lowest corner lies at y = 4.47
    _, robot, _ = await run(robot_kw=kw, seconds=6.0)
    assert robot.pose[1] + DEFAULT_ROBOT.radius < 4.45 and robot.v == pytest.approx(0.0, abs=1e-6)


async def test_malformed_belief_is_rejected_and_the_node_keeps_running():
    ls, robot, colli = await run(seconds=1.0)
    robot.hypotheses = np.ones((3, 3))
    await ls.run_for(1.0)
    assert colli.rejected >= 5
    assert robot.states[-1].reason.startswith("stale pose") or len(robot.states) > 6
    robot.hypotheses = None
    await ls.run_for(1.0)
    assert robot.states[-1].reason == ""


async def test_uncertain_belief_keeps_the_robot_farther_from_unseen_glass_fig19():
    """Fig. 19 in the loop: with half the belief's mass spread over +-0.5 m, the virtual readings shrink
    and the robot stops farther short of the glass case than when it is certain where it is."""
    kw = {"start": (14.3, 3.0, math.pi / 2), "goal": (14.3, 7.0)}
    _, certain, _ = await run(robot_kw=kw, seconds=6.0)
    clock = SimClock()
    bus = InMemoryBus(clock=clock)
    robot = IdealRobot(bus, clock, **kw)
    colli = ColliNode(bus, clock, ColliSettings(map_resolution=0.1))

    class Spread(Node):
        name = "spread"

        @periodic(0.125)
        def spread(self) -> None:
            rng = np.random.default_rng(int(clock.now() * 8))
            pts = robot.pose[None, :2] + rng.uniform(-0.5, 0.5, (40, 2))
            robot.hypotheses = np.vstack([[*robot.pose, 0.5],
                                          np.column_stack([pts, np.full(40, robot.pose[2]), np.full(40, 0.5 / 40)])])

    ls = Lockstep([Spread(bus, clock), robot, colli], bus, clock)
    await ls.start()
    await ls.run_for(6.0)
    ahead = [int(np.argmin(np.abs(s.virtual_angles))) for s in (certain.states[-1], robot.states[-1])]
    assert robot.states[-1].virtual_ranges[ahead[1]] < certain.states[-1].virtual_ranges[ahead[0]]
    assert robot.pose[1] < certain.pose[1] - 0.2 and robot.v == pytest.approx(0.0, abs=1e-6)


class BoundaryDrawer(Node):
    """Publishes one map.boundary at t = 0.2 s, as the map service does when the operator draws one."""

    name = "drawer"

    def __init__(self, bus, clock, polygon) -> None:
        super().__init__(bus, clock)
        self.polygon, self.sent = polygon, False

    @periodic(0.2)
    async def draw(self) -> None:
        if not self.sent and self.clock.now() >= 0.2:
            self.sent = True
            await self.publish("map.boundary", BoundaryUpdate(t=self.clock.now(), polygon=self.polygon))


async def test_a_drawn_boundary_is_followed_and_a_malformed_one_refused():
    clock = SimClock()
    bus = InMemoryBus(clock=clock)
    robot = IdealRobot(bus, clock)                  # from (2, 10) east toward (8, 10): open floor
    fence = np.array([[0.5, 8.0], [4.0, 8.0], [4.0, 12.0], [0.5, 12.0]])
    colli = ColliNode(bus, clock, ColliSettings(map_resolution=0.1))
    ls = Lockstep([robot, colli, BoundaryDrawer(bus, clock, fence)], bus, clock)
    await ls.start()
    await ls.run_for(0.5)
    assert colli.figures()["boundary"] == "drawn"
    s = robot.states[-1]
    ahead = int(np.argmin(np.abs(s.virtual_angles)))
    assert 1.3 < s.virtual_boundary[ahead] < 2.1           # the fence 2 m ahead, seen from the rim on
    await ls.run_for(6.0)
    assert robot.pose[0] < 4.0 - 0.2 + 1e-6                # the centre keeps boundary_clearance from it
    assert robot.v == pytest.approx(0.0, abs=1e-6)
    before = colli.rejected
    colli.on_boundary(BoundaryUpdate(t=clock.now(), polygon=np.array([[0.0, 0.0], [1.0, np.nan], [2.0, 0.0]])))
    colli.on_boundary(BoundaryUpdate(t=clock.now(), polygon=np.zeros((2, 2))))
    assert colli.rejected == before + 2 and colli.figures()["boundary"] == "drawn"
