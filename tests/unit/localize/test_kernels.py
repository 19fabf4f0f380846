"""Each numba kernel of localize against a slow, obvious reference, on edge cases."""

from __future__ import annotations

import math
from collections import deque

import numpy as np
import pytest

from services.localize import kernels


def _march(solid, ox, oy, res, x, y, a, max_range, step=1e-4):
    """Reference ray: walk in tiny steps until the point lies in a solid cell, then on until it leaves that
    cell; the hit is the middle of the two."""
    ny, nx = solid.shape
    dx, dy = math.cos(a), math.sin(a)
    t = 0.0

    def cell(t):
        return math.floor((x + t * dx - ox) / res), math.floor((y + t * dy - oy) / res)

    while t < max_range:
        ix, iy = cell(t)
        if not (0 <= ix < nx and 0 <= iy < ny):
            return max_range
        if solid[iy, ix]:
            t_in = t
            while cell(t) == (ix, iy):
                t += step
            return min(0.5 * (t_in + t), max_range)
        t += step
    return max_range


@pytest.fixture
def box_map():
    rng = np.random.default_rng(7)
    solid = np.zeros((40, 50), dtype=bool)
    solid[0, :] = solid[-1, :] = True
    solid[:, 0] = solid[:, -1] = True
    solid[rng.integers(1, 39, 30), rng.integers(1, 49, 30)] = True      # scattered posts
    return solid


def test_raytrace_matches_marching_reference(box_map):
    res, ox, oy = 0.1, -1.0, 2.0
    rng = np.random.default_rng(1)
    free = np.argwhere(~box_map)
    pick = free[rng.choice(len(free), 25, replace=False)]
    px = ox + (pick[:, 1] + rng.uniform(0.05, 0.95, 25)) * res
    py = oy + (pick[:, 0] + rng.uniform(0.05, 0.95, 25)) * res
    # axis-aligned, diagonal and arbitrary directions
    angles = np.concatenate([[0.0, math.pi / 2, math.pi, -math.pi / 2, math.pi / 4, -3 * math.pi / 4],
                             rng.uniform(-math.pi, math.pi, 10)])
    out = np.zeros((25, len(angles)), dtype=np.uint16)
    kernels.raytrace_table(box_map, ox, oy, res, px, py, angles, 3.0, 0.0, out)
    for c in range(25):
        for d, a in enumerate(angles):
            ref = _march(box_map, ox, oy, res, px[c], py[c], a, 3.0)
            assert abs(out[c, d] / 100.0 - ref) <= 0.006, (c, d, out[c, d], ref)


def test_raytrace_edge_cases():
    solid = np.zeros((10, 10), dtype=bool)
    solid[5, 5] = True
    out = np.zeros((3, 2), dtype=np.uint16)
    px = np.array([0.55, 0.25, 50.0])          # inside the solid cell, in the open, off the grid
    py = np.array([0.55, 0.55, 50.0])
    kernels.raytrace_table(solid, 0.0, 0.0, 0.1, px, py, np.array([0.0, math.pi]), 2.0, 0.0, out)
    assert out[0].tolist() == [0, 0]                        # starting in a solid: distance 0
    assert out[1, 0] == 30                                  # 0.25 -> the middle of the cell [0.5, 0.6)
    assert out[1, 1] == 200                                 # nothing within range: max range
    assert out[2].tolist() == [200, 200]
    # a mounting offset (sonar on the rim) is subtracted and never goes below 0
    kernels.raytrace_table(solid, 0.0, 0.0, 0.1, px, py, np.array([0.0, math.pi]), 2.0, 0.35, out)
    assert out[1, 0] == 0 and out[1, 1] == 200


def test_cone_min_is_a_circular_minimum_filter():
    rng = np.random.default_rng(2)
    t = rng.integers(0, 1000, (4, 36)).astype(np.uint16)
    out = np.empty_like(t)
    kernels.cone_min(t, 2, np.uint16(1000), out)
    ref = np.min(np.stack([np.roll(t, k, axis=1) for k in range(-2, 3)]), axis=0)
    assert np.array_equal(out, ref)


def test_clearance_and_flood_fill():
    solid = np.zeros((20, 20), dtype=bool)
    solid[10, :] = True                                     # a wall splits the map in two
    xs, ys = np.meshgrid((np.arange(20) + 0.5) * 0.1, (np.arange(20) + 0.5) * 0.1)
    ok = np.zeros(400, dtype=bool)
    kernels.clearance_ok(solid, 0.0, 0.0, 0.1, xs.ravel(), ys.ravel(), 0.15, ok)
    ok = ok.reshape(20, 20)
    ref = np.abs(np.arange(20) - 10)[:, None] * 0.1 > 0.15 + 1e-9
    assert np.array_equal(ok, np.broadcast_to(ref, (20, 20)))
    filled = kernels.flood_fill(ok, 3, 2)
    assert filled[:10].sum() == ok[:10].sum() and not filled[10:].any()
    assert not kernels.flood_fill(ok, 0, 10).any()          # a seed inside the wall fills nothing
    # against a breadth-first reference on a random map
    rng = np.random.default_rng(4)
    free = rng.random((15, 17)) > 0.35
    free[7, 8] = True
    seen = np.zeros_like(free)
    q = deque([(7, 8)])
    seen[7, 8] = True
    while q:
        y, x = q.popleft()
        for dy, dx in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            a, b = y + dy, x + dx
            if 0 <= a < 15 and 0 <= b < 17 and free[a, b] and not seen[a, b]:
                seen[a, b] = True
                q.append((a, b))
    assert np.array_equal(kernels.flood_fill(free, 8, 7), seen)


def _minmod(v, m, p):
    if m is None and p is None:
        return 0.0
    if m is None:
        return p - v
    if p is None:
        return v - m
    a, b = v - m, p - v
    return 0.0 if a * b <= 0 else (a if abs(a) < abs(b) else b)


def test_cell_spread_matches_limited_finite_differences():
    rng = np.random.default_rng(3)
    index = np.full((4, 5), -1, dtype=np.int32)
    free = np.array([[1, 1, 1, 0, 1], [1, 1, 1, 1, 1], [0, 1, 1, 1, 0], [1, 1, 0, 1, 1]], dtype=bool)
    index[free] = np.arange(free.sum())
    iy, ix = np.nonzero(free)
    nd = 12
    table = rng.integers(0, 1000, (free.sum(), nd)).astype(np.uint16)
    table[3] = np.arange(nd) * 10 + 100                    # a smooth ramp over the directions
    out = np.zeros(table.shape, dtype=np.float32)
    kernels.cell_spread(table, index, ix.astype(np.int64), iy.astype(np.int64), 2.0, out)
    t = table.astype(np.float64)

    def at(x, y):
        return int(index[y, x]) if 0 <= x < 5 and 0 <= y < 4 and index[y, x] >= 0 else None

    for c in range(free.sum()):
        xm, xp, ym, yp = at(ix[c] - 1, iy[c]), at(ix[c] + 1, iy[c]), at(ix[c], iy[c] - 1), at(ix[c], iy[c] + 1)
        for d in range(nd):
            v = t[c, d]
            gx = _minmod(v, None if xm is None else t[xm, d], None if xp is None else t[xp, d])
            gy = _minmod(v, None if ym is None else t[ym, d], None if yp is None else t[yp, d])
            gt = 2.0 * _minmod(v, t[c, (d - 1) % nd], t[c, (d + 1) % nd])
            assert out[c, d] == pytest.approx(math.sqrt((gx * gx + gy * gy + gt * gt) / 12), rel=1e-5)
    # a jump on one side only is no slope: cell 1's right neighbour sees 10 m, its left one the same wall
    step = np.zeros((1, 3), dtype=np.int32)
    step[0] = [0, 1, 2]
    flat = np.array([[50], [50], [1000]], dtype=np.uint16)
    o = np.zeros((3, 1), dtype=np.float32)
    kernels.cell_spread(flat, step, np.arange(3, dtype=np.int64), np.zeros(3, dtype=np.int64), 2.0, o)
    assert o[1, 0] == 0.0 and o[2, 0] == pytest.approx(950 / math.sqrt(12))


def _tables(rng, n_free=7, n_dirs=24, n_theta=6, nz=30, nb=9):
    dist = rng.integers(0, nz, (n_free, n_dirs)).astype(np.uint16)
    dir_idx = rng.integers(0, n_dirs, (n_theta, nb)).astype(np.int32)
    zb = rng.integers(0, nz, nb).astype(np.int32)
    logp = np.log(rng.uniform(0.01, 1.0, (nz, nz))).astype(np.float32)
    return dist, dir_idx, zb, logp


@pytest.mark.parametrize("n_states", [0, 1, 13, kernels.PARALLEL_MIN + 7])
def test_scan_loglik_matches_numpy(n_states):
    rng = np.random.default_rng(n_states)
    dist, dir_idx, zb, logp = _tables(rng)
    n_theta = dir_idx.shape[0]
    states = rng.integers(0, dist.shape[0] * n_theta, n_states).astype(np.int64)
    beams = np.array([0, 2, 3, 8], dtype=np.int64)
    out = np.empty(n_states)
    kernels.scan_loglik(states, n_theta, dist, dir_idx, zb, beams, logp, out)
    c, k = np.divmod(states, n_theta)
    ref = np.zeros(n_states)
    for i in beams:
        ref += logp[zb[i], dist[c, dir_idx[k, i]]]
    assert np.allclose(out, ref, rtol=1e-6, atol=1e-5)


@pytest.mark.parametrize("n_states", [1, 50, kernels.PARALLEL_MIN + 3])
def test_beam_stats_matches_numpy(n_states):
    rng = np.random.default_rng(10 + n_states)
    dist, dir_idx, zb, _ = _tables(rng)
    n_theta = dir_idx.shape[0]
    nz = 30
    stats = rng.uniform(0.01, 1.0, (nz, nz, 4)).astype(np.float32)
    stats[..., 1] = np.log(stats[..., 0])
    states = rng.integers(0, dist.shape[0] * n_theta, n_states).astype(np.int64)
    p = rng.random(n_states)
    if n_states > 1:
        p[0] = 0.0                                          # a state without mass contributes nothing
    p /= p.sum()
    acc = kernels.beam_stats(states, p, n_theta, dist, dir_idx, zb, stats, 4).sum(axis=0)
    c, k = np.divmod(states, n_theta)
    for i in range(len(zb)):
        e = stats[zb[i], dist[c, dir_idx[k, i]]].astype(np.float64)
        q = p * e[:, 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            b = np.where(p > 0, q * (np.log(np.where(p > 0, p, 1)) + e[:, 1]), 0.0)
        ref = [q.sum(), b.sum(), (p * e[:, 2]).sum(), (p * e[:, 3]).sum()]
        assert np.allclose(acc[i], ref, rtol=1e-5, atol=1e-9)
    # a subset of the beams, by index: each row is that beam's row of the full statistics
    sub = np.array([len(zb) - 1, 0, 3], dtype=np.int64)
    part = kernels.beam_stats(states, p, n_theta, dist, dir_idx, zb, stats, 4, sub).sum(axis=0)
    assert np.allclose(part, acc[sub], rtol=1e-12, atol=1e-15)


def _deposit_reference(states, mass, off, n_theta, cell_x, cell_y, index, ox, oy, res, th0, dth, tx, ty, trans,
                       rot, nt, wt, nl, wl, nr, wr):
    """Each node's mass to the one state containing it, with its first moment about that state's centre."""
    ny, nx = index.shape
    out: dict[int, list[float]] = {}
    lost = 0.0
    phi = math.atan2(ty, tx)
    for s, m, o in zip(states, mass, off, strict=True):
        c, k = divmod(int(s), n_theta)
        th = th0 + (k + 0.5) * dth + o[2]
        for er, w_r in zip(nr, wr, strict=True):
            for et, w_t in zip(nt, wt, strict=True):
                for el, w_l in zip(nl, wl, strict=True):
                    w = m * w_r * w_t * w_l
                    h = th + phi + er / 2
                    x = cell_x[c] + o[0] + (trans + et) * math.cos(h) - el * math.sin(h)
                    y = cell_y[c] + o[1] + (trans + et) * math.sin(h) + el * math.cos(h)
                    t = th + rot + er
                    jx, jy, kt = math.floor((x - ox) / res), math.floor((y - oy) / res), math.floor((t - th0) / dth)
                    if not (0 <= jx < nx and 0 <= jy < ny) or index[jy, jx] < 0:
                        lost += w
                        continue
                    d = int(index[jy, jx]) * n_theta + kt % n_theta
                    dt = (t - (th0 + (kt + 0.5) * dth) + math.pi) % (2 * math.pi) - math.pi
                    acc = out.setdefault(d, [0.0, 0.0, 0.0, 0.0])
                    for q, v in enumerate((1.0, x - (ox + (jx + 0.5) * res), y - (oy + (jy + 0.5) * res), dt)):
                        acc[q] += w * v
    return out, lost


@pytest.mark.parametrize("motion", [(0.0, 0.0, 0.0, 1.0, 0.0), (0.07, 0.31, -0.2, 0.6, 0.8),
                                    (0.5, 1.9, 1.1, -1.0, 0.0)])
def test_motion_deposit_matches_reference(motion):
    trans, rot, sig, tx, ty = motion
    rng = np.random.default_rng(5)
    index = np.full((6, 7), -1, dtype=np.int32)
    free = rng.random((6, 7)) > 0.2                         # some cells are solid: their mass is lost
    index[free] = np.arange(free.sum())
    iy, ix = np.nonzero(free)
    res, ox, oy, n_theta = 0.15, 1.0, -2.0, 8
    dth = 2 * math.pi / n_theta
    cx, cy = ox + (ix + 0.5) * res, oy + (iy + 0.5) * res
    n_states = free.sum() * n_theta
    states = rng.choice(n_states, 12, replace=False).astype(np.int64)
    mass = rng.random(12)
    off = (rng.random((12, 3)) - 0.5) * np.array([res, res, dth])
    nt, wt = np.array([-0.02, 0.0, 0.03]), np.array([0.2, 0.5, 0.3])
    nl, wl = np.array([0.0, abs(sig) * 0.1]), np.array([0.6, 0.4])
    nr, wr = np.array([-0.1, 0.05]), np.array([0.5, 0.5])
    acc = np.zeros(n_states)
    mom = np.zeros((n_states, 3))
    mark = np.zeros(n_states, dtype=bool)
    touched = np.empty(n_states, dtype=np.int64)
    n, lost = kernels.motion_deposit(states, mass, off, n_theta, cx, cy, index, ox, oy, res, -math.pi, dth, tx, ty,
                                     trans, rot, nt, wt, nl, wl, nr, wr, acc, mom, mark, touched)
    got, got_off = np.empty(n), np.empty((n, 3))
    kernels.gather_moments(touched[:n].copy(), acc, mom, mark, got, got_off)
    ref, ref_lost = _deposit_reference(states, mass, off, n_theta, cx, cy, index, ox, oy, res, -math.pi, dth, tx,
                                       ty, trans, rot, nt, wt, nl, wl, nr, wr)
    assert sorted(touched[:n].tolist()) == sorted(ref)
    assert np.allclose([ref[d][0] for d in touched[:n]], got)
    assert np.allclose([np.array(ref[d][1:]) / ref[d][0] for d in touched[:n]], got_off)
    assert (np.abs(got_off) <= np.array([res, res, dth]) / 2 + 1e-12).all()   # centroids inside their cells
    assert lost == pytest.approx(ref_lost)
    assert got.sum() + lost == pytest.approx(mass.sum())   # mass is conserved, moved or lost
    assert not acc.any() and not mom.any() and not mark.any()   # scratch arrays are left clean
    # the part that does not move goes back where it was, with its centroid
    n2 = kernels.deposit_in_place(states, mass, off, acc, mom, mark, touched, 0)
    back, back_off = np.empty(n2), np.empty((n2, 3))
    kernels.gather_moments(touched[:n2].copy(), acc, mom, mark, back, back_off)
    assert np.allclose(back, mass) and np.allclose(back_off, off) and touched[:n2].tolist() == states.tolist()


def test_normal_cdf():
    x = np.array([-np.inf, -1.0, 0.0, 1.96, np.inf])
    assert np.allclose(kernels.normal_cdf(x), [0.0, 0.15865525, 0.5, 0.9750021, 1.0])


def test_best_headings_matches_numpy():
    rng = np.random.default_rng(11)
    n_free, n_theta, n_dirs, n_bins = 40, 36, 144, 30
    dist = rng.integers(0, n_bins, (n_free, n_dirs)).astype(np.uint16)
    logp = np.log(rng.uniform(0.01, 1.0, (n_bins + 1, n_bins))).astype(np.float32)
    offsets = rng.integers(0, n_dirs, 50).astype(np.int64)
    zbins = rng.integers(0, n_bins + 1, 50).astype(np.int64)
    beams = np.arange(0, 50, 4, dtype=np.int64)
    cells = rng.integers(0, n_free, 25).astype(np.int64)
    out = np.empty(len(cells), dtype=np.int64)
    step = n_dirs // n_theta
    kernels.best_headings(cells, n_theta, dist, offsets, step, zbins, beams, logp, out)
    k = np.arange(n_theta)
    ll = np.array([[sum(float(logp[zbins[i], dist[c, (offsets[i] + kk * step) % n_dirs]]) for i in beams) for kk in k]
                   for c in cells])
    assert np.array_equal(out, cells * n_theta + np.argmax(ll, axis=1))
    dir_idx = ((offsets[None, :] + step * k[:, None]) % n_dirs).astype(np.int64)
    out2 = np.empty(len(cells), dtype=np.int64)
    kernels.best_headings_idx(cells, n_theta, dist, dir_idx, zbins, beams, logp, out2)
    assert np.array_equal(out2, out)


def _field_ref(field, ox, oy, res, x, y):
    """Bilinear interpolation between the four surrounding cell centres, and its finite-difference gradient."""
    def val(px, py):
        u, v = (px - ox) / res - 0.5, (py - oy) / res - 0.5
        i, j = math.floor(u), math.floor(v)
        if not (0 <= i < field.shape[1] - 1 and 0 <= j < field.shape[0] - 1):
            return math.nan
        fu, fv = u - i, v - j
        return float(field[j, i] * (1 - fu) * (1 - fv) + field[j, i + 1] * fu * (1 - fv)
                     + field[j + 1, i] * (1 - fu) * fv + field[j + 1, i + 1] * fu * fv)
    h = 1e-7
    return val(x, y), (val(x + h, y) - val(x - h, y)) / (2 * h), (val(x, y + h) - val(x, y - h)) / (2 * h)


def _scan_match_ref(field, ox, oy, res, lx, ly, pose, huber, cutoff, iters):
    """Plain numpy Gauss-Newton (IRLS, Huber weights, Levenberg damping) of the endpoints onto the field."""
    p = np.array(pose, dtype=np.float64)
    inl, cost = 0, math.nan
    for it in range(iters + 1):
        c, s = math.cos(p[2]), math.sin(p[2])
        jac, res_, wts = [], [], []
        for a, b in zip(lx, ly, strict=True):
            d, gx, gy = _field_ref(field, ox, oy, res, p[0] + c * a - s * b, p[1] + s * a + c * b)
            if not d <= cutoff:
                continue
            jac.append([gx, gy, gx * (-s * a - c * b) + gy * (c * a - s * b)])
            res_.append(d)
            wts.append(1.0 if d <= huber else huber / d)
        inl = len(res_)
        cost = float(np.mean(res_)) if inl else math.nan
        if it == iters or inl < 3:
            break
        jm, w, r = np.array(jac), np.array(wts), np.array(res_)
        hm = (jm * w[:, None]).T @ jm
        hm += (1e-3 * np.trace(hm) / 3 + 1e-12) * np.eye(3)
        step = np.linalg.solve(hm, -(jm * w[:, None]).T @ r)
        p += step
        if abs(step[0]) + abs(step[1]) < 1e-5 and abs(step[2]) < 1e-5:
            c, s = math.cos(p[2]), math.sin(p[2])
            ds = [_field_ref(field, ox, oy, res, p[0] + c * a - s * b, p[1] + s * a + c * b)[0]
                  for a, b in zip(lx, ly, strict=True)]
            ds = [d for d in ds if d <= cutoff]
            inl, cost = len(ds), float(np.mean(ds)) if ds else math.nan
            break
    return p, cost, inl


def _room_field():
    """A 5 cm room with an inner wall and a post: its solids and the distance to them (a scan-match field)."""
    from services.localize.people import solid_clearance_grid
    solid = np.zeros((80, 100), dtype=bool)
    solid[2, 2:98] = solid[77, 2:98] = True
    solid[2:78, 2] = solid[2:78, 97] = True
    solid[30:60, 60] = True
    solid[20:23, 25:28] = True
    return solid, solid_clearance_grid(solid, 0.05, 0.5)


def test_field_at_matches_bilinear_reference():
    _, fld = _room_field()
    rng = np.random.default_rng(3)
    for x, y in rng.uniform(-0.1, 5.1, (200, 2)):
        got = kernels.field_at(fld, 0.0, 0.0, 0.05, x, y)
        want = _field_ref(fld, 0.0, 0.0, 0.05, x, y)
        if math.isnan(want[0]):
            assert math.isnan(got[0])
            continue
        assert got[0] == pytest.approx(want[0], abs=1e-6)
        # away from the kinks between cells the analytic gradient is the finite difference's
        assert got[1] == pytest.approx(want[1], abs=1e-3) or abs(((x / 0.05) - 0.5) % 1) < 1e-3
        assert got[2] == pytest.approx(want[2], abs=1e-3) or abs(((y / 0.05) - 0.5) % 1) < 1e-3


def test_scan_match_matches_numpy_and_finds_the_pose():
    """Endpoints at solid cell centres seen from a known pose: from 3-4 cm and 1.5 deg off, the match returns
    to that pose (the field is 0 exactly there), as the numpy reference does, step for step."""
    solid, fld = _room_field()
    iy, ix = np.nonzero(solid)
    wx, wy = (ix + 0.5) * 0.05, (iy + 0.5) * 0.05
    truth = np.array([2.013, 1.987, 0.3])
    rng = np.random.default_rng(5)
    pick = rng.choice(len(wx), 150, replace=False)
    c, s = math.cos(truth[2]), math.sin(truth[2])
    dx, dy = wx[pick] - truth[0], wy[pick] - truth[1]
    lx, ly = c * dx + s * dy, -s * dx + c * dy
    # a few endpoints on nothing the map holds (a person): left out by the cutoff
    lx = np.concatenate([lx, [0.45, 0.5, 0.55]])
    ly = np.concatenate([ly, [0.1, 0.0, -0.1]])
    for start in ([2.05, 1.96, 0.3 + math.radians(1.5)], [1.98, 2.01, 0.3 - math.radians(1.0)]):
        out = np.empty(5)
        kernels.scan_match(fld, 0.0, 0.0, 0.05, lx, ly, *start, 0.05, 0.3, 30, out)
        ref, cost, inl = _scan_match_ref(fld, 0.0, 0.0, 0.05, lx, ly, start, 0.05, 0.3, 30)
        np.testing.assert_allclose(out[:3], ref, atol=1e-7)
        assert out[3] == pytest.approx(cost, abs=1e-7) and out[4] == inl
        np.testing.assert_allclose(out[:3], truth, atol=2e-3)
        assert inl == 150 and out[3] < 2e-3


def test_direction_index_rows_shift_exactly_for_beams_on_ties():
    """A laser's 0.5° beams fall half-way between a 1° table's directions: every heading's row is still
    heading 0's shifted by its cells, so the kernels' strided walk (uniform_offsets) applies, and each entry
    is one of the two directions nearest to heading plus beam."""
    from services.localize.state_space import THETA0, direction_index, state_grid_over
    from shared.geometry import GridSpec
    grid = GridSpec.covering(0.0, 0.0, 1.0, 1.0, 0.5)
    sg = state_grid_over(grid, 180, np.ones(grid.shape, dtype=bool))
    angles = -math.pi / 2 + np.arange(361) * (math.pi / 360)        # a SICK's 361 beams over 180°
    d = direction_index(sg, 360, angles)
    uni = kernels.uniform_offsets(d, 360)
    assert uni is not None and uni[1] == 2
    exact = (sg.theta(np.arange(180))[:, None] + angles[None, :] - THETA0) / (2 * math.pi / 360) - 0.5
    assert np.all(np.abs(((d - exact + 180) % 360) - 180) <= 0.5 + 1e-9)
