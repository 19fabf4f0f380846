"""A test's own view of the bus: a plain synchronous Redis client using the project's codec.

Contract tests talk to a service only as other services would: over HTTP and through messages on a
real Redis. This probe publishes and reads those messages without any of the service's code.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import redis

from shared import codec
from shared.bus import FIELD
from shared.messages import schema_for


class Probe:
    def __init__(self, url: str) -> None:
        self.r = redis.Redis.from_url(url)

    def publish(self, topic: str, msg: Any) -> str:
        return self.r.xadd(topic, {FIELD: codec.encode(msg)}).decode()

    def publish_raw(self, topic: str, data: bytes) -> str:
        return self.r.xadd(topic, {FIELD: data}).decode()

    def read(self, topic: str, since: str = "0-0") -> list[tuple[str, Any]]:
        out = []
        for rid, fields in self.r.xrange(topic, min=f"({since}" if since != "0-0" else "-"):
            obj = codec.decode(fields[FIELD])
            schema = schema_for(topic)
            out.append((rid.decode(), schema.model_validate(obj) if schema else obj))
        return out

    def last_id(self, topic: str) -> str:
        rows = self.r.xrevrange(topic, count=1)
        return rows[0][0].decode() if rows else "0-0"

    def wait_for(self, topic: str, pred: Callable[[Any], bool] = lambda m: True, since: str = "0-0",
                 timeout: float = 10.0) -> Any:
        """The first message on `topic` after `since` that satisfies `pred`, or AssertionError."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for rid, msg in self.read(topic, since):
                since = rid
                if pred(msg):
                    return msg
            time.sleep(0.01)
        raise AssertionError(f"no matching message on {topic} within {timeout} s")

    def close(self) -> None:
        self.r.close()


def assert_stamped(msg: Any, source: str) -> None:
    """Every message carries the time its data was produced, its sequence number and its source."""
    assert msg.t > 1e9, "t is the clock time the data was produced (Unix time on the wall clock)"
    assert msg.seq >= 1
    assert msg.source == source
