"""What the recorder keeps between messages: the integrated map rebuilt from map.update regions, and the
live bridge's decimation (a topic crosses at most once per period). Pure: arrays and numbers in and out."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


class MapMosaic:
    """The integrated map as map.update publishes it: a full grid, then changed regions [iy0:iy1, ix0:ix1]."""

    def __init__(self) -> None:
        self.cells: np.ndarray | None = None
        self.origin = (0.0, 0.0)
        self.resolution = 0.0
        self.version = -1
        self.dirty = False

    def apply(self, ix0: int, iy0: int, ix1: int, iy1: int, cells: np.ndarray, resolution: float,
              origin: tuple[float, float], shape: tuple[int, int], full: bool) -> bool:
        """Apply one update; False if a region arrives before any grid of its shape (it is dropped)."""
        ny, nx = shape
        same = (self.cells is not None and self.cells.shape == (ny, nx) and math.isclose(self.resolution, resolution)
                and np.allclose(self.origin, origin))
        if not same:
            if not full and (ix0, iy0, ix1, iy1) != (0, 0, nx, ny):
                return False
            self.cells = np.full((ny, nx), 0.5, dtype=np.float32)
            self.origin = (float(origin[0]), float(origin[1]))
            self.resolution = float(resolution)
        if not (0 <= ix0 <= ix1 <= nx and 0 <= iy0 <= iy1 <= ny) or cells.shape != (iy1 - iy0, ix1 - ix0):
            return False
        self.cells[iy0:iy1, ix0:ix1] = cells
        self.dirty = True
        return True


@dataclass
class Decimator:
    """At most one message per `period` seconds per topic (0: every message)."""

    periods: dict[str, float]
    default: float = 0.0
    last: dict[str, float] = field(default_factory=dict)
    dropped: dict[str, int] = field(default_factory=dict)

    def admit(self, topic: str, t: float) -> bool:
        period = self.periods.get(topic, self.default)
        prev = self.last.get(topic)
        # a topic published at exactly 1/period must not lose every other message to rounding
        if period > 0 and prev is not None and t - prev < period - 1e-3 and t >= prev:
            self.dropped[topic] = self.dropped.get(topic, 0) + 1
            return False
        self.last[topic] = t
        return True


# what a recording thins out (pictures of the belief and of the crowd; the poses themselves keep every message)
RECORD_PERIODS = {"/localize/hypotheses": 0.25, "/localize/uncertainty": 0.25, "/sim/visitors": 0.2}

# what the live bridge lets through at most, s per message (a recording keeps everything)
LIVE_PERIODS = {
    "/laser/scan": 0.125, "/sonar": 0.5, "/map/integrated": 2.0, "/camera/onboard": 1.0, "/camera/scene": 1.0,
    "/localize/hypotheses": 0.3, "/localize/uncertainty": 0.3, "/sim/visitors": 0.3, "/people": 0.3,
}
