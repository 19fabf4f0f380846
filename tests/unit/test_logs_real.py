"""shared.logs on real robots' logs: excerpts of Intel (corrected, 180 beams) and MIT CSAIL (raw, 361 beams),
both beam-angle conventions, GMapping's .gfs records, ROBOTLASER1, corrupted lines, read_records by suffix."""

from __future__ import annotations

import gzip
import math
from pathlib import Path

import numpy as np
import pytest

from shared.logs import LogFormatError, LogReader, OdomRecord, ScanRecord, read_log, read_records

DATA = Path(__file__).resolve().parents[1] / "data" / "real"
INTEL = DATA / "intel-corrected-60.log.gz"
CSAIL = DATA / "mit-csail-3.clf"


def _scans(records):
    return [r for r in records if isinstance(r, ScanRecord)]


def test_intel_corrected_excerpt_reads_every_scan_with_its_pose_and_stamp():
    records, problems = read_log(INTEL)
    scans = _scans(records)
    assert problems == [] and len(scans) == 60
    s = scans[0]
    assert s.t == pytest.approx(32.9068) and s.odom == pytest.approx((0.600266, -0.0320327, -0.354665))
    assert len(s.ranges) == 180 and s.ranges[:3].tolist() == pytest.approx([1.09, 1.08, 1.08])
    assert s.range_max == pytest.approx(81.83)
    assert all(b.t > a.t for a, b in zip(scans, scans[1:], strict=False))


def test_csail_raw_excerpt_has_361_beams_half_a_degree_apart_and_no_returns_at_81_9():
    scans = _scans(read_log(CSAIL)[0])
    assert len(scans) == 3
    s = scans[0]
    assert s.t == pytest.approx(1134864629.895182) and s.odom == pytest.approx((576.536523, 0.106594, -2.255213))
    assert len(s.angles) == 361
    assert np.allclose(np.diff(s.angles), math.radians(0.5))
    assert (s.ranges == np.float32(81.91)).any()


@pytest.mark.parametrize("convention, last_deg, step_deg", [("spread", 90.0, 180.0 / 179), ("step", 89.0, 1.0)])
def test_both_beam_angle_conventions_for_180_beams(convention, last_deg, step_deg):
    s = _scans(read_log(INTEL, beam_angles=convention)[0])[0]
    assert math.degrees(s.angles[0]) == pytest.approx(-90.0)
    assert math.degrees(s.angles[-1]) == pytest.approx(last_deg)
    assert np.allclose(np.degrees(np.diff(s.angles)), step_deg)


def test_the_conventions_agree_for_361_beams():
    a = _scans(read_log(CSAIL, beam_angles="spread")[0])[0].angles
    b = _scans(read_log(CSAIL, beam_angles="step")[0])[0].angles
    assert np.allclose(a, b)


def test_an_unknown_convention_is_refused():
    with pytest.raises(ValueError, match="beam_angles"):
        LogReader(INTEL, beam_angles="even")


def test_a_fov_param_in_radians_is_read_as_such(tmp_path):
    # MIT CSAIL's corrected log writes `laser_front_laser_fov 3.14159` next to a resolution of 0.5 (degrees)
    line = CSAIL.read_text().splitlines()[0]
    path = tmp_path / "csail.log"
    path.write_text("PARAM laser_front_laser_fov 3.14159 b21 0\nPARAM laser_front_laser_resolution 0.5 b21 0\n"
                    + line + "\n")
    s = _scans(read_log(path)[0])[0]
    assert math.degrees(s.angles[0]) == pytest.approx(-90.0, abs=1e-3)
    assert math.degrees(s.angles[-1]) == pytest.approx(90.0, abs=1e-3)


def test_corrupted_real_lines_are_reported_with_file_and_line_and_skipped(tmp_path):
    lines = CSAIL.read_text().splitlines()
    tok = lines[1].split()
    nan = tok.copy()
    nan[10] = "nan"
    neg = tok.copy()
    neg[20] = "-0.5"
    cut = lines[2][: len(lines[2]) // 2]
    path = tmp_path / "broken.clf"
    path.write_text("\n".join([lines[0], " ".join(nan), " ".join(neg), cut, "FLASER 361 x", lines[2]]) + "\n")
    reader = LogReader(path)
    scans = _scans(reader)
    assert [s.line for s in scans] == [1, 6]
    assert [(p.file, p.line) for p in reader.problems] == [("broken.clf", n) for n in (2, 3, 4, 5)]
    assert "NaN" in reader.problems[0].message and "negative" in reader.problems[1].message
    assert "broken.clf:4: FLASER: expected 361 readings" in str(reader.problems[2])


def test_gmapping_gfs_laser_readings_and_odometry(tmp_path):
    tok = CSAIL.read_text().splitlines()[0].split()
    ranges = " ".join(tok[2:363])
    path = tmp_path / "run.gfs"
    path.write_text("PARAM maxrange 80\n"
                    "ODOM 576.48068 -0.103068 -1.487635 1134864642.914187\n"
                    f"LASER_READING 361 {ranges} 576.48068 -0.103068 -1.487635 1134864642.914187\n"
                    "SM_UPDATE 1 0.1 0.2 0.3 1.0\n"
                    "LASER_READING 3 1 2\n")
    reader = LogReader(path)
    records = list(reader)
    (odom,) = [r for r in records if isinstance(r, OdomRecord)]
    (scan,) = _scans(records)
    assert odom.t == pytest.approx(1134864642.914187) and (odom.x, odom.y, odom.theta) == pytest.approx(
        (576.48068, -0.103068, -1.487635))
    assert scan.t == pytest.approx(1134864642.914187) and len(scan.ranges) == 361
    assert scan.odom == pytest.approx((576.48068, -0.103068, -1.487635))
    assert reader.unknown == {"SM_UPDATE": 1}
    assert [p.line for p in reader.problems] == [5]


def test_robotlaser1_carries_its_geometry_and_the_lasers_pose_on_the_robot(tmp_path):
    n = 5
    r = " ".join(["2.0"] * n)
    # laser 0.1 m ahead of a robot at (1, 2) heading 90°, both turned the same way
    line = (f"ROBOTLASER1 0 -1.5708 3.1416 0.7854 81.9 0.01 0 {n} {r} 0 1.0 2.1 1.5708 1.0 2.0 1.5708 "
            "0.3 0.0 0.5 0.3 1000 1.5 host 1.5")
    path = tmp_path / "clinic.log"
    path.write_text(line + "\n" + line.replace(f" {n} {r} ", " 5 2.0 2.0 ") + "\n")
    reader = LogReader(path)
    (s,) = _scans(reader)
    assert s.t == pytest.approx(1.5) and s.range_max == pytest.approx(81.9)
    assert s.odom == pytest.approx((1.0, 2.0, 1.5708))
    assert s.angles == pytest.approx(-1.5708 + 0.7854 * np.arange(n))
    assert s.laser == pytest.approx((0.1, 0.0, 0.0), abs=1e-6)
    assert [p.line for p in reader.problems] == [2]


def test_read_records_dispatches_on_the_suffix(tmp_path):
    records, problems = read_records(INTEL)
    assert len(_scans(records)) == 60 and problems == []
    records, _ = read_records(DATA / "intel-orig-120.bag")
    assert len(_scans(records)) == 120
    with pytest.raises(FileNotFoundError, match="nope.log"):
        read_records(tmp_path / "nope.log")
    bad = tmp_path / "bad.log.gz"
    bad.write_bytes(b"not gzip at all")
    with pytest.raises(LogFormatError, match="bad.log.gz"):
        read_records(bad)
    fine = tmp_path / "fine.log.gz"
    with gzip.open(fine, "wt") as f:
        f.write(CSAIL.read_text())
    assert len(_scans(read_records(fine)[0])) == 3
