"""People the localizer must not mistake for the map (§3.1.6): where tracked people stand at a scan's time.

Two sources, merged: the localizer's own short-term tracks (shared.people, the one definition of a
person, fed with the readings that are almost surely shorter than the map allows, at the estimated pose,
and not on a solid of the map) and the tracks `detection` publishes (detection.people). Each track is
carried to the scan's time by its velocity. Pure: arrays and times in, arrays out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from shared.geometry import GridSpec
from shared.gridmaps import clearance_window
from shared.people import PeopleParams, PeopleTracker, people_from_endpoints


def solid_clearance_grid(solid: np.ndarray, resolution: float, cap: float = 1.0) -> np.ndarray:
    """Distance (m, float32, at most `cap`) from each cell centre to the nearest solid cell's centre, 0 on
    solids: shared.gridmaps' clearance transform (to centres), the one the planner and colli use."""
    occ = np.ascontiguousarray(solid, dtype=np.bool_)
    out = np.empty(occ.shape, dtype=np.float32)
    ny, nx = occ.shape
    clearance_window(occ, 0, 0, nx - 1, ny - 1, int(math.ceil(cap / resolution + 0.5)), float(resolution),
                     float(cap), out, False)
    return out


@dataclass
class PeopleGate:
    """Where people stand (§3.1.6, §3.1.7): own tracks from short readings, plus detection's tracks.

    `clearance` (ny, nx) on `grid`: how far each cell lies from a solid of the map; an endpoint within
    wall_margin of one is that solid, not a person. Tracks older than `horizon` s (external) are dropped."""

    grid: GridSpec
    clearance: np.ndarray = field(repr=False)
    p_short_min: float = 0.9
    wall_margin: float = 0.12
    horizon: float = 1.0
    params: PeopleParams = field(default_factory=PeopleParams)
    tracker: PeopleTracker = field(init=False)
    _external: tuple[float, np.ndarray] | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        if self.clearance.shape != self.grid.shape:
            raise ValueError(f"clearance {self.clearance.shape} does not match the grid {self.grid.shape}")
        self.tracker = PeopleTracker(self.params)

    def endpoints(self, pose: np.ndarray, ranges: np.ndarray, angles: np.ndarray, p_short: np.ndarray,
                  range_max: float) -> np.ndarray:
        """World endpoints (N, 2, scan order) of the readings almost surely shorter than the map allows
        (P_short > p_short_min) that do not lie on a solid of the map."""
        r = np.asarray(ranges, dtype=np.float64)
        with np.errstate(invalid="ignore"):
            m = (np.asarray(p_short) > self.p_short_min) & (r < range_max - 1e-3) & (r > 0.0)
        a = np.asarray(angles, dtype=np.float64)[m] + float(pose[2])
        pts = np.column_stack([pose[0] + r[m] * np.cos(a), pose[1] + r[m] * np.sin(a)])
        ix, iy = self.grid.world_to_cell(pts[:, 0], pts[:, 1])
        inside = self.grid.contains_cell(ix, iy)
        clear = np.zeros(len(pts))
        clear[inside] = self.clearance[iy[inside], ix[inside]]
        return pts[clear > self.wall_margin + 0.5 * self.grid.resolution]

    def external_fresh(self, t: float) -> bool:
        """detection's tracks are at hand for time t (received within `horizon` of it)."""
        return self._external is not None and abs(t - self._external[0]) <= self.horizon

    def observe(self, t: float, pose: np.ndarray, ranges: np.ndarray, angles: np.ndarray, p_short: np.ndarray,
                range_max: float) -> None:
        """Take in one scan's short readings, seen from the estimated pose, into the own tracks. While
        detection's tracks are at hand, they stand for the own ones (made from the same short readings of
        the same scans: detection.people carries localize.beams' people), and the own tracker rests: it
        is the stand-in for a system without detection, and following the same people twice cost more than
        the rest of a tracking update (a crowd's 120 short readings a scan: ~0.5 ms of 3 ms)."""
        if self.external_fresh(t):
            if self.tracker.t is not None:
                self.forget_own()
            return
        pts = self.endpoints(pose, ranges, angles, p_short, range_max)
        # no size fits: a stool is not in the map either, and its readings must stay out as a person's do
        people = people_from_endpoints(pts, (float(pose[0]), float(pose[1])), self.params)
        self.tracker.update(t, people)

    def forget_own(self) -> None:
        """Drop the own tracks (they were seen from an estimate that turned out wrong)."""
        self.tracker = PeopleTracker(self.params)

    def external(self, t: float, tracks: np.ndarray) -> None:
        """detection.people's tracks (N, >= 4: x, y, vx, vy, ...) at time t."""
        q = np.asarray(tracks, dtype=np.float64)
        if q.ndim != 2 or q.shape[1] < 4 or not np.isfinite(q[:, :4]).all():
            raise ValueError(f"tracks: expected (N, >= 4) finite x, y, vx, vy; got shape {q.shape}")
        self._external = (float(t), q[:, :4].copy())

    def at(self, t: float) -> np.ndarray:
        """Where the tracked people stand at time t (M, 2): every source, carried by its velocity."""
        out = []
        own, _ = self.tracker.tracks() if len(self.tracker.ids) else (np.zeros((0, 6)), None)
        if len(own) and self.tracker.t is not None and t - self.tracker.t <= self.params.keep_s:
            own = own[own[:, 5] > 0.0]                    # confidence 0: unseen for keep_s, about to go
            out.append(own[:, :2] + own[:, 2:4] * max(0.0, t - self.tracker.t))
        if self._external is not None:
            t_ext, q = self._external
            age = t - t_ext
            if len(q) and -self.horizon <= age <= self.horizon:
                out.append(q[:, :2] + q[:, 2:4] * max(0.0, age))
        if not out:
            return np.zeros((0, 2))
        return np.vstack(out)

    @property
    def count(self) -> int:
        """Own confirmed tracks plus the external ones last received."""
        own, _ = self.tracker.tracks()
        return len(own) + (0 if self._external is None else len(self._external[1]))
