"""The router node between two in-memory buses in lockstep: what crosses, what does not, and work
messages delivered exactly once across an outage and a restart of the router itself."""

from __future__ import annotations

import numpy as np

from compose.lockstep import Lockstep
from services.router.node import RouterNode, RouterSettings
from shared import codec
from shared.bus import FIELD, InMemoryBus
from shared.clock import SimClock
from shared.messages import ButtonPress, Odometry, TourRequest
from shared.node import Node, on, periodic


class Base(Node):
    """Publishes odometry at 20 Hz on board, as the base does."""

    name = "fakebase"

    @periodic(0.05)
    async def tick(self) -> None:
        await self.publish("odom", Odometry(t=self.clock.now(), x=1.0, y=2.0, theta=0.0, v=0.0, w=0.0))


class Reader(Node):
    name = "reader"

    def __init__(self, bus, clock) -> None:
        super().__init__(bus, clock)
        self.odom: list[tuple[float, float]] = []

    @on("odom")
    def on_odom(self, msg: Odometry) -> None:
        self.odom.append((self.clock.now(), msg.t))


def pair(**kw):
    clock = SimClock()
    on_bus, off_bus = InMemoryBus(clock=clock), InMemoryBus(clock=clock)
    router = RouterNode(on_bus, clock, RouterSettings(**kw), offboard=off_bus)
    return clock, on_bus, off_bus, router


async def test_odometry_crosses_after_latency_and_never_comes_back():
    clock, on_bus, off_bus, router = pair(latency_s=0.02)
    reader = Reader(off_bus, clock)
    ls = Lockstep([Base(on_bus, clock), router, reader], on_bus, clock)
    await ls.start()
    await ls.run_for(2.0)
    assert len(reader.odom) >= 39
    ages = np.array([a - t for a, t in reader.odom])
    tx = (len(codec.encode(Odometry(t=0.0, x=1.0, y=2.0, theta=0.0, v=0.0, w=0.0))) + 64) * 8 / 2e6
    assert np.allclose(ages, 0.02 + tx, atol=2e-4)
    # what the router delivered is marked and is not sent back: on board there is only the base's own
    assert await on_bus.length("odom") == 41
    assert router.link_figures()["topics"]["to_onboard"] == {}


async def test_a_message_failing_its_schema_is_counted_and_not_forwarded():
    clock, on_bus, off_bus, router = pair()
    ls = Lockstep([router], on_bus, clock)
    await ls.start()
    await on_bus.publish_raw("odom", {FIELD: codec.encode({"t": 1.0, "x": "not a number"})})
    await on_bus.publish_raw("odom", {FIELD: b"\xc1garbage"})
    await on_bus.enqueue("tasks.request", TourRequest(t=0.0, kind="tour", request_id="r1", tour="tour1",
                                                      origin="onboard"))
    await on_bus.publish_raw("tasks.request", {FIELD: codec.encode({"t": 0.0, "kind": "nonsense"})})
    await ls.settle()              # the router looks at the bus now (a test is no node)
    await ls.run_for(1.0)
    assert router.rejected == {"odom": 2, "tasks.request": 1}
    assert await off_bus.length("odom") == 0
    assert await off_bus.length("tasks.request") == 1
    assert await on_bus.pending("tasks.request", "router") == 0      # the bad one is acknowledged too


class DiesBeforeAcking(RouterNode):
    """A router process that is killed after each delivery, before it acknowledges on the source."""

    async def _ack(self, side: str) -> None:
        self.acks[side].clear()


async def test_work_messages_cross_once_in_order_across_an_outage_and_a_router_restart():
    clock = SimClock()
    on_bus, off_bus = InMemoryBus(clock=clock), InMemoryBus(clock=clock)
    router = DiesBeforeAcking(on_bus, clock, RouterSettings(loss=0.2, seed=3), offboard=off_bus)
    await off_bus.create_group("hw.buttons", "interaction")
    ls = Lockstep([router], on_bus, clock, buses={"onboard": on_bus, "offboard": off_bus})
    await ls.start()
    router.start_outage(30.0)
    for k in range(20):
        await off_bus.publish("hw.buttons", ButtonPress(t=clock.now(), colour="red", source=f"kiosk{k}"))
        await ls.settle()
        await ls.run_for(1.0)
    assert await on_bus.length("hw.buttons") == 0
    await ls.run_for(12.0)                      # the link is back at 30 s
    got = [e.msg.source for e in await on_bus.read({"hw.buttons": "0-0"})]
    assert got == [f"kiosk{k}" for k in range(20)]
    # the router died after delivering, before acknowledging: its successor delivers nothing twice
    for k in range(20, 25):
        await off_bus.publish("hw.buttons", ButtonPress(t=clock.now(), colour="blue", source=f"kiosk{k}"))
    await ls.settle()
    await ls.run_for(1.0)
    assert await off_bus.pending("hw.buttons", "router") == 25
    again = RouterNode(on_bus, clock, RouterSettings(), offboard=off_bus)
    ls2 = Lockstep([again], on_bus, clock)
    await ls2.start()
    await ls2.run_for(1.0)
    got = [e.msg.source for e in await on_bus.read({"hw.buttons": "0-0"})]
    assert got == [f"kiosk{k}" for k in range(25)]
    assert again.duplicates == 25 and await off_bus.pending("hw.buttons", "router") == 0


async def test_a_state_topic_delivers_only_the_newest_when_the_link_returns():
    clock, on_bus, off_bus, router = pair()
    reader = Reader(off_bus, clock)
    ls = Lockstep([Base(on_bus, clock), router, reader], on_bus, clock)
    await ls.start()
    await ls.run_for(1.0)
    router.start_outage(5.0)
    n = len(reader.odom)
    await ls.run_for(5.0)
    assert len(reader.odom) == n
    await ls.run_for(0.03)
    assert len(reader.odom) == n + 1
    arrived, stamp = reader.odom[-1]
    assert arrived - stamp < 0.05               # the newest, not the oldest of those that waited


async def test_one_bus_for_both_sides_forwards_nothing():
    clock = SimClock()
    bus = InMemoryBus(clock=clock)
    router = RouterNode(bus, clock, RouterSettings())
    ls = Lockstep([Base(bus, clock), router], bus, clock)
    await ls.start()
    await ls.run_for(1.0)
    assert router.single and await bus.length("odom") == 21
