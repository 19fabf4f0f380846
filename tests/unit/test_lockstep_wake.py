"""compose/lockstep: only nodes with something to do are stepped, and the results are those of stepping all."""

import time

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


class Sleeper(Node):
    """Waits 20 ms of wall time at each tick without using the CPU (as a preempted step would)."""

    name = "sleeper"

    @periodic(0.5)
    def nap(self) -> None:
        time.sleep(0.02)


class Spinner(Node):
    """Uses 20 ms of this thread's CPU at each tick."""

    name = "spinner"

    @periodic(0.5)
    def spin(self) -> None:
        t0 = time.thread_time()
        while time.thread_time() - t0 < 0.02:
            pass


async def test_time_in_counts_each_nodes_cpu_not_its_wall_time():
    clock = SimClock()
    bus = InMemoryBus(clock=clock)
    ls = Lockstep([Sleeper(bus, clock), Spinner(bus, clock)], bus, clock)
    ls.timing = True
    ls.sample_every = 1              # every step timed (a deployment times a random 1 in 16)
    await ls.start()
    await ls.run_until(2.0)          # 5 ticks each (t = 0, 0.5, ..., 2.0)
    t = ls.time_in
    assert t["spinner"] >= 5 * 0.02
    assert t["sleeper"] < 0.02       # 100 ms asleep: no CPU time
    assert t["lockstep"] >= 0.0
