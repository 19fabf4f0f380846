"""Contract of the simulated on-board interface (sim.hmi) against a real Redis: buttons, speaker, head."""

import math
import time

import pytest
from fastapi.testclient import TestClient

from shared.hmi import HEAD_LIMITS
from shared.messages import PanTiltCommand, SpeakerCommand
from sim.app import create_app
from sim.node import SimSettings
from tests.contract.probe import Probe, assert_stamped


@pytest.fixture
def service(redis_url):
    probe = Probe(redis_url)
    settings = SimSettings(onboard_redis=redis_url, offboard_redis=redis_url, visitors=0, seed=4)
    with TestClient(create_app(settings)) as client:
        yield client, probe
    probe.close()


def test_buttons_speaker_and_head(service):
    client, probe = service
    r = client.post("/buttons/yellow")
    assert r.status_code == 200
    press = probe.wait_for("hw.buttons")
    assert_stamped(press, "sim")
    assert press.colour == "yellow"
    r = client.post("/buttons/orange")
    assert r.status_code == 422 and r.json()["field"] == "colour"
    # the head turns at its own speed to a clipped target, reported at a steady rate
    since = probe.last_id("hw.pantilt")
    probe.publish("hw.pantilt.cmd", PanTiltCommand(t=time.time(), pan=math.radians(200), tilt=0.1, source="test"))
    moving = probe.wait_for("hw.pantilt", lambda m: m.target_pan == pytest.approx(HEAD_LIMITS.pan_max), since=since)
    assert 0.0 <= moving.pan < HEAD_LIMITS.pan_max
    done = probe.wait_for("hw.pantilt", lambda m: m.pan == pytest.approx(HEAD_LIMITS.pan_max), since=since,
                          timeout=10)
    assert done.t - moving.t >= (HEAD_LIMITS.pan_max - moving.pan) / HEAD_LIMITS.pan_speed - 0.15
    # the speaker plays what it is told, for as long as it lasts
    probe.publish("hw.speaker.cmd", SpeakerCommand(t=time.time(), kind="speech", name="speech", text="hello",
                                                   seconds=0.6, priority=2, id="s1", source="test"))
    on = probe.wait_for("hw.speaker", lambda m: m.id == "s1")
    assert on.kind == "speech" and on.until == pytest.approx(on.started + 0.6, abs=0.1)
    off = probe.wait_for("hw.speaker", lambda m: m.playing == "" and m.t > on.t)
    assert 0.5 <= off.t - on.started <= 1.2
    hmi = client.get("/truth").json()["hmi"]
    assert hmi["pan"] == pytest.approx(HEAD_LIMITS.pan_max) and hmi["playing"] == ""
