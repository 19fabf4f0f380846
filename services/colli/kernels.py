"""numba kernels of µDWA (§4.1): arcs against obstacle points, the velocity-space evaluation, virtual beams.

Arrays and scalars only; the wrappers in `services.colli.core` validate and convert. Frames: the robot
frame has x forward, y left; a velocity pair (v, w) drives the robot's centre along the circle of
radius v / w about (0, v / w) (a straight line when w = 0).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from shared.gridmaps import first_occupied

# JIT flags, in one place: cached; numpy's error model (no per-division zero checks: every division
# below is guarded or by a validated positive parameter).
# Helpers called per velocity pair are inlined: a call that passes arrays costs reference counting.
JIT = {"cache": True, "error_model": "numpy"}

_STRAIGHT_R = 1e5        # m: arcs of larger radius are driven as straight lines
_SQRT2 = math.sqrt(2.0)


# --------------------------------------------------------------------------------------------------
# Hard and soft constraints over a grid of velocities (§4.1.1)

@njit(inline="always", **JIT)
def _contact(x, y, r, straight, big_r, best):
    """The arc length (< best) at which the robot's centre, driving the arc of radius big_r (a left turn; a
    straight line if `straight`), comes within r of the point (x, y) outside r; else best."""
    if straight:
        if x > 0.0 and abs(y) <= r:
            d = x - math.sqrt(r * r - y * y)
            if d < best:
                best = d
        return best
    # On the circle about (0, R) the centre comes within r of the point iff | |p - c| - R | <= r,
    # i.e. | |p|^2 - r^2 - 2 y R | <= 2 R r.
    rho2 = x * x + y * y
    q = rho2 - r * r - 2.0 * y * big_r
    if abs(q) > 2.0 * big_r * r:
        return best
    # The centre enters the point's disc where the circle meets it first, turning counter-clockwise
    # from the start (0, -R) about the circle's centre: a circle-circle intersection, no trigonometry.
    ux, uy = x, y - big_r
    dc = math.sqrt(ux * ux + uy * uy)
    if dc < 1e-12:
        return best
    ux, uy = ux / dc, uy / dc
    a = (big_r * big_r - r * r + dc * dc) / (2.0 * dc)
    h = math.sqrt(max(big_r * big_r - a * a, 0.0))
    qx = a * ux + h * uy
    qy = a * uy - h * ux
    chord2 = qx * qx + (qy + big_r) * (qy + big_r)
    if chord2 >= best * best:
        return best           # the arc is never shorter than its chord
    alpha = math.atan2(qx, -qy)
    if alpha < -1e-9:
        alpha += 2.0 * math.pi
    elif alpha < 0.0:
        alpha = 0.0
    s = big_r * alpha
    return s if s < best else best


@njit(inline="always", **JIT)
def arc_distance_among(v, w, px, py, pr, pn, items, lo, hi, lb_l, lb_r, cap):
    """Distance along the arc of (v, w) until the robot's centre comes within pr[k] of point k, <= cap, over
    the points items[lo:hi] (indices in ascending pn): every point when the items are all of them in order;
    a curvature bin's (curvature_bins) gives the same value, every point the arc can reach being among them.

    Points must be sorted by pn = |p| - pr (ascending): no arc reaches a point sooner than that, so the
    scan stops at the first point that cannot beat the best contact found so far. A point is also passed
    over where the arc reaches it only beyond the best contact so far by the least bearing it lies at (lb_l
    for left turns, lb_r for right ones: 2 R lb along the arc, _bearing_lb, less _REACH_SLACK for rounding;
    bearings of 0 pass nothing over). Turning on the spot (v <= 0) moves no part of a round robot toward
    anything: cap. A point already within its radius blocks only motion toward it (x > 0): a robot touched
    from behind may drive off. One exit only: numba inlines it into the per-pair loops then.
    """
    best = cap
    if v <= 0.0:
        hi = lo
    straight = w == 0.0 or abs(v / w) > _STRAIGHT_R
    big_r = 0.0 if straight else abs(v / w)
    sgn = 1.0 if w >= 0.0 else -1.0      # mirror right turns onto left turns
    for m in range(lo, hi):
        k = items[m]
        if pn[k] >= best:
            break
        x = px[k]
        if pn[k] <= 0.0:
            if x > 0.0:
                best = 0.0
                break
            continue
        if 2.0 * big_r * (lb_l[k] if sgn > 0.0 else lb_r[k]) - _REACH_SLACK >= best:
            continue
        best = _contact(x, sgn * py[k], pr[k], straight, big_r, best)
    return best


@njit(**JIT)
def arc_distance(v, w, px, py, pr, pn, cap):
    """arc_distance_among over every point (in their order, no bearing bound)."""
    n = px.shape[0]
    return arc_distance_among(v, w, px, py, pr, pn, np.arange(n), 0, n, np.zeros(n), np.zeros(n), cap)


@njit(inline="always", **JIT)
def _squash(k):
    """A curvature mapped monotonically onto (-1, 1): k / (1 + |k|) (the bins' axis; cheaper than atan)."""
    return k / (1.0 + abs(k))


@njit(inline="always", **JIT)
def _unsquash(f):
    """|k| of a squashed curvature f (inf at |f| >= 1)."""
    a = abs(f)
    return a / (1.0 - a) if a < 1.0 else math.inf


_BINS = 48               # curvature bins of the velocity grid (evaluate_grid)
_BIN_SLACK = 1e-6        # of the squashed curvature (_squash) each point's bin range is widened by (rounding)
_REACH_SLACK = 0.01      # m: a point is left out of a bin only if every arc of it reaches it this far beyond cap


@njit(inline="always", **JIT)
def _bearing_lb(x, y, r, rho):
    """The least bearing (rad, in [0, pi)) from the origin of a point within r of (x, y) (rho = |(x, y)| > r)
    that lies on a left-turning circle through the origin (heading +x, so the circle lies in y >= 0 and a
    point on it at bearing b was reached after turning 2 b)."""
    beta = math.atan2(y, x)
    delta = math.asin(min(r / rho, 1.0))
    if beta - delta > 0.0:
        return beta - delta
    if beta + delta >= 0.0:
        return 0.0
    return beta - delta + 2.0 * math.pi        # below the x axis: only its far side, past a half turn


@njit(**JIT)
def curvature_bins(vs, ws, px, py, pr, pn, cap, nbins):
    """The points each curved arc of the grid can reach within cap, binned by the arc's curvature k = w / v.

    The centre on the circle of signed curvature k (radius 1 / |k| about (0, 1 / k)) comes within r of a
    point p outside r only if | |p|^2 - r^2 - 2 y / k | <= 2 r / |k|, i.e. k in [2 (y - r), 2 (y + r)] /
    (|p|^2 - r^2): each point is listed in the bins of _squash(k) this interval overlaps (widened for
    rounding), except where every arc of the bin meets it only beyond cap (a point on the circle at bearing
    b from the start lies 2 b / |k| along it: _bearing_lb); points within their radius are in every bin.
    Each bin's points are in ascending pn (the order arc_distance_among scans), so the scan over them gives
    arc_distance's value. Returns (lo, scale, start, items, lb_l, lb_r): the pair's bin is int((_squash(w / v) - lo) *
    scale) clipped to [0, nbins), its points items[start[b]:start[b + 1]]; lb_l, lb_r: each point's least
    bearing on a left and a right turn (_bearing_lb; 0 for points within their radius)."""
    lo, hi = math.inf, -math.inf
    for i in range(vs.shape[0]):
        v = vs[i]
        if v <= 0.0:
            continue
        for j in range(ws.shape[0]):
            w = ws[j]
            if w == 0.0 or abs(v / w) > _STRAIGHT_R:
                continue
            f = _squash(w / v)
            lo = min(lo, f)
            hi = max(hi, f)
    if not lo <= hi:
        lo, hi = 0.0, 0.0
    scale = nbins / (hi - lo) if hi > lo else 0.0
    # each bin's largest |k| (its arcs' smallest radius) and which way its arcs turn
    k_max = np.empty(nbins)
    turn = np.empty(nbins, dtype=np.int64)        # 1 left, -1 right, 0 both
    for b in range(nbins):
        fa = lo + b / scale - _BIN_SLACK if scale > 0.0 else lo - _BIN_SLACK
        fb = lo + (b + 1) / scale + _BIN_SLACK if scale > 0.0 else hi + _BIN_SLACK
        fa, fb = max(fa, -1.0), min(fb, 1.0)
        k_max[b] = max(_unsquash(fa), _unsquash(fb)) * (1.0 + 1e-6) + 1e-6
        turn[b] = 1 if fa > 0.0 else (-1 if fb < 0.0 else 0)
    n = px.shape[0]
    b0 = np.empty(n, dtype=np.int64)
    b1 = np.empty(n, dtype=np.int64)
    lb_l = np.zeros(n)
    lb_r = np.zeros(n)
    for k in range(n):
        a2 = px[k] * px[k] + py[k] * py[k] - pr[k] * pr[k]
        if pn[k] <= 0.0 or a2 < 1e-6:
            b0[k], b1[k] = 0, nbins - 1
            continue
        k_lo, k_hi = 2.0 * (py[k] - pr[k]) / a2, 2.0 * (py[k] + pr[k]) / a2
        f_lo = _squash(k_lo - 1e-9 * (abs(k_lo) + 1.0)) - _BIN_SLACK
        f_hi = _squash(k_hi + 1e-9 * (abs(k_hi) + 1.0)) + _BIN_SLACK
        if f_hi < lo or f_lo > hi:
            b0[k], b1[k] = 0, -1
            continue
        b0[k] = min(max(int(math.floor((f_lo - lo) * scale)), 0), nbins - 1)
        b1[k] = min(max(int(math.floor((f_hi - lo) * scale)), 0), nbins - 1)
        rho = pn[k] + pr[k]
        lb_l[k] = _bearing_lb(px[k], py[k], pr[k], rho)
        lb_r[k] = _bearing_lb(px[k], -py[k], pr[k], rho)
    reach = cap + _REACH_SLACK
    count = np.zeros(nbins + 1, dtype=np.int64)
    for k in range(n):
        for b in range(b0[k], b1[k] + 1):
            lb = lb_l[k] if turn[b] == 1 else (lb_r[k] if turn[b] == -1 else min(lb_l[k], lb_r[k]))
            if 2.0 * lb < reach * k_max[b]:
                count[b + 1] += 1
    start = np.cumsum(count)
    fill = start[:nbins].copy()
    items = np.empty(start[nbins], dtype=np.int64)
    for k in range(n):
        for b in range(b0[k], b1[k] + 1):
            lb = lb_l[k] if turn[b] == 1 else (lb_r[k] if turn[b] == -1 else min(lb_l[k], lb_r[k]))
            if 2.0 * lb < reach * k_max[b]:
                items[fill[b]] = k
                fill[b] += 1
    return lo, scale, start, items, lb_l, lb_r


@njit(inline="always", **JIT)
def heading_error(v, w, t, tx, ty):
    """The target's bearing (rad) from the pose reached after driving (v, w) for t seconds from the origin.

    The target is expressed in the predicted robot frame, so one atan2 gives the error already wrapped.
    """
    th = w * t
    c, s = math.cos(th), math.sin(th)
    if abs(w) < 1e-9:
        x, y = v * t, 0.0
    else:
        r = v / w
        x, y = r * s, r * (1.0 - c)
    dx, dy = tx - x, ty - y
    return math.atan2(c * dy - s * dx, c * dx + s * dy)


@njit(**JIT)
def evaluate_grid(vs, ws, px, py, pr, pn, cap, tx, ty, has_target, dt, t_react, acc_t, acc_w, v_ref,
                  alpha, beta, gamma, acc_comfort, dist, score):
    """For every (vs[i], ws[j]): dist[i, j] along its arc and score[i, j] (NaN where inadmissible).

    Safety (hard): the robot, after driving the pair for t_react, must stop on the same arc before the
    first contact, braking translation and rotation together (the slower of the two sets the stopping
    time). Objective (soft): alpha * heading + beta * clearance + gamma * velocity, heading measured at
    the pose reached after dt and half the stopping time. Speed counts only up to what a gentle stop
    (acc_comfort) within the free arc allows; beyond it, it counts against the pair (slow down early
    rather than brake hard at the last moment).
    """
    # Each curved arc scans only the points its curvature can reach (curvature_bins): the same distances.
    f_lo, scale, start, items, lb_l, lb_r = curvature_bins(vs, ws, px, py, pr, pn, cap, _BINS)
    n = px.shape[0]
    every, no_lb = np.arange(n), np.zeros(n)      # straight arcs (and turns on the spot) scan every point
    for i in range(vs.shape[0]):
        v = vs[i]
        for j in range(ws.shape[0]):
            w = ws[j]
            if v <= 0.0 or w == 0.0 or abs(v / w) > _STRAIGHT_R:
                d = arc_distance_among(v, w, px, py, pr, pn, every, 0, n, no_lb, no_lb, cap)
            else:
                b = min(max(int((_squash(w / v) - f_lo) * scale), 0), _BINS - 1)
                d = arc_distance_among(v, w, px, py, pr, pn, items, start[b], start[b + 1], lb_l, lb_r, cap)
            dist[i, j] = d
            t_stop = max(v / acc_t, abs(w) / acc_w)
            need = v * t_react + 0.5 * v * t_stop
            if need > d + 1e-9:
                score[i, j] = np.nan
                continue
            heading = 0.0
            if has_target:
                heading = 1.0 - abs(heading_error(v, w, dt + 0.5 * t_stop, tx, ty)) / math.pi
            v_easy = math.sqrt(2.0 * acc_comfort * d)
            speed = v if v <= v_easy else 2.0 * v_easy - v
            score[i, j] = alpha * heading + beta * (d / cap) + gamma * (speed / v_ref)


@njit(**JIT)
def thin_contour(x, y, spacing, keep):
    """Mark a subset of points given in scan order such that consecutive kept points lie at most
    `spacing` apart wherever the scan itself does (both ends of every jump are kept).

    A disc of radius r then reaches at most r - sqrt(r^2 - spacing^2 / 4) deeper between two kept
    points than the full set allows: 4 mm for r = 0.32 m and spacing = 0.1 m.
    """
    n = x.shape[0]
    keep[:] = False
    if n == 0:
        return
    s2 = spacing * spacing
    keep[0] = True
    last = 0
    for i in range(1, n):
        dx, dy = x[i] - x[last], y[i] - y[last]
        if dx * dx + dy * dy <= s2:
            continue
        if i - 1 != last:
            keep[i - 1] = True
            last = i - 1
            dx, dy = x[i] - x[last], y[i] - y[last]
        if dx * dx + dy * dy > s2:
            keep[i] = True
            last = i
    keep[n - 1] = True


@njit(**JIT)
def laser_endpoints(ranges, angles, range_max, r_min, reach, jump, spacing, mx, my, mth, out):
    """Laser returns as obstacle points: out[:n] (robot frame after the motion (mx, my, mth)), n returned.

    A return counts if it is finite, below range_max, beyond r_min, within reach, and confirmed by a beam
    beside it (|r_i - r_j| <= jump + 5 % of r_i, the scan wrapping round); along each contour the points
    are thinned to `spacing` (thin_contour), then moved by the motion.
    """
    n = ranges.shape[0]
    xs = np.empty(n)
    ys = np.empty(n)
    m = 0
    for i in range(n):
        r = ranges[i]
        if not (np.isfinite(r) and r < range_max - 1e-6 and r > r_min and r <= reach):
            continue
        if jump > 0.0 and n >= 3:
            tol = jump + 0.05 * r
            left = ranges[i - 1] if i > 0 else ranges[n - 1]
            right = ranges[i + 1] if i < n - 1 else ranges[0]
            if not (abs(left - r) <= tol or abs(right - r) <= tol):
                continue
        xs[m] = r * math.cos(angles[i])
        ys[m] = r * math.sin(angles[i])
        m += 1
    keep = np.ones(m, dtype=np.bool_)
    if spacing > 0.0 and m >= 3:
        thin_contour(xs[:m], ys[:m], spacing, keep)
    c, s = math.cos(mth), math.sin(mth)
    k = 0
    for i in range(m):
        if keep[i]:
            out[k, 0] = mx + c * xs[i] - s * ys[i]
            out[k, 1] = my + s * xs[i] + c * ys[i]
            k += 1
    return k


@njit(**JIT)
def rim_echo_points(ranges, angles, range_max, rim, offsets, mx, my, mth, out):
    """Echoes of sensors on the rim (sonar, infrared) as points: each echo at its range from the sensor
    along every offset of its cone, moved by the motion; out[:n], n returned."""
    c, s = math.cos(mth), math.sin(mth)
    k = 0
    for i in range(ranges.shape[0]):
        r = ranges[i]
        if not (np.isfinite(r) and r < range_max - 1e-6 and r >= 0.0):
            continue
        bx, by = rim * math.cos(angles[i]), rim * math.sin(angles[i])
        for j in range(offsets.shape[0]):
            a = angles[i] + offsets[j]
            x, y = bx + r * math.cos(a), by + r * math.sin(a)
            out[k, 0] = mx + c * x - s * y
            out[k, 1] = my + s * x + c * y
            k += 1
    return k


@njit(**JIT)
def segments_clear(px, py, pr, cx, cy, clear):
    """clear[j]: the straight line from the origin to (cx[j], cy[j]) keeps at least pr[k] from every point k."""
    for j in range(cx.shape[0]):
        ex, ey = cx[j], cy[j]
        l2 = ex * ex + ey * ey
        ok = True
        for k in range(px.shape[0]):
            u = (px[k] * ex + py[k] * ey) / l2 if l2 > 0.0 else 0.0
            u = min(1.0, max(0.0, u))
            dx, dy = px[k] - u * ex, py[k] - u * ey
            if dx * dx + dy * dy < pr[k] * pr[k]:
                ok = False
                break
        clear[j] = ok


# --------------------------------------------------------------------------------------------------
# Virtual sensors (§4.1.2): the ideal distance to the nearest map obstacle, per pose and beam

@njit(**JIT)
def _cast(occ, clear, x0, y0, res, ox, oy, dx, dy, max_range):
    """Distance from (ox, oy) along (dx, dy) to the first occupied cell, <= max_range (0 if inside one or
    beyond the grid; the grid's rim counts as occupied): shared.gridmaps.first_occupied, jumping through
    free space by `clear`."""
    what, t_in, _ = first_occupied(occ, x0, y0, res, ox, oy, dx, dy, max_range, clear)
    return min(t_in, max_range)       # INSIDE and OUTSIDE: 0


@njit(**JIT)
def cast_beams(occ, clear, x0, y0, res, poses, beam_angles, max_range, out):
    """out[k, b]: the ideal reading of beam b (robot-frame angle) from pose k (x, y, theta), eq. 21's dist.

    A pose farther than max_range from everything occupied reads max_range on every beam at once.
    """
    ny, nx = occ.shape
    ca = np.cos(beam_angles)
    sa = np.sin(beam_angles)
    for k in range(poses.shape[0]):
        ox, oy, th = poses[k, 0], poses[k, 1], poses[k, 2]
        fx = (ox - x0) / res
        fy = (oy - y0) / res
        if 0.0 <= fx < nx and 0.0 <= fy < ny and clear[int(fy), int(fx)] - _SQRT2 * res >= max_range:
            out[k, :] = max_range
            continue
        c, s = math.cos(th), math.sin(th)
        for b in range(beam_angles.shape[0]):
            dx = c * ca[b] - s * sa[b]
            dy = s * ca[b] + c * sa[b]
            out[k, b] = _cast(occ, clear, x0, y0, res, ox, oy, dx, dy, max_range)


@njit(**JIT)
def conservative_readings(dists, weights, tail, out):
    """Eq. 24 per beam: o* = sup{o : P(X > o) >= 1 - tail}, with P(X = o) a weighted sum of Diracs (eq. 22).

    P(X > o) steps down by w_k at each d_k; the supremum is the smallest d whose cumulative weight,
    counted in increasing order of distance, exceeds the tail. Weights must sum to 1.
    """
    nk, nb = dists.shape
    for b in range(nb):
        order = np.argsort(dists[:, b])
        c = 0.0
        out[b] = dists[order[nk - 1], b]
        for i in range(nk):
            k = order[i]
            c += weights[k]
            if c > tail + 1e-12:
                out[b] = dists[k, b]
                break


# --------------------------------------------------------------------------------------------------
# People (§5.3): the speed that stops short of every person ahead

@njit(**JIT)
def stop_short_speeds(x, y, closing, keep, stop, t, a, v_hi, iters):
    """The least over people k of the highest v with left_k(v) >= 0 (people.stop_short_speed), found by
    `iters` bisections of [0, v_hi]; inf if v_hi itself is fine for everyone, 0 for those already too close
    (left_k(0) < 0) or to stop for (stop[k]). left_k(v): the distance still left to person k (ahead at x[k],
    |y[k]| beside the line) when the robot stands after driving at v, less what they walk meanwhile at
    closing[k] and the room kept[k]: d(v) = v t + v^2 / 2a, left = (|y| if d >= x else |(x - d, y)|)
    - closing (t + v / a) - keep. Per person the same arithmetic as the vectorised form, so the same value."""
    best = math.inf
    for k in range(x.shape[0]):
        xk, yk, ck, kk = x[k], y[k], closing[k], keep[k]
        d = v_hi * t + v_hi * v_hi / (2.0 * a)
        left = (yk if d >= xk else math.hypot(xk - d, yk)) - ck * (t + v_hi / a) - kk
        if left >= 0.0:
            continue                       # free: inf
        left0 = (yk if 0.0 >= xk else math.hypot(xk - 0.0, yk)) - ck * (t + 0.0 / a) - kk
        if left0 < 0.0 or stop[k]:
            v = 0.0
        else:
            lo, hi = 0.0, v_hi
            for _ in range(iters):
                mid = 0.5 * (lo + hi)
                d = mid * t + mid * mid / (2.0 * a)
                left = (yk if d >= xk else math.hypot(xk - d, yk)) - ck * (t + mid / a) - kk
                if left >= 0.0:
                    lo = mid
                else:
                    hi = mid
            v = lo
        if v < best:
            best = v
    return best



# --------------------------------------------------------------------------------------------------
# Small per-cycle helpers

@njit(**JIT)
def far_from_solids(clear, x0, y0, res, x, y, c, s, moved, xy, above, out):
    """out[k]: point k lies in the grid and its cell's clearance (m to the nearest known solid) exceeds
    `above`; the points are given in the frame of the pose (x, y) with heading cos c, sin s (moved) or in the
    grid's frame. The transform and the cell are shared.geometry's transform_points and world_to_cell, term
    by term."""
    ny, nx = clear.shape
    for k in range(xy.shape[0]):
        px, py = xy[k, 0], xy[k, 1]
        if moved:
            wx = x + c * px - s * py
            wy = y + s * px + c * py
        else:
            wx, wy = px, py
        ix = int(math.floor((wx - x0) / res))
        iy = int(math.floor((wy - y0) / res))
        out[k] = 0 <= ix < nx and 0 <= iy < ny and clear[iy, ix] > above


@njit(**JIT)
def best_pair(score):
    """The flat index of the largest score, the first of equal ones, NaN (inadmissible) passed over: that of
    np.nanargmax; -1 if every score is NaN."""
    best, at = -np.inf, -1
    flat = score.ravel()
    for k in range(flat.shape[0]):
        v = flat[k]
        if v > best:
            best, at = v, k
    return at


@njit(**JIT)
def within_reach(xy, radius, reach, keep):
    """keep[k]: |xy[k]| <= reach + radius[k] (np.hypot's distance; NaN: no); returns how many are kept."""
    n = 0
    for k in range(xy.shape[0]):
        keep[k] = math.hypot(xy[k, 0], xy[k, 1]) <= reach + radius[k]
        n += keep[k]
    return n
