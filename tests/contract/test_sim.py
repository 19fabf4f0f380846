"""Contract of the sim service against a real Redis: the hardware interface, ground truth and HTTP."""

import math
import time

import numpy as np
import pytest
from fastapi.testclient import TestClient

from shared.messages import EncoderTicks, MotorCommand, RawBumpers, RawLaserFrame, RawRangeFrame, Truth
from shared.museum import load_default_museum
from sim.app import create_app
from sim.node import SimSettings
from tests.contract.probe import Probe, assert_stamped


@pytest.fixture
def service(redis_url):
    probe = Probe(redis_url)
    settings = SimSettings(onboard_redis=redis_url, offboard_redis=redis_url, visitors=3, seed=4)
    with TestClient(create_app(settings)) as client:
        yield client, probe
    probe.close()


def test_hardware_topics_flow_with_stamps(service):
    client, probe = service
    assert client.get("/health").json()["status"] == "ok"
    front = probe.wait_for("hw.laser", lambda m: m.device == "front")
    rear = probe.wait_for("hw.laser", lambda m: m.device == "rear")
    for f in (front, rear):
        assert isinstance(f, RawLaserFrame) and f.ranges_mm.shape == (180,) and f.ranges_mm.dtype == np.uint16
        assert_stamped(f, "sim")
        assert f.max_range_mm == 10000 and f.step == pytest.approx(math.pi / 180)
    assert front.start_angle == pytest.approx(-math.pi / 2) and rear.start_angle == pytest.approx(math.pi / 2)
    enc = probe.wait_for("hw.encoders")
    assert isinstance(enc, EncoderTicks)
    sonar = probe.wait_for("hw.sonar")
    assert isinstance(sonar, RawRangeFrame) and sonar.ranges.shape == (24,)
    assert np.all((sonar.ranges >= 0.15) & (sonar.ranges <= 6.5))
    ir = probe.wait_for("hw.ir")
    assert ir.ranges.shape == (24,)
    bump = probe.wait_for("hw.bumpers")
    assert isinstance(bump, RawBumpers) and bump.pressed.shape == (8,)
    truth = probe.wait_for("sim.truth")
    assert isinstance(truth, Truth) and truth.visitors.shape == (3, 2) and len(truth.behaviours) == 3


def test_world_and_truth(service):
    client, _ = service
    world = client.get("/world").json()
    museum = load_default_museum()
    assert world["name"] == museum.name
    assert len(world["exhibits"]) == len(museum.exhibits) and len(world["glass_cases"]) == len(museum.glass_cases)
    truth = client.get("/truth").json()
    assert truth["pose"]["x"] == pytest.approx(museum.home[0], abs=0.05)
    assert truth["pose"]["y"] == pytest.approx(museum.home[1], abs=0.05)
    assert len(truth["visitors"]) == 3 and truth["contacts"] == []
    assert client.get("/").status_code == 200 and "<canvas" in client.get("/").text


def test_motor_commands_move_the_robot(service):
    client, probe = service
    x0 = client.get("/truth").json()["pose"]
    t_end = time.time() + 1.0
    while time.time() < t_end:    # the firmware takes set-points; keep sending as a driver would
        probe.publish("hw.motor", MotorCommand(t=time.time(), v=0.3, w=0.0, source="base"))
        time.sleep(0.05)
    x1 = client.get("/truth").json()["pose"]
    moved = math.hypot(x1["x"] - x0["x"], x1["y"] - x0["y"])
    assert 0.1 < moved < 0.45      # at most 0.3 m/s for 1 s, less the acceleration ramp
    probe.publish("hw.motor", MotorCommand(t=time.time(), v=0.0, w=0.0, source="base"))


def test_kidnap(service):
    client, _ = service
    museum = load_default_museum()
    ex = museum.exhibits[0].approach
    r = client.post("/kidnap", json={"x": ex[0], "y": ex[1], "theta": ex[2]})
    assert r.status_code == 200
    p = client.get("/truth").json()["pose"]
    assert p["x"] == pytest.approx(ex[0], abs=0.02) and p["y"] == pytest.approx(ex[1], abs=0.02)
    cx, cy = museum.exhibits[0].position
    r = client.post("/kidnap", json={"x": cx, "y": cy, "theta": 0})   # inside the exhibit
    assert r.status_code == 422 and r.json()["error"] == "invalid_input" and "overlap" in r.json()["detail"]
    for body in [{"x": "a", "y": 1}, {"x": float("nan"), "y": 1}, {"y": 1}, {"x": 1, "y": 2, "z": 3}]:
        r = client.post("/kidnap", content=__import__("json").dumps(body, allow_nan=True),
                        headers={"content-type": "application/json"})
        assert r.status_code == 422


def test_visitors_and_stools(service):
    client, _ = service
    r = client.post("/visitors", json={"count": 7, "mix": {"wander": 0.5, "block": 0.5}})
    assert r.status_code == 200
    t = client.get("/truth").json()
    assert len(t["visitors"]) == 7 and sorted(set(t["behaviours"])) == ["block", "wander"]
    for body in [{"count": -1}, {"count": 5, "mix": {"dance": 1.0}}, {"count": 5, "mix": {"wander": -1}},
                 {"count": 1000}, {"mix": {}}]:
        r = client.post("/visitors", json=body)
        assert r.status_code == 422 and r.json()["error"] == "invalid_input"
    museum = load_default_museum()
    stool = museum.stools[0]
    home = museum.home
    r = client.post("/stools/move", json={"id": stool.id, "x": home[0] + 1.0, "y": home[1]})
    assert r.status_code == 200
    t = client.get("/truth").json()
    assert any(math.hypot(x - home[0] - 1.0, y - home[1]) < 0.05 for x, y in t["stools"])
    r = client.post("/stools/move", json={"id": "nope", "x": 1, "y": 1})
    assert r.status_code == 404 and "stools are" in r.json()["detail"]


def test_malformed_motor_message_is_skipped(service):
    client, probe = service
    probe.publish_raw("hw.motor", b"\xc1\xc1")
    probe.publish("hw.motor", {"t": time.time(), "v": "fast", "w": 0})
    probe.wait_for("sim.truth")
    st = client.get("/status").json()
    assert st["malformed"] >= 2 and st["running"]
    assert client.get("/health").status_code == 200
