"""GOLEX (§4.3, Table 5): the runtime between GOLOG's plans and the robot, as a pure decision core.

`TaskControl.step(now, inputs)` says what to do next given the queue, the schedule, the action in
progress and what the robot reports (plan.path, localize.belief, button presses); it returns the
directives to publish (topic, message). No I/O and no clock: the node only wires it.

  * Primitive actions become macro sequences of directives (Table 5): drive(L) = point the camera at L,
    horn, music, speed mode, plan.goal to L's pose; when plan.path says "arrived", colli.turn to the
    pose's heading (done within the tolerance or after a timeout). explain(E) = screen and speech for
    shared.speech.speech_seconds(text), then for web users a stop for the camera images (§5.2).
  * Monitoring: every phase has a timeout. A goal plan refuses or cannot reach (visitors standing on it,
    or an exhibit drawn thicker on the map than in the file) first gets the nearest free pose facing the
    exhibit that plan can reach (a distance query over candidate poses near it); without one, the robot
    waits unreachable_s for the visitors to walk on, then the item is tried again every retry_s and
    skipped with its reason after defer_s (a tour's item after tour_wait_s: the visitors on board wait); no
    progress for stall_s skips it too; an item with no path when the schedule is made gets the same; a
    lost localization (entropy above entropy_max) pauses the tour until it is below entropy_ok.
  * GOLOG runs online: what is left of the program after each action (its transition) is kept, and
    updateSchedule searches it again from the fluents as they are (new requests, the visitors' choices).
  * Exogenous events: requests arriving while the robot explains make updateSchedule re-plan what is
    left (Figs. 21-22); a request while it drives home re-plans at once.
  * The on-board tour flow of §5.1 (buttons, lamps, "more or move on" with a 5 s default).
The whole state round-trips through `snapshot`/`restore` (the journal: kill -9 loses nothing).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from services.tasks.core import Queue
from services.tasks.domain import HOME, Places, library
from services.tasks.golog import Action, Call, Library, Program, show_action, steps
from services.tasks.schedule import NoExecution, Schedule, plan_schedule
from services.tasks.syntax import parse_program, program_text
from shared.geometry import angle_diff
from shared.messages import (
    ColliModeRequest,
    DistanceQuery,
    Message,
    PanTiltRequest,
    PlanGoal,
    Pose,
    SayRequest,
    ScheduledItem,
    ScreenRequest,
    SoundRequest,
    TasksState,
    TurnRequest,
)
from shared.museum import Museum, solid_clearance
from shared.polygons import points_in_polygon
from shared.requests import split_key
from shared.speech import speech_seconds

Directive = tuple[str, Message]

HELP_TEXT = ("Hello, I am RHINO, a tour-guide robot. Press the red button for tour one or the yellow "
             "button for tour two and I will show you the exhibits. People on the Internet can send me "
             "to exhibits too. I find my way with my lasers and sonars and I will not bump into you.")
IDLE_LAMPS = ["red", "yellow", "green"]
HERE = "here"            # the place where a drive was given up (the robot's pose then)
# Where to look for a free pose facing the exhibit when the map has no room at an item's pose (visitors
# standing on it, or the integrated map drawing the exhibit thicker than the CAD plan): rings further out
# from the exhibit than the file's pose, and bearings either side of it.
ALT_RINGS_M = (0.0, 0.25, 0.5, 0.8)
ALT_BEARINGS = tuple(math.radians(a) for a in (0.0, 15.0, -15.0, 30.0, -30.0, 50.0, -50.0))
ALT_MAX = 24             # candidate poses in one distance query (plan answers up to 64)


@dataclass(frozen=True)
class GolexParams:
    web_v_max: float = 0.4
    guide_v_max: float = 0.8
    camera_stop_s: float = 30.0          # §5.2: web users wait at the exhibit for the camera images
    offer_s: float = 5.0                 # §5.1: no press within five seconds = move on
    turn_tolerance: float = math.radians(10.0)
    turn_timeout_s: float = 20.0
    unreachable_s: float = 15.0
    tour_wait_s: float = 60.0            # a tour's exhibit crowded round: the visitors on board wait this long
    stall_s: float = 90.0
    drive_timeout_s: float = 900.0
    explain_margin_s: float = 1.0        # beyond the speech's duration
    entropy_max: float = 6.0             # nats: above this the localization is lost
    entropy_ok: float = 4.0
    belief_stale_s: float = 5.0
    distance_wait_s: float = 20.0        # then straight-line estimates stand in for the planner's costs
    distance_max_age_s: float = 300.0
    defer_s: float = 600.0               # an item without a path this long is skipped
    retry_s: float = 15.0                # distances to such items are asked for again this often
    goal_tolerance: float = 0.3
    alt_after_s: float = 2.0             # plan refusing a goal this long: look for a free pose near it
    near_m: float = 1.0                  # this close to an item's pose ...
    near_wait_s: float = 10.0            # ... and no nearer for this long (visitors on it): explain from there
    robot_radius: float = 0.26           # candidates nearer a CAD solid than this + 0.1 m are not asked for
    exact_limit: int = 12
    k: int = 3


@dataclass
class PathInfo:
    state: str
    label: str
    cost: float
    t: float
    blocked: bool = False      # plan: the goal is occupied on the map, the path ends beside it


@dataclass
class PoseInfo:
    x: float
    y: float
    theta: float
    entropy: float
    t: float


@dataclass
class Inputs:
    path: PathInfo | None = None
    pose: PoseInfo | None = None
    presses: list[str] = field(default_factory=list)


@dataclass
class Current:
    """The primitive action being executed and how far it got."""
    action: tuple
    phase: str                 # drive, turn, explain, camera, offer, more
    t: float                   # when the phase began
    label: str = ""
    until: float = 0.0         # the end of a timed phase
    progress_cost: float = math.inf
    progress_t: float = 0.0
    unreachable_t: float | None = None
    started: bool = False      # False after a restart: its directives are sent again

    def as_dict(self) -> dict:
        return {"action": list(self.action), "phase": self.phase, "t": self.t, "label": self.label,
                "until": self.until, "progress_cost": _num(self.progress_cost), "progress_t": self.progress_t,
                "unreachable_t": self.unreachable_t}

    @classmethod
    def from_dict(cls, d: dict) -> Current:
        return cls(tuple(d["action"]), d["phase"], float(d["t"]), d.get("label", ""), float(d.get("until", 0.0)),
                   _unnum(d.get("progress_cost")), float(d.get("progress_t", 0.0)), d.get("unreachable_t"), False)


def _num(x: float) -> float | None:
    return x if math.isfinite(x) else None


def _unnum(x) -> float:
    return math.inf if x is None else float(x)


class TaskControl:
    """The queue, the schedule and its execution (GOLOG's plan run by GOLEX)."""

    def __init__(self, museum: Museum, params: GolexParams | None = None, queue: Queue | None = None) -> None:
        self.museum = museum
        self.p = params or GolexParams()
        self.queue = queue or Queue()
        self.poses = _place_poses(museum)
        self.dist: dict[tuple[str, str], float] = {}
        self.dist_source = "none"
        self.dist_t = 0.0
        self.deferred: dict[str, float] = {}  # items without a path now -> since when
        self.retry_at: dict[str, float] = {}  # items whose goal failed -> when to try again
        self.last_pose: tuple[float, float, float] | None = None
        self.moved: dict[str, tuple[float, float, float]] = {}   # items given a free pose (see _alternative)
        self.alt_query: dict | None = None    # the query for free poses near an item: id, key, cands, t
        self.alt_t: dict[str, float] = {}     # item -> when free poses near it were last looked for
        self.redrive = ""                     # the drive in progress got a free pose: send its goal again
        self.query: dict | None = None        # the distance query out: id, keys, t
        # Execution state (journalled)
        self.program = ""                     # internet_tourguide | visitor_tour | home | "" (idle)
        self.location = HOME                  # robotLocation: the last place reached
        self.tour = ""                        # the museum-file tour running on board
        self.tour_left: list[str] = []
        self.tour_next = ""                   # a tour pressed for during web items: it starts after the next one
        self.web_since_tour = 0               # web items explained since the last tour began
        self.wants_more: set[str] = set()
        self.todo: list[tuple] = []
        self.remaining: Program | None = None  # what is left of the GOLOG program being executed
        self.lib: Library | None = None
        self.current: Current | None = None
        self.schedule: Schedule | None = None
        self.dirty = True                     # the queue changed since the schedule was made
        self.paused = ""                      # why paused ("" running)
        self.speed_mode = ""
        self.seq = 0
        self.event = ""
        self.reason = ""
        self.text = "waiting for visitors at the entrance"
        self.lamps: list[str] = []
        self.counts = {"visits": 0, "skipped": 0, "replans": 0, "presses": 0, "pauses": 0}
        self.last_plan_ms = 0.0

    # --- requests (from tasks.request / HTTP) -----------------------------------------------------
    def add_request(self, request_id: str, user: str, keys: list[str], origin: str, now: float,
                    idempotency_key: str = ""):
        added = self.queue.add(request_id, user, keys, origin, now, idempotency_key)
        if not added.duplicate:
            self.dirty = True
        return added

    def cancel_request(self, request_id: str, now: float) -> list[str]:
        dropped = self.queue.cancel(request_id, now)
        if dropped:
            self.dirty = True
        return dropped

    def start_tour(self, name: str, now: float) -> str:
        """Start a museum-file tour for visitors on board; '' or why it cannot start now."""
        if self.tour:
            return f"tour {self.tour} is running"
        if self.program == "internet_tourguide" and self.queue.pending():
            return self.busy_text()
        self._begin_tour(name)
        return ""

    def _begin_tour(self, name: str) -> None:
        self.tour, self.tour_left = name, list(self.museum.tours[name])
        self.tour_next, self.web_since_tour = "", 0
        self.wants_more.clear()
        self.dirty, self.remaining = True, None
        if self.current is not None and self.current.action == ("drive", HOME):
            self.current = None               # it was going home: the tour starts from here

    def busy_text(self) -> str:
        n = len(self.queue.pending())
        return (f"I am showing exhibits to web visitors right now; {n} item{'s' if n != 1 else ''} "
                f"{'are' if n != 1 else 'is'} queued; please try again in a few minutes")

    # --- distances (plan.distances.reply) ---------------------------------------------------------
    def on_distances(self, query_id: str, matrix: np.ndarray, now: float, error: str = "",
                     blocked: list[bool] | None = None) -> bool:
        """plan.distances.reply: the planner's costs between the queried places (straight lines if it failed),
        or from the robot to the candidate poses near an item (see _look_for_alternative)."""
        aq = self.alt_query
        if aq is not None and aq["id"] == query_id:
            self.alt_query = None
            self._alternative(aq, matrix, error, now, blocked or [])
            return True
        q = self.query
        if q is None or q["id"] != query_id:
            return False
        self.query = None
        keys = q["keys"]
        ok = not error and matrix.shape == (len(keys), len(keys))
        if not ok:
            self.reason = f"distances from plan failed ({error or matrix.shape}); straight lines instead"
        for i, a in enumerate(keys):
            for j, b in enumerate(keys):
                self.dist[(a, b)] = float(matrix[i, j]) if ok else self._straight(a, b)
        self.dist_source = "plan" if ok else "straight-line estimate"
        self.dist_t = now
        self.dirty = True
        return True

    def _places(self, keys: list[str], now: float) -> tuple[Places | None, Directive | None]:
        """The places with the planner's costs; a query when some are missing (straight lines after a wait)."""
        keys = list(dict.fromkeys(keys))
        if self.dist and now - self.dist_t > self.p.distance_max_age_s and self.query is None:
            self.dist.clear()              # the map changes (people, stools): ask again now and then
        if self.query is None:
            for k in self.deferred:           # no path last time: ask the planner again now and then
                if now - self.dist_t >= self.p.retry_s:
                    for o in keys:
                        self.dist.pop((k, o), None)
                        self.dist.pop((o, k), None)
        missing = [k for k in keys if any((k, o) not in self.dist for o in keys)]
        if missing:
            if self.query is None:
                self.seq += 1
                qid = f"tasks-d{self.seq}"
                self.query = {"id": qid, "keys": keys, "t": now}
                poses = np.array([self.poses[k] for k in keys], dtype=np.float64)
                return None, ("plan.distances.request", DistanceQuery(t=now, query_id=qid, poses=poses))
            if now - self.query["t"] < self.p.distance_wait_s:
                return None, None
            self.query = None
            self.dist_source = "straight-line estimate"
            self.reason = "no distances from plan in time; straight lines instead"
        m = np.array([[self.dist.get((a, b), self._straight(a, b)) for b in keys] for a in keys])
        return Places(keys, m), None

    def _straight(self, a: str, b: str) -> float:
        pa, pb = self.poses[a], self.poses[b]
        return math.hypot(pa[0] - pb[0], pa[1] - pb[1])

    # --- the step ---------------------------------------------------------------------------------
    def step(self, now: float, inputs: Inputs) -> list[Directive]:
        """What to do now (monitoring, button presses, the next action); the directives to publish."""
        out: list[Directive] = []
        self.event = ""
        if inputs.pose is not None:
            self.last_pose = (inputs.pose.x, inputs.pose.y, inputs.pose.theta)
        for colour in inputs.presses:
            out += self._press(colour, now)
        out += self._monitor_localization(now, inputs.pose)
        if self.paused:
            return out
        if self.queue.held and self.current is None:
            return out                     # the operator's pause: the kept queue waits, no item is started
        for k in [k for k, t in self.retry_at.items() if t <= now]:
            del self.retry_at[k]               # its wait is over: plan it in again
            self.dirty = True
        for _ in range(8):                 # zero-time actions (offer done, skips) follow at once
            if self.queue.held and self.current is None:
                break                      # the action in progress ended; the next waits for the resume
            before = (self.current, len(self.todo))
            out += self._advance(now, inputs)
            if (self.current, len(self.todo)) == before:
                break
        return out

    def _advance(self, now: float, inputs: Inputs) -> list[Directive]:
        cur = self.current
        if cur is not None and cur.action == ("drive", HOME) and self.dirty and self._work_waiting():
            self.current = None            # new requests while going home: re-plan at once
            cur = None
        if cur is None and self.tour_next and not self.tour and self._tour_due():
            self._begin_tour(self.tour_next)     # §5.1 between web items: the visitors at the robot get their tour
            self.reason = f"{self.tour}: the visitors at the robot asked for it; the web's items wait"
        if cur is None:
            out: list[Directive] = []
            if self.dirty or not self.todo:
                out += self._plan(now)
                if self.dirty:             # waiting for the planner's distances
                    return out
            if self.todo:
                out += self._start(self.todo.pop(0), now)
            return out
        if not cur.started:
            return self._restart(cur, now)
        return _PHASES[cur.phase](self, cur, now, inputs)

    def _tour_due(self) -> bool:
        """Whether a tour asked for during web items starts now: between two items (not between a drive and its
        explanation), once a web item was explained since the last tour (web users are not starved)."""
        boundary = not self.todo or self.todo[0][0] == "drive"
        return boundary and (self.web_since_tour >= 1 or not self.queue.pending())

    def _work_waiting(self) -> bool:
        return bool(self.queue.pending()) or bool(self.tour_left)

    # --- planning (GOLOG) -------------------------------------------------------------------------
    def _choose_program(self) -> str:
        if self.tour_left:
            return "visitor_tour"
        if self.queue.pending():
            return "internet_tourguide"
        return "home" if self.location != HOME else ""

    def _plan(self, now: float, depth: int = 0) -> list[Directive]:
        """updateSchedule: the least-cost execution of what is left of the program (Table 4 / §5.1), from
        the fluents as they are now (new requests, skipped items, the visitors' choices)."""
        if self.remaining is None:
            program = self._choose_program()
            if not program:
                if self.program or self.dirty:
                    self._finish(now)
                self.dirty = False
                return self._idle_screen() if self.lamps != IDLE_LAMPS else []
            self.program, self.remaining = program, Call(program)
            if program != "visitor_tour" and self.tour and not self.tour_left:
                # the tour is over (web items came before its drive home): what follows is the web's, with its
                # camera stops and lamps; it was flagged a tour until the robot got home
                self.tour = ""
        pending = [k for k in self.queue.pending() if k in self.poses and self.retry_at.get(k, 0.0) <= now]
        keys = [self.location, HOME] + pending + list(self.tour_left)
        here = self._here()
        if here:
            keys.append(HERE)
        places, query = self._places(keys, now)
        if places is None:
            self.text = "planning the tour"
            return [query] if query is not None else []
        if here:
            # The drives start where the robot is: the planner's costs from its pose, not from the place's
            # (which visitors may crowd on the map).
            i, h = places.index[self.location], places.index[HERE]
            row = places.matrix[h].copy()
            row[i] = 0.0
            places.matrix[i] = row
        self.lib = lib = library(places)
        try:
            sched = plan_schedule(lib, places, self.location, pending, self.p.exact_limit, self.p.k,
                                  program=self.remaining, state=self._gstate())
        except NoExecution as e:
            # Execution monitoring: what is left of the program cannot go on from here; start it again.
            if depth < 3 and not isinstance(self.remaining, Call):
                self.remaining = None
                return self._plan(now, depth + 1)
            self.reason = f"no plan: {e}"
            self._finish(now)
            self.dirty = False
            return []
        alt: list[Directive] = []
        for k in sched.unreachable:
            # Visitors standing at a viewpoint make it unreachable for a while: look for a free pose near it
            # and ask again before giving up.
            first = self.deferred.setdefault(k, now)
            if now - first >= self.p.defer_s:
                self._skip_item(k, now, f"no path to it on the map for {self.p.defer_s:.0f} s")
            elif not alt:
                alt = self._look_for_alternative(k, now)

        nxt = self._choose_program()
        ends = not sched.actions or (all(a == ("drive", HOME) for a in sched.actions) and nxt not in ("", "home"))
        if ends and depth < 3 and not (isinstance(self.remaining, Call) and self.remaining.name == nxt):
            self.remaining = None              # nothing left of this program (but going home): the next one
            return self._plan(now, depth + 1)
        self.last_plan_ms = sched.ms
        self.counts["replans"] += 1
        self.schedule, self.dirty = sched, False
        self.todo = [tuple(a) for a in sched.actions]
        for k in sched.order:
            if self.queue.state_of(k) == "pending":
                self.queue.mark(k, "scheduled", now)
        return alt + self._mode_directives(self.program)

    def _gstate(self) -> dict:
        """The fluents as GOLEX knows them: where the robot is, what is asked for, the tour, the choices."""
        return {"robotLocation": self.location,
                "request": frozenset(k for k in self.queue.pending() if k in self.poses),
                "tour": tuple(self.tour_left), "wants_more": frozenset(self.wants_more)}

    def _advance_program(self, action: tuple) -> None:
        """The action is done: what remains of the program is what its transition leaves (online execution)."""
        if self.remaining is None or self.lib is None:
            return
        state = self.lib.domain.initial(**self._gstate())
        for a, rest, _ in steps(self.remaining, state, self.lib):
            if a == action:
                self.remaining = rest
                return
        # The world moved on under the program (a cancelled item, a new tour): start it again from here.
        self.remaining = None
        self.dirty = True

    def _mode_directives(self, program: str) -> list[Directive]:
        mode = "guide" if program == "visitor_tour" else "web"
        if mode == self.speed_mode:
            return []
        self.speed_mode = mode
        v = self.p.guide_v_max if mode == "guide" else self.p.web_v_max
        return [("colli.mode", ColliModeRequest(t=0.0, mode=mode, v_max=v))]

    def _finish(self, now: float) -> None:
        self.event = "done" if self.program else self.event
        self.program, self.tour, self.todo, self.schedule, self.remaining = "", "", [], None, None
        self.text = "waiting for visitors at the entrance"

    def _idle_screen(self) -> list[Directive]:
        self.lamps = list(IDLE_LAMPS)
        return [("interaction.screen", ScreenRequest(t=0.0, title="Welcome", text="Red: tour 1. Yellow: tour 2. "
                                                     "Green: about me. Blue: what I am doing.", lit=IDLE_LAMPS))]

    # --- starting actions (Table 5's macros) ------------------------------------------------------
    def _start(self, action: tuple, now: float) -> list[Directive]:
        self.current = Current(action, _FIRST_PHASE[action[0]], now, started=True)
        return _STARTS[action[0]](self, self.current, now)

    def _restart(self, cur: Current, now: float) -> list[Directive]:
        """After a restart: the action in progress is taken up again from the beginning of its phase."""
        cur.started = True
        if cur.phase in ("drive", "turn"):
            cur.phase, cur.t = "drive", now
            return self._start_drive(cur, now)
        if cur.phase in ("explain", "more", "offer"):
            cur.t = now
            return _STARTS[cur.action[0]](self, cur, now)
        return []                              # camera stop: the time simply goes on

    def _start_drive(self, cur: Current, now: float) -> list[Directive]:
        target = cur.action[1]
        self.seq += 1
        cur.label = f"tasks-{self.seq}-{target}"
        cur.progress_cost, cur.progress_t, cur.unreachable_t = math.inf, now, None
        x, y, th = self.poses[target]
        out: list[Directive] = []
        if target == HOME:
            self.text = "returning to the entrance"
            out.append(("interaction.pantilt", PanTiltRequest(t=now, mode="hold", pan=0.0)))
            # The last exhibit's "more / move on" is over: the screen says so (its buttons go dark) and
            # offers nothing until the robot waits at the entrance again (§5.1 (4)).
            self.lamps = []
            out.append(("interaction.screen", ScreenRequest(
                t=now, title="Thank you", lit=[], text="The tour is over. I am returning to the entrance, "
                "where I wait for new visitors." if self.tour else "I am returning to the entrance.")))
        else:
            ex, vp = self._exhibit(target)
            self.text = f"approaching exhibit {ex.id}: {ex.name}" + (f" (viewpoint {vp})" if vp is not None else "")
            self.queue.mark(target, "visiting", now)
            out.append(("interaction.pantilt", PanTiltRequest(t=now, mode="track", x=ex.position[0],
                                                              y=ex.position[1])))
            if self.tour:
                out.append(("interaction.screen", ScreenRequest(t=now, title=f"Next: {ex.name}", text=self.text,
                                                                image=ex.id, lit=["blue"])))
                self.lamps = ["blue"]
        if self.location != target:
            self.event = "left" if self.location != HOME else ""
        out += [("interaction.sound", SoundRequest(t=now, name="horn")),
                ("interaction.sound", SoundRequest(t=now, name="music")),
                ("plan.goal", PlanGoal(t=now, goals=[Pose(x=x, y=y, theta=th)], tolerance=self.p.goal_tolerance,
                                       label=cur.label))]
        return out

    def _start_explain(self, cur: Current, now: float) -> list[Directive]:
        ex, _ = self._exhibit(cur.action[1])
        self.queue.mark(cur.action[1], "visiting", now)
        return self._say(cur, now, ex.name, ex.short_text, ex.id, f"explaining exhibit {ex.id}: {ex.name}")

    def _start_more(self, cur: Current, now: float) -> list[Directive]:
        ex, _ = self._exhibit(cur.action[1])
        return self._say(cur, now, ex.name, ex.long_text, ex.id, f"explaining exhibit {ex.id} in detail: {ex.name}")

    def _say(self, cur: Current, now: float, title: str, text: str, image: str, ticker: str) -> list[Directive]:
        self.seq += 1
        cur.label = f"tasks-say-{self.seq}"
        cur.until = now + speech_seconds(text) + self.p.explain_margin_s
        self.text = ticker
        # during a web item the visitors at the robot may ask for a tour after it (red, yellow)
        self.lamps = ["blue"] if self.tour else ([] if self.tour_next else ["red", "yellow"])
        return [("interaction.screen", ScreenRequest(t=now, title=title, text=text[:4000], image=image,
                                                     lit=self.lamps)),
                ("interaction.say", SayRequest(t=now, text=text, id=cur.label))]

    def _start_offer(self, cur: Current, now: float) -> list[Directive]:
        ex, _ = self._exhibit(cur.action[1])
        cur.until = now + self.p.offer_s
        self.lamps = ["green", "blue"]
        self.text = f"at exhibit {ex.id}: {ex.name}"
        return [("interaction.screen", ScreenRequest(t=now, title=ex.name, image=ex.id, lit=self.lamps,
                                                     text="Green: tell me more. Blue: move on."))]

    # --- phases -----------------------------------------------------------------------------------
    def _phase_drive(self, cur: Current, now: float, inputs: Inputs) -> list[Directive]:
        path = inputs.path
        target = cur.action[1]
        if target != HOME and target not in self.tour_left and not self.queue.wanted(target):
            self.current, self.dirty = None, True         # cancelled by everyone who wanted it: re-plan
            self._stopped_on_the_way()
            self.todo = [a for a in self.todo if a[1] != target]
            self.reason = f"{target} was cancelled on the way"
            return [("interaction.sound", SoundRequest(t=now, name="stop"))]
        if self.redrive == target:
            self.redrive = ""                  # a free pose near it: drive there instead
            return self._start_drive(cur, now)
        if now - cur.t > self.p.drive_timeout_s:
            return self._drive_failed(cur, now, f"not there after {self.p.drive_timeout_s:.0f} s")
        if path is None or path.label != cur.label:
            if now - cur.t > self.p.unreachable_s + self.p.stall_s:
                return self._drive_failed(cur, now, "the planner does not answer")
            return []
        if path.state == "arrived":
            return self._arrive(cur, now)
        if path.state in ("unreachable", "invalid_goal"):
            # invalid_goal: the goal cell is occupied on the map, often by visitors standing there.
            # First a free pose near it (the nearest facing the exhibit); if there is none, wait for the
            # visitors to walk on, then try again later or skip it.
            # A tour's exhibit is not tried again later (the visitors on board are waiting): it waits longer.
            limit = self.p.tour_wait_s if target in self.tour_left else self.p.unreachable_s
            if cur.unreachable_t is None:
                cur.unreachable_t = now
            elif now - cur.unreachable_t >= limit:
                what = "unreachable" if path.state == "unreachable" else "the goal occupied on the map"
                return self._drive_failed(cur, now, f"{what} for {limit:.0f} s", defer=True)
            near = self._near_arrival(cur, now, inputs.pose, path.state)
            if near:
                return near
            if now - cur.unreachable_t >= self.p.alt_after_s and target != HOME:
                return self._look_for_alternative(target, now)
            return []
        cur.unreachable_t = None
        if math.isfinite(path.cost) and path.cost < cur.progress_cost - 0.25:
            cur.progress_cost, cur.progress_t = path.cost, now
        near = self._near_arrival(cur, now, inputs.pose, path.state)
        if near:
            return near
        if path.blocked and now - cur.t >= self.p.alt_after_s and target != HOME:
            alt = self._look_for_alternative(target, now)      # people on its pose: a free pose near it?
            if alt:
                return alt
        if now - cur.progress_t > self.p.stall_s:
            return self._drive_failed(cur, now, f"no progress for {self.p.stall_s:.0f} s", defer=True)
        return []

    def _near_arrival(self, cur: Current, now: float, pose: PoseInfo | None, state: str) -> list[Directive]:
        """Visitors standing on the item's pose (§5.3): the robot got within near_m of it and no nearer for
        near_wait_s (or plan has no way on from there): it explains from where it is, facing the pose's way."""
        target = cur.action[1]
        if pose is None or pose.t < cur.t:
            return []
        x, y, _ = self.poses[target]
        off = math.hypot(pose.x - x, pose.y - y)
        if off > self.p.near_m:
            return []
        stuck = (now - cur.progress_t >= self.p.near_wait_s if state == "ok" else
                 cur.unreachable_t is not None and now - cur.unreachable_t >= self.p.alt_after_s)
        if not stuck:
            return []
        self.reason = f"{target}: visitors at its pose; explaining from {off:.2f} m away"
        return self._arrive(cur, now, [("plan.goal", PlanGoal(t=now, goals=[], label=cur.label))])

    def _arrive(self, cur: Current, now: float, also: list[Directive] | None = None) -> list[Directive]:
        """At the item's pose (or as near as visitors let it): the sound stops, then home is done, or the robot
        turns to the pose's heading before it explains (§5.1)."""
        target = cur.action[1]
        self.event = "arrived"
        out: list[Directive] = [("interaction.sound", SoundRequest(t=now, name="stop")), *(also or [])]
        if target == HOME:
            return out + self._done(cur, now)
        cur.phase, cur.t = "turn", now
        self.text = self.text.replace("approaching", "arrived at")
        return out + [("colli.turn", TurnRequest(t=now, theta=self.poses[target][2],
                                                 tolerance=self.p.turn_tolerance, id=cur.label))]

    def _phase_turn(self, cur: Current, now: float, inputs: Inputs) -> list[Directive]:
        theta = self.poses[cur.action[1]][2]
        pose = inputs.pose
        if pose is not None and pose.t >= cur.t and abs(float(angle_diff(pose.theta, theta))) <= self.p.turn_tolerance:
            return self._done(cur, now)
        if now - cur.t > self.p.turn_timeout_s:
            self.reason = (f"did not face exhibit {cur.action[1]} within {self.p.turn_timeout_s:.0f} s; "
                           "explaining anyway")
            return self._done(cur, now)
        return []

    def _phase_timed(self, cur: Current, now: float, inputs: Inputs) -> list[Directive]:
        if now < cur.until:
            return []
        if cur.phase == "explain" and not self.tour and self._web_item(cur.action[1]):
            cur.phase, cur.t, cur.until = "camera", now, now + self.p.camera_stop_s
            ex, _ = self._exhibit(cur.action[1])
            self.text = f"at exhibit {ex.id}: {ex.name}, for the cameras"
            return []
        return self._done(cur, now)

    def _web_item(self, key: str) -> bool:
        return bool(self.queue.origins(key) & {"web", "demo", "operator"})

    # --- completion and failure -------------------------------------------------------------------
    def _done(self, cur: Current, now: float) -> list[Directive]:
        """The action succeeded: its effects on the fluents (the domain's successor state)."""
        name, arg = cur.action[0], cur.action[1]
        self._advance_program(cur.action)
        if self.deferred:
            self.dirty = True                 # try the items without a path again
        if name == "drive":
            self.location = arg
        elif name == "explain":
            self.counts["visits"] += 1
            if not self.tour:
                self.web_since_tour += 1
            self.deferred.pop(arg, None)
            self.queue.mark(arg, "explained", now)
            if arg in self.tour_left:
                self.tour_left.remove(arg)
        elif name == "explain_more":
            self.wants_more.discard(arg)
        self.current = None
        return []

    def _here(self) -> bool:
        """Whether to plan from the robot's pose ("here"): known, standing, not already a place called so;
        the place moves with the robot (beyond 0.3 m: its distances are asked for again)."""
        if self.last_pose is None or self.location == HERE or self.current is not None:
            return False
        old = self.poses.get(HERE)
        if old is None or math.hypot(old[0] - self.last_pose[0], old[1] - self.last_pose[1]) > 0.3:
            self.poses[HERE] = self.last_pose
            for k in [k for k in self.dist if HERE in k]:
                del self.dist[k]
        return True

    def _candidates(self, key: str) -> list[tuple[float, float, float]]:
        """Poses facing the exhibit near the item's pose in the museum file: on rings as far and further out
        from the exhibit, at bearings either side; inside the operational boundary and clear of the CAD
        solids; nearest to the file's pose first."""
        ex, vp = self._exhibit(key)
        base = ex.approach if vp is None else ex.viewpoints[vp]
        cx, cy = ex.position
        r0 = math.hypot(base[0] - cx, base[1] - cy)
        b0 = math.atan2(base[1] - cy, base[0] - cx) if r0 > 1e-6 else base[2] + math.pi
        r0 = max(r0, 0.5)
        cands = []
        for dr in ALT_RINGS_M:
            for db in ALT_BEARINGS:
                if dr == 0.0 and db == 0.0:
                    continue
                r, b = r0 + dr, b0 + db
                x, y = cx + r * math.cos(b), cy + r * math.sin(b)
                cands.append((x, y, math.atan2(cy - y, cx - x)))
        xy = np.array([c[:2] for c in cands])
        ok = points_in_polygon(xy, self.museum.boundary) & (solid_clearance(self.museum, xy) >= self.p.robot_radius
                                                            + 0.1)
        cands = [c for c, good in zip(cands, ok, strict=True) if good]
        cands.sort(key=lambda c: math.hypot(c[0] - base[0], c[1] - base[1]))
        return cands[:ALT_MAX]

    def _look_for_alternative(self, key: str, now: float) -> list[Directive]:
        """Ask plan for the costs from the robot to the candidate poses near an item it has no room for
        (at most once per retry_s per item, one query at a time)."""
        if key in (HOME, HERE) or key not in self.poses:
            return []
        if self.alt_query is not None and now - self.alt_query["t"] < self.p.distance_wait_s:
            return []
        if now - self.alt_t.get(key, -math.inf) < self.p.retry_s:
            return []
        self.alt_t[key] = now
        cands = self._candidates(key)
        if not cands:
            return []
        start = self.last_pose or self.poses[self.location]
        self.seq += 1
        qid = f"tasks-alt{self.seq}"
        self.alt_query = {"id": qid, "key": key, "cands": cands, "t": now}
        poses = np.array([start, *cands], dtype=np.float64)
        return [("plan.distances.request", DistanceQuery(t=now, query_id=qid, poses=poses))]

    def _alternative(self, aq: dict, matrix: np.ndarray, error: str, now: float, blocked: list[bool]) -> None:
        """The planner's costs to the candidates: the reachable one nearest the file's pose becomes the item's
        pose (kept, journalled); the drive to it, if in progress, is sent again."""
        key, cands = aq["key"], aq["cands"]
        if error or matrix.shape != (len(cands) + 1, len(cands) + 1):
            self.reason = f"{key}: no free pose near it ({error or 'a matrix of the wrong shape'})"
            return
        cost = matrix[0, 1:]
        # a candidate people stand on has a cost too (plan leads beside it): not a free pose
        occupied = blocked[1:] if len(blocked) == len(cands) + 1 else [False] * len(cands)
        ok = [i for i in range(len(cands)) if math.isfinite(cost[i]) and not occupied[i]]
        if not ok:
            self.reason = f"{key}: no free pose near it on the map either; waiting"
            return
        ex, vp = self._exhibit(key)
        base = ex.approach if vp is None else ex.viewpoints[vp]
        i = min(ok, key=lambda i: (round(math.hypot(cands[i][0] - base[0], cands[i][1] - base[1]), 3), cost[i]))
        self.poses[key] = self.moved[key] = tuple(float(v) for v in cands[i])
        for k in [k for k in self.dist if key in k]:
            del self.dist[k]
        off = math.hypot(cands[i][0] - base[0], cands[i][1] - base[1])
        self.reason = f"{key}: no room at its pose on the map; a free pose {off:.2f} m from it, facing the exhibit"
        self.retry_at.pop(key, None)
        self.dirty = True
        cur = self.current
        if cur is not None and cur.phase == "drive" and cur.action[1] == key:
            self.redrive = key

    def _stopped_on_the_way(self) -> None:
        """A drive given up: the robot is somewhere between places. It plans from where it is ("here")."""
        if self.last_pose is None:
            return
        self.poses[HERE] = self.last_pose
        self.location = HERE
        for k in [k for k in self.dist if HERE in k]:
            del self.dist[k]

    def _drive_failed(self, cur: Current, now: float, why: str, defer: bool = False) -> list[Directive]:
        """Give the drive up. An unreachable or occupied goal is tried again later (people move away)
        until defer_s has passed since it first failed; then, or for other failures, it is skipped."""
        target = cur.action[1]
        self.current = None
        self._stopped_on_the_way()
        out: list[Directive] = [("interaction.sound", SoundRequest(t=now, name="stop")),
                                ("plan.goal", PlanGoal(t=now, goals=[], label=cur.label))]
        if target == HOME:
            self.reason = f"cannot return home: {why}"
            self.todo = []
            self._finish(now)
            self.location = HOME         # nothing more to do; the operator is needed
            return out
        first = self.deferred.get(target, now)
        if defer and target not in self.tour_left and now - first < self.p.defer_s:
            self.deferred[target] = first
            self.retry_at[target] = now + self.p.retry_s
            self.queue.mark(target, "pending", now)
            self.reason = f"{target}: {why}; trying again later"
        else:
            self._skip_item(target, now, why)
        # Its explanation (and the offer) go with it; the rest is re-planned.
        self.todo = [a for a in self.todo if a[1] != target]
        self.dirty = True
        return out

    def _skip_item(self, key: str, now: float, why: str) -> None:
        self.deferred.pop(key, None)
        self.retry_at.pop(key, None)
        self.counts["skipped"] += 1
        self.event = "skipped"
        self.reason = f"skipped {key}: {why}"
        self.queue.mark(key, "skipped", now, why)
        if key in self.tour_left:
            self.tour_left.remove(key)

    # --- localization monitoring ------------------------------------------------------------------
    def _monitor_localization(self, now: float, pose: PoseInfo | None) -> list[Directive]:
        if pose is None:
            return []
        lost = pose.entropy > self.p.entropy_max
        if not self.paused and lost and self.current is not None and self.current.phase == "drive":
            self.paused = f"localization lost (entropy {pose.entropy:.1f} nats); waiting for it to recover"
            self.counts["pauses"] += 1
            return [("colli.mode", ColliModeRequest(t=now, mode="stop")),
                    ("interaction.sound", SoundRequest(t=now, name="stop"))]
        if self.paused and pose.entropy < self.p.entropy_ok:
            self.paused = ""
            mode, self.speed_mode = self.speed_mode, ""
            out = self._mode_directives("visitor_tour" if mode == "guide" else "internet_tourguide")
            if self.current is not None and self.current.phase == "drive":
                self.current.t = now
                out += self._start_drive(self.current, now)
            return out
        return []

    # --- buttons (§5.1) ---------------------------------------------------------------------------
    def _press(self, colour: str, now: float) -> list[Directive]:
        self.counts["presses"] += 1
        cur = self.current
        if cur is not None and cur.phase == "offer":
            if colour == "green":
                out = self._done(cur, now)        # offer_more done; its sensing result enters the fluents
                self.wants_more.add(cur.action[1])
                self.dirty = True
                return out
            if colour == "blue":
                return self._done(cur, now)
            return []
        if self.tour:
            if colour == "blue":
                self.tour_left, self.wants_more = [], set()
                self.todo, self.dirty = [], True
                if cur is not None and cur.phase in ("drive", "turn", "explain", "more"):
                    self.current = None
                self.reason = "the visitors ended the tour"
                return [("interaction.sound", SoundRequest(t=now, name="stop"))]
            return []
        busy = self.program == "internet_tourguide" or self.queue.pending()
        if busy and colour in ("red", "yellow"):
            # between web items (§5.1/§5.2: both the visitors and the web are guided): after the next one
            self.tour_next = self.tour_next or self._tour_of(colour)
            self.lamps = [] if self.current is not None and self.current.phase in ("explain", "camera") else self.lamps
            n = len(self.queue.pending())
            return [("interaction.screen", ScreenRequest(
                t=now, title=f"{self.tour_next}: next", lit=self.lamps,
                text=f"Your tour starts after the exhibit I am showing to web visitors ({n} item"
                     f"{'s are' if n != 1 else ' is'} queued for them)."))]
        if busy:
            return [("interaction.screen", ScreenRequest(t=now, title="Busy", text=self.busy_text(),
                                                         lit=self.lamps))]
        if colour in ("red", "yellow"):
            why = self.start_tour(self._tour_of(colour), now)
            return [] if not why else [("interaction.screen", ScreenRequest(t=now, title="Busy", text=why))]
        if colour == "green":
            return [("interaction.say", SayRequest(t=now, text=HELP_TEXT, id="help")),
                    ("interaction.screen", ScreenRequest(t=now, title="About me", text=HELP_TEXT, lit=IDLE_LAMPS))]
        return [("interaction.screen", ScreenRequest(t=now, title="What I am doing", text=self.queue_text(),
                                                     lit=IDLE_LAMPS))]

    def _tour_of(self, colour: str) -> str:
        """Red: tour 1, yellow: tour 2 (or the museum's first and second tours)."""
        names = sorted(self.museum.tours)
        name = "tour1" if colour == "red" else "tour2"
        if name not in self.museum.tours:
            name = names[0] if colour == "red" or len(names) < 2 else names[1]
        return name

    def queue_text(self) -> str:
        pend = self.queue.pending()
        if not pend:
            return "Nobody on the web has asked for an exhibit; I am waiting for visitors."
        return f"Web visitors asked for {len(pend)} item(s): {', '.join(pend[:12])}"

    # --- helpers ----------------------------------------------------------------------------------
    def _exhibit(self, key: str):
        ex_id, vp = split_key(key)
        return self.museum.exhibit(ex_id), vp

    def mode(self) -> str:
        cur = self.current
        if self.paused or (self.queue.held and cur is None):
            return "paused"
        if cur is None:
            return "waiting" if self.dirty and self.query is not None else "idle"
        if cur.action[0] == "drive":
            return "returning" if cur.action[1] == HOME else "driving"
        if cur.phase in ("camera", "offer"):
            return "waiting"
        return "explaining"

    def scheduled(self, now: float) -> tuple[ScheduledItem | None, list[ScheduledItem]]:
        """The item in progress and the visits still to come, with the time each is expected."""
        v = self.p.guide_v_max if self.speed_mode == "guide" else self.p.web_v_max
        t = now
        here = self.location
        cur_item = None
        if self.current is not None and self.current.action[1] != HOME:
            key = self.current.action[1]
            cur_item = self._item(key, now, 0.0)
            here = key
        items = []
        for a in self.todo:
            if a[0] == "drive":
                leg = self._cost(here, a[1])
                t += (leg / v if math.isfinite(leg) else 0.0)
                if a[1] != HOME:
                    items.append(self._item(a[1], t, leg))
                here = a[1]
            elif a[0] == "explain":
                ex, _ = self._exhibit(a[1])
                t += speech_seconds(ex.short_text) + (self.p.camera_stop_s if not self.tour else 0.0)
        return cur_item, items

    def _cost(self, a: str, b: str) -> float:
        return self.dist.get((a, b), self._straight(a, b)) if a != b else 0.0

    def _item(self, key: str, eta: float, leg: float) -> ScheduledItem:
        ex_id, vp = split_key(key)
        users, ids = self.queue.who(key)
        return ScheduledItem(exhibit=ex_id, viewpoint=vp, users=users, request_ids=ids, eta=eta,
                             cost=leg if math.isfinite(leg) else 0.0)

    def state_message(self, now: float) -> TasksState:
        cur, items = self.scheduled(now)
        s = self.schedule
        return TasksState(t=now, mode=self.mode(), text=self.text, current=cur, schedule=items,
                          schedule_cost=s.cost if s is not None and math.isfinite(s.cost) else 0.0,
                          schedule_bound=s.bound if s is not None and math.isfinite(s.bound) else 0.0,
                          pending_items=len(self.queue.pending()), pending_requests=len(self.queue.open_requests()),
                          tour=self.tour, speed_mode=self.speed_mode, event=self.event,
                          reason=self.paused or self.queue.held or self.reason, out_of_service=self.queue.held)

    def signature(self) -> tuple:
        """What tasks.state shows, without the clock: a change of it is published at once."""
        cur = self.current
        return (self.mode(), self.text, None if cur is None else (cur.action, cur.phase), tuple(self.todo),
                len(self.queue.pending()), len(self.queue.open_requests()), self.tour, self.paused, self.queue.held,
                self.reason, self.event)

    # --- the journal ------------------------------------------------------------------------------
    def snapshot(self) -> dict:
        s = self.schedule
        return {"version": 1, "queue": self.queue.snapshot(), "program": self.program, "location": self.location,
                "here": list(self.poses[HERE]) if HERE in self.poses else None,
                "moved": {k: list(v) for k, v in self.moved.items()},
                "tour": self.tour, "tour_left": list(self.tour_left), "wants_more": sorted(self.wants_more),
                "tour_next": self.tour_next, "web_since_tour": self.web_since_tour,
                "todo": [list(a) for a in self.todo],
                "remaining": program_text(self.remaining) if self.remaining is not None else None,
                "current": self.current.as_dict() if self.current is not None else None,
                "schedule": None if s is None else {"order": list(s.order), "cost": _num(s.cost),
                                                    "bound": _num(s.bound), "exact": s.exact, "method": s.method},
                "dirty": self.dirty, "paused": self.paused, "speed_mode": self.speed_mode, "seq": self.seq,
                "counts": dict(self.counts), "reason": self.reason, "text": self.text}

    def restore(self, snap: dict) -> None:
        self.queue = Queue.restore(snap.get("queue", {}), self.queue.history)
        self.program, self.location = snap.get("program", ""), snap.get("location", HOME)
        if snap.get("here"):
            self.poses[HERE] = tuple(snap["here"])
        elif self.location == HERE:
            self.location = HOME
        for k, v in snap.get("moved", {}).items():
            if k in self.poses:
                self.poses[k] = self.moved[k] = tuple(v)
        self.tour, self.tour_left = snap.get("tour", ""), list(snap.get("tour_left", []))
        self.wants_more = set(snap.get("wants_more", []))
        self.tour_next = snap.get("tour_next", "") if snap.get("tour_next", "") in self.museum.tours else ""
        self.web_since_tour = int(snap.get("web_since_tour", 0))
        self.todo = [tuple(a) for a in snap.get("todo", [])]
        text = snap.get("remaining")
        self.remaining = None
        if text:
            keys = list(self.poses)
            self.lib = library(Places(keys, np.zeros((len(keys), len(keys)))))
            procs = {k: len(v.params) for k, v in self.lib.procs.items()}
            self.remaining = parse_program(text, self.lib.domain, procs)
        cur = snap.get("current")
        self.current = Current.from_dict(cur) if cur else None
        sd = snap.get("schedule")
        self.schedule = None if not sd else Schedule(tuple(sd["order"]), tuple(self.todo), _unnum(sd["cost"]),
                                                     _unnum(sd["bound"]), bool(sd["exact"]), (), (), 0.0, 0,
                                                     sd.get("method", ""))
        self.dirty, self.paused = bool(snap.get("dirty", True)), snap.get("paused", "")
        self.speed_mode = ""            # sent again: colli may have restarted too
        self.seq = int(snap.get("seq", 0)) + 1000     # fresh labels: nothing stale matches them
        self.counts.update(snap.get("counts", {}))
        self.reason, self.text = snap.get("reason", ""), snap.get("text", self.text)
        if self.program and not self.dirty:
            self.dirty = self.current is None and not self.todo


def _place_poses(museum: Museum) -> dict[str, tuple[float, float, float]]:
    out = {HOME: tuple(museum.home)}
    for e in museum.exhibits:
        out[e.id] = tuple(e.approach)
        for i, v in enumerate(e.viewpoints):
            out[f"{e.id}@{i}"] = tuple(v)
    return out


_FIRST_PHASE = {"drive": "drive", "explain": "explain", "offer_more": "offer", "explain_more": "more"}
_STARTS = {"drive": TaskControl._start_drive, "explain": TaskControl._start_explain,
           "offer_more": TaskControl._start_offer, "explain_more": TaskControl._start_more}
_PHASES = {"drive": TaskControl._phase_drive, "turn": TaskControl._phase_turn, "explain": TaskControl._phase_timed,
           "camera": TaskControl._phase_timed, "offer": TaskControl._phase_timed, "more": TaskControl._phase_timed}

__all__ = ["TaskControl", "GolexParams", "Inputs", "PathInfo", "PoseInfo", "Directive", "HELP_TEXT", "Action",
           "show_action"]
