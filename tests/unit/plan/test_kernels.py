"""The planner's kernels against slow references (tests/unit/plan/reference.py) on edge cases."""

import math

import numpy as np
import pytest

from services.plan import kernels
from services.plan.core import SQRT2, CostMap, PlannerParams, ValueFunction
from shared.geometry import GridSpec
from tests.unit.plan.reference import clearance_brute, dijkstra_values


def costs(P: np.ndarray, res: float = 1.0, alpha: float = 2.0, blocked: np.ndarray | None = None):
    c = res * (1.0 + alpha * P.astype(np.float64))
    if blocked is not None:
        c[blocked] = np.inf
    return c, SQRT2 * c


def solve(c, cd, goals, target=None):
    """kernels.search from the goals over every cell (target None) or until the target cell (ix, iy) is
    final: (V with inf where no value was found, whether it ended, [settled, V at the target])."""
    ny, nx = c.shape
    n = nx * ny
    V, nxt, key, heap, pos = (np.empty(n), np.empty(n, np.int64), np.empty(n), np.empty(n, np.int64),
                              np.empty(n, np.int64))
    stamp = np.zeros(n, dtype=np.int32)
    seeds = np.array([iy * nx + ix for ix, iy in goals], dtype=np.int64)
    t = -1 if target is None else target[1] * nx + target[0]
    vt, settled = kernels.search(c, seeds, np.zeros(len(seeds)), t, 1.0, stamp, 1, V, nxt, key, heap, pos)
    out = np.where(stamp == 1, V, np.inf).reshape(ny, nx)
    return out, True, [settled, vt]


# --- clearance ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("seed,shape,density", [(0, (17, 23), 0.05), (1, (9, 9), 0.0), (2, (12, 7), 1.0),
                                                (3, (1, 15), 0.2), (4, (30, 30), 0.01)])
def test_clearance_matches_brute_force(seed, shape, density):
    rng = np.random.default_rng(seed)
    occ = (rng.random(shape) < density).astype(np.uint8)
    res, cap = 0.1, 0.45
    m = int(math.ceil(cap / res + 0.5))
    out = np.full(shape, -1.0)
    kernels.clearance_window(occ, 0, 0, shape[1] - 1, shape[0] - 1, m, res, cap, out)
    np.testing.assert_allclose(out, clearance_brute(occ, res, cap), rtol=0, atol=1e-12)


def test_clearance_window_equals_whole_grid():
    rng = np.random.default_rng(5)
    occ = (rng.random((25, 31)) < 0.04).astype(np.uint8)
    res, cap, m = 0.15, 0.75, 6
    whole = np.zeros(occ.shape)
    kernels.clearance_window(occ, 0, 0, 30, 24, m, res, cap, whole)
    part = np.full(occ.shape, -1.0)
    kernels.clearance_window(occ, 4, 7, 20, 15, m, res, cap, part)
    np.testing.assert_array_equal(part[7:16, 4:21], whole[7:16, 4:21])
    assert (part[:7] == -1).all() and (part[16:] == -1).all()


def test_single_obstacle_cspace_by_hand():
    """One occupied cell at 0.1 m: the robot's centre (radius 0.26) may not come closer than 0.26 m to
    the cell's square, so along an axis cells 1..3 away are impassable (0.05, 0.15, 0.25 m) and 4 is not
    (0.35 m); diagonally (2, 2) is 0.212 m away (impassable), (3, 2) 0.29 m (free)."""
    occ = np.zeros((11, 11), dtype=np.float32)
    occ[5, 5] = 1.0
    cm = CostMap(GridSpec(0, 0, 0.1, 11, 11), occ, PlannerParams(robot_radius=0.26, clearance=0.3))
    free = cm.passable
    for dx, ok in [(0, False), (1, False), (2, False), (3, False), (4, True)]:
        assert free[5, 5 + dx] == ok and free[5 - dx, 5] == ok
    assert not free[7, 7] and free[7, 8] and free[8, 7] and not free[8, 6]
    assert cm.clearance[5, 9] == pytest.approx(0.35) and cm.clearance[5, 5] == 0.0


# --- the search (value iteration's values) -------------------------------------------------------

def test_values_by_hand_on_a_free_grid():
    c, cd = costs(np.zeros((3, 4)), res=0.5)
    V, done, _ = solve(c, cd, [(0, 0)])
    assert done
    assert V[0, 0] == 0.0 and V[0, 1] == 0.5 and V[0, 3] == 1.5
    assert V[1, 1] == pytest.approx(0.5 * SQRT2) and V[2, 2] == pytest.approx(SQRT2)
    assert V[2, 3] == pytest.approx(SQRT2 + 0.5)       # two diagonals and one axis step


def test_occupancy_makes_steps_expensive_by_hand():
    P = np.zeros((1, 4))
    P[0, 2] = 0.5                                      # entering it costs 1 + 2 * 0.5 = 2
    c, cd = costs(P, res=1.0, alpha=2.0)
    V, _, _ = solve(c, cd, [(3, 0)])
    assert V[0].tolist() == [4.0, 3.0, 1.0, 0.0]       # the step INTO cell 2 is the expensive one
    V, _, _ = solve(c, cd, [(0, 0)])
    assert V[0].tolist() == [0.0, 1.0, 2.0, 4.0]       # ... on the way back, from 3 into 2


@pytest.mark.parametrize("seed", range(12))
def test_value_iteration_equals_dijkstra_on_random_grids(seed):
    rng = np.random.default_rng(seed)
    ny, nx = rng.integers(1, 40, size=2)
    P = rng.random((ny, nx)) * (rng.random((ny, nx)) < 0.3)
    blocked = rng.random((ny, nx)) < rng.choice([0.0, 0.2, 0.4])
    c, cd = costs(P, res=0.15, alpha=float(rng.choice([0.0, 5.0, 30.0])), blocked=blocked)
    k = int(rng.integers(1, 4))
    goals = list({(int(rng.integers(nx)), int(rng.integers(ny))) for _ in range(k)})
    for ix, iy in goals:
        c[iy, ix] = 0.15 * 1.0
        cd[iy, ix] = SQRT2 * c[iy, ix]
    V, done, st = solve(c, cd, goals)
    ref = dijkstra_values(c, cd, goals)
    assert done
    assert np.array_equal(np.isfinite(V), np.isfinite(ref))
    fin = np.isfinite(ref)
    np.testing.assert_allclose(V[fin], ref[fin], rtol=1e-12, atol=0)


def test_maze_is_searched_exactly():
    """A serpentine corridor that reverses its y direction many times (value iteration's row sweeps need a
    sweep per reversal): the search gets the optimum in one call."""
    ny, nx = 15, 21
    blocked = np.zeros((ny, nx), dtype=bool)
    for k, x in enumerate(range(1, nx - 1, 2)):
        blocked[:, x] = True
        blocked[(ny - 1) if k % 2 == 0 else 0, x] = False
    c, cd = costs(np.zeros((ny, nx)), blocked=blocked)
    V, done, st = solve(c, cd, [(0, 0)])
    ref = dijkstra_values(c, cd, [(0, 0)])
    assert st[0] == np.isfinite(ref).sum()            # every reachable cell settled once
    np.testing.assert_allclose(V[np.isfinite(ref)], ref[np.isfinite(ref)], rtol=1e-12)


@pytest.mark.parametrize("seed", range(8))
def test_search_toward_a_target_stops_early_with_the_optimum(seed):
    rng = np.random.default_rng(50 + seed)
    ny, nx = 40, 40
    blocked = rng.random((ny, nx)) < 0.2
    c, cd = costs(rng.random((ny, nx)) * (rng.random((ny, nx)) < 0.3), res=1.0, alpha=5.0, blocked=blocked)
    goal = (int(rng.integers(nx)), int(rng.integers(ny)))
    c[goal[1], goal[0]], cd[goal[1], goal[0]] = 1.0, SQRT2
    ref = dijkstra_values(c, cd, [goal])
    reach = np.argwhere(np.isfinite(ref) & np.isfinite(c))
    iy, ix = reach[rng.integers(len(reach))]
    V, _, (settled, vt) = solve(c, cd, [goal], target=(int(ix), int(iy)))
    assert vt == pytest.approx(ref[iy, ix], rel=1e-9)
    assert settled <= np.isfinite(ref).sum()
    fin = np.isfinite(V) & np.isfinite(ref)
    assert (V[fin] >= ref[fin] - 1e-9).all()           # never below the optimum anywhere it looked
    cut = np.isfinite(c) & ~np.isfinite(ref)           # cut off from the goal: the search says so
    if cut.any():
        cy, cx = np.argwhere(cut)[0]
        assert solve(c, cd, [goal], target=(int(cx), int(cy)))[2][1] == np.inf


def test_impassable_cells_keep_infinite_values_and_block():
    blocked = np.zeros((5, 5), dtype=bool)
    blocked[:, 2] = True
    c, cd = costs(np.zeros((5, 5)), blocked=blocked)
    V, done, _ = solve(c, cd, [(0, 2)])
    assert done and np.isinf(V[:, 2:]).all() and np.isfinite(V[:, :2]).all()


# --- selective reset ---------------------------------------------------------------------------------

def _planner_pair(rng, shape):
    occ = (rng.random(shape) < 0.08).astype(np.float32)
    occ *= rng.random(shape).astype(np.float32) * 0.5 + 0.5
    soft = rng.random(shape) < 0.2
    occ[soft & (occ == 0)] = rng.random(int((soft & (occ == 0)).sum())).astype(np.float32) * 0.5
    return occ


@pytest.mark.parametrize("seed", range(15))
def test_selective_reset_equals_planning_from_scratch(seed):
    """Random maps, random changed regions (obstacles added and removed, probabilities moved): selective
    reset + re-iteration gives exactly the values of planning from scratch on the new map."""
    rng = np.random.default_rng(100 + seed)
    ny, nx = int(rng.integers(8, 45)), int(rng.integers(8, 45))
    grid = GridSpec(0.0, 0.0, 0.15, nx, ny)
    params = PlannerParams(deadband=0.0)
    occ = _planner_pair(rng, (ny, nx))
    cm = CostMap(grid, occ, params)
    free = np.argwhere(cm.passable)
    if len(free) == 0:
        pytest.skip("no free cell")
    goals = [tuple(int(v) for v in free[rng.integers(len(free))][::-1]) for _ in range(int(rng.integers(1, 3)))]
    vf = ValueFunction(cm, goals)
    assert vf.iterate()
    for _ in range(4):
        w, h = int(rng.integers(1, 8)), int(rng.integers(1, 8))
        x0, y0 = int(rng.integers(0, nx - 1)), int(rng.integers(0, ny - 1))
        x1, y1 = min(x0 + w, nx), min(y0 + h, ny)
        new = occ[y0:y1, x0:x1].copy()
        kind = rng.integers(3)
        if kind == 0:
            new[:] = 1.0
        elif kind == 1:
            new[:] = 0.0
        else:
            new = rng.random(new.shape).astype(np.float32)
        occ[y0:y1, x0:x1] = new
        changed = cm.update(x0, y0, x1, y1, new)
        vf.selective_reset(changed)
        if rng.random() < 0.5:
            vf.iterate(int(rng.integers(1, 3)))        # interrupted before converging: any-time
        if rng.random() < 0.5:
            continue                                   # a second change arrives before convergence
        assert vf.iterate()
        ref_cm = CostMap(grid, occ, params)
        ref = ValueFunction(ref_cm, goals)
        ref.iterate()
        np.testing.assert_array_equal(cm.c, ref_cm.c)
        np.testing.assert_array_equal(vf.V, ref.V)
    vf.iterate()
    ref = ValueFunction(CostMap(grid, occ, params), goals)
    ref.iterate()
    np.testing.assert_array_equal(vf.V, ref.V)


def test_reset_of_most_of_the_map_starts_over_with_the_same_values():
    grid = GridSpec(0.0, 0.0, 0.1, 40, 40)
    occ = np.zeros((40, 40), dtype=np.float32)
    occ[:, 20] = 1.0
    occ[18:22, 20] = 0.0              # a door in the wall
    cm = CostMap(grid, occ, PlannerParams(robot_radius=0.05, clearance=0.1))
    vf = ValueFunction(cm, [(2, 20)])
    vf.iterate()
    assert np.isfinite(vf.V[20, 35])
    door = np.ones((4, 1), dtype=np.float32)
    vf.selective_reset(cm.update(20, 18, 21, 22, door))
    assert vf.restarts == 1           # the whole right half leaned on the door
    vf.iterate()
    assert np.isinf(vf.V[:, 21:]).all() and np.isfinite(vf.V[20, 5])


def test_bounding_box_touches_fewer_cells_than_the_grid():
    grid = GridSpec(0.0, 0.0, 0.15, 120, 120)
    occ = np.zeros((120, 120), dtype=np.float32)
    occ[60, :] = 1.0
    occ[60, 100:110] = 0.0            # the passage in a long wall
    occ[60, 20:24] = 0.0              # a second, far away
    cm = CostMap(grid, occ)
    vf = ValueFunction(cm, [(105, 110)])
    vf.iterate()
    scratch = vf.stats.touched
    vf.stats.touched = 0
    stool = np.ones((2, 2), dtype=np.float32)
    vf.selective_reset(cm.update(5, 5, 7, 7, stool))     # a stool far from every path's bottleneck
    vf.iterate()
    assert 0 < vf.stats.touched < 0.05 * grid.nx * grid.ny
    assert scratch > grid.nx * grid.ny * 0.8
    ref = ValueFunction(CostMap(grid, np.where(np.pad(stool, ((5, 113), (5, 113))) > 0, 1.0, occ)), [(105, 110)])
    ref.iterate()
    np.testing.assert_array_equal(vf.V, ref.V)


# --- steepest descent --------------------------------------------------------------------------------

def test_descent_follows_optimal_steps_to_the_goal():
    rng = np.random.default_rng(3)
    blocked = rng.random((25, 25)) < 0.25
    blocked[0, 0] = blocked[24, 24] = False
    P = rng.random((25, 25)) * 0.4
    c, cd = costs(P, res=0.15, alpha=10.0, blocked=blocked)
    is_goal = np.zeros(c.shape, dtype=np.bool_)
    is_goal[24, 24] = True
    V, _, _ = solve(c, cd, [(24, 24)])
    ref = dijkstra_values(c, cd, [(24, 24)])
    starts = np.argwhere(np.isfinite(ref) & ~is_goal)
    buf = np.empty((625, 2), dtype=np.int64)
    for iy, ix in starts[:40]:
        n = kernels.descend(V, c, cd, is_goal, ix, iy, 625, buf)
        path = buf[:n]
        assert tuple(path[-1]) == (24, 24)
        steps = np.abs(np.diff(path, axis=0))
        assert steps.max() == 1
        total = sum(cd[y, x] if s.sum() == 2 else c[y, x] for (x, y), s in zip(path[1:], steps, strict=True))
        assert total == pytest.approx(ref[iy, ix], rel=1e-12)
    if not np.isfinite(ref).all():
        iy, ix = np.argwhere(~np.isfinite(ref) & ~blocked)[0] if (~np.isfinite(ref) & ~blocked).any() else (0, 0)
        if not np.isfinite(ref[iy, ix]):
            assert kernels.descend(V, c, cd, is_goal, ix, iy, 625, buf) == 0


# --- post-processing ---------------------------------------------------------------------------------

def test_push_and_shortcut_keep_out_of_impassable_cells_and_gain_clearance():
    res = 0.1
    occ = np.zeros((40, 60), dtype=np.uint8)
    occ[0:22, 30] = 1                       # a wall the straight line would graze
    clearance = np.zeros(occ.shape)
    kernels.clearance_window(occ, 0, 0, 59, 39, 9, res, 0.8, clearance)
    passable = clearance >= 0.26
    # a path that hugs the wall's end, as steepest descent produces
    xs = np.linspace(0.5, 5.5, 51)
    ys = np.where(np.abs(xs - 3.05) < 0.5, 2.55, 1.0 + 1.55 * (1 - np.abs(xs - 3.05) / 2.55))
    pts = np.column_stack([xs, ys])
    before = min(kernels._sample(clearance, 0.0, 0.0, res, x, y) for x, y in pts[1:-1])
    c = np.where(passable, 1.0, np.inf)
    kernels.push_clear(pts, clearance, c, 0.0, 0.0, res, 0.6, 8)
    after = min(kernels._sample(clearance, 0.0, 0.0, res, x, y) for x, y in pts[1:-1])
    assert after > before
    keep = np.zeros(len(pts), dtype=np.bool_)
    n = kernels.shortcut(pts, clearance, c, 0.0, 0.0, res, 0.6, 12, keep)
    assert keep[0] and keep[-1] and 2 <= n < len(pts)
    kept = pts[keep]
    for a, b in zip(kept[:-1], kept[1:], strict=True):
        m = kernels._segment_min_clearance(clearance, c, 0.0, 0.0, res, a[0], a[1], b[0], b[1])
        assert m >= 0.26


def _segment_cost_reference(cost_per_m, ox, oy, res, a, b, samples=200_000):
    """numpy reference: the midpoint rule with very many samples."""
    t = (np.arange(samples) + 0.5) / samples
    x, y = a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])
    ny, nx = cost_per_m.shape
    ix = np.clip(np.floor((x - ox) / res).astype(int), 0, nx - 1)
    iy = np.clip(np.floor((y - oy) / res).astype(int), 0, ny - 1)
    return float(cost_per_m[iy, ix].sum() * math.hypot(b[0] - a[0], b[1] - a[1]) / samples)


def test_segment_cost_is_the_exact_line_integral_and_additive():
    rng = np.random.default_rng(7)
    cost = 1.0 + 20.0 * rng.random((30, 40))
    for _ in range(20):
        a, b = rng.uniform([-0.2, -0.2], [4.2, 3.2], (2, 2))
        got = kernels.segment_cost(cost, 0.0, 0.0, 0.1, a[0], a[1], b[0], b[1])
        assert got == pytest.approx(_segment_cost_reference(cost, 0.0, 0.0, 0.1, a, b), rel=2e-4)
        m = a + rng.random() * (b - a)
        halves = (kernels.segment_cost(cost, 0.0, 0.0, 0.1, a[0], a[1], m[0], m[1])
                  + kernels.segment_cost(cost, 0.0, 0.0, 0.1, m[0], m[1], b[0], b[1]))
        assert halves == pytest.approx(got, rel=1e-9)
    assert kernels.segment_cost(cost, 0.0, 0.0, 0.1, 0.05, 0.05, 0.35, 0.05) == pytest.approx(
        0.05 * cost[0, 0] + 0.1 * cost[0, 1] + 0.1 * cost[0, 2] + 0.05 * cost[0, 3])
    pts = np.array([[0.05, 0.05], [0.35, 0.05], [0.35, 0.25]])
    assert kernels.path_cost(pts, cost, 0.0, 0.0, 0.1) == pytest.approx(
        0.05 * cost[0, 0] + 0.1 * cost[0, 1] + 0.1 * cost[0, 2] + 0.1 * cost[0, 3] + 0.1 * cost[1, 3]
        + 0.05 * cost[2, 3])


def test_shortcut_does_not_cut_through_cheap_but_occupied_cells():
    """A patch of P = 0.55 (below the occupied threshold: no clearance loss) on the straight line: the string
    is pulled round it, not through it (the patch costs 12 per metre, the way round less)."""
    res = 0.1
    clearance = np.full((30, 60), 0.8)
    cost = np.full((30, 60), 1.4)
    cost[8:14, 25:35] = 12.0                  # the patch, y 0.8-1.4, x 2.5-3.5
    xs = np.linspace(0.55, 5.55, 51)
    ys = np.where(np.abs(xs - 3.0) < 0.9, 0.55, 1.05)    # a descent that goes below the patch
    pts = np.column_stack([xs, ys])
    keep = np.zeros(len(pts), dtype=np.bool_)
    kernels.shortcut(pts, clearance, cost, 0.0, 0.0, res, 0.6, 60, keep)
    kept = pts[keep]
    assert kernels.path_cost(kept, cost, 0.0, 0.0, res) <= kernels.path_cost(pts, cost, 0.0, 0.0, res) + 1e-9
    assert len(kept) > 2                       # not the straight line through the patch
    for a, b in zip(kept[:-1], kept[1:], strict=True):
        seg = kernels.segment_cost(cost, 0.0, 0.0, res, a[0], a[1], b[0], b[1])
        assert seg == pytest.approx(1.4 * math.hypot(*(b - a)))          # no segment enters the patch
