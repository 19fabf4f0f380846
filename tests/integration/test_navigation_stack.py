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

    @on("sim.truth")
    def on_truth(self, msg: Truth) -> None:
        self.truth = msg
        self.contacts += [c for c in msg.contacts if c.what in SOLIDS]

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
    r = next(s.radius for s in sim.museum.stools if s.id == "s2")
    took = await run_until_arrived(ls, obs, 150.0)
    assert took < 150.0, f"not arrived; last state {obs.path.state if obs.path else None}"
    round_it = [p for p in obs.paths[obs.paths.index(first):] if p.state == "ok" and len(p.points)
                and np.hypot(p.points[:, 0] - stool[0], p.points[:, 1] - stool[1]).min() > r + 0.3]
    assert round_it, "no later path kept clear of the stool"
    p = obs.truth.pose
    assert math.hypot(p.x - target[0], p.y - target[1]) < 0.5
    assert obs.contacts == []
    stools = dict(zip(sim.world.stool_ids, sim.world.truth()["stools"], strict=True))
    assert np.hypot(*(stools["s2"] - stool)) < 0.05     # it went round, it did not push it
