"""The static solids a museum is made of (walls thickened, exhibit footprints, glass cases, plates), shared by
the checks, the CAD map and the simulator's rays (§4.1.2)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from shared.museum.schema import EXHIBIT, GLASS, PLATE, WALL, Museum
from shared.polygons import distance_to_segments, even_odd, polygon_edges, polyline_segments

_MITRE_LIMIT = 4.0             # corners whose mitre reaches beyond this * half thickness are bevelled


def thicken_polyline(points: np.ndarray, half: float) -> list[np.ndarray]:
    """The outline of a wall: its polyline thickened by `half` on each side, with mitred corners.

    An open polyline gives one ring (left side, end cap, right side backwards, end cap); a closed one
    (first point == last point) gives two rings, outer and inner, to be filled by the even-odd rule.
    """
    p = np.asarray(points, dtype=np.float64)
    closed = len(p) > 3 and np.allclose(p[0], p[-1])
    if closed:
        p = p[:-1]
    d = (np.roll(p, -1, axis=0) - p) if closed else (p[1:] - p[:-1])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    normals = np.column_stack([-d[:, 1], d[:, 0]])    # left of the direction of travel
    left, right = [], []
    for k in range(len(p)):
        if closed:
            n_in, n_out = normals[k - 1], normals[k]
        else:
            n_in = normals[max(k - 1, 0)]
            n_out = normals[min(k, len(normals) - 1)]
        m = n_in + n_out
        m_len = np.linalg.norm(m)
        cos_half = m_len / 2.0
        if m_len > 1e-9 and 1.0 / cos_half <= _MITRE_LIMIT:
            offset = (m / m_len) * (half / cos_half)
            left.append(p[k] + offset)
            right.append(p[k] - offset)
        else:
            # A sharp corner: bevel it rather than let the mitre shoot far out.
            left.extend([p[k] + half * n_in, p[k] + half * n_out])
            right.extend([p[k] - half * n_in, p[k] - half * n_out])
    left_a, right_a = np.array(left), np.array(right)
    if closed:
        return [left_a, right_a[::-1]]
    return [np.vstack([left_a, right_a[::-1]])]


@dataclass(frozen=True)
class Solid:
    """One static solid: filled rings (even-odd) plus, for a wall, its centre line thickened by `half`."""

    kind: int
    label: str                                # field path, for error messages
    rings: tuple[np.ndarray, ...]
    centre: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))   # wall centre-line segments
    half: float = 0.0

    @property
    def edges(self) -> np.ndarray:
        return np.vstack([polygon_edges(r) for r in self.rings])

    def clearance(self, points: np.ndarray) -> np.ndarray:
        """Signed distance (K,) from points to the solid: negative inside."""
        edges = self.edges
        d = distance_to_segments(points, edges).min(axis=1)
        d = np.where(even_odd(points, edges), -d, d)
        if len(self.centre):
            d = np.minimum(d, distance_to_segments(points, self.centre).min(axis=1) - self.half)
        return d


def museum_solids(museum: Museum) -> list[Solid]:
    """Every static solid of a museum: walls, exhibit footprints, glass cases, plates."""
    half = museum.wall_thickness / 2.0
    labels = museum.wall_labels if len(museum.wall_labels) == len(museum.walls) else ()
    out = [Solid(WALL, labels[k] if labels else f"walls[{k}]", tuple(thicken_polyline(w, half)),
                 polyline_segments(w), half)
           for k, w in enumerate(museum.walls)]
    out += [Solid(EXHIBIT, f"exhibits[{k}] ({e.id!r})", (e.footprint,))
            for k, e in enumerate(museum.exhibits) if len(e.footprint)]
    out += [Solid(GLASS, f"glass_cases[{k}] ({g.id!r})", (g.polygon,))
            for k, g in enumerate(museum.glass_cases)]
    out += [Solid(PLATE, f"plates[{k}] ({p.id!r})", (p.polygon,)) for k, p in enumerate(museum.plates)]
    return out


@njit(cache=True)
def _clearance(pts, edges, edge_solid, centre, centre_solid, half, n_solids):
    """Per point: the minimum over solids of Solid.clearance (the same arithmetic, so the same bits): the
    distance to the solid's outline, negative inside by the even-odd rule, or to its centre line less half."""
    out = np.empty(pts.shape[0])
    d = np.empty(n_solids)
    cross = np.empty(n_solids, dtype=np.int64)
    dc = np.empty(n_solids)
    for k in range(pts.shape[0]):
        px, py = pts[k, 0], pts[k, 1]
        d[:] = np.inf
        dc[:] = np.inf
        cross[:] = 0
        for e in range(edges.shape[0]):
            s = edge_solid[e]
            x0, y0, x1, y1 = edges[e, 0], edges[e, 1], edges[e, 2], edges[e, 3]
            dist = _seg_dist(px, py, x0, y0, x1, y1)
            if dist < d[s]:
                d[s] = dist
            if (y0 > py) != (y1 > py) and px < x0 + (py - y0) * (x1 - x0) / (y1 - y0):
                cross[s] += 1
        for e in range(centre.shape[0]):
            s = centre_solid[e]
            dist = _seg_dist(px, py, centre[e, 0], centre[e, 1], centre[e, 2], centre[e, 3])
            if dist < dc[s]:
                dc[s] = dist
        best = np.inf
        for s in range(n_solids):
            v = -d[s] if cross[s] % 2 == 1 else d[s]
            if dc[s] < np.inf:
                v = min(v, dc[s] - half[s])
            if v < best:
                best = v
        out[k] = best
    return out


@njit(cache=True, inline="always")
def _seg_dist(px, py, x0, y0, x1, y1):
    dx, dy = x1 - x0, y1 - y0
    len2 = dx * dx + dy * dy
    u = ((px - x0) * dx + (py - y0) * dy) / len2 if len2 > 0.0 else 0.0
    u = min(max(u, 0.0), 1.0)
    return math.hypot(px - (x0 + u * dx), py - (y0 + u * dy))


_PACKED: dict[int, tuple] = {}


def _packed(museum: Museum) -> tuple:
    """Every solid's outline and centre-line segments in flat arrays, built once per museum (they are frozen)."""
    hit = _PACKED.get(id(museum))
    if hit is not None and hit[0] is museum:
        return hit[1]
    solids = museum_solids(museum)
    edges = [s.edges for s in solids]
    packed = (np.ascontiguousarray(np.vstack(edges) if edges else np.zeros((0, 4))),
              np.concatenate([np.full(len(e), k, np.int64) for k, e in enumerate(edges)] or [np.zeros(0, np.int64)]),
              np.ascontiguousarray(np.vstack([s.centre for s in solids if len(s.centre)] or [np.zeros((0, 4))])),
              np.concatenate([np.full(len(s.centre), k, np.int64) for k, s in enumerate(solids)]
                             or [np.zeros(0, np.int64)]),
              np.array([s.half for s in solids], dtype=np.float64), len(solids))
    if len(_PACKED) > 16:
        _PACKED.clear()
    _PACKED[id(museum)] = (museum, packed)
    return packed


def solid_clearance(museum: Museum, points: np.ndarray) -> np.ndarray:
    """Distance (K,) from each point to the nearest static solid, negative inside one (Solid.clearance's
    minimum, in one numba pass over every solid's segments)."""
    pts = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 2))
    edges, edge_solid, centre, centre_solid, half, n = _packed(museum)
    if not n:
        return np.full(len(pts), np.inf)
    return _clearance(pts, edges, edge_solid, centre, centre_solid, half, n)


def static_segments(museum: Museum) -> tuple[np.ndarray, np.ndarray]:
    """Outlines of every static solid as segments (M, 4) with int32 classes WALL/EXHIBIT/GLASS/PLATE.

    A wall contributes the outline of its thickened shape, so a beam stops at the wall's surface.
    """
    solids = museum_solids(museum)
    if not solids:
        return np.zeros((0, 4)), np.zeros(0, dtype=np.int32)
    segs = [s.edges for s in solids]
    kinds = [np.full(len(e), s.kind, dtype=np.int32) for s, e in zip(solids, segs, strict=True)]
    return np.vstack(segs).astype(np.float64), np.concatenate(kinds)
