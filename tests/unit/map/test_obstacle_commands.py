"""The obstacle-server's bus commands (§4.1.2): map.obstacles.cmd in, map.obstacles.reply out with the outcome, so the
operator's page reaches the map through the bus and not its HTTP; the boundary also on map.boundary."""

from __future__ import annotations

import numpy as np

from compose.lockstep import Lockstep
from services.map.node import MapNode, MapSettings
from shared.bus import InMemoryBus
from shared.clock import SimClock
from shared.messages import ObstacleCommand, ObstacleState
from shared.museum import load_default_museum

MUSEUM = load_default_museum()
SQUARE = [(8.0, 8.0), (9.0, 8.0), (9.0, 9.0), (8.0, 9.0)]


async def test_obstacle_commands_over_the_bus():
    clock = SimClock()
    bus = InMemoryBus(clock=clock)
    node = MapNode(bus, clock, MapSettings())
    ls = Lockstep([node], bus, clock)
    await ls.start()
    seen = "0-0"

    async def command(**kw) -> ObstacleState:
        nonlocal seen
        await bus.publish("map.obstacles.cmd", ObstacleCommand(t=clock.now(), **kw))
        await ls.settle()
        envs = await bus.read({"map.obstacles.reply": seen})
        assert len(envs) == 1
        seen = envs[-1].id
        assert envs[0].msg.command_id == kw["id"]
        return envs[0].msg

    a = await command(id="a", action="add_obstacle", polygon=SQUARE, label="rope")
    assert a.ok and a.added == "vo1" and [(o.id, o.label) for o in a.obstacles] == [("vo1", "rope")]
    ob = a.obstacles[0]
    res = node.grid.resolution
    assert abs(ob.cells - 1.0 / res**2) <= 4.0 / res             # a 1 m square: ~ (1/res)^2 cells
    assert node.layer("virtual")[int((8.5 - node.grid.origin_y) / res), int((8.5 - node.grid.origin_x) / res)] == 1
    bad = await command(id="b", action="add_obstacle", polygon=[(1.0, 1.0), (2.0, 2.0), (1.0, 2.0), (2.0, 1.0)])
    assert not bad.ok and bad.error == "invalid_input" and bad.reason == "degenerate"      # a bow tie: zero area
    assert len(bad.obstacles) == 1
    gone = await command(id="c", action="remove_obstacle", obstacle_id="vo7")
    assert not gone.ok and gone.error == "not_found" and "vo7" in gone.detail
    listed = await command(id="d", action="list")
    assert listed.ok and [o.id for o in listed.obstacles] == ["vo1"] and listed.museum_default
    assert (await command(id="e", action="remove_obstacle", obstacle_id="vo1")).obstacles == []
    # the boundary: drawn (also on map.boundary for colli), refused when the robot would be outside, reset
    hx, hy = MUSEUM.home[:2]
    box = [(hx - 3, hy - 2), (hx + 3, hy - 2), (hx + 3, hy + 3), (hx - 3, hy + 3)]
    drawn = await command(id="f", action="set_boundary", polygon=box)
    assert drawn.ok and not drawn.museum_default and np.allclose(drawn.boundary, box)
    b = (await bus.latest("map.boundary")).msg
    assert np.allclose(b.polygon, box) and not b.museum_default
    few = await command(id="g", action="set_boundary", polygon=box[:2])
    assert not few.ok and few.reason == "too_few_vertices" and np.allclose(few.boundary, box)
    reset = await command(id="h", action="reset_boundary")
    assert reset.ok and reset.museum_default and np.allclose(reset.boundary, MUSEUM.boundary)
    assert (await bus.latest("map.boundary")).msg.museum_default
