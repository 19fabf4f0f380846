"""Carries a deployment's scenario out on the whole system in lockstep (paper §6; DESIGN §3, §7).

Every node of compose/museum.toml runs in one process on simulated time, the router between the two
buses. At each event's instant the runner acts as the world around the robot does: it draws the crowd
anew (sim/world), moves a stool, kidnaps the robot, presses a button on the simulated robot, queues a
web user's request through the web service's own request path (validated by web_position's
`tour_request`, turned away as its POST /api/requests does while tasks.state says the robot is out of
service, put on tasks.request by its `submit`), changes the batteries (the operator's pause on tasks.request:
the queue is kept and served after the change, the requests made during it fail with the reason, as the
paper's did, §6: refused by web_position once tasks.state tells it, by tasks before), cuts the radio link
(the router's outage). Two observer nodes, one per bus, watch the truth, the beliefs, the journal and the horns.
"""

from __future__ import annotations

import math
import resource
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from compose.deploy.scenario import BATTERY, NORMAL_MIX, Event, ScenarioParams, choose_press, schedule
from compose.deploy.statistics import (
    INVISIBLE,
    Detours,
    LocTrack,
    Motion,
    Requests,
    collision_table,
    collisions,
    robot_collisions,
    way_blocked,
)
from shared.messages import Belief, ColliState, PlanPath, SoundRequest, TasksState, TourRequest, Truth
from shared.museum import load_museum, museum_path
from shared.node import Node, periodic

JOURNAL_EVERY_S = 1.0    # s between two reads of the task control's journal


@dataclass
class Day:
    """Everything the observers saw, for the statistics and the report's plots."""

    motion: Motion = field(default_factory=Motion)
    loc: LocTrack = field(default_factory=LocTrack)
    requests: Requests = field(default_factory=Requests)
    detours: Detours = field(default_factory=Detours)
    horns: int = 0
    tours: int = 0
    presses: int = 0
    mode: str = "idle"
    colli_mode: str = ""                 # the speed mode colli drives in (colli.state)
    tour: str = ""
    visitors: list[tuple[float, int]] = field(default_factory=list)   # (t, crowd size) at each draw
    battery: list[tuple[float, float]] = field(default_factory=list)
    outages: list[tuple[float, float]] = field(default_factory=list)
    kidnaps: list[tuple[float, float, float]] = field(default_factory=list)
    stool_moves: int = 0
    stool_moves_refused: int = 0
    episodes: dict[str, int] = field(default_factory=dict)
    night_t: float | None = None
    web_sent: int = 0
    journal_counts: dict = field(default_factory=dict)      # the task control's counters, newest journal entry


class Watch(Node):
    """An observer on one bus: feeds the Day from what it reads (it publishes nothing)."""

    def __init__(self, bus, clock, day: Day, side: str) -> None:
        self.name = f"deploy.watch.{side}"
        super().__init__(bus, clock)
        self.day = day
        self.side = side
        self._journal_id: str | None = None
        if side == "onboard":
            self.subscribe("sim.truth", self.on_truth, start="all")
            self.subscribe("tasks.state", self.on_tasks)
            self.subscribe("colli.state", self.on_colli)
        else:
            self.subscribe("plan.path", self.on_path)
            self.subscribe("localize.belief", self.on_belief, start="all")
            self.subscribe("interaction.sound", self.on_sound)

    def on_truth(self, msg: Truth) -> None:
        self.day.motion.add(msg.t, msg.pose.x, msg.pose.y, msg.pose.theta, msg.v, msg.distance, self.day.colli_mode)

    def on_tasks(self, msg: TasksState) -> None:
        if msg.tour and not self.day.tour:
            self.day.tours += 1
        self.day.mode, self.day.tour = msg.mode, msg.tour

    def on_colli(self, msg: ColliState) -> None:
        self.day.colli_mode = msg.mode
        target = (msg.target.x, msg.target.y) if msg.target is not None else None
        self.day.detours.colli(msg.t, msg.v, way_blocked(target, msg.obstacles, msg.obstacle_kind))

    def on_path(self, msg: PlanPath) -> None:
        self.day.detours.plan(msg.detour)

    def on_belief(self, msg: Belief) -> None:
        truth = self.day.motion.pose_at(msg.t)
        if truth is not None:
            self.day.loc.add(msg.t, math.hypot(msg.pose.x - truth[0], msg.pose.y - truth[1]))

    @periodic(JOURNAL_EVERY_S)
    async def read_journal(self) -> None:
        """The task control's newest journal entry, once a simulated second: it lists every request and its
        state (the closed ones too), so reading each of its thousands of writes a day would only repeat it."""
        if self.side != "offboard":
            return
        env = await self.bus.latest("tasks.journal")
        if env is None or env.id == self._journal_id or not isinstance(env.msg, dict):
            return
        self._journal_id = env.id
        msg = env.msg
        self.day.requests.journal(float(msg.get("t", self.clock.now())), msg)
        self.day.journal_counts = dict(msg.get("counts", {}))

    def on_sound(self, msg: SoundRequest) -> None:
        self.day.horns += msg.name == "horn"


class Deployment:
    """The lockstep system, its scenario and the observers; `run()` carries the day out."""

    def __init__(self, museum: str, params: ScenarioParams, seed: int, mcap: str | None = None) -> None:
        from compose.lockstep import Lockstep

        self.museum_name = museum
        self.museum = load_museum(museum_path(museum))
        self.params = params
        self.seed = seed
        m = self.museum
        self.events = schedule(params, seed, [(e.id, len(e.viewpoints)) for e in m.exhibits],
                               [s.id for s in m.stools])
        first = self.events[0] if self.events and self.events[0].kind == "crowd" and self.events[0].t == 0 else None
        visitors, mix = (first.args["visitors"], first.args["mix"]) if first else (0, dict(NORMAL_MIX))
        if first is not None:
            self.events = self.events[1:]
        # The robot opens the day at home, where the staff switched it on: localize starts from there
        # (global localization is tried by the kidnappings).
        overrides = {"museum": museum, "seed": seed, "visitors": visitors, "mix": mix,
                     "initial_pose": list(m.home), "horn_heed": params.horn_heed}
        self.ls = Lockstep.from_deployment(overrides=overrides)
        self.ls.timing = True
        self.day = Day()
        self.day.visitors.append((0.0, visitors))
        self.sim = self.ls.node("sim")
        self.web = self.ls.node("web_position")
        self.router = self.ls.node("router")
        self.watches = [Watch(self.ls.bus_for(side), self.ls.clock, self.day, side) for side in ("onboard", "offboard")]
        self.ls.nodes += self.watches
        self.recorder = None
        if mcap:
            from services.recorder.node import RecorderNode, RecorderSettings

            self.recorder = RecorderNode(self.ls.bus_for("offboard"), self.ls.clock,
                                         RecorderSettings(museum=museum, seed=seed, live=False))
            self.ls.nodes.append(self.recorder)
        self.mcap = mcap
        self.battery_until = -math.inf
        self.op_seq = 0                                  # the operator's commands to tasks (pause / resume)
        self.counts: dict[str, int] = {}

    # --- the world around the robot --------------------------------------------------------------
    async def apply(self, ev: Event) -> None:
        """Carry out one event at the current instant."""
        self.counts[ev.kind] = self.counts.get(ev.kind, 0) + 1
        now = self.ls.clock.now()
        world = self.sim.world
        d = self.day
        if ev.kind == "crowd":
            world.set_visitors(int(ev.args["visitors"]), ev.args["mix"])
            d.visitors.append((now, int(ev.args["visitors"])))
            if "episode" in ev.args:
                d.episodes[ev.args["episode"]] = d.episodes.get(ev.args["episode"], 0) + 1
        elif ev.kind == "night":
            d.night_t = now
        elif ev.kind == "stool":
            self._move_stool(ev)
        elif ev.kind == "kidnap":
            self._kidnap(ev)
        elif ev.kind == "outage":
            self.router.start_outage(float(ev.args["duration"]))
            d.outages.append((now, now + float(ev.args["duration"])))
        elif ev.kind == "battery_start":
            self.battery_until = float(ev.args["until"])
            d.battery.append((now, self.battery_until))
            await self._battery_change(now)
        elif ev.kind == "battery_end":
            self.battery_until = -math.inf
            await self._operator("resume", now)
        elif ev.kind == "press":
            colour = choose_press(d.mode, list(self.sim.hmi.lit), float(ev.args["u"]))
            if colour is not None and world.crowd.n > 0:
                d.presses += 1
                await self.sim.press_button(colour)
        elif ev.kind == "web":
            await self._web(ev, now)

    def _move_stool(self, ev: Event) -> None:
        world, rng = self.sim.world, np.random.default_rng(ev.seed)
        exhibits = self.museum.exhibits
        for _ in range(30):
            e = exhibits[int(rng.integers(0, len(exhibits)))]
            x, y = e.approach[0] + rng.uniform(-1.5, 1.5), e.approach[1] + rng.uniform(-1.5, 1.5)
            try:
                world.move_stool(ev.args["stool"], float(x), float(y))
            except ValueError:
                continue
            self.day.stool_moves += 1
            return
        self.day.stool_moves_refused += 1

    def _kidnap(self, ev: Event) -> None:
        world, rng = self.sim.world, np.random.default_rng(ev.seed)
        poses = [e.approach for e in self.museum.exhibits if not e.web_only] + [self.museum.home]
        tr = world.truth()
        far = [p for p in poses if math.hypot(p[0] - tr["x"], p[1] - tr["y"]) > 3.0] or poses
        for k in rng.permutation(len(far)):
            x, y, th = far[int(k)]
            try:
                world.kidnap(float(x), float(y), float(th + rng.uniform(-math.pi, math.pi)))
            except ValueError:
                continue
            self.day.kidnaps.append((self.ls.clock.now(), float(x), float(y)))
            return

    async def _battery_change(self, now: float) -> None:
        """The robot goes out of service: the operator pauses tasks (the queue is kept, new requests refused)."""
        await self._operator("pause", now, BATTERY)

    async def _operator(self, kind: str, now: float, reason: str = "") -> None:
        """The operator's pause or resume, on tasks.request as the operator's commands reach tasks."""
        self.op_seq += 1
        rid = f"op-{kind}-{self.op_seq}"
        await self.web.bus.enqueue("tasks.request", TourRequest(t=now, kind=kind, request_id=rid, reason=reason,
                                                                origin="operator", source="deploy"))

    async def _web(self, ev: Event, now: float) -> None:
        from services.web_position.core import tour_request

        rid = ev.args["request_id"]
        req = tour_request({"user": ev.args["user"], "items": ev.args["items"]}, rid, now, self.museum,
                           origin="web")
        self.day.web_sent += 1
        held = self.web.out_of_service()
        if held:            # POST /api/requests answers 409 out_of_service: the request never reaches tasks
            self.day.requests.refuse(now, rid, "web", held, req.user)
            return
        await self.web.submit(req)

    # --- running ----------------------------------------------------------------------------------
    async def run(self, progress: bool = True) -> dict:
        t_wall = time.monotonic()
        cpu0 = time.process_time()
        ls = self.ls
        await ls.start()
        if self.recorder is not None:
            self.recorder.start_recording(self.mcap)
        total = self.params.total_s
        bar = DeployProgress(total, self.day) if progress else None
        setup_s = time.monotonic() - t_wall
        t_run, cpu_run = time.monotonic(), time.process_time()
        for ev in self.events:
            if ev.t > total:
                break
            if ev.t > ls.clock.now():
                await ls.run_until(ev.t, progress=bar, progress_every=10.0)
            await self.apply(ev)
            await ls.settle()
        await ls.run_until(total, progress=bar, progress_every=10.0)
        await self.watches[1].read_journal()           # what became of the requests by the end
        run_s, run_cpu_s = time.monotonic() - t_run, time.process_time() - cpu_run
        await ls.stop()
        return self.result(setup_s, run_s, time.process_time() - cpu0, run_cpu_s)

    def result(self, setup_s: float, run_s: float, cpu_s: float, run_cpu_s: float) -> dict:
        d, world = self.day, self.sim.world
        cols = collisions(world.all_contacts)
        table = collision_table(cols)
        km = d.motion.distance / 1000.0
        robot_people = table["person"]
        req = d.requests.summary(excused=(BATTERY,))     # the target allows failures for battery changes
        colli = self.ls.node("colli")
        visitors_peak = max((n for _, n in d.visitors), default=0)
        hours = self.ls.clock.now() / 3600.0
        visitor_hours = 0.0
        for (t0, n), (t1, _) in zip(d.visitors, d.visitors[1:] + [(self.ls.clock.now(), 0)], strict=True):
            visitor_hours += n * (t1 - t0) / 3600.0
        loc = d.loc.summary()
        motion = d.motion.summary()
        invisible = sum(table[k] for k in INVISIBLE)
        n_cols = robot_collisions(table)                 # the robot's doing
        by_origin = req["by_origin"]
        web = by_origin.get("web", {"served": 0, "failed": 0, "open": 0})
        users = {r.get("user") for r in (*d.requests.records.values(), *d.requests.refused.values())
                 if r.get("origin") == "web"}
        statistics = {
            "hours": round(hours, 4),
            "visitors_peak": visitors_peak, "visitor_hours": round(visitor_hours, 2),
            "tours_onboard": d.tours, "button_presses": d.presses,
            "web_requests": web["served"] + web["failed"] + web["open"], "web_users": len(users),
            "distance_km": round(km, 4),
            "max_speed_mps": motion["max_speed_mps"], "mean_speed_mps": motion["mean_speed_mps"],
            "speed_by_mode": motion["by_mode"],          # guide (on-board tours, 0.8 m/s) and web (0.3-0.5 m/s)
            "collisions": table, "collisions_total": n_cols,
            # each collision, to judge it: when, where, with what, the speeds, who moved (people: robot | other)
            "collision_list": [{k: round(v, 3) if isinstance(v, float) else v for k, v in c.items()
                                if k in ("t", "what", "id", "x", "y", "speed", "robot_v", "robot_toward",
                                         "other_toward", "by")} for c in cols],
            "collisions_people_per_km": round(robot_people / km, 4) if km > 0 else None,
            "collisions_per_km": round(n_cols / km, 4) if km > 0 else None,
            "invisible_collisions": invisible,
            "hazard_entries": len(world.all_hazards),
            "exhibits_explained": int(d.journal_counts.get("visits", 0)),
            "requests": req,
            "localization": loc,
            "horns": d.horns,
            "horns_heeded": int(getattr(self.sim, "horns_heeded", 0)),     # visitors who made room (sim's count)
            "local_detours": d.detours.local,
            "global_detours": d.detours.global_,
            "route_switches": int(colli.route.switches),      # colli's own: every change of the route followed
            "passage_waits": int(colli.passage.waits),
            "stops": dict(sorted(colli.stops.items())),
            "scenario": {"events": dict(sorted(self.counts.items())), "episodes": dict(sorted(d.episodes.items())),
                         "stool_moves": d.stool_moves, "stool_moves_refused": d.stool_moves_refused,
                         "kidnaps": len(d.kidnaps), "battery_changes": len(d.battery), "outages": len(d.outages),
                         "web_sent": d.web_sent, "night_from_h": round(d.night_t / 3600.0, 4)
                         if d.night_t is not None else None},
        }
        nodes = {n.name: n.report() for n in self.ls.nodes if n not in self.watches and n is not self.recorder}
        timing = {"wall_setup_s": round(setup_s, 2), "wall_run_s": round(run_s, 2),
                  "speed_up": round(self.ls.clock.now() / run_s, 3) if run_s > 0 else None, "cpu_s": round(cpu_s, 2),
                  "run_cpu_s": round(run_cpu_s, 2),     # CPU of the process (all threads): the load-free measure
                  "speed_up_cpu": round(self.ls.clock.now() / run_cpu_s, 3) if run_cpu_s > 0 else None,
                  "module_s": {k: round(v, 3) for k, v in sorted(self.ls.time_in.items(), key=lambda kv: -kv[1])},
                  "node_steps": self.ls.steps, "instants": self.ls.instants}
        out = {"museum": self.museum_name, "seed": self.seed, "hours": self.params.hours,
               "simulated_s": round(self.ls.clock.now(), 6), "statistics": statistics, "nodes": nodes,
               "timing": timing}
        if self.recorder is not None and self.recorder.recordings:
            out["recording"] = {k: v for k, v in self.recorder.recordings[-1].items() if k != "recording"}
        return out


class DeployProgress:
    """The day on a terminal: simulated hours, speed-up over real time and running counts."""

    def __init__(self, total_s: float, day: Day, stream=sys.stderr, width: int = 24) -> None:
        self.total, self.day, self.stream, self.width = total_s, day, stream, width
        self.t0 = time.monotonic()
        self.tty = hasattr(stream, "isatty") and stream.isatty()
        self._last_line = -math.inf

    def __call__(self, t: float) -> None:
        frac = min(1.0, t / self.total) if self.total > 0 else 1.0
        wall = time.monotonic() - self.t0
        d = self.day
        served, failed = d.requests.counts()
        text = (f"{t / 3600:5.2f}/{self.total / 3600:.2f} h {t / wall if wall > 0 else 0:5.1f}x  "
                f"{d.motion.distance:7.1f} m  served {served} failed {failed}  horns {d.horns}  "
                f"visitors {d.visitors[-1][1] if d.visitors else 0}")
        if not self.tty:        # a log of a long run: the memory it took too (peak resident set)
            text += f"  rss {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB"
        if self.tty:
            n = int(frac * self.width)
            self.stream.write(f"\r[{'#' * n}{'.' * (self.width - n)}] {text}  ")
            if frac >= 1.0:
                self.stream.write("\n")
            self.stream.flush()
        elif t - self._last_line >= max(300.0, self.total / 20) or frac >= 1.0:
            self._last_line = t
            print(text, file=self.stream, flush=True)
