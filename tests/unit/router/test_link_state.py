"""The router's own topics on the operator's side (§2): router.link, its figures about once a second on the
off-board bus, and router.cmd, the operator's link commands it reads there; neither crosses the link."""

from __future__ import annotations

from compose.lockstep import Lockstep
from services.router.node import RouterNode, RouterSettings
from shared import codec
from shared.bus import FIELD, InMemoryBus
from shared.clock import SimClock
from shared.messages import LinkCommand, LinkState, Odometry
from shared.node import Node, periodic


class Base(Node):
    """Publishes odometry at 20 Hz on board, as the base does."""

    name = "fakebase"

    @periodic(0.05)
    async def tick(self) -> None:
        await self.publish("odom", Odometry(t=self.clock.now(), x=1.0, y=2.0, theta=0.0, v=0.0, w=0.0))


async def setup(**kw):
    clock = SimClock()
    on_bus, off_bus = InMemoryBus(clock=clock), InMemoryBus(clock=clock)
    router = RouterNode(on_bus, clock, RouterSettings(latency_s=0.02, **kw), offboard=off_bus)
    ls = Lockstep([Base(on_bus, clock), router], on_bus, clock)
    await ls.start()
    return clock, on_bus, off_bus, router, ls


async def states(bus: InMemoryBus) -> list[LinkState]:
    return [e.msg for e in await bus.read({"router.link": "0-0"})]


async def test_router_link_is_published_off_board_once_a_second_with_the_figures():
    clock, on_bus, off_bus, router, ls = await setup()
    await ls.run_for(7.0)
    got = await states(off_bus)
    assert await on_bus.length("router.link") == 0                 # the operator's side only
    assert 7 <= len(got) <= 8
    ts = [m.t for m in got]
    assert all(0.99 <= b - a <= 1.06 for a, b in zip(ts, ts[1:], strict=False)), ts
    last = got[-1]
    assert last.up and last.bandwidth_bps == 2e6 and last.latency_s == 0.02 and last.sides == {
        "onboard": True, "offboard": True}
    odom = next(x for x in last.topics if x.topic == "odom")
    assert odom.direction == "to_offboard" and odom.kind == "state" and odom.priority == 1
    size = len((await on_bus.tail_raw("odom", 1))[0][1][FIELD])      # the real encoded bytes
    assert abs(odom.msgs_per_s - 20.0) <= 0.4                      # 20 Hz over the figures' 5 s window
    assert abs(odom.bytes_per_s - 20.0 * size) <= 0.02 * 20.0 * size
    assert odom.queue == 0 and odom.drops == 0 and odom.delivered >= 120
    assert 0.02 < odom.age_s < 0.021                               # latency plus the send time
    assert last.last_command == "" and last.last_error == ""
    # the router's own figures agree with its HTTP view
    assert router.link_figures()["topics"]["to_offboard"]["odom"]["delivered"] >= odom.delivered


async def test_router_cmd_starts_and_stops_an_outage_and_bad_commands_are_refused():
    clock, on_bus, off_bus, router, ls = await setup()
    await ls.run_for(1.5)
    await off_bus.publish("router.cmd", LinkCommand(t=clock.now(), id="c1", outage=True, bandwidth_bps=256_000))
    await ls.run_for(1.0)
    last = (await states(off_bus))[-1]
    assert last.last_command == "c1" and last.last_error == "" and not last.up and last.down_until is None
    assert last.bandwidth_bps == 256_000 and last.outages == 1
    delivered = next(x for x in last.topics if x.topic == "odom").delivered
    await ls.run_for(2.0)
    during = (await states(off_bus))[-1]
    assert next(x for x in during.topics if x.topic == "odom").delivered == delivered   # nothing crossed
    await off_bus.publish("router.cmd", LinkCommand(t=clock.now(), id="c2", outage=False))
    await ls.run_for(1.5)
    after = (await states(off_bus))[-1]
    assert after.up and after.last_command == "c2"
    assert next(x for x in after.topics if x.topic == "odom").delivered > delivered
    # refused: a duration without an outage (named, nothing changed), and a message that fails its schema
    await off_bus.publish("router.cmd", LinkCommand(t=clock.now(), id="c3", outage_s=5.0, loss=0.5))
    await off_bus.publish_raw("router.cmd", {FIELD: codec.encode({"t": 1.0, "id": "c4", "loss": 7})})
    await ls.run_for(1.0)
    last = (await states(off_bus))[-1]
    assert last.last_command == "c3" and last.last_error.startswith("outage_s") and last.loss == 0.0 and last.up
    assert router.figures()["commands"] == {"obeyed": 2, "refused": 2}
    # a command on the on-board bus is not the router's: it reads router.cmd only off board
    await on_bus.publish("router.cmd", LinkCommand(t=clock.now(), id="c5", outage=True))
    await ls.run_for(1.0)
    assert (await states(off_bus))[-1].up


async def test_one_bus_publishes_nothing():
    clock = SimClock()
    bus = InMemoryBus(clock=clock)
    router = RouterNode(bus, clock, RouterSettings())
    ls = Lockstep([Base(bus, clock), router], bus, clock)
    await ls.start()
    await ls.run_for(2.0)
    assert await bus.length("router.link") == 0
