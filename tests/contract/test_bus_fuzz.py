"""Malformed bus messages (issue 18), against a real Redis: every service of compose/museum.toml gets, on every
topic its node reads (taken from its handlers), undecodable, truncated, keyless and wrongly-typed entries.
Each is logged, counted per topic in /status and skipped; the service stays healthy, and a valid message
sent afterwards is still handled."""

from __future__ import annotations

import importlib
import time
import types
import typing
from typing import Any

import numpy as np
import pytest
import redis
from fastapi.testclient import TestClient
from pydantic import BaseModel, ValidationError

from compose.deployment import load_deployment
from shared import codec
from shared.bus import FIELD
from shared.messages import Pose, _NDArray, schema_for
from tests.contract.probe import Probe

DEPLOYMENT = load_deployment()
SERVICES = [s.name for s in DEPLOYMENT.ordered()]
# settings that make a service start quickly in a test (as its own contract test uses them)
FAST = {"localize": {"museum": "carnegie", "resolution": 0.2, "angular_resolution_deg": 4.0},
        "colli": {"map_resolution": 0.1}}
# work topics read through consumer groups in a periodic cycle, not by an @on handler
QUEUES = {"tasks": ("tasks.request", "interaction.buttons")}


def sample(schema: type[BaseModel]) -> BaseModel:
    """A schema-valid message with every required field at a plain value (zeros, the first literal)."""
    values: dict[str, Any] = {}
    for name, info in schema.model_fields.items():
        if not info.is_required():
            continue
        values[name] = _value(info.annotation, info.metadata)
    return schema.model_validate(values)


def _value(ann: Any, metadata: list) -> Any:
    for m in metadata:
        if isinstance(m, _NDArray):
            return np.zeros((1,) * (m.ndim or 1), dtype=m.dtype)
    origin = typing.get_origin(ann)
    if origin is typing.Annotated:
        args = typing.get_args(ann)
        return _value(args[0], list(args[1:]))
    if origin is typing.Literal:
        return typing.get_args(ann)[0]
    if origin in (typing.Union, types.UnionType):
        return None if type(None) in typing.get_args(ann) else _value(typing.get_args(ann)[0], [])
    if origin in (list, tuple, set):
        n = next((getattr(m, "min_length", None) for m in metadata if getattr(m, "min_length", None)), 0)
        return [_value(typing.get_args(ann)[0], [])] * n
    if origin is dict:
        return {}
    if ann is bool:
        return False
    if ann is int:
        return 1
    if ann is float:
        return 1.0
    if typing.get_origin(ann) is None and ann is not str and getattr(ann, "__metadata__", None):
        return _value(ann.__origin__, list(ann.__metadata__))
    if ann is str:
        if any("onboard|scene" in str(m) for m in metadata):     # a camera's name
            return "onboard"
        lo = next((getattr(m, "min_length", None) for m in metadata if getattr(m, "min_length", None)), 1)
        return "a" * lo
    if ann is Pose:
        return Pose(x=0.0, y=0.0, theta=0.0)
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return sample(ann)
    raise TypeError(f"no sample value for {ann!r}")


def malformed(topic: str) -> list[dict[bytes, bytes]]:
    """Entries no reader may act on: not msgpack, cut short, without the data field, the wrong shape."""
    schema = schema_for(topic)
    good = codec.encode(sample(schema)) if schema is not None else codec.encode({"t": 1.0})
    out = [{FIELD: b"\xc1garbage"}, {FIELD: good[: len(good) // 2]}, {b"x": b"1"}, {FIELD: b""}]
    if schema is not None:       # valid msgpack of the wrong type: a number, a list, every field a nested list
        out += [{FIELD: codec.encode(42)}, {FIELD: codec.encode([1, 2, 3])},
                {FIELD: codec.encode({k: [[{"a": 1}]] for k in schema.model_fields})}]
    return out


def flushed(url: str) -> str:
    c = redis.Redis.from_url(url)
    c.flushdb()
    c.close()
    return url


def start(name: str, on: str, off: str) -> TestClient:
    spec = DEPLOYMENT.services[name]
    app_mod = importlib.import_module(spec.app.split(":")[0])
    node_mod = importlib.import_module(spec.node.split(":")[0])
    settings = node_mod.SETTINGS(onboard_redis=on, offboard_redis=off, **FAST.get(name, {}))
    return TestClient(app_mod.create_app(settings))


def handled(st: dict, handlers: list[str]) -> int:
    return sum(st["handlers"][h]["calls"] + st["handlers"][h]["errors"] for h in handlers)


@pytest.mark.parametrize("name", SERVICES)
def test_malformed_messages_on_every_topic_are_counted_and_skipped(name, redis_server_url):
    on, off = flushed(f"{redis_server_url}/12"), flushed(f"{redis_server_url}/13")
    spec = DEPLOYMENT.services[name]
    with start(name, on, off) as client:
        node = client.app.state.node
        if spec.role == "link":        # the router reads raw entries on both sides: the routes are its topics
            topics = {(t, "onboard" if d == "to_offboard" else "offboard") for d in node.routes.topics
                      for t in node.routes.topics[d]}
        else:
            topics = {(t, spec.host) for t in node.topics + list(QUEUES.get(name, ()))}
        assert topics, f"{name} reads nothing"
        probes = {"onboard": Probe(on), "offboard": Probe(off)}
        before = client.get("/status").json()
        dead0 = {t: probes[spec.host].r.xlen(f"{t}.dead") for t in QUEUES.get(name, ())}
        sent: dict[str, int] = {}
        for topic, side in sorted(topics):
            for fields in malformed(topic):
                probes[side].r.xadd(topic, fields)
            sent[topic] = sent.get(topic, 0) + len(malformed(topic))

        def counted(st: dict, topic: str) -> int:
            if spec.role == "link":
                return st["rejected_messages"].get(topic, 0)
            if topic in QUEUES.get(name, ()):          # dead-lettered and acknowledged
                return 0 if st is before else probes[spec.host].r.xlen(f"{topic}.dead") - dead0[topic]
            return st["malformed_topics"].get(topic, 0)

        deadline = time.monotonic() + 20
        while True:
            st = client.get("/status").json()
            short = {t: (counted(st, t), n) for t, n in sent.items() if counted(st, t) - counted(before, t) < n}
            if not short or time.monotonic() > deadline:
                break
            time.sleep(0.1)
        assert not short, f"{name}: malformed entries not counted (counted, sent): {short}"
        assert client.get("/health").json()["status"] == "ok"

        # a valid message on every topic read by a handler is still handled
        if spec.role != "link":
            reactive = {t: [n for n, _ in node._reactives[t].fns] for t, _ in topics if t in node._reactives}
            base = {t: handled(st, hs) for t, hs in reactive.items()}
            for topic in reactive:
                schema = schema_for(topic)
                try:
                    msg = sample(schema) if schema is not None else {"t": time.time()}
                except (ValidationError, TypeError) as e:
                    pytest.fail(f"no sample message for {topic}: {e}")
                if hasattr(msg, "t"):
                    msg.t = time.time()
                probes[spec.host].publish(topic, msg)
            deadline = time.monotonic() + 20
            while True:
                st = client.get("/status").json()
                missing = [t for t, hs in reactive.items() if handled(st, hs) <= base[t]]
            # a plain sample may be refused by the handler (a path of one point, say): logged and counted,
            # which is what a bad message should get; the handler must have run on it, without crashing the node
                if not missing or time.monotonic() > deadline:
                    break
                time.sleep(0.1)
            errors = {t: [st["handlers"][h]["last_error"] for h in hs if st["handlers"][h]["errors"]]
                      for t, hs in reactive.items()}
            assert not missing, f"{name}: valid messages not handled on {missing}; errors: {errors}"
        assert client.get("/health").json()["status"] == "ok"
        for p in probes.values():
            p.close()
