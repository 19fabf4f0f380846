"""ROS 1 bags as robot logs: sensor_msgs/LaserScan and nav_msgs/Odometry through the pure-Python `rosbags`.

Yields the records of the CARMEN reader (`shared.logs`): `ScanRecord` (ranges, beam angles in the robot frame,
angle_min + i * angle_increment turned by the laser's mounting, range_max, the header stamp, the odometry pose
at that stamp, interpolated from the odometry topic, and the mounting itself in `laser`: the scan frame's pose
in base_link from /tf_static, 0 without one) and `OdomRecord` (the pose with the quaternion's yaw, tv and rv
from the twist). A scan with NaN, infinite or negative readings, or whose geometry does not fit its readings,
is reported with the bag's name and the message's index and skipped. Records come in stamp order. No ROS
installation is needed.
"""

from __future__ import annotations

import bisect
import logging
import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from shared.geometry import normalize_angle
from shared.logs import LogProblem, OdomRecord, ScanRecord, scan_problem

log = logging.getLogger("rhino.logs")


class BagError(ValueError):
    """A bag that cannot be read as a robot log (missing topics, unreadable file)."""


def _stamp(header) -> float:
    return float(header.stamp.sec) + 1e-9 * float(header.stamp.nanosec)


def _yaw(q) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


class BagReader:
    """Iterate over the scans and odometry of a ROS 1 bag; malformed scans are reported and skipped."""

    def __init__(self, path: str | Path, scan_topic: str = "/scan", odom_topic: str = "/odom",
                 no_return_at: float | None = None) -> None:
        self.path = Path(path)
        self.scan_topic = scan_topic
        self.odom_topic = odom_topic
        self.no_return_at = no_return_at     # readings at or above this are "no return" (max range)
        self.problems: list[LogProblem] = []
        self.laser_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)   # the last scan's, from /tf_static
        self._static: dict[str, tuple[str, float, float, float]] = {}

    def _open(self):
        from rosbags.highlevel import AnyReader

        if not self.path.exists():
            raise BagError(f"{self.path}: no such bag")
        try:
            reader = AnyReader([self.path])
            reader.open()
        except Exception as e:  # rosbags raises its own hierarchy for unreadable files
            raise BagError(f"{self.path.name}: not a readable ROS bag ({type(e).__name__}: {e})") from None
        return reader

    def __iter__(self) -> Iterator[ScanRecord | OdomRecord]:
        reader = self._open()
        try:
            topics = {c.topic: c for c in reader.connections}
            for t in (self.scan_topic, self.odom_topic):
                if t not in topics:
                    raise BagError(f"{self.path.name}: expected a topic {t}, the bag has {sorted(topics)}")
            self._static = self._static_transforms(reader, topics)
            odom_t: list[float] = []
            odom_p: list[tuple[float, float, float]] = []
            odoms: list[OdomRecord] = []
            conns = [c for c in reader.connections if c.topic == self.odom_topic]
            for i, (conn, _, raw) in enumerate(reader.messages(connections=conns)):
                m = reader.deserialize(raw, conn.msgtype)
                p = m.pose.pose
                rec = OdomRecord(_stamp(m.header), float(p.position.x), float(p.position.y),
                                 float(normalize_angle(_yaw(p.orientation))), float(m.twist.twist.linear.x),
                                 float(m.twist.twist.angular.z), line=i)
                odoms.append(rec)
            odoms.sort(key=lambda r: r.t)
            odom_t = [r.t for r in odoms]
            odom_p = [(r.x, r.y, r.theta) for r in odoms]
            scans: list[ScanRecord] = []
            conns = [c for c in reader.connections if c.topic == self.scan_topic]
            for i, (conn, _, raw) in enumerate(reader.messages(connections=conns)):
                m = reader.deserialize(raw, conn.msgtype)
                rec = self._scan(m, i, odom_t, odom_p)
                if rec is not None:
                    scans.append(rec)
        finally:
            reader.close()
        scans.sort(key=lambda r: r.t)
        # merge the two streams by stamp, odometry first on ties (the pose that led to the scan)
        i = j = 0
        while i < len(odoms) or j < len(scans):
            if j >= len(scans) or (i < len(odoms) and odoms[i].t <= scans[j].t):
                yield odoms[i]
                i += 1
            else:
                yield scans[j]
                j += 1

    @staticmethod
    def _static_transforms(reader, topics: dict) -> dict[str, tuple[str, float, float, float]]:
        """/tf_static as child frame -> (parent, x, y, yaw)."""
        out: dict[str, tuple[str, float, float, float]] = {}
        if "/tf_static" not in topics:
            return out
        for conn, _, raw in reader.messages(connections=[topics["/tf_static"]]):
            for tr in reader.deserialize(raw, conn.msgtype).transforms:
                v = tr.transform.translation
                out[tr.child_frame_id.lstrip("/")] = (tr.header.frame_id.lstrip("/"), float(v.x), float(v.y),
                                                      _yaw(tr.transform.rotation))
        return out

    def _mount(self, frame: str) -> tuple[float, float, float]:
        """The scan frame's pose on the robot (base_link or base_footprint) from /tf_static; 0 if unknown."""
        x = y = th = 0.0
        seen = 0
        while frame in self._static and frame not in ("base_link", "base_footprint") and seen < 8:
            parent, dx, dy, dyaw = self._static[frame]
            c, s = math.cos(dyaw), math.sin(dyaw)
            x, y, th = dx + c * x - s * y, dy + s * x + c * y, th + dyaw
            frame, seen = parent, seen + 1
        if frame not in ("base_link", "base_footprint"):
            return (0.0, 0.0, 0.0)
        return (x, y, float(normalize_angle(th)))

    def _scan(self, m, index: int, odom_t: list[float], odom_p: list) -> ScanRecord | None:
        r = np.asarray(m.ranges, dtype=np.float32)
        where = f"{self.scan_topic}[{index}]"
        bad = scan_problem(r, float(m.angle_min), float(m.angle_increment), float(m.range_max))
        if bad:
            problem = LogProblem(self.path.name, index, f"{where}: {bad}")
            self.problems.append(problem)
            log.warning("%s (scan skipped)", problem)
            return None
        t = _stamp(m.header)
        mount = self._mount(str(m.header.frame_id).lstrip("/"))
        self.laser_offset = mount
        angles = float(m.angle_min) + float(m.angle_increment) * np.arange(r.size) + mount[2]
        rmax = float(m.range_max)
        if self.no_return_at is not None:
            r = np.where(r >= self.no_return_at, np.float32(rmax), r)
        return ScanRecord("laser", t, r, angles, rmax, _interpolate(odom_t, odom_p, t), line=index, laser=mount)


def _interpolate(ts: list[float], ps: list[tuple[float, float, float]], t: float) -> tuple[float, float, float]:
    if not ts:
        return (0.0, 0.0, 0.0)
    i = bisect.bisect_left(ts, t)
    if i <= 0:
        return ps[0]
    if i >= len(ts):
        return ps[-1]
    a, b = ps[i - 1], ps[i]
    f = 0.0 if ts[i] == ts[i - 1] else (t - ts[i - 1]) / (ts[i] - ts[i - 1])
    dth = float(normalize_angle(b[2] - a[2]))
    return (a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]), float(normalize_angle(a[2] + f * dth)))


def read_bag(path: str | Path, **kw) -> tuple[list[ScanRecord | OdomRecord], list[LogProblem]]:
    """Every scan and odometry record of a bag, and the problems found in it."""
    reader = BagReader(path, **kw)
    records = list(reader)
    return records, reader.problems
