"""shared.gridmaps: the one clearance transform and the one grid ray caster against slow references."""

import math

import numpy as np
import pytest

from shared import gridmaps


def brute_clearance(occ: np.ndarray, res: float, cap: float, to_square: bool) -> np.ndarray:
    ys, xs = np.nonzero(occ)
    gy, gx = np.mgrid[0:occ.shape[0], 0:occ.shape[1]]
    if not len(xs):
        return np.full(occ.shape, cap)
    dx, dy = np.abs(gx[..., None] - xs), np.abs(gy[..., None] - ys)
    if to_square:
        dx, dy = np.maximum(dx - 0.5, 0.0), np.maximum(dy - 0.5, 0.0)
    return np.minimum(np.sqrt((dx * dx + dy * dy).min(axis=-1)) * res, cap)


@pytest.mark.parametrize("to_square", [True, False])
@pytest.mark.parametrize("seed,shape,density", [(0, (17, 23), 0.05), (1, (9, 9), 0.0), (2, (12, 7), 1.0),
                                                (3, (1, 15), 0.2), (4, (30, 30), 0.01)])
def test_clearance_matches_brute_force_both_ways(seed, shape, density, to_square):
    occ = np.random.default_rng(seed).random(shape) < density
    res, cap = 0.1, 0.45
    out = np.empty(shape)
    gridmaps.clearance_window(occ, 0, 0, shape[1] - 1, shape[0] - 1, 6, res, cap, out, to_square)
    np.testing.assert_allclose(out, brute_clearance(occ, res, cap, to_square), atol=1e-12)
    tiles = np.zeros(shape)
    done = np.zeros((-(-shape[0] // 4), -(-shape[1] // 4)), dtype=np.bool_)
    n = gridmaps.clearance_tiles(occ, np.ones(done.shape, dtype=np.bool_), done, 4, 6, res, cap, tiles, to_square)
    assert n == done.size and done.all()
    np.testing.assert_array_equal(tiles, out)


def march(occ, ox, oy, res, x, y, a, max_range, step=1e-4):
    """The first sample (every `step` m) in an occupied cell or off the grid, or max_range."""
    ny, nx = occ.shape
    for t in np.arange(0.0, max_range, step):
        ix, iy = math.floor((x + t * math.cos(a) - ox) / res), math.floor((y + t * math.sin(a) - oy) / res)
        if not (0 <= ix < nx and 0 <= iy < ny) or occ[iy, ix]:
            return t
    return max_range


def test_first_occupied_matches_marching_with_and_without_jumps():
    rng = np.random.default_rng(3)
    occ = rng.random((30, 40)) < 0.03
    occ[12:15, 20:24] = True
    res, ox, oy = 0.1, -1.0, 2.0
    clear = np.empty(occ.shape)
    gridmaps.clearance_window(occ, 0, 0, 39, 29, 30, res, 3.0, clear, False)
    for _ in range(60):
        x, y, a = rng.uniform(ox, ox + 4), rng.uniform(oy, oy + 3), rng.uniform(-math.pi, math.pi)
        ref = march(occ, ox, oy, res, x, y, a, 2.0)
        for field in (gridmaps.NO_CLEAR, clear):
            what, t_in, t_out = gridmaps.first_occupied(occ, ox, oy, res, x, y, math.cos(a), math.sin(a), 2.0, field)
            if what == gridmaps.INSIDE:
                assert ref == 0.0 and t_in == 0.0
            elif what == gridmaps.NONE:
                assert ref == 2.0 and t_in == 2.0
            else:
                assert what in (gridmaps.HIT, gridmaps.LEFT_GRID)
                assert ref - 1e-4 - 1e-9 <= t_in <= ref + 1e-9
                assert t_out >= t_in


def test_first_occupied_edge_cases():
    occ = np.zeros((10, 10), dtype=bool)
    occ[5, 5] = True
    f = gridmaps.first_occupied
    assert f(occ, 0.0, 0.0, 0.1, 0.55, 0.55, 1.0, 0.0, 5.0, gridmaps.NO_CLEAR)[0] == gridmaps.INSIDE
    assert f(occ, 0.0, 0.0, 0.1, -0.5, 0.5, 1.0, 0.0, 5.0, gridmaps.NO_CLEAR)[0] == gridmaps.OUTSIDE
    what, t_in, t_out = f(occ, 0.0, 0.0, 0.1, 0.05, 0.55, 1.0, 0.0, 5.0, gridmaps.NO_CLEAR)
    assert what == gridmaps.HIT and t_in == pytest.approx(0.45) and t_out == pytest.approx(0.55)
    what, t_in, _ = f(occ, 0.0, 0.0, 0.1, 0.05, 0.05, 1.0, 0.0, 5.0, gridmaps.NO_CLEAR)
    assert what == gridmaps.LEFT_GRID and t_in == pytest.approx(0.95)
    assert f(occ, 0.0, 0.0, 0.1, 0.05, 0.05, 1.0, 0.0, 0.3, gridmaps.NO_CLEAR)[:2] == (gridmaps.NONE, 0.3)
