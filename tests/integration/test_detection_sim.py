"""People detection, the horn and the camera head in the simulator (lockstep, simulated time), every node
the real one: sim → base/laser → localize → map → plan → colli → base, with detection and interaction.
The simulator's truth is the reference (§3.1.7, §5.1, §5.3)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from compose.lockstep import Lockstep
from services.base.node import BaseNode, BaseSettings
from services.colli.node import ColliNode, ColliSettings
from services.detection.node import DetectionNode, DetectionSettings
from services.interaction.node import InteractionNode, InteractionSettings
from services.laser.node import LaserNode, LaserSettings
from services.localize.node import LocalizeNode, LocalizeSettings
from services.map.node import MapNode, MapSettings
from services.plan.node import PlanNode, PlanSettings
from shared.bus import InMemoryBus
from shared.clock import SimClock
from shared.geometry import angle_diff, travel_direction
from shared.messages import DetectedPeople, PanTiltRequest, PlanGoal, PlanPath, Pose, SoundRequest, Truth
from shared.museum import load_default_museum, solid_clearance
from shared.node import Node, on
from sim.node import SimNode, SimSettings
from sim.staging import stand_visitor

MUSEUM = load_default_museum()
PARKED = [(28.0, 20.0), (28.5, 20.6)]          # out of everyone's way, in the east gallery


class Observer(Node):
    """Pairs every detection.people with the truth of that instant; records horns, paths and the head."""

    name = "observer"

    def __init__(self, bus, clock, sim: SimNode) -> None:
        super().__init__(bus, clock)
        self.sim = sim
        self.truth: Truth | None = None
        self.scans: list[tuple[DetectedPeople, dict]] = []
        self.horns: list[tuple[float, str]] = []
        self.path: PlanPath | None = None
        self.head: list[tuple[float, float, float, float, float]] = []   # t, x, y, theta (truth), head pan

    @on("sim.truth")
    def on_truth(self, msg: Truth) -> None:
        self.truth = msg
        h = self.sim.hmi.head
        self.head.append((msg.t, msg.pose.x, msg.pose.y, msg.pose.theta, h.pan))

    @on("detection.people")
    def on_people(self, msg: DetectedPeople) -> None:
        self.scans.append((msg, self.sim.world.truth()))

    @on("interaction.sound")
    def on_sound(self, msg: SoundRequest) -> None:
        if msg.name == "horn":
            self.horns.append((self.clock.now(), msg.id))

    @on("plan.path")
    def on_path(self, msg: PlanPath) -> None:
        self.path = msg


async def stack(start, horn_interval_s: float = 15.0, seed: int = 3):
    clock = SimClock()
    bus = InMemoryBus(clock=clock)
    sim = SimNode(bus, clock, SimSettings(museum="bonn", seed=seed, visitors=2, mix={"wander": 1.0},
                                          start=list(start)))
    obs = Observer(bus, clock, sim)
    nodes = [sim, BaseNode(bus, clock, BaseSettings()), LaserNode(bus, clock, LaserSettings()),
             LocalizeNode(bus, clock, LocalizeSettings(initial_pose=list(start))), MapNode(bus, clock, MapSettings()),
             PlanNode(bus, clock, PlanSettings()), ColliNode(bus, clock, ColliSettings()),
             InteractionNode(bus, clock, InteractionSettings()),
             DetectionNode(bus, clock, DetectionSettings(horn_interval_s=horn_interval_s)), obs]
    ls = Lockstep(nodes, bus, clock)
    await ls.start()
    for i, (x, y) in enumerate(PARKED):
        stand_visitor(sim.world, i, x, y)
    await ls.run_for(1.0)
    return ls, bus, clock, sim, obs


async def goal(bus, clock, x: float, y: float, theta: float = 0.0) -> None:
    await bus.publish("plan.goal", PlanGoal(t=clock.now(), goals=[Pose(x=x, y=y, theta=theta)], source="test"))


def nearest_track(msg: DetectedPeople, xy) -> float:
    if not len(msg.tracks):
        return math.inf
    return float(np.hypot(msg.tracks[:, 0] - xy[0], msg.tracks[:, 1] - xy[1]).min())


async def test_a_visitor_standing_in_the_path_is_found_while_the_robot_approaches_and_a_blocker_gets_the_horn():
    ls, bus, clock, sim, obs = await stack((11.0, 14.0, -0.3), horn_interval_s=4.0)
    target = MUSEUM.exhibit("10").approach
    await goal(bus, clock, *target)
    await ls.run_for(1.0)
    pts = obs.path.points
    along = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
    spot = pts[int(np.searchsorted(along, 4.5))]
    stand_visitor(sim.world, 0, float(spot[0]), float(spot[1]))
    t_placed = clock.now()
    await ls.run_for(4.0)
    # every scan while the robot drives toward the standing visitor, 1.2-5 m off: a track within 0.5 m
    approach = [(m, tr) for m, tr in obs.scans if m.t > t_placed + 0.3 and tr["v"] > 0.3
                and 1.2 < math.hypot(tr["x"] - spot[0], tr["y"] - spot[1]) < 5.0]
    assert len(approach) >= 10
    found = [nearest_track(m, tr["visitors"][0]) < 0.5 for m, tr in approach]
    assert np.mean(found) >= 0.9, found
    assert not obs.horns                         # it drove round: nobody blocked it
    # now a visitor steps right in front of it: colli stops it, the horn blows within 2 s
    await ls.run_for(1.0)
    tr = sim.world.truth()
    ahead = (tr["x"] + 1.6 * math.cos(tr["theta"]), tr["y"] + 1.6 * math.sin(tr["theta"]))
    assert solid_clearance(MUSEUM, np.array([ahead]))[0] > 0.5
    stand_visitor(sim.world, 1, *ahead)
    t_block = clock.now()
    await ls.run_for(9.0)
    assert obs.horns, "no horn"
    assert obs.horns[0][0] - t_block < 2.0
    # never again faster than the set interval for the same person (the visitor left standing on the way
    # earlier may block it too now, and gets a horn of its own: "at most once per interval per person")
    for who in {k for _, k in obs.horns}:
        gaps = np.diff([t for t, k in obs.horns if k == who])
        assert np.all(gaps >= 4.0 - 1e-6), obs.horns
    contacts = [c for c in sim.world.all_contacts if c["what"] != "person"]
    assert contacts == []


async def test_a_visitor_beside_a_wall_is_found_and_the_wall_is_not_a_person_and_the_head_tracks_the_exhibit():
    start = (11.5, 1.2, 0.3)
    ls, bus, clock, sim, obs = await stack(start)
    target = MUSEUM.exhibit("4")
    beside = (14.5, 0.7)                         # the south wall's surface is at y = 0.1
    stand_visitor(sim.world, 0, *beside)
    await bus.publish("interaction.pantilt", PanTiltRequest(t=clock.now(), mode="track", x=target.position[0],
                                                            y=target.position[1], source="test"))
    await goal(bus, clock, *target.approach)
    t0 = clock.now()
    await ls.run_for(10.0)
    vis = np.asarray(sim.world.truth()["visitors"][0])
    assert math.hypot(*(vis - beside)) < 0.4 and vis[1] - 0.1 < 1.0     # still beside the wall
    seen = [(m, tr) for m, tr in obs.scans if m.t > t0 + 0.5
            and 1.0 < math.hypot(tr["x"] - vis[0], tr["y"] - vis[1]) < 5.0]
    assert len(seen) >= 10
    assert np.mean([nearest_track(m, tr["visitors"][0]) < 0.5 for m, tr in seen]) >= 0.9
    # no track on a wall or any other solid: every one stands clear of them, and is a visitor or a stool
    # (the only things the map does not hold; a stool looks like a person to the laser)
    tracks = np.vstack([m.tracks[:, :2] for m, _ in obs.scans if len(m.tracks)])
    assert solid_clearance(MUSEUM, tracks).min() > 0.1
    explained = [min(math.hypot(x - v[0], y - v[1]) for v in [*tr["visitors"], *tr["stools"]]) < 0.5
                 for m, tr in obs.scans for x, y in m.tracks[:, :2]]
    assert np.mean(explained) >= 0.95
    # the camera head kept pointing at the next exhibit while the robot drove there
    h = np.array([row for row in obs.head if row[0] > t0 + 1.0])
    bearing = np.arctan2(target.position[1] - h[:, 2], target.position[0] - h[:, 1])
    err = np.degrees(np.abs(np.angle(np.exp(1j * (h[:, 3] + h[:, 4] - bearing)))))
    assert len(h) >= 50
    assert np.percentile(err, 95) < 10.0 and np.median(err) < 4.0, np.round(err, 1)


@pytest.fixture(autouse=True)
def _quiet(caplog):
    caplog.set_level("WARNING")


async def test_visitors_closing_a_door_for_good_get_the_horn_and_the_robot_takes_the_global_detour():
    """§5.3: colli stops it, the horn blows, the people enter the map and the planner's next path goes the
    second best way (round the east gallery's north end); the robot turns away and drives on."""
    door = (23.65, 11.0)                 # the east gallery's 1.6 m door
    ls, bus, clock, sim, obs = await stack((22.2, 10.9, 0.0))
    await goal(bus, clock, *MUSEUM.exhibit("8").approach)
    await ls.run_for(0.5)
    assert obs.path.state == "ok" and np.hypot(*(obs.path.points - door).T).min() < 0.5     # through the door
    stand_visitor(sim.world, 0, 23.7, 10.75)
    stand_visitor(sim.world, 1, 23.7, 11.3)
    t_closed = clock.now()
    detour = None
    track, look = [], []
    while clock.now() - t_closed < 30.0 and sim.world.truth()["y"] < 14.0:
        await ls.run_for(0.5)
        p = obs.path
        if detour is None and p.state == "ok" and len(p.points) and p.points[:, 1].max() > 19.0:
            detour = clock.now() - t_closed
        tr = sim.world.truth()
        way = travel_direction(p.points, (tr["x"], tr["y"], tr["theta"])) if p.state == "ok" else None
        if obs.horns and way is not None:      # where the head looks against the desired direction of travel
            look.append(abs(math.degrees(float(angle_diff(tr["theta"] + sim.hmi.head.pan, way)))))
        track.append((round(clock.now() - t_closed, 1), round(tr["x"], 2), round(tr["y"], 2), round(tr["v"], 2)))
    assert obs.horns and obs.horns[0][0] - t_closed < 2.0
    assert detour is not None and detour < 10.0
    assert look and min(look) < 15.0 and np.median(look) < 30.0, np.round(look)   # §5.3: it shows the way
    tr = sim.world.truth()
    assert tr["y"] >= 14.0 and tr["v"] > 0.3, track    # on its way round, 3 m north of the door
    assert [c for c in sim.world.all_contacts if c["what"] != "person"] == []
