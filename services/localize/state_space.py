"""The state space of §3.1.4 and the expected measurements dist(ξ) of §3.1.2.

The belief lives on a fine-grained grid over x-y-θ (15 cm and 2° by default) restricted to the free space
of the museum: cells whose centre is clear of every solid of the CAD map and connected to the robot's home
(the robot can be nowhere else). Headings: k-th cell centred at -π + (k + 0.5) Δθ. For every free cell and
every discrete world direction, `distance_table` ray-traces the distance to the nearest solid the sensor
sees in the CAD map, once per map; the perceptual model then only looks it up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from services.localize import kernels
from services.localize.errors import OutsideMap
from shared.geometry import GridSpec, normalize_angle
from shared.museum import CadMap, Museum, cad_map

THETA0 = -math.pi


@dataclass(frozen=True)
class StateGrid:
    """The x-y-θ grid: spatial cells (ix, iy) of `grid` that are free, times n_theta headings.

    State s = c * n_theta + k: free cell number c (row-major over the spatial grid), heading k.
    """

    grid: GridSpec
    n_theta: int
    index: np.ndarray = field(repr=False)     # (ny, nx) int32: free-cell number, -1 where not free
    cell_x: np.ndarray = field(repr=False)    # (n_free,) world x of each free cell's centre
    cell_y: np.ndarray = field(repr=False)

    @property
    def n_free(self) -> int:
        return int(self.cell_x.shape[0])

    @property
    def n_states(self) -> int:
        return self.n_free * self.n_theta

    @property
    def dtheta(self) -> float:
        return 2.0 * math.pi / self.n_theta

    @property
    def resolution(self) -> float:
        return self.grid.resolution

    @property
    def free(self) -> np.ndarray:
        return self.index >= 0

    def theta(self, k: np.ndarray | int) -> np.ndarray | float:
        """Heading at the centre of heading cell k, in [-π, π)."""
        return THETA0 + (np.asarray(k) + 0.5) * self.dtheta

    def heading_cell(self, theta: float) -> int:
        return int(math.floor((float(normalize_angle(theta)) - THETA0) / self.dtheta)) % self.n_theta

    def state_of(self, x: float, y: float, theta: float) -> int:
        """The state containing a pose; OutsideMap if the pose is off the grid or not in free space."""
        if not all(math.isfinite(v) for v in (x, y, theta)):
            raise OutsideMap(f"expected a finite pose, got ({x!r}, {y!r}, {theta!r})")
        ix, iy = self.grid.world_to_cell(x, y)
        if not self.grid.contains_cell(ix, iy):
            x0, x1, y0, y1 = self.grid.extent
            raise OutsideMap(f"pose ({x:.2f}, {y:.2f}) lies outside the map [{x0:.2f}, {x1:.2f}] x "
                             f"[{y0:.2f}, {y1:.2f}]")
        c = int(self.index[iy, ix])
        if c < 0:
            raise OutsideMap(f"pose ({x:.2f}, {y:.2f}) is not in free space (inside or too close to a solid, "
                             "or unreachable from the museum's floor)")
        return c * self.n_theta + self.heading_cell(theta)

    def poses(self, states: np.ndarray) -> np.ndarray:
        """(N, 3) x, y, θ of the centres of the given states."""
        s = np.asarray(states, dtype=np.int64)
        c, k = np.divmod(s, self.n_theta)
        return np.column_stack([self.cell_x[c], self.cell_y[c], self.theta(k)])

    def cells(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(ix, iy, k) of states."""
        c, k = np.divmod(np.asarray(states, dtype=np.int64), self.n_theta)
        ix, iy = self.grid.world_to_cell(self.cell_x[c], self.cell_y[c])
        return np.asarray(ix), np.asarray(iy), k

    def state_at(self, ix: int, iy: int, k: int) -> int:
        """State of cell (ix, iy) and heading k (wrapped), -1 where the cell is not free."""
        if not (0 <= ix < self.grid.nx and 0 <= iy < self.grid.ny):
            return -1
        c = int(self.index[iy, ix])
        return -1 if c < 0 else c * self.n_theta + (k % self.n_theta)


@dataclass(frozen=True)
class MapLayers:
    """The CAD map at the state grid's resolution and at the finer resolution rays are traced in."""

    coarse: CadMap
    fine: CadMap
    fine_glass: np.ndarray = field(repr=False)   # glass cases only, on the fine grid (sonar sees them)

    @property
    def fine_solid(self) -> np.ndarray:
        return self.fine.visible | self.fine.invisible


def map_layers(museum: Museum, resolution: float, raytrace_resolution: float) -> MapLayers:
    """Rasterise the museum at both resolutions (glass separately: lasers see through it, sonars not)."""
    coarse = cad_map(museum, resolution)
    fine = cad_map(museum, raytrace_resolution)
    glass = cad_map(replace(museum, plates=()), raytrace_resolution).invisible
    return MapLayers(coarse, fine, glass)


def build_state_grid(layers: MapLayers, n_theta: int, min_clearance: float,
                     home: tuple[float, float]) -> StateGrid:
    """Free cells: centre at least `min_clearance` from every solid, 4-connected to the home cell."""
    if not (isinstance(n_theta, int) and 4 <= n_theta <= 3600):
        raise ValueError(f"n_theta: expected 4..3600 heading cells, got {n_theta!r}")
    grid = layers.coarse.grid
    xs, ys = grid.cell_centers()
    fg = layers.fine.grid
    ok = np.zeros(xs.size, dtype=np.bool_)
    kernels.clearance_ok(layers.fine_solid, fg.origin_x, fg.origin_y, fg.resolution, xs.ravel().astype(np.float64),
                         ys.ravel().astype(np.float64), float(min_clearance), ok)
    ok = ok.reshape(grid.shape)
    if not ok.any():
        raise ValueError("the museum has no free space for the robot")
    return state_grid_over(grid, n_theta, connected_free(ok, grid, home))


def connected_free(ok: np.ndarray, grid: GridSpec, home: tuple[float, float]) -> np.ndarray:
    """The 4-connected region of `ok` cells holding `home` (or the `ok` cell nearest to it); `ok` must not be empty."""
    hx, hy = grid.world_to_cell(*home)
    if not (grid.contains_cell(hx, hy) and ok[hy, hx]):
        cand = np.argwhere(ok)
        j = int(np.argmin((cand[:, 0] - hy) ** 2 + (cand[:, 1] - hx) ** 2))
        hy, hx = int(cand[j, 0]), int(cand[j, 1])
    return kernels.flood_fill(ok, int(hx), int(hy))


def state_grid_over(grid: GridSpec, n_theta: int, free: np.ndarray) -> StateGrid:
    """The x-y-θ state grid whose free cells are the True cells of `free`, numbered row by row."""
    index = np.full(grid.shape, -1, dtype=np.int32)
    iy, ix = np.nonzero(free)
    index[iy, ix] = np.arange(len(iy), dtype=np.int32)
    cx, cy = grid.cell_to_world(ix, iy)
    return StateGrid(grid, n_theta, index, np.asarray(cx, dtype=np.float64), np.asarray(cy, dtype=np.float64))


def direction_angles(n_dirs: int) -> np.ndarray:
    """World directions of the distance table: -π + (d + 0.5) 2π / n_dirs."""
    return THETA0 + (np.arange(n_dirs) + 0.5) * (2.0 * math.pi / n_dirs)


def direction_index(states: StateGrid, n_dirs: int, beam_angles: np.ndarray) -> np.ndarray:
    """(n_theta, n_beams) int32: the table direction nearest to heading k plus beam angle i.

    When the table's directions divide the headings evenly (n_dirs = step * n_theta), heading k's row is
    heading 0's shifted by k * step, exactly: rounding each row on its own breaks the ties of beams half-way
    between two directions (a laser's 0.5° beams on a 1° table) differently from heading to heading, which
    would cost the kernels' strided walk through a cell's row (kernels.uniform_offsets)."""
    a = np.asarray(beam_angles, dtype=np.float64)[None, :]
    k = np.arange(states.n_theta)
    if n_dirs % states.n_theta == 0:
        f0 = (states.theta(0) + a[0] - THETA0) / (2.0 * math.pi / n_dirs) - 0.5
        d = np.rint(f0).astype(np.int64)[None, :] + (n_dirs // states.n_theta) * k[:, None]
        return (d % n_dirs).astype(np.int32)
    f = (states.theta(k)[:, None] + a - THETA0) / (2.0 * math.pi / n_dirs) - 0.5
    return (np.rint(f).astype(np.int64) % n_dirs).astype(np.int32)


def distance_table(states: StateGrid, solid: np.ndarray, solid_grid: GridSpec, n_dirs: int, max_range: float,
                   offset: float = 0.0, cone: float = 0.0) -> np.ndarray:
    """dist(ξ) in cm (uint16, capped at max_range) for every free cell and table direction (§3.1.2).

    `offset`: the sensor's distance from the robot's centre (sonars sit on the rim); `cone`: full opening
    angle of a wide-beam sensor, whose reading is the nearest echo inside it.
    """
    out = np.zeros((states.n_free, n_dirs), dtype=np.uint16)
    kernels.raytrace_table(np.ascontiguousarray(solid), solid_grid.origin_x, solid_grid.origin_y,
                           solid_grid.resolution, states.cell_x, states.cell_y, direction_angles(n_dirs),
                           float(max_range), float(offset), out)
    if cone > 0:
        half = int(round(0.5 * cone / (2.0 * math.pi / n_dirs)))
        widened = np.empty_like(out)
        kernels.cone_min(out, half, np.uint16(round(max_range * 100)), widened)
        out = widened
    return out


def table_bins(table_cm: np.ndarray, bin_size: float, max_range: float) -> np.ndarray:
    """The cm table as the perceptual model's expected-distance bins; 'nothing within range' is bin n."""
    n = int(round(max_range / bin_size))
    cap = int(round(max_range * 100))
    b = np.minimum((table_cm.astype(np.float64) / 100.0 / bin_size).astype(np.int64), n - 1)
    return np.where(table_cm >= cap, n, b).astype(np.uint16)


def spread_table(states: StateGrid, table_cm: np.ndarray) -> np.ndarray:
    """How much dist(ξ) varies inside each state cell, per free cell and table direction (m, float32)."""
    ix, iy = states.grid.world_to_cell(states.cell_x, states.cell_y)
    out = np.zeros(table_cm.shape, dtype=np.float32)
    kernels.cell_spread(table_cm, states.index, np.asarray(ix, dtype=np.int64), np.asarray(iy, dtype=np.int64),
                        table_cm.shape[1] / states.n_theta, out)
    return out / 100.0
