"""pic_server's decisions (§5.2: meteorServer, picServer, frame.cgi), free of I/O and clocks.

- `Viewers`: each web viewer's own refresh period (default 15 s, 1-120 s); the pictures are taken at
  the fastest period any viewer asked for recently, and not at all while nobody watches.
- `Pairing`: frames of one request arrive one by one; the on-board and the scene frame taken at the
  same instant make a pair (meteorServer), a frame without its partner is dropped after a while.
- `PairStore`: the recent pairs, bounded, newest last, by id.
"""

from __future__ import annotations

import hashlib
import math
import re
from collections import OrderedDict
from dataclasses import dataclass, field

DEFAULT_PERIOD = 15.0          # s; the paper's default update rate
MIN_PERIOD, MAX_PERIOD = 1.0, 120.0
VIEWER_ID = re.compile(r"^[A-Za-z0-9_.:-]{1,64}$")
CAMERAS = ("onboard", "scene")


class PicError(ValueError):
    """Input pic_server cannot use; `code` is stable."""

    code = "invalid_input"


class InvalidPeriod(PicError):
    code = "invalid_period"


class InvalidViewer(PicError):
    code = "invalid_viewer"


def check_period(period: float) -> float:
    """A viewer's refresh period in seconds, within [MIN_PERIOD, MAX_PERIOD]."""
    if not (isinstance(period, int | float) and math.isfinite(period) and MIN_PERIOD <= period <= MAX_PERIOD):
        raise InvalidPeriod(f"period: expected seconds between {MIN_PERIOD:g} and {MAX_PERIOD:g}, got {period!r}")
    return float(period)


def etag_of(data: bytes) -> str:
    """A strong ETag for an image's bytes (quoted, as HTTP wants it)."""
    return '"' + hashlib.sha1(data).hexdigest()[:20] + '"'


def etag_matches(if_none_match: str | None, etag: str) -> bool:
    """Whether an If-None-Match header names this ETag (or is `*`); weak prefixes are ignored."""
    if not if_none_match:
        return False
    tags = [t.strip().removeprefix("W/") for t in if_none_match.split(",")]
    return "*" in tags or etag in tags


@dataclass
class Viewers:
    """Each viewer's refresh period and when it was last seen; bounded (the oldest is forgotten)."""

    grace: float = 5.0            # s a viewer stays active beyond twice its period
    max_viewers: int = 10_000
    _seen: OrderedDict[str, tuple[float, float]] = field(default_factory=OrderedDict)   # id -> (period, t)

    def touch(self, viewer: str, period: float | None, now: float) -> float:
        """A viewer asked for images (or set its rate): remember it; returns its period."""
        if not VIEWER_ID.match(viewer):
            raise InvalidViewer(f"viewer: expected 1-64 letters, digits or _ . : -, got {viewer!r}")
        if period is None:
            period = self._seen[viewer][0] if viewer in self._seen else DEFAULT_PERIOD
        period = check_period(period)
        self._seen[viewer] = (period, now)
        self._seen.move_to_end(viewer)
        while len(self._seen) > self.max_viewers:
            self._seen.popitem(last=False)
        return period

    def leave(self, viewer: str) -> bool:
        return self._seen.pop(viewer, None) is not None

    def get(self, viewer: str) -> tuple[float, float] | None:
        return self._seen.get(viewer)

    def active(self, now: float) -> dict[str, float]:
        """Viewers seen within twice their period (plus grace): id -> period. Forgets the others."""
        gone = [v for v, (p, t) in self._seen.items() if now - t > 2 * p + self.grace]
        for v in gone:
            del self._seen[v]
        return {v: p for v, (p, _) in self._seen.items()}

    def period(self, now: float) -> float | None:
        """The period pictures are needed at: the fastest any active viewer wants; None: nobody watches."""
        act = self.active(now)
        return min(act.values()) if act else None


def capture_due(now: float, period: float | None, last_request: float | None, pending_since: float | None,
                timeout: float) -> bool:
    """Whether to ask the cameras now: someone watches, the period has passed, and no request is
    outstanding (one that went unanswered for `timeout` no longer counts)."""
    if period is None:
        return False
    if pending_since is not None and now - pending_since < timeout:
        return False
    return last_request is None or now - last_request >= period - 1e-9


@dataclass(frozen=True)
class Frame:
    """One camera's JPEG as it came off the bus."""

    request: str
    camera: str          # onboard | scene
    camera_id: str
    t: float
    jpeg: bytes
    width: int
    height: int


@dataclass(frozen=True)
class Pair:
    """The on-board and the scene image taken at one instant (meteorServer)."""

    id: str
    t: float
    onboard: Frame
    scene: Frame
    etags: tuple[str, str]

    def frame(self, camera: str) -> Frame:
        return self.onboard if camera == "onboard" else self.scene

    def etag(self, camera: str) -> str:
        return self.etags[0] if camera == "onboard" else self.etags[1]

    def meta(self, base: str = "/images/pairs") -> dict:
        return {"id": self.id, "t": self.t, "scene_camera": self.scene.camera_id,
                "width": self.onboard.width, "height": self.onboard.height,
                "onboard": {"bytes": len(self.onboard.jpeg), "etag": self.etags[0],
                            "url": f"{base}/{self.id}/onboard.jpg"},
                "scene": {"bytes": len(self.scene.jpeg), "etag": self.etags[1],
                          "url": f"{base}/{self.id}/scene.jpg"}}


@dataclass
class Pairing:
    """Frames waiting for their partner, by request id; a pair needs both cameras at the same `t`."""

    max_age: float = 10.0
    max_pending: int = 16
    dropped: int = 0
    mismatched: int = 0
    _waiting: OrderedDict[str, dict[str, Frame]] = field(default_factory=OrderedDict)

    def add(self, frame: Frame, now: float) -> Pair | None:
        """Add a frame; returns the pair once its partner has come (same request, same instant)."""
        if frame.camera not in CAMERAS:
            raise PicError(f"camera: expected one of {CAMERAS}, got {frame.camera!r}")
        self._expire(now)
        if now - frame.t > self.max_age:
            self.dropped += 1          # too late to find its partner
            return None
        got = self._waiting.setdefault(frame.request, {})
        got[frame.camera] = frame
        while len(self._waiting) > self.max_pending:
            self._waiting.popitem(last=False)
            self.dropped += 1
        if len(got) < 2:
            return None
        del self._waiting[frame.request]
        on, sc = got["onboard"], got["scene"]
        if on.t != sc.t:
            self.mismatched += 1      # not one instant: no pair (the paper's point was synchrony)
            return None
        return Pair(frame.request, on.t, on, sc, (etag_of(on.jpeg), etag_of(sc.jpeg)))

    def _expire(self, now: float) -> None:
        old = [k for k, v in self._waiting.items() if now - max(f.t for f in v.values()) > self.max_age]
        for k in old:
            del self._waiting[k]
            self.dropped += 1

    @property
    def waiting(self) -> int:
        return len(self._waiting)


@dataclass
class PairStore:
    """The most recent pairs, oldest first; at most `keep`."""

    keep: int = 50
    _pairs: OrderedDict[str, Pair] = field(default_factory=OrderedDict)

    def add(self, pair: Pair) -> None:
        self._pairs[pair.id] = pair
        self._pairs.move_to_end(pair.id)
        while len(self._pairs) > self.keep:
            self._pairs.popitem(last=False)

    def get(self, pair_id: str) -> Pair | None:
        return self._pairs.get(pair_id)

    def latest(self) -> Pair | None:
        return next(reversed(self._pairs.values()), None)

    def recent(self, n: int) -> list[Pair]:
        """The newest n pairs, newest first."""
        out = []
        for p in reversed(self._pairs.values()):
            if len(out) >= n:
                break
            out.append(p)
        return out

    def __len__(self) -> int:
        return len(self._pairs)
