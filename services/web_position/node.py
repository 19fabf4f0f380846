"""web_position node (positionServer, §5.2): reads the bus once for every viewer and pushes the live state
every 0.3 s (plus an event at once when the robot reaches or leaves an exhibit); puts the web visitors'
requests on tasks.request and the kiosk's button presses on hw.buttons; keeps the forum.

Inputs: localize.belief (never the simulator's truth), plan.path, detection.people, tasks.state,
interaction.state, hw.speaker, colli.state, map.boundary, map.obstacles.reply and router.link (the operator
page), web.forum. The operator's obstacle-server and link commands go out on map.obstacles.cmd and
router.cmd (the bus, never another service's HTTP).
"""

from __future__ import annotations

import asyncio
import json
import os
import subprocess
import time
from pathlib import Path
from typing import Any, ClassVar, Literal

from pydantic import Field

from services.web_position import speech
from services.web_position.core import (
    Awaiting,
    Forum,
    Submitted,
    decimate_path,
    event_json,
    exhibit_index,
    live_state,
    onboard_json,
    queue_json,
)
from services.web_position.fanout import Fanout, NaiveFanout
from shared.bus import Bus
from shared.clock import Clock
from shared.config import Settings
from shared.messages import (
    Belief,
    BoundaryUpdate,
    ColliState,
    DetectedPeople,
    ForumPost,
    InteractionState,
    LinkCommand,
    LinkState,
    ObstacleCommand,
    ObstacleState,
    PlanPath,
    SpeakerState,
    TasksState,
    TourRequest,
)
from shared.museum import load_museum, museum_path
from shared.node import Node, on, periodic

EVENTS = ("arrived", "left", "skipped", "done")


class WebPositionSettings(Settings):
    env_prefix: ClassVar[str] = "RHINO_WEB_POSITION_"
    _own_names: ClassVar[dict[str, str]] = {"operator_token": "RHINO_OPERATOR_TOKEN", "demo": "RHINO_DEMO"}
    side: Literal["onboard", "offboard"] = "offboard"
    period: float = Field(0.3, gt=0.01, le=10, description="live feed period, wall seconds (§5.2: 0.3 s)")
    fanout: Literal["latest_slot", "naive"] = Field("latest_slot", description="naive: the bench's baseline")
    raw_frames: bool = Field(True, description="write each update's one pre-built frame straight to the sockets "
                             "(False: every send through ASGI)")
    chunk: int = Field(500, ge=1, le=200_000, description="a state goes out to this many viewers per turn of "
                       "the loop (an event waits for one slice at most)")
    max_buffer_kb: int = Field(256, ge=1, le=65_536, description="a viewer with more unsent KiB skips states")
    drop_after_s: float = Field(10.0, gt=0, le=300, description="a client whose send hangs this long is dropped")
    max_clients: int = Field(20_000, ge=1, le=200_000)
    ws_per_client: int = Field(100, ge=1, le=200_000, description="live connections one address may hold")
    request_rate: float = Field(0.5, gt=0, le=1000, description="requests per second per client (sustained)")
    request_burst: float = Field(6, ge=1, le=10_000)
    forum_rate: float = Field(0.2, gt=0, le=1000, description="forum posts per second per client")
    forum_burst: float = Field(3, ge=1, le=10_000)
    kiosk_rate: float = Field(2.0, gt=0, le=1000, description="kiosk button presses per second per client")
    kiosk_burst: float = Field(6, ge=1, le=10_000)
    max_body_bytes: int = Field(16_384, ge=256, le=1_048_576, description="larger request bodies get 413")
    operator_token: str = Field("", max_length=256, description="RHINO_OPERATOR_TOKEN; empty: operator routes off")
    demo: bool = Field(False, description="RHINO_DEMO: simulated visitors and web users (on under `rhino up`)")
    demo_request_every_s: float = Field(25.0, gt=0, le=3600, description="mean time between demo web requests")
    demo_button_every_s: float = Field(90.0, gt=0, le=3600, description="mean time between demo button presses")
    demo_start_s: float = Field(3.0, ge=0, le=600, description="first demo request after this, s")
    pic_server_url: str = Field("", description="default RHINO_URL_PIC_SERVER or http://127.0.0.1:8717")
    command_timeout_s: float = Field(3.0, gt=0, le=60, description="wait this long for the map's answer, s")
    self_url: str = Field("", description="where the demo's web users reach this service (RHINO_URL_WEB_POSITION)")
    speech: bool = Field(True, description="record the robot's speech with espeak-ng for the kiosk page")

    @classmethod
    def env_name(cls, field: str) -> str:
        return cls._own_names.get(field) or super().env_name(field)


SETTINGS = WebPositionSettings


class WebPositionNode(Node):
    name = "web_position"

    def __init__(self, bus: Bus, clock: Clock, settings: WebPositionSettings | None = None) -> None:
        super().__init__(bus, clock)
        self.settings = s = settings or WebPositionSettings()
        # the feed's period is the viewers' (wall) time, whatever the clock's scale
        self.tick_period = s.period * float(getattr(clock, "scale", 1.0))
        self.museum = load_museum(museum_path(s.museum))
        self.exhibits = exhibit_index(self.museum)
        fan = NaiveFanout if s.fanout == "naive" else Fanout
        self.fanout: Fanout = fan(s.drop_after_s, s.max_clients, s.ws_per_client, s.max_buffer_kb * 1024)
        self.belief: Belief | None = None
        self.path: PlanPath | None = None
        self.path_points: list[list[float]] = []
        self.people: DetectedPeople | None = None
        self.tasks: TasksState | None = None
        self.interaction: InteractionState | None = None
        self.speaker: SpeakerState | None = None
        self.colli: ColliState | None = None
        self.boundary: BoundaryUpdate | None = None
        self.link: LinkState | None = None
        self._answers: dict[str, asyncio.Future] = {}     # map.obstacles.cmd id -> its map.obstacles.reply answer
        self.awaiting = Awaiting()
        self.forum = Forum()
        self.seq = 0
        self.clip_for: dict[str, str] = {}
        self.speech_dir = Path(s.var_dir) / "speech"
        self._speech_lock = asyncio.Lock()
        self._bg: set[asyncio.Task] = set()
        self.counts = {"requests": 0, "requests_duplicate": 0, "presses": 0, "forum_posts": 0, "ws_malformed": 0,
                       "ws_oversized": 0, "events": 0, "clips": 0}
        self._idem: dict[str, str] = {}
        self._enqueuing: dict[str, asyncio.Event] = {}   # keys whose first request is being put on the bus

    # --- inputs --------------------------------------------------------------------------------
    @on("localize.belief", latest_only=True, start="latest")
    def on_belief(self, msg: Belief) -> None:
        self.belief = msg

    @on("plan.path", latest_only=True, start="latest")
    def on_path(self, msg: PlanPath) -> None:
        self.path = msg
        self.path_points = decimate_path(msg.points) if msg.state in ("ok", "planning") else []

    @on("detection.people", latest_only=True, start="latest")
    def on_people(self, msg: DetectedPeople) -> None:
        self.people = msg

    @on("tasks.state", start="latest")
    async def on_tasks(self, msg: TasksState) -> None:
        self.tasks = msg
        self.awaiting.reconcile(msg)
        if msg.event in EVENTS:
            self.seq += 1
            self.counts["events"] += 1
            frame = json.dumps(event_json(self.seq, time.time(), msg, self.exhibits), separators=(",", ":"))
            if isinstance(self.fanout, NaiveFanout):
                await self._naive_send(frame)
            else:
                self.fanout.broadcast(frame, event=True)

    @on("interaction.state", latest_only=True, start="latest")
    def on_interaction(self, msg: InteractionState) -> None:
        self.interaction = msg
        if msg.speaker is not None:
            self._want_clip(msg.speaker)

    @on("hw.speaker", start="latest")
    def on_speaker(self, msg: SpeakerState) -> None:
        self.speaker = msg
        self._want_clip(msg)

    @on("colli.state", latest_only=True, start="latest")
    def on_colli(self, msg: ColliState) -> None:
        self.colli = msg

    @on("map.boundary", start="latest")
    def on_boundary(self, msg: BoundaryUpdate) -> None:
        self.boundary = msg

    @on("router.link", latest_only=True, start="latest")
    def on_link(self, msg: LinkState) -> None:
        self.link = msg

    @on("map.obstacles.reply")
    def on_obstacles(self, msg: ObstacleState) -> None:
        fut = self._answers.pop(msg.command_id, None)
        if fut is not None and not fut.done():
            fut.set_result(msg)

    async def obstacle_command(self, cmd: ObstacleCommand) -> ObstacleState | None:
        """Send the operator's command to the obstacle-server (map) over the bus; its answer, or None if none
        came within `command_timeout_s`."""
        fut = asyncio.get_running_loop().create_future()
        self._answers[cmd.id] = fut
        try:
            await self.publish("map.obstacles.cmd", cmd, maxlen=200)
            return await asyncio.wait_for(fut, self.settings.command_timeout_s)
        except TimeoutError:
            return None
        finally:
            self._answers.pop(cmd.id, None)

    async def link_command(self, cmd: LinkCommand) -> None:
        """The operator's link command for the router (it reads router.cmd off board; nothing crosses)."""
        await self.publish("router.cmd", cmd, maxlen=200)

    @on("web.forum", start="all")
    def on_forum(self, msg: ForumPost) -> None:
        self.forum.add({"post_id": msg.post_id, "parent": msg.parent, "author": msg.author, "title": msg.title,
                        "text": msg.text, "t": msg.t})

    # --- speech clips for the kiosk ----------------------------------------------------------------
    def _want_clip(self, sp: SpeakerState) -> None:
        if not self.settings.speech or sp.kind != "speech" or not sp.text or sp.text in self.clip_for:
            return
        if not speech.available() or not self.running:
            return
        task = asyncio.get_running_loop().create_task(self._record(sp.text))
        self._bg.add(task)
        task.add_done_callback(self._bg.discard)

    async def _record(self, text: str) -> None:
        async with self._speech_lock:
            try:
                path = await asyncio.to_thread(speech.record, text, self.speech_dir)
            except (OSError, subprocess.SubprocessError) as e:
                self.log.warning("recording a clip failed (captions only): %s", e)
                return
            if path is not None:
                self.clip_for[text] = path.stem
                self.counts["clips"] += 1
                if len(self.clip_for) > 1000:
                    self.clip_for.pop(next(iter(self.clip_for)))

    # --- the feed --------------------------------------------------------------------------------
    def state(self) -> dict[str, Any]:
        """The live state now (what the next update carries)."""
        queue = queue_json(self.tasks, self.awaiting, self.exhibits)
        onboard = onboard_json(self.interaction, self.speaker, self.clip_for)
        return live_state(self.seq, time.time(), self.belief, self.tasks, self.path, self.people, onboard, queue,
                          self.exhibits, self.path_points)

    @periodic("tick_period")
    async def tick(self) -> None:
        if not len(self.fanout):
            return
        self.seq += 1
        st = self.state()
        if isinstance(self.fanout, NaiveFanout):
            await self.fanout.broadcast_state(st)
        else:
            await self.fanout.broadcast_state(json.dumps(st, separators=(",", ":")), self.settings.chunk)

    async def _naive_send(self, frame: str) -> None:
        for c in list(self.fanout.clients):
            await c.send(frame)

    def out_of_service(self) -> str:
        """Why the robot takes no requests now (tasks.state: the operator paused tasks for a battery change, §6);
        "" when it does."""
        return self.tasks.out_of_service if self.tasks is not None else ""

    # --- outputs ---------------------------------------------------------------------------------
    async def submit(self, req: TourRequest) -> tuple[str, bool]:
        """Enqueue a validated request on tasks.request (durable); (request_id, False) for a repeated key."""
        key = req.idempotency_key
        while key and key in self._enqueuing:        # a retry while the first try waits for a slow bus
            await self._enqueuing[key].wait()
        if key and key in self._idem:
            self.counts["requests_duplicate"] += 1
            return self._idem[key], False
        if key:
            self._enqueuing[key] = asyncio.Event()
        try:
            await self.bus.enqueue("tasks.request", req)
            if key:
                self._idem[key] = req.request_id
        finally:
            if key:
                self._enqueuing.pop(key).set()
        self.counts["requests"] += 1
        if req.idempotency_key and len(self._idem) > 5000:
            self._idem.pop(next(iter(self._idem)))
        if req.kind == "add":
            self.awaiting.add(Submitted(req.request_id, req.user, list(req.items), req.t))
        return req.request_id, True

    async def start(self) -> None:
        """Real time: the handlers, and the demo driver when RHINO_DEMO is on (never in lockstep)."""
        await super().start()
        if self.settings.demo:
            from services.web_position.demo import run_demo

            url = self.settings.self_url or os.environ.get("RHINO_URL_WEB_POSITION", "")
            if not url:
                self.log.warning("demo on but no URL of this service (RHINO_URL_WEB_POSITION): demo off")
                return
            task = asyncio.get_running_loop().create_task(run_demo(self, url), name="web_position.demo")
            self._bg.add(task)
            self.log.info("demo on: simulated visitors and web users (RHINO_DEMO=0 turns it off)")

    async def teardown(self) -> None:
        for t in list(self._bg):
            t.cancel()
        for c in list(self.fanout.clients):
            self.fanout.remove(c)

    def figures(self) -> dict:
        f = self.fanout
        return {"clients": len(f), "fanout": f.name, **f.counts, **self.counts,
                "fanout_cpu_us_per_client": round(1e6 * f.cpu_s / f.handled, 3) if f.handled else None,
                "seq": self.seq, "forum": len(self.forum.posts), "awaiting": len(self.awaiting.requests)}


def make_node(bus: Bus, clock: Clock, settings: WebPositionSettings | None = None) -> WebPositionNode:
    return WebPositionNode(bus, clock, settings)
