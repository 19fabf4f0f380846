"""MCAP files as robot logs: Foxglove's well-known schemas (protobuf, as `rhino record` writes them) and ROS 2
messages (CDR, a bare .mcap without its rosbag2 metadata.yaml).

Yields the records of the CARMEN reader (`shared.logs`): a `ScanRecord` per laser scan (foxglove.LaserScan or
sensor_msgs/msg/LaserScan) with the odometry pose at its stamp interpolated from the odometry topic
(foxglove.PoseInFrame or nav_msgs/msg/Odometry), an `OdomRecord` per odometry message and, for recordings of
the simulator, a `TruthRecord` per true pose. Records come in stamp order; malformed scans are reported with
the file's name and the message's index and skipped.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from shared.bags import BagError, _interpolate, _yaw
from shared.geometry import normalize_angle
from shared.logs import LogProblem, OdomRecord, ScanRecord, TruthRecord, scan_problem

FOXGLOVE_SCAN, FOXGLOVE_POSE = "foxglove.LaserScan", "foxglove.PoseInFrame"
ROS_SCAN, ROS_ODOM = "sensor_msgs/msg/LaserScan", "nav_msgs/msg/Odometry"


def _stamp_pb(ts) -> float:
    return float(ts.seconds) + 1e-9 * float(ts.nanos)


def _stamp_ros(header) -> float:
    return float(header.stamp.sec) + 1e-9 * float(header.stamp.nanosec)


class McapLogReader:
    """The scans and odometry of an MCAP file; `scan_topic`/`odom_topic` None: the first channel of each kind."""

    def __init__(self, path: str | Path, scan_topic: str | None = None, odom_topic: str | None = None,
                 truth_topic: str = "/sim/truth/pose", no_return_at: float | None = None) -> None:
        self.path = Path(path)
        self.scan_topic = scan_topic
        self.odom_topic = odom_topic
        self.truth_topic = truth_topic
        self.no_return_at = no_return_at
        self.problems: list[LogProblem] = []

    def _problem(self, index: int, text: str) -> None:
        self.problems.append(LogProblem(self.path.name, index, text))

    def read(self) -> list[ScanRecord | OdomRecord | TruthRecord]:
        from mcap.exceptions import McapError
        from mcap.reader import make_reader

        if not self.path.is_file():
            raise BagError(f"{self.path}: no such MCAP file")
        try:
            with open(self.path, "rb") as f:
                return self._read(make_reader(f))
        except (McapError, EOFError, ValueError, KeyError) as e:
            raise BagError(f"{self.path.name}: not a readable MCAP log ({type(e).__name__}: {e})") from None

    def _read(self, reader) -> list[ScanRecord | OdomRecord | TruthRecord]:
        summary = reader.get_summary()
        if summary is None:
            raise BagError(f"{self.path.name}: the MCAP file has no summary (was the recording finished?)")
        kinds: dict[int, tuple[str, str]] = {}
        self.metadata: dict[str, dict[str, str]] = {}
        for cid, ch in summary.channels.items():
            schema = summary.schemas.get(ch.schema_id)
            kinds[cid] = (ch.topic, schema.name if schema else "")
            self.metadata[ch.topic] = dict(ch.metadata)
        scan_t = self._pick(kinds, self.scan_topic, (FOXGLOVE_SCAN, ROS_SCAN), "laser scan")
        odom_t = self._pick(kinds, self.odom_topic, (FOXGLOVE_POSE, ROS_ODOM), "odometry",
                            prefer=("/odom",))
        wanted = {scan_t, odom_t, self.truth_topic}
        decode = _Decoder()
        raw_scans, odoms, truths = [], [], []
        for i, (schema, channel, message) in enumerate(reader.iter_messages(topics=sorted(wanted))):
            try:
                msg = decode(schema, message.data)
            except Exception as e:  # noqa: BLE001 - a corrupt message is reported and skipped, whatever broke
                self._problem(i, f"{channel.topic}: undecodable message ({type(e).__name__}: {e})")
                continue
            if channel.topic == odom_t:
                odoms.append(self._odom(schema.name, msg, i))
            elif channel.topic == scan_t:
                raw_scans.append((schema.name, msg, i))
            elif schema.name == FOXGLOVE_POSE:
                p = msg.pose
                truths.append(TruthRecord(_stamp_pb(msg.timestamp), (p.position.x, p.position.y, _yaw(p.orientation)),
                                          line=i))
        odoms.sort(key=lambda r: r.t)
        ts, ps = [r.t for r in odoms], [(r.x, r.y, r.theta) for r in odoms]
        meta = self.metadata.get(scan_t, {})
        self.range_max = float(meta["range_max"]) if "range_max" in meta else None
        scans = [s for s in (self._scan(k, m, i, ts, ps) for k, m, i in raw_scans) if s is not None]
        out = sorted(odoms + truths + scans, key=lambda r: (r.t, 0 if isinstance(r, OdomRecord) else 1))
        return out

    def _pick(self, kinds: dict, topic: str | None, schemas: tuple[str, ...], what: str,
              prefer: tuple[str, ...] = ()) -> str:
        found = [(t, s) for t, s in kinds.values() if s in schemas and t != self.truth_topic]
        if topic is not None:
            if not any(t == topic for t, _ in found):
                raise BagError(f"{self.path.name}: no {what} channel {topic}; it has {sorted(t for t, _ in found)}")
            return topic
        if not found:
            raise BagError(f"{self.path.name}: no {what} channel ({' or '.join(schemas)}); "
                           f"it has {sorted({t for t, _ in kinds.values()})}")
        for t, _ in found:
            if t in prefer:
                return t
        return sorted(found)[0][0]

    def _odom(self, kind: str, m, index: int) -> OdomRecord:
        if kind == FOXGLOVE_POSE:
            p = m.pose
            return OdomRecord(_stamp_pb(m.timestamp), p.position.x, p.position.y,
                              float(normalize_angle(_yaw(p.orientation))), line=index)
        p = m.pose.pose
        return OdomRecord(_stamp_ros(m.header), float(p.position.x), float(p.position.y),
                          float(normalize_angle(_yaw(p.orientation))), float(m.twist.twist.linear.x),
                          float(m.twist.twist.angular.z), line=index)

    def _scan(self, kind: str, m, index: int, ts: list[float], ps: list) -> ScanRecord | None:
        r = np.asarray(m.ranges, dtype=np.float32)
        if kind == FOXGLOVE_SCAN:
            t = _stamp_pb(m.timestamp)
            n = r.size
            step = (m.end_angle - m.start_angle) / (n - 1) if n > 1 else 0.0
            start = float(m.start_angle)
            rmax = self.range_max if self.range_max is not None else (float(np.nanmax(r)) if n else 0.0)
        else:
            t = _stamp_ros(m.header)
            start, step, rmax = float(m.angle_min), float(m.angle_increment), float(m.range_max)
        bad = scan_problem(r, start, step, rmax)
        if bad:
            self._problem(index, f"scan {index}: {bad}")
            return None
        if self.no_return_at is not None:
            r = np.where(r >= self.no_return_at, np.float32(rmax), r)
        angles = start + step * np.arange(r.size)
        return ScanRecord("laser", t, r, angles, rmax, _interpolate(ts, ps, t), line=index)


class _Decoder:
    """Decodes one message by its schema's encoding: protobuf (from the file's descriptor) or ROS 2 CDR."""

    def __init__(self) -> None:
        from mcap_protobuf.decoder import DecoderFactory

        self.protobuf = DecoderFactory()
        self.cache: dict[int, object] = {}
        self._typestore = None

    def __call__(self, schema, data: bytes):
        fn = self.cache.get(schema.id)
        if fn is None:
            fn = self.cache[schema.id] = self._make(schema)
        return fn(data)

    def _make(self, schema):
        if schema.encoding == "protobuf":
            return self.protobuf.decoder_for("protobuf", schema)
        if schema.encoding == "ros2msg":
            store = self._store()
            name = schema.name
            return lambda data: store.deserialize_cdr(data, name)
        raise ValueError(f"schema {schema.name} has encoding {schema.encoding!r} (protobuf or ros2msg expected)")

    def _store(self):
        if self._typestore is None:
            from rosbags.typesys import Stores, get_typestore

            self._typestore = get_typestore(Stores.ROS2_HUMBLE)
        return self._typestore


def read_mcap(path: str | Path, **kw) -> tuple[list[ScanRecord | OdomRecord | TruthRecord], list[LogProblem]]:
    """Every scan, odometry and true-pose record of an MCAP file, and the problems found in it."""
    reader = McapLogReader(path, **kw)
    records = reader.read()
    return records, reader.problems
