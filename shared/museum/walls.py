"""Walls as an operator draws them, derived to the plain polylines every consumer reads (sim/museums/README.md).

A wall table may give a polygon (`shape`, closed), a polyline (`points`) and `openings` (doors: gaps cut into
the centre line by position and width); a `[[boxes]]` plinth is a closed wall just inside its outline. What
comes out is always polylines of the museum's wall thickness, so the simulator, the CAD map, the rays and
the web map see doors and plinths without knowing of them.
"""

from __future__ import annotations

import numpy as np


def box_corners(center: tuple[float, float], size: tuple[float, float], angle: float) -> np.ndarray:
    """The 4 corners (counter-clockwise) of a w x h rectangle about `center`, its width along `angle`."""
    w, h = size
    c, s = np.cos(angle), np.sin(angle)
    local = np.array([[-w, -h], [w, -h], [w, h], [-w, h]]) / 2.0
    return np.column_stack([center[0] + c * local[:, 0] - s * local[:, 1],
                            center[1] + s * local[:, 0] + c * local[:, 1]])


def arc_lengths(points: np.ndarray) -> np.ndarray:
    """Cumulative length along a polyline at each of its points (0 at the first)."""
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])


def project(points: np.ndarray, xy: tuple[float, float]) -> tuple[float, float]:
    """(arc length along the polyline of the point on it nearest to xy, that distance)."""
    a, b = points[:-1], points[1:]
    d = b - a
    seg2 = np.maximum((d ** 2).sum(axis=1), 1e-18)
    t = np.clip(((np.asarray(xy) - a) * d).sum(axis=1) / seg2, 0.0, 1.0)
    foot = a + t[:, None] * d
    dist = np.hypot(*(foot - np.asarray(xy)).T)
    k = int(np.argmin(dist))
    return float(arc_lengths(points)[k] + t[k] * np.sqrt(seg2[k])), float(dist[k])


def _piece(points: np.ndarray, cum: np.ndarray, u: float, v: float) -> np.ndarray:
    """The part of a polyline between arc lengths u < v (its inner vertices kept)."""
    def at(s: float) -> np.ndarray:
        k = int(np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(cum) - 2))
        t = (s - cum[k]) / max(cum[k + 1] - cum[k], 1e-18)
        return points[k] + t * (points[k + 1] - points[k])

    inner = points[(cum > u) & (cum < v)]
    return np.vstack([at(u), inner, at(v)])


def cut_openings(points: np.ndarray, closed: bool, gaps: list[tuple[float, float]],
                 min_piece: float = 1e-6) -> list[np.ndarray]:
    """A wall's centre line with the gaps [s0, s1] (arc lengths) cut out: the polylines that remain.

    A closed wall (points[0] == points[-1]) is a loop: a gap may wrap past its first point, and the wall
    with one gap or more becomes open pieces. Pieces shorter than `min_piece` are dropped.
    """
    cum = arc_lengths(points)
    total = float(cum[-1])
    if not gaps:
        return [points]
    spans = []
    for s0, s1 in gaps:
        if closed:
            s0, s1 = s0 % total, s0 % total + (s1 - s0)
            if s1 > total:                        # wraps past the first point
                spans += [(s0, total), (0.0, s1 - total)]
                continue
        spans.append((max(s0, 0.0), min(s1, total)))
    spans.sort()
    merged: list[list[float]] = []
    for s0, s1 in spans:
        if merged and s0 <= merged[-1][1]:
            merged[-1][1] = max(merged[-1][1], s1)
        else:
            merged.append([s0, s1])
    keep, last = [], 0.0
    for s0, s1 in merged:
        if s0 - last > min_piece:
            keep.append((last, s0))
        last = max(last, s1)
    if total - last > min_piece:
        keep.append((last, total))
    if closed and len(keep) >= 2 and keep[0][0] == 0.0 and keep[-1][1] == total:
        # the loop's first point lies inside a kept stretch: join its two ends into one piece
        a1, b0 = keep[0][1], keep[-1][0]
        joined = np.vstack([_piece(points, cum, b0, total), _piece(points, cum, 0.0, a1)[1:]])
        return [joined] + [_piece(points, cum, u, v) for u, v in keep[1:-1]]
    return [_piece(points, cum, u, v) for u, v in keep]


def offset_polyline(points: np.ndarray, d: float, mitre_limit: float = 4.0) -> np.ndarray:
    """The polyline moved sideways by d (left of its direction of travel when d > 0), corners mitred (a mitre
    longer than mitre_limit * |d| is cut to that length). A closed polyline (first point == last) stays closed."""
    p = np.asarray(points, dtype=np.float64)
    closed = len(p) > 3 and np.allclose(p[0], p[-1])
    q = p[:-1] if closed else p
    seg = (np.roll(q, -1, axis=0) - q) if closed else (q[1:] - q[:-1])
    seg = seg / np.linalg.norm(seg, axis=1, keepdims=True)
    normals = np.column_stack([-seg[:, 1], seg[:, 0]])
    out = []
    for k in range(len(q)):
        if closed:
            n_in, n_out = normals[k - 1], normals[k]
        else:
            n_in, n_out = normals[max(k - 1, 0)], normals[min(k, len(normals) - 1)]
        m = n_in + n_out
        m_len = float(np.linalg.norm(m))
        cos_half = m_len / 2.0
        scale = min(1.0 / cos_half, mitre_limit) if cos_half > 1e-9 else mitre_limit
        direction = m / m_len if m_len > 1e-9 else n_in
        out.append(q[k] + direction * d * scale)
    res = np.array(out)
    return np.vstack([res, res[:1]]) if closed else res


def strands(points: np.ndarray, thickness: float, base: float) -> list[np.ndarray]:
    """A wall `thickness` thick as parallel centre lines of the museum's wall thickness `base` (>= base), no
    more than `base` apart, so that their union is the thick wall and every consumer still sees plain walls."""
    extra = thickness - base
    if extra <= 1e-9:
        return [points]
    n = int(np.ceil(extra / base)) + 1
    return [offset_polyline(points, d) for d in np.linspace(-extra / 2.0, extra / 2.0, n)]
