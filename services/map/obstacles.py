"""The obstacle-server (Table 1, §4.1.2, Fig. 18): obstacles no sensor can see, and the operational boundary.

Its layer of the integrated map holds, as occupied (P = 1): the CAD map's invisible solids (glass
cases, metal plates: "regions that contain obstacles that cannot be sensed"), every cell beyond the
operational boundary ("virtual obstacles ... so that the robot does not accidentally leave the area
where it is supposed to operate", so it cannot be pushed toward the staircase), and the virtual
obstacles an operator adds as polygons at run time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from services.map.core import MapError, Region
from shared.geometry import GridSpec
from shared.museum import CadMap, outside_boundary
from shared.polygons import points_in_polygon, polygon_edges, self_intersection, signed_area

MAX_VERTICES = 500
MIN_AREA = 1e-4          # m^2; a polygon with less area is degenerate (a line or a point)
MAX_OBSTACLES = 1000


class InvalidPolygon(MapError):
    """A polygon that cannot be a virtual obstacle; `reason` is a stable code."""

    code = "invalid_polygon"

    def __init__(self, detail: str, reason: str) -> None:
        super().__init__(detail)
        self.reason = reason


class OutsideMap(InvalidPolygon):
    code = "outside_map"

    def __init__(self, detail: str) -> None:
        super().__init__(detail, "outside_map")


class UnknownObstacle(MapError, KeyError):
    code = "unknown_obstacle"

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


class TooManyObstacles(MapError):
    code = "too_many_obstacles"


@dataclass(frozen=True)
class VirtualObstacle:
    id: str
    label: str
    polygon: np.ndarray          # (N, 2), counter-clockwise
    region: Region               # the cells it covers lie in [iy0:iy1, ix0:ix1]
    cells: np.ndarray            # bool mask of that region

    def as_dict(self) -> dict:
        return {"id": self.id, "label": self.label, "polygon": self.polygon.tolist(),
                "region": list(self.region), "cells": int(self.cells.sum())}


def validate_polygon(polygon: object, grid: GridSpec) -> np.ndarray:
    """A polygon as a float64 (N, 2) counter-clockwise array, or InvalidPolygon with the reason.

    Needs >= 3 distinct vertices, finite coordinates, no repeated consecutive vertex, non-zero area,
    no self-intersection and every vertex inside the map's extent. A repeated first vertex at the
    end is dropped.
    """
    try:
        p = np.asarray(polygon, dtype=np.float64)
    except (ValueError, TypeError) as e:
        raise InvalidPolygon(f"polygon must be a list of [x, y] pairs: {e}", "not_points") from None
    if p.ndim != 2 or p.shape[1] != 2:
        raise InvalidPolygon(f"polygon must be a list of [x, y] pairs, got shape {p.shape}", "not_points")
    if len(p) >= 2 and np.array_equal(p[0], p[-1]):
        p = p[:-1]
    if len(p) < 3:
        raise InvalidPolygon(f"polygon needs at least 3 vertices, got {len(p)}", "too_few_vertices")
    if len(p) > MAX_VERTICES:
        raise InvalidPolygon(f"polygon may have at most {MAX_VERTICES} vertices, got {len(p)}",
                             "too_many_vertices")
    if not np.isfinite(p).all():
        raise InvalidPolygon("polygon coordinates must be finite numbers", "not_finite")
    same = np.flatnonzero(np.all(p == np.roll(p, -1, axis=0), axis=1))
    if same.size:
        k = int(same[0])
        raise InvalidPolygon(f"vertices {k} and {(k + 1) % len(p)} coincide", "repeated_vertex")
    area = signed_area(p)
    if abs(area) < MIN_AREA:
        raise InvalidPolygon(f"polygon is degenerate: area {abs(area):.3g} m^2 < {MIN_AREA} m^2", "degenerate")
    hit = self_intersection(p)
    if hit is not None:
        raise InvalidPolygon(f"polygon intersects itself: edges {hit[0]} and {hit[1]}", "self_intersecting")
    x0, x1, y0, y1 = grid.extent
    out = ~((p[:, 0] >= x0) & (p[:, 0] <= x1) & (p[:, 1] >= y0) & (p[:, 1] <= y1))
    if out.any():
        k = int(np.flatnonzero(out)[0])
        raise OutsideMap(f"vertex {k} ({p[k, 0]:.3f}, {p[k, 1]:.3f}) lies outside the map "
                         f"[{x0:.2f}, {x1:.2f}] x [{y0:.2f}, {y1:.2f}]")
    return p if area > 0 else p[::-1].copy()


def rasterise_polygon(polygon: np.ndarray, grid: GridSpec) -> tuple[Region, np.ndarray]:
    """The cells a polygon covers, conservatively (centre inside, or the outline passes through the
    cell), as a region and its bool mask."""
    (xa, ya), (xb, yb) = polygon.min(axis=0), polygon.max(axis=0)
    ix0, iy0 = grid.world_to_cell(xa, ya)
    ix1, iy1 = grid.world_to_cell(xb, yb)
    ix0, iy0 = max(ix0, 0), max(iy0, 0)
    ix1, iy1 = min(ix1 + 1, grid.nx), min(iy1 + 1, grid.ny)
    xs, ys = grid.cell_to_world(np.arange(ix0, ix1), np.arange(iy0, iy1))
    gx, gy = np.meshgrid(np.atleast_1d(xs), np.atleast_1d(ys))
    mask = points_in_polygon(np.column_stack([gx.ravel(), gy.ravel()]), polygon).reshape(gx.shape)
    # The outline: sample each edge finely enough that no cell it crosses is missed but for a corner.
    step = grid.resolution / 8.0
    for x_a, y_a, x_b, y_b in polygon_edges(polygon):
        n = max(int(math.ceil(math.hypot(x_b - x_a, y_b - y_a) / step)), 1) + 1
        t = np.linspace(0.0, 1.0, n)
        cx, cy = grid.world_to_cell(x_a + t * (x_b - x_a), y_a + t * (y_b - y_a))
        cx, cy = np.atleast_1d(cx) - ix0, np.atleast_1d(cy) - iy0
        ok = (cx >= 0) & (cx < ix1 - ix0) & (cy >= 0) & (cy < iy1 - iy0)
        mask[cy[ok], cx[ok]] = True
    return (ix0, iy0, ix1, iy1), mask


class ObstacleServer:
    """The virtual-obstacle layer: CAD-invisible solids, the operational boundary, operator polygons."""

    def __init__(self, cad: CadMap, boundary: np.ndarray | None = None) -> None:
        self.grid = cad.grid
        self._invisible = cad.invisible
        self._museum_outside = cad.outside
        self.museum_boundary = None if boundary is None else np.asarray(boundary, dtype=np.float64)
        self.boundary = self.museum_boundary
        self._outside = cad.outside
        self._fixed = (cad.invisible | cad.outside)
        self.obstacles: dict[str, VirtualObstacle] = {}
        self._next = 1
        self._layer = self._fixed.astype(np.float32)
        self.version = 0

    def add(self, polygon: object, label: str = "", obstacle_id: str | None = None) -> VirtualObstacle:
        """Validate and add a virtual obstacle (under `obstacle_id` when one is restored after a restart);
        raises InvalidPolygon / OutsideMap / TooManyObstacles."""
        if len(self.obstacles) >= MAX_OBSTACLES:
            raise TooManyObstacles(f"at most {MAX_OBSTACLES} virtual obstacles; delete some first")
        p = validate_polygon(polygon, self.grid)
        region, cells = rasterise_polygon(p, self.grid)
        ob = VirtualObstacle(obstacle_id or f"vo{self._next}", str(label), p, region, cells)
        self._next += 1
        self.obstacles[ob.id] = ob
        self._rebuild()
        return ob

    def remove(self, obstacle_id: str) -> VirtualObstacle:
        ob = self.obstacles.pop(obstacle_id, None)
        if ob is None:
            raise UnknownObstacle(f"no virtual obstacle {obstacle_id!r}; known: {sorted(self.obstacles)}")
        self._rebuild()
        return ob

    def set_boundary(self, polygon: object | None) -> np.ndarray | None:
        """Redraw the operational boundary (None: back to the museum file's), validated like an obstacle (§4.1.2)."""
        if polygon is None:
            self.boundary = self.museum_boundary
            outside = self._museum_outside
        else:
            p = validate_polygon(polygon, self.grid)
            outside = outside_boundary(self.grid, p)
            if outside.all():
                raise InvalidPolygon("the boundary encloses no cell centre", "degenerate")
            self.boundary = p
        self._outside = outside
        self._fixed = self._invisible | outside
        self._rebuild()
        return self.boundary

    def inside(self, x: float, y: float) -> bool:
        """Whether a world point lies inside the current operational boundary (cell-centre rule)."""
        ix, iy = self.grid.world_to_cell(x, y)
        if not self.grid.contains_cell(ix, iy):
            return False
        return not bool(self._outside[iy, ix])

    def _rebuild(self) -> None:
        layer = self._fixed.copy()
        for ob in self.obstacles.values():
            ix0, iy0, ix1, iy1 = ob.region
            layer[iy0:iy1, ix0:ix1] |= ob.cells
        self._layer = layer.astype(np.float32)
        self.version += 1

    def layer(self) -> np.ndarray:
        """P = 1 where there is a virtual obstacle of any kind, 0 elsewhere (float32, read-only use)."""
        return self._layer
