"""shared.logs: CARMEN logs written and read back; malformed lines reported with file and line, skipped."""

from __future__ import annotations

import gzip
import math

import numpy as np
import pytest

from shared.logs import LogReader, LogWriter, OdomRecord, ParamRecord, ScanRecord, TruthRecord, read_log
from shared.robot import DEFAULT_ROBOT

ANGLES = DEFAULT_ROBOT.laser.angles()


def _records():
    rng = np.random.default_rng(0)
    laser = [ScanRecord("laser", 10.0 + 0.125 * k, rng.uniform(0.1, 10.0, 360).round(3).astype(np.float32), ANGLES,
                        10.0, (0.1 * k, -0.02 * k, 0.01 * k)) for k in range(3)]
    sonar = ScanRecord("sonar", 10.2, rng.uniform(0.2, 6.5, 24).round(3).astype(np.float32),
                       DEFAULT_ROBOT.sonar.angles(), 6.5, (0.1, 0.0, 0.0), cone=math.radians(25))
    odom = [OdomRecord(10.0 + 0.05 * k, 0.01 * k, 0.0, -0.001 * k, 0.2, -0.02) for k in range(4)]
    truth = TruthRecord(10.1, (5.3, 2.6, 1.57))
    return laser, sonar, odom, truth


@pytest.mark.parametrize("name", ["run.log", "run.log.gz"])
def test_round_trip(tmp_path, name):
    laser, sonar, odom, truth = _records()
    path = tmp_path / name
    with LogWriter(path) as w:
        w.header("a test log")
        w.laser_params(ANGLES, 10.0)
        for r in [odom[0], laser[0], odom[1], sonar, laser[1], truth, odom[2], laser[2], odom[3]]:
            w.write(r)
    if name.endswith(".gz"):
        assert gzip.open(path).read(1) == b"#"
    records, problems = read_log(path)
    assert problems == []
    scans = [r for r in records if isinstance(r, ScanRecord)]
    assert [s.sensor for s in scans] == ["laser", "sonar", "laser", "laser"]
    for got, want in zip([s for s in scans if s.sensor == "laser"], laser, strict=True):
        assert got.t == pytest.approx(want.t)
        assert np.array_equal(got.ranges, want.ranges)
        assert np.allclose(got.angles, ANGLES, atol=1e-9)
        assert got.range_max == 10.0 and got.odom == pytest.approx(want.odom)
    s = scans[1]
    assert np.array_equal(s.ranges, sonar.ranges) and np.allclose(s.angles, sonar.angles, atol=1e-6)
    assert s.cone == pytest.approx(sonar.cone) and s.range_max == 6.5
    got_odom = [r for r in records if isinstance(r, OdomRecord)]
    assert np.allclose([(o.t, o.x, o.theta, o.v, o.w) for o in got_odom],
                       [(o.t, o.x, o.theta, o.v, o.w) for o in odom])
    (t,) = [r for r in records if isinstance(r, TruthRecord)]
    assert t.pose == pytest.approx(truth.pose)
    params = {r.name: r.value for r in records if isinstance(r, ParamRecord)}
    assert params["laser_front_laser_fov"] == "360" and params["robot_front_laser_max"] == "10"


def test_malformed_lines_are_reported_with_file_and_line_and_skipped(tmp_path, caplog):
    good = "FLASER 3 1.0 2.0 3.0 0 0 0 0.5 0.1 0.2 12.0 host 12.0"
    lines = [
        "# comment",
        "",
        good,                                                        # 3
        "FLASER 3 1.0 nan 3.0 0 0 0 0.5 0.1 0.2 12.1 host 12.1",     # 4: NaN range
        "FLASER 3 1.0 -2.0 3.0 0 0 0 0.5 0.1 0.2 12.2 host 12.2",    # 5: negative range
        "FLASER 3 1.0 2.0 0 0 0 0.5 0.1 0.2 12.3 host 12.3",         # 6: one reading short
        "ODOM 1 2 x 0 0 0 12.4 host 12.4",                           # 7: not a number
        "ODOM 1 2 3 0 0 0 12.5 host",                                # 8: a field missing
        "ROBOTLASER1 0 -1.57 3.14 0.01 80 0.1 0 0 12.6 host 12.6",   # 9: no readings, no poses
        "SONAR 0.4 6.5 2 1.0 2.0 0.0 3.14 0 0 0 12.7 host 12.7",     # 10: fine
        good.replace("12.0", "13.0"),                                # 11
    ]
    path = tmp_path / "bad.log"
    path.write_text("\n".join(lines) + "\n")
    reader = LogReader(path)
    records = list(reader)
    assert [(p.line, p.file) for p in reader.problems] == [(4, "bad.log"), (5, "bad.log"), (6, "bad.log"),
                                                          (7, "bad.log"), (8, "bad.log"), (9, "bad.log")]
    assert "NaN" in reader.problems[0].message and "negative" in reader.problems[1].message
    assert "bad.log:6:" in str(reader.problems[2])
    assert reader.unknown == {}
    assert [r.line for r in records] == [3, 10, 11]
    assert "bad.log:4" in caplog.text


def test_flaser_geometry_defaults_to_carmen_and_follows_params(tmp_path):
    path = tmp_path / "carmen.log"
    n = 181
    ranges = " ".join(["1.5"] * n)
    path.write_text(f"FLASER {n} {ranges} 0 0 0 0 0 0 1.0 h 1.0\n"
                    "PARAM laser_front_laser_resolution 0.5 nohost 0\n"
                    f"FLASER {n} {ranges} 0 0 0 0 0 0 2.0 h 2.0\n"
                    f"RLASER {n} {ranges} 0 0 0 0 0 0 3.0 h 3.0\n")
    a, b, c = [r for r in LogReader(path) if isinstance(r, ScanRecord)]
    assert a.angles[0] == pytest.approx(-math.pi / 2) and a.angles[-1] == pytest.approx(math.pi / 2)
    assert a.range_max == pytest.approx(81.83)
    assert b.angles[1] - b.angles[0] == pytest.approx(math.radians(0.5))
    assert b.angles[0] == pytest.approx(math.radians(-45.0))     # fov defaults to resolution * (n - 1)
    assert c.sensor == "rear_laser" and c.angles[0] == pytest.approx(math.pi / 2)


def test_writer_refuses_bad_scans(tmp_path):
    with LogWriter(tmp_path / "x.log") as w:
        with pytest.raises(ValueError, match="finite"):
            w.write(ScanRecord("laser", 1.0, np.array([1.0, np.nan], np.float32), ANGLES[:2], 10.0, (0, 0, 0)))
        with pytest.raises(ValueError, match="unknown sensor"):
            w.write(ScanRecord("radar", 1.0, np.ones(2, np.float32), ANGLES[:2], 10.0, (0, 0, 0)))
