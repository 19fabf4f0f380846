"""pic_server node (§5.2: meteorServer, picServer): asks the cameras for pictures at the rate its viewers
need, pairs the on-board and the scene image of one instant, keeps the recent pairs.

In: `hw.camera.frame` (the cameras' JPEGs), `pic.viewer` (web_position's viewers and their periods).
Out: `hw.camera.request` (["onboard", scene] at one instant), `pic.pair` (a new pair: ids, sizes, ETags)
and `pic.images` (its JPEGs, so web_position serves them without calling this service).
"""

from __future__ import annotations

import math
from typing import ClassVar, Literal

import numpy as np
from pydantic import Field

from services.pic_server.core import (
    DEFAULT_PERIOD,
    MAX_PERIOD,
    MIN_PERIOD,
    Frame,
    Pair,
    Pairing,
    PairStore,
    PicError,
    Viewers,
    capture_due,
)
from shared.bus import Bus
from shared.clock import Clock
from shared.config import Settings
from shared.messages import CAMERA_NAME, CameraFrame, CameraRequest, PicImages, PicPair, PicViewer
from shared.node import Node, on, periodic


class PicServerSettings(Settings):
    env_prefix: ClassVar[str] = "RHINO_PIC_SERVER_"
    side: Literal["onboard", "offboard"] = "offboard"
    scene_camera: str = Field("scene", pattern=CAMERA_NAME.replace("onboard|", ""),
                              description="scene (the one that sees the robot best) or scene:<id>")
    keep: int = Field(50, ge=1, le=1000, description="recent pairs kept")
    quality: int = Field(80, ge=20, le=95, description="JPEG quality asked for")
    tick: float = Field(0.25, gt=0, le=5, description="how often the node checks whether pictures are due, s")
    request_timeout: float = Field(5.0, gt=0, le=60, description="a request unanswered this long is given up, s")
    viewer_grace: float = Field(5.0, ge=0, le=600, description="a viewer counts for 2 periods plus this, s")
    stream_len: int = Field(20, ge=2, le=500, description="pic.images messages kept on the bus")


SETTINGS = PicServerSettings
VIEWER_RESUME_DEPTH = 1000   # pic.viewer entries looked back at a restart (each viewer sends one a period)


class PicServerNode(Node):
    name = "pic_server"

    def __init__(self, bus: Bus, clock: Clock, settings: PicServerSettings | None = None) -> None:
        super().__init__(bus, clock)
        self.settings = s = settings or PicServerSettings()
        self.tick_period = s.tick
        self.viewers = Viewers(grace=s.viewer_grace)
        self.pairing = Pairing(max_age=max(10.0, 2 * s.request_timeout))
        self.store = PairStore(keep=s.keep)
        self.last_request: float | None = None
        self.pending: tuple[str, float] | None = None      # (request id, asked at)
        self._n = 0
        self.resumed_viewers = 0
        self.counts = {"requests": 0, "frames": 0, "pairs": 0, "camera_errors": 0, "skipped_frames": 0,
                       "viewer_messages": 0, "bad_viewer_messages": 0, "timeouts": 0}

    async def setup(self) -> None:
        """Resume after a restart (kill -9): the viewers of the recent pic.viewer messages, each as last seen,
        watch on at once instead of from their next message (up to 2 periods and the grace later)."""
        for rid, fields in reversed(await self.bus.tail_raw("pic.viewer", VIEWER_RESUME_DEPTH)):   # oldest first
            env = self.bus._decode("pic.viewer", rid, fields)
            if env is None or not env.ok:
                continue
            m = env.msg
            try:
                if m.period == 0:
                    self.viewers.leave(m.viewer)
                else:
                    self.viewers.touch(m.viewer, m.period, m.t)
            except PicError:
                continue
        self.resumed_viewers = len(self.viewers.active(self.clock.now()))
        if self.resumed_viewers:
            self.log.info("resumed %d viewers", self.resumed_viewers)

    # --- viewers -------------------------------------------------------------------------------
    def watch(self, viewer: str, period: float | None) -> float:
        """A viewer wants images (every `period` s, or as before; default 15 s). Raises PicError."""
        return self.viewers.touch(viewer, period, self.clock.now())

    @on("pic.viewer")
    def on_viewer(self, msg: PicViewer) -> None:
        self.counts["viewer_messages"] += 1
        try:
            if msg.period == 0:
                self.viewers.leave(msg.viewer)
            else:
                self.watch(msg.viewer, msg.period)
        except PicError as e:
            self.counts["bad_viewer_messages"] += 1
            self.log.warning("pic.viewer from %s skipped: %s", msg.source or "?", e)

    def period(self) -> float | None:
        return self.viewers.period(self.clock.now())

    # --- asking the cameras --------------------------------------------------------------------
    @periodic("tick_period")
    async def tick(self) -> None:
        """Ask for a pair when the fastest active viewer's period has passed (idle when nobody watches)."""
        now = self.clock.now()
        if self.pending is not None and now - self.pending[1] >= self.settings.request_timeout:
            self.counts["timeouts"] += 1
            self.log.warning("camera request %s unanswered after %.1f s", self.pending[0], now - self.pending[1])
            self.pending = None
        if capture_due(now, self.period(), self.last_request, self.pending[1] if self.pending else None,
                       self.settings.request_timeout):
            await self.request(now)

    async def request(self, now: float | None = None) -> str:
        """Ask the cameras for one pair now; returns the request (= pair) id."""
        now = self.clock.now() if now is None else now
        self._n += 1
        rid = f"p{int(round(now * 1000))}-{self._n}"
        await self.publish("hw.camera.request", CameraRequest(t=now, id=rid, cameras=["onboard",
                                                                                  self.settings.scene_camera],
                                                              quality=self.settings.quality))
        self.counts["requests"] += 1
        self.last_request = now
        self.pending = (rid, now)
        return rid

    @on("hw.camera.frame")
    async def on_frame(self, msg: CameraFrame) -> None:
        if msg.error:
            self.counts["camera_errors"] += 1
            self.log.warning("camera %s: %s", msg.camera, msg.error)
            if self.pending and self.pending[0] == msg.id:
                self.pending = None
            return
        if not msg.id.startswith("p") or len(msg.jpeg) == 0 or not math.isfinite(msg.t):
            self.counts["skipped_frames"] += 1       # not one of ours, or empty
            return
        self.counts["frames"] += 1
        camera = "onboard" if msg.camera == "onboard" else "scene"
        frame = Frame(msg.id, camera, msg.camera_id, msg.t, np.asarray(msg.jpeg, dtype=np.uint8).tobytes(),
                      msg.width, msg.height)
        pair = self.pairing.add(frame, self.clock.now())
        if pair is None:
            return
        if self.pending and self.pending[0] == pair.id:
            self.pending = None
        await self.keep(pair)

    async def keep(self, pair: Pair) -> None:
        """Store a pair and announce it (pic.pair small; pic.images with the JPEGs)."""
        self.store.add(pair)
        self.counts["pairs"] += 1
        meta = pair.meta()
        await self.publish("pic.pair", PicPair(
            t=pair.t, id=pair.id, onboard_bytes=len(pair.onboard.jpeg), scene_bytes=len(pair.scene.jpeg),
            onboard_etag=pair.etags[0], scene_etag=pair.etags[1], scene_camera=pair.scene.camera_id,
            width=pair.onboard.width, height=pair.onboard.height, onboard_url=meta["onboard"]["url"],
            scene_url=meta["scene"]["url"]), maxlen=200)
        await self.publish("pic.images", PicImages(
            t=pair.t, id=pair.id, onboard_jpeg=np.frombuffer(pair.onboard.jpeg, dtype=np.uint8),
            scene_jpeg=np.frombuffer(pair.scene.jpeg, dtype=np.uint8), onboard_etag=pair.etags[0],
            scene_etag=pair.etags[1]), maxlen=self.settings.stream_len)

    # --- status --------------------------------------------------------------------------------
    def figures(self) -> dict:
        now = self.clock.now()
        active = self.viewers.active(now)
        latest = self.store.latest()
        return {"viewers": len(active), "resumed_viewers": self.resumed_viewers,
                "period": min(active.values()) if active else None,
                "default_period": DEFAULT_PERIOD, "period_bounds": [MIN_PERIOD, MAX_PERIOD],
                "pairs_kept": len(self.store), "latest": latest.id if latest else None,
                "latest_t": latest.t if latest else None, "waiting_frames": self.pairing.waiting,
                "pairing_dropped": self.pairing.dropped, "pairing_mismatched": self.pairing.mismatched,
                "pending": self.pending[0] if self.pending else None, **self.counts}

    def report(self) -> dict:
        r = super().report()
        r["pic_server"] = dict(self.counts)
        return r


def make_node(bus: Bus, clock: Clock, settings: PicServerSettings | None = None) -> PicServerNode:
    return PicServerNode(bus, clock, settings)
