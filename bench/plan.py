"""Planner benchmark (§4.2): value iteration from scratch at 15 cm and 5 cm, incremental re-plan after a
stool blocks a passage, and scipy's Dijkstra on the same graph as the reference, in one run.

The map: the default museum's integrated map as the planner gets it without sensor evidence: CAD solids,
everything beyond the operational boundary, and the stools where they start (P = 0.95). The goal: exhibit
6's approach pose (Fig. 20). Dijkstra runs on exactly the planner's graph (8-connected, a step into cell
n costs its length times 1 + alpha * P(n), impassable cells have no edges), from the goal on the reversed
graph; the csgraph is built outside the timed region: only the solve is timed. Medians of repeated runs.
Incremental: a stool put into each of the three narrow passages (lobby door, gallery passage, north-room
door) with the goal at each of four exhibits; the time of applying the map change (costs, C-space,
selective reset) and re-iterating to convergence; the median over the twelve scenarios is reported.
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
    cell_path_cost,
    descend_cells,
    occupancy_from_cad,
)
from shared.museum import cad_map, load_default_museum  # noqa: E402

MUSEUM = load_default_museum()
PASSAGES = {"lobby door": (7.8, 7.0), "gallery passage": (23.65, 11.0), "north-room door": (14.83, 24.75)}
GOALS = ("1", "6", "9", "13")
STOOL_R = 0.2


def log(*a) -> None:
    print(*a, file=sys.stderr, flush=True)


def integrated_map(res: float):
    cad = cad_map(MUSEUM, res)
    occ = occupancy_from_cad(cad.solid, cad.outside)
    xs, ys = cad.grid.cell_centers()
    for s in MUSEUM.stools:
        occ[np.hypot(xs - s.position[0], ys - s.position[1]) <= s.radius + 0.5 * res] = 0.95
    return cad.grid, occ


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
    grid, occ = integrated_map(res)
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


def incremental(repeats: int) -> list[float]:
    grid, occ = integrated_map(0.15)
    xs, ys = grid.cell_centers()
    out = []
    for goal in GOALS:
        planner = MotionPlanner(grid, occ, MUSEUM.boundary)
        planner.set_goals([MUSEUM.exhibit(goal).approach])
        planner.iterate()
        for name, (sx, sy) in PASSAGES.items():
            disk = np.hypot(xs - sx, ys - sy) <= STOOL_R + 0.5 * grid.resolution
            box = Box.of_mask(disk)
            ys_, xs_ = box.slices()
            free, blocked = occ[ys_, xs_].copy(), occ[ys_, xs_].copy()
            blocked[disk[ys_, xs_]] = 0.95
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
            ref = MotionPlanner(grid, np.where(disk, np.float32(0.95), occ), MUSEUM.boundary)
            ref.set_goals([MUSEUM.exhibit(goal).approach])
            ref.iterate()
            assert np.array_equal(ref.vf.V, planner.vf.V), "incremental != from scratch"
            worse = int(np.sum(planner.vf.V > before))
            ms = statistics.median(ts)
            out.append(ms)
            log(f"   stool in the {name}, goal {goal}: {ms:.3f} ms; {worse} values rose, {stats[0]} reset, "
                f"{stats[1]} sweeps touching {stats[2]} cells ({stats[2] / grid.nx / grid.ny:.1%} of the grid)"
                + (", reset too large: started over" if stats[3] else ""))
            planner.update_map(box.x0, box.y0, box.x1 + 1, box.y1 + 1, free)
            planner.iterate()
    return out


def main() -> None:
    rng = np.random.default_rng(0)
    PlannerParams()
    log("value iteration from scratch vs scipy.sparse.csgraph.dijkstra (same graph, solve only)")
    r15 = scratch_and_dijkstra(0.15, 41, rng)
    r5 = scratch_and_dijkstra(0.05, 11, rng)
    log("incremental re-plan after a stool blocks a passage (selective reset + bounding box), 15 cm")
    inc = incremental(15)
    log(f"   median over {len(inc)} scenarios {statistics.median(inc):.3f} ms, max {max(inc):.3f} ms; "
        f"from scratch {r15['vi_ms']:.3f} ms")
    print(json.dumps({
        "vi_scratch_ms_15cm": round(r15["vi_ms"], 3),
        "vi_scratch_ms_5cm": round(r5["vi_ms"], 3),
        "vi_incremental_ms": round(statistics.median(inc), 3),
        "dijkstra_ms_15cm": round(r15["dj_ms"], 3),
        "dijkstra_ms_5cm": round(r5["dj_ms"], 3),
        "path_cost_ratio_vs_dijkstra": round(max(r15["ratio"], r5["ratio"]), 6),
    }))


if __name__ == "__main__":
    main()
