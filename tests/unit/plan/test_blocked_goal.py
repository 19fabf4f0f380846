"""Goals that visitors stand on (§5.3, issue 18): a goal made impassable only by mapped obstacles (people at an
exhibit) stays a goal; the path leads to the free cells nearest it, then straight on; the task planner's
distances to and from such poses are finite. Only the static map (walls, CAD solids) rules a goal out."""

import math

import numpy as np
import pytest

from services.plan.core import GoalOccupied, MotionPlanner
from tests.unit.plan.test_core import GRID, SMALL, room

GOAL = (5.0, 1.0, 0.0)


def people(occ: np.ndarray, spots: list[tuple[float, float]], r: float = 0.22) -> np.ndarray:
    """occ with discs of P = 1 (visitors mapped as they stand) at the spots."""
    out = occ.copy()
    xs, ys = GRID.cell_centers()
    for cx, cy in spots:
        out[np.hypot(xs - cx, ys - cy) <= r] = 1.0
    return out


def test_a_goal_visitors_stand_on_stays_a_goal_and_the_path_leads_next_to_them():
    pl = MotionPlanner(GRID, room(), params=SMALL, static=room())
    crowd = people(room(), [(5.0, 1.0), (5.25, 1.3)])
    pl.update_map(0, 0, GRID.nx, GRID.ny, crowd)
    assert not pl.costmap.passable[10, 50]                      # the goal's cell: people on it
    pl.set_goals([GOAL])                                        # refused before (GoalOccupied)
    pl.iterate()
    r = pl.plan(1.0, 1.0)
    assert r.state == "ok" and r.goal == 0 and "occupied on the map" in r.reason
    assert np.allclose(r.points[0], (1.0, 1.0)) and np.allclose(r.points[-1], GOAL[:2])
    assert np.all(np.hypot(*np.diff(r.points, axis=0).T) <= SMALL.path_spacing + 1e-9)
    # the path crosses impassable cells only on its last, straight stretch (within near_field of the goal)
    ix, iy = GRID.world_to_cell(r.points[:, 0], r.points[:, 1])
    far = np.hypot(r.points[:, 0] - GOAL[0], r.points[:, 1] - GOAL[1]) > SMALL.near_field
    assert pl.costmap.passable[iy[far], ix[far]].all() and not pl.costmap.passable[iy[-1], ix[-1]]
    free = MotionPlanner(GRID, room(), params=SMALL)
    free.set_goals([GOAL])
    free.iterate()
    assert abs(r.cost - free.plan(1.0, 1.0).cost) <= SMALL.near_field
    # they walk on: the same goal, now the plain path
    pl.update_map(0, 0, GRID.nx, GRID.ny, room())
    pl.iterate()
    again = pl.plan(1.0, 1.0)
    assert again.state == "ok" and again.reason == "" and again.cost == pytest.approx(free.plan(1.0, 1.0).cost)


def test_the_static_map_still_rules_a_goal_out():
    pl = MotionPlanner(GRID, room(), params=SMALL, static=room())
    with pytest.raises(GoalOccupied, match="inside an obstacle"):
        pl.set_goals([(3.05, 1.0, 0.0)])                        # in the wall
    # and without a static map given, the first map is the static one (as before)
    walled = MotionPlanner(GRID, people(room(), [GOAL[:2]]), params=SMALL)
    with pytest.raises(GoalOccupied):
        walled.set_goals([GOAL])


def test_distances_to_and_from_poses_visitors_stand_on():
    pl = MotionPlanner(GRID, room(), params=SMALL, static=room())
    poses = [(1.0, 1.0, 0.0), GOAL, (1.0, 3.0, 0.0)]
    clear = pl.distances(poses)
    pl.update_map(0, 0, GRID.nx, GRID.ny, people(room(), [GOAL[:2], (1.0, 3.0)]))
    m = pl.distances(poses)
    assert np.all(np.isfinite(m)) and np.all(np.diag(m) == 0.0)    # was inf in rows and columns 1 and 2
    # the cost through the free cells next to them: a little more than on clear floor, never less
    off = ~np.eye(3, dtype=bool)
    assert np.all(m[off] >= clear[off] - 2 * SMALL.near_field)
    assert np.all(m[off] <= clear[off] + 2 * SMALL.near_field + 1.0)
    # a pose inside the static wall is still unreachable
    w = pl.distances([(1.0, 1.0, 0.0), (3.05, 1.0, 0.0)])
    assert math.isinf(w[0, 1]) and math.isinf(w[1, 0])


def test_distances_from_a_robot_enclosed_by_people():
    pl = MotionPlanner(GRID, room(), params=SMALL, static=room())
    poses = [(1.5, 1.5, 0.0), GOAL]
    clear = pl.distances(poses)
    xs, ys = GRID.cell_centers()
    ring = room()
    d = np.hypot(xs - 1.5, ys - 1.5)
    ring[(d >= 0.42) & (d <= 0.58)] = 1.0                         # escorts all round it
    pl.update_map(0, 0, GRID.nx, GRID.ny, ring)
    m = pl.distances(poses)
    assert np.isfinite(m[0, 1]) and clear[0, 1] <= m[0, 1] <= clear[0, 1] + SMALL.near_field
