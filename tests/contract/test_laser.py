"""Contract of the laser service against a real Redis: two raw frames in, one stamped 360° scan out."""

import math
import time

import numpy as np
import pytest
from fastapi.testclient import TestClient

from services.laser.app import create_app
from services.laser.node import LaserSettings
from shared.messages import LaserScan, Odometry, RawLaserFrame
from shared.robot import DEFAULT_ROBOT
from tests.contract.probe import Probe, assert_stamped

STEP = math.pi / 180


@pytest.fixture
def service(redis_url):
    probe = Probe(redis_url)
    with TestClient(create_app(LaserSettings(onboard_redis=redis_url, offboard_redis=redis_url))) as client:
        yield client, probe
    probe.close()


def frame(device: str, t: float, mm: np.ndarray) -> RawLaserFrame:
    start = -math.pi / 2 if device == "front" else math.pi / 2
    return RawLaserFrame(t=t, device=device, ranges_mm=mm.astype(np.uint16), start_angle=start, step=STEP,
                         max_range_mm=10000, source="sim")


def test_no_scan_yet_is_404_json(service):
    client, _ = service
    r = client.get("/scan/latest")
    assert r.status_code == 404 and r.json()["error"] == "not_found"
    assert client.get("/health").json()["status"] == "ok"


def test_frames_merge_into_one_scan_with_odometry(service):
    client, probe = service
    t0 = time.time()
    probe.publish("odom", Odometry(t=t0 - 0.1, x=1.0, y=0.0, theta=0.0, v=1.0, w=0.0, source="base"))
    probe.publish("odom", Odometry(t=t0 + 0.1, x=1.2, y=0.0, theta=0.2, v=1.0, w=1.0, source="base"))
    front = np.arange(180) * 10 + 500
    rear = np.full(180, 10000)          # nothing behind: max range
    rear[7] = 12000                     # beyond the device's max: still reads exactly max range
    since = probe.last_id("laser.scan")
    time.sleep(0.2)                     # odometry arrives first, as it does on the robot
    probe.publish("hw.laser", frame("front", t0, front))
    probe.publish("hw.laser", frame("rear", t0, rear))
    scan = probe.wait_for("laser.scan", since=since)
    assert isinstance(scan, LaserScan)
    assert_stamped(scan, "laser")
    assert scan.t == t0 and scan.ranges.shape == (360,) and scan.ranges.dtype == np.float32
    assert np.allclose(scan.ranges[:180], front / 1000.0)
    assert np.all(scan.ranges[180:] == np.float32(10.0)) and scan.range_max == 10.0
    assert scan.angle_min == pytest.approx(DEFAULT_ROBOT.laser.angles()[0])
    assert scan.angle_increment == pytest.approx(STEP)
    # odometry interpolated to the scan's own time
    assert scan.odom.x == pytest.approx(1.1, abs=1e-6) and scan.odom.theta == pytest.approx(0.1, abs=1e-6)
    body = client.get("/scan/latest").json()
    assert len(body["ranges"]) == 360 and body["t"] == t0


def test_bad_frames_are_skipped_and_node_keeps_running(service):
    client, probe = service
    since = probe.last_id("laser.scan")
    t0 = time.time()
    probe.publish("hw.laser", frame("front", t0, np.ones(90) * 1000))      # wrong length
    probe.publish_raw("hw.laser", b"\xc1 not a frame")
    probe.publish("hw.laser", {"t": t0, "device": "side", "ranges_mm": np.ones(180, np.uint16),
                               "start_angle": 0.0, "step": STEP, "max_range_mm": 10000})   # schema rejects
    probe.publish("hw.laser", frame("front", t0 + 1, np.full(180, 2000)))
    probe.publish("hw.laser", frame("rear", t0 + 1, np.full(180, 3000)))
    scan = probe.wait_for("laser.scan", since=since)
    assert scan.t == t0 + 1 and float(scan.ranges[0]) == pytest.approx(2.0)
    st = client.get("/status").json()
    assert st["rejected_frames"] == 1 and st["malformed"] >= 2


def test_unpaired_frames_do_not_make_scans(service):
    client, probe = service
    since = probe.last_id("laser.scan")
    t0 = time.time()
    probe.publish("hw.laser", frame("front", t0, np.full(180, 2000)))
    probe.publish("hw.laser", frame("rear", t0 + 0.5, np.full(180, 2000)))   # a different instant
    probe.publish("hw.laser", frame("front", t0 + 0.5, np.full(180, 2500)))
    scan = probe.wait_for("laser.scan", since=since)
    assert scan.t == t0 + 0.5 and float(scan.ranges[0]) == pytest.approx(2.5)
    assert client.get("/status").json()["unpaired_frames"] == 1
