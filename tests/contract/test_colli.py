"""Contract of the colli service against a real Redis: topics in and out, HTTP, stops, bad input."""

from __future__ import annotations

import io
import math
import time

import numpy as np
import pytest
from fastapi.testclient import TestClient
from PIL import Image

from services.colli.app import create_app
from services.colli.core import DwaParams
from services.colli.node import ColliSettings
from shared.messages import (
    Belief,
    BoundaryUpdate,
    ColliState,
    LaserScan,
    Odometry,
    PlanPath,
    Pose,
    RangeScan,
    VelocityCommand,
)
from shared.robot import DEFAULT_ROBOT
from tests.contract.probe import Probe, assert_stamped

START = Pose(x=10.0, y=8.5, theta=0.0)       # open floor of the Bonn hall


@pytest.fixture
def service(redis_url):
    settings = ColliSettings(onboard_redis=redis_url, offboard_redis=redis_url, map_resolution=0.1)
    probe = Probe(redis_url)
    with TestClient(create_app(settings)) as client:
        yield client, probe
    probe.close()


def feed(probe: Probe, v: float = 0.3, laser: bool = True, ranges: np.ndarray | None = None) -> float:
    """One fresh set of inputs: odometry, a laser scan, a belief and a path 3 m east."""
    now = time.time()
    lz = DEFAULT_ROBOT.laser
    probe.publish("odom", Odometry(t=now, x=START.x, y=START.y, theta=START.theta, v=v, w=0.0, source="base"))
    if laser:
        r = ranges if ranges is not None else np.full(lz.n_beams, lz.max_range, np.float32)
        probe.publish("laser.scan", LaserScan(t=now, ranges=r, angle_min=float(lz.angles()[0]),
                                              angle_increment=math.radians(1.0), range_min=0.05,
                                              range_max=lz.max_range, odom=START, source="laser"))
    probe.publish("localize.belief", Belief(t=now, pose=START, mean=START, cov=np.eye(3) * 1e-4, entropy=0.0,
                                            updated_cells=1, hypotheses=np.array([[START.x, START.y, 0.0, 1.0]]),
                                            source="localize"))
    pts = np.column_stack([np.linspace(START.x, START.x + 3, 10), np.full(10, START.y)])
    probe.publish("plan.path", PlanPath(t=now, state="ok", points=pts, goal=Pose(x=START.x + 3, y=START.y, theta=0),
                                        source="plan"))
    return now


def moving_state(probe: Probe, since: str, timeout: float = 8.0) -> ColliState:
    """Feed fresh inputs until a cycle decides on them (reason '')."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        feed(probe)
        try:
            return probe.wait_for("colli.state", lambda m: m.reason == "", since=since, timeout=0.3)
        except AssertionError:
            continue
    raise AssertionError("colli never decided on fresh inputs")


def test_health_status_and_errors(service):
    client, _ = service
    assert client.get("/health").json()["status"] == "ok"
    st = client.get("/status").json()
    assert st["service"] == "colli" and st["side"] == "onboard" and "cycle" in st["handlers"]
    assert st["mode"]["mode"] == "guide" and st["virtual_sensors"] == "cad"
    r = client.get("/no/such/route")
    assert r.status_code == 404 and r.json()["error"] == "not_found"
    bad = [{"mode": "fast"}, {}, {"mode": "guide", "extra": 1}, {"mode": "web", "v_max": "quick"}, [], None,
           {"mode": "web", "v_max": 0.8}, {"mode": "guide", "v_max": 1.5}, {"mode": "stop", "v_max": 0.3},
           {"mode": "guide", "virtual_sensors": "maybe"}]
    for body in bad:
        r = client.post("/mode", json=body)
        assert r.status_code == 422 and r.json()["error"] == "invalid_input", body
    r = client.post("/mode", content=b"{not json", headers={"content-type": "application/json"})
    assert r.status_code == 422
    for q in ("n_v=1", "n_w=1000", "scale=0", "n_v=x"):
        r = client.get(f"/velocity-space?{q}")
        assert r.status_code == 422 and r.json()["error"] == "invalid_input", q
    assert client.get("/mode").json()["mode"] == "guide"


def test_without_inputs_it_stands_still_and_says_why(service):
    client, probe = service
    since = probe.last_id("base.cmd")
    cmds = [probe.wait_for("base.cmd", since=since)]
    cmds.append(probe.wait_for("base.cmd", since=probe.last_id("base.cmd")))
    assert all(c.v == 0.0 and c.w == 0.0 for c in cmds)
    assert_stamped(cmds[-1], "colli")
    state = probe.wait_for("colli.state")
    assert state.reason.startswith("no ")
    assert client.get("/state").json()["reason"].startswith("no ")


def test_inputs_in_commands_and_state_out(service):
    client, probe = service
    since_cmd = probe.last_id("base.cmd")
    state = moving_state(probe, probe.last_id("colli.state"))
    assert_stamped(state, "colli")
    lo, hi, wlo, whi = state.window
    assert (lo, hi) == pytest.approx((0.3 - 0.175, 0.3 + 0.175))
    assert lo <= state.v <= hi and wlo <= state.w <= whi and state.v > 0.3
    assert state.score.shape == (len(state.v_grid), len(state.w_grid))
    assert state.window_score.shape == (len(state.window_v), len(state.window_w))
    assert state.target is not None and state.target.x > 1.0 and state.mode == "guide"
    cmd = probe.wait_for("base.cmd", lambda m: m.v > 0.0, since=since_cmd)
    assert isinstance(cmd, VelocityCommand)
    assert_stamped(cmd, "colli")
    js = client.get("/state").json()
    assert set(js) >= {"v", "w", "window", "v_grid", "w_grid", "score", "reason", "obstacles"}
    r = client.get("/velocity-space?n_v=20&n_w=30&scale=4")
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    img = Image.open(io.BytesIO(r.content))
    assert img.size == (30 * 4, 20 * 4)


def test_obstacle_ahead_rules_out_driving_on(service):
    _, probe = service
    lz = DEFAULT_ROBOT.laser
    ranges = np.full(lz.n_beams, lz.max_range, np.float32)
    a = lz.angles()
    ranges[np.abs(a) < 0.6] = 0.6 / np.cos(a[np.abs(a) < 0.6])       # a wall 0.6 m ahead
    since = probe.last_id("colli.state")
    deadline = time.monotonic() + 3.0
    while time.monotonic() < deadline:
        feed(probe, v=0.3, ranges=ranges)
        st = probe.read("colli.state", since)
        fresh = [m for _, m in st if m.reason in ("", "no admissible velocity: braking")
                 and (m.obstacle_kind == 0).any()]
        if fresh:
            m = fresh[-1]
            straight = int(np.argmin(np.abs(m.w_grid)))
            fast = m.v_grid >= 0.45
            assert np.isnan(m.score[fast, straight]).all()      # fast straight on: ruled out
            assert DwaParams().braking_need(m.v, m.w) <= m.clearance + 1e-9   # what it chose, it can stop on
            # the map explains no wall there: an unexpected obstacle, so it also slows down (§5.3)
            assert m.people_dist == pytest.approx(0.6 - DEFAULT_ROBOT.radius, abs=0.02) and m.v_limit < 0.5
            return
        time.sleep(0.1)
    raise AssertionError("no decision with the wall in view")


def test_stale_inputs_stop_under_control(service):
    _, probe = service
    moving_state(probe, probe.last_id("colli.state"))
    since = probe.last_id("colli.state")
    stale = probe.wait_for("colli.state", lambda m: m.reason.startswith("stale"), since=since, timeout=3.0)
    assert stale.v <= 0.3 + 0.175
    stopped = probe.wait_for("colli.state", lambda m: m.reason.startswith("stale") and m.v == 0.0, since=since,
                             timeout=3.0)
    assert stopped.w == 0.0


def test_mode_changes_reach_the_state(service):
    client, probe = service
    r = client.post("/mode", json={"mode": "web", "v_max": 0.35})
    assert r.status_code == 200 and r.json()["mode"] == "web" and r.json()["v_max"] == 0.35
    state = moving_state(probe, probe.last_id("colli.state"))
    assert state.mode == "web" and state.v_limit == pytest.approx(0.35)
    r = client.post("/mode", json={"mode": "guide", "virtual_sensors": False})
    assert r.status_code == 200 and r.json()["virtual_sensors"] is False
    state = moving_state(probe, probe.last_id("colli.state"))
    assert state.virtual_sensors is False and state.virtual_ranges.size == 0
    since = probe.last_id("colli.state")
    assert client.post("/mode", json={"mode": "stop"}).status_code == 200
    feed(probe)
    assert probe.wait_for("colli.state", lambda m: m.reason == "mode stop", since=since).v <= 0.3


def test_malformed_messages_are_skipped(service):
    client, probe = service
    probe.publish_raw("laser.scan", b"\xc1garbage")
    probe.publish_raw("localize.belief", b"\x00")
    now = time.time()
    probe.publish("sonar", RangeScan(t=now, ranges=np.ones(5, np.float32), angles=np.ones(3, np.float32),
                                     range_min=0.1, range_max=6.5, source="base"))
    probe.publish("localize.belief", Belief(t=now, pose=START, mean=START, cov=np.eye(3), entropy=0.0,
                                            updated_cells=1, hypotheses=np.ones((2, 3)), source="localize"))
    # wait for the two rejections before feeding good inputs: a newer belief would supersede the bad one
    # (colli reads only the latest belief), and then nothing would have been rejected
    deadline = time.monotonic() + 8.0
    while client.get("/status").json()["rejected_messages"] < 2 and time.monotonic() < deadline:
        time.sleep(0.05)
    moving_state(probe, probe.last_id("colli.state"))
    st = client.get("/status").json()
    assert st["rejected_messages"] >= 2 and st["malformed"] >= 2
    assert client.get("/health").json()["status"] == "ok"


def test_a_drawn_boundary_reaches_the_virtual_boundary_sensor(service):
    client, probe = service
    # a fence 1.5 m east of the robot, as the map service publishes it after PUT /boundary
    fence = np.array([[5.0, 5.0], [START.x + 1.5, 5.0], [START.x + 1.5, 12.0], [5.0, 12.0]])
    probe.publish("map.boundary", BoundaryUpdate(t=time.time(), polygon=fence, source="map"))
    deadline = time.monotonic() + 8.0
    while client.get("/status").json().get("boundary") != "drawn" and time.monotonic() < deadline:
        time.sleep(0.1)
    assert client.get("/status").json()["boundary"] == "drawn"
    s = moving_state(probe, probe.last_id("colli.state"))
    ahead = int(np.argmin(np.abs(s.virtual_angles)))
    assert 1.2 < s.virtual_boundary[ahead] < 1.6          # the fence, 1.5 m ahead of the centre
