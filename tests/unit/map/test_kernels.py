"""The map's numba kernels against slow, obvious pure-Python references (STUMPY style)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.map import kernels
from services.map.kernels import FREE, OCCUPIED, PEOPLE

# ------------------------------------------------------------------------------------------------
# References


def ref_cells_on_segment(gx: float, gy: float, ex: float, ey: float) -> list[tuple[int, int]]:
    """Cells (grid units) a segment passes through, in order: split it at every grid line it
    crosses and take the cell of each piece's midpoint."""
    ts = {0.0, 1.0}
    dx, dy = ex - gx, ey - gy
    for a, d in ((gx, dx), (gy, dy)):
        if d != 0.0:
            lo, hi = sorted((a, a + d))
            for line in range(math.ceil(lo), math.floor(hi) + 1):
                t = (line - a) / d
                if 0.0 < t < 1.0:
                    ts.add(t)
    ts_sorted = sorted(ts)
    cells = []
    for t0, t1 in zip(ts_sorted[:-1], ts_sorted[1:], strict=True):
        tm = 0.5 * (t0 + t1)
        c = (math.floor(gx + tm * dx), math.floor(gy + tm * dy))
        if not cells or cells[-1] != c:
            cells.append(c)
    if not cells:
        cells.append((math.floor(gx), math.floor(gy)))
    return cells


def ref_laser_evidence(ox, oy, theta, ranges, angle_min, angle_inc, range_min, range_max, r_limit, people,
                       gx0, gy0, res, nx, ny) -> dict[tuple[int, int], int]:
    """{(ix, iy): kind} of one scan: per beam, cells before the end free, the end cell by its reading."""
    out: dict[tuple[int, int], int] = {}
    gx, gy = (ox - gx0) / res, (oy - gy0) / res
    for i, z in enumerate(ranges):
        if math.isnan(z) or z < range_min:
            continue
        hit = z < range_max and z <= r_limit
        d = min(z, r_limit, range_max)
        a = theta + angle_min + i * angle_inc
        ex, ey = gx + d * math.cos(a) / res, gy + d * math.sin(a) / res
        cells = ref_cells_on_segment(gx, gy, ex, ey)
        end = (math.floor(ex), math.floor(ey))
        kinds = [FREE] * len(cells)
        if cells[-1] != end:          # the end lies exactly on a grid line: its cell is the next one
            cells.append(end)
            kinds.append(FREE)
        if hit:
            kinds[-1] = PEOPLE if people[i] else OCCUPIED
        for (cx, cy), k in zip(cells, kinds, strict=True):
            if 0 <= cx < nx and 0 <= cy < ny:
                out[(cx, cy)] = max(out.get((cx, cy), 0), k)
    return out


def run_kernel(ox, oy, theta, ranges, angle_min, angle_inc, range_min, range_max, r_limit, people,
               gx0=0.0, gy0=0.0, res=0.15, nx=60, ny=50, stamp=None, slot=None, scan_id=1):
    r = np.asarray(ranges, dtype=np.float64)
    ppl = np.asarray(people, dtype=np.bool_)
    stamp = np.zeros((ny, nx), np.int32) if stamp is None else stamp
    slot = np.zeros((ny, nx), np.int32) if slot is None else slot
    cap = max(1, len(r) * (2 * int(math.ceil(r_limit / res)) + 4))
    ix, iy, kind = np.empty(cap, np.int64), np.empty(cap, np.int64), np.empty(cap, np.int8)
    n = kernels.laser_evidence(ox, oy, theta, r, angle_min, angle_inc, range_min, range_max, r_limit, ppl,
                               gx0, gy0, res, nx, ny, stamp, slot, scan_id, ix, iy, kind)
    got = {(int(ix[k]), int(iy[k])): int(kind[k]) for k in range(n)}
    assert len(got) == n, "every cell is listed once per scan"
    return got


# ------------------------------------------------------------------------------------------------
# laser_evidence


def test_single_beam_along_a_row_hand_computed():
    # robot at the centre of cell (1, 1) of a 1 m grid, one beam east ending 3 m away in cell (4, 1)
    got = run_kernel(1.5, 1.5, 0.0, [3.0], 0.0, 0.0, 0.0, 10.0, 10.0, [False], res=1.0, nx=10, ny=3)
    assert got == {(1, 1): FREE, (2, 1): FREE, (3, 1): FREE, (4, 1): OCCUPIED}


def test_max_range_beam_clears_without_an_obstacle():
    got = run_kernel(1.5, 1.5, 0.0, [10.0], 0.0, 0.0, 0.0, 10.0, 4.2, [False], res=1.0, nx=10, ny=3)
    # walked only to r_limit = 4.2 (x = 5.7, cell 5), all free
    assert got == {(k, 1): FREE for k in range(1, 6)}


def test_reading_beyond_the_mapping_range_is_not_an_obstacle():
    got = run_kernel(1.5, 1.5, 0.0, [6.0], 0.0, 0.0, 0.0, 10.0, 3.0, [False], res=1.0, nx=10, ny=3)
    assert set(got.values()) == {FREE} and max(c[0] for c in got) == 4


def test_unusable_readings_are_skipped_and_inf_is_no_return():
    got = run_kernel(1.5, 1.5, 0.0, [math.nan, 0.01, math.inf], 0.0, math.pi / 2, 0.05, 10.0, 2.0,
                     [False] * 3, res=1.0, nx=10, ny=10)
    # only beam 2 (pointing west, +inf) counts: free out to 2 m, from (1, 1) to (-0.5 -> cell -1): (1,1), (0,1)
    assert got == {(1, 1): FREE, (0, 1): FREE}


def test_empty_scan_touches_nothing():
    assert run_kernel(1.0, 1.0, 0.0, [], 0.0, 0.01, 0.0, 10.0, 10.0, []) == {}


def test_person_reading_and_priority_within_a_scan():
    # two beams end in the same cell: a normal return wins over a person's; a person's over free
    got = run_kernel(0.5, 0.5, 0.0, [2.0, 2.01], 0.0, 0.001, 0.0, 10.0, 10.0, [True, False], res=1.0, nx=5, ny=2)
    assert got[(2, 0)] == OCCUPIED
    got = run_kernel(0.5, 0.5, 0.0, [2.0], 0.0, 0.0, 0.0, 10.0, 10.0, [True], res=1.0, nx=5, ny=2)
    assert got[(2, 0)] == PEOPLE
    # a beam passing through a cell where another beam ended does not clear it
    got = run_kernel(0.5, 0.5, 0.0, [1.0, 3.0], 0.0, 0.0, 0.0, 10.0, 10.0, [False, False], res=1.0, nx=5, ny=2)
    assert got[(1, 0)] == OCCUPIED and got[(2, 0)] == FREE and got[(3, 0)] == OCCUPIED


def test_robot_on_an_obstacle_and_outside_the_grid():
    # a zero-length reading marks the robot's own cell
    got = run_kernel(2.5, 2.5, 0.0, [0.0], 0.0, 0.0, 0.0, 10.0, 10.0, [False], res=1.0, nx=5, ny=5)
    assert got == {(2, 2): OCCUPIED}
    # from outside the grid, only the cells inside are listed (the beam enters the grid)
    got = run_kernel(-2.5, 0.5, 0.0, [5.0], 0.0, 0.0, 0.0, 10.0, 10.0, [False], res=1.0, nx=3, ny=1)
    assert got == {(0, 0): FREE, (1, 0): FREE, (2, 0): OCCUPIED}
    # a beam that leaves the grid
    got = run_kernel(0.5, 0.5, math.pi, [5.0], 0.0, 0.0, 0.0, 10.0, 10.0, [False], res=1.0, nx=3, ny=1)
    assert got == {(0, 0): FREE}


@pytest.mark.parametrize("seed", range(6))
def test_random_scans_match_the_reference(seed):
    rng = np.random.default_rng(seed)
    n = 90
    ox, oy = rng.uniform(-1.0, 10.0), rng.uniform(-1.0, 8.0)     # sometimes off the grid
    theta = rng.uniform(-math.pi, math.pi)
    ranges = rng.uniform(0.0, 9.0, n)
    ranges[rng.random(n) < 0.1] = 8.0                          # max range
    ranges[rng.random(n) < 0.05] = np.nan
    people = rng.random(n) < 0.2
    args = (ox, oy, theta, ranges, -math.pi, 2 * math.pi / n, 0.05, 8.0, 6.0, people, 0.0, 0.0, 0.15, 60, 50)
    assert run_kernel(*args) == ref_laser_evidence(*args)


def test_scan_ids_separate_scans_on_the_same_scratch_grids():
    stamp, slot = np.zeros((3, 10), np.int32), np.zeros((3, 10), np.int32)
    a = run_kernel(0.5, 1.5, 0.0, [3.0], 0.0, 0.0, 0.0, 10.0, 10.0, [False], res=1.0, nx=10, ny=3,
                   stamp=stamp, slot=slot, scan_id=1)
    b = run_kernel(0.5, 1.5, 0.0, [1.0], 0.0, 0.0, 0.0, 10.0, 10.0, [False], res=1.0, nx=10, ny=3,
                   stamp=stamp, slot=slot, scan_id=2)
    assert a[(1, 1)] == FREE and b == {(0, 1): FREE, (1, 1): OCCUPIED}


# ------------------------------------------------------------------------------------------------
# apply_evidence and kinds_to_evidence


def ref_apply(logodds, iy, ix, dl, cap, l_min, l_max):
    out = logodds.astype(np.float64).copy()
    changed = []
    for y, x, d, c in zip(iy, ix, dl, cap, strict=True):
        old = float(np.float32(out[y, x]))
        new = old + float(d)
        if d > 0:
            new = min(new, max(old, float(c)))
        new = min(max(new, l_min), l_max)
        out[y, x] = np.float32(new)
        if np.float32(new) != np.float32(old):
            changed.append((x, y))
    box = (0, 0, 0, 0) if not changed else (min(c[0] for c in changed), min(c[1] for c in changed),
                                           max(c[0] for c in changed) + 1, max(c[1] for c in changed) + 1)
    return out.astype(np.float32), box


@pytest.mark.parametrize("seed", range(4))
def test_apply_evidence_matches_the_reference(seed):
    rng = np.random.default_rng(seed)
    lo = rng.uniform(-4, 4, (20, 30)).astype(np.float32)
    k = 200
    iy, ix = rng.integers(0, 20, k), rng.integers(0, 30, k)
    dl = rng.uniform(-2, 2, k).astype(np.float32)
    cap = np.where(rng.random(k) < 0.3, np.float32(1.0), np.float32(np.inf)).astype(np.float32)
    want, want_box = ref_apply(lo, iy, ix, dl, cap, -3.0, 3.5)
    got = lo.copy()
    touched = np.zeros(lo.shape, dtype=bool)
    box = kernels.apply_evidence(got, touched, iy, ix, dl, cap, -3.0, 3.5)
    np.testing.assert_allclose(got, want, atol=1e-6)
    assert tuple(box) == want_box
    assert touched.sum() == len(set(zip(iy.tolist(), ix.tolist(), strict=True)))


def test_apply_evidence_caps_and_clamps_hand_computed():
    lo = np.array([[0.0, 2.0, 3.0, -2.9]], dtype=np.float32)
    touched = np.zeros(lo.shape, dtype=bool)
    iy = np.zeros(4, np.int64)
    ix = np.arange(4)
    dl = np.array([1.5, 1.0, 1.0, -1.0], np.float32)
    cap = np.array([1.0, 1.0, np.inf, np.inf], np.float32)
    box = kernels.apply_evidence(lo, touched, iy, ix, dl, cap, -3.0, 3.5)
    # 0 + 1.5 capped at 1; 2 above the cap stays 2; 3 + 1 clamped to 3.5; -2.9 - 1 clamped to -3
    np.testing.assert_allclose(lo, [[1.0, 2.0, 3.5, -3.0]])
    assert tuple(box) == (0, 0, 4, 1) and touched.all()
    none = kernels.apply_evidence(lo, touched, np.zeros(1, np.int64), np.ones(1, np.int64),
                                  np.ones(1, np.float32), np.ones(1, np.float32), -3.0, 3.5)
    assert tuple(none) == (0, 0, 0, 0)


def test_kinds_to_evidence():
    kinds = np.array([FREE, PEOPLE, OCCUPIED], np.int8)
    dl, cap = np.empty(3, np.float32), np.empty(3, np.float32)
    kernels.kinds_to_evidence(kinds, -0.5, 2.0, 3.0, 1.2, dl, cap)
    np.testing.assert_allclose(dl, [-0.5, 2.0, 3.0])
    assert cap[0] == np.inf and cap[1] == pytest.approx(1.2) and cap[2] == np.inf
