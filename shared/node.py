"""The Node base (DESIGN §3): a module's bus wiring, with periodic and reactive handlers.

A node declares which topics it reads (`@on`) and what it does at a fixed rate (`@periodic`); the
same node runs in two ways without knowing which:
  * real time (`start`/`stop`): one task reads every subscribed topic with a blocking read, one task
    per periodic handler sleeps on the clock;
  * lockstep (`step`): the runner of `rhino simulate` calls `step()` at each simulated instant; the
    node handles what is waiting on its topics and the periodic handlers that are due, then returns.
A handler that raises is logged and counted; the node keeps running. With `latest_only`, a handler
that falls behind handles only the newest message and counts the rest as skipped (resource
flexibility, §2): it never falls behind without bound. A message that cannot be decoded or breaks its
topic's schema is logged, counted per topic (`/status` "malformed_topics") and skipped.

Resuming after a kill -9: a node keeps nothing on disk; what it must remember is on the bus. On a state
topic (STATE_TOPICS: a goal, a mode, a boundary, a summary) the newest message is the truth, so a node
that starts handles it first; an incremental topic (SNAPSHOT_TOPICS: map.update, a full map now and
then and changed regions in between) is replayed from its newest full snapshot. Both happen before any
periodic handler runs, so the first cycle already works on the restored state.
"""

from __future__ import annotations

import asyncio
import inspect
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from shared.bus import NEW, START, Bus, BusError, Envelope, cancelling, id_key, parse_id
from shared.clock import Clock
from shared.messages import Message


def periodic(period: float | str) -> Callable:
    """Mark a method to run every `period` seconds of clock time (or the node attribute of that name)."""

    def mark(fn: Callable) -> Callable:
        fn._rhino_periodic = period
        return fn

    return mark


# Topics on which the newest message says what holds now; a node that (re)starts handles it first.
STATE_TOPICS = frozenset({
    "plan.goal", "plan.path", "map.boundary", "map.obstacles", "colli.mode", "colli.turn", "localize.belief",
    "base.state", "tasks.state", "interaction.state", "interaction.screen", "interaction.pantilt",
    "detection.people", "colli.state", "hw.speaker", "hw.pantilt", "hw.lamps", "hw.screen",
})
# Incremental topics: which message is a complete snapshot; a (re)starting node replays from the newest one.
SNAPSHOT_TOPICS: dict[str, Callable[[Any], bool]] = {
    "map.update": lambda m: bool(getattr(m, "full", False)),
}
STOP_RECANCEL_S = 0.5   # Node.stop cancels a task that is still running again this often
REPLAY_DEPTH = 256      # entries looked back for a snapshot (map.update: a full map every 10 s at 2 Hz)


def resume_mode(topic: str) -> str:
    """How a node that starts reads `topic`: "replay" (from the newest snapshot), "latest" or "new"."""
    if topic in SNAPSHOT_TOPICS:
        return "replay"
    return "latest" if topic in STATE_TOPICS else "new"


def on(topic: str, latest_only: bool = False, start: str | None = None) -> Callable:
    """Mark a method to handle every message on `topic` (start: "new", "latest", "replay" or "all";
    default: by the topic's kind, see resume_mode)."""
    start = start or resume_mode(topic)
    if start not in ("new", "latest", "replay", "all"):
        raise ValueError(f"start must be new, latest, replay or all, got {start!r}")

    def mark(fn: Callable) -> Callable:
        fn._rhino_on = getattr(fn, "_rhino_on", []) + [(topic, latest_only, start)]
        return fn

    return mark


@dataclass
class HandlerStats:
    calls: int = 0
    errors: int = 0
    skipped: int = 0
    overruns: int = 0
    last_t: float | None = None
    last_error: str = ""
    mean_ms: float = 0.0
    max_ms: float = 0.0

    def record(self, ms: float, t: float) -> None:
        self.calls += 1
        self.last_t = t
        self.mean_ms = ms if self.calls == 1 else self.mean_ms + (ms - self.mean_ms) * 0.05
        self.max_ms = max(self.max_ms, ms)

    def as_dict(self) -> dict:
        return {"calls": self.calls, "errors": self.errors, "skipped": self.skipped, "overruns": self.overruns,
                "last_t": self.last_t, "mean_ms": round(self.mean_ms, 4), "max_ms": round(self.max_ms, 4),
                "last_error": self.last_error}


@dataclass
class _Periodic:
    name: str
    fn: Callable
    period: float
    due: float = 0.0


@dataclass
class _Reactive:
    topic: str
    fns: list[tuple[str, Callable]] = field(default_factory=list)
    latest_only: bool = False
    start: str = "new"


class Node:
    """Base class of every module's bus wiring."""

    name: str = "node"
    read_block: float = 0.5        # s a real-time read waits before looking again

    def __init__(self, bus: Bus, clock: Clock, log: logging.Logger | None = None) -> None:
        self.bus = bus
        self.clock = clock
        self.log = log or logging.getLogger(f"rhino.{self.name}")
        self.running = False
        self.started_at: float | None = None
        self.stats: dict[str, HandlerStats] = {}
        self.published: dict[str, int] = {}
        self._seq: dict[str, int] = {}
        self._since: dict[str, str] = {}
        self.malformed_topics: dict[str, int] = {}
        self.resumed: dict[str, int] = {}      # topic -> messages handled at start (newest state, replay)
        self._initial: list[Envelope] = []
        self.resuming = False                  # True while the restored messages are handled (before any cycle)
        self._tasks: list[asyncio.Task] = []
        self._periodics: list[_Periodic] = []
        self._reactives: dict[str, _Reactive] = {}
        self._collect_handlers()

    # --- declaration ---------------------------------------------------------------------------
    def _collect_handlers(self) -> None:
        for cls in reversed(type(self).__mro__):
            for attr, fn in vars(cls).items():
                if hasattr(fn, "_rhino_periodic"):
                    self._periodics = [p for p in self._periodics if p.name != attr]
                    self._periodics.append(_Periodic(attr, getattr(self, attr), 0.0))
                for topic, latest_only, start in getattr(fn, "_rhino_on", []):
                    r = self._reactives.setdefault(topic, _Reactive(topic))
                    r.fns = [f for f in r.fns if f[0] != attr] + [(attr, getattr(self, attr))]
                    r.latest_only = r.latest_only or latest_only
                    r.start = start if r.start == "new" else r.start
        for name in [p.name for p in self._periodics] + [n for r in self._reactives.values() for n, _ in r.fns]:
            self.stats.setdefault(name, HandlerStats())

    def _resolve_periods(self) -> None:
        for p in self._periodics:
            spec = getattr(type(self), p.name)._rhino_periodic
            period = float(getattr(self, spec) if isinstance(spec, str) else spec)
            if not period > 0 or not math.isfinite(period):
                raise ValueError(f"{self.name}.{p.name}: period must be > 0, got {period}")
            p.period = period

    def subscribe(self, topic: str, fn: Callable, latest_only: bool = False, start: str | None = None) -> None:
        """Add a reactive handler at run time (before start)."""
        start = start or resume_mode(topic)
        r = self._reactives.setdefault(topic, _Reactive(topic, latest_only=latest_only, start=start))
        r.fns.append((fn.__name__, fn))
        self.stats.setdefault(fn.__name__, HandlerStats())

    @property
    def topics(self) -> list[str]:
        return sorted(self._reactives)

    # --- hooks ---------------------------------------------------------------------------------
    async def setup(self) -> None:
        """Called once before handlers run (read initial state, create consumer groups)."""

    async def teardown(self) -> None:
        """Called once after handlers stopped."""

    def figures(self) -> dict:
        """The node's own status figures (rates, queue lengths, state)."""
        return {}

    # --- publishing ----------------------------------------------------------------------------
    async def publish(self, topic: str, msg: Message | dict, maxlen: int | None = None) -> str:
        """Publish, stamping seq (per topic) and source; `t` stays the time the data was produced."""
        if isinstance(msg, Message):
            seq = self._seq.get(topic, 0) + 1
            self._seq[topic] = seq
            msg.seq = seq
            if not msg.source:
                msg.source = self.name
        self.published[topic] = self.published.get(topic, 0) + 1
        return await self.bus.publish(topic, msg, maxlen=maxlen)

    # --- dispatch ------------------------------------------------------------------------------
    async def _call(self, name: str, fn: Callable, *args: Any) -> bool:
        st = self.stats[name]
        t0 = time.perf_counter()
        try:
            res = fn(*args)
            if res is not None and inspect.isawaitable(res):     # most handlers are plain functions
                await res
        except asyncio.CancelledError:
            raise
        except Exception as e:  # a handler's failure must not stop the node
            if cancelling():        # ... but a stop must: the error is how a library reported the cancel
                raise asyncio.CancelledError from e
            st.errors += 1
            st.last_error = f"{type(e).__name__}: {e}"[:300]
            self.log.exception("%s.%s failed", self.name, name)
            return False
        st.record((time.perf_counter() - t0) * 1000.0, self.clock.now())
        return True

    async def _dispatch(self, envs: list[Envelope]) -> int:
        since = self._since
        newest: dict[str, Envelope] = {}
        for e in envs:            # a bus returns each topic's entries in id order: its last is its newest
            newest[e.topic] = e
        for topic, e in newest.items():
            cur = since.get(topic, START)
            if cur != e.id and id_key(e.id) > id_key(cur):
                since[topic] = e.id
        reactives = self._reactives
        newest_ok: dict[str, Envelope] | None = None
        keep: list[Envelope] = []
        for e in envs:
            r = reactives.get(e.topic)
            if r is None:
                continue
            if not e.ok:       # the bus logged why; counted here per topic, skipped
                self.malformed_topics[e.topic] = self.malformed_topics.get(e.topic, 0) + 1
                continue
            if r.latest_only:
                if newest_ok is None:
                    newest_ok = {x.topic: x for x in envs if x.ok}
                if e is not newest_ok[e.topic]:
                    for name, _ in r.fns:
                        self.stats[name].skipped += 1
                    continue
            keep.append(e)
        n = 0
        for e in keep:
            for name, fn in reactives[e.topic].fns:
                await self._call(name, fn, e.msg)
                n += 1
        return n

    async def _init_since(self) -> None:
        self._initial = []
        for topic, r in self._reactives.items():
            if r.start == "all":
                self._since[topic] = START
                continue
            self._since[topic] = await self.bus.last_id(topic)
            if r.start == "latest":
                env = await self.bus.latest(topic)
                if env is not None:       # the newest message is handled first
                    self._initial.append(env)
            elif r.start == "replay":
                self._initial += await self._since_snapshot(topic, SNAPSHOT_TOPICS.get(topic, lambda m: True))

    async def _since_snapshot(self, topic: str, is_snapshot: Callable[[Any], bool]) -> list[Envelope]:
        """The newest snapshot on `topic` and every message after it (all that is kept if none is)."""
        rows = await self.bus.tail_raw(topic, REPLAY_DEPTH)          # newest first
        out: list[Envelope] = []
        for rid, fields in rows:
            env = self.bus._decode(topic, rid, fields)
            if env is None:
                continue
            out.append(env)
            if is_snapshot(env.msg):
                break
        return out[::-1]

    async def _take_initial(self) -> int:
        envs, self._initial = self._initial, []
        if not envs:
            return 0
        envs.sort(key=lambda e: parse_id(e.id))
        for e in envs:
            self.resumed[e.topic] = self.resumed.get(e.topic, 0) + 1
        # replayed messages are all handled, in order, even by a latest_only handler
        n = 0
        self.resuming = True
        try:
            for e in envs:
                n += await self._dispatch([e])
        finally:
            self.resuming = False
        return n

    # --- real time -----------------------------------------------------------------------------
    async def start(self) -> None:
        """Set up and start every handler as an asyncio task."""
        if self.running:
            return
        self._resolve_periods()
        await self._restore()
        now = self.clock.now()
        self.started_at = now
        for p in self._periodics:
            p.due = now
            self._tasks.append(asyncio.create_task(self._periodic_loop(p), name=f"{self.name}.{p.name}"))
        if self._reactives:
            self._tasks.append(asyncio.create_task(self._reactive_loop(), name=f"{self.name}.read"))
        self.running = True
        self.log.info("%s started: reads %s, %d periodic handlers", self.name, self.topics or "nothing",
                      len(self._periodics))

    async def _restore(self, patience: float = 30.0) -> None:
        """setup, then the newest state from the bus; retried while Redis restarts (up to `patience` s)."""
        deadline = time.monotonic() + patience
        delay = 0.1
        while True:
            try:
                await self.setup()
                await self._init_since()
                await self._take_initial()      # the restored state first: no cycle runs on an empty one
                return
            except BusError as e:
                if time.monotonic() + delay > deadline:
                    raise
                self.log.warning("%s: the bus is away while starting (%s); again in %.1f s", self.name, e, delay)
                await asyncio.sleep(delay)
                delay = min(delay * 2, 2.0)

    async def stop(self, timeout: float = 5.0) -> None:
        """Cancel every handler task and wait for them (at most `timeout`), then tear down. A task still
        running is cancelled again every STOP_RECANCEL_S (code that swallowed the first cancel)."""
        pending = set(self._tasks)
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout
        while pending:
            for t in pending:
                t.cancel()
            left = deadline - loop.time()
            if left <= 0:
                break
            _, pending = await asyncio.wait(pending, timeout=min(STOP_RECANCEL_S, left))
        for t in pending:
            self.log.error("%s: task %s did not stop within %.1f s", self.name, t.get_name(), timeout)
        self._tasks.clear()
        if self.running:
            self.running = False
            await self.teardown()

    @property
    def healthy(self) -> bool:
        return self.running and all(not t.done() for t in self._tasks)

    async def _periodic_loop(self, p: _Periodic) -> None:
        while True:
            await self.clock.sleep_until(p.due)
            await self._call(p.name, p.fn)
            if cancelling():          # a cancel redis-py took in and retried the command after: stop now
                raise asyncio.CancelledError
            p.due += p.period
            now = self.clock.now()
            if p.due < now:           # fell behind: skip the missed ticks rather than bursting
                missed = int((now - p.due) // p.period) + 1
                self.stats[p.name].overruns += missed
                p.due += missed * p.period

    async def _reactive_loop(self) -> None:
        backoff = 0.1
        while True:
            try:
                envs = await self.bus.read(dict(self._since), count=200, block=self.read_block)
                backoff = 0.1
            except BusError as e:
                self.log.warning("%s: bus read failed (%s); retrying in %.1f s", self.name, e, backoff)
                await asyncio.sleep(backoff)
                backoff = min(backoff * 2, 5.0)
                continue
            if envs:
                await self._dispatch(envs)
            if cancelling():
                raise asyncio.CancelledError

    # --- lockstep ------------------------------------------------------------------------------
    async def start_lockstep(self) -> None:
        """Prepare for `step()` calls: no tasks are created."""
        self._resolve_periods()
        await self.setup()
        await self._init_since()
        self.started_at = self.clock.now()
        for p in self._periodics:
            p.due = self.started_at
        self.running = True

    def next_due(self) -> float:
        return min((p.due for p in self._periodics), default=math.inf)

    async def step(self, read: bool = True) -> int:
        """Handle waiting messages and due periodic handlers; returns how many handler calls ran. `read` False:
        the caller knows nothing was appended to a topic this node reads since its last step (the lockstep
        runner's wake-up index), so the bus is not asked."""
        n = await self._take_initial() if self._initial else 0
        if read and self._reactives:
            envs = await self.bus.read(self._since)      # read before _dispatch moves the positions on
            if envs:
                n += await self._dispatch(envs)
        now = self.clock.now()
        for p in self._periodics:
            if p.due <= now + 1e-9:
                await self._call(p.name, p.fn)
                p.due += p.period
                n += 1
        return n

    # --- status --------------------------------------------------------------------------------
    def report(self) -> dict:
        """Deterministic figures for `rhino simulate` (no wall-clock timings)."""
        return {"published": dict(sorted(self.published.items())),
                "calls": {n: st.calls for n, st in sorted(self.stats.items())},
                "errors": sum(st.errors for st in self.stats.values()),
                "skipped": sum(st.skipped for st in self.stats.values())}

    def status(self) -> dict:
        now = self.clock.now()
        up = (now - self.started_at) if self.started_at is not None else 0.0
        handlers = {}
        for name, st in self.stats.items():
            d = st.as_dict()
            d["rate_hz"] = round(st.calls / up, 3) if up > 0 else 0.0
            handlers[name] = d
        return {"node": self.name, "running": self.running, "t": now, "uptime": up,
                "handlers": handlers, "published": dict(self.published),
                "malformed": getattr(self.bus, "malformed", 0), "malformed_topics": dict(self.malformed_topics),
                "resumed": dict(self.resumed), **self.figures()}


__all__ = ["Node", "periodic", "on", "resume_mode", "STATE_TOPICS", "SNAPSHOT_TOPICS", "NEW", "START"]
