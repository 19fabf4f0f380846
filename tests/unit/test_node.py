"""The Node base: periodic and reactive handlers, lockstep stepping, errors, status figures."""

import asyncio

import pytest

from shared.bus import FIELD, InMemoryBus, RedisBus
from shared.clock import SimClock, WallClock
from shared.messages import VelocityCommand
from shared.node import Node, on, periodic


class Echo(Node):
    name = "echo"
    tick_period = 0.25

    def __init__(self, bus, clock):
        super().__init__(bus, clock)
        self.ticks: list[float] = []
        self.seen: list[int] = []
        self.newest: list[int] = []

    @periodic("tick_period")
    async def tick(self):
        self.ticks.append(self.clock.now())
        await self.publish("base.cmd", VelocityCommand(t=self.clock.now(), v=0.1, w=0.0))

    @on("in.cmd")
    def got(self, msg):
        if msg["n"] < 0:
            raise ValueError("negative")
        self.seen.append(msg["n"])

    @on("in.bulk", latest_only=True)
    async def newest_only(self, msg):
        self.newest.append(msg["n"])

    def figures(self):
        return {"seen": len(self.seen)}


async def test_lockstep_periodic_runs_at_exact_times():
    clock = SimClock()
    node = Echo(InMemoryBus(), clock)
    await node.start_lockstep()
    for k in range(9):
        clock.advance_to(k * 0.125)
        await node.step()
    assert node.ticks == [0.0, 0.25, 0.5, 0.75, 1.0]
    assert node.next_due() == 1.25


async def test_publish_stamps_seq_and_source():
    bus, clock = InMemoryBus(), SimClock()
    node = Echo(bus, clock)
    await node.start_lockstep()
    for k in range(3):
        clock.advance_to(k * 0.25)
        await node.step()
    envs = await bus.read({"base.cmd": "0-0"})
    assert [e.msg.seq for e in envs] == [1, 2, 3]
    assert {e.msg.source for e in envs} == {"echo"}
    assert [e.msg.t for e in envs] == [0.0, 0.25, 0.5]


async def test_reactive_in_order_and_errors_do_not_stop_the_node():
    bus, clock = InMemoryBus(), SimClock()
    node = Echo(bus, clock)
    await node.start_lockstep()
    for n in [1, 2, -1, 3]:
        await bus.publish("in.cmd", {"n": n})
    await bus.publish_raw("in.cmd", {FIELD: b"\xc1"})
    await bus.publish("in.cmd", {"n": 4})
    await node.step()
    assert node.seen == [1, 2, 3, 4]
    st = node.status()
    assert st["handlers"]["got"]["errors"] == 1 and "negative" in st["handlers"]["got"]["last_error"]
    assert st["handlers"]["got"]["calls"] == 4 and st["malformed"] == 1 and st["seen"] == 4
    await bus.publish("in.cmd", {"n": 5})
    await node.step()
    assert node.seen[-1] == 5


async def test_latest_only_skips_backlog():
    bus, clock = InMemoryBus(), SimClock()
    node = Echo(bus, clock)
    await node.start_lockstep()
    for n in range(10):
        await bus.publish("in.bulk", {"n": n})
    await node.step()
    assert node.newest == [9]
    assert node.status()["handlers"]["newest_only"]["skipped"] == 9


async def test_start_modes_new_latest_all():
    bus, clock = InMemoryBus(), SimClock()
    for n in range(3):
        await bus.publish("old.topic", {"n": n})

    class Modes(Node):
        name = "modes"

        def __init__(self, bus, clock):
            super().__init__(bus, clock)
            self.got = {"new": [], "latest": [], "all": []}

        @on("old.topic", start="new")
        def a(self, m):
            self.got["new"].append(m["n"])

    class Latest(Modes):
        @on("old.topic", start="latest")
        def a(self, m):
            self.got["latest"].append(m["n"])

    class All(Modes):
        @on("old.topic", start="all")
        def a(self, m):
            self.got["all"].append(m["n"])

    nodes = [Modes(bus, clock), Latest(bus, clock), All(bus, clock)]
    for n in nodes:
        await n.start_lockstep()
    await bus.publish("old.topic", {"n": 3})
    for n in nodes:
        await n.step()
    assert nodes[0].got["new"] == [3]
    assert nodes[1].got["latest"] == [2, 3]
    assert nodes[2].got["all"] == [0, 1, 2, 3]


async def test_bad_period_is_refused():
    class Bad(Node):
        period = 0.0

        @periodic("period")
        def x(self):
            pass

    with pytest.raises(ValueError, match="period"):
        await Bad(InMemoryBus(), SimClock()).start_lockstep()


@pytest.mark.parametrize("transport", ["memory", "redis"])
async def test_real_time_start_stop(transport, request):
    if transport == "redis":
        bus = RedisBus(request.getfixturevalue("redis_url"))
    else:
        bus = InMemoryBus()
    node = Echo(bus, WallClock())
    node.tick_period = 0.02
    node.read_block = 0.05
    await node.start()
    assert node.healthy
    await bus.publish("in.cmd", {"n": 11})
    for _ in range(200):
        if node.seen and len(node.ticks) >= 3:
            break
        await asyncio.sleep(0.01)
    await node.stop()
    assert node.seen == [11] and len(node.ticks) >= 3
    assert not node.running and not node.healthy
    await bus.close()


class _CancelAsLostConnection:
    """A Redis client that does what redis-py does with a cancel landing mid-command: `raise_error` turns it
    into a ConnectionError ("Connection closed by server"); otherwise it retries the command, which succeeds
    (the cancel is gone, the task's cancelling() stays set)."""

    def __init__(self, raise_error: bool) -> None:
        self.raise_error = raise_error
        self.calls = 0

    async def xadd(self, *a, **kw):
        import redis.asyncio as aioredis

        self.calls += 1
        try:
            await asyncio.sleep(0.01)
        except asyncio.CancelledError:
            if self.raise_error:
                raise aioredis.ConnectionError("Connection closed by server.") from None
        return b"1-0"

    async def aclose(self) -> None:
        return None


class Ticker(Node):
    name = "ticker"

    @periodic(0.001)
    async def tick(self):
        await self.publish("base.cmd", VelocityCommand(t=self.clock.now(), v=0.1, w=0.0))


@pytest.mark.parametrize("raise_error", [True, False], ids=["as-connection-error", "retried"])
async def test_stop_is_prompt_when_the_client_swallows_the_cancel(raise_error):
    # issue 18: four contract teardowns took exactly stop's 5 s timeout, and one hung 11 min with a task still
    # publishing after stop; each round of this failed at 5 s on the old code
    client = _CancelAsLostConnection(raise_error)
    node = Ticker(RedisBus("redis://stub", client=client), WallClock())
    await node.start()
    while client.calls < 3:
        await asyncio.sleep(0.005)
    tasks = list(node._tasks)
    loop = asyncio.get_running_loop()
    t0 = loop.time()
    await node.stop()
    assert loop.time() - t0 < 0.4
    assert all(t.done() for t in tasks)
    calls = client.calls
    await asyncio.sleep(0.05)
    assert client.calls == calls                    # nothing goes on publishing after stop
    assert node.stats["tick"].errors == 0           # the cancel is not a handler failure


async def test_stop_on_real_redis_is_prompt(redis_url):
    # the same on a real Redis (redis-py's own behaviour): a node publishing at 500 Hz stopped at odd moments
    loop = asyncio.get_running_loop()
    for i in range(8):
        bus = RedisBus(redis_url)
        node = Echo(bus, WallClock())
        node.tick_period = 0.002
        node.read_block = 0.05
        await node.start()
        await asyncio.sleep(0.03 + 0.011 * i)
        t0 = loop.time()
        await node.stop()
        assert loop.time() - t0 < 1.0, f"round {i}"
        await bus.close()
