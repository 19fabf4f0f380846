"""The bus as MCAP and as a live Foxglove bridge, in the lockstep simulator with every real node: a recording
of 30 simulated seconds read back with the `mcap` reader (every channel with its schema, timestamps monotonic
per channel, the scan's ranges what the bus carried), the same file through read_records, a spec-written
WebSocket client receiving the live scan, and ROS 2 bags (sqlite3 and MCAP storage) through read_records."""

from __future__ import annotations

import asyncio
import math
import time

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from compose.lockstep import Lockstep
from services.recorder.node import CHANNELS, RecorderNode, RecorderSettings
from shared.bus import START
from shared.logs import OdomRecord, ScanRecord, TruthRecord, read_records
from tests.integration.foxglove_ws_client import LiveClient

SECONDS = 30.0


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """30 simulated seconds recorded to MCAP while a live client watches the scan."""
    path = tmp_path_factory.mktemp("rec") / "run.mcap"

    async def run():
        ls = Lockstep.from_deployment(overrides={"seed": 3, "visitors": 6})
        rec = RecorderNode(ls.bus, ls.clock, RecorderSettings(live=True, live_port=0))
        ls.nodes.append(rec)
        await ls.start()
        client = LiveClient(f"ws://127.0.0.1:{rec.server.port}", "/laser/scan").start()
        assert client.subscribed.wait(10), client.error
        deadline = time.monotonic() + 10
        while "/laser/scan" not in rec.live.subscribed and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
        rec.start_recording(path)
        while ls.clock.now() < SECONDS:        # leave the client's thread time to read between chunks
            await ls.run_for(0.5)
            await asyncio.sleep(0.01)
        info = rec.stop_recording()
        time.sleep(0.5)
        client.stop()
        scans = [e.msg for e in await ls.bus.read({"laser.scan": START}, count=100_000) if e.ok]
        await ls.stop()
        return info, scans, client

    info, scans, client = asyncio.run(run())
    return path, info, scans, client


def _messages(path):
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        out = [(ch.topic, summary.schemas[ch.schema_id].name, msg.log_time, proto)
               for _, ch, msg, proto in reader.iter_decoded_messages()]
    return summary, out


def test_every_channel_present_with_its_schema_and_monotonic_stamps(recorded):
    path, info, _, _ = recorded
    summary, msgs = _messages(path)
    topics = {ch.topic: summary.schemas[ch.schema_id] for ch in summary.channels.values()}
    expected = {"/laser/scan", "/sonar", "/odom", "/tf/odom", "/tf/map", "/tf_static", "/localize/pose",
                "/localize/hypotheses", "/localize/uncertainty", "/map/integrated", "/map/cad", "/museum", "/plan/path",
                "/sim/truth/pose", "/sim/visitors"}
    assert expected <= set(topics), expected - set(topics)
    for topic, schema in topics.items():
        assert schema.name == f"foxglove.{CHANNELS[topic]}" and schema.encoding == "protobuf", topic
    last: dict[str, int] = {}
    for topic, _, log_time, _ in msgs:
        assert log_time >= last.get(topic, 0), topic
        last[topic] = log_time
    assert info["messages"] == len(msgs)
    assert max(last.values()) <= SECONDS * 1e9 + 1


def test_scan_ranges_are_what_the_bus_carried(recorded):
    path, _, scans, _ = recorded
    _, msgs = _messages(path)
    got = {log_time: np.asarray(p.ranges) for topic, _, log_time, p in msgs if topic == "/laser/scan"}
    bus = {round(s.t * 1e9): s for s in scans if s.t <= SECONDS}
    assert len(got) >= 0.9 * 8 * SECONDS and set(got) <= set(bus)
    for t, ranges in got.items():
        np.testing.assert_allclose(ranges, bus[t].ranges.astype(np.float64), rtol=0, atol=1e-6)
    first = next(p for topic, _, _, p in msgs if topic == "/laser/scan")
    assert math.isclose(first.start_angle, scans[0].angle_min, abs_tol=1e-9)
    assert math.isclose(first.end_angle, scans[0].angle_min + 359 * scans[0].angle_increment, abs_tol=1e-9)


def test_a_recording_is_a_robot_log(recorded):
    path, _, scans, _ = recorded
    records, problems = read_records(path)
    assert problems == []
    got = [r for r in records if isinstance(r, ScanRecord)]
    odom = [r for r in records if isinstance(r, OdomRecord)]
    truth = [r for r in records if isinstance(r, TruthRecord)]
    assert len(got) >= 0.9 * 8 * SECONDS and len(odom) > len(got) and len(truth) > 0
    by_t = {round(s.t, 6): s for s in scans}
    for r in got[:50]:
        s = by_t[round(r.t, 6)]
        np.testing.assert_allclose(r.ranges, s.ranges, atol=1e-6)
        assert r.range_max == pytest.approx(s.range_max)
        # the interpolated odometry at the scan's stamp is the pose the laser service stamped it with
        assert abs(r.odom[0] - s.odom.x) < 0.02 and abs(r.odom[1] - s.odom.y) < 0.02
    assert all(a.t <= b.t for a, b in zip(records, records[1:], strict=False))


def test_live_client_receives_the_scan(recorded):
    _, _, scans, client = recorded
    assert client.error is None
    assert client.advertised["/laser/scan"]["schemaName"] == "foxglove.LaserScan"
    assert set(client.advertised) == set(CHANNELS)
    assert len(client.received) >= 0.5 * 8 * SECONDS      # decimated to 8 Hz at most, all of it here
    bus = {round(s.t * 1e9): s for s in scans}
    for log_time, msg, _ in client.received[:20]:
        np.testing.assert_allclose(np.asarray(msg.ranges), bus[log_time].ranges, atol=1e-6)


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_ros2_bag_round_trips_through_read_records(tmp_path, storage):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    LaserScan = store.types["sensor_msgs/msg/LaserScan"]
    Odometry = store.types["nav_msgs/msg/Odometry"]
    H, T = store.types["std_msgs/msg/Header"], store.types["builtin_interfaces/msg/Time"]
    g = store.types["geometry_msgs/msg/" + "PoseWithCovariance"]
    P, Pt, Q = (store.types["geometry_msgs/msg/" + n] for n in ("Pose", "Point", "Quaternion"))
    Tw, TwC, V3 = (store.types["geometry_msgs/msg/" + n] for n in ("Twist", "TwistWithCovariance", "Vector3"))
    rng = np.random.default_rng(5)
    bag = tmp_path / f"bag_{storage}"
    plugin = StoragePlugin.SQLITE3 if storage == "sqlite3" else StoragePlugin.MCAP
    truth = []
    with Writer(bag, version=8, storage_plugin=plugin) as w:
        cs = w.add_connection("/scan", LaserScan.__msgtype__, typestore=store)
        co = w.add_connection("/odom", Odometry.__msgtype__, typestore=store)
        for i in range(20):
            t = 100.0 + 0.1 * i
            stamp = T(sec=int(t), nanosec=int(round((t - int(t)) * 1e9)))
            th = 0.05 * i
            od = Odometry(header=H(stamp=stamp, frame_id="odom"), child_frame_id="base_link",
                          pose=g(pose=P(position=Pt(x=0.1 * i, y=0.0, z=0.0),
                                        orientation=Q(x=0.0, y=0.0, z=math.sin(th / 2), w=math.cos(th / 2))),
                                 covariance=np.zeros(36)),
                          twist=TwC(twist=Tw(linear=V3(x=1.0, y=0.0, z=0.0), angular=V3(x=0.0, y=0.0, z=0.5)),
                                    covariance=np.zeros(36)))
            w.write(co, int(t * 1e9), store.serialize_cdr(od, Odometry.__msgtype__))
            ranges = rng.uniform(0.5, 8.0, 181).astype(np.float32)
            sc = LaserScan(header=H(stamp=stamp, frame_id="laser"), angle_min=-math.pi / 2,
                           angle_max=math.pi / 2, angle_increment=math.pi / 180, time_increment=0.0, scan_time=0.1,
                           range_min=0.05, range_max=8.0, ranges=ranges, intensities=np.zeros(0, np.float32))
            w.write(cs, int(t * 1e9) + 1, store.serialize_cdr(sc, LaserScan.__msgtype__))
            truth.append((t, ranges, (0.1 * i, 0.0, th)))
    for path in (bag, next(bag.glob("*.db3" if storage == "sqlite3" else "*.mcap"))):
        records, problems = read_records(path, beam_angles="spread")
        assert problems == []
        scans = [r for r in records if isinstance(r, ScanRecord)]
        odoms = [r for r in records if isinstance(r, OdomRecord)]
        assert len(scans) == 20 and len(odoms) == 20
        for r, (t, ranges, pose) in zip(scans, truth, strict=True):
            assert r.t == pytest.approx(t, abs=1e-9)
            np.testing.assert_array_equal(r.ranges, ranges)
            assert r.angles[0] == pytest.approx(-math.pi / 2) and r.range_max == pytest.approx(8.0)
            np.testing.assert_allclose(r.odom, pose, atol=1e-9)
        assert odoms[3].v == pytest.approx(1.0) and odoms[3].w == pytest.approx(0.5)


def test_bare_ros2_mcap_and_bad_files(tmp_path):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    from shared.bags import BagError

    store = get_typestore(Stores.ROS2_HUMBLE)
    bag = tmp_path / "bag"
    with Writer(bag, version=8, storage_plugin=StoragePlugin.MCAP) as w:
        w.add_connection("/chatter", "std_msgs/msg/String", typestore=store)
    bare = tmp_path / "bare.mcap"
    bare.write_bytes(next(bag.glob("*.mcap")).read_bytes())
    with pytest.raises(BagError, match="no laser scan channel"):
        read_records(bare)
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    with pytest.raises(BagError, match="not a readable MCAP log"):
        read_records(junk)
    db3 = tmp_path / "lonely.db3"
    db3.write_bytes(b"")
    with pytest.raises(ValueError, match="metadata.yaml"):
        read_records(db3)
    with pytest.raises(FileNotFoundError, match="not a ROS 2 bag"):
        read_records(tmp_path)
