"""Contract of the tasks service against a real Redis: HTTP routes and their 4xx answers, requests through
the tasks.request stream, GOLEX's directives, tasks.state stamped, idempotency, cancellation, and a kill -9
of a tasks process mid-schedule: the restarted one takes up where it was (nothing lost, nothing twice).
The test plays plan and localize over the bus (arrival, heading), as those services would."""

from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import numpy as np
import pytest
from fastapi.testclient import TestClient

from services.tasks.app import create_app
from services.tasks.node import TasksSettings
from shared.messages import Belief, ButtonPress, PlanPath, Pose, TourRequest
from shared.museum import load_default_museum
from tests.contract.probe import Probe, assert_stamped

MUSEUM = load_default_museum()
ROOT = Path(__file__).resolve().parents[2]
FAST = dict(camera_stop_s=0.0, distance_wait_s=0.5, period=0.1, state_every_s=0.5)


@pytest.fixture
def service(redis_url):
    settings = TasksSettings(onboard_redis=redis_url, offboard_redis=redis_url, **FAST)
    probe = Probe(redis_url)
    with TestClient(create_app(settings)) as client:
        yield client, probe
    probe.close()


def belief(theta: float = 0.0, entropy: float = 1.0, x: float = 5.3, y: float = 2.6) -> Belief:
    return Belief(t=time.time(), pose=Pose(x=x, y=y, theta=theta), mean=Pose(x=x, y=y, theta=theta),
                  cov=np.eye(3) * 0.01, entropy=entropy, updated_cells=0, hypotheses=np.array([[x, y, theta, 1.0]]),
                  source="localize")


def arrived(label: str) -> PlanPath:
    return PlanPath(t=time.time(), state="arrived", points=np.zeros((0, 2)), label=label, source="plan")


@pytest.mark.parametrize("body, field", [
    ({"user": "ada", "items": [{"exhibit": "99"}]}, "items[0].exhibit"),
    ({"user": "ada", "items": [{"exhibit": "9", "viewpoint": 12}]}, "items[0].viewpoint"),
    ({"user": "ada", "items": [{"exhibit": "1", "viewpoint": 0}]}, "items[0].viewpoint"),
    ({"user": "ada", "items": []}, "items"),
    ({"user": "ada", "items": [{"exhibit": "1"}] * 51}, "items"),
    ({"user": "x" * 41, "items": [{"exhibit": "1"}]}, "user"),
    ({"user": "ad\x07a", "items": [{"exhibit": "1"}]}, "user"),
    ({"user": "ada", "items": [{"exhibit": "crew"}], "origin": "onboard"}, "items[0].exhibit"),
    ({"user": "ada", "items": [{"exhibit": "1", "colour": "red"}]}, "items[0].colour"),
    ({"user": "ada", "items": [{"exhibit": "1"}], "when": 3}, "when"),
    ([1, 2], "body"),
])
def test_bad_requests_get_422_with_field_and_reason(service, body, field):
    client, _ = service
    r = client.post("/requests", json=body)
    assert r.status_code == 422, r.text
    assert r.json()["error"] == "invalid_request" and r.json()["field"] == field and r.json()["reason"]


def test_health_status_unknown_ids_and_tours(service):
    client, _ = service
    assert client.get("/health").json()["status"] == "ok"
    st = client.get("/status").json()
    assert st["service"] == "tasks" and st["mode"] == "idle" and "cycle" in st["handlers"]
    assert client.get("/requests/nope").status_code == 404
    assert client.delete("/requests/nope").status_code == 404
    r = client.post("/tours/tour9")
    assert r.status_code == 422 and r.json()["field"] == "tour"
    assert client.get("/openapi.json").status_code == 200


def test_a_request_is_stored_scheduled_and_driven_to_with_stamped_state(service):
    client, probe = service
    since = probe.last_id("plan.goal")
    probe.publish("localize.belief", belief())
    r = client.post("/requests", json={"user": "ada", "items": [{"exhibit": "12"}, {"exhibit": "1"}]})
    assert r.status_code == 202 and r.json()["position"] == 1 and not r.json()["duplicate"]
    rid = r.json()["id"]
    # No plan service here: after distance_wait_s GOLEX plans on straight lines and sends the robot off.
    goal = probe.wait_for("plan.goal", lambda m: bool(m.goals), since=since, timeout=10)
    assert goal.label.endswith("-1") and math.isclose(goal.goals[0].x, MUSEUM.exhibit("1").approach[0])
    assert_stamped(goal, "tasks")
    dq = probe.wait_for("plan.distances.request", timeout=5)
    assert dq.poses.shape == (4, 3)                                   # home, 12, 1 and the robot's pose
    assert np.allclose(dq.poses[-1], [5.3, 2.6, 0.0])
    st = probe.wait_for("tasks.state", lambda m: m.mode == "driving", timeout=5)
    assert_stamped(st, "tasks")
    assert st.text.startswith("approaching exhibit 1") and [s.exhibit for s in st.schedule] == ["12"]
    assert st.current.exhibit == "1" and st.current.users == ["ada"] and st.speed_mode == "web"
    q = client.get("/queue").json()
    assert [p["exhibit"] for p in q["pending"]] == ["12", "1"] and q["pending"][0]["users"] == ["ada"]
    assert client.get(f"/requests/{rid}").json()["items"][1]["state"] == "visiting"
    # Malformed monitoring input is skipped, and so is a schema-violating request on the stream.
    probe.publish_raw("localize.belief", b"\x93garbage")
    probe.publish_raw("tasks.request", b"\x81\xa4kind\xa4what")
    time.sleep(0.5)
    assert client.get("/health").status_code == 200 and client.get("/status").json()["mode"] == "driving"


def test_idempotency_key_and_cancellation(service):
    client, _ = service
    h = {"Idempotency-Key": "abc-1"}
    r1 = client.post("/requests", json={"user": "ada", "items": [{"exhibit": "9", "viewpoint": 3}]}, headers=h)
    r2 = client.post("/requests", json={"user": "ada", "items": [{"exhibit": "9", "viewpoint": 3}]}, headers=h)
    assert r1.status_code == r2.status_code == 202
    assert r2.json()["id"] == r1.json()["id"] and r2.json()["duplicate"]
    other = client.post("/requests", json={"user": "bob", "items": [{"exhibit": "9", "viewpoint": 3},
                                                                    {"exhibit": "5"}]}).json()
    q = client.get("/queue").json()
    assert [(p["exhibit"], p["viewpoint"]) for p in q["pending"]] == [("9", 3), ("5", None)]
    assert q["pending"][0]["users"] == ["ada", "bob"]                  # one visit credited to both
    d = client.delete(f"/requests/{other['id']}").json()
    assert d["cancelled"] and d["dropped"] == ["5"]                    # 9@3: ada still wants it
    assert [p["exhibit"] for p in client.get("/queue").json()["pending"]] == ["9"]
    assert client.get(f"/requests/{other['id']}").json()["cancelled"]


def test_an_operator_pause_keeps_the_queue_and_refuses_new_requests_with_409_and_the_reason(service):
    client, probe = service
    kept = client.post("/requests", json={"user": "ada", "items": [{"exhibit": "5"}]}).json()["id"]
    assert client.post("/pause", json={"reason": "battery change"}).json() == {"paused": True,
                                                                               "reason": "battery change"}
    r = client.post("/requests", json={"user": "bob", "items": [{"exhibit": "12"}]})
    assert r.status_code == 409 and r.json()["error"] == "out_of_service" and r.json()["reason"] == "battery change"
    refused = client.get(f"/requests/{r.json()['id']}").json()["items"]             # the failure, on the bus too
    assert [(i["exhibit"], i["state"], i["reason"]) for i in refused] == [("12", "skipped", "battery change")]
    q = client.get("/queue").json()
    assert q["held"] == "battery change" and [p["exhibit"] for p in q["pending"]] == ["5"]
    assert client.post("/pause", json={"reason": 3}).status_code == 422
    assert client.delete("/pause").json() == {"paused": False}
    assert client.post("/requests", json={"user": "bob", "items": [{"exhibit": "12"}]}).status_code == 202
    assert [p["exhibit"] for p in client.get("/queue").json()["pending"]] == ["5", "12"]
    assert client.get(f"/requests/{kept}").json()["items"][0]["state"] in ("pending", "scheduled", "visiting")


def test_tours_and_a_button_press_during_a_web_tour(service):
    client, probe = service
    client.post("/requests", json={"user": "ada", "items": [{"exhibit": "2"}]})
    r = client.post("/tours/tour1")
    assert r.status_code == 409 and "web visitors" in r.json()["detail"]
    since = probe.last_id("interaction.screen")
    probe.r.xadd("interaction.buttons", {b"d": __import__("shared.codec", fromlist=["x"]).encode(
        ButtonPress(t=time.time(), colour="red", source="interaction"))})
    # the visitors at the robot get their tour after the web's item in progress (§5.1 between web items)
    screen = probe.wait_for("interaction.screen", lambda m: m.title == "tour1: next", since=since, timeout=5)
    assert "1 item is queued" in screen.text


# --- kill -9 -----------------------------------------------------------------------------------------

def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_tasks(redis_url: str, port: int) -> subprocess.Popen:
    env = dict(os.environ, RHINO_OFFBOARD_REDIS=redis_url, RHINO_ONBOARD_REDIS=redis_url, PYTHONPATH=str(ROOT),
               RHINO_TASKS_CAMERA_STOP_S="0", RHINO_TASKS_DISTANCE_WAIT_S="0.5", RHINO_TASKS_PERIOD="0.1",
               RHINO_LOG_LEVEL="WARNING")
    proc = subprocess.Popen([sys.executable, "-m", "uvicorn", "services.tasks.app:app", "--host", "127.0.0.1",
                             "--port", str(port), "--log-level", "warning"], cwd=ROOT, env=env)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        try:
            if httpx.get(f"http://127.0.0.1:{port}/health", timeout=1).status_code == 200:
                return proc
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    proc.kill()
    raise AssertionError("tasks did not start")


def test_kill_9_mid_schedule_loses_nothing_and_visits_nothing_twice(redis_url):
    probe = Probe(redis_url)
    port = free_port()
    proc = start_tasks(redis_url, port)
    base = f"http://127.0.0.1:{port}"
    try:
        probe.publish("localize.belief", belief())
        rid = httpx.post(f"{base}/requests", json={"user": "ada", "items": [{"exhibit": "1"}, {"exhibit": "5"}]},
                         timeout=10).json()["id"]
        g1 = probe.wait_for("plan.goal", lambda m: bool(m.goals), timeout=10)
        assert g1.label.endswith("-1")
        # Arrive at 1, face it: it explains 1, then drives on to 5.
        probe.publish("plan.path", arrived(g1.label))
        turn = probe.wait_for("colli.turn", timeout=5)
        probe.publish("localize.belief", belief(theta=turn.theta, x=2.4, y=4.0))
        say = probe.wait_for("interaction.say", timeout=5)
        assert say.text == MUSEUM.exhibit("1").short_text
        since = probe.last_id("plan.goal")
        g2 = probe.wait_for("plan.goal", lambda m: bool(m.goals), since=since, timeout=30)
        assert g2.label.endswith("-5")
        time.sleep(0.3)
        proc.send_signal(signal.SIGKILL)                 # mid-drive to 5
        proc.wait(timeout=10)
        # A request sent while tasks is down waits in the stream (web_position enqueues there too).
        probe.publish("tasks.request", TourRequest(t=time.time(), request_id="while-down", user="bob",
                                                   items=[{"exhibit": "12"}], source="web_position"))
        since = probe.last_id("plan.goal")
        says_before = len(probe.read("interaction.say"))
        proc = start_tasks(redis_url, port)
        g3 = probe.wait_for("plan.goal", lambda m: bool(m.goals), since=since, timeout=15)
        assert g3.label.endswith("-5") and g3.label != g2.label          # the same drive, taken up again
        rec = httpx.get(f"{base}/requests/{rid}", timeout=5).json()
        assert [(i["exhibit"], i["state"]) for i in rec["items"]] == [("1", "explained"), ("5", "visiting")]
        down = httpx.get(f"{base}/requests/while-down", timeout=5).json()
        assert down["items"][0]["state"] in ("pending", "scheduled")
        assert probe.r.xpending("tasks.request", "tasks")["pending"] == 0      # stored, then acknowledged
        probe.publish("plan.path", arrived(g3.label))
        turn = probe.wait_for("colli.turn", lambda m: m.id == g3.label, timeout=5)
        probe.publish("localize.belief", belief(theta=turn.theta, x=2.3, y=9.6))
        # (a generous timeout: a restarted service on a busy machine plans again before it explains)
        say = probe.wait_for("interaction.say", lambda m: m.text == MUSEUM.exhibit("5").short_text, timeout=15)
        texts = [m.text for _, m in probe.read("interaction.say")[says_before:]]
        assert MUSEUM.exhibit("1").short_text not in texts                # 1 is not explained twice
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        probe.close()
