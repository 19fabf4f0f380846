"""numba kernels on occupancy grids that several services need, each in one place: the clearance transform
(how far each cell lies from the nearest occupied cell: the planner's configuration space and clearance,
§4.2, colli's virtual sensors, §4.1.2) and the grid ray caster (the first occupied cell along a ray: the
localizer's expected distances, §3.1.2, colli's virtual sensors).

Grids are [iy, ix] with cell (ix, iy) covering [ox + ix * res, ox + (ix + 1) * res) x [oy + iy * res, ...);
boxes are inclusive (x0, y0, x1, y1). Kernels take only arrays and scalars.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# --------------------------------------------------------------------------------------------------
# The clearance transform: the distance from each cell centre to the nearest occupied cell, either to
# that cell's square (the configuration space of a disc: the robot's body may not overlap any part of an
# occupied cell) or to its centre, capped; exact within the cap (distance in cells: sqrt(dx^2 + dy^2)
# over the occupied cells, by columns).
# --------------------------------------------------------------------------------------------------


@njit(cache=True)
def _off(k, to_square):
    """Squared distance (in cells) along one axis from a cell centre to a cell k cells away: to its near
    edge (to_square) or to its centre."""
    if not to_square:
        return float(k * k)
    a = abs(k) - 0.5
    return a * a if a > 0.0 else 0.0


@njit(cache=True)
def clearance_window(occ, x0, y0, x1, y1, m, res, cap, out, to_square=True):
    """Clearance (m) of the cells in the box: distance from the centre to the nearest occupied cell (its
    square, or its centre), min(., cap); cells farther than m cells on both axes do not count
    (m >= cap / res + 0.5)."""
    h = y1 - y0 + 1
    w = x1 - x0 + 1 + 2 * m
    clearance_box(occ, x0, y0, x1, y1, m, res, cap, out, np.empty((h, w), dtype=np.int64),
                  np.empty(h + 2 * m, dtype=np.int64), np.empty(w, dtype=np.int64), np.empty(w, dtype=np.int64),
                  to_square)


@njit(cache=True)
def clearance_box(occ, x0, y0, x1, y1, m, res, cap, out, g, col, left, right, to_square=True):
    """clearance_window with its scratch arrays given (g at least (rows, cols + 2m), col rows + 2m,
    left and right cols + 2m)."""
    ny, nx = occ.shape
    cx0 = max(x0 - m, 0)
    cx1 = min(x1 + m, nx - 1)
    ry0 = max(y0 - m, 0)
    ry1 = min(y1 + m, ny - 1)
    nr = ry1 - ry0 + 1
    big = m + 1
    for xc in range(cx0, cx1 + 1):
        last = -big - 1
        for r in range(nr):                       # distance to the last occupied cell below
            if occ[ry0 + r, xc]:
                last = r
            col[r] = min(r - last, big)
        last = nr + big + 1
        for r in range(nr - 1, -1, -1):           # ... and above
            if occ[ry0 + r, xc]:
                last = r
            d = min(last - r, big)
            if d < col[r]:
                col[r] = d
        for y in range(y0, y1 + 1):
            g[y - y0, xc - cx0] = col[y - ry0]
    cap_c = cap / res
    cap2 = cap_c * cap_c
    w = cx1 - cx0 + 1
    # left/right: the nearest column at or left (right) of each with an occupied cell within m rows
    for y in range(y0, y1 + 1):
        last = -(1 << 40)
        for k in range(w):
            if g[y - y0, k] <= m:
                last = k
            left[k] = last
        last = 1 << 40
        for k in range(w - 1, -1, -1):
            if g[y - y0, k] <= m:
                last = k
            right[k] = last
        for x in range(x0, x1 + 1):
            best = cap2
            k = x - cx0
            d0 = min(k - left[k], right[k] - k)
            if d0 > m:                            # nothing occupied within m columns: the cap
                out[y, x] = cap
                continue
            # columns outward from the nearest one that counts; a column d away cannot beat `best`
            # once _off(d) >= best
            for d in range(d0, m + 1):
                if _off(d, to_square) >= best:
                    break
                for xc in (x - d, x + d):            # (twice the same column at d = 0: harmless)
                    if xc < cx0 or xc > cx1:
                        continue
                    gy = g[y - y0, xc - cx0]
                    if gy > m:
                        continue
                    v = _off(d, to_square) + _off(gy, to_square)
                    if v < best:
                        best = v
            out[y, x] = min(math.sqrt(best) * res, cap)


@njit(cache=True)
def clearance_tiles(occ, need, done, tile, m, res, cap, out, to_square=True):
    """Compute the clearance (as clearance_window) of every tile marked in `need` and not yet `done`;
    returns how many were computed."""
    nty, ntx = need.shape
    ny, nx = occ.shape
    count = 0
    g = np.empty((tile, tile + 2 * m), dtype=np.int64)
    col = np.empty(tile + 2 * m, dtype=np.int64)
    left = np.empty(tile + 2 * m, dtype=np.int64)
    right = np.empty(tile + 2 * m, dtype=np.int64)
    for ty in range(nty):
        for tx in range(ntx):
            if need[ty, tx] and not done[ty, tx]:
                x0 = tx * tile
                y0 = ty * tile
                clearance_box(occ, x0, y0, min(x0 + tile, nx) - 1, min(y0 + tile, ny) - 1, m, res, cap, out,
                              g, col, left, right, to_square)
                done[ty, tx] = True
                count += 1
    return count


# --------------------------------------------------------------------------------------------------
# The grid ray caster: cell by cell along the ray (Amanatides-Woo), optionally jumping ahead through
# free space by a clearance field of cell centres (sphere tracing: from a cell whose centre lies clear[c]
# from the nearest occupied centre, no point nearer than clear[c] - sqrt(2) * res can lie in an occupied
# cell).
# --------------------------------------------------------------------------------------------------

NONE, HIT, LEFT_GRID, INSIDE, OUTSIDE = 0, 1, 2, 3, 4     # what first_occupied found
NO_CLEAR = np.zeros((0, 0))      # first_occupied without a clearance field: cell by cell from the start


@njit(cache=True)
def _edge(x, y, dx, dy, ox, oy, res, nx, ny):
    """Where the ray from (x, y) (inside the grid) along (dx, dy) leaves the grid."""
    t = math.inf
    if dx > 0.0:
        t = min(t, (ox + nx * res - x) / dx)
    elif dx < 0.0:
        t = min(t, (ox - x) / dx)
    if dy > 0.0:
        t = min(t, (oy + ny * res - y) / dy)
    elif dy < 0.0:
        t = min(t, (oy - y) / dy)
    return t


@njit(cache=True)
def first_occupied(occ, ox, oy, res, x, y, dx, dy, max_range, clear):
    """The first occupied cell along the ray from (x, y) in the unit direction (dx, dy), up to max_range:
    (what, t_in, t_out) with what NONE (nothing within max_range; t_in = max_range), HIT (the ray enters
    it at t_in and leaves it at t_out), LEFT_GRID (at t_in, outside the grid from there on), INSIDE (the
    ray starts in an occupied cell; t_in = 0) or OUTSIDE (it starts outside the grid; t_in = 0). `clear`
    (same shape as occ, or NO_CLEAR): a clearance field (m, to the nearest occupied centre) to jump through
    free space."""
    ny, nx = occ.shape
    sq2 = math.sqrt(2.0)
    skip = clear.shape[0] == ny and clear.shape[1] == nx
    t0 = 0.0
    while True:
        px = x + t0 * dx
        py = y + t0 * dy
        ix = int(math.floor((px - ox) / res))
        iy = int(math.floor((py - oy) / res))
        if ix < 0 or iy < 0 or ix >= nx or iy >= ny:          # (after a jump: round-off at the edge)
            return (OUTSIDE, 0.0, 0.0) if t0 == 0.0 else (LEFT_GRID, t0, t0)
        if occ[iy, ix]:
            return (INSIDE, 0.0, 0.0) if t0 == 0.0 else (HIT, t0, t0)
        if not skip:
            break
        s = clear[iy, ix] - sq2 * res
        if s <= 0.5 * res:
            break
        t0 += s
        # a jump past the grid's edge (nothing occupied on the way): it leaves the grid at the edge
        t_edge = _edge(x, y, dx, dy, ox, oy, res, nx, ny)
        if t_edge <= t0 or t0 >= max_range:
            if t_edge < max_range and t_edge <= t0:
                return LEFT_GRID, t_edge, t_edge
            return NONE, max_range, max_range
    step_x = 1 if dx > 0 else -1
    step_y = 1 if dy > 0 else -1
    big = 1e30
    if dx != 0.0:
        t_max_x = t0 + ((ix + (1 if dx > 0 else 0)) * res + ox - px) / dx
        t_dx = res / abs(dx)
    else:
        t_max_x = big
        t_dx = big
    if dy != 0.0:
        t_max_y = t0 + ((iy + (1 if dy > 0 else 0)) * res + oy - py) / dy
        t_dy = res / abs(dy)
    else:
        t_max_y = big
        t_dy = big
    while True:
        if t_max_x < t_max_y:
            t = t_max_x
            ix += step_x
            t_max_x += t_dx
        else:
            t = t_max_y
            iy += step_y
            t_max_y += t_dy
        if t >= max_range:
            return NONE, max_range, max_range
        if ix < 0 or iy < 0 or ix >= nx or iy >= ny:
            return LEFT_GRID, t, t
        if occ[iy, ix]:
            return HIT, t, min(t_max_x, t_max_y)
