"""Plane geometry on arrays: polygons (N, 2), closed implicitly, and segments (M, 4) x0 y0 x1 y1.

Used by the museum loader, the map's virtual obstacles and anything else that checks or fills polygons.
"""

from __future__ import annotations

import numpy as np


def signed_area(polygon: np.ndarray) -> float:
    """Shoelace area: positive for a counter-clockwise polygon."""
    x, y = polygon[:, 0], polygon[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def polygon_edges(polygon: np.ndarray) -> np.ndarray:
    """The edges of a closed polygon as segments (N, 4), in vertex order."""
    p = np.asarray(polygon, dtype=np.float64)
    return np.hstack([p, np.roll(p, -1, axis=0)])


def polyline_segments(points: np.ndarray) -> np.ndarray:
    """The segments (N - 1, 4) of an open polyline."""
    p = np.asarray(points, dtype=np.float64)
    return np.hstack([p[:-1], p[1:]])


def points_in_polygon(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Crossing-number rule for many points at once: bool (K,); points on an edge may go either way."""
    return even_odd(np.asarray(points, dtype=np.float64).reshape(-1, 2), polygon_edges(polygon))


def even_odd(points: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Even-odd rule over any set of closed rings given as edges: a ray to +x crosses an odd number."""
    px, py = points[:, 0:1], points[:, 1:2]
    x0, y0, x1, y1 = (edges[:, k][None, :] for k in range(4))
    straddles = (y0 > py) != (y1 > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_cross = x0 + (py - y0) * (x1 - x0) / (y1 - y0)
    return (np.count_nonzero(straddles & (px < x_cross), axis=1) % 2) == 1


def distance_to_segments(points: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """Euclidean distance (K, M) from every point to every segment."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    px, py = pts[:, 0:1], pts[:, 1:2]
    x0, y0, x1, y1 = (segments[:, k][None, :] for k in range(4))
    return segment_distance(px, py, x0, y0, x1, y1)


def segment_distance(px, py, x0, y0, x1, y1):
    """Broadcasting distance from points to segments (a zero-length segment is a point)."""
    dx, dy = x1 - x0, y1 - y0
    len2 = dx * dx + dy * dy
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.where(len2 > 0.0, ((px - x0) * dx + (py - y0) * dy) / len2, 0.0)
    u = np.clip(u, 0.0, 1.0)
    return np.hypot(px - (x0 + u * dx), py - (y0 + u * dy))


def segments_touch(a: np.ndarray, b: np.ndarray, eps: float = 1e-12) -> np.ndarray:
    """Whether segments a[k] and b[k] share at least one point (closed segments, collinear overlap too)."""
    def on_segment(p, q, r):
        # r is collinear with p-q: does it lie within the segment's box?
        lo, hi = np.minimum(p, q) - eps, np.maximum(p, q) + eps
        return np.all((lo <= r) & (r <= hi), axis=-1)

    p1, p2, q1, q2 = a[..., 0:2], a[..., 2:4], b[..., 0:2], b[..., 2:4]
    o1, o2, o3, o4 = orient(p1, p2, q1), orient(p1, p2, q2), orient(q1, q2, p1), orient(q1, q2, p2)
    proper = (o1 * o2 < 0) & (o3 * o4 < 0)
    touch = (((np.abs(o1) <= eps) & on_segment(p1, p2, q1))
             | ((np.abs(o2) <= eps) & on_segment(p1, p2, q2))
             | ((np.abs(o3) <= eps) & on_segment(q1, q2, p1))
             | ((np.abs(o4) <= eps) & on_segment(q1, q2, p2)))
    return proper | touch


def orient(p: np.ndarray, q: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Twice the signed area of triangles (p, q, s): > 0 when s lies left of p -> q."""
    u, v = q - p, s - p
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def self_intersection(polygon: np.ndarray) -> tuple[int, int] | None:
    """The first pair of edges (i, j) of a polygon that cross, touch or fold back onto each other."""
    edges = polygon_edges(polygon)
    n = len(edges)
    i, j = np.triu_indices(n, k=1)
    adjacent = (j == i + 1) | ((i == 0) & (j == n - 1))
    bad = np.zeros(len(i), dtype=bool)
    far = ~adjacent
    bad[far] = segments_touch(edges[i[far]], edges[j[far]])
    # Adjacent edges share a vertex; they are bad only if they fold back along one line (a spike).
    d = edges[:, 2:4] - edges[:, 0:2]
    ia, ja = i[adjacent], j[adjacent]
    first, second = np.where(ja == ia + 1, ia, ja), np.where(ja == ia + 1, ja, ia)
    cross = d[first, 0] * d[second, 1] - d[first, 1] * d[second, 0]
    dot = (d[first] * d[second]).sum(axis=1)
    scale = np.linalg.norm(d[first], axis=1) * np.linalg.norm(d[second], axis=1)
    bad[adjacent] = (np.abs(cross) <= 1e-12 * scale) & (dot < 0)
    hits = np.flatnonzero(bad)
    return (int(i[hits[0]]), int(j[hits[0]])) if len(hits) else None
