"""The visitors' sense of the museum: a coarse clearance grid and Dijkstra flow fields (DESIGN §6).

People walk around walls, exhibits, glass cases and metal plates without thinking; the simulator
gives them that knowledge once, at construction: the signed clearance of every cell of a coarse
grid (0.25 m), its gradient (which way is "away from the wall"), and per walking target a
distance field from an 8-connected Dijkstra and the flow direction it induces. Sampling the fields
at a visitor's position is done inside the crowd's numba kernel (`sample_*` below are njit helpers).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba
import numpy as np

from shared.geometry import GridSpec
from shared.museum import Museum, distance_to_segments, points_in_polygon, polygon_edges, solid_clearance

BLOCKED_CLEARANCE = 0.05   # m; a cell whose centre is this close to a solid is not walkable at all
TIGHT_CLEARANCE = 0.35     # m; below this a body of ~0.25 m radius scrapes the solid: only if needed
ROOMY_CLEARANCE = 0.6      # m; below this people still prefer to keep off the wall a little
TIGHT_COST = 5.0           # cost multipliers of those bands: paths keep to open floor where they can
NEAR_COST = 1.5


@dataclass(frozen=True)
class NavGrid:
    """Static walking knowledge on one grid (arrays indexed [iy, ix])."""

    grid: GridSpec
    clearance: np.ndarray = field(repr=False)   # (ny, nx) signed distance of cell centres to solids, m
    gradient: np.ndarray = field(repr=False)    # (ny, nx, 2) unit vectors pointing away from solids
    cost: np.ndarray = field(repr=False)        # (ny, nx) per-metre cost multiplier; inf = not walkable
    interior: np.ndarray = field(repr=False)    # (ny, nx) bool: walkable and connected to the home position

    @property
    def params(self) -> np.ndarray:
        """(origin_x, origin_y, resolution, nx, ny) as float64, the form the kernels take."""
        g = self.grid
        return np.array([g.origin_x, g.origin_y, g.resolution, g.nx, g.ny], dtype=np.float64)

    def walkable(self) -> np.ndarray:
        """Cells a visitor may step on at all (finite cost)."""
        return np.isfinite(self.cost)

    def roomy(self) -> np.ndarray:
        """Cells a visitor's body fits in comfortably (centre clear of every solid by TIGHT_CLEARANCE)."""
        return self.clearance >= TIGHT_CLEARANCE


def build_nav_grid(museum: Museum, resolution: float = 0.25, margin: float = 0.5) -> NavGrid:
    """Rasterise the museum's solids into the visitors' clearance/cost grid (exact clearance at centres)."""
    grid = GridSpec.covering(*museum.bounds, resolution=resolution, margin=margin)
    xs, ys = grid.cell_centers()
    pts = np.column_stack([xs.ravel(), ys.ravel()])
    clearance = solid_clearance(museum, pts).reshape(grid.shape)
    clearance = np.where(np.isfinite(clearance), clearance, 100.0)
    gy, gx = np.gradient(clearance, resolution)
    norm = np.hypot(gx, gy)
    norm[norm < 1e-9] = 1.0
    gradient = np.stack([gx / norm, gy / norm], axis=-1)
    cost = np.ones(grid.shape)
    cost[clearance < ROOMY_CLEARANCE] = NEAR_COST
    cost[clearance < TIGHT_CLEARANCE] = TIGHT_COST
    cost[clearance < BLOCKED_CLEARANCE] = np.inf
    # The museum's inside is what can be walked to from home; the strip outside the outer walls is not.
    hx, hy = grid.world_to_cell(museum.home[0], museum.home[1])
    seed = np.zeros(grid.shape, dtype=bool)
    if grid.contains_cell(hx, hy) and np.isfinite(cost[hy, hx]):
        seed[hy, hx] = True
    interior = np.isfinite(_dijkstra(cost, seed, resolution))
    return NavGrid(grid, clearance, np.ascontiguousarray(gradient), cost, interior)


def distance_field(nav: NavGrid, sources: np.ndarray) -> np.ndarray:
    """Walking distance (ny, nx) from every cell to the nearest source cell (bool mask); inf: unreachable."""
    src = np.asarray(sources, dtype=bool)
    if src.shape != nav.grid.shape:
        raise ValueError(f"distance_field: sources: expected shape {nav.grid.shape}, got {src.shape}")
    src = src & nav.interior
    return _dijkstra(nav.cost, src, nav.grid.resolution)


def flow_field(dist: np.ndarray) -> np.ndarray:
    """Unit direction (ny, nx, 2) float32 from each cell toward its lowest neighbour; zero at sources."""
    return _flow(dist)


def sources_near(nav: NavGrid, polygons: list[np.ndarray], point: tuple[float, float], reach: float
                 ) -> np.ndarray:
    """Roomy inside cells within `reach` of an object (the union of polygons, else the point)."""
    xs, ys = nav.grid.cell_centers()
    pts = np.column_stack([xs.ravel(), ys.ravel()])
    if polygons:
        d = np.full(len(pts), np.inf)
        for poly in polygons:
            dp = distance_to_segments(pts, polygon_edges(poly)).min(axis=1)
            dp[points_in_polygon(pts, poly)] = 0.0
            d = np.minimum(d, dp)
    else:
        d = np.hypot(pts[:, 0] - point[0], pts[:, 1] - point[1])
    return (d.reshape(nav.grid.shape) <= reach) & nav.roomy() & nav.interior


# --------------------------------------------------------------------------------------------------
# Kernels
# --------------------------------------------------------------------------------------------------

_NB_DX = np.array([1, -1, 0, 0, 1, 1, -1, -1], dtype=np.int64)
_NB_DY = np.array([0, 0, 1, -1, 1, -1, 1, -1], dtype=np.int64)


@numba.njit(cache=True)
def _dijkstra(cost: np.ndarray, sources: np.ndarray, res: float) -> np.ndarray:
    """8-connected Dijkstra on a cost grid (binary heap of (dist, cell)); diagonals never cut corners."""
    ny, nx = cost.shape
    dist = np.full((ny, nx), np.inf)
    cap = ny * nx * 8 + 16
    heap_d = np.empty(cap)
    heap_c = np.empty(cap, dtype=np.int64)
    n = 0
    for iy in range(ny):
        for ix in range(nx):
            if sources[iy, ix]:
                dist[iy, ix] = 0.0
                heap_d[n] = 0.0
                heap_c[n] = iy * nx + ix
                n += 1
    # Sources all have key 0, so the array is a valid heap already.
    diag = math.sqrt(2.0)
    while n > 0:
        d0 = heap_d[0]
        c0 = heap_c[0]
        n -= 1
        if n > 0:
            # Pop: move the last element to the root and sift it down.
            kd, kc = heap_d[n], heap_c[n]
            i = 0
            while True:
                l_ = 2 * i + 1
                if l_ >= n:
                    break
                r_ = l_ + 1
                m = l_
                if r_ < n and heap_d[r_] < heap_d[l_]:
                    m = r_
                if heap_d[m] >= kd:
                    break
                heap_d[i] = heap_d[m]
                heap_c[i] = heap_c[m]
                i = m
            heap_d[i] = kd
            heap_c[i] = kc
        iy0 = c0 // nx
        ix0 = c0 - iy0 * nx
        if d0 > dist[iy0, ix0]:
            continue
        for k in range(8):
            ix1 = ix0 + _NB_DX[k]
            iy1 = iy0 + _NB_DY[k]
            if ix1 < 0 or iy1 < 0 or ix1 >= nx or iy1 >= ny:
                continue
            c1 = cost[iy1, ix1]
            if not math.isfinite(c1):
                continue
            step = res
            if k >= 4:
                if not (math.isfinite(cost[iy0, ix1]) and math.isfinite(cost[iy1, ix0])):
                    continue
                step = res * diag
            nd = d0 + step * 0.5 * (cost[iy0, ix0] + c1)
            if nd < dist[iy1, ix1]:
                dist[iy1, ix1] = nd
                # Push and sift up.
                i = n
                n += 1
                while i > 0:
                    p = (i - 1) // 2
                    if heap_d[p] <= nd:
                        break
                    heap_d[i] = heap_d[p]
                    heap_c[i] = heap_c[p]
                    i = p
                heap_d[i] = nd
                heap_c[i] = iy1 * nx + ix1
    return dist


@numba.njit(cache=True)
def _flow(dist: np.ndarray) -> np.ndarray:
    ny, nx = dist.shape
    out = np.zeros((ny, nx, 2), dtype=np.float32)
    inv = 1.0 / math.sqrt(2.0)
    for iy in range(ny):
        for ix in range(nx):
            d0 = dist[iy, ix]
            if not math.isfinite(d0) or d0 <= 0.0:
                continue
            best = d0
            bk = -1
            for k in range(8):
                ix1 = ix + _NB_DX[k]
                iy1 = iy + _NB_DY[k]
                if ix1 < 0 or iy1 < 0 or ix1 >= nx or iy1 >= ny:
                    continue
                if dist[iy1, ix1] < best:
                    best = dist[iy1, ix1]
                    bk = k
            if bk >= 0:
                s = inv if bk >= 4 else 1.0
                out[iy, ix, 0] = _NB_DX[bk] * s
                out[iy, ix, 1] = _NB_DY[bk] * s
    return out


@numba.njit(cache=True, inline="always")
def cell_of(px: float, py: float, gp: np.ndarray) -> tuple[int, int]:
    """The cell (ix, iy) holding a point, clamped to the grid (gp = NavGrid.params)."""
    ix = int(math.floor((px - gp[0]) / gp[2]))
    iy = int(math.floor((py - gp[1]) / gp[2]))
    ix = min(max(ix, 0), int(gp[3]) - 1)
    iy = min(max(iy, 0), int(gp[4]) - 1)
    return ix, iy


@numba.njit(cache=True)
def sample_scalar(f: np.ndarray, px: float, py: float, gp: np.ndarray) -> float:
    """Bilinear interpolation of a (ny, nx) field between cell centres, clamped at the border."""
    fx = (px - gp[0]) / gp[2] - 0.5
    fy = (py - gp[1]) / gp[2] - 0.5
    nx, ny = int(gp[3]), int(gp[4])
    fx = min(max(fx, 0.0), nx - 1.000001)
    fy = min(max(fy, 0.0), ny - 1.000001)
    ix, iy = int(fx), int(fy)
    ax, ay = fx - ix, fy - iy
    return ((1 - ax) * (1 - ay) * f[iy, ix] + ax * (1 - ay) * f[iy, ix + 1]
            + (1 - ax) * ay * f[iy + 1, ix] + ax * ay * f[iy + 1, ix + 1])


@numba.njit(cache=True)
def sample_vector(f: np.ndarray, px: float, py: float, gp: np.ndarray) -> tuple[float, float]:
    """Bilinear interpolation of a (ny, nx, 2) field, normalised (zero where the field is zero)."""
    fx = (px - gp[0]) / gp[2] - 0.5
    fy = (py - gp[1]) / gp[2] - 0.5
    nx, ny = int(gp[3]), int(gp[4])
    fx = min(max(fx, 0.0), nx - 1.000001)
    fy = min(max(fy, 0.0), ny - 1.000001)
    ix, iy = int(fx), int(fy)
    ax, ay = fx - ix, fy - iy
    w00, w10, w01, w11 = (1 - ax) * (1 - ay), ax * (1 - ay), (1 - ax) * ay, ax * ay
    vx = w00 * f[iy, ix, 0] + w10 * f[iy, ix + 1, 0] + w01 * f[iy + 1, ix, 0] + w11 * f[iy + 1, ix + 1, 0]
    vy = w00 * f[iy, ix, 1] + w10 * f[iy, ix + 1, 1] + w01 * f[iy + 1, ix, 1] + w11 * f[iy + 1, ix + 1, 1]
    n = math.hypot(vx, vy)
    if n < 1e-6:
        # Between cells whose arrows cancel (or at a source): fall back to the containing cell's arrow.
        jx, jy = cell_of(px, py, gp)
        vx, vy = f[jy, jx, 0], f[jy, jx, 1]
        n = math.hypot(vx, vy)
        if n < 1e-6:
            return 0.0, 0.0
    return vx / n, vy / n
