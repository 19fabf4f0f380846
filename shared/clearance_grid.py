"""The distance to the museum's static solids, looked up on a grid computed once per museum (§3.1.7).

`solid_clearance` measures every point against every wall, case and plate outline; detection asks it
for each unexpected laser endpoint of every scan. The distance is 1-Lipschitz, so the value at the
nearest cell centre is within half a cell diagonal of the true one: a threshold test decided by more
than that margin is decided by the grid, and only points within the margin are measured exactly.
Cells are measured when first asked for, a block of BLOCK x BLOCK cells at a time (no start-up cost; a
deployment soon knows the floor it sees); `clearance_grid` shares one grid per museum file in a process.
The answers are those of `solid_clearance`, to the last bit of the decision.
"""

from __future__ import annotations

import math

import numpy as np

from shared.museum import Museum, solid_clearance

CHUNK = 4096          # points measured at once (solid_clearance makes a points x edges matrix)
BLOCK = 8             # cells per side of a block measured together (one solid_clearance call per block)
_SHARED: dict[tuple, ClearanceGrid] = {}


class ClearanceGrid:
    """`solid_clearance` of a museum sampled on a regular grid over its bounds (plus a margin)."""

    def __init__(self, museum: Museum, resolution: float = 0.1, margin: float = 1.0) -> None:
        if not (math.isfinite(resolution) and resolution > 0):
            raise ValueError(f"resolution: expected a cell size > 0 m, got {resolution!r}")
        self.museum = museum
        self.resolution = float(resolution)
        x0, y0, x1, y1 = museum.bounds
        self.x0, self.y0 = x0 - margin, y0 - margin
        self.nx = max(1, int(math.ceil((x1 - x0 + 2 * margin) / resolution)))
        self.ny = max(1, int(math.ceil((y1 - y0 + 2 * margin) / resolution)))
        self.values = np.full((self.nx, self.ny), np.nan)    # NaN: not measured yet
        self.slack = resolution * math.sqrt(0.5) + 1e-9     # half a cell diagonal: the grid's worst error
        self.exact_calls = 0
        self.exact_points = 0
        self.cells_measured = 0

    def _fill(self, ix: np.ndarray, iy: np.ndarray) -> None:
        """Measure the blocks of the cells among (ix, iy) not measured yet, at the cells' centres."""
        todo = np.isnan(self.values[ix, iy])
        if not todo.any():
            return
        nby = -(-self.ny // BLOCK)
        blocks = np.unique((ix[todo] // BLOCK) * nby + iy[todo] // BLOCK)
        bx, by = blocks // nby, blocks % nby
        k = np.arange(BLOCK)
        cx = (bx[:, None, None] * BLOCK + k[None, :, None]) + 0 * k[None, None, :]
        cy = (by[:, None, None] * BLOCK + k[None, None, :]) + 0 * k[None, :, None]
        keep = (cx < self.nx) & (cy < self.ny)
        cx, cy = cx[keep], cy[keep]
        flat = cx * self.ny + cy
        centres = np.column_stack([self.x0 + (cx + 0.5) * self.resolution, self.y0 + (cy + 0.5) * self.resolution])
        for k in range(0, len(centres), CHUNK):
            self.values[cx[k:k + CHUNK], cy[k:k + CHUNK]] = solid_clearance(self.museum, centres[k:k + CHUNK])
        self.cells_measured += len(flat)

    def cells(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Each point's cell (ix, iy) and whether it lies on the grid at all."""
        ix = np.floor((points[:, 0] - self.x0) / self.resolution).astype(np.int64)
        iy = np.floor((points[:, 1] - self.y0) / self.resolution).astype(np.int64)
        inside = (ix >= 0) & (ix < self.nx) & (iy >= 0) & (iy < self.ny)
        return np.clip(ix, 0, self.nx - 1), np.clip(iy, 0, self.ny - 1), inside

    def at_least(self, points: np.ndarray, threshold: float) -> np.ndarray:
        """Boolean (K,): solid_clearance(museum, points) >= threshold, the same answer for every point."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        out = np.zeros(len(pts), dtype=bool)
        if not len(pts):
            return out
        ix, iy, inside = self.cells(pts)
        self._fill(ix[inside], iy[inside])
        d = self.values[ix, iy]
        sure = inside & (np.abs(d - threshold) > self.slack)
        out[sure] = d[sure] >= threshold
        unsure = ~sure
        if unsure.any():
            self.exact_calls += 1
            self.exact_points += int(unsure.sum())
            out[unsure] = solid_clearance(self.museum, pts[unsure]) >= threshold
        return out


def clearance_grid(museum: Museum, resolution: float = 0.1) -> ClearanceGrid:
    """The process's one grid of this museum (file, bounds and resolution), made on the first call."""
    key = (museum.path, museum.name, tuple(museum.bounds), float(resolution))
    g = _SHARED.get(key)
    if g is None:
        g = _SHARED[key] = ClearanceGrid(museum, resolution)
    return g
