"""The simulated robot in lockstep (sim + base + laser on one in-memory bus, simulated time):
invisible obstacles are hit although no laser beam saw them, the watchdog stops the robot,
`rhino simulate` is reproducible."""

from __future__ import annotations

import math

import numpy as np
import pytest

from compose.lockstep import Lockstep
from services.base.node import BaseNode, BaseSettings
from services.laser.node import LaserNode, LaserSettings
from shared.bus import InMemoryBus
from shared.clock import SimClock
from shared.messages import LaserScan, Truth, VelocityCommand
from shared.museum import load_default_museum, solid_clearance
from shared.node import Node, on, periodic
from shared.polygons import distance_to_segments, points_in_polygon, polygon_edges
from sim.node import SimNode, SimSettings


class Driver(Node):
    """Stands in for a person with a joystick: drives straight for a while, then lets go."""

    name = "driver"

    def __init__(self, bus, clock, v: float, until: float) -> None:
        super().__init__(bus, clock)
        self.v, self.until = v, until

    @periodic(0.1)
    async def drive(self) -> None:
        if self.clock.now() < self.until:
            await self.publish("base.cmd", VelocityCommand(t=self.clock.now(), v=self.v, w=0.0))


class Recorder(Node):
    name = "recorder"

    def __init__(self, bus, clock) -> None:
        super().__init__(bus, clock)
        self.scans: list[LaserScan] = []
        self.truths: list[Truth] = []

    @on("laser.scan")
    def scan(self, msg: LaserScan) -> None:
        self.scans.append(msg)

    @on("sim.truth")
    def truth(self, msg: Truth) -> None:
        self.truths.append(msg)


def facing_start(museum, polygon: np.ndarray, distance: float) -> tuple[float, float, float, float]:
    """A free start pose `distance` from the polygon, facing it over free floor; and the gap to it."""
    cx, cy = polygon.mean(axis=0)
    edges = polygon_edges(polygon)
    for k in range(72):
        a = k * math.pi / 36
        # walk out from the centre until clear of the polygon, then back off `distance`
        for r in np.arange(0.2, 4.0, 0.05):
            px, py = cx + r * math.cos(a), cy + r * math.sin(a)
            if not points_in_polygon(np.array([[px, py]]), polygon)[0]:
                break
        sx, sy = cx + (r + distance) * math.cos(a), cy + (r + distance) * math.sin(a)
        line = np.linspace([sx, sy], [px, py], 40)
        clear = solid_clearance(museum, line)
        gap = float(distance_to_segments(np.array([[sx, sy]]), edges).min())
        if clear[:-8].min() > 0.35 and solid_clearance(museum, np.array([[sx, sy]]))[0] > 0.5:
            return sx, sy, math.atan2(cy - sy, cx - sx), gap
    raise AssertionError("no free approach to the polygon")


async def drive_into(polygon: np.ndarray, seed: int = 2):
    museum = load_default_museum()
    sx, sy, th, gap = facing_start(museum, polygon, 1.5)
    clock = SimClock()
    bus = InMemoryBus(clock=clock)
    sim = SimNode(bus, clock, SimSettings(seed=seed, visitors=0, start=[sx, sy, th]))
    rec = Recorder(bus, clock)
    nodes = [sim, BaseNode(bus, clock, BaseSettings()), LaserNode(bus, clock, LaserSettings()),
             Driver(bus, clock, v=0.5, until=6.0), rec]
    ls = Lockstep(nodes, bus, clock)
    await ls.start()
    await ls.run_for(8.0)
    return sim, rec, gap, th


def beam_ranges_ahead(scan: LaserScan, half_width: float = math.radians(3)) -> np.ndarray:
    angles = scan.angle_min + scan.angle_increment * np.arange(scan.ranges.size)
    return scan.ranges[np.abs(angles) < half_width]


@pytest.mark.parametrize("kind", ["glass", "plate"])
async def test_invisible_obstacle_is_hit_though_no_beam_saw_it(kind):
    museum = load_default_museum()
    region = (museum.glass_cases if kind == "glass" else museum.plates)[0]
    sim, rec, gap, _ = await drive_into(region.polygon)
    contacts = sim.world.all_contacts
    hits = [c for c in contacts if c["what"] == kind]
    assert hits, f"expected a {kind} contact, got {contacts}"
    assert hits[0]["id"] == region.id and hits[0]["speed"] > 0.2
    assert len(rec.scans) >= 40
    # before the contact, every forward beam read beyond the obstacle: the lasers never saw it
    t_hit = hits[0]["t"]
    truth_t = np.array([tr.t for tr in rec.truths])
    edges = polygon_edges(region.polygon)
    checked = 0
    for scan in rec.scans:
        if scan.t > t_hit - 0.2:
            break
        tr = rec.truths[int(np.argmin(np.abs(truth_t - scan.t)))]
        d = float(distance_to_segments(np.array([[tr.pose.x, tr.pose.y]]), edges).min())
        ahead = beam_ranges_ahead(scan)
        assert np.all(ahead > d + 0.3), f"a beam ended at the {kind}: {ahead.min():.2f} m vs {d:.2f} m"
        checked += 1
    assert checked >= 10
    # and the robot stopped at it rather than passing through
    final = rec.truths[-1].pose
    assert not points_in_polygon(np.array([[final.x, final.y]]), region.polygon)[0]


async def test_watchdog_stops_the_robot_in_the_simulator():
    museum = load_default_museum()
    hx, hy, hth = museum.home
    clock = SimClock()
    bus = InMemoryBus(clock=clock)
    rec = Recorder(bus, clock)
    nodes = [SimNode(bus, clock, SimSettings(seed=3, visitors=0)), BaseNode(bus, clock, BaseSettings()),
             LaserNode(bus, clock, LaserSettings()), Driver(bus, clock, v=0.3, until=2.0), rec]
    ls = Lockstep(nodes, bus, clock)
    await ls.start()
    await ls.run_for(5.0)
    v = np.array([tr.v for tr in rec.truths])
    t = np.array([tr.t for tr in rec.truths])
    assert v[(t > 1.2) & (t < 1.9)].min() > 0.25            # driving while commanded
    # last command at ~1.9 s; the base stops at +0.5 s, then the drive decelerates at its torque limit
    assert np.all(np.abs(v[t > 3.4]) < 0.01)
    assert v[(t > 2.0) & (t < 2.35)].max() > 0.25           # not before the watchdog's 0.5 s
    moved = math.hypot(rec.truths[-1].pose.x - hx, rec.truths[-1].pose.y - hy)
    assert 0.5 < moved < 0.9


async def test_rhino_simulate_is_reproducible():
    from compose.commands.simulate import simulate

    a = await simulate("bonn", 0.15, seed=5, visitors=6, progress=False)
    b = await simulate("bonn", 0.15, seed=5, visitors=6, progress=False)
    c = await simulate("bonn", 0.15, seed=6, visitors=6, progress=False)
    assert a == b
    assert a["nodes"]["laser"]["published"]["laser.scan"] == pytest.approx(9 * 8, abs=2)
    assert a != c
