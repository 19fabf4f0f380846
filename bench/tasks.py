"""Task-control benchmark (§4.3, §5.2), in one run:

(a) schedule_ms_100_requests: the live scheduler (Table 4's program searched by services.tasks.schedule)
    planning 100 pending requests of random users over 49 distinct items of the default museum (its 13
    exhibits and 36 viewpoints), from home; median wall time of repeated runs, queue merging included.
(b) cost_ratio_vs_optimal_12: 12 random distinct items, the scheduler's travel cost over the exact optimum
    (Held-Karp dynamic programming on the same matrix, computed here as the baseline); median over seeds.
(c) cost_ratio_vs_ortools_49: the 49 items, the scheduler's cost over Google OR-tools' routing solver
    (guided local search, 1 s) with the same matrix; median over seeds (a ratio below 1 is better).
(d) requests_served_ratio_1h, mean_wait_s_1h: the whole deployment in lockstep (compose/museum.toml:
    sim with visitors, base, laser, localize, map, plan, colli, tasks), web requests of 1-3 random items
    arriving at random (Poisson); served = every item of the request explained (sim time); the wait is
    from the request to its last item explained. --minutes sets the simulated time (60 = the issue's
    hour); arrivals stop then and the queue drains for --drain minutes; requests not done by then count
    as not served. The duration actually run is printed on stderr.

The distance matrix for (a)-(c) comes from the real planner (value iteration on the default museum's CAD
map at 15 cm), computed once. Last line: one JSON object.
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

from services.plan.core import MotionPlanner, PlannerParams, occupancy_from_cad  # noqa: E402
from services.tasks.core import Queue  # noqa: E402
from services.tasks.domain import HOME, Places, library  # noqa: E402
from services.tasks.schedule import plan_schedule  # noqa: E402
from shared.museum import cad_map, load_default_museum  # noqa: E402
from shared.robot import DEFAULT_ROBOT  # noqa: E402

MUSEUM = load_default_museum()


def log(*a) -> None:
    print(*a, file=sys.stderr, flush=True)


def items_of_museum() -> list[tuple[str, tuple[float, float, float]]]:
    """The 13 exhibits and their 36 viewpoints (the paper's 49 items; the web-only crew left out)."""
    out = []
    for e in MUSEUM.exhibits:
        if e.web_only:
            continue
        out.append((e.id, e.approach))
        out += [(f"{e.id}@{i}", v) for i, v in enumerate(e.viewpoints)]
    return out


def planner_matrix() -> Places:
    items = items_of_museum()
    keys = [HOME] + [k for k, _ in items]
    poses = [MUSEUM.home] + [p for _, p in items]
    cad = cad_map(MUSEUM, 0.15)
    static = occupancy_from_cad(cad.solid, cad.outside)
    planner = MotionPlanner(cad.grid, static, MUSEUM.boundary, PlannerParams(robot_radius=DEFAULT_ROBOT.radius),
                            static=static)
    t0 = time.perf_counter()
    m = planner.distances(poses, max_cache=len(poses) + 1)
    log(f"distance matrix {m.shape} from the planner in {time.perf_counter() - t0:.1f} s; "
        f"unreachable pairs: {int((~np.isfinite(m)).sum())}")
    return Places(keys, m)


# --- baselines ---------------------------------------------------------------------------------------

def held_karp(d: np.ndarray) -> float:
    """The optimal cost of a path 0 → every other node → 0 (Held-Karp DP over subsets)."""
    n = len(d) - 1
    full = 1 << n
    dp = np.full((full, n), np.inf)
    for j in range(n):
        dp[1 << j, j] = d[0, j + 1]
    inner = d[1:, 1:]
    for mask in range(1, full):
        row = dp[mask]
        if not np.isfinite(row).any():
            continue
        cand = row[:, None] + inner                     # from j (in mask) to k
        best = cand.min(axis=0)
        for k in range(n):
            if not mask & (1 << k):
                nm = mask | (1 << k)
                if best[k] < dp[nm, k]:
                    dp[nm, k] = best[k]
    return float(np.min(dp[full - 1] + d[1:, 0]))


def ortools_cost(d: np.ndarray, seconds: float = 1.0) -> float:
    """OR-tools' routing solver on the same matrix (one vehicle from and back to node 0), 1 s of GLS."""
    from ortools.constraint_solver import pywrapcp, routing_enums_pb2

    scale = 1000.0
    n = len(d)
    mgr = pywrapcp.RoutingIndexManager(n, 1, 0)
    routing = pywrapcp.RoutingModel(mgr)
    dm = np.round(np.where(np.isfinite(d), d, 1e6) * scale).astype(np.int64)

    # The matrix itself, not a Python callback: the solver's 1 s is spent searching.
    routing.SetArcCostEvaluatorOfAllVehicles(routing.RegisterTransitMatrix(dm.tolist()))
    params = pywrapcp.DefaultRoutingSearchParameters()
    params.first_solution_strategy = routing_enums_pb2.FirstSolutionStrategy.PATH_CHEAPEST_ARC
    params.local_search_metaheuristic = routing_enums_pb2.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH
    params.time_limit.FromMilliseconds(int(seconds * 1000))
    sol = routing.SolveWithParameters(params)
    idx, order = routing.Start(0), []
    while not routing.IsEnd(idx):
        order.append(mgr.IndexToNode(idx))
        idx = sol.Value(routing.NextVar(idx))
    order.append(0)
    return float(sum(d[a, b] for a, b in zip(order[:-1], order[1:], strict=True)))


# --- (a) - (c) ---------------------------------------------------------------------------------------

def sub_places(places: Places, keys: list[str]) -> Places:
    idx = [places.index[k] for k in keys]
    return Places(keys, places.matrix[np.ix_(idx, idx)])


def bench_schedule_100(places: Places, reps: int, rng: np.random.Generator) -> float:
    items = places.keys[1:]
    times, cpu = [], []
    for rep in range(reps):
        # 100 requests of 1-3 items over the 49; every item asked for by someone.
        reqs = [[items[i]] for i in rng.permutation(len(items))]
        while len(reqs) < 100:
            reqs.append(list(rng.choice(items, int(rng.integers(1, 4)), replace=False)))
        lib = library(places)
        t0, c0 = time.perf_counter(), time.process_time()
        q = Queue()
        for i, r in enumerate(reqs):
            q.add(f"r{i}", f"user{i}", r, "web", 0.0)
        s = plan_schedule(lib, places, HOME, q.pending())
        times.append((time.perf_counter() - t0) * 1000.0)
        cpu.append((time.process_time() - c0) * 1000.0)
        assert sorted(s.order) == sorted(items)
        if rep == 0:
            log(f"(a) 100 requests, {len(q.pending())} distinct items: cost {s.cost:.1f} m, bound {s.bound:.1f} m "
                f"(gap {100 * (s.cost / s.bound - 1):.2f} %), {s.method}")
    log(f"(a) schedule ms (wall): {[round(t, 1) for t in times]}; CPU ms (this process): "
        f"{[round(t, 1) for t in cpu]} (the machine is shared: wall includes waiting for a core)")
    return statistics.median(times)


def bench_optimal_12(places: Places, seeds: int) -> float:
    ratios = []
    for seed in range(seeds):
        rng = np.random.default_rng(1000 + seed)
        pick = list(rng.choice(places.keys[1:], 12, replace=False))
        sub = sub_places(places, [HOME] + pick)
        t0 = time.perf_counter()
        s = plan_schedule(library(sub), sub, HOME, pick)
        ms = (time.perf_counter() - t0) * 1000
        opt = held_karp(sub.matrix)
        ratios.append(s.cost / opt)
        log(f"(b) seed {seed}: scheduler {s.cost:.2f} m ({s.method}, {ms:.0f} ms, {s.expanded} expanded), "
            f"Held-Karp {opt:.2f} m, ratio {s.cost / opt:.4f}")
    return statistics.median(ratios)


def bench_ortools_49(places: Places, seeds: int) -> float:
    ratios = []
    for seed in range(seeds):
        # The same 49 items; the seed permutes the order the queue holds them in (the scheduler's input).
        rng = np.random.default_rng(2000 + seed)
        items = [places.keys[1:][i] for i in rng.permutation(len(places.keys) - 1)]
        s = plan_schedule(library(places), places, HOME, items)
        sub = sub_places(places, [HOME] + items)
        ot = ortools_cost(sub.matrix, 1.0)
        ratios.append(s.cost / ot)
        log(f"(c) seed {seed}: scheduler {s.cost:.2f} m (bound {s.bound:.2f}), OR-tools {ot:.2f} m, "
            f"ratio {s.cost / ot:.4f}")
    return statistics.median(ratios)


# --- (d) the whole stack ----------------------------------------------------------------------------

async def bench_lockstep(minutes: float, drain: float, mean_interval_s: float, seed: int,
                         max_wall_s: float) -> tuple[float, float]:
    from compose.lockstep import Lockstep
    from shared.messages import TourRequest

    ls = Lockstep.from_deployment(overrides={"seed": seed})
    tasks = ls.node("tasks")
    await ls.start()
    rng = np.random.default_rng(seed)
    web_items = [(e.id, None) for e in MUSEUM.exhibits] + [(e.id, i) for e in MUSEUM.exhibits
                                                           for i in range(len(e.viewpoints))]
    sent: dict[str, float] = {}
    t_end = minutes * 60.0
    next_t = float(rng.exponential(mean_interval_s))
    wall0 = time.monotonic()
    n = 0
    cut = False
    while ls.clock.now() < t_end + drain * 60.0:
        now = ls.clock.now()
        if time.monotonic() - wall0 > max_wall_s:
            cut = True                  # out of wall time: count only what had `drain` minutes to finish
            break
        if now < t_end and now >= next_t:
            k = int(rng.integers(1, 4))
            pick = [web_items[i] for i in rng.choice(len(web_items), k, replace=False)]
            rid = f"bench-{n}"
            n += 1
            await ls.bus_for("offboard").enqueue("tasks.request", TourRequest(   # web requests: off board
                t=now, request_id=rid, user=f"web{n}", items=[{"exhibit": e, "viewpoint": v} for e, v in pick],
                origin="web", source="bench"))
            sent[rid] = now
            next_t = now + float(rng.exponential(mean_interval_s))
        if now >= t_end and not tasks.control.queue.pending():
            break
        await ls.run_for(1.0)
        if int(ls.clock.now()) % 300 == 0:
            log(f"(d) t={ls.clock.now() / 60:.0f} min sim, {time.monotonic() - wall0:.0f} s wall, {n} requests, "
                f"{len(tasks.control.queue.pending())} items pending, mode {tasks.control.mode()}")
    t_run = ls.clock.now()
    if cut:
        late = [rid for rid, t0 in sent.items() if t0 > t_run - drain * 60.0]
        log(f"(d) CUT SHORT by --max-wall-s at {t_run / 60:.1f} simulated minutes: {len(late)} requests of the "
            f"last {drain} minutes are left out of the ratio")
        sent = {rid: t0 for rid, t0 in sent.items() if rid not in late}
    served, waits = 0, []
    for rid, t0 in sent.items():
        rec = tasks.control.queue.get(rid)
        if rec is not None and all(st == "explained" for st in rec.items.values()):
            served += 1
            waits.append(max(rec.done_t.values()) - t0)
    skipped = 0
    for rid in sent:
        rec = tasks.control.queue.get(rid)
        if rec is not None and any(st == "skipped" for st in rec.items.values()):
            skipped += 1
            log(f"(d) {rid}: skipped {', '.join(f'{k} ({why})' for k, why in rec.reasons.items())}")
        elif rec is not None and not all(st == "explained" for st in rec.items.values()):
            log(f"(d) {rid}: not served by the end: {rec.items}")
    log(f"(d) ran {ls.clock.now() / 60:.1f} simulated minutes ({minutes} with arrivals) in "
        f"{time.monotonic() - wall0:.0f} s wall: {len(sent)} requests, {served} served, {skipped} with a skipped "
        f"item; counts {tasks.control.counts}")
    await ls.stop()
    ratio = served / len(sent) if sent else float("nan")
    return ratio, (statistics.mean(waits) if waits else float("nan"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--reps", type=int, default=7, help="repetitions of (a)")
    ap.add_argument("--seeds", type=int, default=5, help="random instances of (b) and (c)")
    ap.add_argument("--minutes", type=float, default=60.0, help="simulated minutes of (d) with arrivals")
    ap.add_argument("--drain", type=float, default=10.0, help="simulated minutes to finish the queue after")
    ap.add_argument("--interval", type=float, default=180.0, help="mean seconds between web requests in (d)")
    ap.add_argument("--seed", type=int, default=1999)
    ap.add_argument("--max-wall-s", type=float, default=7200.0, help="stop (d) after this much wall time")
    args = ap.parse_args()
    places = planner_matrix()
    rng = np.random.default_rng(args.seed)
    plan_schedule(library(places), places, HOME, places.keys[1:4])      # load the numba kernels (exact path)
    plan_schedule(library(places), places, HOME, places.keys[1:])       # and the bounded one's
    a = bench_schedule_100(places, args.reps, rng)
    b = bench_optimal_12(places, args.seeds)
    c = bench_ortools_49(places, args.seeds)
    served, wait = asyncio.run(bench_lockstep(args.minutes, args.drain, args.interval, args.seed,
                                                     args.max_wall_s))
    out = {"schedule_ms_100_requests": round(a, 2), "cost_ratio_vs_optimal_12": round(b, 4),
           "cost_ratio_vs_ortools_49": round(c, 4), "requests_served_ratio_1h": None if math.isnan(served) else
           round(served, 4), "mean_wait_s_1h": None if math.isnan(wait) else round(wait, 1)}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
