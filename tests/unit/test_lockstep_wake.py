"""compose/lockstep: only nodes with something to do are stepped, and the results are those of stepping all."""

from compose.lockstep import Lockstep
from shared.bus import InMemoryBus
from shared.clock import SimClock
from shared.node import Node, on, periodic


class Pinger(Node):
    name = "pinger"

    def __init__(self, bus, clock):
        super().__init__(bus, clock)
        self.k = 0

    @periodic(0.1)
    async def ping(self) -> None:
        self.k += 1
        await self.publish("test.ping", {"k": self.k, "t": self.clock.now()})


class Ponger(Node):
    name = "ponger"

    def __init__(self, bus, clock):
        super().__init__(bus, clock)
        self.seen: list[tuple[float, int]] = []

    @on("test.ping")
    async def on_ping(self, msg) -> None:
        self.seen.append((self.clock.now(), msg["k"]))
        if msg["k"] % 3 == 0:
            await self.publish("test.pong", {"k": msg["k"]})


class Listener(Node):
    name = "listener"

    def __init__(self, bus, clock):
        super().__init__(bus, clock)
        self.seen: list[tuple[float, int]] = []
        self.ticks = 0

    @on("test.pong")
    def on_pong(self, msg) -> None:
        self.seen.append((self.clock.now(), msg["k"]))

    @periodic(1.0)
    def tick(self) -> None:
        self.ticks += 1


async def _run(poll_all: bool):
    clock = SimClock()
    bus = InMemoryBus(clock=clock)
    nodes = [Listener(bus, clock), Ponger(bus, clock), Pinger(bus, clock)]   # readers before the writer
    ls = Lockstep(nodes, bus, clock)
    ls.poll_all = poll_all
    await ls.start()
    await ls.run_until(5.0)
    return ls, nodes


async def test_skipping_idle_nodes_changes_nothing_but_the_steps():
    ls_all, (l1, p1, _) = await _run(True)
    ls_wake, (l2, p2, _) = await _run(False)
    assert p2.seen == p1.seen and len(p2.seen) == 51
    assert l2.seen == l1.seen and [k for _, k in l2.seen] == list(range(3, 52, 3))
    assert l2.ticks == l1.ticks == 6
    assert ls_wake.steps < ls_all.steps / 2
