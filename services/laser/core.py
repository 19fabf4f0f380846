"""Merging the two 180° laser frames into one 360° scan and pairing it with odometry (§2, Table 1)."""

from __future__ import annotations

import math

import numpy as np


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


def scan_angles(beams_per_device: int) -> tuple[float, float]:
    """angle_min and angle_increment of the merged scan."""
    step = math.pi / beams_per_device
    return -math.pi / 2 + 0.5 * step, step
