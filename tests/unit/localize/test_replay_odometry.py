"""Log replay's odometry (services.localize.realmap): frozen stretches thawed by interpolation."""

from __future__ import annotations

import math

import numpy as np

from services.localize.realmap import THAW_SCANS, replay, thaw_frozen
from shared.logs import ScanRecord
from tests.unit.localize.conftest import make_localizer
from tests.unit.localize.test_core import ANGLES, scan_at


def _scan(t: float, odom: tuple[float, float, float]) -> ScanRecord:
    return ScanRecord("laser", t, np.ones(3), np.zeros(3), 10.0, odom)


def test_a_stall_after_motion_is_interpolated_by_time():
    # 0.1 m per 0.2 s along x, then three scans of the same pose, then odometry catches up 0.4 m and 90°
    odo = [(0.0, 0, 0), (0.1, 0, 0), (0.2, 0, 0), (0.2, 0, 0), (0.2, 0, 0), (0.2, 0, 0), (0.6, 0, math.pi / 2)]
    scans = [_scan(0.2 * i, o) for i, o in enumerate(odo)]
    out, n = thaw_frozen(scans)
    assert n == 3
    for i, f in zip((3, 4, 5), (0.25, 0.5, 0.75), strict=True):
        x, y, th = out[i].odom
        # compose((0.2, 0, 0), f * (0.4, 0, 90°)): straight along x, the heading turned by f * 90°
        assert math.isclose(x, 0.2 + 0.4 * f, abs_tol=1e-12) and abs(y) < 1e-12
        assert math.isclose(th, f * math.pi / 2, abs_tol=1e-12)
    assert [s.odom for s in out[:3]] == odo[:3] and out[6].odom == odo[6]
    assert [s.t for s in out] == [s.t for s in scans]


def test_standing_still_and_long_stalls_stay_as_recorded():
    still = [_scan(0.2 * i, (1.0, 2.0, 0.5)) for i in range(6)] + [_scan(1.2, (1.1, 2.0, 0.5))]
    assert thaw_frozen(still)[1] == 0                   # the robot stood: no step before the stretch
    n = THAW_SCANS + 1                                   # too long a stall: the robot may have stopped
    long = [_scan(0.0, (0.0, 0, 0)), _scan(0.2, (0.1, 0, 0))] + \
        [_scan(0.2 * (i + 2), (0.1, 0, 0)) for i in range(n)] + [_scan(0.2 * (n + 2), (0.5, 0, 0))]
    out, k = thaw_frozen(long)
    assert k == 0 and [s.odom for s in out] == [s.odom for s in long]
    ends = [_scan(0.0, (0.0, 0, 0)), _scan(0.2, (0.1, 0, 0)), _scan(0.4, (0.1, 0, 0))]
    assert thaw_frozen(ends)[1] == 0                     # no catch-up in the log: nothing to interpolate to


def test_a_long_catch_up_of_a_sparse_log_is_followed(room):
    """Every 5th scan of a log: odometry that stalled and then caught up shows as one 2.2 m step in 1 s,
    beyond the robot's speed. The belief follows it (as CSAIL replayed sparse needs: left behind, it was
    4-6 m off) and the scans at the far end confirm it."""
    asm = make_localizer(room)
    loc = asm.localizer
    poses = [(1.2, 2.5, 0.0), (1.3, 2.5, 0.0), (3.5, 2.5, 0.0), (3.6, 2.5, 0.0)]
    stamps = [0.0, 0.2, 1.2, 1.4]
    scans = [ScanRecord("laser", t, scan_at(asm, *p).astype(np.float64), ANGLES, 10.0, p)
             for t, p in zip(stamps, poses, strict=True)]
    rep = replay(loc, scans, poses[0])
    assert rep.odometry_jumps == 1
    assert math.hypot(rep.poses[-1][0] - 3.6, rep.poses[-1][1] - 2.5) < 0.15
