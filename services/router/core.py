"""The radio link between the on-board and the off-board computers (§2, Table 1 `router`), emulated.

Pure: packets (the real encoded bytes of each message) in, deliveries out, time given by the caller.
One shared channel of `bandwidth_bps` (the radio Ethernet is one medium for both directions) sends one
frame (`mtu_bytes`) at a time, each next frame chosen by priority again; a message then travels
`latency_s` plus up to `jitter_s`. A message is lost with probability `loss`, or when an outage
(scheduled, random with a seed, or commanded) overlaps its sending. What waits is chosen by priority
class (safety and pose first, images last), oldest first within a class. Per-topic policy decides
what waits at all:
  * state    only the newest message waits (nothing stale floods through when the link returns);
  * scan     like state, and while the link is saturated or down only every `decimate`-th is taken;
  * diagnostic like state, and at most one per `min_interval_s` crosses (big payloads, decimated);
  * reliable in order, nothing dropped by policy (at most `max_queue` wait: the oldest go first);
  * work     in order, never dropped: a lost packet is sent again; exactly once (the router acks the
             source's consumer group only after delivery, and skips what the far side already has).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

Kind = Literal["state", "scan", "diagnostic", "reliable", "work"]
KINDS: tuple[str, ...] = ("state", "scan", "diagnostic", "reliable", "work")
DIRECTIONS: tuple[str, ...] = ("to_offboard", "to_onboard")
ENDS = {"to_offboard": ("onboard", "offboard"), "to_onboard": ("offboard", "onboard")}
WINDOW_S = 5.0                     # figures (bytes/s, msgs/s, utilisation) over the last WINDOW_S


class LinkError(ValueError):
    """A link parameter or policy that cannot be used; names the field."""


@dataclass(frozen=True)
class TopicPolicy:
    """How one topic crosses the link: its kind, its priority class (0 first) and its decimation."""

    kind: Kind = "state"
    priority: int = 3
    decimate: int = 4              # scan: every n-th while saturated or down
    min_interval_s: float = 1.0    # diagnostic: at most one per interval
    max_queue: int = 1000          # reliable: at most this many wait


# The classes named in compose/museum.toml's [link.classes] (§2: safety and pose first, images last).
CLASSES: dict[str, TopicPolicy] = {
    "safety": TopicPolicy("state", 0),
    "pose": TopicPolicy("state", 1),
    "plan": TopicPolicy("state", 2),
    "command": TopicPolicy("reliable", 2),
    "work": TopicPolicy("work", 2),
    "status": TopicPolicy("state", 3),
    "scan": TopicPolicy("scan", 4),
    "labels": TopicPolicy("scan", 5),          # derived per-scan data (beam labels): after the scans
    "diagnostic": TopicPolicy("diagnostic", 6),
    "image": TopicPolicy("reliable", 7, max_queue=8),   # frames of one pair in order; the oldest go first
}
FIFO = TopicPolicy("reliable", 0, max_queue=10**9)   # the baseline: one queue, first come first served


@dataclass(frozen=True)
class LinkParams:
    """The radio link's figures (§2); bandwidth in bit/s, times in s."""

    bandwidth_bps: float = 2e6
    latency_s: float = 0.02
    jitter_s: float = 0.0
    loss: float = 0.0
    overhead_bytes: int = 64       # framing per message (radio, IP, TCP, stream entry)
    mtu_bytes: int = 1500          # messages go in frames of this size: a big one does not block the rest
    saturated_s: float = 0.05      # waiting send time above which the link counts as saturated
    outages: tuple[tuple[float, float], ...] = ()   # scheduled (start, end), clock time
    outage_rate_per_h: float = 0.0                   # random outages, Poisson, seeded
    outage_mean_s: float = 10.0

    def __post_init__(self) -> None:
        checks = (("bandwidth_bps", 1e3 <= self.bandwidth_bps <= 1e10, "1e3..1e10 bit/s"),
                  ("latency_s", 0 <= self.latency_s <= 60, "0..60 s"),
                  ("jitter_s", 0 <= self.jitter_s <= 60, "0..60 s"),
                  ("loss", 0 <= self.loss <= 0.99, "0..0.99"),
                  ("overhead_bytes", 0 <= self.overhead_bytes <= 10_000, "0..10000"),
                  ("mtu_bytes", 64 <= self.mtu_bytes <= 1_000_000, "64..1000000"),
                  ("saturated_s", 0 < self.saturated_s <= 60, "0..60 s"),
                  ("outage_rate_per_h", 0 <= self.outage_rate_per_h <= 3600, "0..3600 per hour"),
                  ("outage_mean_s", 0 < self.outage_mean_s <= 3600, "0..3600 s"))
        for name, ok, expected in checks:
            if not ok:
                raise LinkError(f"{name}: expected {expected}, got {getattr(self, name)!r}")
        for a, b in self.outages:
            if not (math.isfinite(a) and b > a):
                raise LinkError(f"outages: expected (start, end) with end > start, got {(a, b)!r}")


@dataclass
class Packet:
    direction: str
    topic: str
    src_id: str
    data: bytes
    t_msg: float                   # when the message's data was produced (its `t`)
    t_offer: float
    order: int
    arrive_at: float = math.inf
    sent: int = 0                  # bytes of it already sent (frames)


@dataclass
class TopicFigures:
    offered: int = 0
    delivered: int = 0
    bytes_delivered: int = 0
    superseded: int = 0            # a newer message replaced it while it waited (state topics)
    decimated: int = 0
    lost: int = 0                  # radio loss or an outage while it was being sent
    overflow: int = 0
    resent: int = 0                # work packets sent again after a loss
    last_age_s: float | None = None
    recent: deque = field(default_factory=deque)   # (delivered at, bytes)
    last_offer: float = -math.inf
    taken: int = 0

    def as_dict(self, now: float, depth: int) -> dict:
        while self.recent and self.recent[0][0] < now - WINDOW_S:
            self.recent.popleft()
        span = WINDOW_S
        return {"offered": self.offered, "delivered": self.delivered, "bytes": self.bytes_delivered,
                "bytes_per_s": round(sum(b for _, b in self.recent) / span, 1),
                "msgs_per_s": round(len(self.recent) / span, 2), "queue": depth,
                "drops": {"superseded": self.superseded, "decimated": self.decimated, "lost": self.lost,
                          "overflow": self.overflow},
                "resent": self.resent,
                "age_s": None if self.last_age_s is None else round(self.last_age_s, 4)}


class RadioLink:
    """The emulated link: `offer` packets, `advance` the clock, collect what arrived."""

    def __init__(self, params: LinkParams | None = None, policies: Mapping[str, TopicPolicy] | None = None,
                 default: TopicPolicy = CLASSES["status"], seed: int = 0, start: float = 0.0) -> None:
        self.params = params or LinkParams()
        self.policies = dict(policies or {})
        self.default = default
        self.rng = np.random.default_rng(seed)
        self.t = start                   # the channel's own time: everything before it is decided
        self.t0 = start
        self.queues: dict[tuple[str, str], deque[Packet]] = {}
        self.figs: dict[tuple[str, str], TopicFigures] = {}
        self.sending: Packet | None = None
        self.send_start = 0.0
        self.send_done = math.inf
        self._frame = 0
        self.flight: list[Packet] = []
        self.arrived: list[Packet] = []
        self._last_arrival: dict[tuple[str, str], float] = {}
        self._order = 0
        self.busy_s = 0.0
        self._busy_recent: deque = deque()   # (end, seconds)
        self.commanded: list[list[float]] = []           # [start, end]; end inf while it lasts
        self._randoms: list[list[float]] = []             # random outages [start, end] drawn so far
        self.outage_count = 0

    # --- configuration ---------------------------------------------------------------------------
    def policy(self, topic: str) -> TopicPolicy:
        return self.policies.get(topic, self.default)

    def configure(self, **changes: float) -> LinkParams:
        """Change bandwidth, latency, jitter or loss from now on (LinkError on a bad value)."""
        p = self.params
        self.params = LinkParams(**{**p.__dict__, **changes})
        return self.params

    def start_outage(self, now: float, duration: float | None = None) -> None:
        """The link goes down now (for `duration` s, or until `stop_outage`)."""
        self.stop_outage(now)
        self.commanded.append([now, math.inf if duration is None else now + duration])
        self.outage_count += 1

    def stop_outage(self, now: float) -> None:
        for o in self.commanded:
            if o[1] > now:
                o[1] = max(o[0], now)

    # --- outages ----------------------------------------------------------------------------------
    def _random_outages(self, t: float) -> list[list[float]]:
        """The random outages drawn so far, drawn on until one starts after t (older ones forgotten)."""
        rate = self.params.outage_rate_per_h / 3600.0
        if rate <= 0:
            return []
        r = self._randoms
        if not r:
            r.append(self._draw(self.t0, rate))
        while r[-1][0] <= t:
            r.append(self._draw(r[-1][1], rate))
            self.outage_count += 1
        while len(r) > 1 and r[0][1] < self.t - 60.0:
            r.pop(0)
        return r

    def _draw(self, after: float, rate: float) -> list[float]:
        start = after + float(self.rng.exponential(1.0 / rate))
        return [start, start + float(self.rng.exponential(self.params.outage_mean_s))]

    def _intervals(self, t: float) -> Iterable[tuple[float, float]]:
        yield from self.params.outages
        yield from ((a, b) for a, b in self.commanded)
        yield from ((a, b) for a, b in self._random_outages(t))

    def _no_outages(self) -> bool:
        """No outage at all, scheduled, commanded or random (the common case: the generators are not worth
        starting). Commanded outages over a minute before the channel's time and the latest send's start are
        forgotten: every instant asked about lies after those two."""
        c = self.commanded
        if c:
            old = min(self.t, self.send_start) - 60.0
            if c[0][1] < old:
                self.commanded = c = [o for o in c if o[1] >= old]
        return not c and not self.params.outages and not self.params.outage_rate_per_h > 0

    def down_until(self, t: float) -> float | None:
        """If the link is down at t: when it comes back (inf: not known yet); else None."""
        if self._no_outages():
            return None
        end, probe = None, t
        while True:                   # back-to-back outages count as one
            hit = max((b for a, b in self._intervals(probe) if a <= probe < b), default=None)
            if hit is None or hit == math.inf:
                return end if hit is None else hit
            end = probe = hit

    def _cut(self, a: float, b: float) -> bool:
        """Did an outage overlap the sending interval [a, b]?"""
        return False if self._no_outages() else any(s < b and e > a for s, e in self._intervals(a))

    def is_up(self, now: float) -> bool:
        return self.down_until(now) is None

    # --- the queues ---------------------------------------------------------------------------------
    def _fig(self, key: tuple[str, str]) -> TopicFigures:
        f = self.figs.get(key)
        if f is None:
            f = self.figs[key] = TopicFigures()
        return f

    def waiting_s(self, priority: int | None = None) -> float:
        """Send time of what waits (of this priority class or more urgent ones), s."""
        n = sum(self._wire(p) - p.sent for (_, topic), q in self.queues.items()
                if priority is None or self.policy(topic).priority <= priority for p in q)
        return n * 8.0 / self.params.bandwidth_bps

    def saturated(self, now: float, priority: int | None = None) -> bool:
        """Down, or more than `saturated_s` of sending waits ahead of a message of this class."""
        return not self.is_up(now) or self.waiting_s(priority) > self.params.saturated_s

    def offer(self, direction: str, topic: str, src_id: str, data: bytes, t_msg: float, now: float) -> bool:
        """A message to cross; False when the policy does not let it wait (it is counted)."""
        if direction not in ENDS:
            raise LinkError(f"direction: expected one of {DIRECTIONS}, got {direction!r}")
        self.advance(now)
        key = (direction, topic)
        pol = self.policy(topic)
        fig = self._fig(key)
        fig.offered += 1
        q = self.queues.setdefault(key, deque())
        if pol.kind == "diagnostic":
            if now - fig.last_offer < pol.min_interval_s:
                fig.decimated += 1
                return False
            fig.last_offer = now
        if pol.kind == "scan" and self.saturated(now, pol.priority):
            fig.taken += 1
            if fig.taken % pol.decimate != 1 % pol.decimate:
                fig.decimated += 1
                return False
        if pol.kind in ("state", "scan", "diagnostic") and q:
            begun = [x for x in q if x.sent > 0]     # a message half sent is finished, not starved
            fig.superseded += len(q) - len(begun)
            q.clear()
            q.extend(begun)
        if pol.kind == "reliable" and len(q) >= pol.max_queue:
            q.popleft()
            fig.overflow += 1
        self._order += 1
        q.append(Packet(direction, topic, src_id, data, t_msg, now, self._order))
        self.advance(now)
        return True

    def _next_packet(self) -> Packet | None:
        best_key, best = None, None
        for key, q in self.queues.items():
            if q:
                rank = (self.policy(key[1]).priority, q[0].order)
                if best is None or rank < best:
                    best_key, best = key, rank
        return None if best_key is None else self.queues[best_key].popleft()

    def _wire(self, p: Packet) -> int:
        return len(p.data) + self.params.overhead_bytes

    # --- time ------------------------------------------------------------------------------------------
    def advance(self, now: float) -> None:
        """Decide everything up to `now`: sends that end, sends that start, packets that arrive."""
        while True:
            if self.sending is not None:
                if self.send_done > now:
                    break
                self._finish(self.send_done)
                continue
            if not any(self.queues.values()):
                self.t = max(self.t, now)
                break
            back = self.down_until(self.t)
            if back is not None:
                if back > now:
                    self.t = max(self.t, now)
                    break
                self.t = back
                continue
            p = self._next_packet()
            self._frame = min(self.params.mtu_bytes, self._wire(p) - p.sent)
            self.sending, self.send_start = p, self.t
            self.send_done = self.t + self._frame * 8.0 / self.params.bandwidth_bps
        keep = []
        for p in self.flight:
            (self.arrived if p.arrive_at <= now else keep).append(p)
        self.flight = keep

    def _finish(self, t: float) -> None:
        p, self.sending = self.sending, None
        tx = t - self.send_start
        self.busy_s += tx
        self._busy_recent.append((t, tx))
        self.t = t
        self.send_done = math.inf
        key = (p.direction, p.topic)
        fig = self._fig(key)
        p.sent += self._frame
        cut = self._cut(self.send_start, t)
        if not cut and p.sent < self._wire(p):      # more frames: the next frame is chosen by priority again
            self.queues.setdefault(key, deque()).appendleft(p)
            return
        if cut or (self.params.loss > 0 and self.rng.random() < self.params.loss):
            if self.policy(p.topic).kind == "work":     # sent again, first of its queue: order kept
                fig.resent += 1
                p.sent = 0
                self.queues.setdefault(key, deque()).appendleft(p)
            else:
                fig.lost += 1
            return
        jitter = float(self.rng.uniform(0, self.params.jitter_s)) if self.params.jitter_s > 0 else 0.0
        # one topic's messages arrive in the order they were sent (one stream, one connection)
        p.arrive_at = max(t + self.params.latency_s + jitter, self._last_arrival.get(key, -math.inf))
        self._last_arrival[key] = p.arrive_at
        self.flight.append(p)

    def collect(self, now: float) -> list[Packet]:
        """What has arrived by `now`, in arrival order; each packet once."""
        self.advance(now)
        out = sorted(self.arrived, key=lambda p: (p.arrive_at, p.order))
        self.arrived = []
        for p in out:
            fig = self._fig((p.direction, p.topic))
            fig.delivered += 1
            fig.bytes_delivered += len(p.data)
            fig.last_age_s = p.arrive_at - p.t_msg
            fig.recent.append((p.arrive_at, len(p.data)))
        return out

    def next_event(self) -> float:
        """The next instant something arrives or may (inf if none): the earliest packet in flight, the end
        of the message being sent (its remaining frames, then the latency), or the link's return while
        something waits. Frames in between need no instant of their own: `advance` decides them."""
        if self.arrived:
            return self.t
        t = min((p.arrive_at for p in self.flight), default=math.inf)
        if self.sending is not None:
            rest = self._wire(self.sending) - self.sending.sent - self._frame
            t = min(t, self.send_done + rest * 8.0 / self.params.bandwidth_bps + self.params.latency_s)
        elif any(self.queues.values()):
            back = self.down_until(self.t)
            t = min(t, self.t if back is None else back)
        return t

    # --- figures ---------------------------------------------------------------------------------------
    def depth(self, direction: str | None = None) -> int:
        return sum(len(q) for (d, _), q in self.queues.items() if direction in (None, d))

    def utilisation(self, now: float) -> float:
        """Share of the last WINDOW_S the channel was sending."""
        while self._busy_recent and self._busy_recent[0][0] < now - WINDOW_S:
            self._busy_recent.popleft()
        span = min(WINDOW_S, max(now - self.t0, 1e-9))
        return min(1.0, sum(s for _, s in self._busy_recent) / span)

    def figures(self, now: float) -> dict:
        back = self.down_until(now)
        p = self.params
        topics: dict[str, dict] = {d: {} for d in DIRECTIONS}
        for (d, topic), f in sorted(self.figs.items()):
            topics[d][topic] = {"class_kind": self.policy(topic).kind, "priority": self.policy(topic).priority,
                                **f.as_dict(now, len(self.queues.get((d, topic), ())))}
        return {"up": back is None, "down_until": None if back is None or back == math.inf else back,
                "bandwidth_bps": p.bandwidth_bps, "latency_s": p.latency_s, "jitter_s": p.jitter_s,
                "loss": p.loss, "utilisation": round(self.utilisation(now), 4),
                "busy_s": round(self.busy_s, 4), "waiting_s": round(self.waiting_s(), 4),
                "queue": {d: self.depth(d) for d in DIRECTIONS}, "outages": self.outage_count,
                "topics": topics}
