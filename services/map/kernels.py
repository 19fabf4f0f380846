"""numba kernels of the map (§3.2): walking laser beams through the grid and the odds update of Table 3.

Kernels take arrays and scalars only; `services/map/core.py` validates and converts (STUMPY style).
Grids are float32/int32 arrays indexed [iy, ix] on a GridSpec given as (gx0, gy0, res, nx, ny).

Evidence kinds of one scan, in rising priority (a cell keeps the highest kind any beam gave it, so a
beam that grazes the corner of another beam's end cell does not clear it):
    FREE = 1 (a beam passed through), PEOPLE = 2 (a beam ended there on a reading the localizer
    classified as a person, §3.1.7), OCCUPIED = 3 (a beam ended there).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

FREE = 1
PEOPLE = 2
OCCUPIED = 3


@njit(cache=True)
def _mark(ix, iy, kind, nx, ny, stamp, slot, scan_id, out_ix, out_iy, out_kind, n):
    """Record `kind` for cell (ix, iy) in this scan's list (once per cell, highest kind wins)."""
    if ix < 0 or iy < 0 or ix >= nx or iy >= ny:
        return n
    if stamp[iy, ix] == scan_id:
        k = slot[iy, ix]
        if kind > out_kind[k]:
            out_kind[k] = kind
        return n
    stamp[iy, ix] = scan_id
    slot[iy, ix] = n
    out_ix[n] = ix
    out_iy[n] = iy
    out_kind[n] = kind
    return n + 1


@njit(cache=True)
def laser_evidence(ox, oy, theta, ranges, angle_min, angle_inc, range_min, range_max, r_limit, people,
                   gx0, gy0, res, nx, ny, stamp, slot, scan_id, out_ix, out_iy, out_kind):
    """The cells one laser scan says something about, each with its evidence kind; returns their count.

    Every beam is walked cell by cell (Amanatides-Woo) from the robot to min(reading, r_limit): cells
    before the end are FREE, the end cell is OCCUPIED (PEOPLE if people[i]) when the beam returned
    (reading < range_max) within r_limit. Readings that are NaN or below range_min are skipped; +inf
    counts as no return. `stamp`/`slot` are scratch grids: a cell belongs to this scan when
    stamp == scan_id. `out_*` must hold every cell the beams can touch.
    """
    n = 0
    nb = ranges.shape[0]
    gx = (ox - gx0) / res
    gy = (oy - gy0) / res
    for i in range(nb):
        z = ranges[i]
        if not (z >= range_min):          # NaN or too short: the reading is not usable
            continue
        hit = z < range_max and z <= r_limit
        d = min(z, r_limit, range_max)
        a = theta + angle_min + i * angle_inc
        ex = gx + d * math.cos(a) / res
        ey = gy + d * math.sin(a) / res
        ix = int(math.floor(gx))
        iy = int(math.floor(gy))
        jx = int(math.floor(ex))
        jy = int(math.floor(ey))
        ddx = ex - gx
        ddy = ey - gy
        sx = 1 if ddx > 0 else -1
        sy = 1 if ddy > 0 else -1
        if ddx != 0.0:
            tdx = abs(1.0 / ddx)
            tmx = ((ix + 1 - gx) if ddx > 0 else (gx - ix)) * tdx
        else:
            tdx = math.inf
            tmx = math.inf
        if ddy != 0.0:
            tdy = abs(1.0 / ddy)
            tmy = ((iy + 1 - gy) if ddy > 0 else (gy - iy)) * tdy
        else:
            tdy = math.inf
            tmy = math.inf
        steps = abs(jx - ix) + abs(jy - iy)
        for _ in range(steps):
            n = _mark(ix, iy, FREE, nx, ny, stamp, slot, scan_id, out_ix, out_iy, out_kind, n)
            # Never step past the end cell's row or column (float round-off near corners).
            if iy == jy or (ix != jx and tmx < tmy):
                ix += sx
                tmx += tdx
            else:
                iy += sy
                tmy += tdy
        end = FREE
        if hit:
            end = PEOPLE if people[i] else OCCUPIED
        n = _mark(jx, jy, end, nx, ny, stamp, slot, scan_id, out_ix, out_iy, out_kind, n)
    return n


@njit(cache=True)
def apply_evidence(logodds, touched, iy, ix, dl, cap, l_min, l_max):
    """Table 3 in log-odds form for a list of cells: l += dl, clamped to [l_min, l_max].

    Positive evidence never lifts a cell above max(l, cap[k]) (a person's reading is not burned in,
    §3.2 changing environments). Marks `touched` and returns the bounding box (ix0, iy0, ix1, iy1) of
    the cells whose value changed, half-open; (0, 0, 0, 0) when none did.
    """
    bx0, by0, bx1, by1 = 1 << 30, 1 << 30, -1, -1
    for k in range(iy.shape[0]):
        y = iy[k]
        x = ix[k]
        old = logodds[y, x]
        new = old + dl[k]
        if dl[k] > 0.0:
            lim = max(old, cap[k])
            if new > lim:
                new = lim
        if new > l_max:
            new = l_max
        elif new < l_min:
            new = l_min
        touched[y, x] = True
        if new != old:
            logodds[y, x] = new
            if x < bx0:
                bx0 = x
            if x + 1 > bx1:
                bx1 = x + 1
            if y < by0:
                by0 = y
            if y + 1 > by1:
                by1 = y + 1
    if bx1 < 0:
        return 0, 0, 0, 0
    return bx0, by0, bx1, by1


@njit(cache=True)
def kinds_to_evidence(kinds, l_free, l_people, l_occ, people_cap, dl, cap):
    """Per-cell log-odds evidence and cap from the evidence kinds of `laser_evidence`."""
    for k in range(kinds.shape[0]):
        c = kinds[k]
        if c == OCCUPIED:
            dl[k] = l_occ
            cap[k] = np.inf
        elif c == PEOPLE:
            dl[k] = l_people
            cap[k] = people_cap
        else:
            dl[k] = l_free
            cap[k] = np.inf


@njit(cache=True)
def persistence_observe(t, iy, ix, hit, since, last, gap_s, persist_s, hits, seen, hit_id):
    """core.Persistence.observe for one scan's (unique) cells, in place: a cell's run goes on while an echo
    of this scan lies in its 3x3 neighbourhood and no more than gap_s passed since its last hit, starts at
    a hit, ends otherwise; returns, per cell, whether its run is at least persist_s long. `hits` is a
    scratch grid padded by one cell (this scan's echoes are where it equals hit_id), `seen` one of since's
    shape; (per-cell result, True), or (anything, False) with nothing changed when a cell is listed twice."""
    n = iy.shape[0]
    out = np.zeros(n, dtype=np.bool_)
    for k in range(n):
        if seen[iy[k], ix[k]] == hit_id:
            return out, False
        seen[iy[k], ix[k]] = hit_id
        if hit[k]:
            hits[iy[k] + 1, ix[k] + 1] = hit_id
    for k in range(n):
        y, x = iy[k], ix[k]
        near = False
        for dy in range(3):
            for dx in range(3):
                if hits[y + dy, x + dx] == hit_id:
                    near = True
        s = since[y, x]
        if not (near and not math.isnan(s) and t - last[y, x] <= gap_s):
            s = t if hit[k] else math.nan
        since[y, x] = s
        if near:
            last[y, x] = t
        out[k] = hit[k] and t - s >= persist_s - 1e-9
    return out, True


@njit(cache=True, inline="always")
def _arc_cell(x, y, phi, rr, gx0, gy0, res, nx, ny):
    """The cell of the echo-arc point at bearing phi and range rr from (x, y), shared by `unexplained` and
    `arcs_on_laser`: (ix, iy, inside); a point beyond the grid (or not finite) is not inside."""
    px = (x + rr * math.cos(phi) - gx0) / res
    py = (y + rr * math.sin(phi) - gy0) / res
    if not (math.isfinite(px) and math.isfinite(py)):
        return 0, 0, False
    ix = int(math.floor(px))
    iy = int(math.floor(py))
    return ix, iy, not (ix < 0 or iy < 0 or ix >= nx or iy >= ny)


@njit(cache=True)
def unexplained(explains, gx0, gy0, res, x, y, theta, angles, ranges, range_max, offs, rim):
    """core.unexplained_readings per reading: an echo none of whose arc points (angles + offs, at range +
    rim) falls on an `explains` cell; points beyond the grid count as explained."""
    ny, nx = explains.shape
    n = ranges.shape[0]
    out = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        r = ranges[i]
        if not (math.isfinite(r) and r < range_max - 1e-6):
            continue
        rr = r + rim
        odd = True
        for j in range(offs.shape[0]):
            ix, iy, inside = _arc_cell(x, y, theta + angles[i] + offs[j], rr, gx0, gy0, res, nx, ny)
            if not inside or explains[iy, ix]:
                odd = False
                break
        out[i] = odd
    return out


@njit(cache=True)
def ring_cells(x, y, theta, ranges, gx0, gy0, res, nx, ny, ox, oy, pr, angle0, spacing, range_max,
               hidden_margin, use_hidden):
    """The cells a ring scan updates, with their features (core.RingMapper.integrate's first part in one
    pass, the same arithmetic: cells_in_range, interpretation.encode_cells, the hidden-cell filter): iy, ix,
    features (N, 6) float32 and k0 (the reading just before each cell)."""
    count = ranges.shape[0]
    z = np.empty(count)
    for k in range(count):
        z[k] = min(ranges[k], range_max) / range_max
    cx = int(math.floor((x - gx0) / res))
    cy = int(math.floor((y - gy0) / res))
    m = ox.shape[0]
    out_iy = np.empty(m, np.int64)
    out_ix = np.empty(m, np.int64)
    feats = np.empty((m, 6), np.float32)
    out_k0 = np.empty(m, np.int64)
    pr2 = pr ** 2
    pr32 = np.float32(pr)
    rmax32 = np.float32(range_max)
    hm32 = np.float32(hidden_margin)
    two_pi = 2.0 * math.pi
    n = 0
    for j in range(m):
        ix = cx + ox[j]
        iy = cy + oy[j]
        if ix < 0 or ix >= nx or iy < 0 or iy >= ny:
            continue
        dx = gx0 + (ix + 0.5) * res - x
        dy = gy0 + (iy + 0.5) * res - y
        if not (dx * dx + dy * dy <= pr2):
            continue
        rho = math.hypot(dx, dy)
        phi = ((math.atan2(dy, dx) - theta - angle0) % two_pi) / spacing
        k0 = int(math.floor(phi))
        frac = phi - k0
        k0 = k0 % count
        f0 = np.float32(rho / pr)
        za, zb, zc, zd = (np.float32(z[(k0 - 1) % count]), np.float32(z[k0]), np.float32(z[(k0 + 1) % count]),
                          np.float32(z[(k0 + 2) % count]))
        if use_hidden and not (f0 * pr32 <= max(zb, zc) * rmax32 + hm32):   # features 3 and 4
            continue
        out_iy[n] = iy
        out_ix[n] = ix
        feats[n, 0] = f0
        feats[n, 1] = np.float32(frac)
        feats[n, 2] = za
        feats[n, 3] = zb
        feats[n, 4] = zc
        feats[n, 5] = zd
        out_k0[n] = k0
        n += 1
    return out_iy[:n], out_ix[:n], feats[:n], out_k0[:n]


@njit(cache=True)
def arcs_on_laser(lo, l_occ, gx0, gy0, res, x, y, theta, angles, ranges, range_max, offs, rim):
    """Per sonar reading, whether its echo's arc (the points of `unexplained`) lies on the laser map's
    obstacles grown by one cell (the 4-neighbourhood: core.dilate(mask, 1)), with mask lo > l_occ (`occ`)
    and 0 < lo <= l_occ (`person`): ~unexplained(dilate(mask, 1), ...) for both masks in one pass,
    without growing the whole grid. `l_occ` has lo's dtype (numpy compares a float32 grid in float32)."""
    ny, nx = lo.shape
    n = ranges.shape[0]
    occ = np.ones(n, dtype=np.bool_)
    person = np.ones(n, dtype=np.bool_)
    zero = lo.dtype.type(0.0)
    for i in range(n):
        r = ranges[i]
        if not (math.isfinite(r) and r < range_max - 1e-6):
            continue                       # no echo: explained (True), as ~unexplained says
        rr = r + rim
        hit_o = False
        hit_p = False
        for j in range(offs.shape[0]):
            ix, iy, inside = _arc_cell(x, y, theta + angles[i] + offs[j], rr, gx0, gy0, res, nx, ny)
            if not inside:                 # beyond the grid: explained
                hit_o = True
                hit_p = True
                break
            for k in range(5):
                cx = ix + (0, 1, -1, 0, 0)[k]
                cy = iy + (0, 0, 0, 1, -1)[k]
                if cx < 0 or cy < 0 or cx >= nx or cy >= ny:
                    continue
                v = lo[cy, cx]
                if v > l_occ:
                    hit_o = True
                elif v > zero:
                    hit_p = True
            if hit_o and hit_p:
                break
        occ[i] = hit_o
        person[i] = hit_p
    return occ, person


@njit(cache=True)
def decay_toward(logodds, target, touched, f):
    """core.OccupancyGrid.decay in place: l <- l0 + (l - l0) f where not touched (the same float32
    arithmetic as numpy's); touched cleared."""
    ny, nx = logodds.shape
    for iy in range(ny):
        for ix in range(nx):
            if touched[iy, ix]:
                touched[iy, ix] = False
            else:
                t = target[iy, ix]
                logodds[iy, ix] = t + (logodds[iy, ix] - t) * f


@njit(cache=True)
def forget_discs(since, xy, radius, gx0, gy0, res):
    """The node's on_people for every moving person at once: the runs (`since` = nan) of the cells whose
    centre lies within radius + res / 2 of a person (xy (K, 2)), the same cells as the numpy form."""
    ny, nx = since.shape
    k = int(math.ceil(radius / res))
    lim = radius + 0.5 * res
    for j in range(xy.shape[0]):
        x = xy[j, 0]
        y = xy[j, 1]
        cx = int(math.floor((x - gx0) / res))
        cy = int(math.floor((y - gy0) / res))
        x0, y0, x1, y1 = max(cx - k, 0), max(cy - k, 0), min(cx + k + 1, nx), min(cy + k + 1, ny)
        for iy in range(y0, y1):
            wy = gy0 + (iy + 0.5) * res
            for ix in range(x0, x1):
                wx = gx0 + (ix + 0.5) * res
                if math.hypot(wx - x, wy - y) <= lim:
                    since[iy, ix] = math.nan
