"""colli takes the speed mode tasks asks for on colli.mode (guide 0.8, web 0.3-0.5 m/s); a bad one is refused."""

from __future__ import annotations

from services.colli.node import ColliNode, ColliSettings
from shared.bus import InMemoryBus
from shared.clock import SimClock
from shared.messages import ColliModeRequest


async def test_colli_mode_requests_set_the_mode_and_bad_ones_are_counted():
    clock = SimClock()
    bus = InMemoryBus(clock=clock)
    node = ColliNode(bus, clock, ColliSettings())
    await node.start_lockstep()
    await bus.publish("colli.mode", ColliModeRequest(t=0.0, mode="web", v_max=0.45, source="tasks"))
    await node.step()
    assert node.mode == "web" and node.v_max["web"] == 0.45
    await bus.publish("colli.mode", ColliModeRequest(t=0.0, mode="web", v_max=1.2, source="tasks"))
    await bus.publish("colli.mode", ColliModeRequest(t=0.0, mode="guide", v_max=0.8, source="tasks"))
    await node.step()
    assert node.rejected == 1 and node.mode == "guide" and node.v_max == {"guide": 0.8, "web": 0.45}
