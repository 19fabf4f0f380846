"""numba kernels of grid Markov localization (§3.1): arrays and scalars in, arrays out.

Validation and conversion happen in the callers (core.py, state_space.py, sensor_model.py). States are
flat indices s = c * n_theta + k over the free cells c of the state grid and its headings k.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba import prange

from shared.gridmaps import HIT, INSIDE, NO_CLEAR, first_occupied

JIT = {"cache": True, "nogil": True}
PARALLEL = {"cache": True, "nogil": True, "parallel": True}
PARALLEL_MIN = 200_000       # below this many states a parallel loop costs more than it saves (its barriers
#                              take milliseconds once the 2 cores are shared with the rest of the system)


# --------------------------------------------------------------------------------------------------
# small helpers
# --------------------------------------------------------------------------------------------------

@numba.njit(**JIT)
def normal_cdf(x: np.ndarray) -> np.ndarray:
    """Φ(x) elementwise, float64."""
    out = np.empty(x.shape[0])
    for i in range(x.shape[0]):
        out[i] = 0.5 * math.erfc(-x[i] / math.sqrt(2.0))
    return out


# --------------------------------------------------------------------------------------------------
# dist(ξ): ray tracing in the CAD map (§3.1.2)
# --------------------------------------------------------------------------------------------------

@numba.njit(**JIT)
def _cast(solid, ox, oy, res, x, y, dx, dy, max_range):
    """Distance along (dx, dy) from (x, y) to the surface in the first solid cell of `solid` (the shared grid
    traversal, shared.gridmaps.first_occupied), capped at max_range; max_range from outside the grid."""
    what, t_in, t_out = first_occupied(solid, ox, oy, res, x, y, dx, dy, max_range, NO_CLEAR)
    if what == INSIDE:
        return 0.0
    if what == HIT:
        # the raster marks every cell the outline passes through, so the surface lies somewhere in
        # this cell: the middle of the ray's way through it is the unbiased guess
        return min(0.5 * (t_in + t_out), max_range)
    return max_range


@numba.njit(**PARALLEL)
def raytrace_table(solid, ox, oy, res, px, py, dir_angles, max_range, offset, out):
    """out[c, d] = dist in cm from (px[c], py[c]) along world direction dir_angles[d], minus `offset` (the
    sensor's mounting radius), capped at max_range; uint16."""
    n = px.shape[0]
    nd = dir_angles.shape[0]
    cs = np.cos(dir_angles)
    sn = np.sin(dir_angles)
    cap = int(round(max_range * 100.0))
    for c in prange(n):
        for d in range(nd):
            r = _cast(solid, ox, oy, res, px[c], py[c], cs[d], sn[d], max_range)
            if r >= max_range:
                out[c, d] = cap
            else:
                v = int(round((r - offset) * 100.0))
                out[c, d] = min(max(v, 0), cap)


@numba.njit(**PARALLEL)
def cone_min(table, half_width, cap, out):
    """out[c, d] = min of table[c, d - h .. d + h] (circular): the first echo inside a sonar's cone."""
    n, nd = table.shape
    for c in prange(n):
        for d in range(nd):
            m = cap
            for j in range(-half_width, half_width + 1):
                v = table[c, (d + j) % nd]
                if v < m:
                    m = v
            out[c, d] = m


@numba.njit(**PARALLEL)
def clearance_ok(solid, ox, oy, res, px, py, radius, out):
    """out[c] = True when no solid cell centre of `solid` lies within `radius` of (px[c], py[c])."""
    ny, nx = solid.shape
    r2 = radius * radius
    w = int(math.ceil(radius / res)) + 1
    for c in prange(px.shape[0]):
        cx = int(math.floor((px[c] - ox) / res))
        cy = int(math.floor((py[c] - oy) / res))
        ok = True
        for iy in range(max(cy - w, 0), min(cy + w + 1, ny)):
            if not ok:
                break
            yc = oy + (iy + 0.5) * res - py[c]
            for ix in range(max(cx - w, 0), min(cx + w + 1, nx)):
                if solid[iy, ix]:
                    xc = ox + (ix + 0.5) * res - px[c]
                    if xc * xc + yc * yc <= r2:
                        ok = False
                        break
        out[c] = ok


@numba.njit(**JIT)
def _minmod(v, m, p, has_m, has_p):
    """The slope limiter of numerical analysis: the smaller one-sided difference if both agree in sign,
    0 at an extremum; a one-sided difference where only one neighbour exists."""
    if has_m and has_p:
        a = v - m
        b = p - v
        if a * b <= 0.0:
            return 0.0
        return a if abs(a) < abs(b) else b
    if has_p:
        return p - v
    if has_m:
        return v - m
    return 0.0


@numba.njit(**PARALLEL)
def cell_spread(table, index, cell_ix, cell_iy, steps_per_heading, out):
    """out[c, d]: standard deviation (table units) of dist across state cell c, heading and direction d.

    dist is taken as linear inside the cell, with slopes in x, y and direction from the neighbouring cells
    and directions, limited by minmod so that a jump on one side (the end of a wall, the edge of an
    exhibit) does not count as a slope: the robust parts of the mixture handle such readings. A uniform
    offset over a cell of width 1 has variance 1/12; a heading cell spans `steps_per_heading` table
    directions.
    """
    n, nd = table.shape
    ny, nx = index.shape
    for c in prange(n):
        ix = cell_ix[c]
        iy = cell_iy[c]
        xm = index[iy, ix - 1] if ix > 0 else -1
        xp = index[iy, ix + 1] if ix + 1 < nx else -1
        ym = index[iy - 1, ix] if iy > 0 else -1
        yp = index[iy + 1, ix] if iy + 1 < ny else -1
        for d in range(nd):
            v = float(table[c, d])
            gx = _minmod(v, float(table[max(xm, 0), d]), float(table[max(xp, 0), d]), xm >= 0, xp >= 0)
            gy = _minmod(v, float(table[max(ym, 0), d]), float(table[max(yp, 0), d]), ym >= 0, yp >= 0)
            gt = _minmod(v, float(table[c, (d - 1) % nd]), float(table[c, (d + 1) % nd]), True, True)
            gt *= steps_per_heading
            out[c, d] = math.sqrt((gx * gx + gy * gy + gt * gt) / 12.0)


@numba.njit(**JIT)
def flood_fill(free, seed_ix, seed_iy):
    """Cells of `free` 4-connected to the seed cell (bool, same shape)."""
    ny, nx = free.shape
    out = np.zeros((ny, nx), dtype=np.bool_)
    if seed_ix < 0 or seed_iy < 0 or seed_ix >= nx or seed_iy >= ny or not free[seed_iy, seed_ix]:
        return out
    stack = np.empty(nx * ny, dtype=np.int64)
    top = 0
    stack[top] = seed_iy * nx + seed_ix
    top += 1
    out[seed_iy, seed_ix] = True
    while top > 0:
        top -= 1
        v = stack[top]
        iy = v // nx
        ix = v - iy * nx
        for k in range(4):
            jx = ix + (1 if k == 0 else (-1 if k == 1 else 0))
            jy = iy + (1 if k == 2 else (-1 if k == 3 else 0))
            if 0 <= jx < nx and 0 <= jy < ny and free[jy, jx] and not out[jy, jx]:
                out[jy, jx] = True
                stack[top] = jy * nx + jx
                top += 1
    return out


# --------------------------------------------------------------------------------------------------
# perception: log P(o | ξ) for a set of states (§3.1.2, eq. 4)
# --------------------------------------------------------------------------------------------------

@numba.njit(**JIT)
def _state_loglik(s, n_theta, dist, dir_idx, zbins, beams, logp):
    c = s // n_theta
    k = s - c * n_theta
    acc = 0.0
    for j in range(beams.shape[0]):
        i = beams[j]
        acc += logp[zbins[i], dist[c, dir_idx[k, i]]]
    return acc


@numba.njit(**PARALLEL)
def _scan_loglik_par(states, n_theta, dist, dir_idx, zbins, beams, logp, out):
    for j in prange(states.shape[0]):
        out[j] = _state_loglik(states[j], n_theta, dist, dir_idx, zbins, beams, logp)


@numba.njit(**JIT)
def _scan_loglik_seq(states, n_theta, dist, dir_idx, zbins, beams, logp, out):
    for j in range(states.shape[0]):
        out[j] = _state_loglik(states[j], n_theta, dist, dir_idx, zbins, beams, logp)


@numba.njit(**PARALLEL)
def scan_loglik_all(n_free, n_theta, dist, offsets, step, zbins, beams, logp, out):
    """scan_loglik for every state of the grid (the global update), when beam i at heading k looks along
    table direction (offsets[i] + k * step) mod n_dirs: per free cell, two beams at a time, a strided walk
    through the cell's row of dist (kept in cache, doubled to avoid the wrap-around)."""
    nd = dist.shape[1]
    nb = beams.shape[0]
    for c in prange(n_free):
        row = np.empty(2 * nd, dtype=np.int32)
        for d in range(nd):
            row[d] = dist[c, d]
            row[d + nd] = dist[c, d]
        acc = np.zeros(n_theta, dtype=np.float32)
        j = 0
        while j + 1 < nb:
            l1 = logp[zbins[beams[j]]]
            l2 = logp[zbins[beams[j + 1]]]
            o1 = offsets[beams[j]]
            o2 = offsets[beams[j + 1]]
            for k in range(n_theta):
                acc[k] += l1[row[o1 + k * step]] + l2[row[o2 + k * step]]
            j += 2
        if j < nb:
            l1 = logp[zbins[beams[j]]]
            o1 = offsets[beams[j]]
            for k in range(n_theta):
                acc[k] += l1[row[o1 + k * step]]
        base = c * n_theta
        for k in range(n_theta):
            out[base + k] = acc[k]


@numba.njit(**JIT)
def best_headings(cells, n_theta, dist, offsets, step, zbins, beams, logp, out):
    """out[j]: the state of cell cells[j] at its most likely heading under the given beams, when beam i at
    heading k looks along table direction (offsets[i] + k * step) mod n_dirs (the coarse step of a sampled
    global search: every heading of one cell reads one row of dist, kept in cache and doubled to avoid the
    wrap-around, as scan_loglik_all does)."""
    nd = dist.shape[1]
    nb = beams.shape[0]
    row = np.empty(2 * nd, dtype=np.int32)
    acc = np.empty(n_theta, dtype=np.float32)
    for j in range(cells.shape[0]):
        c = cells[j]
        for d in range(nd):
            row[d] = dist[c, d]
            row[d + nd] = dist[c, d]
        acc[:] = 0.0
        for b in range(nb):
            lb = logp[zbins[beams[b]]]
            o = offsets[beams[b]]
            for k in range(n_theta):
                acc[k] += lb[row[o + k * step]]
        best = -np.inf
        bk = 0
        for k in range(n_theta):
            if acc[k] > best:
                best = acc[k]
                bk = k
        out[j] = c * n_theta + bk


@numba.njit(**JIT)
def best_headings_idx(cells, n_theta, dist, dir_idx, zbins, beams, logp, out):
    """best_headings for any beam directions: beam i at heading k looks along table direction dir_idx[k, i]."""
    nb = beams.shape[0]
    for j in range(cells.shape[0]):
        c = cells[j]
        best = -np.inf
        bk = 0
        for k in range(n_theta):
            acc = 0.0
            for b in range(nb):
                i = beams[b]
                acc += logp[zbins[i], dist[c, dir_idx[k, i]]]
            if acc > best:
                best = acc
                bk = k
        out[j] = c * n_theta + bk


@numba.njit(**JIT)
def _log_posterior_seq(p, ll, weight, same_prior):
    """_log_posterior_par in one chunk, without a parallel region (whose barriers cost milliseconds when
    the cores are busy with other processes, for a belief of a few states)."""
    n = ll.shape[0]
    top = -np.inf
    for j in range(n):
        v = weight * ll[j]
        if not same_prior:
            v += math.log(p[j])
        ll[j] = v
        if v > top:
            top = v
    t = 0.0
    for j in range(n):
        e = math.exp(ll[j] - top)
        ll[j] = e
        t += e
    return top, t


@numba.njit(**PARALLEL)
def _log_posterior_par(p, ll, weight, same_prior, n_chunks):
    n = ll.shape[0]
    size = (n + n_chunks - 1) // n_chunks
    mx = np.full(n_chunks, -np.inf)
    for ch in prange(n_chunks):
        lo = ch * size
        hi = min(n, lo + size)
        m = -np.inf
        for j in range(lo, hi):
            v = weight * ll[j]
            if not same_prior:
                v += math.log(p[j])
            ll[j] = v
            if v > m:
                m = v
        mx[ch] = m
    top = np.max(mx)
    tot = np.zeros(n_chunks)
    for ch in prange(n_chunks):
        lo = ch * size
        hi = min(n, lo + size)
        t = 0.0
        for j in range(lo, hi):
            e = math.exp(ll[j] - top)
            ll[j] = e
            t += e
        tot[ch] = t
    return top, np.sum(tot)


def posterior(p: np.ndarray, ll: np.ndarray, weight: float, same_prior: bool) -> tuple[float, float]:
    """In place: ll <- exp(log p + weight * ll - max) (the unnormalised posterior of eq. 4, scaled so its
    largest value is 1). Returns (the max it was scaled by, the sum). `same_prior`: every p is equal, so
    log p is a constant that normalisation removes anyway."""
    if ll.shape[0] < PARALLEL_MIN:
        return _log_posterior_seq(p, ll, float(weight), bool(same_prior))
    return _log_posterior_par(p, ll, float(weight), bool(same_prior), 16)


def uniform_offsets(dir_idx: np.ndarray, n_dirs: int) -> tuple[np.ndarray, int] | None:
    """(offsets, step) when dir_idx[k, i] == (offsets[i] + k * step) % n_dirs for every k and i, else None."""
    n_theta = dir_idx.shape[0]
    if n_dirs % n_theta:
        return None
    step = n_dirs // n_theta
    offsets = dir_idx[0].astype(np.int64)
    expect = (offsets[None, :] + step * np.arange(n_theta)[:, None]) % n_dirs
    if not np.array_equal(expect, dir_idx):
        return None
    return offsets, step


def scan_loglik(states, n_theta, dist, dir_idx, zbins, beams, logp, out):
    """out[j] = sum over the used beams of log P(o_i | dist(ξ_j, i)) for each state ξ_j."""
    if states.shape[0] >= PARALLEL_MIN:
        _scan_loglik_par(states, n_theta, dist, dir_idx, zbins, beams, logp, out)
    else:
        _scan_loglik_seq(states, n_theta, dist, dir_idx, zbins, beams, logp, out)


# --------------------------------------------------------------------------------------------------
# per-beam statistics under the belief: entropy gain, P_short, P_long (§3.1.6)
# --------------------------------------------------------------------------------------------------

@numba.njit(**JIT)
def _beam_stats_chunk(states, p, n_theta, dist, dir_idx, zbins, beams, stats, lo, hi, acc):
    nb = beams.shape[0]
    for j in range(lo, hi):
        ps = p[j]
        if ps <= 0.0:
            continue
        lps = math.log(ps)
        s = states[j]
        c = s // n_theta
        k = s - c * n_theta
        for i in range(nb):
            b = beams[i]
            z = zbins[b]
            d = dist[c, dir_idx[k, b]]
            q = ps * stats[z, d, 0]
            acc[i, 0] += q
            acc[i, 1] += q * (lps + stats[z, d, 1])
            acc[i, 2] += ps * stats[z, d, 2]
            acc[i, 3] += ps * stats[z, d, 3]


@numba.njit(**PARALLEL)
def _beam_stats_par(states, p, n_theta, dist, dir_idx, zbins, beams, stats, n_chunks):
    n = states.shape[0]
    acc = np.zeros((n_chunks, beams.shape[0], 4))
    size = (n + n_chunks - 1) // n_chunks
    for ch in prange(n_chunks):
        lo = ch * size
        _beam_stats_chunk(states, p, n_theta, dist, dir_idx, zbins, beams, stats, lo, min(n, lo + size), acc[ch])
    return acc


@numba.njit(**JIT)
def _beam_stats_seq(states, p, n_theta, dist, dir_idx, zbins, beams, stats):
    acc = np.zeros((1, beams.shape[0], 4))
    _beam_stats_chunk(states, p, n_theta, dist, dir_idx, zbins, beams, stats, 0, states.shape[0], acc[0])
    return acc


def beam_stats(states, p, n_theta, dist, dir_idx, zbins, stats, n_chunks=16, beams=None):
    """Per beam i of `beams` (default: every beam of zbins), summed over states weighted by p:
    [P^w, P^w * log(p P^w), P_short, P_long]. The beams are indices into zbins and dir_idx's columns (not
    a copy of those columns: a belief of a few states costs little more than the call).

    Returns (chunks, len(beams), 4) partial sums (one row per parallel chunk; the caller adds them up).
    """
    if beams is None:
        beams = np.arange(zbins.shape[0], dtype=np.int64)
    if states.shape[0] >= PARALLEL_MIN:
        return _beam_stats_par(states, p, n_theta, dist, dir_idx, zbins, beams, stats, n_chunks)
    return _beam_stats_seq(states, p, n_theta, dist, dir_idx, zbins, beams, stats)


# --------------------------------------------------------------------------------------------------
# motion: the belief convolved with P(ξ | ξ', o) (§3.1.3, eq. 7)
# --------------------------------------------------------------------------------------------------

@numba.njit(**JIT)
def motion_deposit(states, mass, off, n_theta, cell_x, cell_y, index, ox, oy, res, theta0, dtheta,
                   tx, ty, trans, rot, nodes_t, w_t, nodes_l, w_l, nodes_r, w_r, acc, mom, mark, touched):
    """Move each state's mass by the robot-frame motion and spread it over the motion model's nodes.

    A state's mass sits at its centroid, the cell centre plus `off[j]` (dx, dy, dθ); the motion is a
    translation `trans` in direction (tx, ty) of the robot frame, then a rotation `rot`. Nodes e_t (along
    the motion), e_l (across it) and e_r (rotation) send mass * w_t * w_l * w_r to
        x' = x + (trans + e_t) cos(h) - e_l sin(h),  h = θ + φ + e_r / 2,  θ' = θ + rot + e_r
    (a heading error accumulating along the path bends the spread into the banana of Fig. 6). Each node's
    mass goes whole to the one state containing x', θ', and its first moment about that state's centre goes
    with it (mom): the centroids keep the sub-cell remainder, so the belief spreads by the nodes' variance
    (the model's) and no more, however small the step. Mass reaching a cell that is not free is lost.
    Returns (number of touched states, mass lost). `acc`, `mom`, `mark` and `touched` are scratch arrays
    over all states; the caller gathers and clears them (gather_moments).
    """
    ny, nx = index.shape
    n_touched = 0
    lost = 0.0
    phi = math.atan2(ty, tx)
    two_pi = 2.0 * math.pi
    for j in range(states.shape[0]):
        m = mass[j]
        if m <= 0.0:
            continue
        s = states[j]
        c = s // n_theta
        k = s - c * n_theta
        th = theta0 + (k + 0.5) * dtheta + off[j, 2]
        x0 = cell_x[c] + off[j, 0]
        y0 = cell_y[c] + off[j, 1]
        for b in range(nodes_r.shape[0]):
            er = nodes_r[b]
            head = th + phi + 0.5 * er
            ch = math.cos(head)
            sh = math.sin(head)
            t = th + rot + er
            kt = int(math.floor((t - theta0) / dtheta))
            dt_off = t - (theta0 + (kt + 0.5) * dtheta)
            kk = kt % n_theta
            for a in range(nodes_t.shape[0]):
                dist = trans + nodes_t[a]
                wa = m * w_t[a] * w_r[b]
                for e in range(nodes_l.shape[0]):
                    w = wa * w_l[e]
                    if w <= 0.0:
                        continue
                    lat = nodes_l[e]
                    x = x0 + dist * ch - lat * sh
                    y = y0 + dist * sh + lat * ch
                    jx = int(math.floor((x - ox) / res))
                    jy = int(math.floor((y - oy) / res))
                    if jx < 0 or jy < 0 or jx >= nx or jy >= ny or index[jy, jx] < 0:
                        lost += w
                        continue
                    d = index[jy, jx] * n_theta + kk
                    if not mark[d]:
                        mark[d] = True
                        touched[n_touched] = d
                        n_touched += 1
                    acc[d] += w
                    mom[d, 0] += w * (x - (ox + (jx + 0.5) * res))
                    mom[d, 1] += w * (y - (oy + (jy + 0.5) * res))
                    mom[d, 2] += w * (dt_off - two_pi * math.floor(dt_off / two_pi + 0.5))
    return n_touched, lost


@numba.njit(**JIT)
def gather_moments(touched, acc, mom, mark, out, out_off):
    """out[j] = acc[touched[j]], out_off[j] = mom / acc there (the centroid's offset); then clear the scratch."""
    for j in range(touched.shape[0]):
        d = touched[j]
        a = acc[d]
        out[j] = a
        for q in range(3):
            out_off[j, q] = mom[d, q] / a if a > 0.0 else 0.0
            mom[d, q] = 0.0
        acc[d] = 0.0
        mark[d] = False


@numba.njit(**JIT)
def deposit_in_place(states, mass, off, acc, mom, mark, touched, n_touched):
    """Add each state's mass (and first moment, from its centroid offset) to the scratch arrays where it is,
    after motion_deposit: the part of the belief that does not move. Returns the new number touched."""
    for j in range(states.shape[0]):
        w = mass[j]
        if w <= 0.0:
            continue
        d = states[j]
        if not mark[d]:
            mark[d] = True
            touched[n_touched] = d
            n_touched += 1
        acc[d] += w
        for q in range(3):
            mom[d, q] += w * off[j, q]
    return n_touched


# --------------------------------------------------------------------------------------------------
# people: readings that end on a tracked person (§3.1.6)
# --------------------------------------------------------------------------------------------------

@numba.njit(**JIT)
def ends_near(ranges, angles, range_max, pose, people, radius):
    """out[i]: reading i (robot-frame angle, from `pose` x, y, θ) ends within `radius` of a point of
    `people` (M, 2); max-range readings end nowhere."""
    n = ranges.shape[0]
    out = np.zeros(n, dtype=np.bool_)
    r2 = radius * radius
    x0, y0, th = pose[0], pose[1], pose[2]
    for i in range(n):
        r = ranges[i]
        if r >= range_max - 1e-3 or r <= 0.0:
            continue
        ex = x0 + r * math.cos(th + angles[i])
        ey = y0 + r * math.sin(th + angles[i])
        for j in range(people.shape[0]):
            dx = ex - people[j, 0]
            dy = ey - people[j, 1]
            if dx * dx + dy * dy <= r2:
                out[i] = True
                break
    return out


# --------------------------------------------------------------------------------------------------
# sub-cell pose: the scan matched to the map's distance field (the estimate inside the mode's cell)
# --------------------------------------------------------------------------------------------------

@numba.njit(**JIT)
def field_at(field, ox, oy, res, x, y):
    """Bilinear value of a field sampled at cell centres, and its gradient (per m); (NaN, 0, 0) where the
    point is not between four cell centres of the grid."""
    ny, nx = field.shape
    u = (x - ox) / res - 0.5
    v = (y - oy) / res - 0.5
    i = int(math.floor(u))
    j = int(math.floor(v))
    if i < 0 or j < 0 or i >= nx - 1 or j >= ny - 1:
        return math.nan, 0.0, 0.0
    fu = u - i
    fv = v - j
    f00 = field[j, i]
    f10 = field[j, i + 1]
    f01 = field[j + 1, i]
    f11 = field[j + 1, i + 1]
    val = (1.0 - fu) * (1.0 - fv) * f00 + fu * (1.0 - fv) * f10 + (1.0 - fu) * fv * f01 + fu * fv * f11
    gu = (1.0 - fv) * (f10 - f00) + fv * (f11 - f01)
    gv = (1.0 - fu) * (f01 - f00) + fu * (f11 - f10)
    return val, gu / res, gv / res


@numba.njit(**JIT)
def scan_match(field, ox, oy, res, lx, ly, x0, y0, t0, huber, cutoff, iters, out):
    """The pose (x, y, θ) near (x0, y0, t0) whose scan endpoints (lx, ly in the sensor's frame) lie closest
    to the map's solids: Gauss-Newton on Σ ρ(D(endpoint)) with D the distance field, ρ Huber's loss (width
    `huber`), endpoints farther than `cutoff` from any solid left out (people, unmapped things), re-weighted
    every iteration. out[:] = x, y, θ, mean D of the inliers at the result, number of inliers."""
    x, y, t = x0, y0, t0
    n = lx.shape[0]
    inl = 0
    cost = math.nan
    converged = False
    for it in range(iters + 1):
        c, s = math.cos(t), math.sin(t)
        h00 = h01 = h02 = h11 = h12 = h22 = 0.0
        g0 = g1 = g2 = 0.0
        inl = 0
        tot = 0.0
        for i in range(n):
            ex = x + c * lx[i] - s * ly[i]
            ey = y + s * lx[i] + c * ly[i]
            d, dx, dy = field_at(field, ox, oy, res, ex, ey)
            if not (d <= cutoff):
                continue
            inl += 1
            tot += d
            w = 1.0 if d <= huber else huber / d
            dt = dx * (-s * lx[i] - c * ly[i]) + dy * (c * lx[i] - s * ly[i])
            h00 += w * dx * dx
            h01 += w * dx * dy
            h02 += w * dx * dt
            h11 += w * dy * dy
            h12 += w * dy * dt
            h22 += w * dt * dt
            g0 += w * dx * d
            g1 += w * dy * d
            g2 += w * dt * d
        cost = tot / inl if inl else math.nan
        if it == iters or inl < 3 or converged:
            break
        # Levenberg damping: a flat direction (a corridor's axis) does not move
        lam = 1e-3 * (h00 + h11 + h22) / 3.0 + 1e-12
        a00, a11, a22 = h00 + lam, h11 + lam, h22 + lam
        det = (a00 * (a11 * a22 - h12 * h12) - h01 * (h01 * a22 - h12 * h02) + h02 * (h01 * h12 - a11 * h02))
        if not (abs(det) > 1e-300):
            break
        # Cramer's rule for the 3 x 3 system A step = -g
        b0, b1, b2 = -g0, -g1, -g2
        sx = (b0 * (a11 * a22 - h12 * h12) - h01 * (b1 * a22 - h12 * b2) + h02 * (b1 * h12 - a11 * b2)) / det
        sy = (a00 * (b1 * a22 - h12 * b2) - b0 * (h01 * a22 - h12 * h02) + h02 * (h01 * b2 - b1 * h02)) / det
        st = (a00 * (a11 * b2 - b1 * h12) - h01 * (h01 * b2 - b1 * h02) + b0 * (h01 * h12 - a11 * h02)) / det
        x += sx
        y += sy
        t += st
        converged = abs(sx) + abs(sy) < 1e-5 and abs(st) < 1e-5   # one more pass: the cost at the result
    out[0] = x
    out[1] = y
    out[2] = t
    out[3] = cost
    out[4] = inl
