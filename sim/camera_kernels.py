"""Column-casting kernels for the simulated cameras (DESIGN §6; the meteor and scenecam images of §5.2).

One ray per image column against the museum's segments and the dynamic cylinders (visitors, stools,
the robot), then each column is painted far to near: floor and ceiling first, the nearest wall, then
every nearer face (exhibits, plates, glass, cylinders). Kernels take only arrays and scalars;
`sim/cameras.py` builds the arrays and `sim/camera_reference.py` is the slow numpy twin they are
tested against.

Conventions shared with the reference (the tests pin them):
- column c looks along yaw + atan((W/2 - c - 0.5) / f): column 0 is the left edge;
- a face at horizontal distance t along the ray projects with scale s = f / (t cos(offset)); height z
  lands on row y = horizon - (z - cz) s, horizon = H/2 + f tan(tilt) (vertical lines stay vertical);
- pixel row r shows a span [top, bottom) when top <= r + 0.5 < bottom;
- hits per column are sorted by (t, ref) and only the `max_hits - 1` nearest non-wall hits are kept;
  the nearest wall closes the list. ref: segment j is j, circle k's entry M + 2k, its exit M + 2k + 1;
- segments are hit for u in [0, 1] and t > T_MIN; parallel rays miss; a circle around the camera is
  not seen.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

T_MIN = 1e-4          # m; nearer hits are ignored (a camera on a surface)
NEAR = 0.05           # m; faces nearer than this (along the view axis) are not drawn

# segment material columns (seg_mat)
M_KIND, M_ZTOP, M_R, M_G, M_B, M_TEX, M_U0, M_U1, M_Z0, M_Z1 = range(10)
N_MAT = 10
# circle columns (circles)
C_X, C_Y, C_RAD, C_Z0, C_Z1, C_R, C_G, C_B = range(8)
N_CIRC = 8
# kinds (equal to shared.museum's WALL, EXHIBIT, GLASS, PLATE)
K_WALL, K_EXHIBIT, K_GLASS, K_PLATE = 0, 1, 2, 3

# scene parameters (params)
P_CEIL, P_FOG_DIST, P_GLASS_ALPHA, P_RIM_ALPHA, P_LIGHT_X, P_LIGHT_Y, P_AMBIENT = range(7)
N_PARAMS = 7

WALL_RGB = (0.86, 0.83, 0.76)
SKIRT_RGB = (0.30, 0.28, 0.26)
SKIRT_Z = 0.12
PANEL_M = 2.5          # m between the wall's panel joints
FLOOR_A = (0.66, 0.58, 0.47)
FLOOR_B = (0.56, 0.49, 0.39)
TILE_FADE_M = 0.8      # m of floor under one pixel row at which the 1 m tiles have faded to their mean
CEIL_RGB = (0.80, 0.80, 0.82)
FOG_RGB = (0.70, 0.70, 0.72)
GLASS_RGB = (0.72, 0.90, 1.0)
RIM_RGB = (0.92, 0.98, 1.0)


@njit(cache=True)
def _ray_seg(ox, oy, dx, dy, x0, y0, x1, y1):
    """Distance along the unit ray to the segment (u in [0, 1], t > T_MIN), inf if it misses or is parallel."""
    ex = x1 - x0
    ey = y1 - y0
    denom = dx * ey - dy * ex
    if denom == 0.0:
        return np.inf
    wx = x0 - ox
    wy = y0 - oy
    t = (wx * ey - wy * ex) / denom
    u = (wx * dy - wy * dx) / denom
    if t > T_MIN and u >= 0.0 and u <= 1.0:
        return t
    return np.inf


@njit(cache=True)
def column_angles(width, f):
    """Offset of each column's ray from the view axis (rad), column 0 at the left edge."""
    out = np.empty(width)
    for c in range(width):
        out[c] = math.atan((0.5 * width - c - 0.5) / f)
    return out


@njit(cache=True)
def _insert(ts, refs, n, cap, t, ref):
    """Insert (t, ref) into the sorted first n entries, keeping at most cap; returns the new n."""
    if n == cap and (t > ts[n - 1] or (t == ts[n - 1] and ref >= refs[n - 1])):
        return n
    k = n if n < cap else cap - 1
    while k > 0 and (ts[k - 1] > t or (ts[k - 1] == t and refs[k - 1] > ref)):
        ts[k] = ts[k - 1]
        refs[k] = refs[k - 1]
        k -= 1
    ts[k] = t
    refs[k] = ref
    return n + 1 if n < cap else n


@njit(cache=True)
def column_hits(cx, cy, yaw, offsets, segs, seg_kind, circles, max_hits):
    """Per column, every hit nearer than the nearest wall, sorted near to far, the wall last.

    Returns (hit_t (W, max_hits), hit_ref (W, max_hits) int64, n_hits (W,)); unused slots hold inf / -1.
    """
    w = offsets.shape[0]
    m = segs.shape[0]
    hit_t = np.full((w, max_hits), np.inf)
    hit_ref = np.full((w, max_hits), -1, dtype=np.int64)
    n_hits = np.zeros(w, dtype=np.int64)
    cap = max_hits - 1
    for c in range(w):
        a = yaw + offsets[c]
        dx = math.cos(a)
        dy = math.sin(a)
        t_wall = np.inf
        j_wall = -1
        for j in range(m):
            if seg_kind[j] != K_WALL:
                continue
            t = _ray_seg(cx, cy, dx, dy, segs[j, 0], segs[j, 1], segs[j, 2], segs[j, 3])
            if t < t_wall:
                t_wall = t
                j_wall = j
        ts = hit_t[c]
        refs = hit_ref[c]
        n = 0
        for j in range(m):
            if seg_kind[j] == K_WALL:
                continue
            t = _ray_seg(cx, cy, dx, dy, segs[j, 0], segs[j, 1], segs[j, 2], segs[j, 3])
            if t < t_wall:
                n = _insert(ts, refs, n, cap, t, j)
        for k in range(circles.shape[0]):
            fx = cx - circles[k, C_X]
            fy = cy - circles[k, C_Y]
            r = circles[k, C_RAD]
            cc = fx * fx + fy * fy - r * r
            if cc <= 0.0:
                continue
            b = fx * dx + fy * dy
            if b >= 0.0:
                continue
            disc = b * b - cc
            if disc < 0.0:
                continue
            sq = math.sqrt(disc)
            t_in = -b - sq
            t_out = -b + sq
            if t_in > T_MIN and t_in < t_wall:
                n = _insert(ts, refs, n, cap, t_in, m + 2 * k)
            if t_out > T_MIN and t_out < t_wall:
                n = _insert(ts, refs, n, cap, t_out, m + 2 * k + 1)
        if j_wall >= 0:
            ts[n] = t_wall
            refs[n] = j_wall
            n += 1
        n_hits[c] = n
    return hit_t, hit_ref, n_hits


@njit(cache=True)
def _fog(v, fog_c, k):
    return v * (1.0 - k) + fog_c * k


@njit(cache=True)
def _span(top, bottom, height):
    """Rows [r0, r1) whose centres lie in [top, bottom), clipped to the image."""
    r0 = max(0, int(math.ceil(top - 0.5)))
    r1 = min(height, int(math.ceil(bottom - 0.5)))
    return r0, r1


@njit(cache=True)
def shade_columns(img, hit_t, hit_ref, n_hits, cx, cy, cz, yaw, tilt, f, offsets,
                  segs, seg_mat, circles, textures, params):
    """Paint every column of img (H, W, 3) uint8 from its hits, far to near (see the module docstring)."""
    height = img.shape[0]
    width = img.shape[1]
    m = segs.shape[0]
    ceil_z = params[P_CEIL]
    fog_d = params[P_FOG_DIST]
    g_alpha = params[P_GLASS_ALPHA]
    rim_alpha = params[P_RIM_ALPHA]
    lx = params[P_LIGHT_X]
    ly = params[P_LIGHT_Y]
    amb = params[P_AMBIENT]
    horizon = 0.5 * height + f * math.tan(tilt)
    col = np.empty((height, 3))
    th = textures.shape[1]
    tw = textures.shape[2]
    for c in range(width):
        a = yaw + offsets[c]
        dx = math.cos(a)
        dy = math.sin(a)
        cos_off = math.cos(offsets[c])
        # background: tiled floor below the horizon, ceiling above, fog at the horizon
        for r in range(height):
            y = r + 0.5
            if y > horizon:
                t = cz * f / (y - horizon) / cos_off
                px = cx + t * dx
                py = cy + t * dy
                k = 1.0 - math.exp(-t / fog_d)
                # the tiles fade to their mean where a pixel spans most of a tile (no moire far away)
                w = max(0.0, 1.0 - t * t / (cz * f) / TILE_FADE_M)
                sg = w if (int(math.floor(px)) + int(math.floor(py))) % 2 == 0 else -w
                for ch in range(3):
                    mid = 0.5 * (FLOOR_A[ch] + FLOOR_B[ch])
                    col[r, ch] = _fog(mid + sg * 0.5 * (FLOOR_A[ch] - FLOOR_B[ch]), FOG_RGB[ch], k)
            elif y < horizon:
                t = (ceil_z - cz) * f / (horizon - y) / cos_off
                k = 1.0 - math.exp(-t / fog_d)
                col[r, 0] = _fog(CEIL_RGB[0], FOG_RGB[0], k)
                col[r, 1] = _fog(CEIL_RGB[1], FOG_RGB[1], k)
                col[r, 2] = _fog(CEIL_RGB[2], FOG_RGB[2], k)
            else:
                col[r, 0] = FOG_RGB[0]
                col[r, 1] = FOG_RGB[1]
                col[r, 2] = FOG_RGB[2]
        for q in range(n_hits[c] - 1, -1, -1):
            t = hit_t[c, q]
            ref = hit_ref[c, q]
            depth = t * cos_off
            if depth < NEAR:
                continue
            s = f / depth
            k = 1.0 - math.exp(-t / fog_d)
            hx = cx + t * dx
            hy = cy + t * dy
            if ref < m:
                kind = int(seg_mat[ref, M_KIND])
                ex = segs[ref, 2] - segs[ref, 0]
                ey = segs[ref, 3] - segs[ref, 1]
                seg_len = math.sqrt(ex * ex + ey * ey)
                nx = ey / seg_len
                ny = -ex / seg_len
                u_m = ((hx - segs[ref, 0]) * ex + (hy - segs[ref, 1]) * ey) / seg_len
                diffuse = amb + (1.0 - amb) * abs(nx * lx + ny * ly)
                entry = dx * nx + dy * ny < 0.0
                if kind == K_WALL:
                    z_top = ceil_z
                else:
                    z_top = seg_mat[ref, M_ZTOP]
                r0, r1 = _span(horizon - (z_top - cz) * s, horizon + cz * s, height)
                if kind == K_GLASS:
                    pix_m = 1.0 / s
                    edge = u_m < 1.5 * pix_m or seg_len - u_m < 1.5 * pix_m
                    al = rim_alpha if edge else g_alpha
                    for r in range(r0, r1):
                        col[r, 0] = col[r, 0] * (1.0 - al) + GLASS_RGB[0] * al
                        col[r, 1] = col[r, 1] * (1.0 - al) + GLASS_RGB[1] * al
                        col[r, 2] = col[r, 2] * (1.0 - al) + GLASS_RGB[2] * al
                    rr0, rr1 = _span(horizon - (z_top - cz) * s - 1.0, horizon - (z_top - cz) * s + 1.0, height)
                    for r in range(rr0, rr1):
                        col[r, 0] = col[r, 0] * (1.0 - rim_alpha) + RIM_RGB[0] * rim_alpha
                        col[r, 1] = col[r, 1] * (1.0 - rim_alpha) + RIM_RGB[1] * rim_alpha
                        col[r, 2] = col[r, 2] * (1.0 - rim_alpha) + RIM_RGB[2] * rim_alpha
                    continue
                if kind == K_WALL:
                    joint = (u_m % PANEL_M) < 1.0 / s
                    for r in range(r0, r1):
                        z = cz + (horizon - (r + 0.5)) / s
                        if z < SKIRT_Z:
                            cr, cg, cb = SKIRT_RGB[0], SKIRT_RGB[1], SKIRT_RGB[2]
                        elif joint:
                            cr, cg, cb = 0.8 * WALL_RGB[0], 0.8 * WALL_RGB[1], 0.8 * WALL_RGB[2]
                        else:
                            cr, cg, cb = WALL_RGB[0], WALL_RGB[1], WALL_RGB[2]
                        col[r, 0] = _fog(cr * diffuse, FOG_RGB[0], k)
                        col[r, 1] = _fog(cg * diffuse, FOG_RGB[1], k)
                        col[r, 2] = _fog(cb * diffuse, FOG_RGB[2], k)
                    continue
                br = seg_mat[ref, M_R]
                bg = seg_mat[ref, M_G]
                bb = seg_mat[ref, M_B]
                if not entry:
                    # a back face, painted as the top: a nearer front face covers all but the top's part
                    for r in range(r0, r1):
                        col[r, 0] = _fog(min(1.0, br * 1.2 + 0.05), FOG_RGB[0], k)
                        col[r, 1] = _fog(min(1.0, bg * 1.2 + 0.05), FOG_RGB[1], k)
                        col[r, 2] = _fog(min(1.0, bb * 1.2 + 0.05), FOG_RGB[2], k)
                    continue
                tex = int(seg_mat[ref, M_TEX])
                u0 = seg_mat[ref, M_U0]
                u1 = seg_mat[ref, M_U1]
                z0 = seg_mat[ref, M_Z0]
                z1 = seg_mat[ref, M_Z1]
                on_plaque = tex >= 0 and u_m >= u0 and u_m < u1
                tx = 0
                if on_plaque:
                    tx = min(tw - 1, int((u_m - u0) / (u1 - u0) * tw))
                for r in range(r0, r1):
                    cr, cg, cb = br, bg, bb
                    if on_plaque:
                        z = cz + (horizon - (r + 0.5)) / s
                        if z >= z0 and z < z1:
                            ty = min(th - 1, int((z1 - z) / (z1 - z0) * th))
                            cr = textures[tex, ty, tx, 0] / 255.0
                            cg = textures[tex, ty, tx, 1] / 255.0
                            cb = textures[tex, ty, tx, 2] / 255.0
                    col[r, 0] = _fog(cr * diffuse, FOG_RGB[0], k)
                    col[r, 1] = _fog(cg * diffuse, FOG_RGB[1], k)
                    col[r, 2] = _fog(cb * diffuse, FOG_RGB[2], k)
            else:
                kk = (ref - m) // 2
                entry = (ref - m) % 2 == 0
                z_lo = circles[kk, C_Z0]
                z_hi = circles[kk, C_Z1]
                r0, r1 = _span(horizon - (z_hi - cz) * s, horizon - (z_lo - cz) * s, height)
                br = circles[kk, C_R]
                bg = circles[kk, C_G]
                bb = circles[kk, C_B]
                if entry:
                    nx = (hx - circles[kk, C_X]) / circles[kk, C_RAD]
                    ny = (hy - circles[kk, C_Y]) / circles[kk, C_RAD]
                    diffuse = amb + (1.0 - amb) * max(0.0, -(nx * dx + ny * dy)) * 0.5 \
                        + (1.0 - amb) * 0.5 * abs(nx * lx + ny * ly)
                else:
                    diffuse = 1.0
                    br = min(1.0, br * 1.2 + 0.05)
                    bg = min(1.0, bg * 1.2 + 0.05)
                    bb = min(1.0, bb * 1.2 + 0.05)
                for r in range(r0, r1):
                    col[r, 0] = _fog(br * diffuse, FOG_RGB[0], k)
                    col[r, 1] = _fog(bg * diffuse, FOG_RGB[1], k)
                    col[r, 2] = _fog(bb * diffuse, FOG_RGB[2], k)
        for r in range(height):
            for ch in range(3):
                v = col[r, ch] * 255.0 + 0.5
                img[r, c, ch] = 0 if v < 0.0 else (255 if v > 255.0 else int(v))
    return img
