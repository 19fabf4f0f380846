"""Contract of the interaction service against a real Redis: presses forwarded as work for task control,
speech and sounds to the speaker, the screen and lamps, the camera head tracking a world point as the
robot moves, every HTTP route, 422 for bad input and malformed messages skipped."""

import math
import time

import numpy as np
import pytest
import redis
from fastapi.testclient import TestClient

from services.interaction.app import create_app
from services.interaction.node import InteractionSettings
from shared import codec
from shared.bus import FIELD
from shared.messages import (
    Belief,
    ButtonPress,
    Odometry,
    PanTiltRequest,
    PanTiltState,
    Pose,
    SayRequest,
    ScreenRequest,
    SoundRequest,
    SpeakerState,
)
from shared.speech import speech_seconds
from tests.contract.probe import Probe, assert_stamped


@pytest.fixture
def service(redis_url):
    settings = InteractionSettings(onboard_redis=redis_url, offboard_redis=redis_url, state_period=0.3,
                                   head_period=0.05)
    probe = Probe(redis_url)
    with TestClient(create_app(settings)) as client:
        yield client, probe
    probe.close()


def belief(x: float, y: float, theta: float) -> Belief:
    return Belief(t=time.time(), pose=Pose(x=x, y=y, theta=theta), mean=Pose(x=x, y=y, theta=theta),
                  cov=np.eye(3) * 0.01, entropy=1.0, updated_cells=0, hypotheses=np.array([[x, y, theta, 1.0]]),
                  scan_seq=1, source="localize")


def test_health_status_and_bad_input(service):
    client, probe = service
    assert client.get("/health").json()["status"] == "ok"
    st = client.get("/status").json()
    assert st["service"] == "interaction" and st["rejected"] == 0 and "steer_head" in st["handlers"]
    r = client.post("/buttons/purple")
    assert r.status_code == 422 and r.json()["field"] == "colour" and "purple" in r.json()["detail"]
    r = client.post("/sound", json={"name": "trumpet"})
    assert r.status_code == 422 and r.json()["field"] == "name"
    for body in [{"mode": "hold", "pan": 3.0}, {"mode": "track", "x": 1.0}, {"mode": "hold", "tilt": -1.2},
                 {"mode": "spin"}, {"mode": "hold", "pan": 0.1, "extra": 1}]:
        r = client.post("/pantilt", json=body)
        assert r.status_code == 422 and r.json()["error"] == "invalid_input", body
    r = client.post("/pantilt", content=b'{"mode": "track", "x": NaN, "y": 1}',
                    headers={"content-type": "application/json"})
    assert r.status_code == 422 and r.json()["field"] == "x"
    assert client.post("/say", json={"text": ""}).status_code == 422
    # the same mistakes on the bus: logged, counted, skipped; a garbage entry too
    probe.publish("interaction.sound", SoundRequest(t=time.time(), name="trumpet", source="test"))
    probe.publish("interaction.pantilt", PanTiltRequest(t=time.time(), mode="hold", pan=math.nan, source="test"))
    probe.publish_raw("interaction.say", b"\xc1garbage")
    deadline = time.monotonic() + 5
    while client.get("/status").json()["rejected"] < 2 and time.monotonic() < deadline:
        time.sleep(0.05)
    st = client.get("/status").json()
    assert st["rejected"] == 2 and st["malformed"] >= 1
    assert {r["topic"] for r in st["rejections"]} == {"interaction.sound", "interaction.pantilt"}
    assert client.get("/health").json()["status"] == "ok"


def test_presses_become_work_for_task_control(service, redis_url):
    client, probe = service
    r = client.post("/buttons/red")
    assert r.status_code == 200 and r.json()["pressed"] == "red"
    probe.publish("hw.buttons", ButtonPress(t=time.time(), colour="green", source="kiosk"))
    hw = probe.wait_for("hw.buttons", lambda m: m.colour == "red")
    assert hw.source == "http"
    r2 = redis.Redis.from_url(redis_url)
    got: list = []
    deadline = time.monotonic() + 5
    while len(got) < 2 and time.monotonic() < deadline:
        resp = r2.xreadgroup("tasks", "tester", {"interaction.buttons": ">"}, count=10, block=200)
        for _, entries in resp or []:
            got += [ButtonPress.model_validate(codec.decode(f[FIELD])) for _, f in entries]
    r2.close()
    assert [(m.colour, m.source) for m in got] == [("red", "http"), ("green", "kiosk")]
    st = probe.wait_for("interaction.state", lambda m: m.last_button == "green")
    assert_stamped(st, "interaction")


def test_speech_and_sounds_go_to_the_speaker_and_the_played_ones_are_listed(service):
    client, probe = service
    since = probe.last_id("hw.speaker.cmd")
    text = "This is the Wankel engine, a rotary piston engine."
    probe.publish("interaction.say", SayRequest(t=time.time(), text=text, id="e5-short", source="tasks"))
    cmd = probe.wait_for("hw.speaker.cmd", lambda m: m.kind == "speech", since=since)
    assert_stamped(cmd, "interaction")
    assert cmd.seconds == pytest.approx(speech_seconds(text)) and cmd.priority == 2 and cmd.id == "e5-short"
    probe.publish("interaction.sound", SoundRequest(t=time.time(), name="horn", source="detection"))
    horn = probe.wait_for("hw.speaker.cmd", lambda m: m.kind == "horn", since=since)
    assert horn.priority == 3 and horn.seconds > 0 and not horn.loops
    r = client.post("/sound", json={"name": "music"})
    assert r.status_code == 200 and r.json()["priority"] == 1
    music = probe.wait_for("hw.speaker.cmd", lambda m: m.kind == "music", since=since)
    assert music.loops
    probe.publish("interaction.sound", SoundRequest(t=time.time(), name="stop", source="tasks"))
    probe.wait_for("hw.speaker.cmd", lambda m: m.action == "stop", since=since)
    # what the hardware reports playing is what GET /sound lists, newest first
    now = time.time()
    probe.publish("hw.speaker", SpeakerState(t=now, playing="horn", kind="horn", started=now, until=now + 1,
                                             source="sim"))
    deadline = time.monotonic() + 5
    while not client.get("/sound").json()["played"] and time.monotonic() < deadline:
        time.sleep(0.05)
    view = client.get("/sound").json()
    assert view["playing"]["playing"] == "horn" and view["played"][0]["started"] == pytest.approx(now)
    assert [q["name"] for q in view["requested"]][:3] == ["stop", "music", "horn"]


def test_screen_and_lamps(service):
    client, probe = service
    since = probe.last_id("hw.lamps")
    probe.publish("interaction.screen", ScreenRequest(t=time.time(), title="Exhibit 5", text="more or move on?",
                                                      image="5", lit=["green", "blue"], source="tasks"))
    lamps = probe.wait_for("hw.lamps", since=since)
    assert lamps.lit == ["green", "blue"]
    scr = probe.wait_for("hw.screen", lambda m: m.title == "Exhibit 5")
    assert scr.image == "5"
    assert client.get("/screen").json() == {"title": "Exhibit 5", "text": "more or move on?", "image": "5",
                                            "lit": ["green", "blue"], "t": pytest.approx(scr.t, abs=5)}


def test_head_tracks_a_world_point_while_the_robot_moves(service):
    client, probe = service
    since = probe.last_id("hw.pantilt.cmd")
    probe.publish("odom", Odometry(t=time.time(), x=0.0, y=0.0, theta=0.0, v=0.0, w=0.0, source="base"))
    probe.publish("localize.belief", belief(2.0, 2.0, 0.0))
    probe.publish("interaction.pantilt", PanTiltRequest(t=time.time(), mode="track", x=2.0, y=5.0, source="tasks"))
    cmd = probe.wait_for("hw.pantilt.cmd", lambda m: abs(m.pan - math.pi / 2) < 1e-6, since=since)
    assert_stamped(cmd, "interaction")
    # the robot drives 3 m along x (odometry only, no new belief): the exhibit is now up and to the left-back
    probe.publish("odom", Odometry(t=time.time(), x=3.0, y=0.0, theta=0.0, v=0.5, w=0.0, source="base"))
    want = math.atan2(3.0, -3.0)
    probe.wait_for("hw.pantilt.cmd", lambda m: abs(m.pan - want) < 1e-6, since=since)
    # the robot turns to face +y: relative to it the point is 45° to the left
    probe.publish("localize.belief", belief(5.0, 2.0, math.pi / 2))
    probe.wait_for("hw.pantilt.cmd", lambda m: abs(m.pan - math.pi / 4) < 1e-6, since=since)
    # a passing directive (hold straight ahead for 0.5 s), then the track returns
    since = probe.last_id("hw.pantilt.cmd")
    r = client.post("/pantilt", json={"mode": "hold", "pan": 0.0, "for_s": 0.5})
    assert r.status_code == 200 and r.json()["directive"]["mode"] == "hold"
    held = probe.wait_for("hw.pantilt.cmd", lambda m: m.pan == 0.0, since=since)
    back = probe.wait_for("hw.pantilt.cmd", lambda m: abs(m.pan - math.pi / 4) < 1e-6, since=since)
    assert 0.45 <= back.t - held.t < 2.0
    probe.publish("hw.pantilt", PanTiltState(t=time.time(), pan=0.3, tilt=0.0, target_pan=0.32, target_tilt=0.0,
                                             source="sim"))
    deadline = time.monotonic() + 5
    while client.get("/pantilt").json()["head"] is None and time.monotonic() < deadline:
        time.sleep(0.05)
    view = client.get("/pantilt").json()
    assert view["head"]["pan"] == 0.3 and view["directive"]["mode"] == "track" and view["target"]["reachable"]


def test_a_press_not_yet_forwarded_when_the_service_died_is_forwarded_after_the_restart(redis_url):
    probe = Probe(redis_url)
    settings = InteractionSettings(onboard_redis=redis_url, offboard_redis=redis_url)
    with TestClient(create_app(settings)) as client:
        client.post("/buttons/red")
        probe.wait_for("interaction.buttons", lambda m: m.colour == "red")
    # the service is down: a press arrives on the hardware topic; an old one from before is not news
    probe.publish("hw.buttons", ButtonPress(t=time.time() - 60.0, colour="blue", source="sim"))
    probe.publish("hw.buttons", ButtonPress(t=time.time(), colour="yellow", source="sim"))
    with TestClient(create_app(settings)):
        probe.wait_for("interaction.buttons", lambda m: m.colour == "yellow")
        time.sleep(0.3)
    assert [m.colour for _, m in probe.read("interaction.buttons")] == ["red", "yellow"]
    probe.close()
