"""The message bus (the paper's tcxServer, DESIGN §4–5): one protocol, two transports.

Topics are append-only streams of messages; a reader asks for what came after the last id it saw,
or for the latest. Work queues are streams read through consumer groups: a message stays pending
until acknowledged, so a consumer that restarts under the same name gets it again. `RedisBus` runs on
Redis streams; `InMemoryBus` is deterministic and in-process, for `rhino simulate` and unit tests.
A message that cannot be decoded or does not fit its topic's schema is logged and skipped (and, on a
work queue, moved to `<queue>.dead` and acknowledged so it is neither lost nor redelivered forever).
"""

from __future__ import annotations

import asyncio
import bisect
import logging
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

from pydantic import BaseModel, ValidationError

from shared import codec
from shared.messages import schema_for

log = logging.getLogger("rhino.bus")

NEW = "$"        # read only what arrives after the call
START = "0-0"    # read from the first message still in the stream
FIELD = b"d"


@dataclass(frozen=True)
class Envelope:
    """One stream entry. `ok` is False for a malformed entry: it was logged and carries no message,
    but `read` still returns it so that a reader's position moves past it."""

    topic: str
    id: str
    msg: Any
    ok: bool = True


class BusError(RuntimeError):
    """The transport failed (connection lost, server gone)."""


def cancelling() -> bool:
    """Whether the running task has been asked to stop (Task.cancel), even if a library swallowed the
    CancelledError on the way: redis-py turns a cancel that lands mid-command into a lost connection."""
    task = asyncio.current_task()
    return task is not None and task.cancelling() > 0


def parse_id(i: str) -> tuple[int, int]:
    a, _, b = i.partition("-")
    return int(a), int(b or 0)


_IDS: dict[str, tuple[int, int]] = {}


def id_key(i: str) -> tuple[int, int]:
    """parse_id through a small cache: the lockstep runner asks for the same few ids again and again."""
    k = _IDS.get(i)
    if k is None:
        if len(_IDS) > 100_000:
            _IDS.clear()
        k = _IDS[i] = parse_id(i)
    return k


def _encode(topic: str, msg: Any) -> bytes:
    schema = schema_for(topic)
    if schema is not None and not isinstance(msg, schema):
        if isinstance(msg, BaseModel):
            raise TypeError(f"topic {topic} carries {schema.__name__}, not {type(msg).__name__}")
        msg = schema.model_validate(msg)
    return codec.encode(msg)


@runtime_checkable
class Bus(Protocol):
    malformed: int

    async def publish(self, topic: str, msg: Any, maxlen: int | None = None) -> str: ...
    async def publish_many(self, topic: str, msgs: list[Any], maxlen: int | None = None) -> list[str]: ...
    async def publish_raw(self, topic: str, fields: Mapping[bytes, bytes]) -> str: ...
    async def latest(self, topic: str) -> Envelope | None: ...
    async def last_id(self, topic: str) -> str: ...
    async def read(self, streams: Mapping[str, str], count: int | None = None,
                   block: float | None = None) -> list[Envelope]: ...
    async def create_group(self, queue: str, group: str, start: str = START) -> None: ...
    async def enqueue(self, queue: str, msg: Any) -> str: ...
    async def consume(self, queue: str, group: str, consumer: str, count: int = 10,
                      block: float | None = None) -> list[Envelope]: ...
    async def ack(self, queue: str, group: str, *ids: str) -> int: ...
    async def pending(self, queue: str, group: str) -> int: ...
    async def claim_stale(self, queue: str, group: str, consumer: str, min_idle: float,
                          count: int = 10) -> list[Envelope]: ...
    async def read_raw(self, streams: Mapping[str, str], count: int | None = None) -> list[tuple[str, str, dict]]: ...
    async def consume_raw(self, queue: str, group: str, consumer: str, count: int = 10,
                          pending: bool = False) -> list[tuple[str, dict]]: ...
    async def tail_raw(self, topic: str, count: int) -> list[tuple[str, dict]]: ...
    async def trim(self, topic: str, maxlen: int) -> int: ...
    async def length(self, topic: str) -> int: ...
    async def delete(self, *topics: str) -> None: ...
    async def close(self) -> None: ...


class _Decoding:
    """Decoding and skipping shared by both transports."""

    malformed: int = 0

    def parse(self, topic: str, data: bytes) -> Any:
        """The message in an entry's bytes, validated against the topic's schema (raises CodecError,
        ValidationError or TypeError when it is not one)."""
        obj = codec.decode(data)
        schema = schema_for(topic)
        return schema.model_validate(obj) if schema is not None else obj

    def _decode(self, topic: str, entry_id: str, fields: Mapping[bytes, bytes]) -> Envelope | None:
        try:
            msg = self.parse(topic, fields[FIELD])
        except (KeyError, codec.CodecError, ValidationError, TypeError) as e:
            self.malformed += 1
            reason = str(e).splitlines()[0] if str(e) else type(e).__name__
            log.warning("skipping malformed message %s on %s: %s", entry_id, topic, reason)
            return None
        return Envelope(topic, entry_id, msg)


# --- in-memory -------------------------------------------------------------------------------------

class _Group:
    def __init__(self, last: tuple[int, int]) -> None:
        self.last = last
        self.pending: dict[tuple[int, int], tuple[str, float]] = {}  # id -> (consumer, delivered at)


# Messages decoded by in-memory buses, by (topic, bytes): each entry is decoded and validated once, however
# many nodes read it (and once more on the far side of the router, which forwards the same bytes). Readers
# share the message: its arrays are read-only (shared.codec). Bounded; oldest first out.
_PARSED: dict[tuple[str, bytes], Any] = {}
PARSED_MAX = 4096


class InMemoryBus(_Decoding):
    """A deterministic in-process bus with the same semantics as RedisBus."""

    def parse(self, topic: str, data: bytes) -> Any:
        """As _Decoding.parse, once per distinct entry: every reader gets the same (read-only) message."""
        key = (topic, data)
        try:
            return _PARSED[key]
        except KeyError:
            pass
        except TypeError:       # unhashable bytes (a malformed entry): no caching
            return super().parse(topic, data)
        msg = super().parse(topic, data)
        if len(_PARSED) >= PARSED_MAX:
            del _PARSED[next(iter(_PARSED))]
        _PARSED[key] = msg
        return msg

    def __init__(self, maxlen: int = 2000, clock: Any = None) -> None:
        self.maxlen = maxlen
        self.clock = clock
        self.malformed = 0
        self._streams: dict[str, list[tuple[tuple[int, int], dict[bytes, bytes]]]] = {}
        self._last: dict[str, str] = {}     # the id of each topic's newest append: a reader there has nothing new
        self._groups: dict[tuple[str, str], _Group] = {}
        self._counter = 0
        self._cond: asyncio.Condition | None = None
        self._waiters = 0
        self.listeners: list[Any] = []      # called with the topic of every append (the lockstep runner's wake-up)

    def _now(self) -> float:
        return self.clock.now() if self.clock is not None else 0.0

    def _condition(self) -> asyncio.Condition:
        if self._cond is None:
            self._cond = asyncio.Condition()
        return self._cond

    async def _wait(self, ready, timeout: float) -> bool:
        cond = self._condition()
        self._waiters += 1
        try:
            async with cond:
                await asyncio.wait_for(cond.wait_for(ready), timeout=timeout)
            return True
        except TimeoutError:
            return False
        finally:
            self._waiters -= 1

    async def _append(self, topic: str, fields: Mapping[bytes, bytes], maxlen: int | None) -> str:
        self._counter += 1
        key = (self._counter, 0)
        stream = self._streams.setdefault(topic, [])
        stream.append((key, dict(fields)))
        sid = self._last[topic] = f"{key[0]}-{key[1]}"
        if maxlen is not None and len(stream) > maxlen:
            del stream[: len(stream) - maxlen]
        for f in self.listeners:
            f(topic)
        if self._waiters:
            cond = self._condition()
            async with cond:
                cond.notify_all()
        return sid

    async def publish(self, topic: str, msg: Any, maxlen: int | None = None) -> str:
        return await self._append(topic, {FIELD: _encode(topic, msg)}, maxlen or self.maxlen)

    async def publish_many(self, topic: str, msgs: list[Any], maxlen: int | None = None) -> list[str]:
        return [await self.publish(topic, m, maxlen) for m in msgs]

    async def publish_raw(self, topic: str, fields: Mapping[bytes, bytes]) -> str:
        return await self._append(topic, fields, self.maxlen)

    async def last_id(self, topic: str) -> str:
        s = self._streams.get(topic)
        return f"{s[-1][0][0]}-{s[-1][0][1]}" if s else START

    async def latest(self, topic: str) -> Envelope | None:
        for key, fields in reversed(self._streams.get(topic, [])):
            env = self._decode(topic, f"{key[0]}-{key[1]}", fields)
            if env is not None:
                return env
        return None

    def _after(self, topic: str, since: tuple[int, int], count: int | None):
        stream = self._streams.get(topic)
        if not stream or stream[-1][0] <= since:
            return []
        i = len(stream) - 1
        lo = max(i - 8, 0)
        while i > lo and stream[i - 1][0] > since:     # readers are mostly a few entries behind
            i -= 1
        if i == lo and i > 0 and stream[i - 1][0] > since:
            i = bisect.bisect_right(stream, since, hi=lo, key=lambda e: e[0])
        return stream[i:] if count is None else stream[i:i + count]

    async def read(self, streams: Mapping[str, str], count: int | None = None,
                   block: float | None = None) -> list[Envelope]:
        if not block:           # the lockstep's read: topics with something after the reader's place only
            return [self._decode(t, f"{k[0]}-{k[1]}", f) or Envelope(t, f"{k[0]}-{k[1]}", None, False)
                    for k, t, f in await self._rows_after(streams, count)]
        resolved = {t: id_key(await self.last_id(t) if s == NEW else s) for t, s in streams.items()}

        def collect() -> list[tuple[tuple[int, int], str, dict]]:
            rows = []
            for t, since in resolved.items():
                stream = self._streams.get(t)
                if stream and stream[-1][0] > since:     # the common case in lockstep: nothing new
                    rows += [(k, t, f) for k, f in self._after(t, since, count)]
            if len(rows) > 1:
                rows.sort(key=lambda r: r[0])
            return rows

        rows = collect()
        if not rows and block:
            if not await self._wait(lambda: bool(collect()), block):
                return []
            rows = collect()
        return [self._decode(t, f"{k[0]}-{k[1]}", f) or Envelope(t, f"{k[0]}-{k[1]}", None, False)
                for k, t, f in rows]

    async def create_group(self, queue: str, group: str, start: str = START) -> None:
        if (queue, group) not in self._groups:
            self._streams.setdefault(queue, [])
            last = parse_id(await self.last_id(queue)) if start == NEW else parse_id(start)
            self._groups[(queue, group)] = _Group(last)

    async def enqueue(self, queue: str, msg: Any) -> str:
        return await self._append(queue, {FIELD: _encode(queue, msg)}, None)

    def _entry(self, queue: str, key: tuple[int, int]):
        stream = self._streams.get(queue, [])
        i = bisect.bisect_left(stream, key, key=lambda e: e[0])
        return stream[i][1] if i < len(stream) and stream[i][0] == key else None

    async def _deliver(self, queue: str, group: str, rows) -> list[Envelope]:
        out = []
        for key, fields in rows:
            env = self._decode(queue, f"{key[0]}-{key[1]}", fields)
            if env is None:
                await self._dead_letter(queue, group, key, fields)
            else:
                out.append(env)
        return out

    async def _dead_letter(self, queue: str, group: str, key: tuple[int, int], fields) -> None:
        await self._append(queue + ".dead", fields, None)
        self._groups[(queue, group)].pending.pop(key, None)

    async def consume(self, queue: str, group: str, consumer: str, count: int = 10,
                      block: float | None = None) -> list[Envelope]:
        g = self._groups.get((queue, group))
        if g is None:
            raise BusError(f"no consumer group {group} on {queue}; call create_group first")
        mine = sorted(k for k, (c, _) in g.pending.items() if c == consumer)[:count]
        if mine:
            return await self._deliver(queue, group, [(k, self._entry(queue, k)) for k in mine
                                                      if self._entry(queue, k) is not None])
        rows = self._after(queue, g.last, count)
        if not rows and block:
            if not await self._wait(lambda: bool(self._after(queue, g.last, 1)), block):
                return []
            rows = self._after(queue, g.last, count)
        for k, _ in rows:
            g.pending[k] = (consumer, self._now())
            g.last = max(g.last, k)
        return await self._deliver(queue, group, rows)

    async def ack(self, queue: str, group: str, *ids: str) -> int:
        g = self._groups.get((queue, group))
        if g is None:
            return 0
        return sum(1 for i in ids if g.pending.pop(parse_id(i), None) is not None)

    async def pending(self, queue: str, group: str) -> int:
        g = self._groups.get((queue, group))
        return len(g.pending) if g else 0

    async def claim_stale(self, queue: str, group: str, consumer: str, min_idle: float,
                          count: int = 10) -> list[Envelope]:
        g = self._groups.get((queue, group))
        if g is None:
            return []
        now = self._now()
        stale = sorted(k for k, (c, t) in g.pending.items() if c != consumer and now - t >= min_idle)[:count]
        for k in stale:
            g.pending[k] = (consumer, now)
        return await self._deliver(queue, group, [(k, self._entry(queue, k)) for k in stale
                                                  if self._entry(queue, k) is not None])

    async def read_raw(self, streams: Mapping[str, str], count: int | None = None) -> list[tuple[str, str, dict]]:
        """Entries after each given id, undecoded: (topic, id, fields), in id order (for the router)."""
        return [(t, f"{k[0]}-{k[1]}", dict(f)) for k, t, f in await self._rows_after(streams, count)]

    async def _rows_after(self, streams: Mapping[str, str], count: int | None) -> list[tuple]:
        """(key, topic, fields) of the entries after each reader's place, in id order; a topic whose place is its
        newest append is skipped without a look (the common case)."""
        last, got = self._last, self._streams
        rows = []
        for t, s in streams.items():
            if last.get(t) == s:
                continue
            stream = got.get(t)
            if not stream:
                continue
            since = id_key(await self.last_id(t) if s == NEW else s)
            if stream[-1][0] > since:
                rows += [(k, t, f) for k, f in self._after(t, since, count)]
        if len(rows) > 1:
            rows.sort(key=lambda r: r[0])
        return rows

    async def consume_raw(self, queue: str, group: str, consumer: str, count: int = 10,
                          pending: bool = False) -> list[tuple[str, dict]]:
        """Undecoded, without dead-lettering: this consumer's pending entries (`pending`) or new ones, which
        become pending; (id, fields); the caller acks."""
        g = self._groups.get((queue, group))
        if g is None:
            raise BusError(f"no consumer group {group} on {queue}; call create_group first")
        if pending:
            mine = sorted(k for k, (c, _) in g.pending.items() if c == consumer)[:count]
            return [(f"{k[0]}-{k[1]}", dict(e)) for k in mine if (e := self._entry(queue, k)) is not None]
        rows = self._after(queue, g.last, count)
        for k, _ in rows:
            g.pending[k] = (consumer, self._now())
            g.last = max(g.last, k)
        return [(f"{k[0]}-{k[1]}", dict(f)) for k, f in rows]

    async def tail_raw(self, topic: str, count: int) -> list[tuple[str, dict]]:
        """The newest `count` entries, newest first, undecoded."""
        s = self._streams.get(topic, [])
        return [(f"{k[0]}-{k[1]}", dict(f)) for k, f in reversed(s[-count:])] if count > 0 else []

    async def trim(self, topic: str, maxlen: int) -> int:
        s = self._streams.get(topic, [])
        n = max(0, len(s) - maxlen)
        del s[:n]
        return n

    async def length(self, topic: str) -> int:
        return len(self._streams.get(topic, ()))

    async def delete(self, *topics: str) -> None:
        for t in topics:
            self._streams.pop(t, None)
            self._last.pop(t, None)
            for key in [k for k in self._groups if k[0] == t]:
                del self._groups[key]

    async def close(self) -> None:
        return None


# --- Redis -------------------------------------------------------------------------------------

class RedisBus(_Decoding):
    """The bus on Redis streams (redis.asyncio); XADD with MAXLEN ~ keeps memory bounded."""

    def __init__(self, url: str, maxlen: int = 2000, client: Any = None) -> None:
        import redis.asyncio as aioredis

        self.url = url
        self.maxlen = maxlen
        self.malformed = 0
        self._redis = client if client is not None else aioredis.Redis.from_url(
            url, decode_responses=False, socket_keepalive=True, health_check_interval=30)
        self._errors = (aioredis.ConnectionError, aioredis.TimeoutError, OSError)

    @property
    def client(self) -> Any:
        return self._redis

    async def _call(self, coro):
        try:
            return await coro
        except self._errors as e:
            if cancelling():
                # the "Connection closed by server" of a cancelled command: the caller is being stopped, and
                # a BusError would be retried or logged by it forever (Node.stop waited its 5 s for nothing)
                raise asyncio.CancelledError from e
            raise BusError(f"redis at {self.url}: {e}") from e

    @staticmethod
    def _sid(raw: bytes | str) -> str:
        return raw.decode() if isinstance(raw, bytes) else raw

    async def ping(self) -> bool:
        return bool(await self._call(self._redis.ping()))

    async def publish(self, topic: str, msg: Any, maxlen: int | None = None) -> str:
        data = _encode(topic, msg)
        return self._sid(await self._call(self._redis.xadd(topic, {FIELD: data},
                                                           maxlen=maxlen or self.maxlen, approximate=True)))

    async def publish_many(self, topic: str, msgs: list[Any], maxlen: int | None = None) -> list[str]:
        """Publish several messages in one round trip (a pipeline), in order."""
        pipe = self._redis.pipeline(transaction=False)
        for m in msgs:
            pipe.xadd(topic, {FIELD: _encode(topic, m)}, maxlen=maxlen or self.maxlen, approximate=True)
        return [self._sid(r) for r in await self._call(pipe.execute())]

    async def publish_raw(self, topic: str, fields: Mapping[bytes, bytes]) -> str:
        return self._sid(await self._call(self._redis.xadd(topic, dict(fields), maxlen=self.maxlen,
                                                           approximate=True)))

    async def last_id(self, topic: str) -> str:
        rows = await self._call(self._redis.xrevrange(topic, count=1))
        return self._sid(rows[0][0]) if rows else START

    async def latest(self, topic: str) -> Envelope | None:
        last = "+"
        while True:
            rows = await self._call(self._redis.xrevrange(topic, max=last, count=8))
            if not rows:
                return None
            for rid, fields in rows:
                env = self._decode(topic, self._sid(rid), fields)
                if env is not None:
                    return env
            last = "(" + self._sid(rows[-1][0])

    async def read(self, streams: Mapping[str, str], count: int | None = None,
                   block: float | None = None) -> list[Envelope]:
        if not streams:
            if block:
                await asyncio.sleep(block)
            return []
        ms = max(1, int(block * 1000)) if block else None
        resp = await self._call(self._redis.xread(dict(streams), count=count, block=ms))
        rows = []
        for name, entries in resp or []:
            topic = self._sid(name)
            for rid, fields in entries:
                rows.append((parse_id(self._sid(rid)), topic, self._sid(rid), fields))
        rows.sort(key=lambda r: r[0])
        return [self._decode(topic, rid, fields) or Envelope(topic, rid, None, False)
                for _, topic, rid, fields in rows]

    async def create_group(self, queue: str, group: str, start: str = START) -> None:
        import redis.asyncio as aioredis

        try:
            await self._call(self._redis.xgroup_create(queue, group, id=start, mkstream=True))
        except aioredis.ResponseError as e:
            if "BUSYGROUP" not in str(e):
                raise

    async def enqueue(self, queue: str, msg: Any) -> str:
        return self._sid(await self._call(self._redis.xadd(queue, {FIELD: _encode(queue, msg)})))

    async def _deliver(self, queue: str, group: str, entries) -> list[Envelope]:
        out = []
        for rid, fields in entries:
            if not fields:           # deleted by trimming while pending: nothing left to deliver
                await self.ack(queue, group, self._sid(rid))
                continue
            env = self._decode(queue, self._sid(rid), fields)
            if env is None:
                await self._call(self._redis.xadd(queue + ".dead", dict(fields)))
                await self.ack(queue, group, self._sid(rid))
            else:
                out.append(env)
        return out

    async def consume(self, queue: str, group: str, consumer: str, count: int = 10,
                      block: float | None = None) -> list[Envelope]:
        import redis.asyncio as aioredis

        try:
            resp = await self._call(self._redis.xreadgroup(group, consumer, {queue: "0"}, count=count))
            entries = resp[0][1] if resp else []
            if not entries:
                ms = max(1, int(block * 1000)) if block else None
                resp = await self._call(self._redis.xreadgroup(group, consumer, {queue: ">"}, count=count,
                                                               block=ms))
                entries = resp[0][1] if resp else []
        except aioredis.ResponseError as e:
            if "NOGROUP" in str(e):
                raise BusError(f"no consumer group {group} on {queue}; call create_group first") from e
            raise
        return await self._deliver(queue, group, entries)

    async def ack(self, queue: str, group: str, *ids: str) -> int:
        if not ids:
            return 0
        return int(await self._call(self._redis.xack(queue, group, *ids)))

    async def pending(self, queue: str, group: str) -> int:
        info = await self._call(self._redis.xpending(queue, group))
        return int(info["pending"]) if isinstance(info, dict) else int(info[0])

    async def claim_stale(self, queue: str, group: str, consumer: str, min_idle: float,
                          count: int = 10) -> list[Envelope]:
        resp = await self._call(self._redis.xautoclaim(queue, group, consumer,
                                                       min_idle_time=int(min_idle * 1000), count=count))
        return await self._deliver(queue, group, resp[1])

    async def read_raw(self, streams: Mapping[str, str], count: int | None = None) -> list[tuple[str, str, dict]]:
        """Entries after each given id, undecoded: (topic, id, fields), in id order (for the router)."""
        if not streams:
            return []
        resp = await self._call(self._redis.xread(dict(streams), count=count))
        rows = []
        for name, entries in resp or []:
            topic = self._sid(name)
            for rid, fields in entries:
                rows.append((parse_id(self._sid(rid)), topic, self._sid(rid), fields))
        rows.sort(key=lambda r: r[0])
        return [(t, rid, dict(f)) for _, t, rid, f in rows]

    async def consume_raw(self, queue: str, group: str, consumer: str, count: int = 10,
                          pending: bool = False) -> list[tuple[str, dict]]:
        """Undecoded, without dead-lettering: this consumer's pending entries (`pending`) or new ones, which
        become pending; (id, fields); the caller acks."""
        import redis.asyncio as aioredis

        try:
            resp = await self._call(self._redis.xreadgroup(group, consumer, {queue: "0" if pending else ">"},
                                                           count=count))
        except aioredis.ResponseError as e:
            if "NOGROUP" in str(e):
                raise BusError(f"no consumer group {group} on {queue}; call create_group first") from e
            raise
        entries = resp[0][1] if resp else []
        return [(self._sid(rid), dict(f or {})) for rid, f in entries]

    async def tail_raw(self, topic: str, count: int) -> list[tuple[str, dict]]:
        """The newest `count` entries, newest first, undecoded."""
        rows = await self._call(self._redis.xrevrange(topic, count=count)) if count > 0 else []
        return [(self._sid(rid), dict(f)) for rid, f in rows]

    async def trim(self, topic: str, maxlen: int) -> int:
        return int(await self._call(self._redis.xtrim(topic, maxlen=maxlen, approximate=False)))

    async def length(self, topic: str) -> int:
        return int(await self._call(self._redis.xlen(topic)))

    async def delete(self, *topics: str) -> None:
        if topics:
            await self._call(self._redis.delete(*topics))

    async def close(self) -> None:
        await self._redis.aclose()
