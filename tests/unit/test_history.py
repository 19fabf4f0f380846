"""shared/history.py: the one pose history (odometry, beliefs) looked up by time."""

from __future__ import annotations

import math

import pytest

from shared.history import PoseEstimate, PoseHistory


def test_interpolation_nearest_horizon_and_a_restarted_source():
    h = PoseHistory(horizon=2.0, max_len=5)
    assert h.latest() is None and h.interpolate(1.0) is None and h.nearest(1.0) is None
    h.add(PoseEstimate(0.0, 0.0, 0.0, math.pi - 0.1))
    h.add(PoseEstimate(1.0, 2.0, 4.0, -math.pi + 0.1))       # across ±pi: the short way round
    p = h.interpolate(0.5)
    assert (p.x, p.y) == (1.0, 2.0) and abs(abs(p.theta) - math.pi) < 1e-12
    assert h.interpolate(-5.0).t == 0.0 and h.interpolate(9.0).t == 1.0     # clamped to the ends
    assert h.nearest(0.6).t == 1.0 and h.nearest(0.4).t == 0.0
    h.add(PoseEstimate(0.5, 9.0, 9.0, 0.0))                  # slightly out of order: dropped
    assert len(h) == 2
    for k in range(2, 8):
        h.add(PoseEstimate(float(k), 0.0, 0.0, 0.0))
    assert len(h) == 3 and h.interpolate(-1.0).t == 5.0      # the horizon (2 s) and max_len keep the newest
    h.add(PoseEstimate(1.0, 0.0, 0.0, 0.0))                  # 6 s back: the source restarted
    assert len(h) == 1 and h.latest().t == 1.0
    assert h.latest().entropy == pytest.approx(0.0)
