"""numba kernels of the motion planner (§4.2): C-space clearance, the one search (value iteration's values,
label-setting from the goals: a whole value function, its repair after a selective reset, or one query
toward the robot), selective reset, steepest descent and the path's clearance post-processing.

Kernels take only arrays and scalars; `services/plan/core.py` validates and converts. Conventions:
- grids are [iy, ix]; boxes are inclusive (x0, y0, x1, y1), empty when x0 > x1 or y0 > y1;
- `c[y, x]` is the cost of an axis step INTO cell (x, y) (resolution * (1 + alpha * P)), `cd` the cost
  of a diagonal step into it (sqrt(2) * c, computed once so every user adds the same bits); both are
  inf where the cell is impassable, and an impassable cell's value stays inf;
- V(x) = min over the 8 neighbours n of V(n) + step cost into n (the update rule of §4.2 step 2).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from shared.gridmaps import clearance_tiles, clearance_window  # noqa: F401  (re-exported for core and tests)

INF = np.inf


# C-space and clearance: shared.gridmaps.clearance_window / clearance_tiles (distance to the nearest occupied
# cell's square, capped), the one clearance transform of the project.


@njit(cache=True)
def _bellman(V, c, cd, x, y):
    """min over the 8 neighbours of V(n) + step cost into n."""
    ny, nx = V.shape
    best = INF
    for dy in (-1, 0, 1):
        yy = y + dy
        if yy < 0 or yy >= ny:
            continue
        for dx in (-1, 0, 1):
            xx = x + dx
            if (dx == 0 and dy == 0) or xx < 0 or xx >= nx:
                continue
            t = V[yy, xx] + (cd[yy, xx] if dx != 0 and dy != 0 else c[yy, xx])
            if t < best:
                best = t
    return best


# --------------------------------------------------------------------------------------------------
# Selective reset (§4.2 step 4): values smaller than their neighbours allow are set to inf, and so,
# in turn, are the values that leaned on them. A work list visits exactly those cells.
# --------------------------------------------------------------------------------------------------

@njit(cache=True)
def selective_reset(V, c, cd, is_goal, x0, y0, x1, y1, max_reset, queued, stack, out):
    """Reset, starting from the cells of the box, every non-goal value that is too small.

    queued (uint8, zeros) and stack (int64, >= cells) are scratch. out[0:4] = box of the cells reset,
    out[4] = how many were reset (-1: more than max_reset, stopped half way: start from scratch instead),
    out[5] = how many cells were checked."""
    ny, nx = V.shape
    top = 0
    for y in range(y0, y1 + 1):
        for x in range(x0, x1 + 1):
            k = y * nx + x
            if not queued[y, x]:
                queued[y, x] = 1
                stack[top] = k
                top += 1
    rx0, ry0, rx1, ry1 = nx, ny, -1, -1
    n_reset = 0
    checked = 0
    while top > 0:
        top -= 1
        k = stack[top]
        y = k // nx
        x = k - y * nx
        queued[y, x] = 0
        v = V[y, x]
        if v == INF or is_goal[y, x]:
            continue
        checked += 1
        if c[y, x] != INF and v >= _bellman(V, c, cd, x, y):
            continue
        V[y, x] = INF
        n_reset += 1
        if n_reset > max_reset:
            for j in range(top):
                k = stack[j]
                queued[k // nx, k - (k // nx) * nx] = 0
            out[4] = -1
            out[5] = checked
            return
        rx0 = min(rx0, x)
        ry0 = min(ry0, y)
        rx1 = max(rx1, x)
        ry1 = max(ry1, y)
        for dy in (-1, 0, 1):
            yy = y + dy
            if yy < 0 or yy >= ny:
                continue
            for dx in (-1, 0, 1):
                xx = x + dx
                if xx < 0 or xx >= nx or (dx == 0 and dy == 0):
                    continue
                if V[yy, xx] != INF and not queued[yy, xx] and not is_goal[yy, xx]:
                    queued[yy, xx] = 1
                    stack[top] = yy * nx + xx
                    top += 1
    out[0] = rx0
    out[1] = ry0
    out[2] = rx1
    out[3] = ry1
    out[4] = n_reset
    out[5] = checked


# --------------------------------------------------------------------------------------------------
# Steepest descent (§4.2 step 3)
# --------------------------------------------------------------------------------------------------

@njit(cache=True)
def descend(V, c, cd, is_goal, sx, sy, max_steps, cells):
    """From cell (sx, sy) to the best neighbour (least V(n) + step cost) until a goal; cells (max_steps, 2)
    receives the path (ix, iy). Returns its length, 0 when V(start) is inf, -1 when it did not end."""
    ny, nx = V.shape
    if V[sy, sx] == INF:
        return 0
    x, y = sx, sy
    cells[0, 0] = x
    cells[0, 1] = y
    n = 1
    while not is_goal[y, x]:
        if n >= max_steps:
            return -1
        best = INF
        bx, by = -1, -1
        for dy in (-1, 0, 1):
            yy = y + dy
            if yy < 0 or yy >= ny:
                continue
            for dx in (-1, 0, 1):
                xx = x + dx
                if xx < 0 or xx >= nx or (dx == 0 and dy == 0):
                    continue
                t = V[yy, xx] + (cd[yy, xx] if dx != 0 and dy != 0 else c[yy, xx])
                if t < best:
                    best = t
                    bx, by = xx, yy
        if bx < 0 or not V[by, bx] < V[y, x]:
            return -1
        x, y = bx, by
        cells[n, 0] = x
        cells[n, 1] = y
        n += 1
    return n


# --------------------------------------------------------------------------------------------------
# Post-processing for clearance (Fig. 20): push points away from obstacles, then pull the string tight
# where the straight line keeps the clearance the points had.
# --------------------------------------------------------------------------------------------------

@njit(cache=True)
def _sample(F, ox, oy, res, x, y):
    """Bilinear interpolation of a cell-centred field at world point (x, y), clamped to the grid."""
    ny, nx = F.shape
    fx = (x - ox) / res - 0.5
    fy = (y - oy) / res - 0.5
    fx = min(max(fx, 0.0), nx - 1.0)
    fy = min(max(fy, 0.0), ny - 1.0)
    ix = min(int(fx), nx - 2) if nx > 1 else 0
    iy = min(int(fy), ny - 2) if ny > 1 else 0
    ax = fx - ix
    ay = fy - iy
    ix1 = min(ix + 1, nx - 1)
    iy1 = min(iy + 1, ny - 1)
    return ((1 - ax) * (1 - ay) * F[iy, ix] + ax * (1 - ay) * F[iy, ix1]
            + (1 - ax) * ay * F[iy1, ix] + ax * ay * F[iy1, ix1])


@njit(cache=True)
def _cell_ok(c, ox, oy, res, x, y):
    """The cell of world point (x, y) is passable (its step cost c is finite)."""
    ny, nx = c.shape
    ix = int(math.floor((x - ox) / res))
    iy = int(math.floor((y - oy) / res))
    if ix < 0 or iy < 0 or ix >= nx or iy >= ny:
        return False
    return c[iy, ix] != INF


@njit(cache=True)
def push_clear(pts, clearance, c, ox, oy, res, want, rounds):
    """Move interior points up the clearance gradient until they have `want` metres (or cannot gain),
    never into an impassable cell; pts (N, 2) is changed in place."""
    n = pts.shape[0]
    h = 0.5 * res
    for _ in range(rounds):
        moved = False
        for i in range(1, n - 1):
            x, y = pts[i, 0], pts[i, 1]
            d = _sample(clearance, ox, oy, res, x, y)
            if d >= want:
                continue
            gx = (_sample(clearance, ox, oy, res, x + h, y) - _sample(clearance, ox, oy, res, x - h, y)) / (2 * h)
            gy = (_sample(clearance, ox, oy, res, x, y + h) - _sample(clearance, ox, oy, res, x, y - h)) / (2 * h)
            g = math.hypot(gx, gy)
            if g < 0.2:                       # on a ridge between two walls: already in the middle
                continue
            step = min(want - d, 0.5 * res)
            nx_ = x + gx / g * step
            ny_ = y + gy / g * step
            if _cell_ok(c, ox, oy, res, nx_, ny_) and _sample(clearance, ox, oy, res, nx_, ny_) > d:
                pts[i, 0] = nx_
                pts[i, 1] = ny_
                moved = True
        if not moved:
            break


@njit(cache=True)
def _segment_min_clearance(clearance, c, ox, oy, res, ax, ay, bx, by, step=0.0, floor=-INF):
    """Least clearance along the segment, sampled every `step` m (default and at least a quarter cell);
    -1 if it crosses an impassable cell or (early exit) falls below `floor`."""
    L = math.hypot(bx - ax, by - ay)
    k = max(int(math.ceil(L / max(step, 0.25 * res))), 1)
    lo = INF
    for j in range(k + 1):
        t = j / k
        x = ax + t * (bx - ax)
        y = ay + t * (by - ay)
        if not _cell_ok(c, ox, oy, res, x, y):
            return -1.0
        d = _sample(clearance, ox, oy, res, x, y)
        if d < lo:
            lo = d
            if lo < floor:
                return -1.0
    return lo


@njit(cache=True, inline="always")
def _walk_start(ox, oy, res, ax, ay, bx, by):
    """Where a cell walk along segment a-b starts (Amanatides-Woo): the first cell, the steps, the segment
    parameter per cell along each axis and the parameter of the first crossing of each."""
    gx = (ax - ox) / res
    gy = (ay - oy) / res
    dx = (bx - ax) / res
    dy = (by - ay) / res
    ix = int(math.floor(gx))
    iy = int(math.floor(gy))
    sx = 1 if dx > 0 else -1
    sy = 1 if dy > 0 else -1
    if dx != 0.0:
        tdx = abs(1.0 / dx)
        tmx = ((ix + 1 - gx) if dx > 0 else (gx - ix)) * tdx
    else:
        tdx = INF
        tmx = INF
    if dy != 0.0:
        tdy = abs(1.0 / dy)
        tmy = ((iy + 1 - gy) if dy > 0 else (gy - iy)) * tdy
    else:
        tdy = INF
        tmy = INF
    return ix, iy, sx, sy, tdx, tdy, tmx, tmy


@njit(cache=True)
def segment_scan(clearance, c, ox, oy, res, ax, ay, bx, by, floor):
    """One walk over the cells a segment crosses (Amanatides-Woo): (the least clearance of their centres,
    the segment's cost as segment_cost gives it). (-1, inf) when it crosses an impassable cell or a cell
    whose clearance is below `floor` (early exit). Round-off touches of a corner do not count."""
    ny, nx = c.shape
    L = math.hypot(bx - ax, by - ay)
    ix, iy, sx, sy, tdx, tdy, tmx, tmy = _walk_start(ox, oy, res, ax, ay, bx, by)
    t = 0.0
    total = 0.0
    lo = INF
    while True:
        t_next = min(tmx, tmy, 1.0)
        cx = min(max(ix, 0), nx - 1)
        cy = min(max(iy, 0), ny - 1)
        w = c[cy, cx]
        frac = t_next - t
        if w != INF or frac > 1e-9 or L == 0.0:
            if w == INF or ix != cx or iy != cy:
                return -1.0, INF
            d = clearance[cy, cx]
            if d < lo:
                lo = d
                if lo < floor:
                    return -1.0, INF
            total += w * frac * L
        if t_next >= 1.0:
            break
        t = t_next
        if tmx < tmy:
            ix += sx
            tmx += tdx
        else:
            iy += sy
            tmy += tdy
    return lo, total


SCAN_STEP = 0.025      # m; string pulling samples a candidate segment at most this densely (a quarter cell
#                        on coarse grids); the kept path is checked every quarter cell (segments_passable)


@njit(cache=True)
def segments_passable(pts, c, ox, oy, res):
    """No segment of the polyline crosses an impassable cell (exactly, by cell traversal; a round-off touch
    of a corner does not count, as in segment_cost)."""
    return path_cost(pts, c, ox, oy, res) < INF


@njit(cache=True)
def shortcut(pts, clearance, c, ox, oy, res, want, lookahead, keep):
    """Greedy string pulling: from each kept point, the farthest later point whose straight segment keeps
    min(want, the clearance of the points it replaces), touches no impassable cell and costs no more
    under the step costs c (proportional to the cost per metre) than the points it replaces (so
    cheap-but-occupied cells are not cut through).
    keep (N,) bool receives which points stay. Returns how many."""
    n = pts.shape[0]
    for i in range(n):
        keep[i] = False
    keep[0] = True
    keep[n - 1] = True
    i = 0
    count = 1
    while i < n - 1:
        best = i + 1
        lowest = INF
        chain = 0.0
        j = i + 1
        misses = 0
        while j < n:
            dj = _sample(clearance, ox, oy, res, pts[j, 0], pts[j, 1])
            lowest = min(lowest, dj)
            chain += segment_cost(c, ox, oy, res, pts[j - 1, 0], pts[j - 1, 1], pts[j, 0], pts[j, 1])
            need = min(want, lowest) - 0.25 * res
            m, cost = segment_scan(clearance, c, ox, oy, res, pts[i, 0], pts[i, 1], pts[j, 0], pts[j, 1], need)
            if m >= 0.0 and cost <= chain * (1.0 + 1e-12):
                best = j
                misses = 0
            else:
                misses += 1
                if misses > lookahead:
                    break
            j += 1
        keep[best] = True
        count += 1
        i = best
    return count


@njit(cache=True)
def segment_cost(cost_per_m, ox, oy, res, ax, ay, bx, by):
    """Exact line integral of a per-cell cost (per metre) along a straight segment: the length inside each
    cell it crosses (Amanatides-Woo) times that cell's cost; points off the grid take the nearest cell's.
    Additive: a segment split in two costs the sum of its halves."""
    ny, nx = cost_per_m.shape
    L = math.hypot(bx - ax, by - ay)
    if L == 0.0:
        return 0.0
    ix, iy, sx, sy, tdx, tdy, tmx, tmy = _walk_start(ox, oy, res, ax, ay, bx, by)
    t = 0.0
    total = 0.0
    while t < 1.0:
        t_next = min(tmx, tmy, 1.0)
        cx = min(max(ix, 0), nx - 1)
        cy = min(max(iy, 0), ny - 1)
        w = cost_per_m[cy, cx]
        # a segment through the corner two cells share may touch a third for a round-off length: an
        # impassable cell touched for less than 1e-9 of the segment does not count
        if t_next > t and (w != INF or t_next - t > 1e-9):
            total += w * (t_next - t) * L
        t = t_next
        if tmx < tmy:
            ix += sx
            tmx += tdx
        else:
            iy += sy
            tmy += tdy
    return total


@njit(cache=True)
def path_cost(pts, cost_per_m, ox, oy, res):
    """Cost of a polyline under the step-cost field (per metre), exactly (`segment_cost`): the published
    path's own cost, to compare with the descent it replaces."""
    total = 0.0
    for i in range(pts.shape[0] - 1):
        total += segment_cost(cost_per_m, ox, oy, res, pts[i, 0], pts[i, 1], pts[i + 1, 0], pts[i + 1, 1])
    return total


# --------------------------------------------------------------------------------------------------
# One query on a new map (a path from one pose, no value function kept): the same graph and values as
# value iteration, searched from the goals toward the robot (A* on the reversed graph, exact: the
# heuristic, straight octile distance at cost 1 per metre, never overestimates a step's cost), and the
# clearance field computed by tiles where the smoothing reads it.
# --------------------------------------------------------------------------------------------------

# The open list: a binary heap holding each entry's key beside its cell (hk, hv in heap order, pos[cell] its
# place), so sifting compares neighbouring memory instead of looking the keys up cell by cell: a third faster.
@njit(cache=True, inline="always")
def _heap_up(hk, hv, pos, i, k, n):
    """Cell n with key k placed at heap position i (a new last entry, or n's own place after its key fell)."""
    while i > 0:
        p = (i - 1) >> 1
        if hk[p] <= k:
            break
        m = hv[p]
        hk[i] = hk[p]
        hv[i] = m
        pos[m] = i
        i = p
    hk[i] = k
    hv[i] = n
    pos[n] = i


@njit(cache=True, inline="always")
def _heap_pop_last(hk, hv, pos, size):
    """After the root was taken: the entry at position `size` (the old last one) sifted down from the root."""
    k = hk[size]
    n = hv[size]
    i = 0
    while True:
        c = 2 * i + 1
        if c >= size:
            break
        if c + 1 < size and hk[c + 1] < hk[c]:
            c += 1
        if hk[c] >= k:
            break
        m = hv[c]
        hk[i] = hk[c]
        hv[i] = m
        pos[m] = i
        i = c
    hk[i] = k
    hv[i] = n
    pos[n] = i


# The heuristic is scaled by 1 + TIE: among cells whose f = g + h ties (the many equally short ways over
# open floor), the one nearer the robot comes first, so the search runs straight instead of widening. A
# solution can cost at most TIE (relatively) more than the optimum: far below the round-off of summing V.
TIE = 1e-11


@njit(cache=True)
def search(c2, seeds, seed_v, target, res, stamp, gen, V, nxt, key, heap, pos):
    """The planner's one search (§4.2's values, V(x) = min over the 8 neighbours n of V(n) + step cost into
    n): label-setting from the seed cells (flat indices, with their values: 0 at the goals, or the kept
    values round a changed region) outward. With a target cell (flat index) it stops once the target is
    final, guided by the straight octile distance at cost 1 per metre (never more than a step costs: exact,
    A* on the reversed graph); with target -1 every reachable cell gets its value (Dijkstra), which is
    value iteration's fixed point. `nxt[k]` is the next cell toward the goal (-1 at a seed that improved).

    c2 is the axis step cost into each cell (inf: impassable), a diagonal step costs SQRT2 * c. Scratch
    arrays (flat) are valid where stamp == gen, so a query clears nothing; a kept value function has
    stamp == gen everywhere and pos == -1 (open) before the call; key and heap hold the open list (keys and
    cells in heap order). Returns V at the target (inf when it is
    not reachable; 0.0 without a target) and the number of cells settled."""
    ny, nx = c2.shape
    c = c2.ravel()
    sq2 = math.sqrt(2.0)
    if target >= 0:
        ty = target // nx
        tx = target - ty * nx
        hs = res * (1.0 + TIE)
    else:
        ty = 0
        tx = 0
        hs = 0.0
    hd = (sq2 - 1.0) * hs
    size = 0
    for k in range(seeds.shape[0]):
        i = seeds[k]
        v = seed_v[k]
        if stamp[i] != gen:
            stamp[i] = gen
            pos[i] = -1
            V[i] = v
            nxt[i] = -1
        elif v < V[i]:
            V[i] = v
            nxt[i] = -1
        if pos[i] != -1:                             # in the heap already (the same seed twice) or closed
            continue
        iy = i // nx
        ax = abs(i - iy * nx - tx)
        ay = abs(iy - ty)
        size += 1
        _heap_up(key, heap, pos, size - 1, V[i] + (hs * ax + hd * ay if ax >= ay else hs * ay + hd * ax), i)
    settled = 0
    while size > 0:
        n = heap[0]
        size -= 1
        pos[n] = -2                                  # closed
        if size > 0:
            _heap_pop_last(key, heap, pos, size)
        settled += 1
        if n == target:
            return V[n], settled
        y = n // nx
        x = n - y * nx
        vn = V[n]
        cn = c[n]
        tax = vn + cn
        tdi = vn + sq2 * cn
        inner = 0 < x < nx - 1 and 0 < y < ny - 1
        for q in range(9):
            dy = q // 3 - 1                          # the 8 neighbours as (q mod 3 - 1, q div 3 - 1), q = 4 is n
            dx = q - 3 * (q // 3) - 1
            if q == 4:
                continue
            xx = x + dx
            yy = y + dy
            if not inner and (xx < 0 or xx >= nx or yy < 0 or yy >= ny):
                continue
            j = n + dy * nx + dx
            if c[j] == INF:
                continue
            t = tdi if dx != 0 and dy != 0 else tax
            if stamp[j] != gen:
                stamp[j] = gen
                pos[j] = -1
            elif pos[j] == -2 or t >= V[j]:
                continue
            V[j] = t
            nxt[j] = n
            ax = abs(xx - tx)
            ay = abs(yy - ty)
            kj = t + (hs * ax + hd * ay if ax >= ay else hs * ay + hd * ax)
            if pos[j] == -1:
                size += 1
                _heap_up(key, heap, pos, size - 1, kj, j)
            else:                                    # a shorter way: up from its place
                _heap_up(key, heap, pos, pos[j], kj, j)
    return (INF if target >= 0 else 0.0), settled


@njit(cache=True)
def follow_next(nxt, nx, start, out):
    """The cells (ix, iy) from `start` (a flat index) along nxt until -1; returns how many."""
    n = 0
    k = start
    while k >= 0 and n < out.shape[0]:
        out[n, 0] = k % nx
        out[n, 1] = k // nx
        n += 1
        k = nxt[k]
    return n


@njit(cache=True)
def _shortcut_keep(cand, clearance, c, ox, oy, res, want, look):
    keep = np.zeros(cand.shape[0], dtype=np.bool_)
    shortcut(cand, clearance, c, ox, oy, res, want, look, keep)
    m = 0
    for i in range(cand.shape[0]):
        if keep[i]:
            m += 1
    kept = np.empty((m, 2))
    m = 0
    for i in range(cand.shape[0]):
        if keep[i]:
            kept[m, 0] = cand[i, 0]
            kept[m, 1] = cand[i, 1]
            m += 1
    return kept


HALO = 6     # cells round the path whose clearance the post-processing computes (at least)


@njit(cache=True)
def _chord_ok(pts, cum, i, j, c, ox, oy, res):
    """The straight chord from point i to point j crosses no impassable cell and costs no more than the
    polyline between them (cum: its cumulative segment costs)."""
    m, cost = segment_scan(c, c, ox, oy, res, pts[i, 0], pts[i, 1], pts[j, 0], pts[j, 1], -INF)
    return m != -1.0 and cost <= (cum[j] - cum[i]) * (1.0 + 1e-12) + 1e-15


@njit(cache=True)
def pull_by_cost(pts, c, ox, oy, res):
    """The string pulled over a polyline by the cost guard alone: from each kept point the farthest later
    point (found by doubling, then bisection: about log(k) chords of k cells each) whose chord is passable
    and no dearer than the points it replaces. Never dearer than the polyline."""
    n = pts.shape[0]
    cum = np.zeros(n)
    for k in range(1, n):
        cum[k] = cum[k - 1] + segment_cost(c, ox, oy, res, pts[k - 1, 0], pts[k - 1, 1], pts[k, 0], pts[k, 1])
    keep = np.zeros(n, dtype=np.bool_)
    keep[0] = True
    keep[n - 1] = True
    i = 0
    while i < n - 1:
        best = i + 1
        bad = -1
        step = 2
        while best < n - 1:
            j = min(i + step, n - 1)
            if _chord_ok(pts, cum, i, j, c, ox, oy, res):
                best = j
                step *= 2
            else:
                bad = j
                break
        if bad > 0:
            lo, hi = best, bad
            while hi - lo > 1:
                mid = (lo + hi) // 2
                if _chord_ok(pts, cum, i, mid, c, ox, oy, res):
                    lo = mid
                else:
                    hi = mid
            best = lo
        keep[best] = True
        i = best
    m = 0
    for k in range(n):
        if keep[k]:
            m += 1
    out = np.empty((m, 2))
    m = 0
    for k in range(n):
        if keep[k]:
            out[m, 0] = pts[k, 0]
            out[m, 1] = pts[k, 1]
            m += 1
    return out


@njit(cache=True)
def _smooth_part(pts, c, clearance, ox, oy, res, want, stride):
    """Push (when want > 0) and pull the string over a polyline of descent cell centres, keeping it no
    dearer than the polyline (core.smooth_cells documents the rule); want < 0: the string is pulled by
    the cost guard alone (no clearance is read)."""
    npt = pts.shape[0]
    if npt <= 2:
        return pts
    budget = path_cost(pts, c, ox, oy, res)
    if want < 0.0:
        kept = pull_by_cost(pts, c, ox, oy, res)
        if path_cost(kept, c, ox, oy, res) <= budget * (1.0 + 1e-9):
            return kept
        return pts
    look_full = int(math.ceil(1.0 / res)) + 2
    if stride > 1 and npt > 2 * stride:
        ns = (npt - 2) // stride + 2
        sub = np.empty((ns, 2))
        for k in range(ns - 1):
            sub[k, 0] = pts[k * stride, 0]
            sub[k, 1] = pts[k * stride, 1]
        sub[ns - 1, 0] = pts[npt - 1, 0]
        sub[ns - 1, 1] = pts[npt - 1, 1]
        look_sub = int(math.ceil(1.0 / (res * stride))) + 2
        for attempt in range(2 if want > 0.0 else 1):
            cand = sub.copy()
            if attempt == 0 and want > 0.0:
                push_clear(cand, clearance, c, ox, oy, res, want, 8)
            kept = _shortcut_keep(cand, clearance, c, ox, oy, res, want, look_sub)
            if segments_passable(kept, c, ox, oy, res) and path_cost(kept, c, ox, oy, res) <= budget * (1.0 + 1e-9):
                return kept
    elif want > 0.0:
        cand = pts.copy()
        push_clear(cand, clearance, c, ox, oy, res, want, 8)
        kept = _shortcut_keep(cand, clearance, c, ox, oy, res, want, look_full)
        if segments_passable(kept, c, ox, oy, res) and path_cost(kept, c, ox, oy, res) <= budget * (1.0 + 1e-9):
            return kept
    kept = _shortcut_keep(pts.copy(), clearance, c, ox, oy, res, want, look_full)
    if not segments_passable(kept, c, ox, oy, res):
        return pts                                 # the descent itself: cell to neighbouring cell
    return kept


@njit(cache=True)
def smooth_descent(cells, sx, sy, gx, gy, c, occ, clearance, done, tile, m, cap, ox, oy, res, want, stride,
                   spacing, near, out):
    """Fig. 20's post-processing in one call (core.smooth_cells documents the rule). The first `near`
    metres of the descent (what the robot drives next; the planner runs again before it is through) are
    pushed toward `want` clearance and string-pulled keeping it, with the clearance tiles round those cells
    computed first (those not `done`); the rest is string-pulled by the cost guard alone. Each part costs
    no more than the descent it replaces. Resampled every `spacing` into out (K, 2). Returns the number of
    points, or minus the number needed when out is too small."""
    n = cells.shape[0]
    ny, nx = c.shape
    nty, ntx = done.shape
    # the near part: cells[:kn + 1]
    kn = n - 1
    run = 0.0
    for k in range(1, n):
        run += res * (sq2_if_diag(cells[k, 0] - cells[k - 1, 0], cells[k, 1] - cells[k - 1, 1]))
        if run > near:
            kn = k
            break
    need = np.zeros((nty, ntx), dtype=np.bool_)
    # the tiles within HALO cells of a near cell: what the push reads (it moves a point at most 4 cells);
    # a chord that leaves them reads 0 there and is not taken
    for k in range(kn + 1):
        ty0 = max(cells[k, 1] - HALO, 0) // tile
        ty1 = min(cells[k, 1] + HALO, ny - 1) // tile
        tx0 = max(cells[k, 0] - HALO, 0) // tile
        tx1 = min(cells[k, 0] + HALO, nx - 1) // tile
        for ty in range(ty0, ty1 + 1):
            for tx in range(tx0, tx1 + 1):
                need[ty, tx] = True
    clearance_tiles(occ, need, done, tile, m, res, cap, clearance)
    npt = max(n, 2)
    pts = np.empty((npt, 2))
    for k in range(n):
        pts[k, 0] = ox + (cells[k, 0] + 0.5) * res
        pts[k, 1] = oy + (cells[k, 1] + 0.5) * res
    pts[0, 0] = sx
    pts[0, 1] = sy
    pts[npt - 1, 0] = gx
    pts[npt - 1, 1] = gy
    if kn >= npt - 1:
        kept = _smooth_part(pts, c, clearance, ox, oy, res, want, stride)
    else:
        a = _smooth_part(pts[:kn + 1].copy(), c, clearance, ox, oy, res, want, stride)
        b = _smooth_part(pts[kn:].copy(), c, clearance, ox, oy, res, -1.0, stride)
        kept = np.empty((a.shape[0] + b.shape[0] - 1, 2))
        kept[:a.shape[0]] = a
        kept[a.shape[0]:] = b[1:]
    # resample: consecutive points at most `spacing` apart
    total = 1
    for k in range(kept.shape[0] - 1):
        L = math.hypot(kept[k + 1, 0] - kept[k, 0], kept[k + 1, 1] - kept[k, 1])
        total += max(int(math.ceil(L / spacing)), 1)
    if total > out.shape[0]:
        return -total
    out[0, 0] = kept[0, 0]
    out[0, 1] = kept[0, 1]
    w = 1
    for k in range(kept.shape[0] - 1):
        ax, ay, bx, by = kept[k, 0], kept[k, 1], kept[k + 1, 0], kept[k + 1, 1]
        q = max(int(math.ceil(math.hypot(bx - ax, by - ay) / spacing)), 1)
        for j in range(1, q + 1):
            t = j / q
            out[w, 0] = ax + t * (bx - ax)
            out[w, 1] = ay + t * (by - ay)
            w += 1
    return w


@njit(cache=True)
def sq2_if_diag(dx, dy):
    """Length in cells of a step between neighbouring cells."""
    return math.sqrt(2.0) if dx != 0 and dy != 0 else 1.0


@njit(cache=True)
def reset_tiles(clearance, done, tile):
    """Zero the clearance of the tiles marked done and unmark them (a new map: nothing computed)."""
    ny, nx = clearance.shape
    for ty in range(done.shape[0]):
        for tx in range(done.shape[1]):
            if done[ty, tx]:
                for y in range(ty * tile, min((ty + 1) * tile, ny)):
                    for x in range(tx * tile, min((tx + 1) * tile, nx)):
                        clearance[y, x] = 0.0
                done[ty, tx] = False


@njit(cache=True)
def query(c, occ, goals, sx, sy, x, y, goal_xy, res, ox, oy, stamp, gen, V, nxt, key, heap, pos, clearance, done,
          fresh, tile, m, cap, want, stride, spacing, near, cells_out, pts_out):
    """One whole query in one call: `search` from the goal cells (K, 2) to the robot's cell, the cells along
    nxt, the clearance tiles forgotten when the map is `fresh`, smooth_descent. Returns (cost, cells,
    points, settled); points < 0: pts_out too small (minus the size needed); cost inf: unreachable."""
    nx = c.shape[1]
    ng = goals.shape[0]
    seeds = np.empty(ng, dtype=np.int64)
    for k in range(ng):
        seeds[k] = goals[k, 1] * nx + goals[k, 0]
    cost, settled = search(c, seeds, np.zeros(ng), sy * nx + sx, res, stamp, gen, V, nxt, key, heap, pos)
    if cost == INF:
        return cost, 0, 0, settled
    n = follow_next(nxt, nx, sy * nx + sx, cells_out)
    gi = 0
    last = cells_out[n - 1]
    for k in range(goals.shape[0]):
        if goals[k, 0] == last[0] and goals[k, 1] == last[1]:
            gi = k
            break
    if fresh:
        reset_tiles(clearance, done, tile)
    npts = smooth_descent(cells_out[:n], x, y, goal_xy[gi, 0], goal_xy[gi, 1], c, occ, clearance, done, tile, m, cap,
                          ox, oy, res, want, stride, spacing, near, pts_out)
    return cost, n, npts, settled
