"""Clocks (DESIGN §7): scaled wall clocks of one deployment agree when they share its epoch."""

from __future__ import annotations

import time

import pytest

from shared.clock import WallClock
from shared.config import Settings


def test_scaled_clocks_with_one_epoch_agree_however_late_they_start():
    epoch = time.time() - 100.0                     # the deployment started 100 s of wall time ago
    a = WallClock(10.0, epoch=epoch)
    time.sleep(0.3)
    b = WallClock(10.0, epoch=epoch)
    ta, tb = a.now(), b.now()
    assert abs(ta - tb) < 0.05                      # without the epoch they would differ by ~3 s
    assert ta == pytest.approx(epoch + (time.time() - epoch) * 10.0, abs=0.05)
    c, d = WallClock(10.0), None
    time.sleep(0.3)
    d = WallClock(10.0)
    assert c.now() - d.now() == pytest.approx(3.0, abs=0.5)     # own start times: the old disagreement


def test_clock_epoch_from_the_environment_and_bad_arguments():
    assert Settings.from_env({"RHINO_CLOCK_EPOCH": "1734500000.25"}).clock_epoch == 1734500000.25
    assert Settings.from_env({}).clock_epoch is None
    with pytest.raises(ValueError):
        WallClock(2.0, start=1.0, epoch=2.0)
    with pytest.raises(ValueError):
        WallClock(0.0)
