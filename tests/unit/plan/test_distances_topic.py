"""plan answers plan.distances.request on the bus as POST /distances does (the task planner's costs, §4.3)."""

from __future__ import annotations

import numpy as np

from services.plan.node import PlanNode, PlanSettings
from shared.bus import InMemoryBus
from shared.clock import SimClock
from shared.messages import DistanceQuery
from shared.museum import load_default_museum

MUSEUM = load_default_museum()


async def test_a_distance_query_gets_the_planners_matrix_and_a_bad_one_its_reason():
    clock = SimClock()
    bus = InMemoryBus(clock=clock)
    node = PlanNode(bus, clock, PlanSettings())
    await node.start_lockstep()
    poses = np.array([MUSEUM.home, MUSEUM.exhibit("1").approach, MUSEUM.exhibit("12").approach])
    await bus.publish("plan.distances.request", DistanceQuery(t=0.0, query_id="q1", poses=poses, source="tasks"))
    await bus.publish("plan.distances.request", DistanceQuery(t=0.0, query_id="q2", poses=np.array([[500.0, 0, 0]]),
                                                              source="tasks"))
    await node.step()
    replies = {e.msg.query_id: e.msg for e in await bus.read({"plan.distances.reply": "0-0"})}
    want = node.planner.distances([tuple(p) for p in poses])
    assert np.allclose(replies["q1"].matrix, want) and replies["q1"].error == ""
    assert replies["q1"].matrix[0, 1] > np.hypot(*(poses[0, :2] - poses[1, :2])) - 1e-6
    assert replies["q2"].matrix.size == 0 and replies["q2"].error.startswith("outside_map")
    assert replies["q1"].source == "plan"
