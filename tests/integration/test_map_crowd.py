"""The map in the simulator with the real localizer: a crowd around the robot enters the integrated map
(its readings labelled as people by localize.beams), and once it has left, the cells it stood on are
free again (§3.2: "a crowd that left frees its passage"; people are not burned into the map)."""

from __future__ import annotations

import math

import numpy as np

from compose.lockstep import Lockstep
from services.base.node import BaseNode, BaseSettings
from services.laser.node import LaserNode, LaserSettings
from services.localize.node import LocalizeNode, LocalizeSettings
from services.map.node import MapNode, MapSettings
from shared.bus import InMemoryBus
from shared.clock import SimClock
from sim.node import SimNode, SimSettings
from tests.integration.test_map_stool import MapView, first_time

START = [17.5, 8.0, 0.0]            # open floor of the default museum's hall, > 2.8 m from every solid


async def test_a_crowd_that_left_frees_its_cells():
    clock = SimClock()
    bus = InMemoryBus(clock=clock)
    sim = SimNode(bus, clock, SimSettings(museum="bonn", seed=5, visitors=0, start=START))
    mapper = MapNode(bus, clock, MapSettings())
    view = MapView(bus, clock)
    nodes = [sim, BaseNode(bus, clock, BaseSettings()), LaserNode(bus, clock, LaserSettings()),
             LocalizeNode(bus, clock, LocalizeSettings(initial_pose=START)), mapper, view]
    ls = Lockstep(nodes, bus, clock)
    await ls.start()
    await ls.run_for(2.0)
    sim.world.set_visitors(10, {"crowd": 0.5, "block": 0.5})
    await ls.run_for(15.0)

    g = mapper.grid
    gx, gy = g.cell_centers()
    free = ~mapper.cad.solid & ~mapper.cad.outside
    people = view.truth.visitors.copy()
    cells = [(np.hypot(gx - x, gy - y) <= 0.25) & free for x, y in people]
    seen = [view.map[c].max() > 0.5 for c in cells]
    assert sum(seen) >= 0.7 * len(people), f"only {sum(seen)} of {len(people)} visitors in the map"
    assert mapper.people_beams > 0 and mapper.label_mismatch == 0      # localize's labels were used

    sim.world.set_visitors(0)
    gone = await first_time(ls, lambda: max(view.map[c].max() for c in cells) < 0.5, 60.0, step=0.25)
    assert gone is not None and gone <= 60.0, "cells of the crowd still occupied 60 s after it left"
    b, tr = view.beliefs[-1], view.truth.pose
    assert math.hypot(b.pose.x - tr.x, b.pose.y - tr.y) < 0.2
