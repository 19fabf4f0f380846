"""The slow numpy twin of sim/camera_kernels.py: the same column casting, written as array operations.

It exists to test the kernels against (and as the benchmark's baseline): every ray against every
segment and circle at once by broadcasting, then each column painted with numpy row masks. The
conventions are the kernels' (see that module's docstring).
"""

from __future__ import annotations

import numpy as np

from sim.camera_kernels import (
    C_B,
    C_G,
    C_R,
    C_RAD,
    C_X,
    C_Y,
    C_Z0,
    C_Z1,
    CEIL_RGB,
    FLOOR_A,
    FLOOR_B,
    FOG_RGB,
    GLASS_RGB,
    K_GLASS,
    K_WALL,
    M_B,
    M_G,
    M_KIND,
    M_R,
    M_TEX,
    M_U0,
    M_U1,
    M_Z0,
    M_Z1,
    M_ZTOP,
    NEAR,
    P_AMBIENT,
    P_CEIL,
    P_FOG_DIST,
    P_GLASS_ALPHA,
    P_LIGHT_X,
    P_LIGHT_Y,
    P_RIM_ALPHA,
    PANEL_M,
    RIM_RGB,
    SKIRT_RGB,
    SKIRT_Z,
    T_MIN,
    TILE_FADE_M,
    WALL_RGB,
)


def column_angles_ref(width: int, f: float) -> np.ndarray:
    """Offsets of the column rays from the view axis, column 0 at the left edge."""
    return np.arctan((0.5 * width - np.arange(width) - 0.5) / f)


def column_hits_ref(cx: float, cy: float, yaw: float, offsets: np.ndarray, segs: np.ndarray,
                    seg_kind: np.ndarray, circles: np.ndarray, max_hits: int
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All rays against all segments and circles by broadcasting; the same output as column_hits."""
    w = len(offsets)
    m = len(segs)
    a = yaw + offsets
    dx, dy = np.cos(a)[:, None], np.sin(a)[:, None]
    x0, y0, x1, y1 = (segs[:, i][None, :] for i in range(4))
    ex, ey = x1 - x0, y1 - y0
    wx, wy = x0 - cx, y0 - cy
    denom = dx * ey - dy * ex
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (wx * ey - wy * ex) / denom
        u = (wx * dy - wy * dx) / denom
    ok = (denom != 0) & (t > T_MIN) & (u >= 0) & (u <= 1)
    t_seg = np.where(ok, t, np.inf)
    wall = seg_kind[None, :] == K_WALL
    t_walls = np.where(wall, t_seg, np.inf)
    j_wall = np.argmin(t_walls, axis=1) if m else np.zeros(w, dtype=np.int64)
    t_wall = t_walls[np.arange(w), j_wall] if m else np.full(w, np.inf)
    cand_t = [np.where(~wall & (t_seg < t_wall[:, None]), t_seg, np.inf)]
    cand_ref = [np.broadcast_to(np.arange(m), (w, m))]
    if len(circles):
        fx = cx - circles[:, C_X][None, :]
        fy = cy - circles[:, C_Y][None, :]
        cc = fx * fx + fy * fy - circles[:, C_RAD][None, :] ** 2
        b = fx * dx + fy * dy
        disc = b * b - cc
        seen = (cc > 0) & (b < 0) & (disc >= 0)
        sq = np.sqrt(np.where(seen, disc, 0.0))
        for sign, off in ((-1.0, 0), (1.0, 1)):
            tc = -b + sign * sq
            good = seen & (tc > T_MIN) & (tc < t_wall[:, None])
            cand_t.append(np.where(good, tc, np.inf))
            cand_ref.append(np.broadcast_to(m + 2 * np.arange(len(circles)) + off, (w, len(circles))))
    all_t = np.hstack(cand_t)
    all_ref = np.hstack(cand_ref)
    hit_t = np.full((w, max_hits), np.inf)
    hit_ref = np.full((w, max_hits), -1, dtype=np.int64)
    n_hits = np.zeros(w, dtype=np.int64)
    for c in range(w):
        keep = np.isfinite(all_t[c])
        tt, rr = all_t[c][keep], all_ref[c][keep]
        order = np.lexsort((rr, tt))[: max_hits - 1]
        n = len(order)
        hit_t[c, :n], hit_ref[c, :n] = tt[order], rr[order]
        if np.isfinite(t_wall[c]):
            hit_t[c, n], hit_ref[c, n] = t_wall[c], j_wall[c]
            n += 1
        n_hits[c] = n
    return hit_t, hit_ref, n_hits


def _fog(rgb: np.ndarray, k: np.ndarray | float) -> np.ndarray:
    k = np.asarray(k, dtype=np.float64)[..., None] if np.ndim(k) else k
    return rgb * (1.0 - k) + np.asarray(FOG_RGB) * k


def shade_columns_ref(height: int, width: int, hit_t: np.ndarray, hit_ref: np.ndarray, n_hits: np.ndarray,
                      cx: float, cy: float, cz: float, yaw: float, tilt: float, f: float, offsets: np.ndarray,
                      segs: np.ndarray, seg_mat: np.ndarray, circles: np.ndarray, textures: np.ndarray,
                      params: np.ndarray) -> np.ndarray:
    """The image (H, W, 3) uint8 shade_columns paints, column by column with numpy row masks."""
    m = len(segs)
    ceil_z, fog_d = params[P_CEIL], params[P_FOG_DIST]
    g_alpha, rim_alpha = params[P_GLASS_ALPHA], params[P_RIM_ALPHA]
    lx, ly, amb = params[P_LIGHT_X], params[P_LIGHT_Y], params[P_AMBIENT]
    horizon = 0.5 * height + f * np.tan(tilt)
    y = np.arange(height) + 0.5
    img = np.zeros((height, width, 3), dtype=np.uint8)
    th, tw = textures.shape[1], textures.shape[2]
    for c in range(width):
        a = yaw + offsets[c]
        dx, dy, cos_off = np.cos(a), np.sin(a), np.cos(offsets[c])
        col = np.empty((height, 3))
        col[:] = FOG_RGB
        fl = y > horizon
        t = cz * f / (y[fl] - horizon) / cos_off
        tile = (np.floor(cx + t * dx).astype(np.int64) + np.floor(cy + t * dy).astype(np.int64)) % 2 == 0
        w = np.maximum(0.0, 1.0 - t * t / (cz * f) / TILE_FADE_M)
        sg = np.where(tile, w, -w)[:, None]
        a, b = np.asarray(FLOOR_A), np.asarray(FLOOR_B)
        col[fl] = _fog(0.5 * (a + b) + sg * 0.5 * (a - b), 1.0 - np.exp(-t / fog_d))
        ce = y < horizon
        t = (ceil_z - cz) * f / (horizon - y[ce]) / cos_off
        col[ce] = _fog(np.broadcast_to(np.asarray(CEIL_RGB), (int(ce.sum()), 3)), 1.0 - np.exp(-t / fog_d))
        for q in range(n_hits[c] - 1, -1, -1):
            t, ref = hit_t[c, q], int(hit_ref[c, q])
            depth = t * cos_off
            if depth < NEAR:
                continue
            s = f / depth
            k = 1.0 - np.exp(-t / fog_d)
            hx, hy = cx + t * dx, cy + t * dy
            if ref < m:
                kind = int(seg_mat[ref, M_KIND])
                ex, ey = segs[ref, 2] - segs[ref, 0], segs[ref, 3] - segs[ref, 1]
                seg_len = np.sqrt(ex * ex + ey * ey)
                nx, ny = ey / seg_len, -ex / seg_len
                u_m = ((hx - segs[ref, 0]) * ex + (hy - segs[ref, 1]) * ey) / seg_len
                diffuse = amb + (1.0 - amb) * abs(nx * lx + ny * ly)
                entry = dx * nx + dy * ny < 0.0
                z_top = ceil_z if kind == K_WALL else seg_mat[ref, M_ZTOP]
                top = horizon - (z_top - cz) * s
                rows = (y >= top) & (y < horizon + cz * s)
                if kind == K_GLASS:
                    edge = u_m < 1.5 / s or seg_len - u_m < 1.5 / s
                    al = rim_alpha if edge else g_alpha
                    col[rows] = col[rows] * (1.0 - al) + np.asarray(GLASS_RGB) * al
                    rim = (y >= top - 1.0) & (y < top + 1.0)
                    col[rim] = col[rim] * (1.0 - rim_alpha) + np.asarray(RIM_RGB) * rim_alpha
                    continue
                z = cz + (horizon - y) / s
                if kind == K_WALL:
                    base = np.asarray(WALL_RGB) * (0.8 if (u_m % PANEL_M) < 1.0 / s else 1.0)
                    rgb = np.where((z < SKIRT_Z)[:, None], np.asarray(SKIRT_RGB), base)
                    col[rows] = _fog(rgb[rows] * diffuse, k)
                    continue
                base = seg_mat[ref, [M_R, M_G, M_B]]
                if not entry:
                    col[rows] = _fog(np.minimum(1.0, base * 1.2 + 0.05), k)
                    continue
                rgb = np.broadcast_to(base, (height, 3)).copy()
                tex = int(seg_mat[ref, M_TEX])
                u0, u1, z0, z1 = seg_mat[ref, [M_U0, M_U1, M_Z0, M_Z1]]
                if tex >= 0 and u0 <= u_m < u1:
                    tx = min(tw - 1, int((u_m - u0) / (u1 - u0) * tw))
                    band = (z >= z0) & (z < z1)
                    ty = np.minimum(th - 1, ((z1 - z[band]) / (z1 - z0) * th).astype(np.int64))
                    rgb[band] = textures[tex, ty, tx] / 255.0
                col[rows] = _fog(rgb[rows] * diffuse, k)
            else:
                kk, entry = (ref - m) // 2, (ref - m) % 2 == 0
                z_lo, z_hi = circles[kk, C_Z0], circles[kk, C_Z1]
                rows = (y >= horizon - (z_hi - cz) * s) & (y < horizon - (z_lo - cz) * s)
                base = circles[kk, [C_R, C_G, C_B]]
                if entry:
                    nx = (hx - circles[kk, C_X]) / circles[kk, C_RAD]
                    ny = (hy - circles[kk, C_Y]) / circles[kk, C_RAD]
                    diffuse = (amb + (1.0 - amb) * max(0.0, -(nx * dx + ny * dy)) * 0.5
                               + (1.0 - amb) * 0.5 * abs(nx * lx + ny * ly))
                else:
                    diffuse, base = 1.0, np.minimum(1.0, base * 1.2 + 0.05)
                col[rows] = _fog(base * diffuse, k)
        img[:, c] = np.clip(np.floor(col * 255.0 + 0.5), 0, 255).astype(np.uint8)
    return img
