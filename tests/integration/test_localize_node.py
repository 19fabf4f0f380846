"""The localize node on the in-memory bus: resource flexibility (§2), resets, and a kidnapped robot in the
simulator found again (§3.1.1, §3.1.6)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from compose.lockstep import Lockstep
from services.base.node import BaseNode, BaseSettings
from services.laser.node import LaserNode, LaserSettings
from services.localize.errors import OutsideMap
from services.localize.node import LocalizeNode, LocalizeSettings
from shared.bus import InMemoryBus
from shared.clock import SimClock
from sim.node import SimNode, SimSettings
from tests.contract.test_localize import POSE, scan_msg, synthetic_scan

SMALL = {"museum": "carnegie", "resolution": 0.2, "angular_resolution_deg": 4.0}


async def _node(**kw) -> tuple[LocalizeNode, InMemoryBus, SimClock]:
    clock = SimClock(100.0)
    bus = InMemoryBus(clock=clock)
    node = LocalizeNode(bus, clock, LocalizeSettings(**{**SMALL, **kw}))
    await node.start_lockstep()
    return node, bus, clock


async def test_only_the_newest_of_waiting_scans_is_processed():
    node, bus, clock = await _node(initial_pose=list(POSE))
    ranges = synthetic_scan(POSE)
    for k in range(5):
        await bus.publish("laser.scan", scan_msg(ranges, 100.0 - 0.5 + 0.1 * k))
    await node.step()
    assert node.counts["scans"] == 1 and node.stats["on_scan"].skipped == 4
    assert node.latest.t == pytest.approx(99.9)


async def test_a_lagging_node_uses_fewer_beams_and_recovers():
    node, bus, clock = await _node(initial_pose=list(POSE), max_lag_s=0.2)
    ranges = synthetic_scan(POSE)
    strides = []
    for _ in range(4):                                     # scans arriving 1 s late: behind
        await bus.publish("laser.scan", scan_msg(ranges, clock.now() - 1.0))
        await node.step()
        strides.append(node.stride)
        clock.advance(0.125)
    assert strides == [2, 4, 8, 8]
    labels = node.latest_beams.labels
    assert (labels == 3).sum() == 360 - 360 // 8           # seven in eight beams not considered
    for _ in range(4):                                     # on time again
        await bus.publish("laser.scan", scan_msg(ranges, clock.now()))
        await node.step()
        clock.advance(0.125)
    assert node.stride == 1
    assert math.hypot(node.latest.pose.x - POSE[0], node.latest.pose.y - POSE[1]) < 0.1


async def test_reset_publishes_a_belief_and_refuses_solid_poses():
    node, bus, clock = await _node()
    msg = await node.reset_and_publish("pose", POSE)
    assert msg.status == "reset" and (await bus.latest("localize.belief")).msg.entropy == 0.0
    with pytest.raises(OutsideMap):
        node.reset("pose", (7.5, 4.4, 0.0))                  # inside an exhibit
    s = node.reset("global")
    assert s.entropy == pytest.approx(math.log(node.loc.grid.n_states), rel=1e-6)   # uniform again
    assert node.loc.searching == node.settings.global_sample_scans and s.active_states < node.loc.grid.n_states


@pytest.mark.parametrize("filter", ["distance", "none"])
async def test_kidnapped_robot_recovers_in_the_simulator(filter):
    clock = SimClock()
    bus = InMemoryBus(clock=clock)
    sim = SimNode(bus, clock, SimSettings(museum="bonn", seed=4, visitors=0))
    loc = LocalizeNode(bus, clock, LocalizeSettings(museum="bonn", filter=filter, initial_pose=list(sim.museum.home)))
    ls = Lockstep([sim, BaseNode(bus, clock, BaseSettings()), LaserNode(bus, clock, LaserSettings()), loc], bus, clock)
    await ls.start()
    await ls.run_for(2.0)
    home = sim.museum.home
    assert math.hypot(loc.latest.pose.x - home[0], loc.latest.pose.y - home[1]) < 0.1
    sim.world.kidnap(20.0, 20.0, 1.0)                       # carried across the museum, odometry blind
    seq0 = loc.latest.scan_seq
    await ls.run_for(5.0)
    assert loc.counts["relocalizations"] >= 1
    b = loc.latest
    assert math.hypot(b.pose.x - 20.0, b.pose.y - 20.0) < 0.15 and abs(b.pose.theta - 1.0) < math.radians(5)
    assert b.scan_seq - seq0 <= 40
    assert np.isfinite(b.entropy)
