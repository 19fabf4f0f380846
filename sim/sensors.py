"""The simulated range sensors: two lasers, the sonar ring and infrared (DESIGN §6; paper §1, §3.2.3).

Each sensor casts rays into the world through the numba kernels of `sim.kernels` and adds its noise
from the caller's `numpy.random.Generator` only, so a seed fixes every reading. The world is given
per scan as segments (M, 4: x0, y0, x1, y1) with int32 classes and circles (K, 3: cx, cy, r) with
int32 classes; the tactile bumpers come from the physics contacts, not from here.

What each sensor sees (paper §1: glass cases are invisible to light-based sensors and hard even for
sonar; metal plates lie below the lowest sensor):

| class   | laser | sonar                        | infrared |
|---------|-------|------------------------------|----------|
| WALL    | yes   | if incidence < specular max  | yes      |
| EXHIBIT | yes   | if incidence < specular max  | yes      |
| GLASS   | no    | if incidence < glass max     | no       |
| PLATE   | no    | no                           | no       |
| PERSON  | yes   | round: the ray closest to normal | yes  |
| STOOL   | yes   | round: the ray closest to normal | yes  |

Lasers are modelled at the robot's centre; sonar and infrared sit on the rim and measure from it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shared.geometry import normalize_angle
from shared.museum import EXHIBIT, GLASS, PLATE, WALL
from shared.robot import InfraredSpec, LaserSpec, SonarSpec
from sim import kernels

__all__ = ["WALL", "EXHIBIT", "GLASS", "PLATE", "PERSON", "STOOL", "N_CLASSES", "LASER_MASK", "SONAR_MASK",
           "IR_MASK", "laser_angles", "SegmentGrid", "cast_rays", "Laser", "Sonar", "Infrared"]

# Obstacle classes: the static ones come from the museum loader (static_segments); people and stools
# exist only in the simulated world, as circles.
PERSON = 4
STOOL = 5
N_CLASSES = 6

LASER_MASK = (1 << WALL) | (1 << EXHIBIT) | (1 << PERSON) | (1 << STOOL)
"""Classes the lasers see: walls, exhibits, people, stools (not glass, not plates)."""
SONAR_MASK = LASER_MASK | (1 << GLASS)
"""Classes that return sound: the laser's plus glass, each subject to its specular rule."""
IR_MASK = LASER_MASK
"""Classes the infrared sees: like the laser (glass is transparent to it, plates lie below it)."""

Pose = tuple[float, float, float] | np.ndarray


def laser_angles(spec: LaserSpec) -> tuple[np.ndarray, np.ndarray]:
    """Robot-frame beam angles of the (front, rear) devices; concatenated they equal spec.angles()."""
    a = spec.angles()
    return a[:spec.beams_per_device], a[spec.beams_per_device:]


def _as_rows(a: np.ndarray, width: int, what: str) -> np.ndarray:
    """A C-contiguous float64 (N, width) array of `a`, or ValueError; empty input gives (0, width)."""
    arr = np.asarray(a, dtype=np.float64)
    if arr.size == 0:
        return np.zeros((0, width))
    if arr.ndim != 2 or arr.shape[1] != width:
        raise ValueError(f"{what} must have shape (N, {width}), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{what} must be finite")
    return np.ascontiguousarray(arr)


def _as_classes(cls: np.ndarray, n: int, what: str) -> np.ndarray:
    """Classes as C-contiguous int32 (n,) with codes in [0, N_CLASSES), or ValueError."""
    c = np.ascontiguousarray(np.asarray(cls).reshape(-1), dtype=np.int32)
    if c.shape[0] != n:
        raise ValueError(f"{n} {what} but {c.shape[0]} classes")
    if c.size and (c.min() < 0 or c.max() >= N_CLASSES):
        raise ValueError(f"{what} classes must lie in [0, {N_CLASSES}), got {c.min()}..{c.max()}")
    return c


def _as_segments(segs: np.ndarray, seg_cls: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Segments as float64 (M, 4) rows x0, y0, x1, y1 and classes as int32 (M,), or ValueError."""
    s = _as_rows(segs, 4, "segments")
    return s, _as_classes(seg_cls, s.shape[0], "segments")


def _as_circles(circles: np.ndarray, circ_cls: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Circles as float64 (K, 3) rows cx, cy, r with r > 0 and classes as int32 (K,), or ValueError."""
    k = _as_rows(circles, 3, "circles")
    if (k[:, 2] <= 0).any():
        raise ValueError("circles must have a positive radius")
    return k, _as_classes(circ_cls, k.shape[0], "circles")


class _Checked:
    """One pair of arrays validated by `check`, reused while a caller passes the same read-only arrays again
    (they cannot have changed; anything else is checked anew): the sim node's static segments, and each
    tick's dynamic circles, which three sensors read."""

    def __init__(self, check) -> None:
        self._check = check
        self._key: tuple | None = None
        self._checked: tuple[np.ndarray, np.ndarray] | None = None

    def same(self, a: np.ndarray, b: np.ndarray) -> bool:
        """Whether these are the read-only arrays checked last."""
        key = self._key
        return (key is not None and key[0] is a and key[1] is b and isinstance(a, np.ndarray)
                and isinstance(b, np.ndarray) and not a.flags.writeable and not b.flags.writeable)

    def __call__(self, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self.same(a, b):
            return self._checked
        self._checked = self._check(a, b)
        self._key = (a, b)
        return self._checked


_CIRCLES = _Checked(_as_circles)


def _as_pose(pose: Pose) -> tuple[float, float, float]:
    x, y, theta = (float(v) for v in pose)
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(theta)):
        raise ValueError(f"pose must be finite, got {pose}")
    return x, y, theta


@dataclass(frozen=True)
class SegmentGrid:
    """The static segments binned once into a uniform grid, for `kernels.cast_rays_grid`."""

    segs: np.ndarray
    seg_cls: np.ndarray
    cell_start: np.ndarray
    cell_items: np.ndarray
    x0: float
    y0: float
    cell: float
    nx: int
    ny: int

    @staticmethod
    def build(segs: np.ndarray, seg_cls: np.ndarray, cell: float = 1.0) -> SegmentGrid:
        """Bin the segments into cells of `cell` metres covering their bounding box plus one cell."""
        s, c = _as_segments(segs, seg_cls)
        s, c = s.copy(), c.copy()   # frozen below; never freeze the caller's arrays
        if not cell > 0:
            raise ValueError(f"cell must be positive, got {cell}")
        if s.shape[0]:
            xs, ys = s[:, [0, 2]], s[:, [1, 3]]
            x_min, x_max, y_min, y_max = xs.min(), xs.max(), ys.min(), ys.max()
        else:
            x_min = x_max = y_min = y_max = 0.0
        # Keep the cell count bounded for huge worlds: grow the cells instead.
        while (x_max - x_min) / cell * (y_max - y_min) / cell > 4e6:
            cell *= 2.0
        x0, y0 = x_min - cell, y_min - cell
        nx = int(math.ceil((x_max - x_min) / cell)) + 2
        ny = int(math.ceil((y_max - y_min) / cell)) + 2
        start, items = kernels.build_segment_grid(s, x0, y0, cell, nx, ny)
        s.setflags(write=False)
        c.setflags(write=False)
        return SegmentGrid(s, c, start, items, float(x0), float(y0), float(cell), nx, ny)

    def matches(self, segs: np.ndarray, seg_cls: np.ndarray) -> bool:
        """Whether this grid was built from exactly these segments and classes."""
        return (np.shape(segs) == self.segs.shape and np.array_equal(segs, self.segs)
                and np.array_equal(seg_cls, self.seg_cls))

    def cast(self, ox: float, oy: float, angles: np.ndarray, max_range: float, circles: np.ndarray,
             circ_cls: np.ndarray, class_mask: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(ranges, hit_cls, incidence) of rays from (ox, oy) at world angles, as `kernels.cast_rays`."""
        return kernels.cast_rays_grid(ox, oy, angles, max_range, self.segs, self.seg_cls,
                                      self.cell_start, self.cell_items, self.x0, self.y0, self.cell,
                                      self.nx, self.ny, circles, circ_cls, class_mask)


def cast_rays(ox: float, oy: float, angles: np.ndarray, max_range: float, segs: np.ndarray,
              seg_cls: np.ndarray, circles: np.ndarray, circ_cls: np.ndarray,
              class_mask: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validated brute-force ray casting: (ranges, hit_cls, incidence); see `sim.kernels`."""
    s, sc = _as_segments(segs, seg_cls)
    k, kc = _as_circles(circles, circ_cls)
    a = np.ascontiguousarray(angles, dtype=np.float64).reshape(-1)
    if not (math.isfinite(ox) and math.isfinite(oy) and np.isfinite(a).all() and max_range > 0):
        raise ValueError("origin, angles and a positive max_range must be finite")
    return kernels.cast_rays(float(ox), float(oy), a, float(max_range), s, sc, k, kc, int(class_mask))


class Laser:
    """Two back-to-back 180° laser range finders at the robot's centre, read as raw firmware frames."""

    def __init__(self, spec: LaserSpec, use_grid: bool = True, grid_cell: float = 1.0) -> None:
        self.spec = spec
        self.use_grid = use_grid
        self.grid_cell = grid_cell
        self._angles = spec.angles()
        self._grid: SegmentGrid | None = None
        self._static = _Checked(_as_segments)
        self.max_mm = int(round(spec.max_range * 1000.0))

    def true_ranges(self, pose: Pose, segs: np.ndarray, seg_cls: np.ndarray, circles: np.ndarray,
                    circ_cls: np.ndarray) -> np.ndarray:
        """Noise-free ranges (360,) in spec.angles() order, max_range where nothing is hit."""
        x, y, theta = _as_pose(pose)
        k, kc = _CIRCLES(circles, circ_cls)
        world = normalize_angle(theta + self._angles)
        if self.use_grid:
            # The static geometry rarely changes: rebuild the grid only when it does (the same read-only
            # arrays as last time have not).
            if self._grid is None or not (self._static.same(segs, seg_cls) or self._grid.matches(segs, seg_cls)):
                self._grid = SegmentGrid.build(segs, seg_cls, self.grid_cell)
                self._static(segs, seg_cls)
            r, _, _ = self._grid.cast(x, y, world, self.spec.max_range, k, kc, LASER_MASK)
        else:
            s, sc = self._static(segs, seg_cls)
            r, _, _ = kernels.cast_rays(x, y, world, self.spec.max_range, s, sc, k, kc, LASER_MASK)
        return r

    def add_noise(self, r: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Gaussian range noise on returns, rare dropouts to max range and rare spurious short readings."""
        sp = self.spec
        n = r.shape[0]
        # Draw a fixed number of variates per scan so a seed's stream does not depend on the scene.
        gauss = rng.standard_normal(n)
        u_drop = rng.random(n)
        u_short = rng.random(n)
        u_where = rng.random(n)
        return kernels.laser_noise(np.ascontiguousarray(r, dtype=np.float64), gauss, u_drop, u_short, u_where,
                                   sp.sigma_fixed, sp.sigma_rel, sp.dropout_prob, sp.short_prob, sp.min_range,
                                   sp.max_range)

    def scan(self, pose: Pose, segs: np.ndarray, seg_cls: np.ndarray, circles: np.ndarray,
             circ_cls: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """One noisy scan as the two devices send it: (front, rear), each uint16 mm of length 180."""
        r = self.add_noise(self.true_ranges(pose, segs, seg_cls, circles, circ_cls), rng)
        mm = np.minimum(np.rint(r * 1000.0), self.max_mm).astype(np.uint16)
        half = self.spec.beams_per_device
        return mm[:half].copy(), mm[half:].copy()


class Sonar:
    """The ring of ultrasonic transducers on the rim: wide cones, specular misses, glass only head-on."""

    def __init__(self, spec: SonarSpec, robot_radius: float, n_sub: int = 9) -> None:
        if n_sub < 1:
            raise ValueError(f"n_sub must be >= 1, got {n_sub}")
        self.spec = spec
        self.robot_radius = float(robot_radius)
        self.n_sub = int(n_sub)
        self._angles = spec.angles()
        lim = np.full(N_CLASSES, spec.specular_max_incidence)
        lim[GLASS] = spec.glass_max_incidence
        lim[PLATE] = -1.0     # never echoes (and is masked out anyway)
        self._max_incidence = lim
        self._static = _Checked(_as_segments)

    def true_ranges(self, pose: Pose, segs: np.ndarray, seg_cls: np.ndarray, circles: np.ndarray,
                    circ_cls: np.ndarray) -> np.ndarray:
        """Noise-free readings (count,) from each transducer, max_range where nothing echoes."""
        x, y, theta = _as_pose(pose)
        s, sc = self._static(segs, seg_cls)
        k, kc = _CIRCLES(circles, circ_cls)
        sp = self.spec
        return kernels.ring_echoes(x, y, theta, self.robot_radius, self._angles, sp.cone, self.n_sub,
                                   sp.min_range, sp.max_range, self._max_incidence, s, sc, k, kc,
                                   SONAR_MASK)

    def scan(self, pose: Pose, segs: np.ndarray, seg_cls: np.ndarray, circles: np.ndarray,
             circ_cls: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """One noisy sonar scan: float32 (count,) metres."""
        sp = self.spec
        r = self.true_ranges(pose, segs, seg_cls, circles, circ_cls)
        gauss = rng.standard_normal(r.shape[0])
        echo = r < sp.max_range
        out = np.where(echo, r + gauss * (sp.sigma_fixed + sp.sigma_rel * r), sp.max_range)
        return np.clip(out, sp.min_range, sp.max_range).astype(np.float32)


class Infrared:
    """Short-range infrared proximity sensors on the rim, one narrow beam each."""

    def __init__(self, spec: InfraredSpec, robot_radius: float) -> None:
        self.spec = spec
        self.robot_radius = float(robot_radius)
        self._angles = spec.angles()
        # Diffuse reflection: any incidence returns light.
        self._max_incidence = np.full(N_CLASSES, np.inf)
        self._static = _Checked(_as_segments)

    def true_ranges(self, pose: Pose, segs: np.ndarray, seg_cls: np.ndarray, circles: np.ndarray,
                    circ_cls: np.ndarray) -> np.ndarray:
        """Noise-free readings (count,) from each sensor, max_range where nothing is close."""
        x, y, theta = _as_pose(pose)
        s, sc = self._static(segs, seg_cls)
        k, kc = _CIRCLES(circles, circ_cls)
        return kernels.ring_echoes(x, y, theta, self.robot_radius, self._angles, 0.0, 1, 0.0,
                                   self.spec.max_range, self._max_incidence, s, sc, k, kc, IR_MASK)

    def scan(self, pose: Pose, segs: np.ndarray, seg_cls: np.ndarray, circles: np.ndarray,
             circ_cls: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """One noisy infrared reading per sensor: float32 (count,) metres."""
        sp = self.spec
        r = self.true_ranges(pose, segs, seg_cls, circles, circ_cls)
        gauss = rng.standard_normal(r.shape[0])
        near = r < sp.max_range
        out = np.where(near, r + gauss * sp.sigma, sp.max_range)
        return np.clip(out, 0.0, sp.max_range).astype(np.float32)
