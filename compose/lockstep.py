"""The in-process lockstep deployment behind `rhino simulate` (DESIGN §3, §7).

Every node of the deployment runs in one process on a SimClock. `from_deployment` gives each side its
own InMemoryBus (on-board, off-board, DESIGN §5) and runs the `link` service (the router) between
them, so simulations see the radio link's delays and outages; a hand-made Lockstep may use one bus. Time jumps to
the next instant a periodic handler is due; at each instant every node handles what waits on its
topics, in deployment order, round after round until nothing is left, and only then does time move
on. Same seed, same messages, same results: faster than real time and reproducible. Only the nodes
with something to do are stepped (a due handler, or an append on a topic they read, which the bus
reports to the runner): the same results as stepping every node every round, without the polling.
"""

from __future__ import annotations

import contextlib
import importlib
import logging
import math
import os
import random
import sys
import time
from collections.abc import Callable
from typing import Any

from compose.deployment import Deployment, ServiceSpec, load_deployment
from shared.bus import InMemoryBus
from shared.clock import SimClock
from shared.config import Settings
from shared.node import Node

log = logging.getLogger("rhino.lockstep")

CPU_SAMPLE_EVERY = 16    # Lockstep.timing: one step in this many (at random) is timed on the thread's CPU clock


def _import(path: str) -> Any:
    mod, _, attr = path.partition(":")
    return getattr(importlib.import_module(mod), attr)


def node_settings(spec: ServiceSpec, overrides: dict[str, Any], env: dict[str, str] | None = None) -> Settings:
    """The settings a service's node would get from the supervisor, with `overrides` applied."""
    factory = _import(spec.node)
    cls = getattr(importlib.import_module(factory.__module__), "SETTINGS", Settings)
    allowed = {k: v for k, v in overrides.items() if k in cls.model_fields}
    return cls.from_env(dict(os.environ if env is None else env), side=spec.host, **allowed)


class Lockstep:
    """Steps a set of nodes on one in-memory bus and a simulated clock."""

    def __init__(self, nodes: list[Node], bus: InMemoryBus, clock: SimClock, max_rounds: int = 64,
                 buses: dict[str, InMemoryBus] | None = None) -> None:
        self.nodes = nodes
        self.bus = bus                # the on-board bus (where the simulator's truth is)
        self.buses = buses or {"onboard": bus, "offboard": bus}
        self.clock = clock
        self.max_rounds = max_rounds
        self.unsettled = 0
        self.instants = 0
        self.steps = 0                # node steps taken (the rest were skipped: nothing to do)
        self.poll_all = False         # True: step every node every round (the old way, to compare)
        self.timing = False           # True: CPU time spent in each node's steps, in time_in (s; see time_in)
        self.cpu_in: dict[str, float] = {}    # this thread's CPU time in each node's steps (time.thread_time,
        #                                       around a random sample of them: see time_in)
        self.sample_every = CPU_SAMPLE_EVERY
        self._sampler = random.Random(0x5EED)  # its own: which steps are timed changes no result
        self._cpu_total = 0.0         # this thread's CPU time over the timed runs and settles
        self._timed = False
        self._wired = -1               # how many nodes the wake-up index covers (rebuilt when nodes are added)
        self._dirty: set[int] = set()
        self._always: set[int] = set()
        self._fresh: set[int] = set()
        self._due: list[float] = []
        self._plain: list[bool] = []

    @classmethod
    def from_deployment(cls, deployment: Deployment | None = None, overrides: dict[str, Any] | None = None,
                        only: list[str] | None = None, env: dict[str, str] | None = None) -> Lockstep:
        dep = deployment or load_deployment()
        clock = SimClock()
        buses = {side: InMemoryBus(clock=clock) for side in ("onboard", "offboard")}
        nodes = []
        for spec in dep.ordered():
            if only is not None and spec.name not in only and spec.role != "link":   # the link always runs
                continue
            if spec.role == "link":     # the router: on both buses, reading its [link] table from `dep`
                settings = node_settings(spec, {"deployment": str(dep.path), **(overrides or {})}, env)
                nodes.append(_import(spec.node)(buses["onboard"], clock, settings, offboard=buses["offboard"]))
                continue
            if only is None and spec.role == "observer":   # e.g. the recorder: added by those who want it
                continue
            settings = node_settings(spec, overrides or {}, env)
            nodes.append(_import(spec.node)(buses[spec.host], clock, settings))
        return cls(nodes, buses["onboard"], clock, buses=buses)

    def bus_for(self, side: str) -> InMemoryBus:
        """The bus of one side: "onboard" or "offboard"."""
        return self.buses[side]

    def node(self, name: str) -> Node:
        for n in self.nodes:
            if n.name == name:
                return n
        raise KeyError(name)

    async def start(self) -> None:
        for n in self.nodes:
            await n.start_lockstep()
        await self.settle()

    async def stop(self) -> None:
        for n in reversed(self.nodes):
            n.running = False
            await n.teardown()

    def _wire(self) -> None:
        """Index who reads what: an append to a topic marks its readers (on that bus) as having work; a node
        with its own step says what it reads (`lockstep_watch`) or is marked by any append on its buses."""
        self._readers: dict[int, dict[str, list[int]]] = {}
        self._dirty: set[int] = set(range(len(self.nodes)))     # everyone looks once at the start
        self._always: set[int] = set()
        self._wired = len(self.nodes)
        # When each node is due next: a plain Node's periodic handlers move only when it is stepped, so the
        # value is kept and refreshed after each of its steps; a node with its own next_due (the router,
        # whose link an operator may cut at any time) is asked every time.
        self._fresh = {i for i, n in enumerate(self.nodes) if type(n).next_due is not Node.next_due}
        # plain nodes read only their own reactive topics on their own bus: the index knows when they have news
        self._plain = [type(n).step is Node.step and getattr(n, "lockstep_watch", None) is None for n in self.nodes]
        self._due = [n.next_due() for n in self.nodes]
        every = {id(b): b for b in self.buses.values()}
        for node in self.nodes:                 # a hand-made Lockstep may hold nodes on buses it was not given
            own = getattr(node, "buses", None)
            for b in (*(own.values() if isinstance(own, dict) else ()), node.bus):
                every.setdefault(id(b), b)
        for bus in every.values():
            if not hasattr(bus, "listeners"):   # not an in-memory bus: its nodes are stepped every round
                for i, node in enumerate(self.nodes):
                    if node.bus is bus:
                        self._always.add(i)
                continue
            readers: dict[str, list[int]] = {}
            catch_all: list[int] = []
            for i, node in enumerate(self.nodes):
                watch = getattr(node, "lockstep_watch", None)
                if watch is not None:           # the node says what it reads (the router, on both buses)
                    for b, topic in watch():
                        if b is bus:
                            readers.setdefault(topic, []).append(i)
                elif type(node).step is Node.step:
                    if node.bus is bus:
                        for topic in node._reactives:
                            readers.setdefault(topic, []).append(i)
                else:                           # its own step and no word on what it reads: any append
                    own = getattr(node, "buses", None)
                    if any(b is bus for b in (own.values() if isinstance(own, dict) else (node.bus,))):
                        catch_all.append(i)
            self._readers[id(bus)] = readers
            dirty = self._dirty

            def mark(topic: str, readers=readers, catch_all=catch_all, dirty=dirty) -> None:
                r = readers.get(topic)
                if r:
                    dirty.update(r)
                if catch_all:
                    dirty.update(catch_all)

            bus.listeners[:] = [f for f in bus.listeners if not getattr(f, "_lockstep", False)]
            mark._lockstep = True
            bus.listeners.append(mark)

    async def settle(self) -> int:
        """Let every node handle what is waiting at the current instant; returns the handler calls."""
        if self._wired != len(self.nodes):      # nodes added since: index them
            self._wire()
        now = self.clock.now() + 1e-9
        if not self.timing:
            return await self._settle(now, False)
        if self._timed:            # within run_until, which keeps the thread's CPU clock
            return await self._settle(now, True)
        with self._clocks():
            return await self._settle(now, True)

    @contextlib.contextmanager
    def _clocks(self):
        """Time the steps of what runs inside; this thread's CPU time of all of it added to _cpu_total."""
        cpu0 = time.thread_time()
        self._timed = True
        try:
            yield
        finally:
            self._timed = False
            self._cpu_total += time.thread_time() - cpu0

    @property
    def time_in(self) -> dict[str, float]:
        """CPU seconds of each node's steps, estimated: this thread's CPU clock (what other processes take of the
        machine is not counted) read before and after a random one in `sample_every` of the steps, each timed
        step's CPU counted `sample_every` times (unbiased; a clock read is a system call, and one around every
        step made a deployment 10-13 % slower here); "lockstep": the rest of the thread's time in the runs (the
        runner itself, and the sampling's error)."""
        out = dict(self.cpu_in)
        if self._cpu_total > 0:
            out["lockstep"] = max(0.0, self._cpu_total - sum(self.cpu_in.values()))
        return out

    async def _settle(self, now: float, timing: bool) -> int:
        total = 0
        dirty, due, fresh, always = self._dirty, self._due, self._fresh, self._always
        nodes, plain, poll_all = self.nodes, self._plain, self.poll_all
        cpu_in, clock = self.cpu_in, time.thread_time
        every = self.sample_every
        p = 1.0 / every
        draw = self._sampler.random
        for _ in range(self.max_rounds):
            n = 0
            for i, node in enumerate(nodes):
                # a node is stepped when something was appended to a topic it reads or a handler of it is due
                # (and once at the start): the results of stepping all, without the polling
                woken = i in dirty
                if not (woken or (node.next_due() if i in fresh else due[i]) <= now or i in always or poll_all):
                    continue
                if woken:
                    dirty.discard(i)
                self.steps += 1
                timed = timing and draw() < p
                if timed:
                    c0 = clock()
                # a plain node woken only by its clock has nothing to read: the bus is not asked
                k = await (node.step(woken or poll_all or i in always) if plain[i] else node.step())
                n += k
                if timed:
                    cpu_in[node.name] = cpu_in.get(node.name, 0.0) + (clock() - c0) * every
                if i not in fresh:
                    due[i] = node.next_due()
            total += n
            if n == 0:
                break
        else:
            self.unsettled += 1
            log.warning("t=%.3f: messages still flowing after %d rounds", self.clock.now(), self.max_rounds)
        return total

    async def run_until(self, t_end: float, progress: Callable[[float], None] | None = None,
                        progress_every: float = 1.0) -> None:
        """Advance simulated time to t_end, instant by instant."""
        if self.timing and not self._timed:
            with self._clocks():
                await self._run_until(t_end, progress, progress_every)
        else:
            await self._run_until(t_end, progress, progress_every)

    async def _run_until(self, t_end: float, progress: Callable[[float], None] | None,
                         progress_every: float) -> None:
        next_report = self.clock.now() + progress_every
        while True:
            if self._wired != len(self.nodes):
                self._wire()
            fresh = self._fresh      # a fresh node's kept value is never refreshed: ask it instead
            t = min(min((d for i, d in enumerate(self._due) if i not in fresh), default=math.inf),
                    min((self.nodes[i].next_due() for i in fresh), default=math.inf))
            if t > t_end:
                if self.clock.now() < t_end:
                    self.clock.advance_to(t_end)
                    await self.settle()
                break
            if t > self.clock.now():
                self.clock.advance_to(t)
            self.instants += 1
            await self.settle()
            if progress is not None and self.clock.now() >= next_report:
                progress(self.clock.now())
                next_report += progress_every
        if progress is not None:
            progress(self.clock.now())

    async def run_for(self, seconds: float, **kw: Any) -> None:
        await self.run_until(self.clock.now() + seconds, **kw)


class ProgressBar:
    """Simulated time on a terminal: a bar, the simulated minutes and the speed-up over real time."""

    def __init__(self, total_s: float, stream=sys.stderr, width: int = 30) -> None:
        self.total = total_s
        self.stream = stream
        self.width = width
        self.t0 = time.monotonic()
        self.tty = hasattr(stream, "isatty") and stream.isatty()
        self._last_line = -1.0

    def __call__(self, t: float) -> None:
        frac = min(1.0, t / self.total) if self.total > 0 else 1.0
        wall = time.monotonic() - self.t0
        speed = t / wall if wall > 0 else 0.0
        text = f"{t / 60:6.2f}/{self.total / 60:.2f} simulated min  {speed:6.1f}x real time"
        if self.tty:
            n = int(frac * self.width)
            self.stream.write(f"\r[{'#' * n}{'.' * (self.width - n)}] {text}")
            if frac >= 1.0:
                self.stream.write("\n")
            self.stream.flush()
        elif t - self._last_line >= max(60.0, self.total / 10) or frac >= 1.0:
            self._last_line = t
            print(text, file=self.stream, flush=True)
