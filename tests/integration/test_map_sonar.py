"""Laser and sonar in one map (§3.2.3, eq. 19) in the simulator: the sonar's wide cones do not close the
east gallery's 1.6 m passage the laser sees through, and a glass case, which only the sonar sees (at
normal incidence), still enters the sonar map. The pose is the simulator's truth (a sharp belief), so a
failure here is the map's."""

from __future__ import annotations

import math

import numpy as np

from compose.lockstep import Lockstep
from services.base.node import BaseNode, BaseSettings
from services.laser.node import LaserNode, LaserSettings
from services.map.core import dilate
from services.map.node import MapNode, MapSettings
from services.plan.node import PlanSettings
from shared.bus import InMemoryBus
from shared.clock import SimClock
from shared.museum import load_default_museum
from shared.polygons import points_in_polygon
from sim.node import SimNode, SimSettings
from sim.staging import stand_visitor
from tests.integration.test_plan_sim import TruthPose

MUSEUM = load_default_museum()
OCCUPIED = PlanSettings().occupied_threshold


async def mapped(start, seconds: float, visitor=None, settings: MapSettings | None = None) -> tuple[MapNode, dict]:
    """The map after `seconds` at `start` and the simulator's truth then; `visitor`: a wanderer made to stand
    there meanwhile."""
    clock = SimClock()
    bus = InMemoryBus(clock=clock)
    sim = SimNode(bus, clock, SimSettings(museum="bonn", seed=3, visitors=0 if visitor is None else 1,
                                          mix={"wander": 1.0}, start=list(start)))
    mapper = MapNode(bus, clock, settings or MapSettings())
    ls = Lockstep([sim, BaseNode(bus, clock, BaseSettings()), LaserNode(bus, clock, LaserSettings()),
                   TruthPose(bus, clock), mapper], bus, clock)
    await ls.start()
    if visitor is not None:
        stand_visitor(sim.world, 0, *visitor)
    await ls.run_for(seconds)
    return mapper, sim.world.truth()


async def test_the_east_gallery_passage_stays_open_with_nothing_in_it():
    """Facing the passage from 2.6 m (wall ends 0.8 m either side of its axis, in both sonar cones)."""
    mapper, _ = await mapped((21.0, 11.0, 0.0), 6.0)
    g = mapper.grid
    xs, ys = g.cell_centers()
    free = ~mapper.cad.solid & ~mapper.cad.outside
    # the passage's free cells between the two wall ends, and the corridor of a robot's width through it
    gap = free & (np.abs(xs - 23.65) < 0.35) & (np.abs(ys - 11.0) < 0.5)
    assert gap.sum() >= 10
    assert mapper.integrated()[gap].max() < OCCUPIED, "the integrated map closes the passage"
    assert mapper.sonar_grid.probability()[gap].max() < OCCUPIED
    assert mapper.figures()["sonar_readings_explained_by_laser"] > 0


async def test_a_glass_case_at_normal_incidence_still_enters_the_sonar_map():
    case = next(c for c in MUSEUM.glass_cases if c.id == "case-ct-images")
    # 1.4 m in front of the middle of its long north-facing side, facing it (the case is turned by -0.3 rad)
    a = -0.3
    start = (14.3 - 1.4 * math.sin(a), 4.9 + 1.4 * math.cos(a), a - math.pi / 2)
    mapper, _ = await mapped(start, 4.0)
    g = mapper.grid
    xs, ys = g.cell_centers()
    inside = points_in_polygon(np.column_stack([xs.ravel(), ys.ravel()]), case.polygon).reshape(xs.shape)
    sonar = mapper.sonar_grid.probability()
    assert (sonar[inside] > OCCUPIED).sum() >= 5, "the sonar map lost the glass case"
    assert mapper.laser_grid.probability()[inside].max() < 0.5          # the laser does not see it


async def test_a_visitor_at_the_robots_side_leaves_no_sonar_occupancy_on_the_free_floor_round_them():
    """Issue 12: a visitor 0.5 m off the rim, the learned sonar model's P 0.8-0.98 behind that echo and beside
    it (where the closest readings had no echo) burned a patch of free floor into the sonar map (exhibit 12's
    viewpoint 6 without a path for 180 s). Only the echo's arc may take occupancy: the floor round the visitor,
    more than a body's depth beyond their echo, stays free (with the model's output taken as it is,
    sonar_echo_depth 0, 25 of its cells pass the planner's threshold). The floor is the CAD map's free space
    away from the visitor and from the stools (stool s2 stands 2.6 m south-east of the robot: the laser rightly
    maps it, 4 cells)."""
    start, visitor = (12.8, 8.95, 1.8), (13.8, 8.95)      # south-west of exhibit 12's plate, open floor
    mapper, truth = await mapped(start, 4.0, visitor)
    g = mapper.grid
    xs, ys = g.cell_centers()
    near_solid = dilate(mapper.cad.solid | mapper.cad.outside, int(math.ceil(0.6 / g.resolution)))
    floor = ~near_solid & (np.hypot(xs - start[0], ys - start[1]) < 3.5)
    for bx, by in [*truth["visitors"], *truth["stools"]]:
        floor &= np.hypot(xs - bx, ys - by) > 0.6
    assert np.allclose(truth["visitors"], [visitor])                   # they stood where they were put
    assert floor.sum() > 300
    assert (mapper.laser_grid.probability()[floor] < 0.5).mean() > 0.9               # the laser sees it free
    assert (mapper.sonar_grid.probability()[floor] > OCCUPIED).sum() == 0
    assert (mapper.integrated()[floor] > OCCUPIED).sum() == 0
