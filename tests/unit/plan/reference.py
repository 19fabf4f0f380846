"""Slow, obvious references for the planner's kernels: Dijkstra with heapq, brute-force clearance."""

from __future__ import annotations

import heapq
import math

import numpy as np

SQRT2 = math.sqrt(2.0)


def dijkstra_values(c: np.ndarray, cd: np.ndarray, goals: list[tuple[int, int]]) -> np.ndarray:
    """Cost from every cell to the nearest goal; a step into n costs c[n] (axis) or cd[n] (diagonal);
    cells with infinite cost are never entered and have infinite value (goals excepted)."""
    ny, nx = c.shape
    V = np.full((ny, nx), np.inf)
    heap = []
    for ix, iy in goals:
        V[iy, ix] = 0.0
        heap.append((0.0, ix, iy))
    heapq.heapify(heap)
    done = np.zeros((ny, nx), dtype=bool)
    while heap:
        d, x, y = heapq.heappop(heap)
        if done[y, x]:
            continue
        done[y, x] = True
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                px, py = x + dx, y + dy       # predecessor: a cell that steps into (x, y)
                if (dx == 0 and dy == 0) or not (0 <= px < nx and 0 <= py < ny):
                    continue
                if not np.isfinite(c[py, px]) or not np.isfinite(c[y, x]):
                    continue
                w = cd[y, x] if dx and dy else c[y, x]
                nd = V[y, x] + w
                if nd < V[py, px]:
                    V[py, px] = nd
                    heapq.heappush(heap, (nd, px, py))
    return V


def clearance_brute(occ: np.ndarray, res: float, cap: float) -> np.ndarray:
    """Distance from each cell centre to the nearest occupied cell's square, capped."""
    ny, nx = occ.shape
    out = np.full((ny, nx), cap)
    oy, ox = np.nonzero(occ)
    for y in range(ny):
        for x in range(nx):
            if len(ox) == 0:
                continue
            ax = np.maximum(np.abs(ox - x) - 0.5, 0.0)
            ay = np.maximum(np.abs(oy - y) - 0.5, 0.0)
            out[y, x] = min(float(np.sqrt(ax * ax + ay * ay).min()) * res, cap)
    return out
