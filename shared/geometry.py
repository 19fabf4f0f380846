"""Angles, poses and frames: the one place where they are normalised and converted (CARMEN style).

Frames: robot (x forward, y left), world (x right, y up, theta counter-clockwise from +x) and
map cells. A grid cell (ix, iy) holds the point origin + (i + 0.5) * resolution, so cell i spans
[origin + i * res, origin + (i + 1) * res).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

TWO_PI = 2.0 * math.pi


def normalize_angle(a: float | np.ndarray) -> float | np.ndarray:
    """Wrap an angle (or an array of angles) into [-pi, pi)."""
    if isinstance(a, np.ndarray):
        return (a + math.pi) % TWO_PI - math.pi
    return (float(a) + math.pi) % TWO_PI - math.pi


def angle_diff(a: float | np.ndarray, b: float | np.ndarray) -> float | np.ndarray:
    """The signed difference a - b, wrapped into [-pi, pi)."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return normalize_angle(np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64))
    return normalize_angle(a - b)


@dataclass(frozen=True)
class Pose2D:
    """A pose in the plane: position in metres, heading in radians (counter-clockwise from +x)."""

    x: float
    y: float
    theta: float

    def as_array(self) -> np.ndarray:
        return np.array([self.x, self.y, self.theta], dtype=np.float64)


def compose(a: np.ndarray | tuple, b: np.ndarray | tuple) -> np.ndarray:
    """a ⊕ b: pose b, expressed in the frame of pose a, moved into a's parent frame."""
    ax, ay, at = a
    bx, by, bt = b
    c, s = math.cos(at), math.sin(at)
    return np.array([ax + c * bx - s * by, ay + s * bx + c * by, normalize_angle(at + bt)])


def inverse(a: np.ndarray | tuple) -> np.ndarray:
    """⊖a: the inverse of a pose, so that compose(inverse(a), a) is the identity."""
    ax, ay, at = a
    c, s = math.cos(at), math.sin(at)
    return np.array([-c * ax - s * ay, s * ax - c * ay, normalize_angle(-at)])


def relative(a: np.ndarray | tuple, b: np.ndarray | tuple) -> np.ndarray:
    """a⁻¹ ⊕ b: the motion from pose a to pose b, written in the frame of a."""
    return compose(inverse(a), b)


def transform_points(pose: np.ndarray | tuple, pts: np.ndarray) -> np.ndarray:
    """Points (N, 2) given in the frame of `pose`, expressed in the pose's parent frame."""
    x, y, t = pose
    c, s = math.cos(t), math.sin(t)
    pts = np.asarray(pts, dtype=np.float64)
    out = np.empty_like(pts)
    out[:, 0] = x + c * pts[:, 0] - s * pts[:, 1]
    out[:, 1] = y + s * pts[:, 0] + c * pts[:, 1]
    return out


@dataclass(frozen=True)
class GridSpec:
    """A regular grid over the world: origin (world coordinates of the lower-left corner), resolution (m)
    and shape (ny, nx). Arrays on this grid are indexed [iy, ix]."""

    origin_x: float
    origin_y: float
    resolution: float
    nx: int
    ny: int

    @property
    def shape(self) -> tuple[int, int]:
        return (self.ny, self.nx)

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the grid's area in metres."""
        return (self.origin_x, self.origin_x + self.nx * self.resolution,
                self.origin_y, self.origin_y + self.ny * self.resolution)

    def world_to_cell(self, x: float | np.ndarray, y: float | np.ndarray):
        """The cell (ix, iy) that contains world point (x, y); may lie outside the grid."""
        ix = np.floor((np.asarray(x) - self.origin_x) / self.resolution).astype(np.int64)
        iy = np.floor((np.asarray(y) - self.origin_y) / self.resolution).astype(np.int64)
        if ix.ndim == 0:
            return int(ix), int(iy)
        return ix, iy

    def cell_to_world(self, ix: int | np.ndarray, iy: int | np.ndarray):
        """The world point at the centre of cell (ix, iy)."""
        x = self.origin_x + (np.asarray(ix) + 0.5) * self.resolution
        y = self.origin_y + (np.asarray(iy) + 0.5) * self.resolution
        if np.ndim(x) == 0:
            return float(x), float(y)
        return x, y

    def contains_cell(self, ix: int | np.ndarray, iy: int | np.ndarray):
        return (np.asarray(ix) >= 0) & (np.asarray(ix) < self.nx) & (np.asarray(iy) >= 0) & (
            np.asarray(iy) < self.ny)

    def cell_centers(self) -> tuple[np.ndarray, np.ndarray]:
        """World coordinates of every cell centre, as two (ny, nx) arrays (x, y)."""
        xs = self.origin_x + (np.arange(self.nx) + 0.5) * self.resolution
        ys = self.origin_y + (np.arange(self.ny) + 0.5) * self.resolution
        return np.meshgrid(xs, ys)

    @staticmethod
    def covering(x_min: float, y_min: float, x_max: float, y_max: float, resolution: float,
                 margin: float = 0.0) -> GridSpec:
        """The smallest grid at `resolution` that covers the box, widened by `margin` on every side."""
        x0, y0 = x_min - margin, y_min - margin
        nx = int(math.ceil((x_max + margin - x0) / resolution - 1e-9))
        ny = int(math.ceil((y_max + margin - y0) / resolution - 1e-9))
        return GridSpec(x0, y0, resolution, max(nx, 1), max(ny, 1))


def path_ahead(points: np.ndarray, pose: tuple[float, float, float] | np.ndarray, ahead: float) -> np.ndarray:
    """The part of a path (N, 2) from the point nearest `pose` to `ahead` metres along it, the pose's own
    position first (the way the robot is about to take)."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if not len(p):
        return np.zeros((0, 2))
    k = int(np.argmin(np.hypot(p[:, 0] - pose[0], p[:, 1] - pose[1])))
    rest = np.vstack([[pose[0], pose[1]], p[k:]])
    along = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(rest, axis=0).T))])
    return rest[: int(np.searchsorted(along, ahead)) + 1]


def travel_direction(points: np.ndarray, pose: tuple[float, float, float] | np.ndarray,
                     lookahead: float = 1.5) -> float | None:
    """The desired direction of travel (world angle) along a path: toward its point `lookahead` metres on
    from the point nearest the pose; None when that point is (almost) where the robot stands."""
    ahead = path_ahead(points, pose, lookahead)
    if len(ahead) < 2:
        return None
    dx, dy = ahead[-1, 0] - pose[0], ahead[-1, 1] - pose[1]
    if math.hypot(dx, dy) < 0.05:
        return None
    return math.atan2(dy, dx)

