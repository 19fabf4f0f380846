"""The task planner's distances from searches stopped once the queried poses are final (§4.3): the very values
of the whole search (bit for bit), and fewer cells settled."""

from __future__ import annotations

import numpy as np

from services.plan.core import MotionPlanner, PlannerParams, ValueFunction
from shared.geometry import GridSpec

GRID = GridSpec(0.0, 0.0, 0.1, 90, 70)
PARAMS = PlannerParams(robot_radius=0.15, clearance=0.3)


def cluttered(seed: int) -> np.ndarray:
    """Walls round the edge, a wall with a door, blobs of every probability (costs of every size, ties)."""
    rng = np.random.default_rng(seed)
    occ = np.zeros(GRID.shape, dtype=np.float32)
    occ[[0, -1], :] = 1.0
    occ[:, [0, -1]] = 1.0
    occ[:, 45] = 1.0
    occ[30:38, 45] = 0.0
    for _ in range(25):
        x, y = rng.integers(2, 88), rng.integers(2, 68)
        occ[y:y + rng.integers(1, 5), x:x + rng.integers(1, 5)] = rng.choice([0.3, 0.55, 0.8, 1.0])
    occ[60:69, 80:89] = 1.0
    occ[62:67, 82:87] = 0.0                      # a closed room: unreachable poses
    return occ


def test_partial_searches_give_the_whole_searchs_values_bit_for_bit():
    for seed in range(4):
        pl = MotionPlanner(GRID, cluttered(seed), params=PARAMS)
        rng = np.random.default_rng(100 + seed)
        poses = [(float(x), float(y), 0.0) for x, y in rng.uniform([0.3, 0.3], [8.7, 6.7], (12, 2))]
        poses += [(8.45, 6.45, 0.0), (4.55, 3.0, 0.0), (1.0, 1.0, 0.0), (1.02, 1.01, 0.0)]   # closed room, wall, twins
        m = pl.distances(poses)
        cm = pl.costmap
        for j, (x, y, _) in enumerate(poses):
            jx, jy = GRID.world_to_cell(x, y)
            if not cm.passable[jy, jx]:
                assert np.isinf(m[:, j]).all()
                continue
            vf = ValueFunction(cm, [(jx, jy)])
            vf.iterate()
            for i, (px, py, _) in enumerate(poses):
                ix, iy = GRID.world_to_cell(px, py)
                assert m[i, j] == vf.V[iy, ix] or (np.isinf(m[i, j]) and np.isinf(vf.V[iy, ix])), (seed, i, j)
        assert np.isinf(m[:, 12]).sum() >= len(poses) - 1 and np.isinf(m[12]).sum() >= len(poses) - 1


def test_partial_searches_settle_fewer_cells_and_a_wider_query_searches_again():
    pl = MotionPlanner(GRID, cluttered(7), params=PARAMS)
    near = [(2.0, 2.0, 0.0), (2.3, 2.2, 0.0)]
    cm = pl.costmap
    jx, jy = GRID.world_to_cell(2.3, 2.2)
    vf = ValueFunction(cm, [(jx, jy)])
    vf.iterate()
    whole = vf.stats.touched
    part = ValueFunction(cm, [(jx, jy)])
    V = part.values_at([GRID.world_to_cell(x, y) for x, y, _ in near])
    assert part.stats.touched < whole / 10 and np.isnan(V).sum() > 0.5 * V.size
    m = pl.distances(near)
    n = pl.distance_computed
    assert np.array_equal(pl.distances(near), m) and pl.distance_computed == n        # kept
    far = near + [(8.0, 5.0, 0.0)]
    m2 = pl.distances(far)                          # the kept partial values do not reach (8, 5): searched again
    assert pl.distance_computed == n + 3 and np.array_equal(m2[:2, :2], m)
