"""The whole deployment on two buses joined by the router (§2, DESIGN §5), in lockstep with every real
node: the robot guides towards an exhibit; a 30 s outage of the radio link makes on-board colli and
base stop it within their stale-data bound without touching anything, and it drives on by itself
when the link returns; a later 5 s outage at walking speed ends without a collision; a tour request
sent on board during the outage crosses exactly once afterwards and the real task control serves it
(its state, back on board through the router, says it is guiding tour 1 to its first exhibit)."""

from __future__ import annotations

import math

from compose.lockstep import Lockstep
from services.router.routes import load_routes
from shared.messages import PlanGoal, Pose, TasksState, TourRequest, Truth
from shared.museum import load_default_museum
from shared.node import Node, on

MUSEUM = load_default_museum()


class Truthful(Node):
    """The test's eyes on board: the simulator's truth (speed, contacts) — no robot module reads it."""

    name = "observer"

    def __init__(self, bus, clock) -> None:
        super().__init__(bus, clock)
        self.speeds: list[tuple[float, float]] = []
        self.contacts: list = []
        self.truth: Truth | None = None
        self.tasks: list[TasksState] = []

    @on("tasks.state")
    def on_tasks(self, msg: TasksState) -> None:
        self.tasks.append(msg)

    @on("sim.truth")
    def on_truth(self, msg: Truth) -> None:
        self.truth = msg
        self.speeds.append((msg.t, abs(msg.v)))
        self.contacts += list(msg.contacts)

    def max_speed(self, a: float, b: float) -> float:
        return max((v for t, v in self.speeds if a <= t <= b), default=0.0)

    def first_moving(self, after: float, v: float = 0.05) -> float:
        return next((t for t, s in self.speeds if t >= after and s > v), math.inf)


def routes_cover_what_each_side_reads(ls: Lockstep) -> None:
    """Every topic a node reads that only the other side produces is in compose/museum.toml [link]."""
    routes = load_routes()
    side_of = {id(b): s for s, b in ls.buses.items()}
    for d, (src, dst) in {"to_offboard": ("onboard", "offboard"), "to_onboard": ("offboard", "onboard")}.items():
        native = {t for t, s in ls.buses[src]._streams.items() if any(b"via" not in f for _, f in s)}
        read = {t for n in ls.nodes if n.name not in ("router", "observer") and side_of[id(n.bus)] == dst
                for t in n.topics}
        missing = (read & native) - set(routes.topics[d])
        assert not missing, f"{d}: read but not routed: {sorted(missing)}"


async def test_outages_stop_the_robot_safely_and_it_drives_on_by_itself():
    ls = Lockstep.from_deployment(overrides={"museum": "bonn", "seed": 0, "visitors": 0})
    on_bus, off_bus = ls.bus_for("onboard"), ls.bus_for("offboard")
    assert on_bus is not off_bus and ls.bus is on_bus
    eye = Truthful(on_bus, ls.clock)
    ls.nodes.append(eye)
    router, colli = ls.node("router"), ls.node("colli")
    await ls.start()
    await ls.run_for(2.0)
    target = MUSEUM.exhibit("6").approach
    await off_bus.publish("plan.goal", PlanGoal(t=ls.clock.now(), goals=[Pose(x=target[0], y=target[1], theta=0.0)],
                                                label="6", source="test"))
    await ls.settle()
    await ls.run_for(5.0)
    routes_cover_what_each_side_reads(ls)
    assert eye.max_speed(5.0, 7.0) > 0.5, "the robot should be driving before the outage"

    # 30 s outage while the robot drives
    t_out = ls.clock.now()
    router.start_outage(30.0)
    await on_bus.enqueue("tasks.request", TourRequest(t=t_out, kind="tour", request_id="during-outage",
                                                      tour="tour1", origin="onboard"))
    await ls.run_for(30.0)
    bound = colli.settings.belief_stale_s + 1.5          # stale pose, then braking from guide speed
    assert eye.max_speed(t_out + bound, t_out + 30.0) < 0.01, "the robot did not stop during the outage"
    assert await off_bus.length("tasks.request") == 0
    assert colli.stops, "colli says why it stopped"
    t_back = ls.clock.now()
    await ls.run_for(6.0)
    resumed = eye.first_moving(t_back)
    assert resumed - t_back < 3.0, f"the robot did not drive on within 3 s of the link's return ({resumed})"
    assert eye.max_speed(t_back + 3.0, t_back + 6.0) > 0.5
    requests = await off_bus.read({"tasks.request": "0-0"})
    assert [e.msg.request_id for e in requests] == ["during-outage"]
    # served after the outage by the real task control: tour 1 begins with exhibit 1 (on-board view of tasks.state)
    first = MUSEUM.tours["tour1"][0]
    serving = [m for m in eye.tasks if m.t >= t_back and m.current is not None and m.current.exhibit == first]
    assert serving and serving[0].mode in ("driving", "explaining")
    assert await off_bus.pending("tasks.request", "tasks") == 0

    # 5 s outage at walking speed
    assert eye.truth.v > 0.5
    t2 = ls.clock.now()
    router.start_outage(5.0)
    await ls.run_for(5.0)
    assert eye.max_speed(t2 + bound, t2 + 5.0) < 0.01
    await ls.run_for(4.0)
    assert eye.max_speed(t2 + 6.0, t2 + 9.0) > 0.3
    assert eye.contacts == [], f"contact: {eye.contacts[:3]}"
    assert await off_bus.length("tasks.request") == 1
    f = router.link_figures()
    # odometry waited newest-only; off board nothing produced beliefs without scans
    assert f["topics"]["to_offboard"]["odom"]["drops"]["superseded"] > 500
    assert router.rejected == {}
