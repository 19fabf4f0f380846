"""Ray-casting kernels for the simulated range sensors (DESIGN §6): lasers, sonar ring, infrared.

Kernels take only arrays and scalars (STUMPY style); `sim/sensors.py` validates and converts the
inputs and adds the noise. The world is made of segments (M, 4) rows x0, y0, x1, y1 and circles
(K, 3) rows cx, cy, r, each with an int32 obstacle class c; a kernel sees a class when bit
`1 << c` of `class_mask` is set.

Hit semantics, shared by every kernel (the tests pin them):
- a ray hits what lies at distance t with 0 <= t <= max_range (both ends included);
- a segment is hit for parameter u in [-_EPS_U, 1 + _EPS_U], so a ray through the shared vertex of
  two edges of a polygon never slips between them;
- a ray collinear with a segment hits its nearer end (the end face of a thin wall), at incidence
  pi/2; an origin lying on a segment reads 0;
- a circle that contains the origin is ignored (a person overlapping the sensor), only the
  entering intersection of a circle counts;
- ties in t go to segments before circles, then to the lower index, so every caster agrees
  exactly with the brute-force one;
- incidence is the unsigned angle between the ray and the surface normal (0 = head on), NaN
  where nothing was hit.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_EPS_U = 1e-9       # slack on the segment parameter (see the module docstring)
_EPS_CELL = 1e-7    # m; grid cells are widened by this when segments are binned, so hits on a cell
                    # boundary are found from both sides
_SLACK_T = 1e-7     # m; the grid walk stops only once the best hit lies this far inside the cell


@njit(cache=True)
def _ray_segment(ox, oy, dx, dy, x0, y0, x1, y1):
    """Distance along the unit ray (ox, oy) + t (dx, dy) to the segment, inf if it misses."""
    ex = x1 - x0
    ey = y1 - y0
    wx = x0 - ox
    wy = y0 - oy
    denom = dx * ey - dy * ex
    if denom != 0.0:
        t = (wx * ey - wy * ex) / denom
        u = (wx * dy - wy * dx) / denom
        if t >= 0.0 and u >= -_EPS_U and u <= 1.0 + _EPS_U:
            return t
        return np.inf
    if wx * dy - wy * dx != 0.0:
        return np.inf   # parallel, on another line
    # Collinear: the ray meets the nearer end, or starts on the segment.
    ta = wx * dx + wy * dy
    tb = (x1 - ox) * dx + (y1 - oy) * dy
    if ta >= 0.0 and tb >= 0.0:
        return min(ta, tb)
    if ta >= 0.0 or tb >= 0.0:
        return 0.0
    return np.inf


@njit(cache=True)
def _ray_circle(ox, oy, dx, dy, cx, cy, r):
    """Distance along the unit ray to where it enters the circle, inf if it misses or starts inside."""
    fx = ox - cx
    fy = oy - cy
    c = fx * fx + fy * fy - r * r
    if c < 0.0:
        return np.inf
    b = fx * dx + fy * dy
    if b > 0.0:
        return np.inf
    disc = b * b - c
    if disc < 0.0:
        return np.inf
    return -b - math.sqrt(disc)


@njit(cache=True)
def _segment_incidence(dx, dy, seg):
    """Unsigned angle between a unit ray and the segment's normal."""
    ex = seg[2] - seg[0]
    ey = seg[3] - seg[1]
    length = math.sqrt(ex * ex + ey * ey)
    if length == 0.0:
        return 0.5 * math.pi
    return math.acos(min(1.0, abs(dx * ey - dy * ex) / length))


@njit(cache=True)
def _circle_incidence(ox, oy, dx, dy, t, circ):
    """Unsigned angle between a unit ray and the circle's normal where the ray enters it at t."""
    nx = ox + t * dx - circ[0]
    ny = oy + t * dy - circ[1]
    norm = math.sqrt(nx * nx + ny * ny)
    if norm == 0.0:
        return 0.0
    return math.acos(min(1.0, abs(dx * nx + dy * ny) / norm))


@njit(cache=True)
def _sees(class_mask, c):
    return c >= 0 and c < 63 and (class_mask >> c) & 1 == 1


@njit(cache=True)
def _visible_circles(ox, oy, max_range, circles, circ_cls, class_mask):
    """Indices of the circles a ray from (ox, oy) can hit within max_range: seen, reachable, not around it."""
    keep = np.empty(circles.shape[0], dtype=np.int64)
    n = 0
    for k in range(circles.shape[0]):
        if not _sees(class_mask, circ_cls[k]):
            continue
        fx = ox - circles[k, 0]
        fy = oy - circles[k, 1]
        d = math.sqrt(fx * fx + fy * fy)
        r = circles[k, 2]
        if d < r or d - r > max_range:
            continue
        keep[n] = k
        n += 1
    return keep[:n]


@njit(cache=True)
def segments_near(ox, oy, radius, segs, seg_cls, class_mask):
    """Indices of the seen segments that pass within `radius` of (ox, oy): the once-per-scan prefilter."""
    keep = np.empty(segs.shape[0], dtype=np.int64)
    n = 0
    r2 = radius * radius
    for j in range(segs.shape[0]):
        if not _sees(class_mask, seg_cls[j]):
            continue
        x0 = segs[j, 0]
        y0 = segs[j, 1]
        ex = segs[j, 2] - x0
        ey = segs[j, 3] - y0
        wx = ox - x0
        wy = oy - y0
        ll = ex * ex + ey * ey
        u = 0.0
        if ll > 0.0:
            u = min(1.0, max(0.0, (wx * ex + wy * ey) / ll))
        px = wx - u * ex
        py = wy - u * ey
        if px * px + py * py <= r2:
            keep[n] = j
            n += 1
    return keep[:n]


@njit(cache=True)
def _nearest_hit(ox, oy, dx, dy, max_range, segs, seg_cls, seg_idx, circles, circ_cls, circ_idx):
    """Nearest hit of one ray among the listed segments and circles: (t, kind 0/1/-1, index)."""
    best = max_range
    kind = -1
    idx = -1
    for jj in range(seg_idx.shape[0]):
        j = seg_idx[jj]
        t = _ray_segment(ox, oy, dx, dy, segs[j, 0], segs[j, 1], segs[j, 2], segs[j, 3])
        if t < best or (t == best and (kind < 0 or j < idx)):
            best = t
            kind = 0
            idx = j
    for kk in range(circ_idx.shape[0]):
        k = circ_idx[kk]
        t = _ray_circle(ox, oy, dx, dy, circles[k, 0], circles[k, 1], circles[k, 2])
        if t < best or (t == best and kind < 0):
            best = t
            kind = 1
            idx = k
    return best, kind, idx


@njit(cache=True)
def _finish_hit(ox, oy, dx, dy, best, kind, idx, segs, seg_cls, circles, circ_cls):
    """(class, incidence) of a hit found by a caster; (-1, NaN) when nothing was hit."""
    if kind == 0:
        return seg_cls[idx], _segment_incidence(dx, dy, segs[idx])
    if kind == 1:
        return circ_cls[idx], _circle_incidence(ox, oy, dx, dy, best, circles[idx])
    return -1, np.nan


@njit(cache=True)
def _seen_segments(seg_cls, class_mask):
    keep = np.empty(seg_cls.shape[0], dtype=np.int64)
    n = 0
    for j in range(seg_cls.shape[0]):
        if _sees(class_mask, seg_cls[j]):
            keep[n] = j
            n += 1
    return keep[:n]


@njit(cache=True)
def cast_rays(ox, oy, angles, max_range, segs, seg_cls, circles, circ_cls, class_mask):
    """Brute force: every ray against every seen segment and circle. Returns (ranges, hit_cls, incidence)."""
    n = angles.shape[0]
    ranges = np.full(n, max_range)
    hit_cls = np.full(n, -1, dtype=np.int32)
    incidence = np.full(n, np.nan)
    seg_idx = _seen_segments(seg_cls, class_mask)
    circ_idx = _visible_circles(ox, oy, max_range, circles, circ_cls, class_mask)
    for i in range(n):
        dx = math.cos(angles[i])
        dy = math.sin(angles[i])
        best, kind, idx = _nearest_hit(ox, oy, dx, dy, max_range, segs, seg_cls, seg_idx,
                                       circles, circ_cls, circ_idx)
        if kind >= 0:
            ranges[i] = best
            hit_cls[i], incidence[i] = _finish_hit(ox, oy, dx, dy, best, kind, idx,
                                                   segs, seg_cls, circles, circ_cls)
    return ranges, hit_cls, incidence


@njit(cache=True)
def cast_rays_culled(ox, oy, angles, max_range, segs, seg_cls, circles, circ_cls, class_mask):
    """Brute force over only the segments within max_range of the origin (prefiltered once per scan)."""
    n = angles.shape[0]
    ranges = np.full(n, max_range)
    hit_cls = np.full(n, -1, dtype=np.int32)
    incidence = np.full(n, np.nan)
    seg_idx = segments_near(ox, oy, max_range, segs, seg_cls, class_mask)
    circ_idx = _visible_circles(ox, oy, max_range, circles, circ_cls, class_mask)
    for i in range(n):
        dx = math.cos(angles[i])
        dy = math.sin(angles[i])
        best, kind, idx = _nearest_hit(ox, oy, dx, dy, max_range, segs, seg_cls, seg_idx,
                                       circles, circ_cls, circ_idx)
        if kind >= 0:
            ranges[i] = best
            hit_cls[i], incidence[i] = _finish_hit(ox, oy, dx, dy, best, kind, idx,
                                                   segs, seg_cls, circles, circ_cls)
    return ranges, hit_cls, incidence


# ---------------------------------------------------------------------------------------------
# Uniform grid over the static segments: binned once, walked per ray (Amanatides & Woo 1987).

@njit(cache=True)
def _segment_touches_cell(x0, y0, x1, y1, bx0, by0, bx1, by1):
    """Whether the segment meets the box (the caller has already checked the bounding boxes overlap)."""
    nx = y0 - y1
    ny = x1 - x0
    s0 = nx * (bx0 - x0) + ny * (by0 - y0)
    s1 = nx * (bx1 - x0) + ny * (by0 - y0)
    s2 = nx * (bx0 - x0) + ny * (by1 - y0)
    s3 = nx * (bx1 - x0) + ny * (by1 - y0)
    if s0 > 0.0 and s1 > 0.0 and s2 > 0.0 and s3 > 0.0:
        return False
    if s0 < 0.0 and s1 < 0.0 and s2 < 0.0 and s3 < 0.0:
        return False
    return True


@njit(cache=True)
def _segment_cells(seg, gx0, gy0, cell, nx, ny, out):
    """Write the flat indices of the (widened) cells the segment meets into out; return their count."""
    x0, y0, x1, y1 = seg[0], seg[1], seg[2], seg[3]
    ix0 = max(0, int(math.floor((min(x0, x1) - _EPS_CELL - gx0) / cell)))
    ix1 = min(nx - 1, int(math.floor((max(x0, x1) + _EPS_CELL - gx0) / cell)))
    iy0 = max(0, int(math.floor((min(y0, y1) - _EPS_CELL - gy0) / cell)))
    iy1 = min(ny - 1, int(math.floor((max(y0, y1) + _EPS_CELL - gy0) / cell)))
    n = 0
    for iy in range(iy0, iy1 + 1):
        by0 = gy0 + iy * cell - _EPS_CELL
        by1 = gy0 + (iy + 1) * cell + _EPS_CELL
        for ix in range(ix0, ix1 + 1):
            bx0 = gx0 + ix * cell - _EPS_CELL
            bx1 = gx0 + (ix + 1) * cell + _EPS_CELL
            if _segment_touches_cell(x0, y0, x1, y1, bx0, by0, bx1, by1):
                out[n] = iy * nx + ix
                n += 1
    return n


@njit(cache=True)
def build_segment_grid(segs, gx0, gy0, cell, nx, ny):
    """Bin segments into an (ny, nx) grid of square cells; CSR (cell_start (nx*ny+1,), cell_items)."""
    ncell = nx * ny
    counts = np.zeros(ncell + 1, dtype=np.int64)
    scratch = np.empty(ncell, dtype=np.int64)
    for j in range(segs.shape[0]):
        m = _segment_cells(segs[j], gx0, gy0, cell, nx, ny, scratch)
        for q in range(m):
            counts[scratch[q] + 1] += 1
    cell_start = np.cumsum(counts)
    cell_items = np.empty(cell_start[ncell], dtype=np.int64)
    fill = cell_start[:ncell].copy()
    for j in range(segs.shape[0]):
        m = _segment_cells(segs[j], gx0, gy0, cell, nx, ny, scratch)
        for q in range(m):
            c = scratch[q]
            cell_items[fill[c]] = j
            fill[c] += 1
    return cell_start, cell_items


@njit(cache=True)
def _grid_nearest_segment(ox, oy, dx, dy, max_range, segs, seg_cls, class_mask,
                          cell_start, cell_items, gx0, gy0, cell, nx, ny, tested, ray_id):
    """Walk the ray's cells in order and return the nearest seen segment: (t, index or -1)."""
    best = max_range
    idx = -1
    # Clip the ray to the grid's box (slab test) so an origin outside the grid still works.
    t_in = 0.0
    t_out = max_range
    gx1 = gx0 + nx * cell
    gy1 = gy0 + ny * cell
    if dx != 0.0:
        ta = (gx0 - ox) / dx
        tb = (gx1 - ox) / dx
        t_in = max(t_in, min(ta, tb))
        t_out = min(t_out, max(ta, tb))
    elif ox < gx0 or ox > gx1:
        return best, idx
    if dy != 0.0:
        ta = (gy0 - oy) / dy
        tb = (gy1 - oy) / dy
        t_in = max(t_in, min(ta, tb))
        t_out = min(t_out, max(ta, tb))
    elif oy < gy0 or oy > gy1:
        return best, idx
    if t_in > t_out:
        return best, idx
    ix = min(nx - 1, max(0, int(math.floor((ox + t_in * dx - gx0) / cell))))
    iy = min(ny - 1, max(0, int(math.floor((oy + t_in * dy - gy0) / cell))))
    step_x = 1 if dx > 0.0 else -1
    step_y = 1 if dy > 0.0 else -1
    while True:
        # Cell exits are recomputed from the origin each step, so no error accumulates.
        if dx > 0.0:
            tx = (gx0 + (ix + 1) * cell - ox) / dx
        elif dx < 0.0:
            tx = (gx0 + ix * cell - ox) / dx
        else:
            tx = np.inf
        if dy > 0.0:
            ty = (gy0 + (iy + 1) * cell - oy) / dy
        elif dy < 0.0:
            ty = (gy0 + iy * cell - oy) / dy
        else:
            ty = np.inf
        c = iy * nx + ix
        for q in range(cell_start[c], cell_start[c + 1]):
            j = cell_items[q]
            if tested[j] == ray_id:
                continue   # a long wall is binned in many cells: test it once per ray
            tested[j] = ray_id
            if not _sees(class_mask, seg_cls[j]):
                continue
            t = _ray_segment(ox, oy, dx, dy, segs[j, 0], segs[j, 1], segs[j, 2], segs[j, 3])
            if t < best or (t == best and (idx < 0 or j < idx)):
                best = t
                idx = j
        t_exit = min(tx, ty)
        # A segment binned in this cell may be hit beyond it, so stop only once the best hit lies
        # before the exit: every later cell starts at or after it.
        if idx >= 0 and best < t_exit - _SLACK_T:
            break
        if t_exit > t_out:
            break
        if tx <= ty:
            ix += step_x
            if ix < 0 or ix >= nx:
                break
        else:
            iy += step_y
            if iy < 0 or iy >= ny:
                break
    return best, idx


@njit(cache=True)
def cast_rays_grid(ox, oy, angles, max_range, segs, seg_cls, cell_start, cell_items,
                   gx0, gy0, cell, nx, ny, circles, circ_cls, class_mask):
    """Like cast_rays, with segments found through a grid from build_segment_grid (circles brute force)."""
    n = angles.shape[0]
    ranges = np.full(n, max_range)
    hit_cls = np.full(n, -1, dtype=np.int32)
    incidence = np.full(n, np.nan)
    tested = np.full(segs.shape[0], -1, dtype=np.int64)
    circ_idx = _visible_circles(ox, oy, max_range, circles, circ_cls, class_mask)
    for i in range(n):
        dx = math.cos(angles[i])
        dy = math.sin(angles[i])
        best, idx = _grid_nearest_segment(ox, oy, dx, dy, max_range, segs, seg_cls, class_mask,
                                          cell_start, cell_items, gx0, gy0, cell, nx, ny,
                                          tested, i)
        kind = 0 if idx >= 0 else -1
        for kk in range(circ_idx.shape[0]):
            k = circ_idx[kk]
            t = _ray_circle(ox, oy, dx, dy, circles[k, 0], circles[k, 1], circles[k, 2])
            if t < best or (t == best and kind < 0):
                best = t
                kind = 1
                idx = k
        if kind >= 0:
            ranges[i] = best
            hit_cls[i], incidence[i] = _finish_hit(ox, oy, dx, dy, best, kind, idx,
                                                   segs, seg_cls, circles, circ_cls)
    return ranges, hit_cls, incidence


# ---------------------------------------------------------------------------------------------
# Sensor rings on the robot's rim: sonar (wide cones, specular misses) and infrared.

@njit(cache=True)
def ring_echoes(x, y, theta, rim_radius, mount_angles, cone, n_sub, min_range, max_range,
                max_incidence, segs, seg_cls, circles, circ_cls, class_mask):
    """Per transducer on the rim, the shortest echoing sub-ray over its cone, clipped to [min, max].

    Each transducer at robot-frame angle mount_angles[k] sits at rim_radius facing outward and casts
    n_sub sub-rays evenly over its full opening `cone` (n_sub = 1: the axis only). A sub-ray echoes
    when the incidence at its nearest hit is below max_incidence[class] (a class beyond the array
    never echoes). Round obstacles (circles) always offer a facet facing the transducer: when a
    circle's centre lies inside the cone an extra ray is cast straight at it, so its echo comes from
    the ray closest to normal. No echo reads max_range.
    """
    n = mount_angles.shape[0]
    out = np.full(n, max_range)
    # One prefilter per scan: anything a transducer could reach lies within max_range of the rim.
    seg_idx = segments_near(x, y, max_range + rim_radius, segs, seg_cls, class_mask)
    half = 0.5 * cone
    for k in range(n):
        axis = theta + mount_angles[k]
        ax = math.cos(axis)
        ay = math.sin(axis)
        ox = x + rim_radius * ax
        oy = y + rim_radius * ay
        circ_idx = _visible_circles(ox, oy, max_range, circles, circ_cls, class_mask)
        shortest = np.inf
        n_extra = circ_idx.shape[0]
        for s in range(n_sub + n_extra):
            if s < n_sub:
                off = 0.0 if n_sub == 1 else -half + cone * s / (n_sub - 1)
                dx = math.cos(axis + off)
                dy = math.sin(axis + off)
            else:
                c = circ_idx[s - n_sub]
                vx = circles[c, 0] - ox
                vy = circles[c, 1] - oy
                dist = math.sqrt(vx * vx + vy * vy)
                if dist == 0.0:
                    continue
                # Angle between the axis and the centre direction, from dot and cross (no wrapping).
                if abs(math.atan2(ax * vy - ay * vx, ax * vx + ay * vy)) > half:
                    continue
                dx = vx / dist
                dy = vy / dist
            best, kind, idx = _nearest_hit(ox, oy, dx, dy, max_range, segs, seg_cls, seg_idx,
                                           circles, circ_cls, circ_idx)
            if kind < 0 or best >= shortest:
                continue
            cls, inc = _finish_hit(ox, oy, dx, dy, best, kind, idx, segs, seg_cls, circles, circ_cls)
            if cls < max_incidence.shape[0] and inc < max_incidence[cls]:
                shortest = best
        if shortest < np.inf:
            out[k] = min(max_range, max(min_range, shortest))
    return out


@njit(cache=True)
def laser_noise(r, gauss, u_drop, u_short, u_where, sigma_fixed, sigma_rel, dropout_prob, short_prob, min_range,
                max_range):
    """Noisy laser ranges from the true ones r and the scan's variates (sensors.Laser.add_noise): Gaussian
    noise on returns (sigma_fixed + sigma_rel r), a return dropped to max_range where u_drop < dropout_prob,
    a spurious short reading between min_range and the reading where u_short < short_prob; clipped to
    [min_range, max_range]. Element by element the arithmetic of the array form, so the same values."""
    n = r.shape[0]
    out = np.empty(n)
    for i in range(n):
        ri = r[i]
        hit = ri < max_range
        o = ri + gauss[i] * (sigma_fixed + sigma_rel * ri) if hit else max_range
        if hit and u_drop[i] < dropout_prob:
            o = max_range
        if u_short[i] < short_prob:
            o = min_range + u_where[i] * (min(ri, o) - min_range)
        out[i] = min(max(o, min_range), max_range)
    return out
