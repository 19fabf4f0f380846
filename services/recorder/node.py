"""recorder node: the bus as MCAP files and as a live Foxglove WebSocket bridge (issue: robotics ecosystem).

It reads the topics an engineer looks at (scans, odometry, the belief, maps, the path, people, the
museum, images, the task ticker, and the simulator's truth on its own topic), converts each message to
Foxglove's well-known schemas (services/recorder/convert.py) and logs it on two foxglove-sdk contexts:
one whose sink is the MCAP file being recorded (everything, chunked and zstd-compressed, so memory stays
bounded for hour-long runs), one whose sink is the live WebSocket server (decimated to what a link allows).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, ClassVar, Literal

import foxglove
import numpy as np
from foxglove import channels as fc
from foxglove.mcap import MCAPCompression, MCAPWriteOptions
from pydantic import Field

from services.recorder import convert
from services.recorder.core import LIVE_PERIODS, RECORD_PERIODS, Decimator, MapMosaic
from shared.bus import Bus
from shared.clock import Clock
from shared.config import Settings
from shared.errors import InvalidInput
from shared.messages import (
    TOPICS,
    Belief,
    BoundaryUpdate,
    DetectedPeople,
    LaserScan,
    MapUpdate,
    Odometry,
    PlanPath,
    PlanValue,
    RangeScan,
    TasksState,
    Truth,
)
from shared.museum import cad_map, load_museum, museum_path
from shared.node import Node, on, periodic

_CHANNEL_TYPES = {name[:-len("Channel")]: getattr(fc, name) for name in dir(fc) if name.endswith("Channel")}


class RecorderSettings(Settings):
    env_prefix: ClassVar[str] = "RHINO_RECORDER_"
    side: Literal["onboard", "offboard"] = "offboard"
    live: bool = Field(True, description="serve the live Foxglove WebSocket bridge")
    live_host: str = Field("127.0.0.1", description="the bridge listens here (loopback: the operator's side)")
    live_port: int = Field(-1, ge=-1, le=65535,
                           description="the bridge's port (0: any free port; -1: the service's HTTP port + 25)")
    truth: bool = Field(True, description="record the simulator's truth on /sim/truth/* (never sent to the robot)")
    scene_period: float = Field(10.0, gt=0, description="the museum scene is repeated this often, s")
    grid_period: float = Field(1.0, gt=0, description="the integrated map is written at most this often, s")
    out_dir: str = Field("", description="where recordings go (default: <var_dir>/recordings)")
    compression: Literal["zstd", "lz4", "none"] = Field("zstd", description="how MCAP chunks are compressed")


SETTINGS = RecorderSettings


# every channel the recorder writes and its Foxglove schema (the live bridge advertises them all at start)
CHANNELS: dict[str, str] = {
    "/laser/scan": "LaserScan", "/sonar": "LaserScan", "/odom": "PoseInFrame", "/tf/odom": "FrameTransform",
    "/tf/map": "FrameTransform", "/tf_static": "FrameTransforms", "/localize/pose": "PoseInFrame",
    "/map/cad": "Grid", "/plan/value": "Grid",
    "/localize/hypotheses": "PosesInFrame", "/localize/uncertainty": "SceneUpdate", "/map/integrated": "Grid",
    "/boundary": "SceneUpdate", "/museum": "SceneUpdate", "/plan/path": "SceneUpdate", "/people": "SceneUpdate",
    "/tasks/log": "Log", "/sim/truth/pose": "PoseInFrame", "/sim/visitors": "SceneUpdate",
    "/camera/onboard": "CompressedImage", "/camera/scene": "CompressedImage",
}


class Sink:
    """One foxglove context with its typed channels; `subscribed` None means every channel is wanted."""

    def __init__(self, decimator: Decimator | None = None, subscribed: set[str] | None = None) -> None:
        self.ctx = foxglove.Context()
        self.channels: dict[str, Any] = {}
        self.decimator = decimator
        self.subscribed = subscribed
        self.messages = 0

    def channel(self, topic: str, metadata: dict[str, str] | None = None) -> Any:
        ch = self.channels.get(topic)
        if ch is None:
            ch = self.channels[topic] = _CHANNEL_TYPES[CHANNELS[topic]](topic, context=self.ctx,
                                                                         metadata=metadata or {})
        return ch

    def wants(self, topic: str, t: float) -> bool:
        if self.subscribed is not None and topic not in self.subscribed:
            return False
        return self.decimator is None or self.decimator.admit(topic, t)

    def log(self, topic: str, msg: Any, t: float, metadata: dict[str, str] | None = None) -> None:
        self.channel(topic, metadata).log(msg, log_time=convert.nanoseconds(t))
        self.messages += 1


class _Subscriptions:
    """foxglove ServerListener: which channels some live client subscribed to (called from the SDK's thread)."""

    def __init__(self) -> None:
        self.counts: dict[str, int] = {}
        self.topics: set[str] = set()

    def on_subscribe(self, client: Any, channel: Any) -> None:
        self.counts[channel.topic] = self.counts.get(channel.topic, 0) + 1
        self.topics.add(channel.topic)

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        n = self.counts.get(channel.topic, 1) - 1
        self.counts[channel.topic] = n
        if n <= 0:
            self.topics.discard(channel.topic)


def _range_metadata(msg: LaserScan | RangeScan) -> dict[str, str]:
    """What Foxglove's LaserScan lacks and a log reader needs: the range limits (a reading at range_max: no echo)."""
    return {"range_min": repr(float(msg.range_min)), "range_max": repr(float(msg.range_max))}


class RecorderNode(Node):
    name = "recorder"

    def __init__(self, bus: Bus, clock: Clock, settings: RecorderSettings | None = None) -> None:
        super().__init__(bus, clock)
        self.settings = s = settings or RecorderSettings()
        self.museum = load_museum(museum_path(s.museum))
        self.mosaic = MapMosaic()
        self.odom: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.sinks: list[Sink] = []
        self.recording: Sink | None = None
        self.writer: Any = None
        self.path: Path | None = None
        self.started_t: float | None = None
        self.recordings: list[dict] = []
        self.live: Sink | None = None
        self.server: Any = None
        self.skipped = 0
        self.live_error = ""
        self._cad: tuple | None = None
        self._grid_t = -math.inf
        self._scene_t = -math.inf
        if "hw.camera.frame" in TOPICS:
            self.subscribe("hw.camera.frame", self.on_camera_frame)

    # --- sinks -----------------------------------------------------------------------------------
    async def setup(self) -> None:
        if self.settings.live and self.live is None:
            try:
                self.start_live()
            except (OSError, RuntimeError) as e:   # a port in use must not take the recorder down
                self.live_error = f"{type(e).__name__}: {e}"
                self.live = None
                self.log.error("live bridge not started: %s", self.live_error)

    async def teardown(self) -> None:
        self.stop_recording()
        if self.server is not None:
            self.server.stop()
            self.server = None
            self.sinks = [k for k in self.sinks if k is not self.live]
            self.live = None

    def start_live(self) -> int:
        """Serve the live bridge (every channel advertised; converted only while a client subscribes)."""
        subs = _Subscriptions()
        self.live = Sink(Decimator(dict(LIVE_PERIODS)), subscribed=subs.topics)
        for topic in CHANNELS:
            self.live.channel(topic)
        port = self.settings.live_port if self.settings.live_port >= 0 else 0
        self.server = foxglove.start_server(name="rhino", host=self.settings.live_host, port=port,
                                            context=self.live.ctx, server_listener=subs)
        self.sinks.append(self.live)
        self._scene_t = -math.inf
        return self.server.port

    def start_recording(self, path: str | Path | None = None) -> dict:
        """Start writing an MCAP file (refused while one is being written)."""
        if self.recording is not None:
            raise InvalidInput(f"already recording to {self.path}; stop it first")
        if path is None:
            d = Path(self.settings.out_dir or Path(self.settings.var_dir) / "recordings")
            d.mkdir(parents=True, exist_ok=True)
            path = d / time.strftime("rhino-%Y%m%d-%H%M%S.mcap")
        path = Path(path)
        if path.suffix != ".mcap":
            raise InvalidInput(f"a recording is an .mcap file, got {path.name!r}")
        sink = Sink(Decimator(dict(RECORD_PERIODS)))
        codec = {"zstd": MCAPCompression.Zstd, "lz4": MCAPCompression.Lz4, "none": None}[self.settings.compression]
        opts = MCAPWriteOptions(compression=codec, chunk_size=1 << 20, compression_threads=0)
        self.writer = foxglove.open_mcap(path, allow_overwrite=True, context=sink.ctx, writer_options=opts)
        self.recording, self.path, self.started_t = sink, path, self.clock.now()
        self.sinks.append(sink)
        self._scene_t = -math.inf
        self._grid_t = -math.inf
        self.mosaic.dirty = self.mosaic.cells is not None
        self._static(self.clock.now())
        return self.recording_info()

    def stop_recording(self) -> dict | None:
        if self.recording is None:
            return None
        self.writer.close()
        info = self.recording_info()
        info["bytes"] = self.path.stat().st_size if self.path.exists() else 0
        self.recordings.append(info)
        self.sinks = [k for k in self.sinks if k is not self.recording]
        self.recording = self.writer = None
        return info

    def recording_info(self) -> dict:
        if self.recording is None:
            return {"recording": False}
        return {"recording": True, "path": str(self.path), "started_t": self.started_t,
                "messages": self.recording.messages, "channels": sorted(self.recording.channels)}

    def _log(self, topic: str, make: Callable[[], Any], t: float, metadata: dict[str, str] | None = None) -> None:
        """Convert (only if some sink wants this topic now) and log to every sink that does."""
        wanting = [k for k in self.sinks if k.wants(topic, t)]
        if not wanting:
            return
        msg = make()
        if msg is None:
            return
        for sink in wanting:
            sink.log(topic, msg, t, metadata)

    def _static(self, t: float) -> None:
        if not self.sinks:
            return
        self._scene_t = t
        self._log("/museum", lambda: convert.museum_scene(t, self.museum), t)
        self._log("/tf_static", lambda: convert.static_transforms(t), t)
        self._log("/map/cad", lambda: self._cad_grid(t), t)

    def _cad_grid(self, t: float) -> Any:
        if self._cad is None:
            cad = cad_map(self.museum, 0.1)
            self._cad = (cad.occupancy(), (cad.grid.origin_x, cad.grid.origin_y), cad.grid.resolution)
        cells, origin, res = self._cad
        return convert.occupancy_grid(t, cells, origin, res)

    # --- handlers --------------------------------------------------------------------------------
    @on("laser.scan")
    def on_scan(self, msg: LaserScan) -> None:
        if self.sinks:
            self._log("/laser/scan", lambda: convert.laser_scan(msg), msg.t, _range_metadata(msg))

    @on("sonar")
    def on_sonar(self, msg: RangeScan) -> None:
        if self.sinks:
            self._log("/sonar", lambda: convert.laser_scan(msg, frame=convert.BASE), msg.t, _range_metadata(msg))

    @on("odom")
    def on_odom(self, msg: Odometry) -> None:
        self.odom = (msg.x, msg.y, msg.theta)
        if self.sinks:
            self._log("/tf/odom", lambda: convert.odom_transform(msg), msg.t)
            self._log("/odom", lambda: convert.pose_in_frame(msg.t, msg, convert.ODOM), msg.t)

    @on("localize.belief", start="new")
    def on_belief(self, msg: Belief) -> None:
        if not self.sinks:
            return
        self._log("/tf/map", lambda: convert.map_to_odom(msg, self.odom), msg.t)
        self._log("/localize/pose", lambda: convert.pose_in_frame(msg.t, msg.pose, convert.MAP), msg.t)
        self._log("/localize/hypotheses", lambda: convert.hypotheses(msg), msg.t)
        self._log("/localize/uncertainty", lambda: convert.uncertainty_ellipse(msg), msg.t)

    @on("map.update", start="new")
    def on_map(self, msg: MapUpdate) -> None:
        ok = self.mosaic.apply(msg.ix0, msg.iy0, msg.ix1, msg.iy1, np.asarray(msg.cells), msg.resolution,
                               (msg.origin_x, msg.origin_y), (msg.ny, msg.nx), msg.full)
        if not ok:
            self.skipped += 1
            return
        if self.sinks and msg.t - self._grid_t >= self.settings.grid_period:
            self._write_grid(msg.t)

    def _write_grid(self, t: float) -> None:
        self._grid_t = t
        self.mosaic.dirty = False
        self._log("/map/integrated", lambda: convert.occupancy_grid(t, self.mosaic.cells, self.mosaic.origin,
                                                           self.mosaic.resolution), t)

    @on("map.boundary", start="new")
    def on_boundary(self, msg: BoundaryUpdate) -> None:
        if self.sinks:
            self._log("/boundary", lambda: convert.boundary(msg), msg.t)

    @on("plan.path", latest_only=True, start="new")
    def on_path(self, msg: PlanPath) -> None:
        if self.sinks:
            self._log("/plan/path", lambda: convert.path_line(msg), msg.t)

    @on("plan.value", latest_only=True)
    def on_value(self, msg: PlanValue) -> None:
        if self.sinks:
            self._log("/plan/value", lambda: convert.value_grid(msg), msg.t)

    @on("detection.people", latest_only=True, start="new")
    def on_people(self, msg: DetectedPeople) -> None:
        if self.sinks:
            xy = np.asarray(msg.tracks, dtype=np.float64).reshape(-1, 6)[:, :2]
            self._log("/people", lambda: convert.people(msg.t, xy, msg.ids, "people", (1.0, 0.5, 0.1, 0.8)), msg.t)

    @on("tasks.state", start="new")
    def on_tasks(self, msg: TasksState) -> None:
        if self.sinks and msg.text:
            self._log("/tasks/log", lambda: convert.mode_log(msg.t, msg.text, "tasks"), msg.t)

    @on("sim.truth")
    def on_truth(self, msg: Truth) -> None:
        if not (self.sinks and self.settings.truth):
            return
        self._log("/sim/truth/pose", lambda: convert.pose_in_frame(msg.t, msg.pose, convert.MAP), msg.t)
        self._log("/sim/visitors", lambda: convert.people(msg.t, msg.visitors, range(len(msg.visitors)), "visitors",
                                                  (0.3, 0.8, 0.3, 0.6)), msg.t)

    def on_camera_frame(self, msg: Any) -> None:
        if self.sinks and not getattr(msg, "error", "") and len(msg.jpeg):
            cam = "onboard" if str(msg.camera).startswith("onboard") else "scene"
            self._log(f"/camera/{cam}", lambda: convert.compressed_image(msg.t, bytes(np.asarray(msg.jpeg, np.uint8)),
                                                                 f"camera_{cam}"), msg.t)

    @periodic(1.0)
    def housekeeping(self) -> None:
        now = self.clock.now()
        if self.sinks and now - self._scene_t >= self.settings.scene_period:
            self._static(now)
        if self.sinks and self.mosaic.dirty and now - self._grid_t >= self.settings.grid_period:
            self._write_grid(now)

    def figures(self) -> dict:
        live = None
        if self.live is not None:
            live = {"port": self.server.port if self.server else None, "messages": self.live.messages,
                    "decimated": dict(self.live.decimator.dropped)}
        if live is None and self.live_error:
            live = {"error": self.live_error}
        return {"recording": self.recording_info(), "recordings": self.recordings[-10:], "live": live,
                "skipped_map_updates": self.skipped}


def make_node(bus: Bus, clock: Clock, settings: RecorderSettings | None = None) -> RecorderNode:
    return RecorderNode(bus, clock, settings)
