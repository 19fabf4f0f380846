"""Contract of the base service against a real Redis: topics in and out, HTTP, watchdog, bumpers."""

import time

import numpy as np
import pytest
from fastapi.testclient import TestClient

from services.base.app import create_app
from services.base.node import BaseSettings
from shared.messages import EncoderTicks, RawBumpers, RawRangeFrame, VelocityCommand
from shared.robot import DEFAULT_ROBOT
from tests.contract.probe import Probe, assert_stamped


@pytest.fixture
def service(redis_url):
    settings = BaseSettings(onboard_redis=redis_url, offboard_redis=redis_url)
    probe = Probe(redis_url)
    with TestClient(create_app(settings)) as client:
        yield client, probe
    probe.close()


def test_health_status_and_errors(service):
    client, _ = service
    assert client.get("/health").json()["status"] == "ok"
    st = client.get("/status").json()
    assert st["service"] == "base" and "watchdog" in st["handlers"]
    r = client.get("/no/such/route")
    assert r.status_code == 404 and r.json()["error"] == "not_found"
    for body in [{"v": "fast"}, {"w": 0.1}, {"v": 0.1, "extra": 1}, [], None]:
        r = client.post("/cmd", json=body)
        assert r.status_code == 422 and r.json()["error"] == "invalid_input"
    r = client.post("/cmd", content=b"{not json", headers={"content-type": "application/json"})
    assert r.status_code == 422
    r = client.post("/cmd", json={"v": 2.0, "w": 0})
    assert r.status_code == 422 and "0.9" in r.json()["detail"]


def test_teleop_command_reaches_the_motors_and_watchdog_stops(service):
    client, probe = service
    since = probe.last_id("hw.motor")
    cmd_since = probe.last_id("base.cmd")
    assert client.post("/cmd", json={"v": 0.3, "w": 0.2}).status_code == 200
    cmd = probe.wait_for("base.cmd", since=cmd_since)
    assert isinstance(cmd, VelocityCommand) and cmd.source == "teleop" and cmd.v == 0.3
    t_sent = time.time()
    motor = probe.wait_for("hw.motor", lambda m: m.v == 0.3, since=since)
    assert_stamped(motor, "base")
    assert motor.w == pytest.approx(0.2)
    # no more commands: the base stops by itself after the watchdog's 0.5 s, not before
    stop = probe.wait_for("hw.motor", lambda m: m.v == 0.0 and m.w == 0.0, since=since, timeout=5)
    assert stop.t - motor.t >= 0.45
    assert stop.t - t_sent < 3.0
    assert client.get("/state").json()["stopped_by"] == "watchdog"


def test_commands_are_clamped_to_limits(service, redis_url):
    client, probe = service
    since = probe.last_id("hw.motor")
    probe.publish("base.cmd", VelocityCommand(t=time.time(), v=3.0, w=-8.0, source="test"))
    m = probe.wait_for("hw.motor", lambda m: m.v != 0.0, since=since)
    assert m.v == pytest.approx(DEFAULT_ROBOT.v_max) and m.w == pytest.approx(-DEFAULT_ROBOT.w_max)


def test_stale_command_is_ignored(service):
    client, probe = service
    since = probe.last_id("hw.motor")
    probe.publish("base.cmd", VelocityCommand(t=time.time() - 5.0, v=0.5, w=0.0, source="test"))
    probe.publish("base.cmd", VelocityCommand(t=time.time(), v=0.1, w=0.0, source="test"))
    m = probe.wait_for("hw.motor", lambda m: m.v != 0.0, since=since)
    assert m.v == pytest.approx(0.1)


def test_encoders_become_odometry(service):
    _, probe = service
    since = probe.last_id("odom")
    tpm = DEFAULT_ROBOT.encoders.ticks_per_m
    tpr = DEFAULT_ROBOT.encoders.ticks_per_rad
    t0 = time.time()
    # 1 m straight, then a quarter turn on the spot, then 0.5 m
    steps = [(0, 0), (int(1.0 * tpm), 0), (int(1.0 * tpm), int(np.pi / 2 * tpr)),
             (int(1.5 * tpm), int(np.pi / 2 * tpr))]
    for k, (a, b) in enumerate(steps):
        probe.publish("hw.encoders", EncoderTicks(t=t0 + k * 5.0, trans_ticks=a, rot_ticks=b, source="sim"))
    odom = probe.wait_for("odom", lambda m: abs(m.t - (t0 + 15.0)) < 1e-3, since=since)
    assert_stamped(odom, "base")
    assert odom.x == pytest.approx(1.0, abs=1e-3) and odom.y == pytest.approx(0.5, abs=1e-3)
    assert odom.theta == pytest.approx(np.pi / 2, abs=1e-3)
    # a jump no robot can make is rejected and does not move the estimate
    probe.publish("hw.encoders", EncoderTicks(t=t0 + 15.02, trans_ticks=int(50 * tpm), rot_ticks=0, source="sim"))
    probe.publish("hw.encoders", EncoderTicks(t=t0 + 15.04, trans_ticks=int(50 * tpm), rot_ticks=0, source="sim"))
    odom2 = probe.wait_for("odom", lambda m: abs(m.t - (t0 + 15.04)) < 1e-3, since=since)
    assert odom2.x == pytest.approx(1.0, abs=1e-3) and odom2.y == pytest.approx(0.5, abs=1e-3)


def test_sonar_and_ir_frames_become_scans(service):
    _, probe = service
    since = probe.last_id("sonar")
    ranges = np.linspace(0.2, 6.0, 24).astype(np.float32)
    probe.publish("hw.sonar", RawRangeFrame(t=time.time(), ranges=ranges, source="sim"))
    s = probe.wait_for("sonar", since=since)
    assert_stamped(s, "base")
    assert np.array_equal(s.ranges, ranges) and s.angles.shape == (24,)
    assert s.range_max == DEFAULT_ROBOT.sonar.max_range and s.cone == pytest.approx(DEFAULT_ROBOT.sonar.cone)
    # a wrong-length frame is logged and skipped; the node keeps running
    probe.publish("hw.sonar", RawRangeFrame(t=time.time(), ranges=np.ones(5, np.float32), source="sim"))
    probe.publish_raw("hw.sonar", b"\xc1garbage")
    probe.publish("hw.sonar", RawRangeFrame(t=time.time(), ranges=ranges * 0 + 1, source="sim"))
    s2 = probe.wait_for("sonar", lambda m: float(m.ranges[0]) == 1.0, since=since)
    assert s2.ranges.shape == (24,)
    since = probe.last_id("ir")
    probe.publish("hw.ir", RawRangeFrame(t=time.time(), ranges=np.full(24, 0.3, np.float32), source="sim"))
    ir = probe.wait_for("ir", since=since)
    assert ir.range_max == DEFAULT_ROBOT.infrared.max_range


def test_bumper_stops_and_refuses_forward(service):
    client, probe = service
    since = probe.last_id("hw.motor")
    probe.publish("base.cmd", VelocityCommand(t=time.time(), v=0.4, w=0.0, source="test"))
    probe.wait_for("hw.motor", lambda m: m.v == 0.4, since=since)
    pressed = np.zeros(DEFAULT_ROBOT.bumpers.count, dtype=bool)
    pressed[0] = True   # the front segment
    probe.publish("hw.bumpers", RawBumpers(t=time.time(), pressed=pressed, source="sim"))
    probe.wait_for("hw.motor", lambda m: m.v == 0.0, since=since)
    tac = probe.wait_for("tactile")
    assert bool(tac.pressed[0]) and tac.angles.shape == (DEFAULT_ROBOT.bumpers.count,)
    state = client.get("/state").json()
    assert state["stopped_by"] == "bumper" and state["bumpers"][0] is True


def test_pressed_front_still_lets_it_turn_and_a_flank_contact_lets_it_drive(service):
    client, probe = service
    pressed = np.zeros(DEFAULT_ROBOT.bumpers.count, dtype=bool)
    pressed[0] = True                                     # the front segment
    probe.publish("hw.bumpers", RawBumpers(t=time.time(), pressed=pressed, source="sim"))
    probe.wait_for("tactile", lambda m: bool(m.pressed[0]))
    time.sleep(BaseSettings().bumper_hold_s + 0.1)        # the stop after the bump is over
    since = probe.last_id("hw.motor")
    probe.publish("base.cmd", VelocityCommand(t=time.time(), v=0.3, w=0.5, source="test"))
    m = probe.wait_for("hw.motor", lambda m: m.w == 0.5, since=since)
    assert m.v == 0.0                                     # no translation into the contact, turning allowed
    flank = np.zeros(DEFAULT_ROBOT.bumpers.count, dtype=bool)
    flank[2] = True                                       # a visitor leaning on the left side
    probe.publish("hw.bumpers", RawBumpers(t=time.time(), pressed=flank, source="sim"))
    probe.wait_for("tactile", lambda m: bool(m.pressed[2]) and not bool(m.pressed[0]))
    time.sleep(BaseSettings().bumper_hold_s + 0.1)
    since = probe.last_id("hw.motor")
    probe.publish("base.cmd", VelocityCommand(t=time.time(), v=0.3, w=0.0, source="test"))
    probe.wait_for("hw.motor", lambda m: m.v == 0.3, since=since)
