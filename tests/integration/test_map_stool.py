"""The map in the simulator with the real localizer (§3.2 changing environments): a stool put into a
passage appears in the integrated map within 2 s, closes the passage for the planner once it has stood
there for the map's persistence (Fig. 13), and is gone within 60 s after it is taken away."""

from __future__ import annotations

import math

import numpy as np

from compose.lockstep import Lockstep
from services.base.node import BaseNode, BaseSettings
from services.laser.node import LaserNode, LaserSettings
from services.localize.node import LocalizeNode, LocalizeSettings
from services.map.node import MapNode, MapSettings
from services.plan.core import MotionPlanner
from services.plan.node import PlanSettings
from shared.bus import InMemoryBus
from shared.clock import SimClock
from shared.messages import Belief, MapUpdate, Truth
from shared.node import Node, on
from sim.node import SimNode, SimSettings

START = [7.8, 5.0, math.pi / 2]     # in the lobby of the default museum, facing the way into the hall
STOOL = (7.8, 6.6)                  # in that 1.5 m passage (between lobby-north and lobby-east)


class MapView(Node):
    """What a subscriber of map.update (the planner) knows of the integrated map; and the beliefs."""

    name = "mapview"

    def __init__(self, bus, clock) -> None:
        super().__init__(bus, clock)
        self.map: np.ndarray | None = None
        self.beliefs: list[Belief] = []
        self.truth: Truth | None = None

    @on("map.update")
    def update(self, msg: MapUpdate) -> None:
        if msg.full or self.map is None:
            self.map = np.zeros((msg.ny, msg.nx), np.float32)
        self.map[msg.iy0:msg.iy1, msg.ix0:msg.ix1] = msg.cells

    @on("localize.belief")
    def belief(self, msg: Belief) -> None:
        self.beliefs.append(msg)

    @on("sim.truth")
    def on_truth(self, msg: Truth) -> None:
        self.truth = msg


async def first_time(ls: Lockstep, pred, limit: float, step: float = 0.05) -> float | None:
    """Simulated seconds until pred() holds (checked every `step`), or None within `limit`."""
    t0 = ls.clock.now()
    while ls.clock.now() - t0 < limit + 1e-9:
        if pred():
            return ls.clock.now() - t0
        await ls.run_for(step)
    return None


async def test_a_stool_in_a_passage_appears_within_2_s_closes_it_and_goes_within_60_s():
    clock = SimClock()
    bus = InMemoryBus(clock=clock)
    sim = SimNode(bus, clock, SimSettings(museum="bonn", seed=3, visitors=0, start=START))
    mapper = MapNode(bus, clock, MapSettings())
    view = MapView(bus, clock)
    nodes = [sim, BaseNode(bus, clock, BaseSettings()), LaserNode(bus, clock, LaserSettings()),
             LocalizeNode(bus, clock, LocalizeSettings(initial_pose=START)), mapper, view]
    ls = Lockstep(nodes, bus, clock)
    await ls.start()
    await ls.run_for(3.0)

    g = mapper.grid
    gx, gy = g.cell_centers()
    stool_r = next(s.radius for s in sim.museum.stools if s.id == "s1")
    footprint = np.hypot(gx - STOOL[0], gy - STOOL[1]) <= stool_r + 0.5 * g.resolution
    assert not mapper.cad.solid[footprint].any() and not mapper.cad.outside[footprint].any()
    assert view.map is not None and view.map[footprint].max() < 0.5          # the passage is free
    b = view.beliefs[-1]
    assert math.hypot(b.pose.x - START[0], b.pose.y - START[1]) < 0.15 and b.entropy < mapper.settings.max_entropy

    home = next(s.position for s in sim.museum.stools if s.id == "s1")
    sim.world.move_stool("s1", *STOOL)
    appeared = await first_time(ls, lambda: view.map[footprint].max() > 0.5, 2.0)
    assert appeared is not None, f"the stool is not in the integrated map 2 s later: {view.map[footprint].max()}"
    assert appeared <= 2.0
    # the planner's view: occupied (above its threshold) once the stool has stood for the persistence,
    # and the passage, the lobby's only way into the hall, is closed: the hall is unreachable
    occ = PlanSettings().occupied_threshold
    closed = await first_time(ls, lambda: view.map[footprint].max() > occ, mapper.settings.persist_s + 3.0)
    assert closed is not None, f"the stool never exceeds P = {occ}: {view.map[footprint].max()}"
    await ls.run_for(10.0)                                     # it stays while it is there
    assert (view.map[footprint] > occ).sum() >= 2
    planner = MotionPlanner(g, view.map, mapper.museum.boundary)
    planner.set_goals([(7.8, 8.6, 0.0)])
    planner.iterate()
    b = view.beliefs[-1].pose
    assert planner.plan(b.x, b.y).state == "unreachable"

    sim.world.move_stool("s1", *home)
    gone = await first_time(ls, lambda: view.map[footprint].max() < 0.5, 60.0, step=0.25)
    assert gone is not None, f"still in the map 60 s after removal: {view.map[footprint].max()}"
    assert gone <= 60.0
    f = mapper.figures()
    assert f["scans_integrated"]["laser"] > 100 and f["scans_integrated"]["sonar"] > 50
    # every 2nd sonar scan of the ring's 8 a second is mapped (sonar_period_s 0.2)
    assert abs(f["scans_skipped"]["sonar_rate"] - f["scans_integrated"]["sonar"]) <= 2
    # only the few scans while the localizer re-checked its start (high entropy) were not mapped
    assert f["scans_skipped"]["uncertain"] <= 5 and f["scans_skipped"]["no_pose"] == 0
    tr = view.truth.pose
    b = view.beliefs[-1]
    assert math.hypot(b.pose.x - tr.x, b.pose.y - tr.y) < 0.2          # localization held throughout
