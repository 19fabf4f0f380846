"""The static solids a museum is made of (walls thickened, exhibit footprints, glass cases, plates), shared by
the checks, the CAD map and the simulator's rays (§4.1.2)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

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


def solid_clearance(museum: Museum, points: np.ndarray) -> np.ndarray:
    """Distance (K,) from each point to the nearest static solid, negative inside one."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    solids = museum_solids(museum)
    if not solids:
        return np.full(len(pts), np.inf)
    return np.min([s.clearance(pts) for s in solids], axis=0)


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
