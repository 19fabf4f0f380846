"""router node: the on-board and the off-board bus joined by the emulated radio link (§2, Table 1).

It reads, on each side, the topics the other side reads (compose/museum.toml [link]), checks each
message against its schema (a failing one is counted and not forwarded), offers its encoded bytes to
the link (core.RadioLink) and publishes what arrives on the far side with a `via` mark, so it never
goes back. Work topics are read through the consumer group `router` and acknowledged on the source
only once delivered; the far side's newest delivered source id is remembered, so a message is
delivered exactly once even when the router restarts between delivering and acknowledging.
A side whose Redis goes away is retried with backoff; what waits for it stays queued.
"""

from __future__ import annotations

import asyncio
import math
from collections import deque
from dataclasses import dataclass
from typing import Any, ClassVar, Literal

from pydantic import Field, ValidationError, field_validator

from services.router.core import CLASSES, DIRECTIONS, ENDS, FIFO, LinkError, LinkParams, Packet, RadioLink
from services.router.routes import DEFAULT_DEPLOYMENT, Routes, load_routes
from shared import codec
from shared.bus import FIELD, Bus, BusError, parse_id
from shared.clock import Clock
from shared.config import Settings
from shared.messages import LinkCommand, LinkState, LinkTopic
from shared.node import STATE_TOPICS, HandlerStats, Node

GROUP = "router"
LINK_TOPIC = "router.link"       # the figures, published off board (the operator's side) about once a second
CMD_TOPIC = "router.cmd"         # the operator's link commands, read off board by the router itself
VIA = b"via"
SRC = b"src"


class RouterSettings(Settings):
    env_prefix: ClassVar[str] = "RHINO_ROUTER_"
    side: Literal["onboard", "offboard"] = "offboard"
    bandwidth_bps: float = Field(2e6, ge=1e3, le=1e10, description="radio link bandwidth, bit/s")
    latency_s: float = Field(0.02, ge=0, le=60, description="one-way latency, s")
    jitter_s: float = Field(0.0, ge=0, le=60, description="extra random latency, up to this, s")
    loss: float = Field(0.0, ge=0, le=0.99, description="probability a packet is lost")
    outages: list[tuple[float, float]] = Field(default_factory=list,
                                               description="scheduled outages (start, end), s after the router starts")
    outage_rate_per_h: float = Field(0.0, ge=0, le=3600, description="random outages per hour (seeded)")
    outage_mean_s: float = Field(10.0, gt=0, le=3600, description="mean length of a random outage, s")
    priorities: bool = Field(True, description="per-topic classes; False: one FIFO queue (the baseline)")
    tick_s: float = Field(0.01, gt=0, le=1, description="real time: how often the router looks at both buses")
    batch: int = Field(500, ge=1, le=100_000, description="entries read per topic and look")
    deployment: str = Field("", description="deployment file whose [link] table says what crosses")
    link_period_s: float = Field(1.0, gt=0, le=60, description="router.link every this many clock seconds")

    @field_validator("outages")
    @classmethod
    def _outages(cls, v: list[tuple[float, float]]) -> list[tuple[float, float]]:
        for a, b in v:
            if not (math.isfinite(a) and math.isfinite(b) and 0 <= a < b):
                raise ValueError(f"outages as [start, end] s with 0 <= start < end, not {[a, b]}")
        return v


SETTINGS = RouterSettings


@dataclass
class SideState:
    """One bus as the router sees it: reachable or not, since when, and when to try again."""

    ok: bool = False
    ready: bool = False            # positions, groups and delivered ids known
    error: str = ""
    down_since: float | None = None
    retry_at: float = 0.0
    backoff: float = 0.1
    reconnects: int = 0
    failures: int = 0

    def as_dict(self) -> dict:
        return {"connected": self.ok and self.ready, "error": self.error, "down_since": self.down_since,
                "retry_in_s": None if self.ok else round(self.backoff, 3), "reconnects": self.reconnects,
                "failures": self.failures}


class RouterNode(Node):
    name = "router"

    def __init__(self, bus: Bus, clock: Clock, settings: RouterSettings | None = None,
                 offboard: Bus | None = None, routes: Routes | None = None) -> None:
        super().__init__(bus, clock)
        self.settings = s = settings or RouterSettings()
        self.buses: dict[str, Bus] = {"onboard": bus, "offboard": offboard if offboard is not None else bus}
        self.single = offboard is None or offboard is bus
        self.routes = routes or load_routes(s.deployment or DEFAULT_DEPLOYMENT)
        policies = dict(self.routes.policies) if s.priorities else {t: FIFO for t in self.routes.policies}
        t0 = clock.now()
        params = LinkParams(bandwidth_bps=s.bandwidth_bps, latency_s=s.latency_s, jitter_s=s.jitter_s, loss=s.loss,
                            outages=tuple((t0 + a, t0 + b) for a, b in s.outages),
                            outage_rate_per_h=s.outage_rate_per_h, outage_mean_s=s.outage_mean_s)
        self.link = RadioLink(params, policies, default=CLASSES["status"] if s.priorities else FIFO, seed=s.seed,
                              start=t0)
        self.sides = {side: SideState() for side in ("onboard", "offboard")}
        self.since: dict[str, dict[str, str]] = {d: {} for d in DIRECTIONS}
        self.delivered: dict[tuple[str, str], tuple[int, int]] = {}     # newest source id on the far side
        self.inflight: set[tuple[str, str, str]] = set()
        # On an in-memory bus, which topics a direction reads got an entry since its last read (the bus's
        # listeners tell); None: not known (a Redis bus), every topic is read. _read_all: read every topic next.
        self._news: dict[str, set[str] | None] = {d: None for d in DIRECTIONS}
        self._read_all: dict[str, bool] = {d: True for d in DIRECTIONS}
        self._cmd_news = True
        self._listen()
        self.outbox: dict[str, deque[Packet]] = {"onboard": deque(), "offboard": deque()}
        self.acks: dict[str, list[tuple[str, str]]] = {"onboard": [], "offboard": []}
        self.rejected: dict[str, int] = {}
        self.duplicates = 0
        self.unreachable = 0               # stream messages not offered while their side's bus was away
        self._task: asyncio.Task | None = None
        self.owned: list[Bus] = []         # buses this node connected itself (closed at teardown)
        self.stats.setdefault("pump", HandlerStats())
        self.cmd_since: str | None = None   # position on router.cmd (off board); None: not read yet
        self.last_link_t = -math.inf
        self.last_command = ""
        self.last_cmd_error = ""
        self.commands = {"obeyed": 0, "refused": 0}

    # --- sides ---------------------------------------------------------------------------------
    def _sources(self, side: str) -> list[str]:
        return [d for d in DIRECTIONS if ENDS[d][0] == side]

    def _dests(self, side: str) -> list[str]:
        return [d for d in DIRECTIONS if ENDS[d][1] == side]

    async def _init_side(self, side: str) -> None:
        """Positions on a side that is (again) reachable: read what came after; groups; delivered ids."""
        bus = self.buses[side]
        if hasattr(bus, "ping"):
            await bus.ping()
        for d in self._sources(side):
            self._read_all[d] = True
        for d in self._sources(side):
            for topic in self.routes.streams(d):
                if topic not in self.since[d]:
                    last = await bus.last_id(topic)
                    # a state topic's newest message crosses again on start: one published while the router
                    # was down (kill -9) would otherwise never reach the far side (colli.mode, map.boundary)
                    self.since[d][topic] = _before(last) if topic in STATE_TOPICS else last
            for topic in self.routes.work(d):
                await bus.create_group(topic, GROUP)
        for d in self._dests(side):
            for topic in self.routes.work(d):
                for _, fields in await bus.tail_raw(topic, 200):
                    src = fields.get(SRC)
                    if fields.get(VIA) and src:
                        sid = parse_id(src.decode())
                        self.delivered[(d, topic)] = max(self.delivered.get((d, topic), (0, 0)), sid)
        for d in self._sources(side):     # what this router took but did not deliver before it stopped
            for topic in self.routes.work(d):
                for rid, fields in await bus.consume_raw(topic, GROUP, GROUP, count=100_000, pending=True):
                    self._take(d, topic, rid, fields, self.clock.now())

    def _side_failed(self, side: str, e: Exception, now: float) -> None:
        st = self.sides[side]
        if st.ok or st.down_since is None:
            st.down_since = now
            self.log.warning("router: the %s bus went away (%s); retrying with backoff", side, e)
        st.ok = st.ready = False
        st.failures += 1
        st.error = str(e)[:300]
        st.retry_at = now + st.backoff
        st.backoff = min(st.backoff * 2, 2.0)

    async def _ensure(self, side: str, now: float) -> bool:
        st = self.sides[side]
        if st.ok and st.ready:
            return True
        if now < st.retry_at:
            return False
        try:
            await self._init_side(side)
        except (BusError, OSError) as e:
            self._side_failed(side, e, now)
            return False
        if st.down_since is not None:
            st.reconnects += 1
            self.log.info("router: the %s bus is back after %.1f s", side, now - st.down_since)
        st.ok = st.ready = True
        st.error, st.down_since, st.backoff = "", None, 0.1
        return True

    # --- the link ------------------------------------------------------------------------------
    def _take(self, d: str, topic: str, rid: str, fields: dict, now: float) -> bool:
        """Offer one source entry to the link; False when it does not cross (ours, malformed, known)."""
        work = self.routes.policies[topic].kind == "work"
        src = ENDS[d][0]
        if fields.get(VIA):
            if work:
                self.acks[src].append((topic, rid))
            return False
        if not work and not self.sides[ENDS[d][1]].ok:
            self.unreachable += 1          # state for a side that is away would only be stale when it returns
            return False
        if work:
            if (d, topic, rid) in self.inflight:
                return False
            if parse_id(rid) <= self.delivered.get((d, topic), (0, 0)):
                self.duplicates += 1
                self.acks[src].append((topic, rid))
                return False
        data = fields.get(FIELD)
        try:     # the bus's own parse: an in-memory bus decodes each entry once for all its readers
            msg = self.buses[src].parse(topic, data)
        except (codec.CodecError, ValidationError, TypeError, ValueError) as e:
            self.rejected[topic] = self.rejected.get(topic, 0) + 1
            reason = str(e).splitlines()[0] if str(e) else type(e).__name__
            self.log.warning("router: not forwarding malformed %s %s: %s", topic, rid, reason)
            if work:
                self.acks[src].append((topic, rid))
            return False
        t_msg = getattr(msg, "t", None)
        if not isinstance(t_msg, (int, float)) or not math.isfinite(t_msg):
            t_msg = msg.get("t", now) if isinstance(msg, dict) else now
        if work:
            self.inflight.add((d, topic, rid))
        self.link.offer(d, topic, rid, data, float(t_msg), now)
        return True

    def _listen(self) -> None:
        """Hear the appends of the topics each direction reads on in-memory source buses (their `listeners`)."""
        if self.single:
            return
        for d in DIRECTIONS:
            bus = self.buses[ENDS[d][0]]
            if not isinstance(getattr(bus, "listeners", None), list):
                continue
            topics = frozenset((*self.routes.streams(d), *self.routes.work(d)))
            news: set[str] = set()
            cmd = d == "to_onboard"          # router.cmd is read off board, the source of to_onboard

            def heard(topic: str, topics=topics, news=news, cmd=cmd) -> None:
                if topic in topics:
                    news.add(topic)
                elif cmd and topic == CMD_TOPIC:
                    self._cmd_news = True

            bus.listeners.append(heard)
            self._news[d] = news

    async def _read(self, d: str, now: float) -> int:
        src = ENDS[d][0]
        bus = self.buses[src]
        n, batch, since, work = 0, self.settings.batch, self.since[d], self.routes.work(d)
        news = self._news[d]
        streams = since
        if news is not None:      # only the topics that got an entry since the last read: the same rows
            if self._read_all[d]:
                self._read_all[d] = False
            elif not news:
                return 0
            else:
                streams = {t: since[t] for t in news if t in since}
                work = [t for t in work if t in news]
            news.clear()
        if streams:
            rows = await bus.read_raw(streams, count=batch)
            if len(rows) >= batch:
                self._read_all[d] = True      # a topic may have more: every one is read again next time
            for topic, rid, fields in rows:
                since[topic] = rid
                n += 1
                self._take(d, topic, rid, fields, now)
        for topic in work:
            rows = await bus.consume_raw(topic, GROUP, GROUP, count=batch)
            if len(rows) >= batch:
                self._read_all[d] = True
            for rid, fields in rows:
                n += 1
                self._take(d, topic, rid, fields, now)
        return n

    async def _flush(self, side: str) -> int:
        """Publish what arrived for `side`, in order; acknowledge work on its source."""
        bus, box, n = self.buses[side], self.outbox[side], 0
        while box:
            p = box[0]
            key = (p.direction, p.topic)
            work = self.routes.policies[p.topic].kind == "work"
            if work and parse_id(p.src_id) <= self.delivered.get(key, (0, 0)):
                self.duplicates += 1
            else:
                await bus.publish_raw(p.topic, {FIELD: p.data, VIA: b"1", SRC: p.src_id.encode()})
                if work:
                    self.delivered[key] = parse_id(p.src_id)
            box.popleft()
            n += 1
            if work:
                self.inflight.discard((p.direction, p.topic, p.src_id))
                self.acks[ENDS[p.direction][0]].append((p.topic, p.src_id))
        return n

    async def _ack(self, side: str) -> None:
        pending, self.acks[side] = self.acks[side], []
        by_topic: dict[str, list[str]] = {}
        for topic, rid in pending:
            by_topic.setdefault(topic, []).append(rid)
        try:
            for topic, ids in by_topic.items():
                await self.buses[side].ack(topic, GROUP, *ids)
        except BusError:
            self.acks[side] = pending + self.acks[side]
            raise

    async def pump(self) -> int:
        """Read both sides, let the link decide, publish what arrived; the number of things done."""
        now = self.clock.now()
        if self.single:
            return 0
        n = 0
        for side in ("onboard", "offboard"):
            if await self._ensure(side, now):
                for d in self._sources(side):
                    try:
                        n += await self._read(d, now)
                    except BusError as e:
                        self._side_failed(side, e, now)
                        break
        for p in self.link.collect(now):
            self.outbox[ENDS[p.direction][1]].append(p)
        for side in ("onboard", "offboard"):
            if self.sides[side].ok and self.outbox[side]:
                try:
                    n += await self._flush(side)
                except BusError as e:
                    self._side_failed(side, e, now)
        for side in ("onboard", "offboard"):
            if self.sides[side].ok and self.acks[side]:
                try:
                    await self._ack(side)
                except BusError as e:
                    self._side_failed(side, e, now)
        if self.sides["offboard"].ok:
            try:
                n += await self._commands(now)
                await self._publish_link(self.clock.now())    # after the commands (an outage starts at its own now)
            except BusError as e:
                self._side_failed("offboard", e, now)
        return n

    # --- the operator's side: router.cmd in, router.link out (both off board, never across) -------
    async def _commands(self, now: float) -> int:
        """Obey the operator's link commands (router.cmd); a malformed or refused one is counted and logged."""
        bus = self.buses["offboard"]
        if self.cmd_since is None:
            self.cmd_since = await bus.last_id(CMD_TOPIC)     # commands from before the router started are old
        elif self._news["to_onboard"] is not None and not self._cmd_news:
            return 0                                           # an in-memory bus: no command since the last read
        self._cmd_news = False
        envs = await bus.read({CMD_TOPIC: self.cmd_since}, count=50)
        if len(envs) >= 50:
            self._cmd_news = True
        for e in envs:
            self.cmd_since = e.id
            if not e.ok:
                self.commands["refused"] += 1
                continue
            self._obey(e.msg)
        return len(envs)

    def _obey(self, cmd: LinkCommand) -> None:
        self.last_command = cmd.id
        if cmd.outage_s is not None and cmd.outage is not True:
            self.last_cmd_error = "outage_s: expected only with outage=true"
        else:
            params = {k: getattr(cmd, k) for k in ("bandwidth_bps", "latency_s", "jitter_s", "loss")
                      if getattr(cmd, k) is not None}
            try:
                if params:
                    self.configure(**params)
                self.last_cmd_error = ""
            except LinkError as e:
                self.last_cmd_error = str(e)[:300]
            if not self.last_cmd_error and cmd.outage is True:
                self.start_outage(cmd.outage_s)
            elif not self.last_cmd_error and cmd.outage is False:
                self.stop_outage()
        if self.last_cmd_error:
            self.commands["refused"] += 1
            self.log.warning("router: refused command %s: %s", cmd.id, self.last_cmd_error)
        else:
            self.commands["obeyed"] += 1
            self.log.info("router: command %s obeyed (%s)", cmd.id, cmd.model_dump(exclude_none=True,
                                                                                   exclude={"t", "seq", "source"}))
        self.last_link_t = -math.inf                          # the next look publishes the result

    def link_state(self, now: float) -> LinkState:
        """The link's figures as the router.link message."""
        f = self.link.figures(now)
        topics = [LinkTopic(direction=d, topic=t, kind=v["class_kind"], priority=v["priority"],
                            bytes_per_s=v["bytes_per_s"], msgs_per_s=v["msgs_per_s"], queue=v["queue"],
                            drops=sum(v["drops"].values()), delivered=v["delivered"], age_s=v["age_s"])
                  for d in DIRECTIONS for t, v in f["topics"][d].items()]
        down = f["down_until"]
        return LinkState(t=now, up=f["up"], down_until=down, bandwidth_bps=f["bandwidth_bps"],
                         latency_s=f["latency_s"], jitter_s=f["jitter_s"], loss=f["loss"],
                         utilisation=f["utilisation"], outages=f["outages"],
                         queue_to_offboard=f["queue"]["to_offboard"], queue_to_onboard=f["queue"]["to_onboard"],
                         sides={k: v.ok and v.ready for k, v in self.sides.items()}, topics=topics,
                         last_command=self.last_command, last_error=self.last_cmd_error, source=self.name)

    async def _publish_link(self, now: float) -> None:
        if now - self.last_link_t < self.settings.link_period_s:
            return
        self.last_link_t = now
        msg = self.link_state(now)
        msg.seq = self._seq[LINK_TOPIC] = self._seq.get(LINK_TOPIC, 0) + 1
        self.published[LINK_TOPIC] = self.published.get(LINK_TOPIC, 0) + 1
        await self.buses["offboard"].publish(LINK_TOPIC, msg, maxlen=100)

    # --- operator commands -------------------------------------------------------------------------
    def configure(self, **changes: float) -> LinkParams:
        """Change bandwidth, latency, jitter or loss now (LinkError on a bad value)."""
        return self.link.configure(**changes)

    def start_outage(self, duration: float | None = None) -> None:
        self.link.start_outage(self.clock.now(), duration)

    def stop_outage(self) -> None:
        self.link.stop_outage(self.clock.now())

    # --- running -----------------------------------------------------------------------------------
    async def setup(self) -> None:
        if self.single:
            self.log.info("router: one bus for both sides; nothing crosses")
            return
        now = self.clock.now()
        for side in ("onboard", "offboard"):
            await self._ensure(side, now)

    async def start(self) -> None:
        if self.running:
            return
        self._resolve_periods()
        await self.setup()
        self.started_at = self.clock.now()
        self._task = asyncio.create_task(self._loop(), name="router.pump")
        self._tasks.append(self._task)
        self.running = True
        self.log.info("router started: %d topics to off-board, %d to on-board", len(self.routes.topics["to_offboard"]),
                      len(self.routes.topics["to_onboard"]))

    async def _loop(self) -> None:
        while True:
            await self._call("pump", self.pump)
            me = asyncio.current_task()
            if me is not None and me.cancelling():   # a Redis call turned the cancel into a lost connection
                raise asyncio.CancelledError
            now = self.clock.now()
            await self.clock.sleep(max(0.0, min(self.settings.tick_s, self.link.next_event() - now)) or 1e-4)

    async def start_lockstep(self) -> None:
        await self.setup()
        self.started_at = self.clock.now()
        self.running = True

    def next_due(self) -> float:
        t = self.link.next_event()
        if any(self.outbox.values()) or any(self.acks.values()):
            t = min(t, self.clock.now() + self.settings.tick_s)
        for st in self.sides.values():
            if not st.ok and not self.single:
                t = min(t, max(st.retry_at, self.clock.now()))
        return t

    async def step(self) -> int:
        return await self.pump()

    def lockstep_watch(self) -> list[tuple[Bus, str]]:
        """(bus, topic) this node reads: the lockstep runner steps it when one of them gets an entry."""
        watch = [(self.buses[ENDS[d][0]], t) for d in DIRECTIONS
                 for t in (*self.routes.streams(d), *self.routes.work(d))]
        return watch if self.single else watch + [(self.buses["offboard"], CMD_TOPIC)]   # the operator's commands

    async def teardown(self) -> None:
        for b in self.owned:
            await b.close()

    # --- status --------------------------------------------------------------------------------------
    def figures(self) -> dict:
        now = self.clock.now()
        return {"single_bus": self.single, "sides": {k: v.as_dict() for k, v in self.sides.items()},
                "link": self.link_figures(now), "rejected_messages": dict(self.rejected),
                "duplicates_skipped": self.duplicates, "skipped_side_away": self.unreachable,
                "waiting_for_side": {k: len(v) for k, v in self.outbox.items()},
                "commands": dict(self.commands), "last_command": self.last_command,
                "last_command_error": self.last_cmd_error}

    def link_figures(self, now: float | None = None) -> dict:
        return self.link.figures(self.clock.now() if now is None else now)

    def report(self) -> dict:
        r = super().report()
        f = self.link.figures(self.clock.now())
        r["link"] = {d: {t: {"delivered": v["delivered"], "bytes": v["bytes"], "drops": v["drops"]}
                         for t, v in f["topics"][d].items()} for d in DIRECTIONS}
        return r


def _before(entry_id: str) -> str:
    """The stream id just before `entry_id` (reading after it yields that entry again)."""
    ms, seq = parse_id(entry_id)
    if seq > 0:
        return f"{ms}-{seq - 1}"
    return f"{ms - 1}-18446744073709551615" if ms > 0 else "0-0"


def make_node(bus: Bus, clock: Clock, settings: Any = None, offboard: Bus | None = None) -> RouterNode:
    """The router on `bus` (on-board) and `offboard`; as a service, the far bus is connected here."""
    s = settings or RouterSettings()
    if offboard is None and s.onboard_redis != s.offboard_redis:
        from shared.bus import RedisBus

        home = bus
        other = RedisBus(s.onboard_redis if s.side == "offboard" else s.offboard_redis, maxlen=s.stream_maxlen)
        on, off = (other, home) if s.side == "offboard" else (home, other)
        node = RouterNode(on, clock, s, offboard=off)
        node.owned.append(other)
        return node
    return RouterNode(bus, clock, s, offboard=offboard)


__all__ = ["RouterNode", "RouterSettings", "make_node", "LinkError"]
