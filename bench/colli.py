"""colli benchmark (paper §4.1, Table 6): cycle time, and µDWA against the purely sensor-based DWA.

1. Cycle time: one µDWA trial among 30 visitors is recorded (every cycle's inputs); each recorded cycle
   is then replayed REPEATS times through ColliNode.decide (obstacle points, virtual sensors from the
   belief, window and whole-space evaluation, the state message); p50 and p99 over the cycles, median
   over the repeats. The evaluation kernel is also timed against a vectorised numpy version of the same
   maths on the recorded obstacle sets (the baseline of the speed-up, same run).
2. Trials: N seeded trials per variant between random exhibit pairs (approach pose to approach pose) in
   the Bonn museum with 30 visitors of the simulator's default mix (wanderers, followers, a crowd and a
   blocker), on the real sim, base, laser, localize, map, plan and colli nodes in lockstep. A trial ends
   when the planner reports arrival (and the robot truly is within 0.5 m of the goal) or at TIMEOUT.
   The same pairs and seeds for both variants; trials run in --workers processes (interleaved: a run stopped
   early has its share of each kind), each finished trial appended to --results (a stopped run goes on).
   Several --seed values: one pool, figures over all of them.
   Every contact is the simulator's (sim.world: the instant of impact, each body's speed toward the other
   along the line from the robot's centre to the contact point). It is the robot's when the robot drove
   forward (> 0.05 m/s) and moved toward the contact faster (> 0.05 m/s) than the other body moved toward
   it, no faster (by 0.05 m/s) than its drive could go following colli's commands (ramping toward each at the
   torque limit, allowing a cycle's lag): a collision the robot drove into; otherwise the other moved into the
   robot (a visitor walking into it, visitors pushing it into something faster than its own drive took it).
   Contacts with the same object less than SAME_CONTACT_S apart are one.
   Classes: glass, plates, people, walls (walls, exhibits and stools: the obstacles the lasers see).
   The baseline is the purely sensor-based DWA as it was before people were predicted: no virtual
   sensors, only people's current points, no personal space (speed and separation kept), no waiting at
   blocked passages.
3. The single corridor (sim/museums/corridor.toml): N_CORRIDOR µDWA trials between an exhibit in the hall
   and one in the back room, VISITORS_CORRIDOR visitors; in every other trial two stools stand side by
   side across the corridor until STOOL_UNTIL s and are then taken away: the robot must wait and go on.
4. A permanent blockage: a stool put into the east gallery's passage of the Bonn museum ahead of the
   robot (start west of it, goal in the gallery); the time from placing it until the path the robot
   follows keeps 1 m from it (a global detour), None if none within DETOUR_TIMEOUT s; the largest over the seeds.
Visitors in the robot's way heed its horn (detection decides it, interaction plays it) with chance HORN_HEED.
Last line of stdout: one JSON object.
"""

from __future__ import annotations

import asyncio
import copy
import json
import math
import multiprocessing
import statistics
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from compose.lockstep import Lockstep  # noqa: E402
from services.base.node import BaseNode, BaseSettings  # noqa: E402
from services.colli import core, kernels  # noqa: E402
from services.colli.node import ColliNode, ColliSettings  # noqa: E402
from services.detection.node import DetectionNode, DetectionSettings  # noqa: E402
from services.interaction.node import InteractionNode, InteractionSettings  # noqa: E402
from services.laser.node import LaserNode, LaserSettings  # noqa: E402
from services.localize.node import LocalizeNode, LocalizeSettings  # noqa: E402
from services.map.node import MapNode, MapSettings  # noqa: E402
from services.plan.node import PlanNode, PlanSettings  # noqa: E402
from shared.bus import InMemoryBus  # noqa: E402
from shared.clock import SimClock  # noqa: E402
from shared.messages import PlanGoal, PlanPath, Pose, Truth, VelocityCommand  # noqa: E402
from shared.museum import load_default_museum, load_museum, museum_path  # noqa: E402
from shared.node import Node, on, periodic  # noqa: E402
from shared.robot import DEFAULT_ROBOT  # noqa: E402
from sim.node import SimNode, SimSettings  # noqa: E402
from sim.visitors import DEFAULT_MIX  # noqa: E402

N_TRIALS = 30
VISITORS = 30
TIMEOUT = 180.0            # simulated s per trial
ARRIVE_M = 0.5             # truth within this of the goal when the planner reports arrival
REPEATS = 5
SEED = 1999
SAME_CONTACT_S = 1.0       # s: contacts with one object closer in time than this are one collision
CLASSES = {"glass": "glass", "plate": "plates", "person": "people", "wall": "walls", "exhibit": "walls",
           "stool": "walls"}
N_CORRIDOR = 20
VISITORS_CORRIDOR = 20
CORRIDOR_STOOLS = (("s1", 17.0, 4.5), ("s2", 17.0, 5.5))   # side by side across the corridor: closed
STOOL_UNTIL = 40.0                       # s the stool stands there in the blocked corridor trials
DETOUR_START, DETOUR_GOAL = (21.0, 11.0, 0.0), (26.5, 8.5, 0.0)   # Bonn: west of the east gallery's passage
DETOUR_STOOL = ("s3", 23.65, 11.0)       # in that passage
DETOUR_TIMEOUT = 60.0
HORN_HEED = 0.8                          # chance a visitor in the way makes room at the horn (sim.visitors)
MOVED = 0.05                             # m/s: slower than this toward a contact is not moving into it
DRIVE_LAG = 0.25                         # s a command may take to reach the wheels (one colli cycle)
BASELINE = {"virtual_sensors": False, "predict_people": False, "people_space": 0.0, "people_space_gain": 0.0,
            "people_turn": 0.0, "passage_wait": False}


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


class Harness(Node):
    """The bench's tour request and its eyes: sends the goal once, watches the truth and the plan."""

    name = "harness"

    def __init__(self, bus, clock, goal: tuple[float, float, float]) -> None:
        super().__init__(bus, clock)
        self.goal = goal
        self.sent = False
        self.truths: list[Truth] = []
        self.arrived_t: float | None = None
        self.cmds: list[tuple[float, float]] = []      # (t, v) of every base.cmd colli sent

    @periodic(0.5)
    async def request(self) -> None:
        if not self.sent:
            self.sent = True
            g = Pose(x=self.goal[0], y=self.goal[1], theta=self.goal[2])
            await self.publish("plan.goal", PlanGoal(t=self.clock.now(), goals=[g], tolerance=0.3, label="bench"))

    @on("sim.truth")
    def on_truth(self, msg: Truth) -> None:
        self.truths.append(msg)

    @on("base.cmd")
    def on_cmd(self, msg: VelocityCommand) -> None:
        self.cmds.append((msg.t, msg.v))

    def drive_speed(self, t: float) -> float:
        """The fastest forward speed the robot's own drive can have at t: drive_speed of colli's commands, at t
        or DRIVE_LAG before (a command reaches the wheels a little late)."""
        return max(drive_speed(self.cmds, t), drive_speed(self.cmds, t - DRIVE_LAG))

    @on("plan.path")
    def on_plan(self, msg: PlanPath) -> None:
        if msg.state == "arrived" and self.arrived_t is None and self.truths:
            p = self.truths[-1].pose
            if math.hypot(p.x - self.goal[0], p.y - self.goal[1]) <= ARRIVE_M:
                self.arrived_t = self.clock.now()


class RecordingColli(ColliNode):
    """ColliNode that keeps a copy of every cycle's inputs, for replaying the cycle in the timing phase."""

    FIELDS = ("odom_msg", "scan", "sonar", "ir", "tactile", "base_state", "belief", "beams", "plan", "path_target",
              "cmd", "mode")

    def __init__(self, *a, **kw) -> None:
        super().__init__(*a, **kw)
        self.recorded: list[tuple[float, dict]] = []

    def decide(self, now: float):
        snap = {k: getattr(self, k) for k in self.FIELDS}
        snap["odom"] = copy.deepcopy(self.odom)
        snap["people"] = copy.copy(self.people)          # the brace held and last cycle's people points
        snap["route"] = copy.copy(self.route)            # the route followed and the candidate
        snap["passage"] = copy.copy(self.passage)        # a blockage waited for
        self.recorded.append((now, snap))
        return super().decide(now)


def build(variant: str, start, goal, seed: int, record: bool = False, museum: str = "bonn",
          visitors: int = VISITORS):
    clock = SimClock()
    bus = InMemoryBus(clock=clock)
    m = {"museum": museum}
    sim = SimNode(bus, clock, SimSettings(seed=seed, visitors=visitors, mix=dict(DEFAULT_MIX), start=list(start),
                                          horn_heed=HORN_HEED, **m))
    cls = RecordingColli if record else ColliNode
    # Only the sensor-only variant is the baseline: the corridor trials are µDWA's too (they ran with the
    # baseline's settings until 2026-12-25: no virtual sensors, prediction, personal space or passage waiting).
    colli = cls(bus, clock, ColliSettings(seed=seed, **m, **(BASELINE if variant == "sensor-only" else {})))
    harness = Harness(bus, clock, goal)
    nodes = [sim, BaseNode(bus, clock, BaseSettings(**m)), LaserNode(bus, clock, LaserSettings(**m)),
             LocalizeNode(bus, clock, LocalizeSettings(initial_pose=list(start), seed=seed, **m)),
             MapNode(bus, clock, MapSettings(seed=seed, **m)), PlanNode(bus, clock, PlanSettings(**m)), colli,
             DetectionNode(bus, clock, DetectionSettings(**m)), InteractionNode(bus, clock, InteractionSettings(**m)),
             harness]
    return Lockstep(nodes, bus, clock), sim, colli, harness


def drive_speed(cmds: list[tuple[float, float]], t: float, acc: float = DEFAULT_ROBOT.acc_trans) -> float:
    """The forward speed of a drive that starts standing and ramps toward each command (t_i, v_i) sent up to t
    by at most acc m/s^2 (the torque limit): what the robot's own motors can make of colli's commands."""
    v, tp, target = 0.0, None, 0.0
    for tc, vc in cmds:
        if tc > t:
            break
        if tp is not None:
            dv = acc * (tc - tp)
            v = min(max(target, v - dv), v + dv)
        tp, target = tc, vc
    if tp is not None:
        dv = acc * (t - tp)
        v = min(max(target, v - dv), v + dv)
    return v


def who_moved(c: dict, drive: float = math.inf) -> str:
    """"robot" if the robot drove into the contact (forward, and toward it faster than the other body came
    toward it, the simulator's speeds at the impact), its own drive accounting for its speed (drive: what
    Harness.drive_speed allows then), else "other"."""
    rt, ot, v = c.get("robot_toward", 0.0), c.get("other_toward", 0.0), c.get("robot_v", 0.0)
    pushed = v > drive + MOVED
    return "robot" if v > MOVED and rt > MOVED and rt >= ot and not pushed else "other"


async def _trial(variant: str, k: int, a: str, b: str, seed: int, record: bool = False, museum: str = "bonn",
                 stools: tuple | None = None):
    """One trial from exhibit a's approach pose to b's; stools: ((id, x, y), ...) stand there until STOOL_UNTIL."""
    m = load_museum(museum_path(museum))
    start, goal = m.exhibit(a).approach, m.exhibit(b).approach
    ls, sim, colli, harness = build(variant, start, goal, seed, record, museum,
                                    VISITORS if museum == "bonn" else VISITORS_CORRIDOR)
    homes = {}
    for sid, x, y in stools or ():
        homes[sid] = tuple(sim.world.truth()["stools"][sim.world.stool_ids.index(sid)])
        sim.world.move_stool(sid, x, y)
    await ls.start()
    d0 = sim.world.truth()["odometer"]
    reasons: dict[str, int] = {}
    while ls.clock.now() < TIMEOUT and harness.arrived_t is None:
        await ls.run_for(1.0)
        if colli.state is not None and colli.state.reason:
            key = colli.state.reason.split(" (")[0]
            reasons[key] = reasons.get(key, 0) + 1
        if homes and ls.clock.now() >= STOOL_UNTIL:
            for sid, xy in homes.items():
                sim.world.move_stool(sid, *xy)
            homes = {}
    t_end = ls.clock.now()
    truths = harness.truths
    moving = sum(0.1 for q in truths if abs(q.v) > 0.05)       # sim.truth comes at 10 Hz
    hits: dict[str, int] = {}
    touches: dict[str, int] = {}
    seen = []
    for c in collisions(sim.world.all_contacts):
        drive = harness.drive_speed(c["t"])
        who = who_moved(c, drive)
        bucket = hits if who == "robot" else touches
        cls = CLASSES.get(c["what"], "walls")
        bucket[cls] = bucket.get(cls, 0) + 1
        seen.append({"t": round(c["t"], 2), "what": c["what"], "id": c["id"], "who": who, "x": round(c["x"], 2),
                     "y": round(c["y"], 2), "robot_v": round(c["robot_v"], 3), "drive_v": round(drive, 3),
                     "robot_toward": round(c["robot_toward"], 3), "other_toward": round(c["other_toward"], 3)})
    out = {"variant": variant, "k": k, "pair": [a, b], "seed": seed, "arrived": harness.arrived_t is not None,
           "time": harness.arrived_t if harness.arrived_t is not None else t_end, "museum": museum,
           "distance": float(sim.world.truth()["odometer"] - d0), "moving_s": moving, "hits": hits,
           "touches": touches, "contacts": seen, "cycle_ms": list(colli.cycle_ms), "braces": colli.people.braces,
           "reasons": reasons, "horns": getattr(sim, "horns", 0), "heeded": getattr(sim, "horns_heeded", 0)}
    if record:
        out["recorded"] = colli.recorded
        out["node"] = colli
    return out


def collisions(contacts: list[dict], gap: float = SAME_CONTACT_S) -> list[dict]:
    """One entry per collision: a body rubbing along the robot opens and closes contact many times; contacts
    with the same object less than `gap` seconds after its previous one belong to the first one's collision."""
    last: dict[tuple, float] = {}
    out = []
    for c in sorted(contacts, key=lambda q: q["t"]):
        key = (c["what"], c["id"])
        if c["t"] - last.get(key, -math.inf) >= gap:
            out.append(c)
        last[key] = c["t"]
    return out


def run_trial(args) -> dict:
    return asyncio.run(_trial(*args[:5], museum=args[5], stools=args[6]) if len(args) > 5 else _trial(*args))


async def _detour(seed: int) -> float | None:
    """Seconds from putting a stool into the east gallery's passage ahead of the robot until the route it
    follows keeps 1 m from the stool; None if that takes longer than DETOUR_TIMEOUT."""
    ls, sim, colli, harness = build("mudwa", DETOUR_START, DETOUR_GOAL, seed, visitors=0)
    await ls.start()
    while colli.route.followed is None and ls.clock.now() < 10.0:
        await ls.run_for(0.25)
    sid, x, y = DETOUR_STOOL
    sim.world.move_stool(sid, x, y)
    t0 = ls.clock.now()
    while ls.clock.now() - t0 < DETOUR_TIMEOUT and harness.arrived_t is None:
        await ls.run_for(0.25)
        route = colli.route.followed
        if route is not None and route.t >= t0 and len(route.points) and \
                np.hypot(route.points[:, 0] - x, route.points[:, 1] - y).min() > 1.0:
            return round(ls.clock.now() - t0, 2)
    return None


def run_detour(seed: int) -> float | None:
    return asyncio.run(_detour(seed))


# --------------------------------------------------------------------------------------------------
# Timing

def numpy_evaluate(vs: np.ndarray, ws: np.ndarray, obs: core.Obstacles, target, p: core.DwaParams) -> np.ndarray:
    """The same hard and soft constraints as kernels.evaluate_grid, vectorised over pairs x points in numpy
    (no early exit, no point ordering): the baseline the numba kernel is measured against."""
    v, w = np.meshgrid(vs, ws, indexing="ij")
    v, w = v.ravel()[:, None], w.ravel()[:, None]
    x, y, r = obs.xy[None, :, 0], obs.xy[None, :, 1], core.effective_radius(obs, p)[None, :]
    cap = p.clearance_cap
    straight = (w == 0.0) | (np.abs(v / np.where(w == 0, 1, w)) > 1e5)
    sgn = np.where(w >= 0, 1.0, -1.0)
    yy = sgn * y
    big_r = np.where(straight, 1.0, np.abs(v / np.where(w == 0, 1, w)))
    with np.errstate(invalid="ignore", divide="ignore"):
        # straight lines
        ds = np.where((x > 0) & (np.abs(y) <= r), x - np.sqrt(np.maximum(r * r - y * y, 0)), cap)
        # arcs: circle-circle intersection, first entry counter-clockwise from the start
        ux, uy = x, yy - big_r
        dc = np.sqrt(ux * ux + uy * uy)
        hit = np.abs(x * x + yy * yy - r * r - 2 * yy * big_r) <= 2 * big_r * r
        ux, uy = ux / dc, uy / dc
        a = (big_r * big_r - r * r + dc * dc) / (2 * dc)
        h = np.sqrt(np.maximum(big_r * big_r - a * a, 0))
        qx, qy = a * ux + h * uy, a * uy - h * ux
        alpha = np.arctan2(qx, -qy)
        alpha = np.where(alpha < -1e-9, alpha + 2 * np.pi, np.maximum(alpha, 0))
        da = np.where(hit & (dc > 1e-12), big_r * alpha, cap)
    d = np.where(straight, ds, da)
    inside = np.hypot(x, y) <= r
    d = np.where(inside, np.where(x > 0, 0.0, cap), d)
    dist = np.minimum(d.min(axis=1, initial=cap), cap)
    dist = np.where(v[:, 0] <= 0, cap, dist)
    b = p.brake_factor
    t_stop = np.maximum(v[:, 0] / (b * p.acc_trans), np.abs(w[:, 0]) / (b * p.acc_rot))
    need = v[:, 0] * p.reaction + 0.5 * v[:, 0] * t_stop
    score = np.full(len(dist), np.nan)
    ok = need <= dist + 1e-9
    if target is not None:
        t = p.dt + 0.5 * t_stop
        th = w[:, 0] * t
        c, s = np.cos(th), np.sin(th)
        with np.errstate(invalid="ignore", divide="ignore"):
            rr = np.where(np.abs(w[:, 0]) < 1e-9, 0, v[:, 0] / np.where(w[:, 0] == 0, 1, w[:, 0]))
        px = np.where(np.abs(w[:, 0]) < 1e-9, v[:, 0] * t, rr * s)
        py = np.where(np.abs(w[:, 0]) < 1e-9, 0.0, rr * (1 - c))
        dx, dy = target[0] - px, target[1] - py
        heading = 1 - np.abs(np.arctan2(c * dy - s * dx, c * dx + s * dy)) / np.pi
    else:
        heading = np.zeros(len(dist))
    v_easy = np.sqrt(2 * p.comfort_decel * dist)
    speed = np.where(v[:, 0] <= v_easy, v[:, 0], 2 * v_easy - v[:, 0])
    score[ok] = (p.heading_weight * heading + p.clearance_weight * dist / cap + p.velocity_weight * speed
                 / p.v_max)[ok]
    return score.reshape(len(vs), len(ws))


def replay_cycles(node: ColliNode, recorded: list[tuple[float, dict]], repeats: int = REPEATS
                  ) -> tuple[float, float, list]:
    """Each recorded cycle replayed `repeats` times; p50 and p99 (ms) per repeat, medians over the repeats."""
    def restore(snap: dict) -> None:
        for k, v in snap.items():
            setattr(node, k, v)

    inputs = []
    p50s, p99s = [], []
    recorded = list(recorded)
    for rep in range(repeats):
        times = []
        for now, snap in recorded:
            restore(snap)
            t0 = time.perf_counter()
            ColliNode.decide(node, now)          # the cycle itself, not the recording wrapper
            times.append((time.perf_counter() - t0) * 1000.0)
            if rep == 0:
                inputs.append((node.inputs["obstacles"], node.inputs["target"], node.decision.window))
        p50s.append(float(np.percentile(times, 50)))
        p99s.append(float(np.percentile(times, 99)))
        log(f"  replay {rep + 1}/{repeats}: {len(times)} cycles, p50 {p50s[-1]:.3f} ms, p99 {p99s[-1]:.3f} ms")
    return statistics.median(p50s), statistics.median(p99s), inputs


def kernel_speedup(inputs: list, p: core.DwaParams) -> None:
    """The numba evaluation against the numpy one on the recorded scenes (window + whole space), same run."""
    sample = inputs[:: max(1, len(inputs) // 60)]
    for obs, target, window in sample[:3]:
        vs, ws = core.window_grid(window, p)
        a = core.evaluate(vs, ws, obs, target, p).score
        b = numpy_evaluate(vs, ws, obs, target, p)
        assert np.array_equal(np.isnan(a), np.isnan(b)) or np.nanmax(np.abs(a - b)) < 1e-6
    t_nb, t_np = [], []
    for _ in range(3):
        t0 = time.perf_counter()
        for obs, target, window in sample:
            core.evaluate(*core.window_grid(window, p), obs, target, p)
            core.evaluate(*core.space_grid(p), obs, target, p)
        t_nb.append((time.perf_counter() - t0) / len(sample) * 1000)
        t0 = time.perf_counter()
        for obs, target, window in sample:
            numpy_evaluate(*core.window_grid(window, p), obs, target, p)
            numpy_evaluate(*core.space_grid(p), obs, target, p)
        t_np.append((time.perf_counter() - t0) / len(sample) * 1000)
    n_pts = statistics.median([len(o) for o, _, _ in sample])
    log(f"evaluation of {p.window_n_v}x{p.window_n_w} window + {p.space_n_v}x{p.space_n_w} space, median "
        f"{n_pts:.0f} obstacle points: numba {statistics.median(t_nb):.3f} ms, numpy "
        f"{statistics.median(t_np):.3f} ms ({statistics.median(t_np) / statistics.median(t_nb):.1f}x)")
    _ = kernels  # the kernels module is what core.evaluate runs


# --------------------------------------------------------------------------------------------------

def summarise(results: list[dict]) -> dict:
    km = sum(r["distance"] for r in results) / 1000.0
    people_in = sum(r["touches"].get("people", 0) for r in results)
    per_km = {}
    for cls in ("glass", "plates", "people", "walls"):
        n = sum(r["hits"].get(cls, 0) for r in results)
        per_km[cls] = round(n / km, 3) if km > 0 else 0.0
    per_km["total"] = round(sum(sum(r["hits"].values()) for r in results) / km, 3) if km > 0 else 0.0
    moving = sum(r["moving_s"] for r in results)
    return {"km": km, "per_km": per_km, "hits": {c: sum(r["hits"].get(c, 0) for r in results)
                                                  for c in ("glass", "plates", "people", "walls")},
            "touches": sum(sum(r["touches"].values()) for r in results),
            "people_into_robot_per_km": round(people_in / km, 3) if km > 0 else 0.0,
            "reached": sum(r["arrived"] for r in results) / max(len(results), 1),
            "mean_speed": (sum(r["distance"] for r in results) / moving) if moving > 0 else 0.0,
            "time": sum(r["time"] for r in results)}


def trial_plan(seed: int, n_trials: int, n_corridor: int) -> tuple[list[tuple], list[tuple]]:
    """The seed's trials: (variant, k, a, b, trial seed[, museum, stools]) for both variants in the Bonn museum
    and the corridor museum's, interleaved (µDWA k, sensor-only k, corridor k, ...) so that a run stopped early
    has its share of each; and the Bonn pairs."""
    museum = load_default_museum()
    ids = [e.id for e in museum.exhibits if not e.web_only]
    rng = np.random.default_rng(seed)
    pairs = [tuple(str(x) for x in rng.choice(ids, 2, replace=False)) for _ in range(n_trials)]
    seeds = [int(s) for s in rng.integers(1, 2**31 - 1, n_trials)]
    corridor = load_museum(museum_path("corridor"))
    hall = [e.id for e in corridor.exhibits if not e.web_only and e.position[0] < 14.0]
    room = [e.id for e in corridor.exhibits if not e.web_only and e.position[0] > 20.0]
    crng = np.random.default_rng(seed + 1)
    cpairs = []
    for k in range(n_corridor):
        a, b = str(crng.choice(hall)), str(crng.choice(room))
        cpairs.append((a, b) if k % 4 < 2 else (b, a))
    cseeds = [int(s) for s in crng.integers(1, 2**31 - 1, n_corridor)]
    tasks = []
    for k in range(max(n_trials, n_corridor)):
        if k < n_trials:
            tasks += [(v, k, pairs[k][0], pairs[k][1], seeds[k]) for v in ("mudwa", "sensor-only")]
        if k < n_corridor:
            tasks.append(("corridor", k, *cpairs[k], cseeds[k], "corridor", CORRIDOR_STOOLS if k % 2 else None))
    return tasks, [(pairs[k], seeds[k]) for k in range(n_trials)]


def task_key(task: tuple) -> str:
    """A trial's identity in the results file: variant, index, pair and trial seed."""
    return f"{task[0]}/{task[1]}/{task[2]}-{task[3]}/{task[4]}"


def load_done(path: Path | None) -> dict[str, dict]:
    """Trials already run (one JSON object a line, as `run` appends them); a torn last line is ignored."""
    done: dict[str, dict] = {}
    if path is None or not path.exists():
        return done
    for line in path.read_text().splitlines():
        try:
            r = json.loads(line)
        except json.JSONDecodeError:
            continue
        done[r["key"]] = r
    return done


def save(path: Path | None, record: dict) -> None:
    """Append one finished piece of the run to the results file (flushed: a killed run keeps it)."""
    if path is not None:
        with path.open("a") as f:
            f.write(json.dumps(record) + "\n")


def main() -> None:
    import argparse
    from concurrent.futures import as_completed

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=N_TRIALS, help="trials per variant and seed (>= 30 for the figures)")
    ap.add_argument("--seed", type=int, nargs="+", default=[SEED],
                    help="seeds of the exhibit pairs and the trials' seeds (several: one pool, figures over all)")
    ap.add_argument("--corridor", type=int, default=N_CORRIDOR, help="trials in the corridor museum per seed")
    ap.add_argument("--workers", type=int, default=2, help="processes the trials run in")
    ap.add_argument("--repeats", type=int, default=REPEATS, help="replays of the recorded cycles (timing)")
    ap.add_argument("--results", type=Path, default=None,
                    help="JSON lines file: each finished trial is appended; trials found there are not run again "
                         "(a stopped run goes on where it was)")
    ap.add_argument("--summarise", action="store_true", help="run nothing: the figures of the trials in --results")
    args = ap.parse_args()
    wall0 = time.perf_counter()
    plans = [trial_plan(seed, args.trials, args.corridor) for seed in args.seed]
    first = plans[0][1][0]
    # round robin over the seeds too: a run stopped early has trials of each
    tasks = [t for k in range(max(len(p[0]) for p in plans)) for p in plans if k < len(p[0]) for t in [p[0][k]]]

    done = load_done(args.results)
    timing: dict[str, float] = {}
    if "timing" in done:
        timing = {"p50": done["timing"]["p50"], "p99": done["timing"]["p99"]}
        log(f"cycle time from {args.results}: p50 {timing['p50']} ms, p99 {timing['p99']} ms")
    elif args.summarise:
        raise SystemExit(f"--summarise: no timing in {args.results}")

    def measure_timing() -> None:
        """The cycle time (section 1), in this process while the pool runs the trials."""
        log("cycle time: recording one µDWA trial among 30 visitors ...")
        (a0, b0), s0 = first
        rec = asyncio.run(_trial("mudwa", -1, a0, b0, s0, record=True))
        log(f"  {len(rec['recorded'])} cycles recorded ({rec['distance']:.1f} m, arrived {rec['arrived']}); live "
            f"cycle p50 {np.percentile(rec['cycle_ms'], 50):.3f} ms, p99 {np.percentile(rec['cycle_ms'], 99):.3f} ms")
        node = rec["node"]
        p50, p99, inputs = replay_cycles(node, rec["recorded"], args.repeats)
        kernel_speedup(inputs, node.params)
        timing.update(p50=p50, p99=p99)
        save(args.results, {"key": "timing", "p50": p50, "p99": p99})

    todo = [t for t in tasks if task_key(t) not in done]
    log(f"trials: {args.trials} per variant and seed {args.seed}, Bonn, {VISITORS} visitors {DEFAULT_MIX}, timeout "
        f"{TIMEOUT:.0f} s; {args.corridor} per seed in the corridor museum ({VISITORS_CORRIDOR} visitors, two stools "
        f"closing the corridor for {STOOL_UNTIL:.0f} s in every other one); a permanent blockage for the detour; "
        f"visitors heed the horn with chance {HORN_HEED}; {len(tasks) - len(todo)} of {len(tasks)} trials done "
        f"already ({args.results}), {len(todo)} to run in {args.workers} processes")
    results: dict[str, list[dict]] = {"mudwa": [], "sensor-only": [], "corridor": []}
    for t in tasks:
        if task_key(t) in done:
            results[t[0]].append(done[task_key(t)])
    detour_s = {seed: done[f"detour/{seed}"]["s"] for seed in args.seed if f"detour/{seed}" in done}
    if args.summarise:
        todo = []
    # spawn, not fork: the localizer's parallel kernels have started OpenMP threads in this process
    with ProcessPoolExecutor(max_workers=args.workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        detours = {pool.submit(run_detour, seed): seed for seed in args.seed if seed not in detour_s and todo}
        futures = {pool.submit(run_trial, t): t for t in todo}
        timer = threading.Thread(target=measure_timing) if not timing else None
        if timer is not None:
            timer.start()
        for fut in as_completed([*detours, *futures]):
            if fut in detours:
                detour_s[detours[fut]] = fut.result()
                save(args.results, {"key": f"detour/{detours[fut]}", "s": fut.result()})
                continue
            task, r = futures[fut], fut.result()
            r["key"] = task_key(task)
            r.pop("cycle_ms") if task[0] != "mudwa" else None
            results[task[0]].append(r)
            save(args.results, r)
            log(f"  {task[0]:11s} #{r['k']:2d} {r['pair'][0]:>2s} -> {r['pair'][1]:>2s} (seed {r['seed']}): "
                f"{'arrived' if r['arrived'] else 'TIMEOUT'} at {r['time']:6.1f} s, {r['distance']:5.1f} m, "
                f"hits {r['hits'] or '-'}, moved into by others {r['touches'] or '-'}, "
                f"braces {r['braces']}, horns {r['horns']} (heeded {r['heeded']})  "
                f"[{time.perf_counter() - wall0:.0f} s]")
            if task[0] == "corridor" or not r["arrived"]:
                log(f"      said: {r['reasons']}")
        if timer is not None:
            timer.join()
    p50, p99 = timing["p50"], timing["p99"]
    detour_s = [detour_s.get(seed) for seed in args.seed]
    mu, base = summarise(results["mudwa"]), summarise(results["sensor-only"])
    corr = summarise(results["corridor"]) if results["corridor"] else None
    live = [c for r in results["mudwa"] for c in r.get("cycle_ms", [])]
    if live:
        log(f"live cycle times in the trials ({args.workers} processes on 2 cores): p50 "
            f"{np.percentile(live, 50):.3f} ms, p99 {np.percentile(live, 99):.3f} ms")
    for name, s, rs in (("µDWA", mu, results["mudwa"]), ("sensor-only", base, results["sensor-only"]),
                        ("corridor µDWA", corr, results["corridor"])):
        if s is None:
            continue
        log(f"{name}: {len(rs)} trials, {sum(r['arrived'] for r in rs)} arrived, {s['km']:.2f} km, collisions it "
            f"drove into {s['hits']} ({s['per_km']} per km), moved into by others {s['touches']} (people "
            f"{s['people_into_robot_per_km']} per km), goals reached {s['reached']:.3f}, mean speed while moving "
            f"{s['mean_speed']:.3f} m/s")
    valid = [d for d in detour_s if d is not None]
    log(f"permanent blockage to global detour: {detour_s} s (seeds {args.seed})")
    log(f"paper: 6 collisions in 18.6 km (0.32 per km), mean speed 0.366 m/s; wall time "
        f"{time.perf_counter() - wall0:.0f} s")
    print(json.dumps({"colli_cycle_ms_p50": round(p50, 4), "colli_cycle_ms_p99": round(p99, 4),
                      "collisions_per_km": mu["per_km"], "baseline_collisions_per_km": base["per_km"],
                      "robot_into_people_per_km": mu["per_km"]["people"],
                      "people_into_robot_per_km": mu["people_into_robot_per_km"],
                      "baseline_robot_into_people_per_km": base["per_km"]["people"],
                      "goals_reached_ratio": round(mu["reached"], 4), "mean_speed_mps": round(mu["mean_speed"], 4),
                      "corridor_goals_reached_ratio": round(corr["reached"], 4) if corr else None,
                      "blockage_to_detour_s": max(valid) if len(valid) == len(detour_s) else None}))


if __name__ == "__main__":
    main()
