"""The request queue of the task control (§5.2): pure data, no I/O, no clock (times are passed in).

"Requests of multiple users for the same exhibits are accommodated in parallel, so that the exhibit is
visited only once. Thus, the length of the queue is limited by the number of different exhibits."
Each request keeps the state of each of its items: pending, scheduled, visiting, explained, or skipped
with a reason. One visit of an item is credited to every request that asked for it; cancelling a request
drops its items unless someone else also asked for them. A request id or idempotency key seen before
is not queued twice; a new request id repeated under a known idempotency key (a retry whose first answer
was lost, e.g. web_position restarted in between) becomes an alias of the first request, so that the id the
client holds finds that request. The operator's pause (a battery change, §6) holds the queue: nothing of
it is lost or started, and a new request is refused with the pause's reason (kept as a failed record, its
items skipped with that reason, so that its client learns why); `release` serves the kept queue again. The
whole queue, aliases and the pause included, round-trips through `snapshot`/`restore` (the journal).
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Literal

ItemState = Literal["pending", "scheduled", "visiting", "explained", "skipped", "cancelled"]
OPEN = ("pending", "scheduled", "visiting")
_ORDER = {"pending": 0, "scheduled": 1, "visiting": 2}


@dataclass
class Record:
    """One visitor's request: who, from where, and the state of each item (by place key)."""
    id: str
    user: str
    origin: str
    t: float
    items: dict[str, str] = field(default_factory=dict)        # key -> state
    reasons: dict[str, str] = field(default_factory=dict)      # key -> why skipped
    done_t: dict[str, float] = field(default_factory=dict)     # key -> when explained / skipped
    idempotency_key: str = ""
    cancelled: bool = False

    @property
    def open(self) -> bool:
        return not self.cancelled and any(s in OPEN for s in self.items.values())

    def as_dict(self) -> dict:
        return {"id": self.id, "user": self.user, "origin": self.origin, "t": self.t, "items": dict(self.items),
                "reasons": dict(self.reasons), "done_t": dict(self.done_t),
                "idempotency_key": self.idempotency_key, "cancelled": self.cancelled}

    @classmethod
    def from_dict(cls, d: dict) -> Record:
        return cls(id=d["id"], user=d["user"], origin=d["origin"], t=float(d["t"]), items=dict(d["items"]),
                   reasons=dict(d.get("reasons", {})), done_t=dict(d.get("done_t", {})),
                   idempotency_key=d.get("idempotency_key", ""), cancelled=bool(d.get("cancelled", False)))


@dataclass(frozen=True)
class Added:
    record: Record
    duplicate: bool            # the id or idempotency key was seen before: nothing was queued
    merged: tuple[str, ...]    # items somebody else had asked for already (one visit for all)
    refused: str = ""          # non-empty: the queue is held (an operator's pause) and this is why


class Queue:
    """Pending items and who asked for them; bounded by the distinct items plus `history` closed requests."""

    def __init__(self, history: int = 500) -> None:
        self.records: OrderedDict[str, Record] = OrderedDict()
        self.by_key: dict[str, str] = {}          # idempotency key -> request id
        self.aliases: OrderedDict[str, str] = OrderedDict()   # deduplicated request id -> the first one's id
        self.history = history
        self.held = ""                            # why the operator paused the queue ("" serving)

    # --- changes ---------------------------------------------------------------------------------
    def add(self, request_id: str, user: str, keys: list[str], origin: str, t: float,
            idempotency_key: str = "") -> Added:
        first = self.resolve(request_id) or self.records.get(self.by_key.get(idempotency_key, ""))
        if first is not None:
            if first.id != request_id and request_id not in self.aliases:
                self.aliases[request_id] = first.id       # journalled: the client may hold this id only
            return Added(first, True, ())
        if self.held:
            # refused, but recorded: its client finds it failed with the reason (as a skipped item's)
            rec = Record(request_id, user, origin, t, {k: "skipped" for k in dict.fromkeys(keys)})
            rec.reasons = dict.fromkeys(rec.items, self.held)
            rec.done_t = dict.fromkeys(rec.items, t)
            self.records[request_id] = rec     # without its idempotency key: a retry after the resume is queued
            self._trim()
            return Added(rec, False, (), refused=self.held)
        rec = Record(request_id, user, origin, t, {k: "pending" for k in dict.fromkeys(keys)},
                     idempotency_key=idempotency_key)
        states = self._open_states(rec.items)
        # An item being visited right now is credited to the newcomer too.
        for k in rec.items:
            st = states.get(k)
            if st in ("scheduled", "visiting"):
                rec.items[k] = st
        self.records[request_id] = rec
        if idempotency_key:
            self.by_key[idempotency_key] = request_id
        self._trim()
        return Added(rec, False, tuple(k for k in rec.items if k in states))

    def hold(self, reason: str) -> None:
        """The operator's pause (§6: a battery change): the queue is kept, new requests are refused."""
        self.held = reason or "paused by the operator"

    def release(self) -> None:
        """The pause is over: the kept queue is served again."""
        self.held = ""

    def cancel(self, request_id: str, t: float) -> list[str]:
        """Withdraw a request; returns the items nobody else wants any more (they leave the queue)."""
        rec = self.records.get(request_id)
        if rec is None or rec.cancelled:
            return []
        rec.cancelled = True
        dropped = []
        for k, st in rec.items.items():
            if st in OPEN:
                rec.items[k] = "cancelled"
                rec.done_t[k] = t
                if not self.wanted(k):
                    dropped.append(k)
        return dropped

    def mark(self, key: str, state: ItemState, t: float, reason: str = "") -> list[str]:
        """Set the state of an item in every open request that asked for it; returns those requests' ids."""
        ids = []
        for rec in self.records.values():
            if rec.cancelled or rec.items.get(key) not in OPEN:
                continue
            rec.items[key] = state
            if state in ("explained", "skipped"):
                rec.done_t[key] = t
            if reason:
                rec.reasons[key] = reason
            ids.append(rec.id)
        return ids

    def _open_states(self, keys) -> dict[str, str]:
        """The most advanced open state of each of `keys` that some open request has (one pass)."""
        best: dict[str, str] = {}
        for r in self.records.values():
            if r.cancelled:
                continue
            for k, st in r.items.items():
                if st in _ORDER and k in keys and _ORDER[st] > _ORDER.get(best.get(k, ""), -1):
                    best[k] = st
        return best

    def _trim(self) -> None:
        if len(self.records) <= self.history:
            return                      # fewer records than the history kept: nothing to drop
        closed = [rid for rid, r in self.records.items() if not r.open]
        for rid in closed[: max(0, len(closed) - self.history)]:
            rec = self.records.pop(rid)
            self.by_key.pop(rec.idempotency_key, None)
        if len(self.aliases) > self.history:
            for a in [a for a, rid in self.aliases.items() if rid not in self.records]:
                del self.aliases[a]

    # --- views -----------------------------------------------------------------------------------
    def wanted(self, key: str) -> bool:
        return any(not r.cancelled and r.items.get(key) in OPEN for r in self.records.values())

    def state_of(self, key: str) -> str | None:
        """The most advanced open state of an item over the requests that have it open."""
        return self._open_states((key,)).get(key)

    def pending(self) -> list[str]:
        """The distinct items still to visit, oldest request first."""
        out: dict[str, None] = {}
        for r in self.records.values():
            if r.cancelled:
                continue
            for k, st in r.items.items():
                if st in OPEN:
                    out.setdefault(k, None)
        return list(out)

    def who(self, key: str) -> tuple[list[str], list[str]]:
        """Users and request ids waiting for an item."""
        users, ids = [], []
        for r in self.records.values():
            if not r.cancelled and r.items.get(key) in OPEN:
                ids.append(r.id)
                if r.user and r.user not in users:
                    users.append(r.user)
        return users, ids

    def origins(self, key: str) -> set[str]:
        return {r.origin for r in self.records.values() if not r.cancelled and r.items.get(key) in OPEN}

    def open_requests(self) -> list[Record]:
        return [r for r in self.records.values() if r.open]

    def get(self, request_id: str) -> Record | None:
        return self.records.get(request_id)

    def resolve(self, request_id: str) -> Record | None:
        """The request with this id, or the first one it was deduplicated onto (an alias)."""
        return self.records.get(request_id) or self.records.get(self.aliases.get(request_id, ""))

    # --- the journal -----------------------------------------------------------------------------
    def snapshot(self) -> dict:
        return {"records": [r.as_dict() for r in self.records.values()], "aliases": dict(self.aliases),
                "held": self.held}

    @classmethod
    def restore(cls, snap: dict, history: int = 500) -> Queue:
        q = cls(history)
        for d in snap.get("records", []):
            rec = Record.from_dict(d)
            q.records[rec.id] = rec
            if rec.idempotency_key:
                q.by_key[rec.idempotency_key] = rec.id
        q.aliases.update({str(a): str(rid) for a, rid in snap.get("aliases", {}).items() if rid in q.records})
        q.held = str(snap.get("held", ""))
        return q
