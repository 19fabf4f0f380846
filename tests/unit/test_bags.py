"""shared.bags: ROS 1 bags (rosbags) read as the records of the CARMEN reader: a real Intel excerpt, and small
bags written here with rosbags' writer (odometry interpolation, corrupted scans, missing topics)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag1 import Writer
from rosbags.typesys import Stores, get_typestore

from shared.bags import BagError, BagReader, read_bag
from shared.logs import OdomRecord, ScanRecord

DATA = Path(__file__).resolve().parents[1] / "data" / "real"
TYPES = get_typestore(Stores.ROS1_NOETIC)


def _header(t: float, frame: str):
    Header = TYPES.types["std_msgs/msg/Header"]
    Time = TYPES.types["builtin_interfaces/msg/Time"]
    sec = int(math.floor(t))
    return Header(seq=0, stamp=Time(sec=sec, nanosec=int(round((t - sec) * 1e9))), frame_id=frame)


def _scan(t: float, ranges, angle_min=-math.pi / 2, inc=math.pi / 179):
    LaserScan = TYPES.types["sensor_msgs/msg/LaserScan"]
    return LaserScan(header=_header(t, "laser"), angle_min=angle_min, angle_max=angle_min + inc * (len(ranges) - 1),
                     angle_increment=inc, time_increment=0.0, scan_time=0.0, range_min=0.0, range_max=80.0,
                     ranges=np.asarray(ranges, dtype=np.float32), intensities=np.zeros(0, dtype=np.float32))


def _odom(t: float, x: float, y: float, yaw: float):
    T = TYPES.types
    pose = T["geometry_msgs/msg/PoseWithCovariance"](
        pose=T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
                                         orientation=T["geometry_msgs/msg/Quaternion"](
                                             x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))),
        covariance=np.zeros(36))
    twist = T["geometry_msgs/msg/TwistWithCovariance"](
        twist=T["geometry_msgs/msg/Twist"](linear=T["geometry_msgs/msg/Vector3"](x=0.3, y=0.0, z=0.0),
                                           angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.1)),
        covariance=np.zeros(36))
    return T["nav_msgs/msg/Odometry"](header=_header(t, "odom"), child_frame_id="base_link", pose=pose, twist=twist)


def _write(path: Path, scans, odoms, scan_topic="/scan") -> Path:
    with Writer(path) as w:
        cs = w.add_connection(scan_topic, "sensor_msgs/msg/LaserScan", typestore=TYPES)
        co = w.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=TYPES)
        msgs = [(int(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec), cs, m) for m in scans]
        msgs += [(int(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec), co, m) for m in odoms]
        for t, c, m in sorted(msgs, key=lambda v: v[0]):
            w.write(c, t, TYPES.serialize_ros1(m, c.msgtype))
    return path


def test_the_intel_excerpt_reads_as_scans_and_odometry_in_stamp_order():
    records, problems = read_bag(DATA / "intel-orig-120.bag")
    scans = [r for r in records if isinstance(r, ScanRecord)]
    odoms = [r for r in records if isinstance(r, OdomRecord)]
    assert problems == [] and len(scans) == 120 and len(odoms) == 254
    assert all(b.t >= a.t for a, b in zip(records, records[1:], strict=False))
    s = scans[0]
    assert len(s.ranges) == 180 and s.range_max == 80.0
    assert s.angles[0] == pytest.approx(-math.pi / 2) and s.angles[-1] == pytest.approx(math.pi / 2, abs=1e-6)
    assert np.allclose(np.diff(s.angles), math.pi / 179, atol=1e-7)      # the converter's "spread" convention
    assert any(np.any(np.isclose(x.ranges, 81.83)) for x in scans)   # SICK "no return", beyond range_max


def test_scan_odometry_is_interpolated_at_the_scan_stamp(tmp_path):
    bag = _write(tmp_path / "a.bag", [_scan(10.5, [1.0, 2.0, 3.0])],
                 [_odom(10.0, 0.0, 0.0, 3.0), _odom(11.0, 1.0, 2.0, -3.0)])
    records, problems = read_bag(bag)
    (s,) = [r for r in records if isinstance(r, ScanRecord)]
    assert problems == []
    assert s.t == pytest.approx(10.5)
    # halfway, with the heading taken the short way round through ±π
    assert s.odom[0] == pytest.approx(0.5) and s.odom[1] == pytest.approx(1.0)
    assert abs(abs(s.odom[2]) - math.pi) < 1e-6
    o = [r for r in records if isinstance(r, OdomRecord)]
    assert o[0].theta == pytest.approx(3.0) and o[0].v == pytest.approx(0.3) and o[0].w == pytest.approx(0.1)
    assert [type(r).__name__ for r in records] == ["OdomRecord", "ScanRecord", "OdomRecord"]


def test_corrupted_scans_are_reported_with_the_bag_and_index_and_skipped(tmp_path):
    bag = _write(tmp_path / "b.bag", [_scan(1.0, [1.0, np.nan]), _scan(1.1, [1.0, -1.0]), _scan(1.2, []),
                                      _scan(1.3, [1.0, 2.0])], [_odom(1.0, 0, 0, 0)])
    reader = BagReader(bag)
    scans = [r for r in reader if isinstance(r, ScanRecord)]
    assert [s.t for s in scans] == [pytest.approx(1.3)]
    assert [(p.file, p.line) for p in reader.problems] == [("b.bag", 0), ("b.bag", 1), ("b.bag", 2)]
    assert "NaN" in reader.problems[0].message and "negative" in reader.problems[1].message
    assert "no readings" in reader.problems[2].message


def test_no_return_readings_can_be_mapped_to_max_range(tmp_path):
    bag = _write(tmp_path / "c.bag", [_scan(1.0, [1.0, 81.83])], [_odom(1.0, 0, 0, 0)])
    (s,) = [r for r in BagReader(bag, no_return_at=80.0) if isinstance(r, ScanRecord)]
    assert s.ranges.tolist() == pytest.approx([1.0, 80.0])


def test_missing_topics_and_unreadable_files_are_bag_errors(tmp_path):
    bag = _write(tmp_path / "d.bag", [_scan(1.0, [1.0])], [_odom(1.0, 0, 0, 0)], scan_topic="/base_scan")
    with pytest.raises(BagError, match=r"d.bag: expected a topic /scan"):
        read_bag(bag)
    assert len(read_bag(bag, scan_topic="/base_scan")[0]) == 2
    junk = tmp_path / "junk.bag"
    junk.write_bytes(b"#ROSBAG V2.0\nnonsense")
    with pytest.raises(BagError, match="junk.bag: not a readable ROS bag"):
        read_bag(junk)
    with pytest.raises(BagError, match="no such bag"):
        read_bag(tmp_path / "none.bag")
