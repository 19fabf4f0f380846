"""The planner's core: optimal paths, selective reset on map changes, goals, states, paths and distances."""

import math

import numpy as np
import pytest

from services.plan.core import (
    Box,
    CostMap,
    GoalOccupied,
    InvalidGoal,
    InvalidMap,
    MotionPlanner,
    OutsideBoundary,
    OutsideMap,
    PlannerParams,
    QueryPlanner,
    cell_path_cost,
    configuration_space,
    descend_cells,
    path_cost,
    resample,
)
from shared.geometry import GridSpec
from tests.unit.plan.reference import dijkstra_values

RES = 0.1
GRID = GridSpec(0.0, 0.0, RES, 60, 40)          # 6 m x 4 m
SMALL = PlannerParams(robot_radius=0.15, clearance=0.3)


def room(door: bool = True) -> np.ndarray:
    """A room with a wall across it at x = 3 m and, optionally, a door in the wall at y = 3 m."""
    occ = np.zeros(GRID.shape, dtype=np.float32)
    occ[[0, -1], :] = 1.0
    occ[:, [0, -1]] = 1.0
    occ[:, 30] = 1.0
    if door:
        occ[27:34, 30] = 0.0
    return occ


def test_paths_equal_the_dijkstra_optimum():
    rng = np.random.default_rng(7)
    occ = room()
    occ[5:12, 10:14] = 1.0
    occ[rng.random(GRID.shape) < 0.05] = 0.4          # uncertain cells: passable, but dearer
    pl = MotionPlanner(GRID, occ, params=SMALL)
    pl.set_goals([(5.0, 1.0, 0.0)])
    assert pl.iterate()
    cm = pl.costmap
    ref = dijkstra_values(cm.c, cm.cd, [pl.goals[0].cell])
    fin = np.isfinite(ref)
    assert np.array_equal(fin, np.isfinite(pl.vf.V))
    np.testing.assert_allclose(pl.vf.V[fin], ref[fin], rtol=1e-12)
    for iy, ix in np.argwhere(fin)[::97]:
        cells = descend_cells(pl.vf, (int(ix), int(iy)))
        assert cell_path_cost(cm, cells) == pytest.approx(ref[iy, ix], rel=1e-12)


def test_free_path_costs_its_length_and_uncertainty_is_avoided():
    occ = np.zeros((20, 20), dtype=np.float32)
    pl = MotionPlanner(GridSpec(0, 0, RES, 20, 20), occ, params=SMALL)
    pl.set_goals([(1.55, 0.55, 0.0)])
    pl.iterate()
    assert pl.vf.V[5, 5] == pytest.approx(1.0)                 # ten axis steps of 0.1 m
    assert pl.vf.V[15, 5] == pytest.approx(10 * RES * math.sqrt(2))
    occ[:, 10] = 0.5                                           # a soft band: 1 + 20 * 0.5 = 11 per metre
    occ[17:19, 10] = 0.0                                       # ... with a gap two cells off the straight line
    pl2 = MotionPlanner(GridSpec(0, 0, RES, 20, 20), occ, params=SMALL)
    pl2.set_goals([(1.55, 1.55, 0.0)])
    pl2.iterate()
    cells = descend_cells(pl2.vf, (5, 15))
    crossing = cells[cells[:, 0] == 10]
    assert len(crossing) == 1 and crossing[0, 1] in (17, 18)   # it goes round through the gap
    assert pl2.vf.V[15, 5] == pytest.approx(cell_path_cost(pl2.costmap, cells)) and pl2.vf.V[15, 5] < 1.0 + 1.0


def test_multi_goal_picks_the_nearest():
    pl = MotionPlanner(GRID, room(), params=SMALL)
    pl.set_goals([(1.0, 1.0, 0.0), (5.0, 1.0, 0.0)])
    pl.iterate()
    r = pl.plan(4.5, 3.5)
    assert r.state == "ok" and r.goal == 1 and np.allclose(r.points[-1], (5.0, 1.0))
    r = pl.plan(1.5, 3.0)
    assert r.goal == 0
    assert pl.vf.V[pl.goals[0].cell[1], pl.goals[0].cell[0]] == 0.0 == pl.vf.V[pl.goals[1].cell[1],
                                                                                  pl.goals[1].cell[0]]


def test_blocking_the_door_resets_selectively_and_removing_it_shortens_again():
    # (no clearance cost: the cells beside the new wall on the goal's side keep their costs)
    pl = MotionPlanner(GRID, room(), params=PlannerParams(robot_radius=0.15, clearance=0.3, max_reset_fraction=1.0,
                                                          clearance_cost=0.0))
    pl.set_goals([(5.0, 1.0, 0.0)])
    pl.iterate()
    with_door = pl.plan(1.0, 1.0).cost
    changed, reset = pl.update_map(30, 27, 31, 34, np.ones((7, 1), dtype=np.float32))
    assert not changed.empty and not reset.empty
    assert reset.x1 <= 31                                     # the west side leaned on the door (and the door)
    pl.iterate()
    r = pl.plan(1.0, 1.0)
    assert r.state == "unreachable" and len(r.points) == 0 and "no path" in r.reason
    assert np.isfinite(pl.vf.V[10, 45])                        # the goal's side keeps its values
    pl.update_map(30, 27, 31, 34, np.zeros((7, 1), dtype=np.float32))
    pl.iterate()
    again = pl.plan(1.0, 1.0)
    assert again.state == "ok" and again.cost == pytest.approx(with_door)
    # a second, nearer door makes the path shorter, and equal to planning from scratch
    pl.update_map(30, 5, 31, 12, np.zeros((7, 1), dtype=np.float32))
    pl.iterate()
    shorter = pl.plan(1.0, 1.0)
    assert shorter.cost < with_door - 1.0
    ref_occ = room()
    ref_occ[5:12, 30] = 0.0
    ref = MotionPlanner(GRID, ref_occ, params=pl.params)
    ref.set_goals([(5.0, 1.0, 0.0)])
    ref.iterate()
    np.testing.assert_array_equal(pl.vf.V, ref.vf.V)


def test_goal_validation():
    boundary = np.array([[0.2, 0.2], [5.8, 0.2], [5.8, 3.8], [0.2, 3.8]])
    pl = MotionPlanner(GRID, room(), boundary=boundary, params=SMALL)
    pl.set_goals([(1.0, 1.0, 0.0)])
    with pytest.raises(OutsideMap, match="goal 1"):
        pl.set_goals([(1.0, 1.0, 0.0), (7.0, 1.0, 0.0)])
    with pytest.raises(OutsideBoundary):
        pl.set_goals([(0.15, 2.0, 0.0)])
    with pytest.raises(GoalOccupied, match="inside an obstacle"):
        pl.set_goals([(3.05, 1.0, 0.0)])
    with pytest.raises(GoalOccupied, match="closer than the robot's radius"):
        pl.set_goals([(3.15, 1.0, 0.0)])
    with pytest.raises(InvalidGoal):
        pl.set_goals([(math.nan, 1.0, 0.0)])
    with pytest.raises(InvalidGoal):
        pl.set_goals([])
    assert [(g.x, g.y) for g in pl.goals] == [(1.0, 1.0)]     # the old goal stays


def test_states_arrived_escape_and_unreachable():
    pl = MotionPlanner(GRID, room(), params=SMALL)
    assert pl.plan(1.0, 1.0).state == "no_goal"
    pl.set_goals([(5.0, 1.0, 0.0)], tolerance=0.3)
    first = pl.plan(1.0, 1.0)                  # the search from the goal stops at the robot: exact at once
    assert first.state == "ok" and first.converged
    assert pl.vf.V[10, 10] == np.inf           # ... and the whole value function was not needed for it
    assert pl.plan(4.8, 1.1).state == "arrived"
    # pushed against the wall (inside the C-space margin): plan from the nearest free cell
    inside = pl.plan(2.92, 3.0)
    assert inside.state == "ok" and np.allclose(inside.points[0], (2.92, 3.0))
    assert pl.plan(7.0, 1.0).state == "unreachable"


def ring(occ: np.ndarray, cx: float, cy: float, r: float, p: float) -> np.ndarray:
    """occ with a ring of cells at P = p and radius r round (cx, cy): escorts mapped all round the robot."""
    out = occ.copy()
    xs, ys = GRID.cell_centers()
    d = np.hypot(xs - cx, ys - cy)
    out[(d >= r - 0.08) & (d <= r + 0.08)] = p
    return out


def test_mapped_obstacles_in_the_near_field_do_not_enclose_the_robot():
    pl = MotionPlanner(GRID, room(), params=SMALL, static=room())
    pl.set_goals([(5.0, 1.0, 0.0)])
    pl.iterate()
    free = pl.plan(1.5, 1.5)
    pl.update_map(0, 0, GRID.nx, GRID.ny, ring(room(), 1.5, 1.5, 0.5, 0.9))
    pl.iterate()
    assert not np.isfinite(pl.vf.V[15, 15])                     # the value function: enclosed
    r = pl.plan(1.5, 1.5)
    assert r.state == "ok" and "enclosed by mapped obstacles" in r.reason
    assert np.allclose(r.points[0], (1.5, 1.5)) and np.allclose(r.points[-1], (5.0, 1.0))
    assert np.all(np.hypot(*np.diff(r.points, axis=0).T) <= SMALL.path_spacing + 1e-9)
    assert free.cost <= r.cost <= free.cost + 1.5
    # the same ring in the static map (walls, CAD) does enclose it
    walled = MotionPlanner(GRID, ring(room(), 1.5, 1.5, 0.5, 1.0), params=SMALL)
    walled.set_goals([(5.0, 1.0, 0.0)])
    walled.iterate()
    assert walled.plan(1.5, 1.5).state == "unreachable"
    # and mapped obstacles beyond the near field still close a way: a door blocked 2 m away
    far = MotionPlanner(GRID, room(), params=SMALL, static=room())
    far.set_goals([(5.0, 1.0, 0.0)])
    far.update_map(30, 27, 31, 34, np.ones((7, 1), dtype=np.float32))
    far.iterate()
    assert far.plan(1.0, 1.0).state == "unreachable"
    near = far.plan(2.4, 3.0)                                    # 0.6 m from the blocked door
    assert near.state == "ok" and near.points[1][0] > 2.4


def test_smoothed_path_keeps_clear_and_ends_exactly():
    occ = room()
    occ[15:40, 15] = 1.0                                      # a second wall: the path must round its end
    pl = MotionPlanner(GRID, occ, params=PlannerParams(robot_radius=0.15, clearance=0.4))
    pl.set_goals([(5.0, 1.0, 0.0)])
    pl.iterate()
    r = pl.plan(0.5, 3.5)
    assert r.state == "ok"
    assert np.allclose(r.points[0], (0.5, 3.5)) and np.allclose(r.points[-1], (5.0, 1.0))
    seg = np.hypot(*np.diff(r.points, axis=0).T)
    assert seg.max() <= pl.params.path_spacing + 1e-9
    cm = pl.costmap
    fine = resample(r.points, 0.02)
    # a point exactly on a cell corner belongs to no cell more than to the others: touching is not crossing
    corner = np.isclose(np.remainder(fine / RES + 1e-9, 1.0), 0.0, atol=1e-6).all(axis=1)
    fine = fine[~corner]
    ix, iy = GRID.world_to_cell(fine[:, 0], fine[:, 1])
    assert cm.passable[iy, ix].all()
    raw_clear = cm.clearance[r.cells[1:-1, 1], r.cells[1:-1, 0]].min()
    assert cm.clearance[iy, ix].min() >= raw_clear - 1e-9
    assert math.atan2(*(r.points[1] - r.points[0])[::-1]) == pytest.approx(r.direction)


def test_invalid_map_updates_are_refused_and_change_nothing():
    pl = MotionPlanner(GRID, room(), params=SMALL)
    before = pl.costmap.c.copy()
    for args in [(0, 0, 3, 3, np.zeros((2, 2))), (0, 0, 2, 2, np.full((2, 2), np.nan)),
                 (0, 0, 2, 2, np.full((2, 2), 1.5)), (59, 0, 61, 2, np.zeros((2, 2))),
                 (5, 5, 5, 6, np.zeros((1, 0))), (0, 0, 2, 2, np.array([["a", "b"], ["c", "d"]]))]:
        with pytest.raises(InvalidMap):
            pl.update_map(*args)
    np.testing.assert_array_equal(pl.costmap.c, before)
    assert pl.costmap.version == 0


def test_deadband_ignores_small_changes():
    occ = np.full(GRID.shape, 0.3, dtype=np.float32)
    cm = CostMap(GRID, occ, PlannerParams(deadband=0.05))
    assert cm.update(0, 0, 10, 10, np.full((10, 10), 0.33, np.float32)).empty
    assert cm.version == 0
    box = cm.update(0, 0, 10, 10, np.full((10, 10), 0.4, np.float32))
    assert box == Box(0, 0, 9, 9) and cm.version == 1
    assert cm.c[0, 0] == pytest.approx(GRID.resolution * (1 + 20 * 0.4))


def test_distances_from_the_same_value_functions():
    pl = MotionPlanner(GRID, room(), params=SMALL)
    poses = [(1.0, 1.0, 0.0), (5.0, 1.0, 0.0), (1.0, 3.0, 0.0), (3.05, 1.0, 0.0)]
    m = pl.distances(poses)
    assert m.shape == (4, 4) and np.all(np.diag(m)[:3] == 0.0)
    pl.set_goals([poses[1]])
    pl.iterate()
    assert m[0, 1] == pytest.approx(pl.plan(1.0, 1.0).cost)
    assert m[0, 1] == pytest.approx(m[1, 0], rel=1e-9)          # free floor: the same both ways
    assert np.isinf(m[3]).all() and np.isinf(m[:, 3]).all()      # a pose inside the wall
    assert pl.distances(poses) is not m and np.array_equal(pl.distances(poses), m)
    with pytest.raises(OutsideMap):
        pl.distances([(10.0, 1.0, 0.0)])


def test_params_are_validated():
    with pytest.raises(ValueError):
        PlannerParams(occupied_threshold=1.5)
    with pytest.raises(ValueError):
        PlannerParams(robot_radius=0.3, clearance=0.2)


def test_the_smoothed_path_never_costs_more_than_the_descent_it_replaces():
    """Fig. 20's post-processing may shorten and clear the path, but never make it dearer (path_cost, the
    line integral of the cost per metre): a stool-like blob at P = 0.55 (below the occupied threshold, so
    the clearance field does not see it) is not cut through."""
    rng = np.random.default_rng(17)
    gx, gy = GRID.cell_centers()
    for trial in range(6):
        occ = room()
        for _ in range(5):
            cx, cy = rng.uniform([0.5, 0.5], [5.5, 3.5])
            occ[(np.hypot(gx - cx, gy - cy) < rng.uniform(0.15, 0.4)) & (occ < 1)] = 0.55
        pl = MotionPlanner(GRID, occ, params=SMALL)
        try:
            pl.set_goals([(5.2, 1.0, 0.0)])
        except GoalOccupied:
            continue
        pl.iterate()
        for sx, sy in rng.uniform([0.3, 0.3], [2.7, 3.7], (15, 2)):
            res = pl.plan(float(sx), float(sy))
            if res.state != "ok":
                continue
            xs, ys = GRID.cell_to_world(res.cells[:, 0], res.cells[:, 1])
            descent = np.column_stack([xs, ys])
            descent[0], descent[-1] = (sx, sy), (5.2, 1.0)
            budget = path_cost(pl.costmap, descent)
            assert path_cost(pl.costmap, res.points) <= budget * (1 + 1e-9), (trial, sx, sy)


def test_path_cost_of_a_straight_free_line_is_its_length_times_the_cost_per_metre():
    occ = np.zeros(GRID.shape, dtype=np.float32)
    occ[10:20, 10:20] = 0.5
    cm = CostMap(GRID, occ, SMALL)
    pts = np.array([[0.05, 0.05], [0.05, 3.05], [0.55, 1.55], [1.55, 1.55]])
    want = 3.0 * 1.0 + math.hypot(0.5, 1.5) * 1.0 + 0.45 * 1.0 + 0.55 * 11.0
    assert path_cost(cm, pts) == pytest.approx(want, rel=1e-12)


def test_one_query_on_a_cspace_grid_gives_value_iterations_cost_and_a_path_of_that_cost():
    """QueryPlanner (goal-directed, exact) against value iteration on random maps: the same V at the start,
    a cell path whose step costs sum to it, unreachable where V is inf; and scratch reuse across queries."""
    rng = np.random.default_rng(5)
    gx, gy = GRID.cell_centers()
    q = QueryPlanner(SMALL)
    for trial in range(8):
        occ = room(door=trial % 4 != 3)
        for _ in range(6):
            cx, cy = rng.uniform([0.5, 0.5], [5.5, 3.5])
            occ[(np.hypot(gx - cx, gy - cy) < rng.uniform(0.1, 0.4)) & (occ < 1)] = rng.choice([0.3, 0.55, 1.0])
        pl = MotionPlanner(GRID, occ, params=SMALL)
        c, occupied = configuration_space(GRID, occ, SMALL)
        assert np.array_equal(c, pl.costmap.c)
        try:
            pl.set_goals([(5.2, 1.0, 0.0), (4.5, 3.2, 0.0)])
        except GoalOccupied:
            continue
        pl.iterate()
        for sx, sy in rng.uniform([0.3, 0.3], [2.7, 3.7], (10, 2)):
            ix, iy = GRID.world_to_cell(sx, sy)
            if not pl.costmap.passable[iy, ix]:
                continue
            r = q.plan(GRID, c, occupied, (sx, sy), [(5.2, 1.0), (4.5, 3.2)])
            v = pl.vf.V[iy, ix]
            if not np.isfinite(v):
                assert r.state == "unreachable"
                continue
            assert r.state == "ok" and r.cost == pytest.approx(v, rel=1e-10)
            assert cell_path_cost(pl.costmap, r.cells) == pytest.approx(v, rel=1e-10)
            assert q.settled < GRID.nx * GRID.ny
            assert np.allclose(r.points[0], (sx, sy)) and tuple(r.points[-1]) in {(5.2, 1.0), (4.5, 3.2)}
            assert path_cost(pl.costmap, r.points) <= path_cost(pl.costmap, np.column_stack(
                GRID.cell_to_world(r.cells[:, 0], r.cells[:, 1]))) + 2 * RES * 21    # ends moved by < 1 cell


def test_the_clearance_cost_keeps_the_descent_off_an_obstacle_it_rounds():
    """A pillar across the straight way in an open room: with the clearance cost (a step within `clearance`
    of an obstacle costs more, the most at the robot's radius) the optimal cells themselves keep the sought
    clearance and the smoothed path nearly so; without it the descent grazes the C-space rim."""
    occ = room(door=False)
    occ[1:-1, 30] = 0.0
    occ[18:22, 28:32] = 1.0                                   # a 0.4 m pillar at (3.0, 2.0)
    for cost in (0.0, 1.0):
        p = PlannerParams(robot_radius=0.15, clearance=0.4, clearance_cost=cost)
        pl = MotionPlanner(GRID, occ, params=p)
        pl.set_goals([(5.0, 2.05, 0.0)])
        r = pl.plan(1.0, 2.05)
        assert r.state == "ok"
        cl = pl.costmap.clearance
        descent_clear = cl[r.cells[:, 1], r.cells[:, 0]].min()
        fine = resample(r.points, 0.02)
        ix, iy = GRID.world_to_cell(fine[:, 0], fine[:, 1])
        xs, ys = GRID.cell_to_world(r.cells[:, 0], r.cells[:, 1])
        descent = np.column_stack([xs, ys])
        descent[0], descent[-1] = (1.0, 2.05), (5.0, 2.05)
        assert path_cost(pl.costmap, r.points) <= path_cost(pl.costmap, descent) * (1 + 1e-9)
        if cost:
            assert descent_clear >= p.clearance and cl[iy, ix].min() >= 0.9 * p.clearance
        else:
            assert descent_clear <= p.robot_radius + RES


def test_a_query_on_a_new_map_computes_clearance_only_near_the_robot():
    """QueryPlanner on a fresh C-space grid pushes the first smooth_near metres for clearance (their tiles
    computed) and string-pulls the rest by the cost guard alone: few tiles, and no dearer than the descent."""
    grid = GridSpec(0.0, 0.0, 0.1, 200, 40)                  # 20 m x 4 m
    occ = np.zeros(grid.shape, dtype=np.float32)
    occ[[0, -1], :] = 1.0
    occ[:, [0, -1]] = 1.0
    occ[10:30, 50:52] = 1.0                                   # two pillars on the way
    occ[10:30, 150:152] = 1.0
    p = PlannerParams(robot_radius=0.15, clearance=0.4, smooth_near=3.0)
    c, occupied = configuration_space(grid, occ, p)
    q = QueryPlanner(p)
    r = q.plan(grid, c, occupied, (1.0, 2.0), [(19.0, 2.0)])
    assert r.state == "ok" and np.allclose(r.points[-1], (19.0, 2.0))
    assert 0 < q._done.sum() <= 0.25 * q._done.size           # only the tiles round the first 3 m
    cm = CostMap(grid, occ, p)
    xs, ys = grid.cell_to_world(r.cells[:, 0], r.cells[:, 1])
    descent = np.column_stack([xs, ys])
    descent[0], descent[-1] = (1.0, 2.0), (19.0, 2.0)
    assert path_cost(cm, r.points) <= path_cost(cm, descent) * (1 + 1e-9)
    # a second query on another map of the same shape forgets the tiles: nothing stale is read
    occ2 = occ.copy()
    occ2[10:30, 50:52] = occ2[10:30, 150:152] = 0.0
    c2, occupied2 = configuration_space(grid, occ2, p)
    r2 = q.plan(grid, c2, occupied2, (1.0, 2.0), [(19.0, 2.0)])
    assert r2.cost == pytest.approx(18.0) and r.cost > 18.5              # straight along the free hall now
    assert np.abs(r2.points[:, 1] - 2.0).max() <= 0.05 + 1e-9                # within the cells of the line


def test_distances_are_kept_until_the_configuration_space_changes():
    """The task planner's distances are recomputed when a cell becomes passable or impassable, not when a
    probability moves (people walking about)."""
    pl = MotionPlanner(GRID, room(), params=SMALL)
    poses = [(1.0, 1.0, 0.0), (5.0, 1.0, 0.0)]
    m = pl.distances(poses)
    n = pl.distance_computed
    pl.update_map(10, 10, 14, 14, np.full((4, 4), 0.4, dtype=np.float32))        # uncertain, still passable
    assert np.array_equal(pl.distances(poses), m) and pl.distance_computed == n
    pl.update_map(30, 27, 31, 34, np.ones((7, 1), dtype=np.float32))           # the door closes
    m2 = pl.distances(poses)
    assert pl.distance_computed > n and np.isinf(m2[0, 1])
