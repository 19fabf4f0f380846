"""Contract of the detection service against a real Redis: localize.beams and plan.path in; detection.people
every scan, the horn on interaction.sound (once per interval per person) and the head along the way on
interaction.pantilt out; HTTP /people, /horns, /status; malformed scans counted and skipped."""

import math
import time

import numpy as np
import pytest
from fastapi.testclient import TestClient

from services.detection.app import create_app
from services.detection.node import DetectionSettings
from shared.messages import BeamLabels, PlanPath, Pose
from tests.contract.probe import Probe, assert_stamped

ROBOT = (12.0, 14.0, 0.0)          # the open hall of the Bonn museum
PERSON = (13.8, 14.1)
N = 360
ANGLES = (-math.pi + (np.arange(N) + 0.5) * 2 * math.pi / N).astype(np.float32)


@pytest.fixture
def service(redis_url):
    settings = DetectionSettings(onboard_redis=redis_url, offboard_redis=redis_url, horn_interval_s=3.0)
    probe = Probe(redis_url)
    with TestClient(create_app(settings)) as client:
        yield client, probe
    probe.close()


def beams(seq: int, pose=ROBOT, person=PERSON, radius: float = 0.25) -> BeamLabels:
    """A scan in which only a person (a disc) is shorter than the map allows; everything else reads max."""
    ranges = np.full(N, 10.0, np.float32)
    ps = np.zeros(N, np.float32)
    ox, oy = pose[0] - person[0], pose[1] - person[1]
    for i, a in enumerate(ANGLES):
        ux, uy = math.cos(a + pose[2]), math.sin(a + pose[2])
        b = ox * ux + oy * uy
        disc = b * b - (ox * ox + oy * oy - radius * radius)
        if disc >= 0 and -b - math.sqrt(disc) > 0:
            ranges[i] = -b - math.sqrt(disc)
            ps[i] = 0.99
    return BeamLabels(t=time.time(), scan_seq=seq, pose=Pose(x=pose[0], y=pose[1], theta=pose[2]), ranges=ranges,
                      angles=ANGLES, labels=np.zeros(N, np.uint8), used=np.ones(N, bool),
                      entropy_gain=np.zeros(N, np.float32), p_short=ps, source="localize")


def path_msg() -> PlanPath:
    pts = np.column_stack([np.linspace(ROBOT[0], 18.0, 25), np.full(25, ROBOT[1])])
    return PlanPath(t=time.time(), state="ok", points=pts, goal=Pose(x=18.0, y=14.0, theta=0.0), source="plan")


def test_health_status_and_malformed_scans(service):
    client, probe = service
    assert client.get("/health").json()["status"] == "ok"
    st = client.get("/status").json()
    assert st["service"] == "detection" and st["horns"] == 0 and "detections_per_s" in st
    assert client.get("/people").json() == {"t": None, "people": [], "blocking": False}
    bad = beams(1)
    bad.labels = np.zeros(5, np.uint8)
    probe.publish("localize.beams", bad)
    probe.publish_raw("localize.beams", b"\xc1garbage")
    deadline = time.monotonic() + 5
    while client.get("/status").json()["rejected_scans"] < 1 and time.monotonic() < deadline:
        time.sleep(0.05)
    st = client.get("/status").json()
    assert st["rejected_scans"] == 1 and st["malformed"] >= 1 and st["scans"] == 0
    assert client.get("/health").json()["status"] == "ok"


def test_a_person_standing_in_the_way_is_tracked_and_gets_the_horn_once_per_interval(service):
    client, probe = service
    since_people = probe.last_id("detection.people")
    probe.publish("plan.path", path_msg())
    time.sleep(0.2)
    sent = []
    for k in range(8):                                   # 1 s at 8 Hz: the robot stands, the person too
        sent.append(probe.publish("localize.beams", beams(k + 1)))
        time.sleep(0.125)
    first = probe.wait_for("detection.people", lambda m: len(m.ids) == 1, since=since_people)
    assert_stamped(first, "detection")
    horn = probe.wait_for("interaction.sound", lambda m: m.name == "horn")
    assert_stamped(horn, "detection")
    look = probe.wait_for("interaction.pantilt")
    assert look.mode == "travel" and look.for_s > 0
    people = client.get("/people").json()
    assert people["blocking"] is True and len(people["people"]) == 1
    p = people["people"][0]
    assert math.hypot(p["x"] - PERSON[0], p["y"] - PERSON[1]) < 0.1 and abs(p["vx"]) < 0.1
    assert p["still_s"] > 0.3 and 0 < p["confidence"] <= 1
    # more blocked scans within the interval: no second horn; after it (3 s): one more
    for k in range(8, 40):
        probe.publish("localize.beams", beams(k + 1))
        time.sleep(0.125)
    horns = [m for _, m in probe.read("interaction.sound") if m.name == "horn"]
    assert len(horns) == 2 and 2.9 <= horns[1].t - horns[0].t <= 4.0
    deadline = time.monotonic() + 5                      # the last scans may still be on their way
    while client.get("/status").json()["scans"] < 40 and time.monotonic() < deadline:
        time.sleep(0.05)
    st = client.get("/status").json()
    assert st["horns"] == 2 and st["tracks"] == 1 and st["scans"] == 40
    assert client.get("/horns").json()["horns"][0]["ids"] == [int(p["id"])]


def test_a_person_beside_the_way_gets_no_horn(service):
    client, probe = service
    probe.publish("plan.path", path_msg())
    time.sleep(0.2)
    for k in range(12):
        probe.publish("localize.beams", beams(k + 1, person=(13.8, 15.6)))
        time.sleep(0.125)
    probe.wait_for("detection.people", lambda m: len(m.ids) == 1)
    assert [m for _, m in probe.read("interaction.sound")] == []
    assert client.get("/people").json()["blocking"] is False
