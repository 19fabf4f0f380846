"""The ray-casting kernels against slow, obvious pure-Python references (STUMPY style)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared.geometry import normalize_angle
from sim import kernels

WALL, EXHIBIT, GLASS, PLATE, PERSON, STOOL = range(6)
ALL = (1 << 6) - 1
NO_GLASS = ALL & ~(1 << GLASS) & ~(1 << PLATE)
EPS_U = 1e-9
TOL = 1e-9


# ------------------------------------------------------------------------------------------------
# References: one ray, every object, plain floats; hits listed, the nearest chosen at the end.

def ref_ray_segment(ox, oy, dx, dy, seg):
    """Distance to the segment by solving P + t d = A + u (B - A) with numpy; inf if missed."""
    x0, y0, x1, y1 = seg
    ex, ey = x1 - x0, y1 - y0
    m = np.array([[dx, -ex], [dy, -ey]])
    if abs(np.linalg.det(m)) > 1e-12:
        t, u = np.linalg.solve(m, [x0 - ox, y0 - oy])
        return max(t, 0.0) if t >= -1e-12 and -EPS_U <= u <= 1 + EPS_U else math.inf
    # Parallel: a hit only when the origin lies on the segment's line (the end face is met).
    if abs((x0 - ox) * dy - (y0 - oy) * dx) > 1e-12:
        return math.inf
    ta = (x0 - ox) * dx + (y0 - oy) * dy
    tb = (x1 - ox) * dx + (y1 - oy) * dy
    if ta >= 0 and tb >= 0:
        return min(ta, tb)
    return 0.0 if max(ta, tb) >= 0 else math.inf


def ref_ray_circle(ox, oy, dx, dy, circ):
    """Smallest t >= 0 with |P + t d - C| = r by the quadratic formula; inf if missed or inside."""
    cx, cy, r = circ
    if math.hypot(ox - cx, oy - cy) < r:
        return math.inf
    b = 2 * ((ox - cx) * dx + (oy - cy) * dy)
    c = (ox - cx) ** 2 + (oy - cy) ** 2 - r * r
    disc = b * b - 4 * c
    if disc < 0:
        return math.inf
    roots = sorted([(-b - math.sqrt(disc)) / 2, (-b + math.sqrt(disc)) / 2])
    return roots[0] if roots[0] >= -1e-12 and b <= 0 else math.inf


def ref_incidence_segment(dx, dy, seg):
    x0, y0, x1, y1 = seg
    n = np.array([-(y1 - y0), x1 - x0])
    if not n.any():
        return math.pi / 2
    n /= np.linalg.norm(n)
    return math.acos(min(1.0, abs(dx * n[0] + dy * n[1])))


def ref_incidence_circle(ox, oy, dx, dy, t, circ):
    n = np.array([ox + t * dx - circ[0], oy + t * dy - circ[1]])
    n /= np.linalg.norm(n)
    return math.acos(min(1.0, abs(dx * n[0] + dy * n[1])))


def ref_hits(ox, oy, a, max_range, segs, seg_cls, circles, circ_cls, mask):
    """All hits of one ray within max_range as (t, kind, index, class, incidence), nearest first."""
    dx, dy = math.cos(a), math.sin(a)
    hits = []
    for j, seg in enumerate(segs):
        if mask >> int(seg_cls[j]) & 1:
            t = ref_ray_segment(ox, oy, dx, dy, seg)
            if t <= max_range + 1e-12:
                hits.append((t, 0, j, int(seg_cls[j]), ref_incidence_segment(dx, dy, seg)))
    for k, circ in enumerate(circles):
        if mask >> int(circ_cls[k]) & 1:
            t = ref_ray_circle(ox, oy, dx, dy, circ)
            if t <= max_range + 1e-12:
                hits.append((t, 1, k, int(circ_cls[k]), ref_incidence_circle(ox, oy, dx, dy, t, circ)))
    return sorted(hits)


def assert_matches_reference(out, ox, oy, angles, max_range, segs, seg_cls, circles, circ_cls, mask):
    """The kernel's (ranges, hit_cls, incidence) equal the reference; on near-ties any tied class does."""
    ranges, hit_cls, inc = out
    for i, a in enumerate(angles):
        hits = ref_hits(ox, oy, a, max_range, segs, seg_cls, circles, circ_cls, mask)
        if not hits:
            assert ranges[i] == max_range and hit_cls[i] == -1 and np.isnan(inc[i]), (i, a)
            continue
        t0 = hits[0][0]
        assert ranges[i] == pytest.approx(min(t0, max_range), abs=TOL), (i, a, hits[:2])
        tied = [h for h in hits if h[0] - t0 <= 1e-9]
        assert hit_cls[i] in {h[3] for h in tied}, (i, a, hits[:2])
        if len(tied) == 1:
            assert inc[i] == pytest.approx(hits[0][4], abs=1e-6), (i, a)


# ------------------------------------------------------------------------------------------------
# Casters under test: brute force, prefiltered, grid (at several cell sizes).

def grid_caster(cell, pad=0.37):
    """A caster that bins the segments into cells of `cell` m, the grid starting `pad` m below them."""
    def cast(ox, oy, angles, max_range, segs, seg_cls, circles, circ_cls, mask):
        if segs.shape[0]:
            x_min = min(segs[:, 0].min(), segs[:, 2].min()) - pad
            y_min = min(segs[:, 1].min(), segs[:, 3].min()) - pad
            x_max = max(segs[:, 0].max(), segs[:, 2].max())
            y_max = max(segs[:, 1].max(), segs[:, 3].max())
        else:
            x_min = y_min = x_max = y_max = 0.0
        nx = int(math.ceil((x_max - x_min) / cell)) + 1
        ny = int(math.ceil((y_max - y_min) / cell)) + 1
        start, items = kernels.build_segment_grid(segs, x_min, y_min, cell, nx, ny)
        return kernels.cast_rays_grid(ox, oy, angles, max_range, segs, seg_cls, start, items,
                                      x_min, y_min, cell, nx, ny, circles, circ_cls, mask)
    return cast


CASTERS = {
    "brute": kernels.cast_rays,
    "culled": kernels.cast_rays_culled,
    "grid0.3": grid_caster(0.3),
    "grid1": grid_caster(1.0),
    "grid7": grid_caster(7.0),
}


def S(*rows):
    return np.array(rows, dtype=np.float64).reshape(-1, 4)


def C(*rows):
    return np.array(rows, dtype=np.float64).reshape(-1, 3)


def cls(*c):
    return np.array(c, dtype=np.int32)


NONE_S, NONE_C = S(), C()
FAN = np.linspace(-math.pi, math.pi, 73)   # every 5°, including the axes exactly

# Each case: origin, angles, max_range, segments, classes, circles, classes, mask, expected ranges or None.
EDGE_CASES = {
    "parallel_offset": ((0, 0), [0.0], 10.0, S((0, 1, 5, 1)), cls(WALL), NONE_C, cls(), ALL, [10.0]),
    "collinear_ahead_hits_near_end": ((0, 0), [0.0], 10.0, S((5, 0, 2, 0)), cls(WALL), NONE_C, cls(),
                                      ALL, [2.0]),
    "collinear_behind": ((0, 0), [0.0], 10.0, S((-5, 0, -2, 0)), cls(WALL), NONE_C, cls(), ALL, [10.0]),
    "collinear_origin_on_it": ((0, 0), [0.0, math.pi], 10.0, S((-1, 0, 3, 0)), cls(WALL), NONE_C, cls(),
                               ALL, [0.0, 0.0]),
    "through_endpoint": ((0, 0), [0.0], 10.0, S((3, -1, 3, 0)), cls(WALL), NONE_C, cls(), ALL, [3.0]),
    "through_other_endpoint": ((0, 0), [0.0], 10.0, S((3, 0, 3, 2)), cls(WALL), NONE_C, cls(), ALL, [3.0]),
    "through_shared_vertex": ((0, 0), [math.atan2(3, 3)], 10.0,
                              S((3, 3, 5, 3), (3, 3, 3, 5)), cls(WALL, EXHIBIT), NONE_C, cls(), ALL,
                              [math.sqrt(18)]),
    "v_apex_towards_origin": ((0, 0), [0.0], 10.0, S((5, 1, 4, 0), (4, 0, 5, -1)), cls(EXHIBIT, WALL),
                              NONE_C, cls(), ALL, [4.0]),
    "just_past_endpoint": ((0, 0), [0.0], 10.0, S((3, 1e-6, 3, 2)), cls(WALL), NONE_C, cls(), ALL, [10.0]),
    "exactly_at_max_range": ((0, 0), [0.0], 10.0, S((10, -1, 10, 1)), cls(WALL), NONE_C, cls(), ALL, [10.0]),
    "just_beyond_max_range": ((0, 0), [0.0], 10.0, S((10.000001, -1, 10.000001, 1)), cls(WALL), NONE_C,
                              cls(), ALL, [10.0]),
    "circle_exactly_at_max_range": ((0, 0), [0.0], 5.0, NONE_S, cls(), C((6, 0, 1)), cls(PERSON), ALL, [5.0]),
    "nothing_in_range": ((0, 0), FAN, 8.0, S((-20, -20, 20, -20), (20, -20, 20, 20)), cls(WALL, WALL),
                         C((15, 15, 1)), cls(PERSON), ALL, None),
    "origin_on_segment": ((0, 0), FAN, 10.0, S((0, -1, 0, 1)), cls(WALL), NONE_C, cls(), ALL,
                          [0.0] * FAN.size),
    "origin_on_segment_end": ((0, 0), FAN, 10.0, S((0, 0, 2, 2)), cls(WALL), NONE_C, cls(), ALL, None),
    "origin_inside_circle": ((0, 0), FAN, 10.0, S((3, -10, 3, 10)), cls(WALL), C((0, 0, 1), (0.5, 0, 0.8)),
                             cls(PERSON, STOOL), ALL, None),
    "origin_on_circle_edge": ((0, 0), FAN, 10.0, NONE_S, cls(), C((1, 0, 1)), cls(PERSON), ALL, None),
    "circle_head_on": ((0, 0), [0.0, 0.1, 0.2, 0.25], 10.0, NONE_S, cls(), C((5, 0, 1)), cls(PERSON), ALL,
                       None),
    "circle_tangent": ((0, 0), [0.0], 10.0, NONE_S, cls(), C((5, 1, 1)), cls(PERSON), ALL, [5.0]),
    "empty_segments": ((1, 2), FAN, 10.0, NONE_S, cls(), C((4, 2, 0.3), (1, -3, 0.25)), cls(PERSON, STOOL),
                       ALL, None),
    "empty_circles": ((1, 2), FAN, 10.0, S((-3, -3, 6, -3), (6, -3, 6, 7), (6, 7, -3, -3)), cls(WALL, 1, 0),
                      NONE_C, cls(), ALL, None),
    "empty_world": ((0, 0), FAN, 10.0, NONE_S, cls(), NONE_C, cls(), ALL, [10.0] * FAN.size),
    "mask_hides_glass": ((0, 0), [0.0], 10.0, S((2, -1, 2, 1), (5, -1, 5, 1)), cls(GLASS, WALL), NONE_C,
                         cls(), NO_GLASS, [5.0]),
    "mask_shows_glass": ((0, 0), [0.0], 10.0, S((2, -1, 2, 1), (5, -1, 5, 1)), cls(GLASS, WALL), NONE_C,
                         cls(), ALL, [2.0]),
    "mask_hides_plate_and_circle": ((0, 0), [0.0], 10.0, S((2, -1, 2, 1), (5, -1, 5, 1)), cls(PLATE, WALL),
                                    C((3.5, 0, 0.5)), cls(STOOL), 1 << WALL, [5.0]),
    "mask_nothing": ((0, 0), FAN, 10.0, S((2, -1, 2, 1)), cls(WALL), C((0, 3, 0.5)), cls(PERSON), 0,
                     [10.0] * FAN.size),
    "segment_circle_tie": ((0, 0), [0.0], 10.0, S((4, -1, 4, 1)), cls(EXHIBIT), C((5, 0, 1)), cls(PERSON),
                           ALL, [4.0]),
    "degenerate_segment": ((0, 0), [0.0, 0.5], 10.0, S((3, 0, 3, 0)), cls(WALL), NONE_C, cls(), ALL,
                           [3.0, 10.0]),
    "outside_grid_origin": ((-30, 0.5), [0.0, 0.02, math.pi], 40.0, S((0, 0, 0, 1), (2, -1, 2, 3)),
                            cls(WALL, EXHIBIT), NONE_C, cls(), ALL, [30.0, 10.0 ** 9, 40.0]),
}


@pytest.mark.parametrize("caster", CASTERS)
@pytest.mark.parametrize("case", EDGE_CASES)
def test_edge_case_matches_reference(caster, case):
    (ox, oy), angles, max_range, segs, seg_cls, circles, circ_cls, mask, expected = EDGE_CASES[case]
    angles = np.asarray(angles, dtype=np.float64)
    out = CASTERS[caster](float(ox), float(oy), angles, max_range, segs, seg_cls, circles, circ_cls, mask)
    assert out[0].dtype == np.float64 and out[1].dtype == np.int32 and out[2].dtype == np.float64
    assert out[0].shape == out[1].shape == out[2].shape == angles.shape
    assert_matches_reference(out, ox, oy, angles, max_range, segs, seg_cls, circles, circ_cls, mask)
    if expected is not None:
        for i, e in enumerate(expected):
            if e < 1e9:
                assert out[0][i] == pytest.approx(e, abs=TOL), (i, out[0][i], e)


def test_tie_rules_are_explicit():
    """Equal distances go to segments before circles and to the lower segment index."""
    ang = np.zeros(1)
    r, c, _ = kernels.cast_rays(0.0, 0.0, ang, 10.0, S((4, -1, 4, 1)), cls(EXHIBIT), C((5, 0, 1)),
                                cls(PERSON), ALL)
    assert (r[0], c[0]) == (4.0, EXHIBIT)
    r, c, _ = kernels.cast_rays(0.0, 0.0, ang, 10.0, S((5, 1, 4, 0), (4, 0, 5, -1)), cls(EXHIBIT, WALL),
                                NONE_C, cls(), ALL)
    assert (r[0], c[0]) == (4.0, EXHIBIT)


def test_incidence_values():
    """Head-on reads 0, a collinear ray pi/2, a 30°-tilted wall 30°, a circle grazed off-centre asin(b/r)."""
    r, _, inc = kernels.cast_rays(0.0, 0.0, np.array([0.0, math.radians(30)]), 10.0,
                                  S((3, -5, 3, 5)), cls(WALL), NONE_C, cls(), ALL)
    assert inc[0] == pytest.approx(0.0, abs=1e-7)
    assert inc[1] == pytest.approx(math.radians(30), abs=1e-9)
    _, _, inc = kernels.cast_rays(0.0, 0.0, np.zeros(1), 10.0, S((5, 0, 2, 0)), cls(WALL), NONE_C, cls(), ALL)
    assert inc[0] == pytest.approx(math.pi / 2)
    _, _, inc = kernels.cast_rays(0.0, -0.5, np.zeros(1), 10.0, NONE_S, cls(), C((5, 0, 1)), cls(PERSON), ALL)
    assert inc[0] == pytest.approx(math.asin(0.5), abs=1e-9)


# ------------------------------------------------------------------------------------------------
# Random museums: rooms, boxes, free walls, polylines with shared vertices, people.

def random_scene(rng):
    size = rng.uniform(5, 40)
    segs = [(0, 0, size, 0), (size, 0, size, size), (size, size, 0, size), (0, size, 0, 0)]
    for _ in range(rng.integers(0, 25)):
        cx, cy = rng.uniform(0, size, 2)
        w, h = rng.uniform(0.1, 3, 2)
        if rng.random() < 0.5:   # snap to a coarse lattice so cell boundaries and axes coincide
            cx, cy, w, h = np.round([cx, cy, w, h], 0) + 0.0
            w, h = max(w, 1.0), max(h, 1.0)
        x0, y0, x1, y1 = cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2
        segs += [(x0, y0, x1, y0), (x1, y0, x1, y1), (x1, y1, x0, y1), (x0, y1, x0, y0)]
    for _ in range(rng.integers(0, 20)):
        p = rng.uniform(-2, size + 2, 2)
        q = p + rng.normal(0, 3, 2)
        segs.append((*p, *q))
    pts = rng.uniform(0, size, (int(rng.integers(2, 8)), 2))
    segs += [(*pts[i], *pts[i + 1]) for i in range(len(pts) - 1)]
    segs = np.array(segs, dtype=np.float64)
    seg_cls = rng.integers(0, 4, segs.shape[0]).astype(np.int32)
    nk = int(rng.integers(0, 30))
    circles = np.column_stack([rng.uniform(0, size, nk), rng.uniform(0, size, nk),
                               rng.uniform(0.05, 0.6, nk)])
    circ_cls = rng.choice([PERSON, STOOL], nk).astype(np.int32)
    if rng.random() < 0.1:
        ox, oy = rng.uniform(-15, size + 15, 2)
    elif rng.random() < 0.2 and segs.shape[0]:   # on a segment or a vertex
        s = segs[rng.integers(segs.shape[0])]
        u = rng.choice([0.0, 0.5, 1.0])
        ox, oy = s[0] + u * (s[2] - s[0]), s[1] + u * (s[3] - s[1])
    else:
        ox, oy = rng.uniform(0, size, 2)
    mask = int(rng.choice([ALL, NO_GLASS, NO_GLASS | (1 << GLASS), (1 << WALL) | (1 << PERSON)]))
    max_range = float(rng.choice([10.0, 6.5, 0.5, rng.uniform(1, 30)]))
    return float(ox), float(oy), max_range, segs, seg_cls, circles, circ_cls, mask


def scan_angles(rng, n=360):
    theta = rng.choice([0.0, math.pi / 2, rng.uniform(-math.pi, math.pi)])
    return theta + (-math.pi / 2 + (np.arange(n) + 0.5) * math.pi / (n // 2))


@pytest.mark.parametrize("cell, pad", [(0.25, 0.25), (1.0, 1.0), (1.0, 0.37), (3.0, 3.0)])
def test_grid_equals_brute_force_on_random_museums(cell, pad):
    """Grid and prefilter equal brute force bit for bit; pad = cell puts cell edges on the lattice."""
    rng = np.random.default_rng(20240 + int(cell * 100 + pad * 10))
    for scene in range(250):
        ox, oy, max_range, segs, seg_cls, circles, circ_cls, mask = random_scene(rng)
        angles = scan_angles(rng)
        want = kernels.cast_rays(ox, oy, angles, max_range, segs, seg_cls, circles, circ_cls, mask)
        got = grid_caster(cell, pad)(ox, oy, angles, max_range, segs, seg_cls, circles, circ_cls, mask)
        culled = kernels.cast_rays_culled(ox, oy, angles, max_range, segs, seg_cls, circles, circ_cls, mask)
        for name, out in (("grid", got), ("culled", culled)):
            np.testing.assert_array_equal(out[0], want[0], err_msg=f"{name} scene {scene}")
            np.testing.assert_array_equal(out[1], want[1], err_msg=f"{name} scene {scene}")
            np.testing.assert_array_equal(out[2], want[2], err_msg=f"{name} scene {scene}")


def test_brute_force_matches_reference_on_random_museums():
    rng = np.random.default_rng(7)
    for _ in range(60):
        ox, oy, max_range, segs, seg_cls, circles, circ_cls, mask = random_scene(rng)
        angles = rng.uniform(-math.pi, math.pi, 24)
        out = kernels.cast_rays(ox, oy, angles, max_range, segs, seg_cls, circles, circ_cls, mask)
        assert_matches_reference(out, ox, oy, angles, max_range, segs, seg_cls, circles, circ_cls, mask)


# ------------------------------------------------------------------------------------------------
# Grid building and the prefilter.

def ref_segment_meets_box(seg, bx0, by0, bx1, by1):
    """Liang–Barsky clipping: does any point of the segment lie in the closed box?"""
    x0, y0, x1, y1 = seg
    t0, t1 = 0.0, 1.0
    for p, q in ((-(x1 - x0), x0 - bx0), (x1 - x0, bx1 - x0), (-(y1 - y0), y0 - by0), (y1 - y0, by1 - y0)):
        if p == 0:
            if q < 0:
                return False
        else:
            r = q / p
            if p < 0:
                t0 = max(t0, r)
            else:
                t1 = min(t1, r)
    return t0 <= t1


def test_build_segment_grid_bins_every_touched_cell():
    rng = np.random.default_rng(3)
    fixed = S((0, 0, 10, 0), (2, 2, 2, 9), (0, 0, 10, 10), (4, 4, 4, 4))   # axis-aligned, diagonal, a point
    segs = np.vstack([rng.uniform(-1, 11, (60, 4)), fixed])
    gx0, gy0, cell, nx, ny = -1.5, -1.5, 0.7, 19, 19
    start, items = kernels.build_segment_grid(segs, gx0, gy0, cell, nx, ny)
    assert start.shape == (nx * ny + 1,) and start[-1] == items.size
    for iy in range(ny):
        for ix in range(nx):
            c = iy * nx + ix
            got = set(items[start[c]:start[c + 1]].tolist())
            box = (gx0 + ix * cell, gy0 + iy * cell, gx0 + (ix + 1) * cell, gy0 + (iy + 1) * cell)
            inner = {j for j, s in enumerate(segs) if ref_segment_meets_box(s, *box)}
            wide = {j for j, s in enumerate(segs)
                    if ref_segment_meets_box(s, box[0] - 1e-6, box[1] - 1e-6, box[2] + 1e-6, box[3] + 1e-6)}
            assert inner <= got <= wide, (ix, iy)


def test_build_segment_grid_empty():
    start, items = kernels.build_segment_grid(NONE_S, 0.0, 0.0, 1.0, 3, 2)
    assert start.tolist() == [0] * 7 and items.size == 0


def test_segments_near_matches_point_segment_distance():
    rng = np.random.default_rng(5)
    segs = rng.uniform(-10, 10, (200, 4))
    seg_cls = rng.integers(0, 4, 200).astype(np.int32)
    for _ in range(20):
        ox, oy = rng.uniform(-10, 10, 2)
        radius = rng.uniform(0, 8)
        mask = int(rng.integers(0, 16))
        got = kernels.segments_near(ox, oy, radius, segs, seg_cls, mask)
        want = []
        for j, (x0, y0, x1, y1) in enumerate(segs):
            ts = np.linspace(0, 1, 20001)
            d = np.hypot(x0 + ts * (x1 - x0) - ox, y0 + ts * (y1 - y0) - oy).min()
            if mask >> int(seg_cls[j]) & 1 and d <= radius:
                want.append(j)
        # The dense sampling overestimates the distance by at most a hair: allow borderline ones.
        assert set(want) <= set(got.tolist())
        for j in set(got.tolist()) - set(want):
            x0, y0, x1, y1 = segs[j]
            ts = np.linspace(0, 1, 20001)
            assert np.hypot(x0 + ts * (x1 - x0) - ox, y0 + ts * (y1 - y0) - oy).min() <= radius + 1e-3


# ------------------------------------------------------------------------------------------------
# The sensor-ring kernel (sonar, infrared).

SONAR_LIMITS = np.array([math.radians(35), math.radians(35), math.radians(8), -1.0,
                         math.radians(35), math.radians(35)])


def ref_ring(x, y, theta, rim, mounts, cone, n_sub, min_range, max_range, limits,
             segs, seg_cls, circles, circ_cls, mask):
    """Per transducer: sub-rays over the cone plus one at every circle centre inside it; shortest echo."""
    out = []
    for m in mounts:
        axis = theta + m
        ox, oy = x + rim * math.cos(axis), y + rim * math.sin(axis)
        rays = [axis] if n_sub == 1 else [axis - cone / 2 + cone * s / (n_sub - 1) for s in range(n_sub)]
        for k, (cx, cy, r) in enumerate(circles):
            d = math.hypot(cx - ox, cy - oy)
            if not mask >> int(circ_cls[k]) & 1 or d < r or d - r > max_range:
                continue   # unseen, around the transducer, or out of reach
            if abs(normalize_angle(math.atan2(cy - oy, cx - ox) - axis)) <= cone / 2:
                rays.append(math.atan2(cy - oy, cx - ox))
        echoes = []
        for a in rays:
            hits = ref_hits(ox, oy, a, max_range, segs, seg_cls, circles, circ_cls, mask)
            if hits:
                t, _, _, c, inc = hits[0]
                if c < len(limits) and inc < limits[c]:
                    echoes.append(t)
        out.append(min(max_range, max(min_range, min(echoes))) if echoes else max_range)
    return np.array(out)


def ring(segs, seg_cls, circles=NONE_C, circ_cls=cls(), pose=(0.0, 0.0, 0.0), n_sub=9, mask=ALL,
         cone=math.radians(25), limits=SONAR_LIMITS, min_range=0.15, max_range=6.5, mounts=None):
    mounts = np.arange(24) * (2 * math.pi / 24) if mounts is None else np.asarray(mounts, dtype=np.float64)
    args = (pose[0], pose[1], pose[2], 0.26, mounts, cone, n_sub, min_range, max_range, limits,
            segs, seg_cls, circles, circ_cls, mask)
    return kernels.ring_echoes(*args), ref_ring(*args)


def rotated_wall(dist_from_rim, incidence, half_length=4.0, rim=0.26):
    """A wall crossing the +x axis at rim + dist whose normal makes `incidence` with the axis."""
    px = rim + dist_from_rim
    ux, uy = -math.sin(incidence), math.cos(incidence)
    return S((px - half_length * ux, -half_length * uy, px + half_length * ux, half_length * uy))


RING_CASES = {
    "glass_head_on": (rotated_wall(2.0, 0.0), cls(GLASS), NONE_C, cls(), 2.0),
    "glass_45": (rotated_wall(2.0, math.radians(45)), cls(GLASS), NONE_C, cls(), 6.5),
    "glass_45_hides_wall_behind": (np.vstack([rotated_wall(2.0, math.radians(45)), rotated_wall(4.0, 0.0)]),
                                   cls(GLASS, WALL), NONE_C, cls(), 6.5),
    "wall_20": (rotated_wall(2.0, math.radians(20)), cls(WALL), NONE_C, cls(),
                2.0 * math.cos(math.radians(20)) / math.cos(math.radians(7.5))),
    "wall_60": (rotated_wall(2.0, math.radians(60)), cls(WALL), NONE_C, cls(), 6.5),
    "plate": (rotated_wall(1.0, 0.0), cls(PLATE), NONE_C, cls(), 6.5),
    "too_close": (rotated_wall(0.05, 0.0), cls(WALL), NONE_C, cls(), 0.15),
    "touching": (rotated_wall(0.0, 0.0), cls(WALL), NONE_C, cls(), 0.15),
    "person_head_on": (NONE_S, cls(), C((3.0, 0.0, 0.25)), cls(PERSON), 3.0 - 0.25 - 0.26),
    "thin_pole_between_subrays": (NONE_S, cls(), C((5.26, 0.07, 0.02)), cls(STOOL), None),
    "circle_edge_of_cone": (NONE_S, cls(), C((3.0, 0.8, 0.25)), cls(PERSON), None),
    "person_around_transducer": (rotated_wall(2.0, 0.0), cls(WALL), C((0.26, 0.0, 0.3)), cls(PERSON), 2.0),
    "person_behind_wall": (rotated_wall(1.0, 0.0), cls(WALL), C((3.0, 0.0, 0.25)), cls(PERSON), 1.0),
    "empty": (NONE_S, cls(), NONE_C, cls(), 6.5),
}


@pytest.mark.parametrize("n_sub", [1, 9])
@pytest.mark.parametrize("case", RING_CASES)
def test_ring_echoes_edge_cases(case, n_sub):
    segs, seg_cls, circles, circ_cls, expected0 = RING_CASES[case]
    got, want = ring(segs, seg_cls, circles, circ_cls, n_sub=n_sub)
    np.testing.assert_allclose(got, want, atol=1e-9)
    if expected0 is not None and n_sub == 9:
        assert got[0] == pytest.approx(expected0, abs=1e-9)


def test_ring_round_rule_finds_thin_pole_between_subrays():
    """A pole between two sub-rays still echoes, from the ray aimed at its centre (normal incidence)."""
    got, _ = ring(NONE_S, cls(), C((5.26, 0.07, 0.02)), cls(STOOL))
    assert got[0] == pytest.approx(math.hypot(5.0, 0.07) - 0.02, abs=1e-9)


def test_ring_infrared_settings_ignore_incidence():
    """Infrared: one ray per sensor, any incidence returns, glass masked out."""
    limits = np.full(6, np.inf)
    segs = np.vstack([rotated_wall(0.3, math.radians(70)), rotated_wall(0.1, 0.0)])
    got, want = ring(segs, cls(WALL, GLASS), n_sub=1, cone=0.0, limits=limits, min_range=0.0,
                     max_range=0.5, mask=NO_GLASS, mounts=[0.0])
    np.testing.assert_allclose(got, want, atol=1e-9)
    assert got[0] == pytest.approx(0.3, abs=1e-9)


def test_ring_matches_reference_on_random_museums():
    rng = np.random.default_rng(11)
    for _ in range(25):
        _, _, _, segs, seg_cls, circles, circ_cls, mask = random_scene(rng)
        size = max(segs[:4, 2].max(), 1.0)
        pose = (*rng.uniform(0.5, size - 0.5, 2), rng.uniform(-math.pi, math.pi))
        mounts = rng.uniform(-math.pi, math.pi, 6)   # a few transducers keep the reference quick
        got, want = ring(segs, seg_cls, circles, circ_cls, pose=pose, mask=mask | (1 << GLASS), mounts=mounts)
        np.testing.assert_allclose(got, want, atol=1e-9)
