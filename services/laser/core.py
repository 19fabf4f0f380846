"""Merging the two 180° laser frames into one 360° scan and pairing it with odometry (§2, Table 1)."""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

from shared.geometry import normalize_angle


class FrameError(ValueError):
    """A raw laser frame that does not fit the device."""


def frame_to_ranges(ranges_mm: np.ndarray, max_range_mm: int, expected_beams: int) -> np.ndarray:
    """Millimetre counts to metres (float32); readings at or above the device's max are exactly max range."""
    if ranges_mm.shape != (expected_beams,):
        raise FrameError(f"expected {expected_beams} readings, got {ranges_mm.shape}")
    r = ranges_mm.astype(np.float32) / 1000.0
    r[ranges_mm >= max_range_mm] = max_range_mm / 1000.0
    return r


def merge_frames(front: np.ndarray, rear: np.ndarray) -> np.ndarray:
    """The 360-reading scan: front device (-90°..+90°) then rear (+90°..+270°), beam i at -90° + (i + 0.5)°."""
    return np.concatenate([front, rear]).astype(np.float32)


@dataclass
class OdomSample:
    t: float
    x: float
    y: float
    theta: float


class OdomHistory:
    """Recent odometry poses, to stamp a scan with the pose at its own time (linear interpolation)."""

    def __init__(self, horizon: float = 2.0) -> None:
        self.horizon = horizon
        self._t: list[float] = []
        self._p: list[OdomSample] = []

    def add(self, s: OdomSample) -> None:
        if self._t and s.t < self._t[-1]:
            return
        self._t.append(s.t)
        self._p.append(s)
        while self._t and self._t[0] < s.t - self.horizon:
            self._t.pop(0)
            self._p.pop(0)

    def at(self, t: float) -> OdomSample | None:
        if not self._p:
            return None
        i = bisect.bisect_left(self._t, t)
        if i == 0:
            return self._p[0]
        if i >= len(self._p):
            return self._p[-1]
        a, b = self._p[i - 1], self._p[i]
        f = 0.0 if b.t == a.t else (t - a.t) / (b.t - a.t)
        dth = float(normalize_angle(b.theta - a.theta))
        return OdomSample(t, a.x + f * (b.x - a.x), a.y + f * (b.y - a.y),
                          float(normalize_angle(a.theta + f * dth)))


def scan_angles(beams_per_device: int) -> tuple[float, float]:
    """angle_min and angle_increment of the merged scan."""
    step = math.pi / beams_per_device
    return -math.pi / 2 + 0.5 * step, step
