"""numba kernels of web_position: the path decimation the live feed sends (§5.2's map)."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _rdp_keep(p, tol, keep):
    """Douglas-Peucker with an explicit stack: keep[i] for every point within `tol` of the kept polyline."""
    n = p.shape[0]
    keep[0] = True
    keep[n - 1] = True
    stack = np.empty((n, 2), np.int64)
    top = 0
    stack[0, 0] = 0
    stack[0, 1] = n - 1
    top = 1
    while top > 0:
        top -= 1
        a = stack[top, 0]
        b = stack[top, 1]
        if b - a < 2:
            continue
        ax, ay = p[a, 0], p[a, 1]
        dx, dy = p[b, 0] - ax, p[b, 1] - ay
        L2 = dx * dx + dy * dy
        best, bi = -1.0, -1
        for i in range(a + 1, b):
            px, py = p[i, 0] - ax, p[i, 1] - ay
            if L2 > 0.0:
                u = (px * dx + py * dy) / L2
                u = min(1.0, max(0.0, u))
                ex, ey = px - u * dx, py - u * dy
            else:
                ex, ey = px, py
            d = ex * ex + ey * ey
            if d > best:
                best, bi = d, i
        if best > tol * tol:
            keep[bi] = True
            stack[top, 0] = a
            stack[top, 1] = bi
            stack[top + 1, 0] = bi
            stack[top + 1, 1] = b
            top += 2


def rdp_keep(points: np.ndarray, tolerance: float) -> np.ndarray:
    """Mask of the points Douglas-Peucker keeps for a polyline (N, 2) within `tolerance` (m)."""
    p = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
    keep = np.zeros(len(p), dtype=np.bool_)
    if len(p) <= 2:
        keep[:] = True
        return keep
    _rdp_keep(p, float(tolerance), keep)
    return keep
