"""The whole navigation stack in the simulator (lockstep, simulated time), every node the real one:
sim → base/laser → localize → map → plan → colli → base. The robot guides from home to an exhibit, and a
stool put on its way is seen, mapped and driven round (§3.2, §4.2), all without contact."""

from __future__ import annotations

import math

import numpy as np

from compose.lockstep import Lockstep
from services.base.node import BaseNode, BaseSettings
from services.colli.node import ColliNode, ColliSettings
from services.laser.node import LaserNode, LaserSettings
from services.localize.node import LocalizeNode, LocalizeSettings
from services.map.node import MapNode, MapSettings
from services.plan.node import PlanNode, PlanSettings
from shared.bus import InMemoryBus
from shared.clock import SimClock
from shared.messages import Belief, PlanGoal, PlanPath, Pose, Truth
from shared.museum import load_default_museum
from shared.node import Node, on
from shared.robot import DEFAULT_ROBOT
from sim.node import SimNode, SimSettings

MUSEUM = load_default_museum()
SOLIDS = {"wall", "exhibit", "glass", "plate", "stool"}


class Observer(Node):
    """Records what the test asserts on: the truth, contacts with anything solid, beliefs and paths."""

    name = "observer"

    def __init__(self, bus, clock) -> None:
        super().__init__(bus, clock)
        self.truth: Truth | None = None
        self.contacts: list = []
        self.pos_err: list[float] = []
        self.path: PlanPath | None = None
        self.paths: list[PlanPath] = []
        self.track: list[tuple[float, float, float]] = []      # (t, x, y) of the true pose

    @on("sim.truth")
    def on_truth(self, msg: Truth) -> None:
        self.truth = msg
        self.contacts += [c for c in msg.contacts if c.what in SOLIDS]
        self.track.append((msg.t, msg.pose.x, msg.pose.y))

    @on("localize.belief")
    def on_belief(self, msg: Belief) -> None:
        if self.truth is not None and msg.scan_seq >= 0:
            self.pos_err.append(math.hypot(msg.pose.x - self.truth.pose.x, msg.pose.y - self.truth.pose.y))

    @on("plan.path")
    def on_path(self, msg: PlanPath) -> None:
        self.path = msg
        self.paths.append(msg)


def stack(start, seed: int = 3):
    clock = SimClock()
    bus = InMemoryBus(clock=clock)
    sim = SimNode(bus, clock, SimSettings(museum="bonn", seed=seed, visitors=0, start=list(start)))
    obs = Observer(bus, clock)
    nodes = [sim, BaseNode(bus, clock, BaseSettings()), LaserNode(bus, clock, LaserSettings()),
             LocalizeNode(bus, clock, LocalizeSettings(initial_pose=list(start))), MapNode(bus, clock, MapSettings()),
             PlanNode(bus, clock, PlanSettings()), ColliNode(bus, clock, ColliSettings()), obs]
    return Lockstep(nodes, bus, clock), bus, clock, sim, obs


async def run_until_arrived(ls: Lockstep, obs: Observer, limit_s: float) -> float:
    t0 = ls.clock.now()
    while ls.clock.now() - t0 < limit_s:
        await ls.run_for(1.0)
        if obs.path is not None and obs.path.state == "arrived":
            return ls.clock.now() - t0
    return math.inf


async def goal(bus, clock, x: float, y: float, label: str = "") -> None:
    await bus.publish("plan.goal", PlanGoal(t=clock.now(), goals=[Pose(x=x, y=y, theta=0.0)], label=label,
                                            source="test"))


async def test_guides_from_home_to_exhibit_6_with_every_real_module():
    target = MUSEUM.exhibit("6").approach
    ls, bus, clock, sim, obs = stack(MUSEUM.home)
    await ls.start()
    await ls.run_for(2.0)
    await goal(bus, clock, target[0], target[1], "6")
    took = await run_until_arrived(ls, obs, 150.0)
    assert took < 150.0, f"not arrived; last state {obs.path.state if obs.path else None}"
    p = obs.truth.pose
    assert math.hypot(p.x - target[0], p.y - target[1]) < 0.5
    assert obs.contacts == []
    assert max(obs.pos_err) < 0.3 and float(np.median(obs.pos_err)) < 0.08     # localization held throughout
    assert obs.path.label == "6"


async def test_a_stool_put_on_the_planned_path_is_seen_mapped_and_driven_round():
    """A stool put on the path ahead is seen by the laser, enters the integrated map, and the planner's new
    path keeps clear of it; the robot arrives without touching it or anything else."""
    target = MUSEUM.exhibit("6").approach
    ls, bus, clock, sim, obs = stack(MUSEUM.home)
    await ls.start()
    await ls.run_for(2.0)
    await goal(bus, clock, target[0], target[1], "6")
    await ls.run_for(0.5)
    first = obs.path
    assert first.state == "ok"
    pts = first.points
    along = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
    stool = pts[int(np.searchsorted(along, 0.5 * along[-1]))]
    assert np.hypot(*(stool - MUSEUM.home[:2])) > 3.0
    sim.world.move_stool("s2", float(stool[0]), float(stool[1]))
    t_put = clock.now()
    r = next(s.radius for s in sim.museum.stools if s.id == "s2")
    took = await run_until_arrived(ls, obs, 150.0)
    assert took < 150.0, f"not arrived; last state {obs.path.state if obs.path else None}"

    def clear(p: PlanPath) -> float:
        return float(np.hypot(p.points[:, 0] - stool[0], p.points[:, 1] - stool[1]).min()) - r

    track = np.array(obs.track)
    gap = np.hypot(track[:, 1] - stool[0], track[:, 2] - stool[1]) - r - DEFAULT_ROBOT.radius
    t_pass = float(track[np.argmin(gap), 0])          # the robot's closest approach: the stool is behind after it
    ahead = [p for p in obs.paths if t_put < p.t < t_pass and p.state == "ok" and len(p.points) > 1]
    detour = next((p for p in ahead if clear(p) > 0.3), None)
    assert detour is not None, "no path round the stool while it was ahead"
    later = [p for p in ahead if p.t >= detour.t]
    assert all(clear(p) > DEFAULT_ROBOT.radius for p in later), \
        f"a path planned while the stool was ahead passes {min(clear(p) for p in later):.2f} m from it"
    assert gap.min() > 0.1, f"the robot came within {gap.min():.2f} m of the stool"     # simulator truth
    p = obs.truth.pose
    assert math.hypot(p.x - target[0], p.y - target[1]) < 0.5
    assert obs.contacts == []
    stools = dict(zip(sim.world.stool_ids, sim.world.truth()["stools"], strict=True))
    assert np.hypot(*(stools["s2"] - stool)) < 0.05     # it went round, it did not push it
