"""Task control with the whole navigation stack in the simulator (lockstep, simulated time), every node the
real one: sim → base/laser → localize → map → plan → colli, and tasks on top (§4.3, §5.1). The robot
physically arrives at each approach pose (checked against sim truth) and faces the exhibit before it
explains. Fig. 21/22: requests {1, 12} planned 1 then 12; 5 asked for while explaining 1 → 5 before 12.
A passage blocked by stools: the exhibit behind it is skipped with its reason and the tour goes on.
(The §5.1 button tour, with somebody standing on an approach pose, is test_onboard_tour.py's.)"""

from __future__ import annotations

import math

from compose.lockstep import Lockstep
from services.base.node import BaseNode, BaseSettings
from services.colli.node import ColliNode, ColliSettings
from services.laser.node import LaserNode, LaserSettings
from services.localize.node import LocalizeNode, LocalizeSettings
from services.map.node import MapNode, MapSettings
from services.plan.node import PlanNode, PlanSettings
from services.tasks.node import TasksNode, TasksSettings
from shared.bus import InMemoryBus
from shared.clock import SimClock
from shared.geometry import angle_diff
from shared.messages import TasksState, TourRequest, Truth
from shared.museum import load_default_museum
from shared.node import Node, on
from sim.node import SimNode, SimSettings

MUSEUM = load_default_museum()
SOLIDS = {"wall", "exhibit", "glass", "plate", "stool"}


class Observer(Node):
    """Records the truth, contacts, and where the robot truly was when tasks said arrived / began explaining."""

    name = "observer"

    def __init__(self, bus, clock) -> None:
        super().__init__(bus, clock)
        self.truth: Truth | None = None
        self.contacts: list = []
        self.state: TasksState | None = None
        self.states: list[TasksState] = []
        self.arrivals: list[tuple[str, float, float]] = []      # item, distance to its pose, heading error
        self.explained: list[str] = []
        self.poses: dict = {}        # the poses tasks drives to (the museum file's, or a free one near it)

    @on("sim.truth")
    def on_truth(self, msg: Truth) -> None:
        self.truth = msg
        self.contacts += [c for c in msg.contacts if c.what in SOLIDS]

    @on("tasks.state")
    def on_state(self, msg: TasksState) -> None:
        prev = self.state
        self.state = msg
        self.states.append(msg)
        if msg.mode == "explaining" and (prev is None or prev.mode != "explaining") and msg.current is not None:
            key = msg.current.exhibit + (f"@{msg.current.viewpoint}" if msg.current.viewpoint is not None else "")
            ex = MUSEUM.exhibit(msg.current.exhibit)
            pose = self.poses.get(key) or (ex.approach if msg.current.viewpoint is None
                                           else ex.viewpoints[msg.current.viewpoint])
            p = self.truth.pose
            self.arrivals.append((key, math.hypot(p.x - pose[0], p.y - pose[1]),
                                  abs(float(angle_diff(p.theta, pose[2])))))
            self.explained.append(key)


def stack(tasks: TasksSettings | None = None, seed: int = 5, visitors: int = 0):
    clock = SimClock()
    bus = InMemoryBus(clock=clock)
    start = list(MUSEUM.home)
    sim = SimNode(bus, clock, SimSettings(museum="bonn", seed=seed, visitors=visitors, mix={"wander": 1.0},
                                          start=start))
    obs = Observer(bus, clock)
    ts = tasks or TasksSettings(camera_stop_s=1.0, web_v_max=0.5)
    tasks_node = TasksNode(bus, clock, ts)
    obs.poses = tasks_node.control.poses
    nodes = [sim, BaseNode(bus, clock, BaseSettings()), LaserNode(bus, clock, LaserSettings()),
             LocalizeNode(bus, clock, LocalizeSettings(initial_pose=start)), MapNode(bus, clock, MapSettings()),
             PlanNode(bus, clock, PlanSettings()), ColliNode(bus, clock, ColliSettings()), tasks_node, obs]
    return Lockstep(nodes, bus, clock), bus, clock, sim, obs


async def request(bus, clock, rid: str, user: str, *exhibits: str) -> None:
    await bus.enqueue("tasks.request", TourRequest(t=clock.now(), request_id=rid, user=user,
                                                   items=[{"exhibit": e} for e in exhibits], source="test"))


async def run_until(ls: Lockstep, cond, limit_s: float, step: float = 0.5) -> bool:
    t0 = ls.clock.now()
    while ls.clock.now() - t0 < limit_s:
        await ls.run_for(step)
        if cond():
            return True
    return False


def assert_arrived_and_faced(obs: Observer) -> None:
    for key, dist, heading in obs.arrivals:
        assert dist < 0.45, f"explained {key} {dist:.2f} m from its pose"
        assert heading < math.radians(15), f"explained {key} facing {math.degrees(heading):.0f} deg off"


async def test_fig_21_then_a_request_for_5_while_explaining_1_is_served_before_12():
    ls, bus, clock, sim, obs = stack()
    await ls.start()
    await ls.run_for(1.0)
    await request(bus, clock, "r1", "ada", "1", "12")
    assert await run_until(ls, lambda: obs.state is not None and obs.state.mode == "driving", 10)
    # Fig. 21: drive(1), explain(1), drive(12), explain(12), drive(home)
    assert obs.state.current.exhibit == "1" and [s.exhibit for s in obs.state.schedule] == ["12"]
    assert await run_until(ls, lambda: obs.explained == ["1"], 60)
    await request(bus, clock, "r2", "bob", "5")          # while it explains exhibit 1 (Fig. 22)
    assert await run_until(ls, lambda: obs.explained[-1:] == ["5"], 60)
    assert obs.explained == ["1", "5"] and [s.exhibit for s in obs.state.schedule] == ["12"]
    assert_arrived_and_faced(obs)
    assert obs.contacts == []
    tasks = ls.node("tasks")
    assert tasks.control.queue.get("r1").items == {"1": "explained", "12": "scheduled"}
    assert tasks.control.todo[:2] == [("drive", "12"), ("explain", "12")]


async def test_an_exhibit_behind_a_blocked_passage_is_skipped_and_the_tour_goes_on():
    ls, bus, clock, sim, obs = stack(TasksSettings(camera_stop_s=1.0, web_v_max=0.5, unreachable_s=8.0,
                                                  defer_s=10.0, retry_s=3.0))
    await ls.start()
    # Three stools across the lobby's way into the hall: nothing beyond it can be reached from home.
    for sid, x in (("s1", 7.35), ("s2", 7.8), ("s3", 8.25)):
        sim.world.move_stool(sid, x, 7.0)
    await ls.run_for(4.0)                                  # seen by the laser, in the map
    await request(bus, clock, "r1", "ada", "5", "1")
    tasks = ls.node("tasks")
    assert await run_until(ls, lambda: tasks.control.queue.get("r1") is not None and all(
        s in ("explained", "skipped") for s in tasks.control.queue.get("r1").items.values()), 120)
    rec = tasks.control.queue.get("r1")
    assert rec.items == {"5": "skipped", "1": "explained"} and rec.reasons["5"]
    assert obs.explained == ["1"]
    assert_arrived_and_faced(obs)
    assert obs.contacts == []
