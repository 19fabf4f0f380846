"""colli's numba kernels against slow, obvious references (STUMPY style), on hand-made and random cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.colli import kernels
from services.colli.core import _layer
from shared import gridmaps

CAP = 2.5


# ------------------------------------------------------------------------------------------------
# References

def ref_arc_distance(v, w, pts, radii, cap, step=2e-4):
    """Walk the centre along the arc in tiny steps; the first step within r of a point is the contact.

    Rules: no translation (v <= 0) never touches anything; a point already within r blocks at once if
    it lies ahead (x > 0) and is ignored otherwise."""
    if v <= 0:
        return cap
    pts = np.asarray(pts, dtype=float).reshape(-1, 2)
    radii = np.asarray(radii, dtype=float)
    start_in = np.hypot(pts[:, 0], pts[:, 1]) <= radii
    if (start_in & (pts[:, 0] > 0)).any():
        return 0.0
    pts, radii = pts[~start_in], radii[~start_in]
    s = np.arange(0.0, cap + step, step)
    if abs(w) < 1e-12:
        cx, cy = s, np.zeros_like(s)
    else:
        r = v / w
        th = s / r
        cx, cy = r * np.sin(th), r * (1 - np.cos(th))
    if not len(pts):
        return cap
    d = np.hypot(cx[:, None] - pts[None, :, 0], cy[:, None] - pts[None, :, 1])
    hit = (d <= radii[None, :]).any(axis=1)
    return float(s[np.argmax(hit)]) if hit.any() else cap


def sorted_points(pts, radii):
    pts = np.asarray(pts, dtype=float).reshape(-1, 2)
    radii = np.broadcast_to(np.asarray(radii, dtype=float), (len(pts),)).copy()
    pn = np.hypot(pts[:, 0], pts[:, 1]) - radii
    o = np.argsort(pn)
    return (np.ascontiguousarray(pts[o, 0]), np.ascontiguousarray(pts[o, 1]), np.ascontiguousarray(radii[o]),
            np.ascontiguousarray(pn[o]))


def arc(v, w, pts, radii, cap=CAP):
    return kernels.arc_distance(v, w, *sorted_points(pts, radii), cap)


def ref_squared_edt(occ):
    ys, xs = np.nonzero(occ)
    gy, gx = np.mgrid[0:occ.shape[0], 0:occ.shape[1]]
    if not len(xs):
        return np.full(occ.shape, np.inf)
    d2 = (gx[..., None] - xs) ** 2 + (gy[..., None] - ys) ** 2
    return d2.min(axis=-1).astype(float)


def ref_cast(occ, x0, y0, res, ox, oy, a, max_range, step=2e-4):
    """March in tiny steps; the first sample in an occupied cell (or beyond the grid) is the hit."""
    ny, nx = occ.shape
    t = np.arange(0.0, max_range, step)
    fx = (ox + t * math.cos(a) - x0) / res
    fy = (oy + t * math.sin(a) - y0) / res
    out = (fx < 0) | (fy < 0) | (fx >= nx) | (fy >= ny)
    ix = np.clip(np.floor(fx).astype(int), 0, nx - 1)
    iy = np.clip(np.floor(fy).astype(int), 0, ny - 1)
    hit = out | occ[iy, ix]
    return float(t[np.argmax(hit)]) if hit.any() else max_range


def ref_conservative(d, w, p):
    """Eq. 24 literally: the smallest candidate o (a jump of P(X > o)) with P(X > o) < p is the supremum."""
    w = w / w.sum()
    for o in np.unique(d):
        if w[d > o].sum() < p - 1e-12:
            return o
    return d.max()


# ------------------------------------------------------------------------------------------------
# arc_distance

def test_arc_distance_hand_computed():
    # straight ahead: a point 2 m ahead reached when the centre is r short of it
    assert arc(0.5, 0.0, [[2.0, 0.0]], 0.3) == pytest.approx(1.7, abs=1e-12)
    # off the axis by y: x - sqrt(r^2 - y^2)
    assert arc(0.5, 0.0, [[2.0, 0.1]], 0.3) == pytest.approx(2.0 - math.sqrt(0.08), abs=1e-12)
    # a left turn of radius 1 about (0, 1): a point at (1, 1) a quarter turn on; contact acos(1 - r^2/2) earlier
    assert arc(0.5, 0.5, [[1.0, 1.0]], 0.3) == pytest.approx(math.pi / 2 - math.acos(1 - 0.045), abs=1e-12)
    # the same point mirrored for a right turn
    assert arc(0.5, -0.5, [[1.0, -1.0]], 0.3) == pytest.approx(math.pi / 2 - math.acos(1 - 0.045), abs=1e-12)


@pytest.mark.parametrize("v,w,pts,radii", [
    (0.0, 0.5, [[0.1, 0.0]], 0.3),          # turning on the spot: nothing is ever touched
    (0.5, 0.0, [[0.2, 0.0]], 0.3),          # already in contact, ahead: blocked
    (0.5, 0.0, [[-0.2, 0.0]], 0.3),         # in contact behind: may drive off
    (0.5, 0.0, [[-1.0, 0.0]], 0.3),         # behind, not touching
    (0.5, 0.0, [[1.0, 0.35]], 0.3),         # just beside the path
    (0.5, 0.0, [[1.0, 0.3]], 0.3),          # grazing
    (0.5, 0.0, [], 0.3),                    # nothing at all
    (0.5, 0.0, [[5.0, 0.0]], 0.3),          # beyond the cap
    (0.1, 1.0, [[0.0, 0.1]], 0.3),          # tight turn (R < r), point in contact to the side: x = 0
    (0.1, 1.0, [[0.05, 0.45]], 0.3),        # tight turn, point just outside the swept disc
    (0.2, 1.0, [[0.0, 0.2]], 0.15),         # point at the turning circle's centre
    (0.5, 0.5, [[0.0, 2.0]], 0.3),          # on the far side of a full circle
    (0.5, 0.5, [[-0.5, 0.2]], 0.3),         # behind, reached late in the turn
    (0.9, 1e-7, [[2.0, 0.0]], 0.3),         # nearly straight: treated as straight
    (0.5, 0.2, [[1.0, 0.2], [1.5, -0.3], [0.8, 0.9], [2.0, 0.5]], [0.3, 0.2, 0.3, 0.31]),
])
def test_arc_distance_edge_cases_match_reference(v, w, pts, radii):
    pts_a = np.asarray(pts, dtype=float).reshape(-1, 2)
    got = arc(v, w, pts_a, radii)
    ref = ref_arc_distance(v, w, pts_a, np.broadcast_to(np.asarray(radii, float), (len(pts_a),)), CAP)
    assert got == pytest.approx(ref, abs=5e-4)


def test_arc_distance_random_scenes_match_reference():
    rng = np.random.default_rng(7)
    for _ in range(150):
        n = int(rng.integers(0, 12))
        pts = rng.uniform(-3, 3, (n, 2))
        radii = rng.uniform(0.1, 0.4, n)
        v = float(rng.choice([0.0, rng.uniform(0.01, 0.9)], p=[0.1, 0.9]))
        w = float(rng.choice([0.0, rng.uniform(-1.6, 1.6)], p=[0.15, 0.85]))
        got = arc(v, w, pts, radii)
        ref = ref_arc_distance(v, w, pts, radii, CAP)
        assert got == pytest.approx(ref, abs=5e-4), (v, w, pts, radii)


def test_arc_distance_never_exceeds_cap_and_is_monotone_in_points():
    rng = np.random.default_rng(3)
    pts = rng.uniform(-3, 3, (30, 2))
    pts = pts[np.hypot(pts[:, 0], pts[:, 1]) > 0.4]
    for w in np.linspace(-1.5, 1.5, 11):
        full = arc(0.6, w, pts, 0.3)
        part = arc(0.6, w, pts[: len(pts) // 2], 0.3)
        assert 0.0 <= full <= part <= CAP


# ------------------------------------------------------------------------------------------------
# evaluate_grid

def ref_evaluate(vs, ws, pts, radii, tx, ty, has_target, dt, t_react, acc_t, acc_w, v_ref, a, b, g, acc_c):
    dist = np.zeros((len(vs), len(ws)))
    score = np.zeros((len(vs), len(ws)))
    for i, v in enumerate(vs):
        for j, w in enumerate(ws):
            d = ref_arc_distance(v, w, pts, radii, CAP)
            dist[i, j] = d
            t_stop = max(v / acc_t, abs(w) / acc_w)
            if v * t_react + 0.5 * v * t_stop > d + 1e-9:
                score[i, j] = np.nan
                continue
            t = dt + 0.5 * t_stop
            if abs(w) < 1e-9:
                x, y, th = v * t, 0.0, w * t
            else:
                x, y, th = v / w * math.sin(w * t), v / w * (1 - math.cos(w * t)), w * t
            err = math.atan2(ty - y, tx - x) - th
            err = math.atan2(math.sin(err), math.cos(err))
            heading = 1 - abs(err) / math.pi if has_target else 0.0
            v_easy = math.sqrt(2 * acc_c * d)               # beyond a gentle stop, speed counts against
            speed = v if v <= v_easy else v_easy - (v - v_easy)
            score[i, j] = a * heading + b * d / CAP + g * speed / v_ref
    return dist, score


def test_evaluate_grid_matches_reference():
    rng = np.random.default_rng(11)
    pts = rng.uniform(-2.5, 2.5, (25, 2))
    pts = pts[np.hypot(pts[:, 0], pts[:, 1]) > 0.5]
    radii = np.full(len(pts), 0.32)
    vs, ws = np.linspace(0, 0.9, 7), np.linspace(-1.5, 1.5, 9)
    args = (1.5, -0.7, True, 0.25, 0.25, 0.56, 1.67, 0.9, 1.0, 0.25, 0.5, 0.35)
    dist, score = np.empty((7, 9)), np.empty((7, 9))
    kernels.evaluate_grid(vs, ws, *sorted_points(pts, radii), CAP, *args, dist, score)
    rd, rs = ref_evaluate(vs, ws, pts, radii, *args)
    assert np.allclose(dist, rd, atol=5e-4)
    # the reference steps the arc in 0.2 mm: admissibility may differ only within that of the bound
    mismatch = np.isnan(score) != np.isnan(rs)
    assert mismatch.sum() <= 1
    both = ~np.isnan(score) & ~np.isnan(rs)
    assert np.allclose(score[both], rs[both], atol=1e-3)
    assert np.isfinite(score[0]).all()       # v = 0 is always admissible


def test_evaluate_grid_bins_give_the_per_pair_scan_exactly():
    """evaluate_grid scans each curved arc's points by curvature bin (curvature_bins): the distances must be
    arc_distance's over all points to the bit, in cluttered random scenes, with points touching the robot,
    windows of every width and straight, turning-on-the-spot and nearly straight arcs."""
    rng = np.random.default_rng(5)
    checked = 0
    for trial in range(60):
        n = int(rng.integers(0, 200))
        pts = rng.uniform(-3.0, 3.0, (n, 2))
        if trial % 3 == 0 and n:                         # a few points at or inside the robot's rim
            pts[:3] *= 0.12
        radii = rng.uniform(0.2, 0.5, n)
        px, py, pr, pn = sorted_points(pts, radii)
        v0, w0 = rng.uniform(0.0, 0.9), rng.uniform(-1.5, 1.5)
        span_v, span_w = rng.choice([0.0, 0.01, 0.2, 0.9]), rng.choice([0.0, 1e-6, 0.1, 1.5])
        vs = np.linspace(max(v0 - span_v, 0.0), v0 + span_v, int(rng.integers(2, 32)))
        ws = np.linspace(w0 - span_w, w0 + span_w, int(rng.integers(2, 32)))
        if trial % 4 == 0:
            ws = np.append(ws, [0.0, 1e-7, -1e-7])          # straight, and radii beyond _STRAIGHT_R
        dist, score = np.empty((len(vs), len(ws))), np.empty((len(vs), len(ws)))
        kernels.evaluate_grid(vs, ws, px, py, pr, pn, CAP, 1.0, 0.5, True, 0.25, 0.25, 0.56, 1.67, 0.9,
                              1.0, 0.1, 0.5, 0.35, dist, score)
        ref = np.array([[kernels.arc_distance(v, w, px, py, pr, pn, CAP) for w in ws] for v in vs])
        assert np.array_equal(dist, ref), trial
        checked += int((ref < CAP).sum())
    assert checked > 1000            # the scenes do block arcs


# ------------------------------------------------------------------------------------------------
# the clearance transform (shared.gridmaps, to cell centres) and cast_beams

@pytest.mark.parametrize("shape,density", [((1, 1), 1.0), ((5, 7), 0.0), ((6, 6), 1.0), ((9, 13), 0.1),
                                           ((20, 3), 0.3), ((1, 15), 0.2), ((17, 17), 0.02)])
def test_clearance_to_cell_centres_matches_brute_force(shape, density):
    rng = np.random.default_rng(5)
    occ = rng.random(shape) < density
    res, cap = 0.1, 0.75
    got = np.empty(shape)
    gridmaps.clearance_window(occ, 0, 0, shape[1] - 1, shape[0] - 1, 8, res, cap, got, False)
    ref = np.minimum(np.sqrt(ref_squared_edt(occ)) * res, cap)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12)


def _scene():
    rng = np.random.default_rng(2)
    occ = rng.random((30, 40)) < 0.04
    occ[10:14, 20:23] = True      # a block
    occ[25, :] = True             # a wall
    return occ


def _clear(occ, res):
    return _layer(occ, res, 5.0)[1]


def test_cast_beams_matches_fine_marching():
    occ = _scene()
    res, x0, y0 = 0.1, -1.0, 2.0
    clear = _clear(occ, res)
    rng = np.random.default_rng(9)
    poses = np.column_stack([rng.uniform(x0, x0 + 4, 12), rng.uniform(y0, y0 + 3, 12), rng.uniform(-3, 3, 12)])
    angles = np.linspace(-math.pi, math.pi, 24, endpoint=False)
    out = np.empty((12, 24))
    kernels.cast_beams(occ, clear, x0, y0, res, poses, angles, 2.5, out)
    for k in range(12):
        for b in range(24):
            ref = ref_cast(occ, x0, y0, res, poses[k, 0], poses[k, 1], poses[k, 2] + angles[b], 2.5)
            # the reference's samples lie every 0.2 mm: the first one inside is at most that far beyond
            assert ref - 2e-4 - 1e-6 <= out[k, b] <= ref + 1e-6, (k, b, out[k, b], ref)


def test_cast_edge_cases():
    occ = np.zeros((10, 10), dtype=bool)
    occ[5, 5] = True
    res = 0.1
    clear = _clear(occ, res)
    out = np.empty((1, 1))

    def cast(x, y, a, max_range=5.0):
        kernels.cast_beams(occ, clear, 0.0, 0.0, res, np.array([[x, y, a]]), np.zeros(1), max_range, out)
        return out[0, 0]

    assert cast(0.55, 0.55, 0.0) == 0.0                                # inside an occupied cell
    assert cast(-0.5, 0.5, 0.0) == 0.0                                 # outside the grid
    assert cast(0.05, 0.55, 0.0) == pytest.approx(0.45, abs=1e-6)      # the block's west face at x = 0.5
    assert cast(0.05, 0.05, 0.0) == pytest.approx(0.95, abs=1e-6)      # the grid's east edge counts as solid
    assert cast(0.05, 0.05, 0.0, max_range=0.3) == 0.3                 # capped
    assert cast(0.55, 0.05, math.pi / 2) == pytest.approx(0.45, abs=1e-6)   # straight up into the block


# ------------------------------------------------------------------------------------------------
# conservative_readings (eq. 24)

def test_conservative_readings_match_eq24():
    rng = np.random.default_rng(4)
    for _ in range(100):
        k, b = int(rng.integers(1, 30)), 5
        d = np.round(rng.uniform(0.2, 3.0, (k, b)), 1)          # rounding makes ties
        w = rng.dirichlet(np.full(k, 0.3))
        out = np.empty(b)
        kernels.conservative_readings(d, w / w.sum(), 0.01, out)
        for j in range(b):
            assert out[j] == ref_conservative(d[:, j], w, 0.99)


def test_conservative_readings_edge_cases():
    out = np.empty(1)
    kernels.conservative_readings(np.array([[1.7]]), np.array([1.0]), 0.01, out)
    assert out[0] == 1.7                                     # one certain pose: the ideal reading itself
    # 1 % exactly at 0.5 m: P(X > 0.5) = 0.99 >= 0.99, so o* moves on to 2.0
    kernels.conservative_readings(np.array([[0.5], [2.0]]), np.array([0.01, 0.99]), 0.01, out)
    assert out[0] == 2.0
    # 2 % at 0.5 m: P(X > 0.5) = 0.98 < 0.99, so o* = 0.5 however certain the rest is
    kernels.conservative_readings(np.array([[0.5], [2.0]]), np.array([0.02, 0.98]), 0.01, out)
    assert out[0] == 0.5


# ------------------------------------------------------------------------------------------------
# thin_contour

def test_thin_contour_keeps_gaps_below_spacing_and_every_jump():
    a = np.radians(np.arange(-90, 90, 1.0))
    r = np.where(np.abs(a) < 0.3, 1.0, 2.5)       # a person in front of a wall: two jumps
    x, y = r * np.cos(a), r * np.sin(a)
    keep = np.empty(len(x), dtype=bool)
    kernels.thin_contour(x, y, 0.1, keep)
    kx, ky = x[keep], y[keep]
    gaps = np.hypot(np.diff(kx), np.diff(ky))
    raw = np.hypot(np.diff(x), np.diff(y))
    assert keep[0] and keep[-1] and keep.sum() < len(x)
    # every kept gap is within the spacing, except across the jumps (whose both ends are kept)
    jumps = np.flatnonzero(raw > 0.1)
    for j in jumps:
        assert keep[j] and keep[j + 1]
    assert (gaps[gaps > 0.1] > 1.0).all() and (gaps > 0.1).sum() == len(jumps)
    # a disc loses at most a few millimetres of clearance
    dense = sorted_points(np.column_stack([x, y]), 0.32)
    thin = sorted_points(np.column_stack([kx, ky]), 0.32)
    for w in np.linspace(-1.5, 1.5, 13):
        d_dense = kernels.arc_distance(0.5, w, *dense, CAP)
        d_thin = kernels.arc_distance(0.5, w, *thin, CAP)
        assert d_dense - 1e-9 <= d_thin <= d_dense + 0.01


def test_thin_contour_empty_and_single():
    keep = np.empty(0, dtype=bool)
    kernels.thin_contour(np.zeros(0), np.zeros(0), 0.1, keep)
    keep = np.empty(1, dtype=bool)
    kernels.thin_contour(np.zeros(1), np.zeros(1), 0.1, keep)
    assert keep[0]


# ------------------------------------------------------------------------------------------------
# Obstacle points from readings

def ref_laser_endpoints(r, a, range_max, r_min, reach, jump, spacing, motion):
    """numpy: filters as masks, thinning by thin_contour, motion by rotation + translation."""
    ok = np.isfinite(r) & (r < range_max - 1e-6) & (r > r_min) & (r <= reach)
    if jump > 0 and len(r) >= 3:
        left, right = np.roll(r, 1), np.roll(r, -1)
        with np.errstate(invalid="ignore"):
            ok &= (np.abs(left - r) <= jump + 0.05 * r) | (np.abs(right - r) <= jump + 0.05 * r)
    x, y = r[ok] * np.cos(a[ok]), r[ok] * np.sin(a[ok])
    if spacing > 0 and len(x) >= 3:
        keep = np.empty(len(x), dtype=bool)
        kernels.thin_contour(x, y, spacing, keep)
        x, y = x[keep], y[keep]
    mx, my, mth = motion
    c, s = math.cos(mth), math.sin(mth)
    return np.column_stack([mx + c * x - s * y, my + s * x + c * y])


@pytest.mark.parametrize("case", ["random", "empty", "all_max", "nan", "single", "spurious"])
def test_laser_endpoints_match_reference(case):
    rng = np.random.default_rng(3)
    a = np.radians(np.arange(360) - 89.5)
    r = {"random": np.repeat(rng.uniform(0.2, 6.0, 36), 10) + rng.normal(0, 0.01, 360),
         "empty": np.zeros(0), "all_max": np.full(360, 10.0),
         "nan": np.where(rng.random(360) < 0.3, np.nan, 2.0), "single": np.array([1.0]),
         "spurious": np.where(np.arange(360) == 100, 0.7, 2.0)}[case]
    a = a[: len(r)]
    motion = (0.3, -0.1, 0.4)
    for spacing in (0.0, 0.08):
        out = np.empty((len(r), 2))
        n = kernels.laser_endpoints(r, a, 10.0, 0.26, 2.82, 0.1, spacing, *motion, out)
        ref = ref_laser_endpoints(r, a, 10.0, 0.26, 2.82, 0.1, spacing, motion)
        assert n == len(ref) and np.allclose(out[:n], ref, atol=1e-12)


def test_rim_echo_points_match_reference():
    rng = np.random.default_rng(4)
    r = np.where(rng.random(24) < 0.3, 6.5, rng.uniform(0.15, 6.0, 24))
    r[3] = np.nan
    a = np.arange(24) * (2 * math.pi / 24)
    offsets = np.linspace(-0.2, 0.2, 5)
    out = np.empty((24 * 5, 2))
    n = kernels.rim_echo_points(r, a, 6.5, 0.26, offsets, 0.1, 0.2, -0.3, out)
    ok = np.isfinite(r) & (r < 6.5 - 1e-6)
    ang = a[ok][:, None] + offsets[None, :]
    x = (0.26 * np.cos(a[ok])[:, None] + r[ok][:, None] * np.cos(ang)).ravel()
    y = (0.26 * np.sin(a[ok])[:, None] + r[ok][:, None] * np.sin(ang)).ravel()
    c, s = math.cos(-0.3), math.sin(-0.3)
    ref = np.column_stack([0.1 + c * x - s * y, 0.2 + s * x + c * y])
    assert n == len(ref) and np.allclose(out[:n], ref)


def test_segments_clear_matches_distance_to_segments():
    from shared.polygons import distance_to_segments

    rng = np.random.default_rng(5)
    pts = rng.uniform(-2, 2, (40, 2))
    radii = rng.uniform(0.05, 0.4, 40)
    cand = rng.uniform(-2, 2, (15, 2))
    cand[0] = 0.0                                    # a zero-length segment: a point
    clear = np.empty(15, dtype=bool)
    kernels.segments_clear(pts[:, 0].copy(), pts[:, 1].copy(), radii, cand[:, 0].copy(), cand[:, 1].copy(), clear)
    seg = np.hstack([np.zeros((15, 2)), cand])
    ref = (distance_to_segments(pts, seg) >= radii[:, None]).all(axis=0)
    assert np.array_equal(clear, ref)
    kernels.segments_clear(np.zeros(0), np.zeros(0), np.zeros(0), cand[:, 0].copy(), cand[:, 1].copy(), clear)
    assert clear.all()


# ------------------------------------------------------------------------------------------------
# stop_short_speeds (people.stop_short_speed's bisection)

def ref_stop_short(x, y, closing, keep, stop, t, a, v_hi, iters):
    """The vectorised bisection people.stop_short_speed ran before the kernel (all people at once)."""
    def left(v):
        d = v * t + v * v / (2.0 * a)
        return np.where(d >= x, y, np.hypot(x - d, y)) - closing * (t + v / a) - keep

    hi = np.full(len(x), v_hi)
    free = left(hi) >= 0.0
    lo = np.zeros(len(x))
    stuck = left(lo) < 0.0
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        ok = left(mid) >= 0.0
        lo, hi = np.where(ok, mid, lo), np.where(ok, hi, mid)
    v = np.where(free, math.inf, np.where(stuck | stop, 0.0, lo))
    return float(max(v.min(), 0.0))


def test_stop_short_speeds_equal_the_vectorised_bisection():
    rng = np.random.default_rng(8)
    finite = 0
    for _ in range(400):
        m = int(rng.integers(1, 8))
        x, y = rng.uniform(0.05, 4.0, m), np.abs(rng.uniform(-2.0, 2.0, m))
        closing = np.maximum(rng.normal(0.2, 0.6, m), 0.0)
        keep = rng.uniform(0.25, 0.5, m)
        stop = rng.random(m) < 0.1
        args = (x, y, closing, keep, stop, 0.25, 0.56, 3.6, 48)
        got = kernels.stop_short_speeds(*args)
        assert got == ref_stop_short(*args)
        finite += math.isfinite(got) and got > 0.0
    assert finite > 100              # most cases are limited, neither free nor stopped


def test_far_from_solids_and_best_pair_match_their_numpy_forms():
    """KnownSolids.unexpected_from (kernels.far_from_solids) gives transform_points + world_to_cell's mask to
    the bit; best_pair np.nanargmax's index, -1 where every pair is ruled out."""
    from services.colli.core import KnownSolids
    from shared.geometry import transform_points
    from shared.museum import cad_map, load_default_museum

    known = KnownSolids.from_cad(cad_map(load_default_museum(), 0.05))
    rng = np.random.default_rng(2)
    x0, x1, y0, y1 = known.grid.extent
    hits = 0
    for _ in range(50):
        pose = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1), rng.uniform(-4.0, 4.0)])
        xy = rng.uniform(-6.0, 6.0, (200, 2))
        ref = known.unexpected(transform_points(pose, xy), 0.3)
        assert np.array_equal(known.unexpected_from(pose, xy, 0.3), ref)
        hits += int(ref.sum())
    assert 0 < hits < 50 * 200          # both answers occur
    for _ in range(200):
        score = rng.choice([np.nan, 0.5, 0.7, 1.0], size=(int(rng.integers(1, 9)), int(rng.integers(1, 9))))
        want = int(np.nanargmax(score)) if np.isfinite(score).any() else -1
        assert kernels.best_pair(score) == want
