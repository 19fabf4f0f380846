"""The plan node on an in-memory bus and a simulated clock: states, staleness, re-gridding, publishing rate."""

import numpy as np

from services.plan.node import PlanNode, PlanSettings
from shared.bus import InMemoryBus
from shared.clock import SimClock
from shared.messages import Belief, MapUpdate, PlanGoal, Pose
from shared.museum import cad_map, load_default_museum

MUSEUM = load_default_museum()
GOAL = MUSEUM.exhibit("6").approach


def belief(t, x, y):
    p = Pose(x=x, y=y, theta=0.0)
    return Belief(t=t, pose=p, mean=p, cov=np.eye(3), entropy=0.0, updated_cells=0, hypotheses=np.zeros((1, 4)))


def full_map(t, res=0.15, extra=None):
    cad = cad_map(MUSEUM, res)
    g = cad.grid
    occ = (cad.solid | cad.outside).astype(np.float32)
    if extra is not None:
        extra(g, occ)
    return MapUpdate(t=t, ix0=0, iy0=0, ix1=g.nx, iy1=g.ny, cells=occ, resolution=res, origin_x=g.origin_x,
                     origin_y=g.origin_y, nx=g.nx, ny=g.ny, full=True)


async def setup(**kw):
    clock = SimClock()
    bus = InMemoryBus(clock=clock)
    node = PlanNode(bus, clock, PlanSettings(**kw))
    await node.start_lockstep()
    return clock, bus, node


async def step(clock, node, dt):
    clock.advance_to(clock.now() + dt)
    await node.step()


async def test_states_from_no_goal_to_stale_map():
    clock, bus, node = await setup(stale_map_s=5.0)
    await node.step()
    assert node.latest.state == "no_goal" and node.latest.map_source == "cad"
    await bus.publish("plan.goal", PlanGoal(t=0.0, goals=[Pose(x=GOAL[0], y=GOAL[1], theta=GOAL[2])], label="x"))
    await node.step()
    assert node.latest.state == "no_pose"
    await bus.publish("localize.belief", belief(0.0, *MUSEUM.home[:2]))
    await node.step()
    ok = node.latest
    assert ok.state == "ok" and ok.converged and ok.label == "x" and ok.start.x == MUSEUM.home[0]
    await bus.publish("map.update", full_map(clock.now()))
    await step(clock, node, 0.25)
    assert node.latest.state == "ok" and node.latest.map_source == "map"
    await step(clock, node, 6.0)
    stale = node.latest
    assert stale.state == "stale_map" and "old" in stale.reason
    np.testing.assert_allclose(stale.points, ok.points)          # the last valid plan, said so


async def test_full_map_on_another_grid_is_adopted_and_partial_ones_refused():
    clock, bus, node = await setup()
    await bus.publish("localize.belief", belief(0.0, *MUSEUM.home[:2]))
    node.set_goals([GOAL])
    await bus.publish("map.update", full_map(0.0, res=0.3))
    await node.step()
    assert node.planner.grid.resolution == 0.3 and node.latest.state == "ok"
    assert node.counts["map_regrids"] == 1
    bad = full_map(0.0, res=0.15)
    await bus.publish("map.update", MapUpdate(**(bad.model_dump() | {"full": False, "ix1": 5, "iy1": 5,
                                                                        "cells": bad.cells[:5, :5]})))
    await node.step()
    assert node.counts["map_rejected"] == 1 and node.planner.grid.resolution == 0.3


async def test_publishes_every_cycle_while_moving_and_a_heartbeat_when_still():
    clock, bus, node = await setup(period=0.25, heartbeat_s=1.0)
    node.set_goals([GOAL])
    x, y = MUSEUM.home[:2]
    for k in range(8):                                            # 2 s moving at 0.4 m/s
        await bus.publish("localize.belief", belief(clock.now(), x, y + 0.1 * k))
        await step(clock, node, 0.25)
    moving = node.published["plan.path"]
    for _ in range(8):                                            # 2 s standing still
        await step(clock, node, 0.25)
    still = node.published["plan.path"] - moving
    assert moving >= 8 and 2 <= still <= 3


async def test_blocked_passage_over_the_bus_and_a_bad_goal():
    clock, bus, node = await setup()
    await bus.publish("localize.belief", belief(0.0, 5.3, 3.0))
    node.set_goals([GOAL])
    await node.step()
    assert node.latest.state == "ok"

    def lobby_door(g, occ):
        ix0, iy0 = g.world_to_cell(6.9, 6.5)
        ix1, iy1 = g.world_to_cell(8.8, 7.5)
        occ[iy0:iy1, ix0:ix1] = 0.9

    await bus.publish("map.update", full_map(clock.now(), extra=lobby_door))
    await step(clock, node, 0.25)
    assert node.latest.state == "unreachable" and len(node.latest.points) == 0
    await bus.publish("plan.goal", PlanGoal(t=clock.now(), goals=[Pose(x=3.0, y=26.0, theta=0.0)], label="stairs"))
    await step(clock, node, 0.25)
    assert node.latest.state == "invalid_goal" and "boundary" in node.latest.reason
    assert node.counts["goals_rejected"] == 1 and node.stats["on_goal"].errors == 0


async def test_a_way_closed_ahead_makes_the_new_path_a_detour():
    """The gallery passage closes for good (cells impassable) in front of the robot: the next path goes the
    other way round and says it is a detour (for a second), then plain paths again."""
    clock, bus, node = await setup()
    await bus.publish("localize.belief", belief(0.0, 21.0, 11.0))
    goal = (26.5, 8.5, 0.0)
    node.set_goals([goal])
    await bus.publish("map.update", full_map(clock.now()))
    await step(clock, node, 0.25)
    first = node.latest
    assert first.state == "ok" and not first.detour
    assert np.hypot(first.points[:, 0] - 23.65, first.points[:, 1] - 11.0).min() < 0.5     # through the passage

    def stool(g, occ):
        ix0, iy0 = g.world_to_cell(23.45, 10.8)
        ix1, iy1 = g.world_to_cell(23.85, 11.2)
        occ[iy0:iy1 + 1, ix0:ix1 + 1] = 0.98

    await bus.publish("map.update", full_map(clock.now(), extra=stool))
    await step(clock, node, 0.25)
    d = node.latest
    assert d.state == "ok" and d.detour and "detour" in d.reason
    assert np.hypot(d.points[:, 0] - 23.65, d.points[:, 1] - 11.0).min() > 1.0
    await step(clock, node, 1.25)
    assert node.latest.state == "ok" and not node.latest.detour
