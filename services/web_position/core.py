"""web_position core (§5.2, positionServer + tour_select.cgi): the live state the web page shows, the
queue with names, request validation, the per-client rate limit and the forum's rules.

Pure functions and small data structures: messages and numbers in, plain JSON-ready dicts out; the
caller passes the time in. Nothing here reads a clock, the bus or the network.
"""

from __future__ import annotations

import json
import math
import struct
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from services.web_position.kernels import rdp_keep
from shared.errors import RhinoError
from shared.messages import (
    Belief,
    DetectedPeople,
    InteractionState,
    PlanPath,
    RequestItem,
    ScheduledItem,
    SpeakerState,
    TasksState,
    TourRequest,
)
from shared.museum import Museum
from shared.requests import InvalidRequest, validate_request

MAX_PATH_POINTS = 60          # a path is drawn from at most this many points (the page only draws it)
PATH_TOLERANCE = 0.05         # m; Douglas-Peucker tolerance of the decimation (a few pixels on a phone)
MAX_PEOPLE = 60               # people sent per update
TICKER_MAX = 300              # characters of ticker text
REQUEST_FIELDS = {"user", "items", "idempotency_key"}


class RateLimited(RhinoError):
    """A client sent more than its rate allows (429); `retry_after` says when to try again."""

    code = "rate_limited"
    status = 429


class Unauthorized(RhinoError):
    """An operator route without the operator token (401)."""

    code = "unauthorized"
    status = 401


# --------------------------------------------------------------------------------------------------
# the live state (positionServer): pose with uncertainty, path, people, ticker, queue, current exhibit
# --------------------------------------------------------------------------------------------------

def cov_ellipse(cov: np.ndarray) -> dict[str, float]:
    """The 1-sigma ellipse of the (x, y) block of a pose covariance: semi-axes a >= b (m), angle of a (rad),
    and the heading's standard deviation (rad)."""
    c = np.asarray(cov, dtype=np.float64)
    if c.shape != (3, 3) or not np.all(np.isfinite(c)):
        return {"a": 0.0, "b": 0.0, "angle": 0.0, "sd_theta": 0.0}
    xy = 0.5 * (c[:2, :2] + c[:2, :2].T)
    vals, vecs = np.linalg.eigh(xy)
    vals = np.clip(vals, 0.0, None)
    a, b = math.sqrt(vals[1]), math.sqrt(vals[0])
    angle = math.atan2(vecs[1, 1], vecs[0, 1])
    return {"a": round(a, 4), "b": round(b, 4), "angle": round(angle, 4),
            "sd_theta": round(math.sqrt(max(float(c[2, 2]), 0.0)), 4)}


def decimate_path(points: np.ndarray, max_points: int = MAX_PATH_POINTS,
                  tolerance: float = PATH_TOLERANCE) -> list[list[float]]:
    """The path's corners (Douglas-Peucker within `tolerance`), then at most `max_points` of them evenly,
    ends kept, rounded to centimetres."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    p = p[np.all(np.isfinite(p), axis=1)]
    if len(p) > 2:
        p = p[rdp_keep(p, tolerance)]
    if len(p) > max_points:
        idx = np.unique(np.round(np.linspace(0, len(p) - 1, max_points)).astype(np.int64))
        p = p[idx]
    return np.round(p, 2).tolist()


def pose_json(belief: Belief | None) -> dict[str, Any] | None:
    if belief is None:
        return None
    p = belief.pose
    if not all(math.isfinite(v) for v in (p.x, p.y, p.theta)):
        return None
    return {"x": round(p.x, 3), "y": round(p.y, 3), "theta": round(p.theta, 4), "t": belief.t,
            "status": belief.status, **cov_ellipse(belief.cov)}


def people_json(people: DetectedPeople | None) -> list[list[float]]:
    """Each person as [id, x, y, vx, vy] (world frame), at most MAX_PEOPLE of them."""
    if people is None or people.tracks.size == 0:
        return []
    tr = people.tracks[:MAX_PEOPLE]
    ids = people.ids[:len(tr)] if len(people.ids) >= len(tr) else np.arange(len(tr))
    out = np.column_stack([ids.astype(np.float64), tr[:, :4]])
    out = out[np.all(np.isfinite(out), axis=1)]
    return np.round(out, 2).tolist()


@dataclass(frozen=True)
class ExhibitInfo:
    id: str
    name: str
    short_text: str
    long_text: str
    links: tuple[str, ...]
    n_viewpoints: int


def exhibit_index(museum: Museum) -> dict[str, ExhibitInfo]:
    return {e.id: ExhibitInfo(e.id, e.name, e.short_text, e.long_text, tuple(e.links), len(e.viewpoints))
            for e in museum.exhibits}


def item_json(item: ScheduledItem, exhibits: dict[str, ExhibitInfo]) -> dict[str, Any]:
    info = exhibits.get(item.exhibit)
    return {"exhibit": item.exhibit, "name": info.name if info else item.exhibit, "viewpoint": item.viewpoint,
            "users": list(item.users), "request_ids": list(item.request_ids), "eta": item.eta}


def current_json(tasks: TasksState | None, exhibits: dict[str, ExhibitInfo]) -> dict[str, Any] | None:
    """The exhibit the robot goes to or explains, with its background text and links (§5.2)."""
    if tasks is None or tasks.current is None:
        return None
    info = exhibits.get(tasks.current.exhibit)
    if info is None:
        return {"exhibit": tasks.current.exhibit, "name": tasks.current.exhibit, "text": "", "links": []}
    return {"exhibit": info.id, "name": info.name, "viewpoint": tasks.current.viewpoint, "text": info.short_text,
            "long_text": info.long_text, "links": list(info.links), "users": list(tasks.current.users)}


@dataclass
class Submitted:
    """A request this service put on tasks.request, shown as waiting until the task control lists it."""

    request_id: str
    user: str
    items: list[RequestItem]
    t: float
    seen: bool = False


@dataclass
class Awaiting:
    """The requests sent to tasks and not yet in its schedule, newest last, bounded (§5.2's queue)."""

    limit: int = 200
    ttl_unseen_s: float = 20.0      # after a tasks.state newer than this, an unlisted request was refused/done
    requests: OrderedDict[str, Submitted] = field(default_factory=OrderedDict)

    def add(self, s: Submitted) -> None:
        self.requests[s.request_id] = s
        while len(self.requests) > self.limit:
            self.requests.popitem(last=False)

    def reconcile(self, tasks: TasksState) -> None:
        """Drop what the task control has listed (it shows it now) or, long after, has not (refused or done)."""
        listed = {rid for it in ([tasks.current] if tasks.current else []) + list(tasks.schedule)
                  for rid in it.request_ids}
        for rid in list(self.requests):
            s = self.requests[rid]
            if rid in listed:
                del self.requests[rid]
            elif tasks.t - s.t > self.ttl_unseen_s:
                del self.requests[rid]

    def as_json(self, exhibits: dict[str, ExhibitInfo]) -> list[dict[str, Any]]:
        out = []
        for s in self.requests.values():
            for it in s.items:
                info = exhibits.get(it.exhibit)
                out.append({"exhibit": it.exhibit, "name": info.name if info else it.exhibit,
                            "viewpoint": it.viewpoint, "users": [s.user] if s.user else [],
                            "request_ids": [s.request_id], "eta": None, "waiting": True})
        return out


def queue_json(tasks: TasksState | None, awaiting: Awaiting, exhibits: dict[str, ExhibitInfo]) -> dict[str, Any]:
    """The queue with the visitors' names: the task control's schedule, then what it has not listed yet."""
    schedule = [item_json(it, exhibits) for it in tasks.schedule] if tasks is not None else []
    return {"schedule": schedule, "waiting": awaiting.as_json(exhibits),
            "pending_requests": tasks.pending_requests if tasks is not None else 0,
            "schedule_cost": round(tasks.schedule_cost, 2) if tasks is not None else 0.0}


def onboard_json(inter: InteractionState | None, speaker: SpeakerState | None,
                 clip_for: dict[str, str]) -> dict[str, Any]:
    """What the robot's screen shows, which buttons are lit and what its speaker plays (the kiosk page)."""
    screen = inter.screen if inter is not None else None
    sp = speaker if speaker is not None else (inter.speaker if inter is not None else None)
    out: dict[str, Any] = {"title": screen.title if screen else "", "text": screen.text if screen else "",
                           "image": screen.image if screen else "", "lit": list(screen.lit) if screen else []}
    if sp is not None and sp.playing:
        out["sound"] = {"kind": sp.kind, "playing": sp.playing, "text": sp.text[:4000], "id": sp.id,
                        "started": sp.started, "until": sp.until, "clip": clip_for.get(sp.text, "")}
    else:
        out["sound"] = None
    return out


def ticker_text(tasks: TasksState | None, path: PlanPath | None) -> str:
    """The scrolling explanation of the robot's mode ("approaching exhibit 5: ..."), §5.2."""
    if tasks is not None and tasks.text:
        return tasks.text[:TICKER_MAX]
    if tasks is not None:
        return {"idle": "waiting for visitors", "paused": "paused"}.get(tasks.mode, tasks.mode)
    if path is not None and path.state == "ok":
        return f"driving{' to ' + path.label if path.label else ''}"
    if path is not None and path.state == "arrived" and path.label:
        return f"arrived at {path.label}"
    return "waiting for visitors"


def live_state(seq: int, now: float, belief: Belief | None, tasks: TasksState | None, path: PlanPath | None,
               people: DetectedPeople | None, onboard: dict[str, Any], queue: dict[str, Any],
               exhibits: dict[str, ExhibitInfo], decimated_path: list[list[float]] | None = None) -> dict[str, Any]:
    """One update of the live feed (every 0.3 s, §5.2), as JSON-ready data."""
    return {
        "type": "state", "seq": seq, "t": now,
        "pose": pose_json(belief),
        "mode": tasks.mode if tasks is not None else "idle",
        "ticker": ticker_text(tasks, path),
        "tour": tasks.tour if tasks is not None else "",
        "path": decimated_path if decimated_path is not None else (
            decimate_path(path.points) if path is not None and path.state in ("ok", "planning") else []),
        "path_state": path.state if path is not None else "",
        "people": people_json(people),
        "current": current_json(tasks, exhibits),
        "queue": queue,
        "onboard": onboard,
    }


def event_json(seq: int, now: float, tasks: TasksState, exhibits: dict[str, ExhibitInfo]) -> dict[str, Any]:
    """The message pushed at once when the robot reaches or leaves an exhibit (§5.2)."""
    return {"type": "event", "seq": seq, "t": now, "event": tasks.event, "bus_t": tasks.t,
            "current": current_json(tasks, exhibits), "ticker": ticker_text(tasks, None), "mode": tasks.mode}


# --------------------------------------------------------------------------------------------------
# requests (tour_select.cgi): validated like the task control validates them
# --------------------------------------------------------------------------------------------------

def clean_name(text: str) -> str:
    """A visitor's name or a forum field: control characters removed, whitespace collapsed (shown as text)."""
    return " ".join("".join(ch for ch in text if ch.isprintable() or ch in "\n\t").split())


def tour_request(body: Any, request_id: str, now: float, museum: Museum, idempotency_key: str = "",
                 origin: str = "web") -> TourRequest:
    """The tasks.request message for a web request, validated by the one validator tasks uses
    (shared/requests.py: 422 InvalidRequest naming the field and the reason otherwise)."""
    if not isinstance(body, dict):
        raise InvalidRequest("body", 'expected {"user": name, "items": [{"exhibit": id, "viewpoint": n}]}')
    unknown = set(body) - REQUEST_FIELDS
    if unknown:
        raise InvalidRequest(sorted(unknown)[0], "unknown field")
    key = idempotency_key or body.get("idempotency_key", "")
    if not isinstance(key, str) or len(key) > 128:
        raise InvalidRequest("idempotency_key", "a string of at most 128 characters")
    user, items = validate_request(museum, body.get("user", ""), body.get("items"), origin)
    return TourRequest(t=now, kind="add", request_id=request_id, user=user, items=items, origin=origin,
                       idempotency_key=key, source="web_position")


# --------------------------------------------------------------------------------------------------
# abuse: a token bucket per client, bounded memory
# --------------------------------------------------------------------------------------------------

class TokenBucket:
    """`rate` requests per second sustained, `burst` at once, per client key; the least recent keys are
    forgotten beyond `max_keys` (a flood of addresses cannot grow memory)."""

    def __init__(self, rate: float, burst: float, max_keys: int = 10_000) -> None:
        if not rate > 0 or not burst >= 1:
            raise ValueError(f"rate must be > 0 and burst >= 1, got {rate}, {burst}")
        self.rate, self.burst, self.max_keys = float(rate), float(burst), max_keys
        self._b: OrderedDict[str, tuple[float, float]] = OrderedDict()   # key -> (tokens, at)
        self.refused = 0

    def take(self, key: str, now: float) -> float:
        """0.0 if the request may go ahead (a token is taken), else the seconds until the next token."""
        tokens, at = self._b.pop(key, (self.burst, now))
        tokens = min(self.burst, tokens + max(0.0, now - at) * self.rate)
        if tokens >= 1.0:
            self._b[key] = (tokens - 1.0, now)
            wait = 0.0
        else:
            self._b[key] = (tokens, now)
            wait = (1.0 - tokens) / self.rate
            self.refused += 1
        while len(self._b) > self.max_keys:
            self._b.popitem(last=False)
        return wait


# --------------------------------------------------------------------------------------------------
# the forum (§5.2's fourth purpose)
# --------------------------------------------------------------------------------------------------

class ForumPostIn(BaseModel):
    """POST /api/forum: a post, or a reply when `parent` names a post; every field is shown as text."""

    model_config = ConfigDict(extra="forbid")
    author: str = Field("", max_length=40)
    title: str = Field("", max_length=120)
    text: str = Field(min_length=1, max_length=2000)
    parent: str = Field("", max_length=32)


@dataclass
class Forum:
    """The posts in memory (the bus's web.forum stream is the store), threads newest first, bounded."""

    limit: int = 2000
    posts: OrderedDict[str, dict[str, Any]] = field(default_factory=OrderedDict)

    def add(self, post: dict[str, Any]) -> None:
        self.posts[post["post_id"]] = post
        while len(self.posts) > self.limit:
            self.posts.popitem(last=False)

    def threads(self, limit: int = 50) -> list[dict[str, Any]]:
        replies: dict[str, list[dict[str, Any]]] = {}
        tops = []
        for p in self.posts.values():
            if p["parent"] and p["parent"] in self.posts:
                replies.setdefault(p["parent"], []).append(p)
            elif not p["parent"]:
                tops.append(p)
        return [{**p, "replies": replies.get(p["post_id"], [])} for p in reversed(tops[-limit:])]


# --------------------------------------------------------------------------------------------------
# client frames on the WebSocket: small JSON objects; the rest is ignored and counted
# --------------------------------------------------------------------------------------------------

CLIENT_FRAME_MAX = 1024        # bytes; the page sends only tiny frames (ping)


def text_frame(payload: bytes) -> bytes:
    """One unmasked, uncompressed, final WebSocket text frame (RFC 6455 §5.2) holding `payload` (UTF-8): built
    once per update and written as is to every viewer (a server's frames are never masked)."""
    n = len(payload)
    if n < 126:
        head = struct.pack("!BB", 0x81, n)
    elif n < 65536:
        head = struct.pack("!BBH", 0x81, 126, n)
    else:
        head = struct.pack("!BBQ", 0x81, 127, n)
    return head + payload


def parse_client_frame(data: str | bytes | None, max_bytes: int = CLIENT_FRAME_MAX) -> tuple[str, dict | None]:
    """('ok', frame) for {"type": "ping"}, else ('oversized' | 'malformed', None)."""
    if data is None:
        return "malformed", None
    if len(data) > max_bytes:
        return "oversized", None
    try:
        obj = json.loads(data)
    except (ValueError, UnicodeDecodeError):
        return "malformed", None
    if not isinstance(obj, dict) or obj.get("type") not in ("ping",):
        return "malformed", None
    return "ok", obj
