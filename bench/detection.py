"""detection benchmark (paper §3.1.7, §5.3): finding people, the horn and the reaction to a blocker.

Runs: RUNS seeded runs (in 2 processes) of RUN_S simulated seconds each (>= 10 simulated minutes in all) in
the Bonn museum with 30 visitors of the simulator's default mix, every node the real one in lockstep (sim,
base, laser, localize, map, plan, colli, interaction, detection, tasks). Visitors press Tour 1 / Tour 2 on
the simulated robot whenever it waits at home, and task control gives the museum file's tours (§5.1; nobody
presses "more", so each exhibit gets its short text and the five-second offer). Without services/tasks the
bench drives the tours itself (plan.goal per exhibit, the head tracking it, a pause; a leg not arrived within
LEG_TIMEOUT is skipped and its tour counts as not completed). Every STAGE_EVERY seconds while it drives, a
wandering visitor steps into its way (1.6 m ahead) and stands there for STAND_S seconds (§5.3's visitors who
block the robot on purpose).

Reference: the simulator's truth, never the system's estimate.
- precision / recall: per detection.people, the visitors within 5 m of the robot in its laser's line of
  sight (a ray to the visitor's centre hits that visitor first) and the reported people within 5 m; a
  detection counts when within 0.5 m of a visitor (a stool is not a person: it counts against precision).
- baseline, same run, same scans: plain scan differencing (endpoints that moved by more than DIFF_M against
  the scan 0.5 s before, in the world frame of the belief), clustered and tracked by the same shared.people.
- horn latency: from a visitor stepping into the way to the first horn (events with no horn within 10 s are
  counted as missed, stderr).
- drive-on time (stderr): from the visitor stepping into the way until the robot drives on (truth speed
  > 0.3 m/s) along a plan.path that keeps clear of the visitor (> 0.6 m).
- global detour (§5.3 (3)): PASSAGE_RUNS trials in which two visitors close the east gallery's 1.6 m door
  for good as the robot, guiding to exhibit 8 through it, comes within 3 m: the time from the closing to
  the first plan.path round the gallery's north end (the second best global path), and whether the robot
  then arrives. The two hold their ground (put back on their spots every PIN_S): the simulated visitors
  keep 0.3 m off walls and 0.2 m off each other, which a 1.4 m door does not allow, and step aside for
  the robot and for passers-by; unpinned, they slid 0.5-0.7 m out of the door within 4-8 s (a passer-by
  shoved them apart), the door stood open and the planner rightly kept the way through it (the 25-40 s
  "detours" of the merged stack were that). --passage runs only these trials.
- tour_completed_ratio: tours completed (every exhibit explained, the robot home again) / tours started;
  after RUN_S nobody presses a button any more and the run goes on until the tour under way has ended (at
  most END_TOUR_S more), so every tour started is counted.
Medians over the runs' values (horn latency and detour: the median over every event of every run).
Last line of stdout: one JSON object.
"""

from __future__ import annotations

import asyncio
import json
import math
import multiprocessing
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from compose.lockstep import Lockstep  # noqa: E402
from services.base.node import BaseNode, BaseSettings  # noqa: E402
from services.colli.node import ColliNode, ColliSettings  # noqa: E402
from services.detection.node import DetectionNode, DetectionSettings  # noqa: E402
from services.interaction.node import InteractionNode, InteractionSettings  # noqa: E402
from services.laser.node import LaserNode, LaserSettings  # noqa: E402
from services.localize.node import LocalizeNode, LocalizeSettings  # noqa: E402
from services.map.node import MapNode, MapSettings  # noqa: E402
from services.plan.node import PlanNode, PlanSettings  # noqa: E402
from shared.bus import InMemoryBus  # noqa: E402
from shared.clock import SimClock  # noqa: E402
from shared.messages import BeamLabels, DetectedPeople, PanTiltRequest, PlanGoal, PlanPath, Pose  # noqa: E402
from shared.museum import load_default_museum, solid_clearance, static_segments  # noqa: E402
from shared.node import Node, on, periodic  # noqa: E402
from shared.people import PeopleParams, PeopleTracker, people_from_endpoints  # noqa: E402
from shared.robot import DEFAULT_ROBOT  # noqa: E402
from sim.node import SimNode, SimSettings  # noqa: E402
from sim.sensors import LASER_MASK, cast_rays  # noqa: E402
from sim.staging import release_visitor, stand_visitor  # noqa: E402
from sim.visitors import WANDER  # noqa: E402

RUNS = 2
RUN_S = 360.0              # simulated s per run (2 x 360 s = 12 simulated minutes of tours)
VISITORS = 30
SEED = 1999
NEAR_M = 5.0
MATCH_M = 0.5
DIFF_M = 0.15
LEG_TIMEOUT = 90.0
PAUSE_S = 4.0
END_TOUR_S = 900.0         # simulated s a run goes on after RUN_S for the tour under way to end
STAGE_EVERY = 25.0
STAND_S = 15.0
PASSAGE_RUNS = 3
PASSAGE_S = 60.0
GAP = (23.65, 11.0)                        # the east gallery's door, between gallery-south and gallery-north
GAP_CLOSERS = ((23.7, 10.75), (23.7, 11.3))
PASSAGE_START = (22.2, 10.9, 0.0)         # 1.5 m before the door
PIN_S = 0.05                               # s between puttings back of the closers (their drift: < 1.5 cm)
MUSEUM = load_default_museum()
SEGS, SEG_CLS = static_segments(MUSEUM)


def log(*a) -> None:
    print(*a, file=sys.stderr, flush=True)


class TourDriver(Node):
    """Drives the museum file's tours: plan.goal per exhibit, the head on it, a pause, the next (§5.1)."""

    name = "tourdriver"

    def __init__(self, bus, clock) -> None:
        super().__init__(bus, clock)
        self.legs = [(tour, e) for tour in ("tour1", "tour2") for e in MUSEUM.tours[tour]] + [("home", None)]
        self.k = -1
        self.leg_t = 0.0
        self.pause_until = -math.inf
        self.path: PlanPath | None = None
        self.failed: set[str] = set()
        self.done: list[tuple[str, bool]] = []
        self.arrivals = 0

    @on("plan.path")
    def on_path(self, msg: PlanPath) -> None:
        self.path = msg

    def current(self) -> tuple[str, object] | None:
        return self.legs[self.k] if 0 <= self.k < len(self.legs) else None

    async def _next(self) -> None:
        prev = self.current()
        self.k += 1
        cur = self.current()
        if prev is not None and prev[0] != "home" and (cur is None or cur[0] != prev[0]):
            self.done.append((prev[0], prev[0] not in self.failed))
        if cur is None:
            return
        now = self.clock.now()
        self.leg_t = now
        tour, ex = cur
        if ex is None:
            x, y, th = MUSEUM.home
        else:
            e = MUSEUM.exhibit(ex)
            x, y, th = e.approach
            await self.publish("interaction.pantilt", PanTiltRequest(t=now, mode="track", x=e.position[0],
                                                                     y=e.position[1]))
        await self.publish("plan.goal", PlanGoal(t=now, goals=[Pose(x=x, y=y, theta=th)], label=f"{tour}:{ex}"))

    @periodic(0.25)
    async def drive(self) -> None:
        now = self.clock.now()
        if self.k < 0:
            await self._next()
            return
        cur = self.current()
        if cur is None:
            return
        if now < self.pause_until:
            return
        if self.pause_until > -math.inf:
            self.pause_until = -math.inf
            await self._next()
            return
        p = self.path
        label = f"{cur[0]}:{cur[1]}"
        if p is not None and p.label == label and p.state == "arrived" and p.t >= self.leg_t:
            self.arrivals += 1
            self.pause_until = now + PAUSE_S
        elif now - self.leg_t > LEG_TIMEOUT:
            self.failed.add(cur[0])
            self.pause_until = now

    def driving(self) -> bool:
        return self.current() is not None and self.pause_until == -math.inf


class ButtonVisitor(Node):
    """Visitors at the robot (§5.1): whenever it waits at home they press Tour 1 or Tour 2 (alternately) on the
    simulated buttons and let task control (services/tasks) give the tour; nobody presses "more". A tour is
    completed when every one of its exhibits was explained and the robot is home again."""

    name = "buttonvisitor"

    def __init__(self, bus, clock, sim: SimNode) -> None:
        super().__init__(bus, clock)
        self.sim = sim
        self.state = None
        self.k = 0
        self.pressed_t = -math.inf
        self.tour = ""
        self.explained: list[str] = []
        self.done: list[tuple[str, bool]] = []
        self.started = 0             # tours started (a press answered by tasks.state's tour)
        self.arrivals = 0
        self.pressing = True         # False after the run's time: the tour under way is let end, no new one
        self.skips: list[str] = []   # why tasks skipped an exhibit (tasks.state's reason)

    @on("tasks.state")
    def on_state(self, msg) -> None:
        prev, self.state = self.state, msg
        if msg.event == "skipped" and msg.reason and (not self.skips or self.skips[-1] != msg.reason):
            self.skips.append(msg.reason)
        if msg.mode == "explaining" and (prev is None or prev.mode != "explaining") and msg.current is not None:
            self.explained.append(msg.current.exhibit)
            self.arrivals += 1
        if msg.tour:
            if not self.tour:
                self.started += 1
            self.tour = msg.tour
        elif self.tour and msg.mode == "idle":
            want = list(MUSEUM.tours[self.tour])
            self.done.append((self.tour, [e for e in self.explained if e in want] == want))
            self.tour, self.explained = "", []

    @periodic(0.5)
    async def visit(self) -> None:
        st, now = self.state, self.clock.now()
        if not self.pressing or st is None or st.mode != "idle" or st.tour or now - self.pressed_t < 10.0:
            return
        self.pressed_t = now
        await self.sim.press_button("red" if self.k % 2 == 0 else "yellow")
        self.k += 1

    def driving(self) -> bool:
        return self.state is not None and self.state.mode in ("driving", "returning")

    def touring(self) -> bool:
        return bool(self.tour)


class Referee(Node):
    """Scores every detection.people and the scan-differencing baseline against the truth; stages blockers."""

    name = "referee"

    def __init__(self, bus, clock, sim: SimNode, driver: TourDriver) -> None:
        super().__init__(bus, clock)
        self.sim, self.driver = sim, driver
        self.counts = {k: 0 for k in ("ours_tp", "ours_det", "ours_found", "base_tp", "base_det", "base_found",
                                      "visible")}
        self.tracker = PeopleTracker(PeopleParams())
        self.history: list[tuple[float, np.ndarray]] = []
        self.path: PlanPath | None = None
        self.horns: list[float] = []
        self.events: list[dict] = []
        self.next_stage = STAGE_EVERY
        self.standing: tuple[int, float] | None = None
        self.truth_scan: dict | None = None

    def visible(self, tr: dict) -> np.ndarray:
        """Visitors (K, 2) within NEAR_M of the robot in the laser's line of sight."""
        vis = np.asarray(tr["visitors"], dtype=np.float64).reshape(-1, 2)
        rx, ry = tr["x"], tr["y"]
        d = np.hypot(vis[:, 0] - rx, vis[:, 1] - ry)
        cand = np.flatnonzero(d < NEAR_M)
        if not len(cand):
            return np.zeros((0, 2))
        circles, circ_cls, _ = self.sim.world.geometry()
        ang = np.arctan2(vis[cand, 1] - ry, vis[cand, 0] - rx)
        r, _, _ = cast_rays(rx, ry, ang, NEAR_M + 1.0, SEGS, SEG_CLS, circles.copy(), circ_cls.copy(), LASER_MASK)
        rad = self.sim.world.crowd.radius[cand]
        ok = r >= d[cand] - rad - 0.05
        return vis[cand[ok]]

    def score(self, prefix: str, tracks: np.ndarray, tr: dict, visible: np.ndarray) -> None:
        vis = np.asarray(tr["visitors"], dtype=np.float64).reshape(-1, 2)
        rx, ry = tr["x"], tr["y"]
        t = np.asarray(tracks, dtype=np.float64).reshape(-1, 2)
        t = t[np.hypot(t[:, 0] - rx, t[:, 1] - ry) < NEAR_M]
        if len(t) and len(vis):
            dmin = np.hypot(t[:, None, 0] - vis[None, :, 0], t[:, None, 1] - vis[None, :, 1]).min(axis=1)
            self.counts[prefix + "_tp"] += int((dmin < MATCH_M).sum())
        self.counts[prefix + "_det"] += len(t)
        if len(visible) and len(t):
            dv = np.hypot(visible[:, None, 0] - t[None, :, 0], visible[:, None, 1] - t[None, :, 1]).min(axis=1)
            self.counts[prefix + "_found"] += int((dv < MATCH_M).sum())

    @on("detection.people")
    def on_people(self, msg: DetectedPeople) -> None:
        tr = self.sim.world.truth()
        visible = self.visible(tr)
        self.counts["visible"] += len(visible)
        self.score("ours", msg.tracks[:, :2], tr, visible)
        self.truth_scan = tr

    @on("localize.beams")
    def on_beams(self, msg: BeamLabels) -> None:
        """The baseline: plain scan differencing in the world frame, then the same clustering and tracking."""
        r = msg.ranges.astype(np.float64)
        a = msg.angles.astype(np.float64) + msg.pose.theta
        ok = r < DEFAULT_ROBOT.laser.max_range - 1e-3
        pts = np.column_stack([msg.pose.x + r * np.cos(a), msg.pose.y + r * np.sin(a)])[ok]
        self.history.append((msg.t, pts))
        while len(self.history) > 2 and self.history[1][0] <= msg.t - 0.5:
            self.history.pop(0)
        old_t, old = self.history[0]
        moved = np.zeros((0, 2))
        if msg.t - old_t >= 0.4 and len(old) and len(pts):
            d = np.hypot(pts[:, None, 0] - old[None, :, 0], pts[:, None, 1] - old[None, :, 1]).min(axis=1)
            moved = pts[d > DIFF_M]
        self.tracker.update(msg.t, people_from_endpoints(moved, (msg.pose.x, msg.pose.y)))
        tracks, _ = self.tracker.tracks()
        tr = self.sim.world.truth()
        self.score("base", tracks[:, :2], tr, self.visible(tr))

    @on("interaction.sound")
    def on_sound(self, msg) -> None:
        if msg.name == "horn":
            self.horns.append(self.clock.now())

    @on("plan.path")
    def on_path(self, msg: PlanPath) -> None:
        self.path = msg
        now = self.clock.now()
        tr = self.sim.world.truth()
        for ev in self.events:
            if ev["detour"] is None and now - ev["t"] < 30.0 and msg.state == "ok" and len(msg.points) \
                    and tr["v"] > 0.3:
                d = np.hypot(msg.points[:, 0] - ev["x"], msg.points[:, 1] - ev["y"]).min()
                if d > 0.6:
                    ev["detour"] = now - ev["t"]

    @periodic(0.5)
    def stage(self) -> None:
        """A wanderer steps into the robot's way while it drives, and stands there STAND_S seconds."""
        now = self.clock.now()
        w = self.sim.world
        if self.standing is not None:
            # Truth: did the visitor stop the robot (it stood, the visitor within 1.5 m ahead)? Then its
            # progress failed and the horn is due; otherwise it drove round (§5.3: no horn needed).
            ev, tr = self.events[-1], w.truth()
            vx, vy = tr["visitors"][ev["visitor"]]
            d = math.hypot(vx - tr["x"], vy - tr["y"])
            ahead = abs(math.remainder(math.atan2(vy - tr["y"], vx - tr["x"]) - tr["theta"], math.tau)) < 1.0
            if ev["stopped"] is None and tr["v"] < 0.1 and d < 1.5 and ahead:
                ev["stopped"] = now - ev["t"]
        if self.standing is not None and now >= self.standing[1]:
            release_visitor(w, self.standing[0])
            self.standing = None
        if self.standing is not None or now < self.next_stage or not self.driver.driving():
            return
        tr = w.truth()
        if tr["v"] < 0.5:
            return
        ahead = (tr["x"] + 1.6 * math.cos(tr["theta"]), tr["y"] + 1.6 * math.sin(tr["theta"]))
        if solid_clearance(MUSEUM, np.array([ahead]))[0] < 0.6:
            return
        vis = np.asarray(tr["visitors"]).reshape(-1, 2)
        if (np.hypot(vis[:, 0] - ahead[0], vis[:, 1] - ahead[1]) < 0.7).any():
            return
        cand = [i for i in np.argsort(-np.hypot(vis[:, 0] - tr["x"], vis[:, 1] - tr["y"]))
                if w.crowd.behaviour[i] == WANDER]
        if not cand:
            return
        i = int(cand[0])
        try:
            stand_visitor(w, i, *ahead)
        except ValueError:
            return
        self.standing = (i, now + STAND_S)
        self.next_stage = now + STAGE_EVERY
        self.events.append({"t": now, "x": ahead[0], "y": ahead[1], "visitor": i, "detour": None, "stopped": None})


async def run(seed: int, run_s: float = RUN_S) -> dict:
    clock = SimClock()
    bus = InMemoryBus(clock=clock)
    start = list(MUSEUM.home)
    sim = SimNode(bus, clock, SimSettings(museum="bonn", seed=seed, visitors=VISITORS, start=start))
    try:
        from services.tasks.node import TasksNode, TasksSettings
    except ImportError:        # without task control the bench drives the tours itself
        TasksNode = None
    if TasksNode is not None:
        driver = ButtonVisitor(bus, clock, sim)
        extra = [TasksNode(bus, clock, TasksSettings()), driver]
    else:
        driver = TourDriver(bus, clock)
        extra = [driver]
    ref = Referee(bus, clock, sim, driver)
    det = DetectionNode(bus, clock, DetectionSettings())
    nodes = [sim, BaseNode(bus, clock, BaseSettings()), LaserNode(bus, clock, LaserSettings()),
             LocalizeNode(bus, clock, LocalizeSettings(initial_pose=start)), MapNode(bus, clock, MapSettings()),
             PlanNode(bus, clock, PlanSettings()), ColliNode(bus, clock, ColliSettings()),
             InteractionNode(bus, clock, InteractionSettings()), det, *extra, ref]
    ls = Lockstep(nodes, bus, clock)
    await ls.start()
    await ls.run_for(run_s)
    # Every tour started is let end (no new one): tour_completed_ratio is over all tours started.
    extra_t = 0.0
    if isinstance(driver, ButtonVisitor):
        driver.pressing = False
        while driver.touring() and extra_t < END_TOUR_S:
            await ls.run_for(5.0)
            extra_t += 5.0
    lat = []
    for ev in ref.events:
        h = [t - ev["t"] for t in ref.horns if 0.0 <= t - ev["t"] <= 10.0]
        ev["horn"] = min(h) if h else None
        lat.append(ev["horn"])
    c = ref.counts
    started = getattr(driver, "started", len(driver.done))
    return {"kind": "tour", "seed": seed, "counts": c, "events": ref.events, "horn_latency": lat,
            "detour": [ev["detour"] for ev in ref.events], "tours": driver.done, "started": started,
            "unfinished": started - len(driver.done), "extra_s": extra_t, "arrivals": driver.arrivals,
            "skips": getattr(driver, "skips", []),
            "horns": len(ref.horns), "contacts": len(sim.world.all_contacts), "legs": driver.k,
            "tasks": TasksNode is not None}


async def run_passage(seed: int, run_s: float = PASSAGE_S) -> dict:
    """One closed-passage trial: the door closes for good as the robot comes; when does it go round?"""
    clock = SimClock()
    bus = InMemoryBus(clock=clock)
    start = list(PASSAGE_START)
    sim = SimNode(bus, clock, SimSettings(museum="bonn", seed=seed, visitors=VISITORS, start=start))
    nodes = [sim, BaseNode(bus, clock, BaseSettings()), LaserNode(bus, clock, LaserSettings()),
             LocalizeNode(bus, clock, LocalizeSettings(initial_pose=start)), MapNode(bus, clock, MapSettings()),
             PlanNode(bus, clock, PlanSettings()), ColliNode(bus, clock, ColliSettings()),
             InteractionNode(bus, clock, InteractionSettings()), DetectionNode(bus, clock, DetectionSettings())]
    watch = PassageWatch(bus, clock, sim)
    ls = Lockstep([*nodes, watch], bus, clock)
    await ls.start()
    ax, ay, ath = MUSEUM.exhibit("8").approach
    await bus.publish("plan.goal", PlanGoal(t=clock.now(), goals=[Pose(x=ax, y=ay, theta=ath)], label="8",
                                            source="bench"))
    t0 = clock.now()
    while clock.now() - t0 < run_s and watch.arrived is None:
        await ls.run_for(0.5)
    return {"kind": "passage", "seed": seed, "closed": watch.closed, "detour": watch.detour,
            "arrived": watch.arrived, "through_gap_first": watch.through_gap, "horns": watch.horns,
            "pinned": watch.pinned, "max_y": watch.max_y}


class PassageWatch(Node):
    """Closes the door when the robot, on a path through it, is 3 m away; times the global detour."""

    name = "passagewatch"

    def __init__(self, bus, clock, sim: SimNode) -> None:
        super().__init__(bus, clock)
        self.sim = sim
        self.closed: float | None = None
        self.detour: float | None = None
        self.arrived: float | None = None
        self.through_gap = False
        self.horns = 0
        self.path: PlanPath | None = None
        self.closers: list[tuple[int, float, float]] = []
        self.pinned = 0
        self.max_y = -math.inf           # truth: how far north the robot got after the closing (round the gallery)

    @on("interaction.sound")
    def on_sound(self, msg) -> None:
        self.horns += msg.name == "horn" and self.closed is not None

    @on("plan.path")
    def on_path(self, msg: PlanPath) -> None:
        self.path = msg
        now = self.clock.now()
        if msg.state == "arrived" and self.closed is not None and self.arrived is None:
            self.arrived = now - self.closed
        if msg.state != "ok" or not len(msg.points):
            return
        via_gap = np.hypot(msg.points[:, 0] - GAP[0], msg.points[:, 1] - GAP[1]).min() < 0.8
        if self.closed is None:
            self.through_gap = self.through_gap or via_gap
        elif self.detour is None and msg.points[:, 1].max() > 19.0:
            self.detour = now - self.closed

    @periodic(PIN_S)
    def close(self) -> None:
        if self.closed is not None:
            self.pin()
            return
        if not self.through_gap:
            return
        tr = self.sim.world.truth()
        if math.hypot(tr["x"] - GAP[0], tr["y"] - GAP[1]) > 3.0:
            return
        w = self.sim.world
        vis = np.asarray(tr["visitors"]).reshape(-1, 2)
        order = [int(i) for i in np.argsort(np.hypot(vis[:, 0] - GAP[0], vis[:, 1] - GAP[1]))
                 if w.crowd.behaviour[i] == WANDER]
        for i, (x, y) in zip(order, GAP_CLOSERS, strict=False):
            stand_visitor(w, i, x, y)
            self.closers.append((i, x, y))
        self.closed = self.clock.now()

    def pin(self) -> None:
        """The closers hold their ground: put back on their spots (what the robot, a passer-by or their own
        personal space moved them by)."""
        for i, x, y in self.closers:
            stand_visitor(self.sim.world, i, x, y)
            self.pinned += 1
        self.max_y = max(self.max_y, self.sim.world.truth()["y"])


def run_sync(args: tuple) -> dict:
    if args[0] == "passage":
        return asyncio.run(run_passage(*args[1:]))
    return asyncio.run(run(*args[1:]))


def ratio(a: int, b: int) -> float:
    return a / b if b else float("nan")


def main() -> None:
    global RUNS, RUN_S
    if "--quick" in sys.argv:       # a smoke run: one short run
        RUNS, RUN_S = 1, 40.0
    if "--passage" in sys.argv:     # only the closed-door trials (global detour)
        RUNS = 0
    wall0 = time.perf_counter()
    seeds = [SEED + k for k in range(RUNS)]
    log(f"{RUNS} runs x {RUN_S:.0f} simulated s, Bonn, {VISITORS} visitors (default mix), blocker every "
        f"{STAGE_EVERY:.0f} s while driving")
    with ProcessPoolExecutor(max_workers=2, mp_context=multiprocessing.get_context("spawn")) as pool:
        jobs = [("tour", s, RUN_S) for s in seeds] + [("passage", SEED + 100 + k, PASSAGE_S)
                                                      for k in range(PASSAGE_RUNS)]
        out = list(pool.map(run_sync, jobs))
    results = [r for r in out if r.get("kind") != "passage"]
    passages = [r for r in out if r.get("kind") == "passage"]
    per_run = []
    for r in results:
        c = r["counts"]
        row = {"prec": ratio(c["ours_tp"], c["ours_det"]), "rec": ratio(c["ours_found"], c["visible"]),
               "base_prec": ratio(c["base_tp"], c["base_det"]), "base_rec": ratio(c["base_found"], c["visible"])}
        per_run.append(row)
        done = r["tours"]
        log(f"seed {r['seed']}: precision {row['prec']:.3f} recall {row['rec']:.3f} | scan differencing "
            f"precision {row['base_prec']:.3f} recall {row['base_rec']:.3f} | blockers {len(r['events'])}, horn "
            f"latencies {[None if x is None else round(x, 2) for x in r['horn_latency']]}, detours "
            f"{[None if x is None else round(x, 1) for x in r['detour']]}, horns {r['horns']}, tours {done} "
            f"(started {r['started']}, {r['extra_s']:.0f} s after the run for the last to end; skipped: "
            f"{r['skips']}), "
            f"arrivals {r['arrivals']}, legs {r['legs']}, contacts {r['contacts']}")
    lat = [x for r in results for x in r["horn_latency"] if x is not None]
    missed = sum(x is None for r in results for x in r["horn_latency"])
    evs = [ev for r in results for ev in r["events"]]
    stopped = [ev for ev in evs if ev["stopped"] is not None]
    rounded = [ev for ev in evs if ev["stopped"] is None]
    got = sum(ev["horn"] is not None for ev in stopped)
    lats = sorted(round(ev["horn"], 2) for ev in stopped if ev["horn"] is not None)
    log(f"blockers: {len(evs)}; {len(stopped)} stopped the robot (horn due), {got} of them got it, latencies {lats}; "
        f"{len(rounded)} were driven round without a stop, {sum(ev['horn'] is not None for ev in rounded)} of them "
        f"got a horn anyway")
    drive_on = [x for r in results for x in r["detour"] if x is not None]
    for r in passages:
        log(f"passage seed {r['seed']}: first path through the door {r['through_gap_first']}, closed at "
            f"{r['closed']}, global detour after {r['detour']} s, arrived {r['arrived']} s after the closing, "
            f"horns {r['horns']}, closers put back {r['pinned']} times, the robot (truth) got to y = {r['max_y']:.1f} "
            f"(the door at y = {GAP[1]}, round the gallery's north end at y > 19)")
    det = [r["detour"] for r in passages if r["detour"] is not None]
    no_det = sum(r["detour"] is None for r in passages)
    tours = [ok for r in results for _, ok in r["tours"]]
    started = sum(r["started"] for r in results)
    unfinished = sum(r["unfinished"] for r in results)
    keys = ("prec", "rec", "base_prec", "base_rec")
    med = {k: statistics.median([row[k] for row in per_run]) if per_run else float("nan") for k in keys}
    log(f"median over runs: ours precision {med['prec']:.3f} recall {med['rec']:.3f}; scan differencing "
        f"precision {med['base_prec']:.3f} recall {med['base_rec']:.3f}")
    log(f"horn: {len(lat)} blockers got it, {missed} did not within 10 s; drive-on p50 "
        f"{statistics.median(drive_on) if drive_on else None} s; global detour in {len(det)} passage trials, "
        f"none in {no_det}; tours started {started}, completed {sum(tours)}, ended incomplete "
        f"{len(tours) - sum(tours)}, still running at the end {unfinished}; wall "
        f"{time.perf_counter() - wall0:.0f} s")
    def r4(v: float) -> float | None:
        return None if math.isnan(v) else round(v, 4)

    print(json.dumps({"people_precision": r4(med["prec"]), "people_recall": r4(med["rec"]),
                      "horn_latency_s_p50": round(statistics.median(lat), 3) if lat else None,
                      "global_detour_s_p50": round(statistics.median(det), 3) if det else None,
                      "tour_completed_ratio": round(sum(tours) / started, 4) if started else None}))


if __name__ == "__main__":
    main()
