"""tasks node: GOLOG/GOLEX task control on the bus (§4.3, §5.1, §5.2).

In: tasks.request (work topic, consumer group `tasks`: add, cancel, tour, the operator's pause/resume),
interaction.buttons (work topic, group `tasks`), plan.path and localize.belief (monitoring),
plan.distances.reply (the travel costs).
Out: the directives of GOLEX's macros (interaction.pantilt/sound/say/screen, colli.mode, colli.turn,
plan.goal, plan.distances.request), tasks.state on every change and every second, and tasks.journal.

Durability: a request is acknowledged only after the journal holds it. tasks.journal carries a full
snapshot of the queue, the remaining GOLOG program, the schedule and the action in progress after each
change; on start the newest one is read back (bus.latest), so a kill -9 loses nothing and the restarted
service takes the action in progress up again (no item lost, none visited twice).
"""

from __future__ import annotations

import asyncio
import math
from typing import ClassVar, Literal

import numpy as np
from pydantic import Field

from services.tasks.domain import HOME, Places, library
from services.tasks.golex import GolexParams, Inputs, PathInfo, PoseInfo, TaskControl
from shared.bus import Bus, BusError
from shared.clock import Clock
from shared.config import Settings
from shared.messages import Belief, DistanceReply, PlanPath, TourRequest
from shared.museum import load_museum, museum_path, solid_clearance
from shared.node import Node, on, periodic
from shared.requests import InvalidRequest, keys_of, validate_items, validate_tour, validate_user
from shared.robot import DEFAULT_ROBOT

REQUESTS = "tasks.request"
BUTTONS = "interaction.buttons"
JOURNAL = "tasks.journal"
GROUP = "tasks"


class TasksSettings(Settings):
    env_prefix: ClassVar[str] = "RHINO_TASKS_"
    side: Literal["onboard", "offboard"] = "offboard"
    period: float = Field(0.25, gt=0, le=5, description="s between GOLEX decisions")
    state_every_s: float = Field(1.0, gt=0, le=60, description="tasks.state at least this often, s")
    consumer: str = Field("tasks-1", min_length=1, max_length=64, description="consumer name in the groups")
    claim_idle_s: float = Field(30.0, gt=0, description="requests pending this long at another consumer are taken")
    web_v_max: float = Field(0.4, ge=0.3, le=0.5, description="m/s of web tours (§5.2)")
    guide_v_max: float = Field(0.8, gt=0, le=1.5, description="m/s of on-board tours")
    camera_stop_s: float = Field(30.0, ge=0, le=300, description="s at each web item for the camera images")
    offer_s: float = Field(5.0, gt=0, le=60, description="s the visitors have to press 'more' (§5.1)")
    unreachable_s: float = Field(15.0, gt=0, le=600, description="plan unreachable this long: skip the item")
    alt_after_s: float = Field(2.0, gt=0, le=600, description="a goal refused this long: a free pose near it")
    near_m: float = Field(1.0, ge=0, le=3, description="this close to an item's pose and no nearer ...")
    near_wait_s: float = Field(10.0, gt=0, le=300, description="... for this long (visitors on it): explain there")
    tour_wait_s: float = Field(60.0, gt=0, le=600, description="a tour's exhibit without room: wait this long")
    stall_s: float = Field(90.0, gt=0, le=3600, description="no progress this long: skip the item")
    drive_timeout_s: float = Field(900.0, gt=0, le=7200)
    turn_timeout_s: float = Field(20.0, gt=0, le=120)
    entropy_max: float = Field(6.0, gt=0, description="nats: above this the tour pauses (localization lost)")
    entropy_ok: float = Field(4.0, gt=0, description="nats: below this it goes on")
    exact_limit: int = Field(12, ge=0, le=14, description="pending items planned exactly (A*)")
    k: int = Field(3, ge=1, le=20, description="beyond: GOLOG's choice limited to the k nearest")
    distance_wait_s: float = Field(20.0, gt=0, le=600)
    defer_s: float = Field(600.0, ge=0, le=3600, description="an item without a path this long is skipped")
    retry_s: float = Field(15.0, gt=0, le=600, description="distances to such items asked for again this often")
    journal_keep: int = Field(20, ge=2, le=1000, description="snapshots kept on tasks.journal")


SETTINGS = TasksSettings


class TasksNode(Node):
    name = "tasks"

    def __init__(self, bus: Bus, clock: Clock, settings: TasksSettings | None = None) -> None:
        super().__init__(bus, clock)
        self.settings = s = settings or TasksSettings()
        self.period = s.period
        self.museum = load_museum(museum_path(s.museum))
        self.params = GolexParams(web_v_max=s.web_v_max, guide_v_max=s.guide_v_max, camera_stop_s=s.camera_stop_s,
                                  offer_s=s.offer_s, unreachable_s=s.unreachable_s, stall_s=s.stall_s,
                                  drive_timeout_s=s.drive_timeout_s, turn_timeout_s=s.turn_timeout_s,
                                  entropy_max=s.entropy_max, entropy_ok=s.entropy_ok, exact_limit=s.exact_limit,
                                  k=s.k, distance_wait_s=s.distance_wait_s, defer_s=s.defer_s, retry_s=s.retry_s,
                                  alt_after_s=s.alt_after_s, tour_wait_s=s.tour_wait_s, near_m=s.near_m,
                                  near_wait_s=s.near_wait_s,
                                  robot_radius=DEFAULT_ROBOT.radius)
        library(Places([HOME], np.zeros((1, 1))))      # the GOLOG programs load, or the service does not start
        self.control = TaskControl(self.museum, self.params)
        # GOLEX's search for a free pose near an item (golex._candidates) calls a numba kernel: its first call
        # loads the compiled cache (0.4-1.3 s CPU). Loaded here at start, not in a cycle: in the chaos run of
        # issue 18 it blocked a restarted tasks' event loop 5.4 s under load, and GET /requests timed out.
        solid_clearance(self.museum, np.zeros((1, 2)))
        self.path: PathInfo | None = None
        self.pose: PoseInfo | None = None
        self.results: dict[str, dict] = {}       # request id -> what became of it (for the HTTP adapter)
        self._journal: dict | None = None
        self._sig: tuple | None = None
        self._state_t = -math.inf
        self.counts = {"requests": 0, "duplicates": 0, "refused": 0, "presses": 0, "malformed": 0,
                       "journal_writes": 0, "restored": 0, "refused_paused": 0, "operator_pauses": 0}
        # In real time GOLEX's step (GOLOG's search: up to ~100 ms CPU with a long queue) runs in a worker
        # thread, so the HTTP answers on this event loop are not held up by it; what changes the control is
        # serialised by the lock. In lockstep (`rhino deploy`) it runs inline: the same result, no thread hop.
        self.threaded = False
        self._lock: asyncio.Lock | None = None

    async def start(self) -> None:
        self.threaded = True
        await super().start()

    def _control_lock(self) -> asyncio.Lock:
        if self._lock is None:
            self._lock = asyncio.Lock()
        return self._lock

    async def setup(self) -> None:
        for q in (REQUESTS, BUTTONS):
            await self.bus.create_group(q, GROUP)
        env = await self.bus.latest(JOURNAL)
        if env is not None and isinstance(env.msg, dict) and env.msg.get("version") == 1:
            self.control.restore(env.msg)
            self._journal = env.msg
            self.counts["restored"] = 1
            self.log.info("journal restored: %d pending items, program %r, action %s",
                          len(self.control.queue.pending()), self.control.program,
                          self.control.current.action if self.control.current else None)

    # --- monitoring inputs -----------------------------------------------------------------------
    @on("plan.path", latest_only=True, start="latest")
    def on_path(self, msg: PlanPath) -> None:
        if not isinstance(msg.label, str) or (msg.cost == msg.cost) is False:
            self._malformed("plan.path with a NaN cost")
            return
        self.path = PathInfo(msg.state, msg.label, float(msg.cost), msg.t, bool(msg.goal_blocked))

    @on("localize.belief", latest_only=True, start="latest")
    def on_belief(self, msg: Belief) -> None:
        p = msg.pose
        if not all(math.isfinite(v) for v in (p.x, p.y, p.theta, msg.entropy)):
            self._malformed("localize.belief with a non-finite pose or entropy")
            return
        self.pose = PoseInfo(p.x, p.y, p.theta, msg.entropy, msg.t)

    @on("plan.distances.reply")
    async def on_distances(self, msg: DistanceReply) -> None:
        async with self._control_lock():       # not while a step runs in the worker thread
            self.control.on_distances(msg.query_id, msg.matrix, self.clock.now(), msg.error, list(msg.blocked))

    def _malformed(self, why: str) -> None:
        self.counts["malformed"] += 1
        self.log.warning("skipped: %s", why)

    # --- requests --------------------------------------------------------------------------------
    def apply(self, req: TourRequest, now: float) -> dict:
        """Store one request in the queue (validated again: the stream is open to every service)."""
        key = req.request_id if req.kind != "cancel" else f"cancel:{req.request_id}"
        if key in self.results:
            self.counts["duplicates"] += 1
            return self.results[key]
        try:
            if req.kind == "add":
                user = validate_user(req.user)
                keys = keys_of(validate_items(self.museum, [i.model_dump() for i in req.items], req.origin))
                added = self.control.add_request(req.request_id, user, keys, req.origin, now, req.idempotency_key)
                if added.refused:
                    self.counts["refused_paused"] += 1
                    res = {"ok": False, "id": added.record.id, "field": "request", "reason": added.refused,
                           "code": "out_of_service"}
                else:
                    self.counts["duplicates" if added.duplicate else "requests"] += 1
                    res = {"ok": True, "id": added.record.id, "duplicate": added.duplicate,
                           "merged": list(added.merged)}
            elif req.kind == "pause":
                self.control.queue.hold(req.reason)
                self.counts["operator_pauses"] += 1
                self.log.info("paused by the operator: %s", self.control.queue.held)
                res = {"ok": True, "id": req.request_id, "held": self.control.queue.held}
            elif req.kind == "resume":
                self.control.queue.release()
                self.control.dirty = True          # plan the kept queue from where the robot is now
                res = {"ok": True, "id": req.request_id, "held": ""}
            elif req.kind == "cancel":
                if self.control.queue.get(req.request_id) is None:
                    raise InvalidRequest("request_id", f"no request {req.request_id!r}")
                res = {"ok": True, "id": req.request_id, "dropped": self.control.cancel_request(req.request_id, now)}
            else:
                validate_tour(self.museum, req.tour)
                why = self.control.start_tour(req.tour, now)
                res = {"ok": not why, "id": req.request_id, "reason": why}
        except InvalidRequest as e:
            self.counts["refused"] += 1
            self.log.warning("tasks.request %s refused: %s", req.request_id, e)
            res = {"ok": False, "id": req.request_id, "field": e.field, "reason": e.reason}
        self.results[key] = res
        while len(self.results) > 2000:
            self.results.pop(next(iter(self.results)))
        return res

    async def _take(self, queue: str) -> list:
        try:
            envs = await self.bus.consume(queue, GROUP, self.settings.consumer, count=50)
            if not envs:
                envs = await self.bus.claim_stale(queue, GROUP, self.settings.consumer, self.settings.claim_idle_s)
        except BusError as e:
            self.log.warning("reading %s failed: %s", queue, e)
            return []
        return envs

    # --- the cycle -------------------------------------------------------------------------------
    @periodic("period")
    async def cycle(self) -> None:
        """Take requests and presses, let GOLEX decide, publish its directives, journal, then acknowledge."""
        async with self._control_lock():
            await self._cycle()

    async def _cycle(self) -> None:
        now = self.clock.now()
        reqs = await self._take(REQUESTS)
        for env in reqs:
            self.apply(env.msg, now)
        presses = await self._take(BUTTONS)
        colours = [env.msg.colour for env in presses]
        self.counts["presses"] += len(colours)
        inputs = Inputs(self.path, self.pose, colours)
        if self.threaded:
            directives = await asyncio.to_thread(self.control.step, now, inputs)
        else:
            directives = self.control.step(now, inputs)
        for topic, msg in directives:
            msg.t = now
            await self.publish(topic, msg)
        await self._write_journal(now)
        if reqs:
            await self.bus.ack(REQUESTS, GROUP, *[e.id for e in reqs])
        if presses:
            await self.bus.ack(BUTTONS, GROUP, *[e.id for e in presses])
        sig = self.control.signature()
        if sig != self._sig or now - self._state_t >= self.settings.state_every_s - 1e-9:
            await self.publish("tasks.state", self.control.state_message(now))
            self._sig, self._state_t = sig, now

    async def _write_journal(self, now: float) -> None:
        snap = self.control.snapshot()
        if snap != self._journal:
            await self.bus.publish(JOURNAL, {**snap, "t": now}, maxlen=self.settings.journal_keep)
            self._journal = snap
            self.counts["journal_writes"] += 1

    # --- status ----------------------------------------------------------------------------------
    def figures(self) -> dict:
        c = self.control
        return {"mode": c.mode(), "program": c.program, "text": c.text, "tour": c.tour, "location": c.location,
                "pending_items": len(c.queue.pending()), "open_requests": len(c.queue.open_requests()),
                "current": list(c.current.action) if c.current else None, "todo": [list(a) for a in c.todo],
                "distances": c.dist_source, "last_plan_ms": round(c.last_plan_ms, 3), "paused": c.paused,
                "held": c.queue.held,
                **c.counts, **self.counts}

    def report(self) -> dict:
        r = super().report()
        r["tasks"] = {**self.control.counts, **self.counts}
        return r


def make_node(bus: Bus, clock: Clock, settings: TasksSettings | None = None) -> TasksNode:
    return TasksNode(bus, clock, settings)
