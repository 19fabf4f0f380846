"""Contract of the localize service against a real Redis: laser.scan in; localize.belief and localize.beams
out with stamps; GET /belief, GET /belief/grid, POST /reset; bad scans and malformed messages skipped."""

from __future__ import annotations

import io
import math
import time

import numpy as np
import pytest
from fastapi.testclient import TestClient

from services.localize.app import create_app
from services.localize.node import LocalizeSettings
from shared.messages import LaserScan, Pose
from shared.museum import EXHIBIT, WALL, load_museum, museum_path, static_segments
from shared.robot import DEFAULT_ROBOT
from tests.contract.probe import Probe, assert_stamped

MUSEUM = "carnegie"
POSE = (2.0, 7.5, 0.0)                       # the museum's home


def synthetic_scan(pose, museum=MUSEUM) -> np.ndarray:
    """Noise-free laser ranges at a pose, from the museum's laser-visible outlines (walls and exhibits)."""
    segs, kinds = static_segments(load_museum(museum_path(museum)))
    segs = segs[(kinds == WALL) | (kinds == EXHIBIT)]
    x, y, th = pose
    a = th + DEFAULT_ROBOT.laser.angles()
    dx, dy = np.cos(a)[:, None], np.sin(a)[:, None]
    ex, ey = (segs[:, 2] - segs[:, 0])[None, :], (segs[:, 3] - segs[:, 1])[None, :]
    wx, wy = (segs[:, 0] - x)[None, :], (segs[:, 1] - y)[None, :]
    den = dx * ey - dy * ex
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (wx * ey - wy * ex) / den
        u = (wx * dy - wy * dx) / den
    t = np.where((np.abs(den) > 1e-12) & (t > 0) & (u >= 0) & (u <= 1), t, np.inf)
    return np.minimum(t.min(axis=1), DEFAULT_ROBOT.laser.max_range).astype(np.float32)


def scan_msg(ranges, t, odom=(0.0, 0.0, 0.0)) -> LaserScan:
    spec = DEFAULT_ROBOT.laser
    step = math.pi / spec.beams_per_device
    return LaserScan(t=t, ranges=ranges, angle_min=-math.pi / 2 + step / 2, angle_increment=step,
                     range_min=spec.min_range, range_max=spec.max_range, odom=Pose(x=odom[0], y=odom[1], theta=odom[2]),
                     source="laser")


@pytest.fixture
def service(redis_url):
    settings = LocalizeSettings(onboard_redis=redis_url, offboard_redis=redis_url, museum=MUSEUM, resolution=0.2,
                                angular_resolution_deg=4.0)
    probe = Probe(redis_url)
    with TestClient(create_app(settings)) as client:
        yield client, probe
    probe.close()


def test_health_status_and_routes(service):
    client, _ = service
    assert client.get("/health").json()["status"] == "ok"
    st = client.get("/status").json()
    assert st["service"] == "localize" and st["filter"] == "distance" and "on_scan" in st["handlers"]
    # starts uniform (global localization), sampled: a search of a few thousand cells per scan
    assert st["states"] > 0 and 0 < st["active_states"] <= 2000 < st["states"] and st["global_search_scans"] == 20
    r = client.get("/belief")
    assert r.status_code == 404 and r.json()["error"] == "not_found"
    png = client.get("/belief/grid")
    assert png.status_code == 200 and png.headers["content-type"] == "image/png" and png.content[:4] == b"\x89PNG"
    npy = client.get("/belief/grid", params={"format": "npy"})
    grid = np.load(io.BytesIO(npy.content))
    assert grid.ndim == 2 and np.nansum(grid) == pytest.approx(1.0)
    assert client.get("/belief/grid", params={"format": "gif"}).status_code == 422


@pytest.mark.parametrize("body", [
    {}, {"mode": "teleport"}, {"mode": "pose"}, {"mode": "pose", "pose": [1.0, 2.0]},
    {"mode": "pose", "pose": ["a", 1, 2]}, {"mode": "global", "pose": [1, 2, 3]}, {"mode": "global", "x": 1},
    [], None,
])
def test_malformed_reset_bodies_get_422(service, body):
    client, _ = service
    r = client.post("/reset", json=body)
    assert r.status_code == 422 and r.json()["error"] == "invalid_input"


def test_reset_to_a_pose_outside_free_space_gets_422(service):
    client, _ = service
    for pose in ([100.0, 100.0, 0.0], [7.5, 4.4, 0.0]):       # off the map; inside the Diplodocus
        r = client.post("/reset", json={"mode": "pose", "pose": pose})
        assert r.status_code == 422 and r.json()["error"] == "invalid_input"
    r = client.post("/reset", content=b"{nope", headers={"content-type": "application/json"})
    assert r.status_code == 422


def test_reset_and_scans_produce_stamped_beliefs_and_beam_labels(service):
    client, probe = service
    since_b, since_l = probe.last_id("localize.belief"), probe.last_id("localize.beams")
    r = client.post("/reset", json={"mode": "pose", "pose": list(POSE)})
    assert r.status_code == 200 and r.json()["status"] == "reset"
    b = probe.wait_for("localize.belief", lambda m: m.status == "reset", since=since_b)
    assert_stamped(b, "localize")
    assert math.hypot(b.pose.x - POSE[0], b.pose.y - POSE[1]) < 0.2 and b.entropy == 0.0
    t0 = time.time()
    probe.publish("laser.scan", scan_msg(synthetic_scan(POSE), t0))
    b = probe.wait_for("localize.belief", lambda m: m.scan_seq >= 0, since=since_b)
    assert_stamped(b, "localize")
    assert b.t == pytest.approx(t0) and b.filter == "distance" and b.sensor == "laser"
    assert math.hypot(b.pose.x - POSE[0], b.pose.y - POSE[1]) < 0.1 and abs(b.pose.theta - POSE[2]) < 0.05
    assert b.cov.shape == (3, 3) and b.hypotheses.shape[1] == 4 and b.hypotheses[:, 3].sum() <= 1.0 + 1e-9
    labels = probe.wait_for("localize.beams", since=since_l)
    assert_stamped(labels, "localize")
    assert labels.labels.shape == (360,) and labels.used.shape == (360,) and labels.ranges.shape == (360,)
    assert labels.t == pytest.approx(t0) and labels.used.sum() > 300
    got = client.get("/belief").json()
    assert got["scan_seq"] == b.scan_seq and len(got["hypotheses"]) == b.hypotheses.shape[0]


def test_global_localization_over_the_bus(service):
    client, probe = service
    since = probe.last_id("localize.belief")
    assert client.post("/reset", json={"mode": "global"}).status_code == 200
    t0 = time.time()
    for k in range(3):
        probe.publish("laser.scan", scan_msg(synthetic_scan(POSE), t0 + 0.125 * k))
    b = probe.wait_for("localize.belief", lambda m: m.t >= t0 + 0.25 - 1e-6, since=since, timeout=30)
    assert math.hypot(b.pose.x - POSE[0], b.pose.y - POSE[1]) < 0.15


def _wait_status(client, pred, timeout=10.0) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        st = client.get("/status").json()
        if pred(st):
            return st
        time.sleep(0.05)
    raise AssertionError(f"status never matched: {st}")


def test_bad_scans_and_malformed_messages_are_skipped(service):
    client, probe = service
    since = probe.last_id("localize.belief")
    client.post("/reset", json={"mode": "pose", "pose": list(POSE)})
    t0 = time.time()
    good = synthetic_scan(POSE)
    nan = good.copy()
    nan[5] = np.nan
    negative = good.copy()
    negative[9] = -1.0
    probe.publish_raw("laser.scan", b"\xc1garbage")
    # one at a time: the handler takes only the newest of several waiting scans (resource flexibility)
    for k, bad in enumerate([nan, negative, good[:100]]):
        probe.publish("laser.scan", scan_msg(bad, t0 + 0.1 * k))
        _wait_status(client, lambda st, n=k + 1: st["rejected_scans"] >= n)
    probe.publish("laser.scan", scan_msg(good, t0 + 0.3))
    first = probe.wait_for("localize.belief", lambda m: m.scan_seq >= 0, since=since, timeout=15)
    assert first.t == pytest.approx(t0 + 0.3)
    # a good scan whose odometry jumped 5 m in 0.1 s: rejected, and the odometry re-synchronised
    probe.publish("laser.scan", scan_msg(good, t0 + 0.4, odom=(5.0, 0.0, 0.0)))
    _wait_status(client, lambda st: st["odometry_jumps"] == 1)
    probe.publish("laser.scan", scan_msg(good, t0 + 0.5, odom=(5.0, 0.0, 0.0)))
    last = probe.wait_for("localize.belief", lambda m: m.t >= t0 + 0.5 - 1e-6, since=since, timeout=15)
    assert math.hypot(last.pose.x - POSE[0], last.pose.y - POSE[1]) < 0.15
    beliefs = [m for _, m in probe.read("localize.belief", since) if m.scan_seq >= 0]
    assert [m.t for m in beliefs] == pytest.approx([t0 + 0.3, t0 + 0.5])
    assert all(np.isfinite(m.entropy) for m in beliefs)
    st = client.get("/status").json()
    assert st["rejected_scans"] == 4 and st["malformed"] >= 1
    assert client.get("/health").json()["status"] == "ok"
