"""The CAD map (§3.2.3, §4.1.2): the museum rasterised onto the robot's grid, conservatively."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from shared.geometry import GridSpec
from shared.mapio import OccupancyMap
from shared.museum.schema import EXHIBIT, WALL, Museum
from shared.museum.solids import Solid, museum_solids
from shared.polygons import polygon_edges, segment_distance


@dataclass(frozen=True)
class CadMap:
    """The robot's hand-made map derived from a museum file, on one grid (arrays indexed [iy, ix]).

    visible:  solid and seen by the lasers (walls, exhibits): what localization ray-traces in.
    invisible: solid but seen by no laser (glass cases, metal plates): obstacle-server material.
    outside:  beyond the operational boundary.
    """

    grid: GridSpec
    visible: np.ndarray = field(repr=False)
    invisible: np.ndarray = field(repr=False)
    outside: np.ndarray = field(repr=False)

    @property
    def solid(self) -> np.ndarray:
        return self.visible | self.invisible

    def occupancy(self) -> np.ndarray:
        """P_CAD as float32: 1 where solid, 0 elsewhere (the boundary is a separate layer)."""
        return self.solid.astype(np.float32)


def cad_map(museum: Museum, resolution: float = 0.15, margin: float = 0.5) -> CadMap:
    """Rasterise a museum into the hand-made CAD map of §4.1.2 (Fig. 18), conservatively.

    A cell is solid if its centre lies inside a solid or the solid's outline passes through it at all,
    so that no thin wall slips between cell centres; `outside` marks centres beyond the boundary.
    """
    if not (math.isfinite(resolution) and resolution > 0):
        raise ValueError(f"cad_map: resolution: expected a positive number of metres, got {resolution!r}")
    grid = GridSpec.covering(*museum.bounds, resolution=resolution, margin=margin)
    visible = np.zeros(grid.shape, dtype=bool)
    invisible = np.zeros(grid.shape, dtype=bool)
    for solid in museum_solids(museum):
        _rasterise_solid(grid, solid, visible if solid.kind in (WALL, EXHIBIT) else invisible)
    if museum.floor_plan is not None:
        _rasterise_floor_plan(grid, museum.floor_plan, visible, invisible)
    return CadMap(grid, visible, invisible, outside_boundary(grid, museum.boundary))


def outside_boundary(grid: GridSpec, boundary: np.ndarray) -> np.ndarray:
    """Cells whose centre lies beyond an operational boundary polygon (§4.1.2), as a bool grid."""
    xs, ys = grid.cell_to_world(np.arange(grid.nx), np.arange(grid.ny))
    return ~_fill_even_odd(xs, ys, polygon_edges(np.asarray(boundary, dtype=np.float64)))


def _rasterise_floor_plan(grid: GridSpec, plan: OccupancyMap, visible: np.ndarray, invisible: np.ndarray) -> None:
    """Occupied cells of a floor plan into `visible` (every cell that holds an occupied cell's centre, or whose
    centre lies in one: no thin wall slips through at any resolution), unknown ones into `invisible` (by the
    cell's centre only, so that the few cells no beam happened to cross do not fill the floor)."""
    pg = plan.grid
    occupied, unknown = plan.occupied, plan.unknown
    iy, ix = np.nonzero(occupied)
    if len(ix):
        cx, cy = pg.cell_to_world(ix, iy)
        gx, gy = grid.world_to_cell(np.asarray(cx), np.asarray(cy))
        keep = grid.contains_cell(gx, gy)
        visible[gy[keep], gx[keep]] = True
    xs, ys = grid.cell_centers()
    px, py = pg.world_to_cell(xs, ys)
    inside = pg.contains_cell(px, py)
    qx, qy = np.where(inside, px, 0), np.where(inside, py, 0)
    visible |= inside & occupied[qy, qx]
    invisible |= ~inside | (unknown[qy, qx] & inside)


def _rasterise_solid(grid: GridSpec, solid: Solid, out: np.ndarray) -> None:
    """Mark one solid's cells in `out`: centres inside, centres within reach of a wall, outline cells."""
    edges = solid.edges
    xy = edges.reshape(-1, 2)
    (x_lo, y_lo), (x_hi, y_hi) = xy.min(axis=0), xy.max(axis=0)
    ix0, iy0, ix1, iy1 = _window(grid, x_lo, y_lo, x_hi, y_hi)
    if ix0 < ix1 and iy0 < iy1:
        xs, ys = grid.cell_to_world(np.arange(ix0, ix1), np.arange(iy0, iy1))
        out[iy0:iy1, ix0:ix1] |= _fill_even_odd(xs, ys, edges)
    for seg in solid.centre:
        _mark_near_segment(grid, seg, solid.half, out)
    ix, iy = _supercover(grid, edges)
    keep = grid.contains_cell(ix, iy)
    out[iy[keep], ix[keep]] = True


def _window(grid: GridSpec, x_lo: float, y_lo: float, x_hi: float, y_hi: float) -> tuple[int, int, int, int]:
    """Index ranges [ix0, ix1) x [iy0, iy1) of the cells that intersect a box, clipped to the grid."""
    ix0, iy0 = grid.world_to_cell(x_lo, y_lo)
    ix1, iy1 = grid.world_to_cell(x_hi, y_hi)
    return max(ix0, 0), max(iy0, 0), min(ix1 + 1, grid.nx), min(iy1 + 1, grid.ny)


def _mark_near_segment(grid: GridSpec, seg: np.ndarray, half: float, out: np.ndarray) -> None:
    """Mark cells whose centre lies within `half` of a segment (the thick wall of §4.1.2's CAD map)."""
    x0, y0, x1, y1 = (float(v) for v in seg)
    ix0, iy0, ix1, iy1 = _window(grid, min(x0, x1) - half, min(y0, y1) - half, max(x0, x1) + half,
                                 max(y0, y1) + half)
    if ix0 >= ix1 or iy0 >= iy1:
        return
    xs, ys = grid.cell_to_world(np.arange(ix0, ix1), np.arange(iy0, iy1))
    out[iy0:iy1, ix0:ix1] |= segment_distance(xs[None, :], ys[:, None], x0, y0, x1, y1) <= half


def _fill_even_odd(xs: np.ndarray, ys: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Crossing-number rule over a lattice of cell centres (len(ys), len(xs)), one row strip per edge.

    For every edge, each row whose centre line it straddles gets one crossing at x_cross; a centre is
    inside if an odd number of crossings lie to its right. Counting crossings per (row, column) and a
    cumulative sum from the right does this for all centres at once.
    """
    nx, ny = len(xs), len(ys)
    counts = np.zeros((ny, nx + 1), dtype=np.int32)
    rows_all, cols_all = [], []
    for x0, y0, x1, y1 in edges:
        if y0 == y1:
            continue
        r0 = int(np.searchsorted(ys, min(y0, y1), side="left"))    # first row with y >= y_min
        r1 = int(np.searchsorted(ys, max(y0, y1), side="left"))    # rows with y < y_max
        if r0 >= r1:
            continue
        yy = ys[r0:r1]
        x_cross = x0 + (yy - y0) * (x1 - x0) / (y1 - y0)
        rows_all.append(np.arange(r0, r1))
        cols_all.append(np.searchsorted(xs, x_cross, side="left"))  # centres with x < x_cross: [0, col)
    if rows_all:
        rows, cols = np.concatenate(rows_all), np.concatenate(cols_all)
        np.add.at(counts, (rows, cols), 1)
    # crossings right of centre j = sum over columns > j of counts
    right = np.cumsum(counts[:, ::-1], axis=1)[:, ::-1]
    return (right[:, 1:] % 2) == 1


def _supercover(grid: GridSpec, segments: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every cell (ix, iy) that a set of segments passes through, as a 4-connected chain per segment.

    The segment is cut where it crosses grid lines; the midpoint of each piece lies in one traversed
    cell. Where two consecutive cells are only diagonal neighbours (the segment runs through a cell
    corner) the cell beside them is added as well, so that no 4-connected path slips through.
    """
    res, ox, oy = grid.resolution, grid.origin_x, grid.origin_y
    all_ix, all_iy = [], []
    for x0, y0, x1, y1 in segments:
        ts = [np.array([0.0, 1.0])]
        for a, b, o in ((x0, x1, ox), (y0, y1, oy)):
            if a != b:
                k_lo, k_hi = sorted(((a - o) / res, (b - o) / res))
                lines = np.arange(math.ceil(k_lo), math.floor(k_hi) + 1) * res + o
                ts.append((lines - a) / (b - a))
        t = np.unique(np.clip(np.concatenate(ts), 0.0, 1.0))
        mids = np.concatenate([[0.0], (t[:-1] + t[1:]) / 2.0, [1.0]])
        ix, iy = grid.world_to_cell(x0 + mids * (x1 - x0), y0 + mids * (y1 - y0))
        diag = (ix[1:] != ix[:-1]) & (iy[1:] != iy[:-1])
        all_ix += [ix, ix[1:][diag]]
        all_iy += [iy, iy[:-1][diag]]
    if not all_ix:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    return np.concatenate(all_ix), np.concatenate(all_iy)
