"""People detection and the horn (§3.1.7, §5.3). Pure: arrays in, decisions out; no bus, no clock.

Readings whose entropy gain exceeds γ and that are shorter than the map allows (localize.beams label 2, the
inverse entropy gain filter) are the unexpected obstacles; shared.people makes people of them. The horn
blows when such an obstacle stands in the robot's way (near the planned path, a little ahead) while the
progress criterion fails (the robot got less than `min_progress` metres nearer along its desired direction
in the last `window_s` seconds), at most once per `interval_s` per person: a reward, not a nuisance.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from shared.geometry import path_ahead
from shared.museum import solid_clearance

LABEL_UNEXPECTED = 2      # localize.beams: an unexpected obstacle (services/localize/filters.py)


class ClearanceLookup:
    """Whether points stand at least `margin` clear of the museum file's solids — `solid_clearance(museum, p)
    >= margin` exactly, but fast (every scan asks it for every unexpected endpoint): the clearance is known
    at the nodes of a `spacing` lattice (computed exactly, one `tile` x `tile` block of nodes on first use),
    and since a distance to a set is 1-Lipschitz, c(p) lies within |p - q| of c(q) at the nearest node q;
    only points that bound leaves undecided (near the margin) are computed exactly."""

    def __init__(self, museum, spacing: float = 0.1, tile: int = 16) -> None:
        self.museum, self.h, self.tile = museum, float(spacing), int(tile)
        x0, y0, x1, y1 = museum.bounds
        self.x0, self.y0 = x0, y0
        self.nx, self.ny = int(math.ceil((x1 - x0) / self.h)) + 1, int(math.ceil((y1 - y0) / self.h)) + 1
        self.c = np.full((self.ny, self.nx), np.nan)
        self.done = np.zeros((math.ceil(self.ny / self.tile), math.ceil(self.nx / self.tile)), dtype=bool)
        self.exact_points = 0          # how many points needed the exact computation (for /status)

    def _fill(self, tiles: np.ndarray) -> None:
        """The exact clearance at every node of the tiles (one call for all: its cost is mostly per call)."""
        if not len(tiles):
            return
        t, h = self.tile, self.h
        blocks = [np.mgrid[ty * t:min((ty + 1) * t, self.ny), tx * t:min((tx + 1) * t, self.nx)].reshape(2, -1)
                  for ty, tx in tiles]
        iy, ix = np.concatenate(blocks, axis=1)
        self.c[iy, ix] = solid_clearance(self.museum, np.column_stack([self.x0 + ix * h, self.y0 + iy * h]))
        self.done[tiles[:, 0], tiles[:, 1]] = True

    def at_least(self, points: np.ndarray, margin: float) -> np.ndarray:
        """(K,) bool: solid_clearance(points) >= margin."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        ix = np.rint((pts[:, 0] - self.x0) / self.h).astype(np.int64)
        iy = np.rint((pts[:, 1] - self.y0) / self.h).astype(np.int64)
        inside = (ix >= 0) & (ix < self.nx) & (iy >= 0) & (iy < self.ny)
        ixc, iyc = np.clip(ix, 0, self.nx - 1), np.clip(iy, 0, self.ny - 1)
        ty, tx = iyc[inside] // self.tile, ixc[inside] // self.tile
        if not self.done[ty, tx].all():     # tiles not known yet, once each in (row, column) order
            ntx = self.done.shape[1]
            key = np.unique(ty * ntx + tx)
            need = np.column_stack([key // ntx, key % ntx])
            self._fill(need[~self.done[need[:, 0], need[:, 1]]])
        r = np.hypot(pts[:, 0] - (self.x0 + ixc * self.h), pts[:, 1] - (self.y0 + iyc * self.h))
        cq = self.c[iyc, ixc]
        out = inside & (cq - r >= margin)
        undecided = ~inside | ((cq - r < margin) & (cq + r >= margin))
        if undecided.any():
            self.exact_points += int(undecided.sum())
            out[undecided] = solid_clearance(self.museum, pts[undecided]) >= margin
        return out


def unexpected_endpoints(ranges: np.ndarray, angles: np.ndarray, labels: np.ndarray, entropy_gain: np.ndarray,
                         p_short: np.ndarray, pose: tuple[float, float, float], gamma: float | None,
                         max_range: float, p_short_min: float | None = 0.9) -> np.ndarray:
    """World endpoints (N, 2, scan order) of the readings that betray an unexpected obstacle: localize's
    label 2 (ΔH > γ and shorter than the map allows), with `gamma` set ΔH > γ and P_short > 1/2 recomputed
    here, and with `p_short_min` set every reading almost surely shorter than the map allows (P_short >
    p_short_min). The last is what finds a visitor who stands still: with a belief as sharp as the fine grid
    makes it, a person's reading leaves the entropy unchanged (ΔH ~ 0 <= γ), but it is far shorter than the
    map's. Max-range readings hit nothing."""
    r = np.asarray(ranges, dtype=np.float64)
    a = np.asarray(angles, dtype=np.float64)
    lab = np.asarray(labels)
    mask = lab == LABEL_UNEXPECTED
    if p_short_min is not None and len(p_short) == len(r):
        with np.errstate(invalid="ignore"):
            mask |= np.asarray(p_short) > p_short_min
    if gamma is not None and len(entropy_gain) == len(r) and len(p_short) == len(r):
        with np.errstate(invalid="ignore"):
            mask |= (np.asarray(entropy_gain) > gamma) & (np.asarray(p_short) > 0.5)
    mask &= np.isfinite(r) & (r < max_range - 1e-3) & (r > 0.0)
    x, y, th = pose
    rr, aa = r[mask], a[mask] + th
    order = np.argsort(np.mod(a[mask], 2 * math.pi), kind="stable")
    pts = np.column_stack([x + rr * np.cos(aa), y + rr * np.sin(aa)])
    return pts[order]


def distance_to_polyline(xy: np.ndarray, line: np.ndarray) -> np.ndarray:
    """Distance (N,) from each point to a polyline (K, 2); inf for an empty line."""
    q = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    ln = np.asarray(line, dtype=np.float64).reshape(-1, 2)
    if not len(ln) or not len(q):
        return np.full(len(q), np.inf)
    if len(ln) == 1:
        return np.hypot(q[:, 0] - ln[0, 0], q[:, 1] - ln[0, 1])
    a, b = ln[:-1], ln[1:]
    ab = b - a
    L2 = np.maximum((ab ** 2).sum(axis=1), 1e-12)
    t = np.clip(((q[:, None, :] - a[None]) * ab[None]).sum(axis=2) / L2[None], 0.0, 1.0)
    proj = a[None] + t[..., None] * ab[None]
    return np.hypot(*(q[:, None, :] - proj).transpose(2, 0, 1)).min(axis=1)


def in_the_way(people: np.ndarray, pose: tuple[float, float, float], path: np.ndarray | None, ahead: float,
               width: float) -> np.ndarray:
    """Which people (N, 2) stand in the robot's way: within `width` of the path's next `ahead` metres (no
    path: of the line straight ahead)."""
    q = np.asarray(people, dtype=np.float64).reshape(-1, 2)
    if path is None or len(path) < 1:
        line = np.array([[pose[0], pose[1]], [pose[0] + ahead * math.cos(pose[2]),
                                              pose[1] + ahead * math.sin(pose[2])]])
    else:
        line = path_ahead(path, pose, ahead)
    d = distance_to_polyline(q, line)
    near = np.hypot(q[:, 0] - pose[0], q[:, 1] - pose[1]) <= ahead + width
    return (d <= width) & near


@dataclass
class ProgressMonitor:
    """The progress criterion: metres gained along the desired direction of travel over the last window_s."""

    window_s: float = 0.5
    min_progress: float = 0.2
    _hist: deque = field(default_factory=lambda: deque(maxlen=400))

    def add(self, t: float, pose: tuple[float, float, float], direction: float | None) -> None:
        """One pose (world) and the desired direction of travel then (None: no goal, history restarts)."""
        if direction is None:
            self._hist.clear()
            return
        if self._hist and t <= self._hist[-1][0]:
            return
        self._hist.append((t, pose[0], pose[1], direction))
        while len(self._hist) > 2 and self._hist[1][0] <= t - self.window_s:
            self._hist.popleft()

    def progress(self, t: float) -> float | None:
        """Metres gained over the window ending at t, None until the history spans the window."""
        h = list(self._hist)
        if len(h) < 2 or h[-1][0] - h[0][0] < self.window_s - 1e-6:
            return None
        gain = 0.0
        for (_, x0, y0, d0), (_, x1, y1, _) in zip(h[:-1], h[1:], strict=True):
            gain += (x1 - x0) * math.cos(d0) + (y1 - y0) * math.sin(d0)
        return gain

    def failing(self, t: float) -> bool:
        p = self.progress(t)
        return p is not None and p < self.min_progress


@dataclass
class HornTrigger:
    """Blow the horn for a person in the way while progress fails, at most once per interval_s per person
    (a track id, or a new track where a horned one stood: the same visitor found again)."""

    interval_s: float = 15.0
    same_place_m: float = 0.8
    horned: dict[int, tuple[float, float, float]] = field(default_factory=dict)   # id -> t, x, y
    blown: int = 0
    suppressed: int = 0

    def decide(self, t: float, ids: np.ndarray, xy: np.ndarray, blocking: np.ndarray, failing: bool) -> list[int]:
        """The ids of the blockers this horn is for (empty: no horn now)."""
        self.horned = {k: v for k, v in self.horned.items() if t - v[0] < self.interval_s}
        if not failing or not np.any(blocking):
            return []
        recent = np.array([v for v in self.horned.values()]).reshape(-1, 3)
        due = []
        for i in np.flatnonzero(blocking):
            k = int(ids[i])
            if k in self.horned:
                continue
            if len(recent):
                d = np.hypot(recent[:, 1] - xy[i, 0], recent[:, 2] - xy[i, 1])
                j = int(np.argmin(d))
                if d[j] < self.same_place_m:      # found again: it keeps the horn time of the place
                    self.horned[k] = (float(recent[j, 0]), float(xy[i, 0]), float(xy[i, 1]))
                    self.suppressed += 1
                    continue
            due.append(k)
        for i in np.flatnonzero(blocking):
            k = int(ids[i])
            if k in due:
                self.horned[k] = (t, float(xy[i, 0]), float(xy[i, 1]))
        if due:
            self.blown += 1
        return due
