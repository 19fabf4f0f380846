"""Planner benchmark (§4.2): value iteration from scratch at 15 cm and 5 cm, incremental re-plan after a
stool the sensors saw blocks a passage, the whole one-shot query against pyastar2d, and scipy's Dijkstra
on the same graph as the reference, in one run.

The map: the default museum's CAD map as the planner gets it before any sensor evidence (solids and
everything beyond the operational boundary occupied). The goal: exhibit 6's approach pose (Fig. 20).
Dijkstra runs on exactly the planner's graph (8-connected, a step into cell n costs its length times
1 + alpha * P(n), impassable cells have no edges), from the goal on the reversed graph; the csgraph is
built outside the timed region: only the solve is timed. Medians of repeated runs.

Incremental: for each of the three narrow passages (lobby door, gallery passage, north-room door) the
simulator puts a stool into it in front of the robot (sim, laser, sonar and the real map node, the pose
from the simulator's truth), and the map's own integrated map before and after (the stool stood for the
map's persistence) is what the planner gets; with the goal at each of four exhibits, the time of
applying the changed region (costs, C-space, selective reset) and re-iterating to convergence; the
median over the twelve scenarios is reported (and checked equal to planning from scratch).

Query: a new map in, a path out, set-up included: QueryPlanner.plan on the map's configuration-space
grid (step costs, inf inside the C-space obstacles; built once per map outside the timing, as
pyastar2d's weights are) at 15 cm (208 x 208, `_200`) and 2.5 cm (1248 x 1248, `_1200`), over start/goal
pairs among home and the exhibits' approach poses; pyastar2d.astar_path (C++ A*, diagonal moves) on the
same grid as float32 weights (cost per metre, inf impassable) in the same process, interleaved. The
medians over the pairs of per-pair medians are reported; `path_excess_pct` is the largest excess of the
query's cost over value iteration's optimum (which equals Dijkstra's, `path_cost_ratio_vs_dijkstra`).
Last line: one JSON object.
"""

from __future__ import annotations

import json
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
from scipy.sparse import csr_matrix  # noqa: E402
from scipy.sparse.csgraph import dijkstra  # noqa: E402

from services.plan.core import (  # noqa: E402
    Box,
    CostMap,
    MotionPlanner,
    PlannerParams,
    QueryPlanner,
    cell_path_cost,
    configuration_space,
    descend_cells,
    occupancy_from_cad,
)
from shared.museum import cad_map, load_default_museum  # noqa: E402

MUSEUM = load_default_museum()
# passage -> (where the stool goes, where the robot stands facing it)
PASSAGES = {"lobby door": ((7.8, 7.0), (7.8, 4.6, 1.5708)),
            "gallery passage": ((23.65, 11.0), (21.0, 11.0, 0.0)),
            "north-room door": ((14.83, 24.75), (14.83, 22.2, 1.5708))}
GOALS = ("1", "6", "9", "13")


def log(*a) -> None:
    print(*a, file=sys.stderr, flush=True)


def cad_occupancy(res: float):
    cad = cad_map(MUSEUM, res)
    return cad.grid, occupancy_from_cad(cad.solid, cad.outside)


async def _sensor_maps(stool: tuple[float, float], robot: tuple[float, float, float]):
    """The map node's integrated map before and after the simulator puts a stool at `stool` in front of
    the robot (seen by its laser and sonar for the map's persistence and 3 s more)."""
    from compose.lockstep import Lockstep
    from services.base.node import BaseNode, BaseSettings
    from services.laser.node import LaserNode, LaserSettings
    from services.map.node import MapNode, MapSettings
    from shared.bus import InMemoryBus
    from shared.clock import SimClock
    from shared.messages import Belief, Truth
    from shared.node import Node, on
    from sim.node import SimNode, SimSettings

    class TruthPose(Node):
        name = "truthpose"

        @on("sim.truth")
        async def on_truth(self, msg: Truth) -> None:
            p = msg.pose
            await self.publish("localize.belief", Belief(
                t=msg.t, pose=p, mean=p, cov=np.eye(3) * 1e-4, entropy=0.0, updated_cells=0,
                hypotheses=np.array([[p.x, p.y, p.theta, 1.0]])))

    clock = SimClock()
    bus = InMemoryBus(clock=clock)
    sim = SimNode(bus, clock, SimSettings(museum="bonn", seed=3, visitors=0, start=list(robot)))
    mapper = MapNode(bus, clock, MapSettings())
    ls = Lockstep([sim, BaseNode(bus, clock, BaseSettings()), LaserNode(bus, clock, LaserSettings()),
                   TruthPose(bus, clock), mapper], bus, clock)
    await ls.start()
    await ls.run_for(2.0)
    free = mapper.integrated()
    sim.world.move_stool("s3", *stool)
    await ls.run_for(mapper.settings.persist_s + 3.0)
    return mapper.grid, free, mapper.integrated()


def sensor_maps() -> dict:
    import asyncio
    return {name: asyncio.run(_sensor_maps(stool, robot)) for name, (stool, robot) in PASSAGES.items()}


def reversed_graph(cm: CostMap) -> csr_matrix:
    """Edge n -> x with weight (step cost into n) for every step x -> n between passable cells."""
    ny, nx = cm.grid.shape
    idx = np.arange(nx * ny).reshape(ny, nx)
    rows, cols, w = [], [], []
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            if dx == 0 and dy == 0:
                continue
            src = idx[max(0, -dy):ny - max(0, dy), max(0, -dx):nx - max(0, dx)].ravel()
            dst = idx[max(0, dy):ny + min(0, dy), max(0, dx):nx + min(0, dx)].ravel()
            cost = (cm.cd if dx and dy else cm.c).ravel()
            ok = np.isfinite(cost[dst]) & np.isfinite(cm.c.ravel()[src])
            rows.append(dst[ok])
            cols.append(src[ok])
            w.append(cost[dst][ok])
    return csr_matrix((np.concatenate(w), (np.concatenate(rows), np.concatenate(cols))), shape=(nx * ny, nx * ny))


def median_ms(fn, repeats: int) -> float:
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(ts)


def scratch_and_dijkstra(res: float, repeats: int, rng: np.random.Generator) -> dict:
    grid, occ = cad_occupancy(res)
    t0 = time.perf_counter()
    planner = MotionPlanner(grid, occ, MUSEUM.boundary)
    cspace_ms = (time.perf_counter() - t0) * 1e3
    planner.set_goals([MUSEUM.exhibit("6").approach])
    vf = planner.vf

    def scratch() -> None:
        vf.initialize()
        vf.iterate()

    scratch()                                      # compile / warm the caches
    vi_ms = median_ms(scratch, repeats)
    sweeps, touched = vf.stats.sweeps, vf.stats.touched
    G = reversed_graph(planner.costmap)
    gx, gy = planner.goals[0].cell
    src = gy * grid.nx + gx
    dijkstra(G, directed=True, indices=src)
    dj_ms = median_ms(lambda: dijkstra(G, directed=True, indices=src), repeats)
    D = dijkstra(G, directed=True, indices=src).reshape(grid.shape)
    V = vf.V
    fin = np.isfinite(D)
    assert np.array_equal(fin, np.isfinite(V)), "value iteration and Dijkstra disagree on reachability"
    max_rel = float(np.max(np.abs(V[fin] - D[fin]) / np.maximum(D[fin], 1e-12)))
    starts = np.argwhere(fin & (D > 1.0))
    pick = starts[rng.choice(len(starts), size=min(200, len(starts)), replace=False)]
    ratios, smooth = [], []
    for iy, ix in pick:
        cells = descend_cells(vf, (int(ix), int(iy)))
        ratios.append(cell_path_cost(planner.costmap, cells) / D[iy, ix])
        x, y = grid.cell_to_world(int(ix), int(iy))
        res_plan = planner.plan(x, y)
        if res_plan.state == "ok":
            seg = np.diff(res_plan.points, axis=0)
            smooth.append(float(np.hypot(seg[:, 0], seg[:, 1]).sum()) / D[iy, ix])
    log(f"{res * 100:.0f} cm: grid {grid.nx} x {grid.ny}, C-space + costs {cspace_ms:.1f} ms, "
        f"VI from scratch {vi_ms:.2f} ms ({sweeps} sweeps, {touched} cell visits = {touched / grid.nx / grid.ny:.2f} "
        f"x grid), scipy Dijkstra {dj_ms:.2f} ms, time ratio VI/Dijkstra {vi_ms / dj_ms:.3f}, "
        f"max |V - D| / D = {max_rel:.1e}")
    log(f"   descent path cost / Dijkstra over {len(pick)} starts: max {max(ratios):.6f}; post-processed path "
        f"length / Dijkstra cost: median {statistics.median(smooth):.3f}, max {max(smooth):.3f}")
    return {"vi_ms": vi_ms, "dj_ms": dj_ms, "ratio": max(ratios), "planner": planner}


def incremental(repeats: int, maps: dict) -> list[float]:
    out = []
    for goal in GOALS:
        for name, (grid, free_map, blocked_map) in maps.items():
            planner = MotionPlanner(grid, free_map, MUSEUM.boundary)
            planner.set_goals([MUSEUM.exhibit(goal).approach])
            planner.iterate()
            moved = np.abs(blocked_map - free_map) > planner.params.deadband
            box = Box.of_mask(moved)
            ys_, xs_ = box.slices()
            free, blocked = free_map[ys_, xs_].copy(), blocked_map[ys_, xs_].copy()
            ts, stats = [], None
            before = planner.vf.V.copy()
            for _ in range(repeats):
                planner.update_map(box.x0, box.y0, box.x1 + 1, box.y1 + 1, free)
                planner.iterate()
                vf = planner.vf
                vf.stats.touched = vf.stats.reset = vf.stats.sweeps = 0
                restarts = vf.restarts
                t0 = time.perf_counter()
                planner.update_map(box.x0, box.y0, box.x1 + 1, box.y1 + 1, blocked)
                planner.iterate()
                ts.append((time.perf_counter() - t0) * 1e3)
                stats = (vf.stats.reset, vf.stats.sweeps, vf.stats.touched, vf.restarts - restarts)
            # from scratch on the map the planner holds now (changes below the deadband are not applied)
            ref = MotionPlanner(grid, planner.costmap.P, MUSEUM.boundary)
            ref.set_goals([MUSEUM.exhibit(goal).approach])
            ref.iterate()
            assert np.array_equal(ref.vf.V, planner.vf.V), "incremental != from scratch"
            worse = int(np.sum(planner.vf.V > before))
            ms = statistics.median(ts)
            out.append(ms)
            log(f"   stool in the {name} (sensor-made: {int(moved.sum())} cells changed, max P "
                f"{blocked_map[moved].max():.2f}), goal {goal}: {ms:.3f} ms; {worse} values rose, {stats[0]} reset, "
                f"{stats[1]} sweeps touching {stats[2]} cells ({stats[2] / grid.nx / grid.ny:.1%} of the grid)"
                + (", reset too large: started over" if stats[3] else ""))
    return out


def queries(res: float, pairs: int, repeats: int) -> dict:
    """The whole one-shot query against pyastar2d on one configuration-space grid, interleaved."""
    import pyastar2d

    grid, occ = cad_occupancy(res)
    c, occupied = configuration_space(grid, occ)
    weights = np.where(np.isfinite(c), c / res, np.inf).astype(np.float32)
    poses = [MUSEUM.home] + [e.approach for e in MUSEUM.exhibits]
    combos = [(a, b) for i, a in enumerate(poses) for b in poses[i + 1:]]
    rng = np.random.default_rng(1)
    pick = [combos[k] for k in rng.choice(len(combos), size=min(pairs, len(combos)), replace=False)]
    q = QueryPlanner()
    ours, theirs, excess, their_excess = [], [], [], []
    for a, b in pick:
        ix, iy = grid.world_to_cell(*a[:2])
        gx, gy = grid.world_to_cell(*b[:2])
        r = q.plan(grid, c, occupied, a[:2], [b[:2]])          # warm (compile, scratch)
        ref = MotionPlanner(grid, occ, params=q.params, step_costs=c)
        ref.set_goals([b])
        ref.iterate()
        best = float(ref.vf.V[iy, ix])
        if r.state != "ok" or not np.isfinite(best):
            continue
        excess.append((r.cost / best - 1.0) * 100.0)
        path = pyastar2d.astar_path(weights, (iy, ix), (gy, gx), allow_diagonal=True)
        if path is not None:
            their_excess.append((cell_path_cost(ref.costmap, path[:, ::-1].astype(np.int64)) / best - 1.0) * 100.0)
        t_o, t_t = [], []
        for _ in range(repeats):
            t0 = time.perf_counter()
            q.plan(grid, c, occupied, a[:2], [b[:2]])
            t_o.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            pyastar2d.astar_path(weights, (iy, ix), (gy, gx), allow_diagonal=True)
            t_t.append(time.perf_counter() - t0)
        ours.append(statistics.median(t_o) * 1e3)
        theirs.append(statistics.median(t_t) * 1e3)
    # the node's way for comparison: a planner built on the new map, value iteration, the path
    a, b = MUSEUM.home, MUSEUM.exhibit("6").approach

    def node_way() -> None:
        pl = MotionPlanner(grid, occ, MUSEUM.boundary, static=occ)
        pl.set_goals([b])
        pl.iterate()
        pl.plan(*a[:2])

    node_ms = median_ms(node_way, 3)
    log(f"{res * 100:.1f} cm ({grid.nx} x {grid.ny}): whole query median {statistics.median(ours):.3f} ms over "
        f"{len(ours)} pairs (max {max(ours):.3f}), pyastar2d {statistics.median(theirs):.3f} ms "
        f"(max {max(theirs):.3f}); "
        f"cost excess over the optimum: ours max {max(excess):.2e} %, pyastar2d median "
        f"{statistics.median(their_excess):.2f} % (max {max(their_excess):.2f} %); the value-iteration planner built "
        f"on the new map (home -> 6): {node_ms:.2f} ms")
    return {"ms": statistics.median(ours), "astar_ms": statistics.median(theirs), "excess": max(excess)}


def main() -> None:
    rng = np.random.default_rng(0)
    PlannerParams()
    log("value iteration from scratch vs scipy.sparse.csgraph.dijkstra (same graph, solve only)")
    r15 = scratch_and_dijkstra(0.15, 41, rng)
    r5 = scratch_and_dijkstra(0.05, 11, rng)
    log("incremental re-plan after a stool the sensors saw blocks a passage (selective reset + bounding box), 15 cm")
    inc = incremental(15, sensor_maps())
    log(f"   median over {len(inc)} scenarios {statistics.median(inc):.3f} ms, max {max(inc):.3f} ms; "
        f"from scratch {r15['vi_ms']:.3f} ms")
    log("the whole query (a new map's C-space grid in, a path out) against pyastar2d")
    q200 = queries(0.15, 20, 21)
    q1200 = queries(0.025, 12, 5)
    print(json.dumps({
        "vi_scratch_ms_15cm": round(r15["vi_ms"], 3),
        "vi_scratch_ms_5cm": round(r5["vi_ms"], 3),
        "vi_incremental_ms": round(statistics.median(inc), 3),
        "dijkstra_ms_15cm": round(r15["dj_ms"], 3),
        "dijkstra_ms_5cm": round(r5["dj_ms"], 3),
        "path_cost_ratio_vs_dijkstra": round(max(r15["ratio"], r5["ratio"]), 6),
        "query_ms_200": round(q200["ms"], 3),
        "query_ms_1200": round(q1200["ms"], 3),
        "pyastar2d_ms_200": round(q200["astar_ms"], 3),
        "pyastar2d_ms_1200": round(q1200["astar_ms"], 3),
        "path_excess_pct": round(max(q200["excess"], q1200["excess"], 0.0), 6),
    }))


if __name__ == "__main__":
    main()
