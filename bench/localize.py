"""Localization benchmark (§3.1, DESIGN §8): grid Markov localization on the simulator, every figure in one run.

- global localization: seconds for the first update of a global start at 15 cm / 2° over the default
  museum with the live default (a sampled search: a few thousand random cells at their best heading plus
  a uniform sample standing for the rest; baselines on stderr: the same first update over every state,
  and its numpy reference on a sample of the states, extrapolated), and scans until the estimate is within
  15 cm and 5° of the truth (the robot moving among a few visitors, from several starts; median);
- tracking: median milliseconds per scan with all 360 laser beams (selective update; baseline: the
  same scan incorporated into every state, as without §3.1.5);
- accuracy in a crowd: 40 visitors around the robot for 10 simulated minutes, more than half of all
  readings corrupted (measured against the truth and printed), mean and max error for no filter,
  the entropy gain filter and the distance filter (with the people tracks, the localizer's own here: readings
  ending on a tracked person that part of the belief finds short left out, the default) and, as the baseline
  of that, the distance filter without them (all localize the same scans);
- kidnapping: scans until the estimate is back within 15 cm and 5°, per filter (median of several
  kidnaps; the plain entropy filter without its random readings is shown on stderr too).

Run from the project root: .venv/bin/python bench/localize.py [--quick]. Progress on stderr; the last
line of stdout is one JSON object.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from compose.commands.record_log import Explorer  # noqa: E402
from compose.lockstep import Lockstep  # noqa: E402
from services.base.node import BaseNode, BaseSettings  # noqa: E402
from services.laser.node import LaserNode, LaserSettings  # noqa: E402
from services.localize import kernels  # noqa: E402
from services.localize.core import LocalizerConfig, MarkovLocalizer, odometry_delta  # noqa: E402
from services.localize.errors import OdometryJump  # noqa: E402
from services.localize.motion import MotionModel  # noqa: E402
from services.localize.node import LocalizeNode, LocalizeSettings  # noqa: E402
from services.localize.particles import ParticleFilter  # noqa: E402
from services.localize.state_space import state_grid_over  # noqa: E402
from shared.bus import InMemoryBus  # noqa: E402
from shared.clock import SimClock  # noqa: E402
from shared.geometry import GridSpec  # noqa: E402
from shared.messages import Belief, LaserScan, Pose  # noqa: E402
from shared.node import Node, on  # noqa: E402
from shared.robot import DEFAULT_ROBOT  # noqa: E402
from sim.node import SimNode, SimSettings  # noqa: E402

FILTERS = ("none", "entropy", "distance")
CROWD_MIX = {"crowd": 0.05, "follow": 0.25, "block": 0.05, "wander": 0.65}
POS_OK, ANG_OK = 0.15, math.radians(5.0)


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def angle_err(a: float, b: float) -> float:
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


class Judge(Node):
    """Scores every belief on the bus against the simulator's truth (benchmarks only), per source node;
    also measures how many laser readings are corrupted (shorter than the static map allows by 0.3 m)."""

    name = "judge"

    def __init__(self, bus, clock, sim: SimNode, layers=None) -> None:
        super().__init__(bus, clock)
        self.sim = sim
        self.layers = layers
        self.errors: dict[str, list[tuple[int, float, float]]] = {}
        self.corrupted: list[float] = []

    @on("localize.belief")
    def on_belief(self, msg: Belief) -> None:
        if msg.scan_seq < 0:
            return
        tr = self.sim.world.truth()
        err = math.hypot(msg.pose.x - tr["x"], msg.pose.y - tr["y"])
        self.errors.setdefault(msg.source, []).append((msg.scan_seq, err, angle_err(msg.pose.theta, tr["theta"])))

    @on("laser.scan")
    def on_scan(self, msg: LaserScan) -> None:
        if self.layers is None:
            return
        tr = self.sim.world.truth()
        fine = self.layers.fine
        g = fine.grid
        a = tr["theta"] + msg.angle_min + np.arange(len(msg.ranges)) * msg.angle_increment
        out = np.zeros((1, len(a)), dtype=np.uint16)
        kernels.raytrace_table(fine.visible, g.origin_x, g.origin_y, g.resolution, np.array([tr["x"]]),
                               np.array([tr["y"]]), a, float(msg.range_max), 0.0, out)
        self.corrupted.append(float(np.mean(msg.ranges < out[0] / 100.0 - 0.3)))


PF = "particles_5000"
NO_PEOPLE = "distance_no_people"
PF_N = 5000


class ParticleNode(Node):
    """The baseline: a plain particle filter of PF_N particles on the grid localizer's own model and tables
    (services.localize.particles), publishing its weighted mean as localize.belief (source `name`)."""

    def __init__(self, bus, clock, name: str, grid_from: LocalizeNode, pose=None, seed: int = 0) -> None:
        super().__init__(bus, clock)
        self.name = name
        loc = grid_from.loc
        self.pf = ParticleFilter(loc.grid, loc.sensors["laser"], grid_from.settings.motion(), PF_N,
                                 np.random.default_rng(seed))
        if pose is not None:
            self.pf.reset_pose(*pose)
        self._odom = None
        self.update_ms: list[float] = []

    def reset(self, mode: str, pose=None) -> None:
        self.pf.reset_pose(*pose) if mode == "pose" else self.pf.reset_global()

    @on("laser.scan", latest_only=True)
    async def on_scan(self, msg: LaserScan) -> None:
        t0 = time.perf_counter()
        odom = (msg.odom.x, msg.odom.y, msg.odom.theta)
        if self._odom is not None:
            dt = msg.t - self._odom[1]
            try:
                self.pf.predict(odometry_delta(self._odom[0], odom, dt, DEFAULT_ROBOT.v_max, DEFAULT_ROBOT.w_max), dt)
            except OdometryJump:
                pass
        self._odom = (odom, msg.t)
        angles = msg.angle_min + np.arange(len(msg.ranges)) * msg.angle_increment
        self.pf.correct(msg.ranges, angles, msg.range_max)
        e = self.pf.estimate()
        self.update_ms.append((time.perf_counter() - t0) * 1000.0)
        p = Pose(x=float(e[0]), y=float(e[1]), theta=float(e[2]))
        await self.publish("localize.belief", Belief(t=msg.t, pose=p, mean=p, cov=np.eye(3), entropy=0.0,
                                                     updated_cells=PF_N, hypotheses=np.zeros((0, 4)),
                                                     scan_seq=msg.seq, filter="particles"))


def motion_spread_ratio(steps: int = 64, d: float = 0.02, dt: float = 0.125) -> float:
    """Belief σ over the motion model's σ along the motion after `steps` updates of d (the default model,
    the sim's 15 cm / 2° grid on an open floor; a ratio above 1 is numerical diffusion)."""
    grid = GridSpec.covering(-2.0, -2.0, 6.0, 2.0, 0.15)
    g = state_grid_over(grid, 180, np.ones(grid.shape, dtype=bool))
    motion = MotionModel()
    loc = MarkovLocalizer(g, {}, motion, LocalizerConfig(), np.random.default_rng(0))
    loc.reset_pose(0.0, 0.0, 0.0)
    for _ in range(steps):
        loc.predict(np.array([d, 0.0, 0.0]), dt)
    ps = loc.poses()
    w = loc.p / loc.p.sum()
    sig = np.sqrt(w @ (ps - w @ ps) ** 2)
    st, sl, sr = motion.widths(d, 0.0, dt)
    lateral = math.sqrt(d * d * sr * sr * (steps ** 3 / 3 - steps / 12) + steps * sl * sl)
    want = np.array([math.sqrt(steps) * st, lateral, math.sqrt(steps) * sr])
    log(f"motion spread after {steps} updates of {d} m: belief sigma {np.round(sig, 4)} (x, y, theta), model "
        f"{np.round(want, 4)}: ratios {np.round(sig / want, 2)}")
    return float(sig[0] / want[0])


def localizer(bus, clock, name: str, **settings) -> LocalizeNode:
    node = LocalizeNode(bus, clock, LocalizeSettings(**settings))
    node.name = name                    # several localizers on one bus: beliefs told apart by source
    return node


def world(museum: str, seed: int, visitors: int, mix: dict | None = None, start: list | None = None):
    clock = SimClock()
    bus = InMemoryBus(clock=clock)
    kw = {"mix": mix} if mix else {}
    sim = SimNode(bus, clock, SimSettings(museum=museum, seed=seed, visitors=visitors, start=start, **kw))
    return clock, bus, sim, [sim, BaseNode(bus, clock, BaseSettings()), LaserNode(bus, clock, LaserSettings())]


# --------------------------------------------------------------------------------------------------
# global localization
# --------------------------------------------------------------------------------------------------

async def capture_scan(museum: str) -> LaserScan:
    clock, bus, sim, nodes = world(museum, 0, 0)
    ls = Lockstep(nodes, bus, clock)
    await ls.start()
    await ls.run_for(1.0)
    return (await bus.latest("laser.scan")).msg


def numpy_loglik(states, n_theta, dist, dir_idx, zbins, beams, logp) -> np.ndarray:
    """The obvious numpy version of the perceptual update (the baseline of the kernels)."""
    c, k = np.divmod(states, n_theta)
    out = np.zeros(len(states))
    for i in beams:
        out += logp[zbins[i], dist[c, dir_idx[k, i]]]
    return out


async def bench_global_update(repeats: int) -> dict:
    scan = await capture_scan("bonn")
    t0 = time.perf_counter()
    node = localizer(InMemoryBus(), SimClock(), "localize", museum="bonn")
    log(f"state grid and dist tables (from var/cache when present) ready in {time.perf_counter() - t0:.1f} s")
    loc = node.loc
    angles = scan.angle_min + np.arange(len(scan.ranges)) * scan.angle_increment
    times = []
    for r in range(repeats + 1):
        loc.reset_global()
        t1 = time.perf_counter()
        corr = loc.correct("laser", scan.ranges, angles, scan.range_max)
        loc.summary()
        dt = time.perf_counter() - t1
        if r:                             # the first call warms the caches (JIT code is cached on disk)
            times.append(dt)
    t_global = statistics.median(times)
    log(f"first update of a sampled global start ({loc.config.global_sample} cells searched at every heading, "
        f"{corr.updated_states} states weighed, {corr.n_used} of 360 beams): median {t_global * 1000:.1f} ms over "
        f"{repeats} runs, {len(loc.states)} states above threshold after it")
    sampled_cfg = loc.config
    loc.config = type(loc.config)(**{**loc.config.__dict__, "global_sample": 0})
    t1 = time.perf_counter()
    loc.reset_global()
    corr = loc.correct("laser", scan.ranges, angles, scan.range_max)
    loc.summary()
    t_every = time.perf_counter() - t1
    log(f"  baseline, the first update over every state: {loc.grid.n_states} states x {corr.n_used} beams: "
        f"{t_every:.3f} s ({t_every / t_global:.0f}x the sampled one)")
    loc.config = sampled_cfg
    # baseline: numpy over a sample of the states, extrapolated
    setup = loc.sensors["laser"]
    zb = setup.tables.measured_bins(scan.ranges, scan.range_max)
    di = setup.dir_index(loc.grid, angles)
    beams = np.flatnonzero(corr.labels != 3)
    sample = np.arange(0, loc.grid.n_states, 30, dtype=np.int64)
    t1 = time.perf_counter()
    numpy_loglik(sample, loc.grid.n_theta, setup.dist, di, zb, beams, setup.tables.logp)
    t_numpy = (time.perf_counter() - t1) * loc.grid.n_states / len(sample)
    log(f"  baseline, the same update in numpy: {t_numpy:.2f} s (extrapolated from {len(sample)} states): "
        f"{t_numpy / t_global:.1f}x slower")
    # every beam, every state: what tracking would cost without selective update
    loc.reset_global()
    loc.config = type(loc.config)(**{**loc.config.__dict__, "global_states": loc.grid.n_states,
                                     "beam_budget": 10 ** 12})
    t1 = time.perf_counter()
    full = loc.correct("laser", scan.ranges, angles, scan.range_max)
    t_full = time.perf_counter() - t1
    log(f"  one update of all {loc.grid.n_states} states with all {full.n_used} beams: {t_full:.2f} s")
    return {"global_first_update_s": t_global, "full_update_all_beams_s": t_full}


async def bench_global_convergence(runs: int, seconds: float) -> list[int]:
    out = []
    for seed in range(1, runs + 1):
        clock, bus, sim, nodes = world("bonn", seed, 3)
        rng = np.random.default_rng(seed)
        goal = sim.museum.exhibits[int(rng.integers(len(sim.museum.exhibits)))].approach
        sim.world.kidnap(*goal)                               # start at an exhibit, not at home
        loc = localizer(bus, clock, "localize", museum="bonn", seed=seed)
        judge = Judge(bus, clock, sim)
        ls = Lockstep(nodes + [Explorer(bus, clock, sim.museum, seed=seed), loc, judge], bus, clock)
        await ls.start()
        await ls.run_for(seconds)
        errs = judge.errors.get("localize", [])
        ok = [n for n, (_, e, a) in enumerate(errs, start=1) if e < POS_OK and a < ANG_OK
              and all(e2 < POS_OK and a2 < ANG_OK for _, e2, a2 in errs[n - 1:n + 7])]   # and stays there
        out.append(ok[0] if ok else len(errs) + 1)
        log(f"global localization from {tuple(round(v, 2) for v in goal)}: within 15 cm / 5 deg, staying, "
            f"after {out[-1]} scans")
    return out


# --------------------------------------------------------------------------------------------------
# tracking, crowd, kidnap
# --------------------------------------------------------------------------------------------------

async def bench_tracking(seconds: float) -> dict:
    clock, bus, sim, nodes = world("bonn", 5, 10)
    loc = localizer(bus, clock, "localize", museum="bonn", initial_pose=list(sim.museum.home))
    pf = ParticleNode(bus, clock, f"localize-{PF}", loc, pose=sim.museum.home, seed=5)
    judge = Judge(bus, clock, sim)
    ls = Lockstep(nodes + [Explorer(bus, clock, sim.museum, seed=5), loc, pf, judge], bus, clock)
    await ls.start()
    await ls.run_for(seconds)
    pms = sorted(pf.update_ms)
    perr = np.array([e for _, e, _ in judge.errors[pf.name]])
    log(f"  baseline, {PF_N} particles: median {pms[len(pms) // 2]:.2f} ms per scan, mean error "
        f"{perr.mean() * 100:.1f} cm")
    ms = sorted(loc.update_ms)
    errs = np.array([e for _, e, _ in judge.errors["localize"]])
    assert loc.stride == 1
    log(f"tracking ({len(ms)} scans, all 360 beams, 10 visitors, distance filter): median {ms[len(ms) // 2]:.2f} ms, "
        f"p90 {ms[int(0.9 * len(ms))]:.2f} ms, max {ms[-1]:.1f} ms per scan; mean error {errs.mean() * 100:.1f} cm")
    return {"tracking_ms_p50": ms[len(ms) // 2], "particles_ms_p50": pms[len(pms) // 2]}


async def bench_crowd(seconds: float) -> dict:
    clock, bus, sim, nodes = world("bonn", 1, 40, CROWD_MIX)
    locs = [localizer(bus, clock, f"localize-{f}", museum="bonn", filter=f, initial_pose=list(sim.museum.home))
            for f in FILTERS]
    # the distance filter without the people tracks (the previous default): what they add
    locs.append(localizer(bus, clock, f"localize-{NO_PEOPLE}", museum="bonn", filter="distance", people=False,
                          initial_pose=list(sim.museum.home)))
    pf = ParticleNode(bus, clock, f"localize-{PF}", locs[0], pose=sim.museum.home, seed=1)
    judge = Judge(bus, clock, sim, locs[0].assembly.layers)
    explorer = Explorer(bus, clock, sim.museum, seed=1)
    ls = Lockstep(nodes + [explorer, *locs, pf, judge], bus, clock)
    await ls.start()
    t0 = time.perf_counter()
    step = 60.0
    while clock.now() < seconds - 1e-9:
        await ls.run_for(min(step, seconds - clock.now()))
        log(f"  crowd: {clock.now() / 60:.0f} of {seconds / 60:.0f} simulated minutes "
            f"({time.perf_counter() - t0:.0f} s)")
    corrupted = float(np.mean(judge.corrupted))
    log(f"crowd: 40 visitors ({CROWD_MIX}), {seconds / 60:.0f} simulated minutes, the robot drove "
        f"{sim.world.truth()['odometer']:.1f} m; {corrupted * 100:.0f} % of all readings corrupted "
        f"(> 0.3 m shorter than the map at the true pose), > 50 % in "
        f"{np.mean(np.array(judge.corrupted) > 0.5) * 100:.0f} % of the scans")
    mean_cm, max_cm = {}, {}
    for f, node in zip((*FILTERS, NO_PEOPLE, PF), (*locs, pf), strict=True):
        e = np.array([x[1] for x in judge.errors[node.name]])
        mean_cm[f], max_cm[f] = float(e.mean() * 100), float(e.max() * 100)
        log(f"  {f:14s} mean {mean_cm[f]:6.1f} cm  max {max_cm[f]:6.1f} cm  p95 {np.percentile(e, 95) * 100:6.1f} cm"
            f"  re-localizations {getattr(node, 'counts', {}).get('relocalizations', 0)}  readings on people left out "
            f"{getattr(node, 'counts', {}).get('people_readings', 0)}")
    return {"crowd_mean_err_cm": mean_cm, "crowd_max_err_cm": max_cm, "corrupted_fraction": corrupted}


KIDNAP_FILTERS = {"none": {"filter": "none"}, "entropy": {"filter": "entropy"}, "distance": {"filter": "distance"},
                  "entropy_no_random": {"filter": "entropy", "entropy_random_fraction": 0.0}}


async def bench_kidnap(targets: list[tuple[float, float, float]], cap: int) -> dict:
    clock, bus, sim, nodes = world("bonn", 3, 5)
    locs = {k: localizer(bus, clock, f"localize-{k}", museum="bonn", initial_pose=list(sim.museum.home), **kw)
            for k, kw in KIDNAP_FILTERS.items()}
    locs[PF] = ParticleNode(bus, clock, f"localize-{PF}", locs["distance"], pose=sim.museum.home, seed=3)
    judge = Judge(bus, clock, sim)
    ls = Lockstep(nodes + [Explorer(bus, clock, sim.museum, seed=3), *locs.values(), judge], bus, clock)
    await ls.start()
    await ls.run_for(10.0)
    result: dict[str, list[int]] = {k: [] for k in locs}
    for x, y, th in targets:
        for node in locs.values():
            node.reset("pose", tuple(sim.world.truth()["pose"]))   # each kidnap starts from a good track
        await ls.run_for(3.0)
        sim.world.kidnap(x, y, th)
        marks = {k: len(judge.errors[n.name]) for k, n in locs.items()}
        await ls.run_for(cap / 8.0 + 1.0)
        for k, node in locs.items():
            errs = judge.errors[node.name][marks[k]:]
            ok = [n for n, (_, e, a) in enumerate(errs, start=1) if e < POS_OK and a < ANG_OK
                  and all(e2 < POS_OK for _, e2, _ in errs[n - 1:n + 7])]
            result[k].append(ok[0] if ok and ok[0] <= cap else cap)
        log(f"kidnapped to ({x:.1f}, {y:.1f}, {th:.2f}): scans until recovered " +
            ", ".join(f"{k} {v[-1]}{'+' if v[-1] >= cap else ''}" for k, v in result.items()))
    med = {k: int(statistics.median(v)) for k, v in result.items()}
    log(f"kidnap recovery (median of {len(targets)}, capped at {cap} scans = not recovered): {med}")
    return med


async def main(args: argparse.Namespace) -> dict:
    t0 = time.perf_counter()
    spread = motion_spread_ratio()
    g = await bench_global_update(args.repeats)
    conv = await bench_global_convergence(args.runs, 15.0)
    log(f"global localization: median {statistics.median(conv)} scans to converge over {len(conv)} starts")
    tr = await bench_tracking(args.track_s)
    cr = await bench_crowd(args.crowd_s)
    kid = await bench_kidnap([(20.0, 20.0, 1.0), (24.0, 4.0, 2.5), (4.0, 12.0, -1.0)][:args.kidnaps], args.cap)
    log(f"benchmark done in {time.perf_counter() - t0:.0f} s")
    return {"global_first_update_s": round(g["global_first_update_s"], 4),
            "global_scans_to_converge": int(statistics.median(conv)),
            "tracking_ms_p50": round(tr["tracking_ms_p50"], 3),
            "crowd_mean_err_cm": {k: round(v, 2) for k, v in cr["crowd_mean_err_cm"].items()},
            "crowd_max_err_cm": {k: round(v, 2) for k, v in cr["crowd_max_err_cm"].items()},
            "kidnap_recover_scans": {k: kid[k] for k in (*FILTERS, PF)},
            "motion_spread_ratio": round(spread, 3),
            "particles_ms_p50": round(tr["particles_ms_p50"], 3)}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short runs (a smoke test, not the figures)")
    a = ap.parse_args()
    a.repeats, a.runs, a.track_s, a.crowd_s, a.kidnaps, a.cap = ((3, 2, 20.0, 60.0, 1, 80) if a.quick
                                                                  else (7, 5, 60.0, 600.0, 3, 160))
    print(json.dumps(asyncio.run(main(a))))
