"""Contract of web_position against a real Redis and a real uvicorn: the live WebSocket (schema, 0.3 s period,
the arrival event), the REST API (requests onto tasks.request, 422/413/429, the queue with names), the kiosk's
presses on hw.buttons, the forum on web.forum, speech clips, the operator token, the security headers.

Inputs of services not on main yet (tasks.state, hw.speaker) are published by the probe, standing in for them;
localize.belief too, as every contract test feeds its service (the browser tests use the real nodes)."""

from __future__ import annotations

import json
import os
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

import httpx
import numpy as np
import pytest
import redis
from fastapi.testclient import TestClient
from websockets.sync.client import connect

from compose.redis_server import free_port
from compose.supervisor import PUBLIC_WS_ARGS
from shared.messages import Belief, Odometry, Pose, ScheduledItem, SpeakerState, TasksState
from shared.museum import load_default_museum
from shared.speech import speech_seconds
from tests.contract.probe import Probe

ROOT = Path(__file__).resolve().parents[2]
MUSEUM = load_default_museum()
TOKEN = "test-operator-token-5f2a"
STATE_KEYS = {"type", "seq", "t", "pose", "mode", "ticker", "tour", "path", "path_state", "people", "current",
              "queue", "onboard"}


@pytest.fixture(scope="module")
def web(redis_server_url, tmp_path_factory):
    url = f"{redis_server_url}/11"
    r = redis.Redis.from_url(url)
    r.flushdb()
    r.close()
    port = free_port()
    var = tmp_path_factory.mktemp("web_var")
    env = dict(os.environ, RHINO_ONBOARD_REDIS=url, RHINO_OFFBOARD_REDIS=url, PYTHONPATH=str(ROOT),
               RHINO_OPERATOR_TOKEN=TOKEN, RHINO_VAR_DIR=str(var), RHINO_WEB_POSITION_REQUEST_BURST="4",
               RHINO_WEB_POSITION_REQUEST_RATE="0.05", RHINO_WEB_POSITION_PIC_SERVER_URL=f"http://127.0.0.1:{free_port()}",
               RHINO_WEB_POSITION_COMMAND_TIMEOUT_S="1")
    env.pop("RHINO_DEMO", None)
    log = open(var / "web.log", "wb")
    proc = subprocess.Popen([sys.executable, "-m", "uvicorn", "services.web_position.app:app", "--host", "127.0.0.1",
                             "--port", str(port), "--log-level", "warning", *PUBLIC_WS_ARGS], cwd=ROOT, env=env,
                            stdout=log, stderr=subprocess.STDOUT)
    base = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        try:
            if httpx.get(base + "/health", timeout=0.5).status_code == 200:
                break
        except httpx.HTTPError:
            pass
        assert proc.poll() is None, (var / "web.log").read_text()[-2000:]
        time.sleep(0.1)
    probe = Probe(url)
    yield base, probe
    probe.close()
    proc.terminate()
    proc.wait(10)


def ws_url(base: str) -> str:
    return base.replace("http://", "ws://") + "/ws/live"


def belief(x: float, y: float) -> Belief:
    cov = np.diag([0.04, 0.01, 0.001])
    return Belief(t=time.time(), pose=Pose(x=x, y=y, theta=0.5), mean=Pose(x=x, y=y, theta=0.5), cov=cov,
                  entropy=1.0, updated_cells=0, hypotheses=np.array([[x, y, 0.5, 1.0]]), source="localize")


def frames(ws, n: int, timeout: float = 5.0) -> list[tuple[float, dict]]:
    out = []
    while len(out) < n:
        raw = ws.recv(timeout=timeout)
        out.append((time.monotonic(), json.loads(raw)))
    return out


def test_health_openapi_and_headers(web):
    base, _ = web
    assert httpx.get(base + "/health").json()["status"] == "ok"
    st = httpx.get(base + "/status").json()
    assert st["service"] == "web_position" and st["fanout"] == "latest_slot"
    paths = httpx.get(base + "/openapi.json").json()["paths"]
    assert {"/api/exhibits", "/api/requests", "/api/queue", "/api/state", "/api/images/{path}"} <= set(paths)
    assert httpx.get(base + "/docs").status_code == 200
    page = httpx.get(base + "/")
    assert page.status_code == 200 and "<canvas" in page.text
    csp = page.headers["content-security-policy"]
    assert "script-src 'self'" in csp and "unsafe-inline" not in csp and "object-src 'none'" in csp
    assert httpx.get(base + "/api/queue").headers["x-content-type-options"] == "nosniff"
    ex = httpx.get(base + "/api/exhibits").json()["exhibits"]
    assert [e["id"] for e in ex] == list(MUSEUM.exhibit_ids())
    with_vp = {e["id"]: len(e["viewpoints"]) for e in ex if e["viewpoints"]}
    assert with_vp == {"9": 9, "10": 9, "11": 9, "12": 9}
    assert httpx.get(base + "/no/such").json()["error"] == "not_found"


def test_live_state_schema_pose_from_the_belief_and_period(web):
    base, probe = web
    probe.publish("localize.belief", belief(7.25, 4.5))
    with connect(ws_url(base), open_timeout=5) as ws:
        got = frames(ws, 22)
        # under uvicorn's sans-I/O WebSocket protocol (as `rhino up` runs it) the frames are the pre-built ones
        assert httpx.get(base + "/status").json()["raw_clients"] >= 1
    states = [m for _, m in got if m["type"] == "state"]
    assert all(set(m) == STATE_KEYS for m in states)
    last = states[-1]
    assert last["pose"]["x"] == 7.25 and last["pose"]["y"] == 4.5 and last["pose"]["theta"] == 0.5
    assert last["pose"]["a"] == pytest.approx(0.2) and last["pose"]["b"] == pytest.approx(0.1)
    assert isinstance(last["queue"]["schedule"], list) and isinstance(last["people"], list)
    seqs = [m["seq"] for m in states[1:]]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    # the first frame is sent at once on connect; the next 20 intervals are the feed's period
    times = [t for (t, m) in got if m["type"] == "state"][1:]
    dts = np.diff(times)[-20:]
    assert len(dts) == 20
    assert abs(statistics.median(dts) - 0.3) <= 0.03, dts


def test_arrival_event_pushed_at_once(web):
    base, probe = web
    with connect(ws_url(base), open_timeout=5) as ws:
        frames(ws, 1)
        probe.publish("tasks.state", TasksState(t=time.time(), mode="explaining", text="explaining exhibit 5",
                                                event="arrived", current=ScheduledItem(exhibit="5"),
                                                source="tasks"))
        seen = []
        for _ in range(10):
            seen.append(json.loads(ws.recv(timeout=5)))
            if seen[-1]["type"] == "event":
                break
    ev = seen[-1]
    assert ev["type"] == "event" and ev["event"] == "arrived" and ev["ticker"] == "explaining exhibit 5"
    assert ev["current"]["name"] == MUSEUM.exhibit("5").name and ev["current"]["text"] == MUSEUM.exhibit("5").short_text
    # the state that follows carries the exhibit's text and the ticker
    st = httpx.get(base + "/api/state").json()
    assert st["ticker"] == "explaining exhibit 5" and st["current"]["exhibit"] == "5"


def test_bad_frames_are_ignored_and_counted(web):
    base, _ = web
    before = httpx.get(base + "/status").json()
    with connect(ws_url(base), open_timeout=5, max_size=2**20) as ws:
        frames(ws, 1)
        ws.send("not json")
        ws.send(json.dumps({"type": "shutdown"}))
        ws.send("x" * 50_000)                                 # (above 64 KiB uvicorn closes the connection)
        ws.send(b"\x00\x01")
        assert frames(ws, 2)[-1][1]["type"] == "state"       # still served
    after = httpx.get(base + "/status").json()
    assert after["ws_malformed"] - before["ws_malformed"] == 3
    assert after["ws_oversized"] - before["ws_oversized"] == 1


def test_requests_go_onto_tasks_request_with_names(web):
    base, probe = web
    since = probe.last_id("tasks.request")
    body = {"user": "<img src=x onerror=alert(1)>", "items": [{"exhibit": "9", "viewpoint": 3}, {"exhibit": "crew"}],
            "idempotency_key": "k-1"}
    r = httpx.post(base + "/api/requests", json=body)
    assert r.status_code == 202
    rid = r.json()["request_id"]
    msg = probe.wait_for("tasks.request", lambda m: m.request_id == rid, since=since)
    assert msg.kind == "add" and msg.origin == "web" and msg.source == "web_position" and msg.t > 1e9
    assert [(i.exhibit, i.viewpoint) for i in msg.items] == [("9", 3), ("crew", None)]
    assert msg.user == body["user"] and msg.idempotency_key == "k-1"
    again = httpx.post(base + "/api/requests", json=body)           # the same key: nothing new queued
    assert again.status_code == 202 and again.json() == {**r.json(), "queued": False}
    assert len([m for _, m in probe.read("tasks.request", since)]) == 1
    q = httpx.get(base + "/api/queue").json()
    names = [(w["name"], w["users"], w["viewpoint"]) for w in q["waiting"] if w["request_ids"] == [rid]]
    assert names == [("Transrapid maglev train model", [body["user"]], 3), ("The crew", [body["user"]], None)]
    # once the task control lists it (standing in for tasks), it moves to the schedule
    probe.publish("tasks.state", TasksState(t=time.time(), mode="driving", source="tasks", schedule=[
        ScheduledItem(exhibit="9", viewpoint=3, users=[body["user"]], request_ids=[rid])]))
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline:
        q = httpx.get(base + "/api/queue").json()
        if q["schedule"]:
            break
        time.sleep(0.05)
    assert [(s["name"], s["users"]) for s in q["schedule"]] == [("Transrapid maglev train model", [body["user"]])]
    assert not [w for w in q["waiting"] if w["request_ids"] == [rid]]


def test_bad_requests_422_413_and_rate_limit_429(web):
    base, _ = web
    bad = [({"items": []}, "items"), ({"items": [{"exhibit": "99"}]}, "items[0].exhibit"),
           ({"items": [{"exhibit": "1", "viewpoint": 0}]}, "items[0].viewpoint"),
           ({"items": [{"exhibit": "5"}], "user": "x" * 41}, "user"),
           ({"items": [{"exhibit": "5"}], "admin": 1}, "admin"),
           ({"items": [{"exhibit": "5", "viewpoint": -1}]}, "items[0].viewpoint"), ({"items": "5"}, "items"),
           ([], "body"), ({"user": "tab\u0007", "items": [{"exhibit": "5"}]}, "user")]
    for body, field in bad:
        r = httpx.post(base + "/api/requests", json=body)
        assert r.status_code == 422 and r.json()["field"] == field and r.json()["reason"], body
    assert httpx.post(base + "/api/requests", content=b"{nope", headers={"content-type": "application/json"}
                      ).status_code == 422
    big = httpx.post(base + "/api/requests", content=b"{" + b" " * 100_000 + b"}",
                     headers={"content-type": "application/json"})
    assert big.status_code == 413 and big.json()["error"] == "too_large"
    chunked = httpx.post(base + "/api/forum", content=iter([b'{"text": "', b"y" * 40_000, b'"}']),
                         headers={"content-type": "application/json"})          # no content-length
    assert chunked.status_code == 413
    small = httpx.post(base + "/api/requests", content=iter([b'{"items": [{"exhibit": ', b'"nope"}]}']),
                       headers={"content-type": "application/json"})
    assert small.status_code == 422 and small.json()["field"] == "items[0].exhibit"
    codes = [httpx.post(base + "/api/requests", json={"items": [{"exhibit": "5"}]}).status_code for _ in range(8)]
    assert codes[:2] == [202, 202] and codes[-1] == 429      # 2 of the burst of 4 left after the test above
    r = httpx.post(base + "/api/requests", json={"items": [{"exhibit": "5"}]})
    assert r.status_code == 429 and r.json()["error"] == "rate_limited" and r.json()["retry_after"] >= 1


def test_kiosk_presses_go_onto_hw_buttons(web):
    base, probe = web
    since = probe.last_id("hw.buttons")
    assert httpx.post(base + "/api/kiosk/buttons/red").status_code == 202
    msg = probe.wait_for("hw.buttons", since=since)
    assert msg.colour == "red" and msg.source == "kiosk" and msg.t > 1e9 and msg.seq >= 1
    r = httpx.post(base + "/api/kiosk/buttons/purple")
    assert r.status_code == 422 and r.json()["field"] == "colour"


def test_forum_stores_text_as_text(web):
    base, probe = web
    since = probe.last_id("web.forum")
    evil = "<script>alert('x')</script> & <b>bold</b>"
    r = httpx.post(base + "/api/forum", json={"author": "<i>Eve</i>", "title": "hi", "text": evil})
    assert r.status_code == 201
    pid = r.json()["post_id"]
    stored = probe.wait_for("web.forum", lambda m: m.post_id == pid, since=since)
    assert stored.text == evil and stored.author == "<i>Eve</i>"
    assert httpx.post(base + "/api/forum", json={"text": "re", "parent": pid}).status_code == 201
    th = [t for t in httpx.get(base + "/api/forum").json()["threads"] if t["post_id"] == pid][0]
    assert th["text"] == evil and [x["text"] for x in th["replies"]] == ["re"]
    for body in [{"text": ""}, {"text": "x" * 2001}, {"text": "a", "author": "y" * 41}, {"text": "a", "parent": "nope"},
                 {"text": "   "}, {"text": "a", "html": True}]:
        assert httpx.post(base + "/api/forum", json=body).status_code == 422, body
    codes = [httpx.post(base + "/api/forum", json={"text": f"spam {i}"}).status_code for i in range(6)]
    assert codes[-1] == 429


def test_operator_routes_need_the_token(web):
    base, probe = web
    routes = [("GET", "/api/operator/check"), ("GET", "/api/operator/health"), ("POST", "/api/operator/mode"),
              ("POST", "/api/operator/drive"), ("PUT", "/api/operator/boundary"), ("GET", "/api/operator/belief"),
              ("POST", "/api/operator/pause"), ("DELETE", "/api/operator/pause")]
    for method, path in routes:
        for headers in ({}, {"x-operator-token": "wrong"}, {"authorization": "Bearer nope"}):
            r = httpx.request(method, base + path, headers=headers, json={})
            assert r.status_code == 401 and r.json()["error"] == "unauthorized", (path, headers)
    ok = {"authorization": f"Bearer {TOKEN}"}
    assert httpx.get(base + "/api/operator/check", headers=ok).json() == {"operator": True}
    since = probe.last_id("colli.mode")
    assert httpx.post(base + "/api/operator/mode", json={"mode": "manual"}, headers=ok).status_code == 200
    m = probe.wait_for("colli.mode", since=since)
    assert m.mode == "manual" and m.source == "web_position"
    # no colli.state saying manual yet: tele-operation is refused, not sent
    r = httpx.post(base + "/api/operator/drive", json={"v": 0.2, "w": 0.0}, headers=ok)
    assert r.status_code == 409
    assert httpx.post(base + "/api/operator/drive", json={"v": 3.0, "w": 0.0}, headers=ok).status_code == 422
    b = httpx.get(base + "/api/operator/belief", headers=ok).json()
    assert len(b["hypotheses"]) >= 1 and len(b["cov"]) == 3
    h = httpx.get(base + "/api/operator/health", headers=ok).json()["services"]
    assert {"sim", "localize", "plan", "colli"} <= set(h)


def test_router_link_figures_and_outage_through_the_bus(web, redis_server_url):
    """A real router between a fresh on-board bus and web_position's (off-board) one: web_position serves its
    router.link figures to the operator and turns the operator's outage into a router.cmd it obeys."""
    from services.router.app import create_app as router_app
    from services.router.node import RouterSettings

    base, probe = web
    ok = {"authorization": f"Bearer {TOKEN}"}
    on_url = f"{redis_server_url}/14"
    r = redis.Redis.from_url(on_url)
    r.flushdb()
    r.close()
    onboard = Probe(on_url)
    settings = RouterSettings(onboard_redis=on_url, offboard_redis=f"{redis_server_url}/11", latency_s=0.03)
    with TestClient(router_app(settings)):
        t_end = time.monotonic() + 3.0
        while time.monotonic() < t_end:                                 # the base's odometry at ~20 Hz
            onboard.publish("odom", Odometry(t=time.time(), x=1.0, y=2.0, theta=0.0, v=0.0, w=0.0, source="base"))
            time.sleep(0.05)
        link = httpx.get(base + "/api/operator/link", headers=ok).json()
        assert link["up"] is True and link["latency_s"] == 0.03 and link["bandwidth_bps"] == 2e6
        assert link["source"] == "router" and link["received_age_s"] < 2.0
        odom = next(x for x in link["topics"] if x["topic"] == "odom")
        assert odom["direction"] == "to_offboard" and odom["delivered"] >= 20 and 6 <= odom["msgs_per_s"] <= 21
        assert odom["bytes_per_s"] > 50 * odom["msgs_per_s"] and 0.03 <= odom["age_s"] < 0.2
        assert httpx.get(base + "/api/operator/link").status_code == 401
        assert httpx.post(base + "/api/operator/link", json={"outage": True}).status_code == 401
        for body in [{"loss": 1.5}, {"bandwidth_bps": -1}, {"outage_s": 5}, {"outage": "yes"}, {}, {"colour": 1}]:
            assert httpx.post(base + "/api/operator/link", json=body, headers=ok).status_code == 422, body
        since = probe.last_id("router.cmd")
        r = httpx.post(base + "/api/operator/link", json={"outage": True, "outage_s": 30}, headers=ok)
        assert r.status_code == 202
        cmd = probe.wait_for("router.cmd", since=since)
        assert cmd.id == r.json()["command"] and cmd.outage is True and cmd.source == "web_position"
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline:
            link = httpx.get(base + "/api/operator/link", headers=ok).json()
            if link["last_command"] == cmd.id:
                break
            time.sleep(0.1)
        assert link["last_command"] == cmd.id and link["up"] is False and link["down_until"] > time.time() + 20
        assert onboard.read("router.cmd") == []                          # nothing crossed to the robot
    onboard.close()


def test_obstacle_server_through_the_bus(web, redis_server_url):
    """The operator's boundary and virtual obstacles reach the real map service over the bus (map.obstacles.cmd,
    answered on map.obstacles.reply), never its HTTP; 503 when it does not answer."""
    from services.map.app import create_app as map_app
    from services.map.node import MapSettings

    base, _ = web
    web_bus = f"{redis_server_url}/11"
    ok = {"authorization": f"Bearer {TOKEN}"}
    square = [[8.0, 8.0], [9.0, 8.0], [9.0, 9.0], [8.0, 9.0]]
    with TestClient(map_app(MapSettings(onboard_redis=web_bus, offboard_redis=web_bus))):
        r = httpx.post(base + "/api/operator/obstacles", json={"polygon": square, "label": "rope"}, headers=ok)
        assert r.status_code == 200, r.text
        oid = r.json()["id"]
        side = 1.0 / MapSettings().resolution                          # a 1 m square: its cells, and those it cuts
        assert r.json()["label"] == "rope" and side**2 <= r.json()["cells"] <= (side + 2) ** 2
        assert [o["id"] for o in httpx.get(base + "/api/operator/obstacles", headers=ok).json()["obstacles"]] == [oid]
        r = httpx.post(base + "/api/operator/obstacles", json={"polygon": [[1, 1], [1e4, 1], [1, 2]]}, headers=ok)
        assert r.status_code == 422 and r.json()["reason"] == "outside_map"
        assert httpx.post(base + "/api/operator/obstacles", json={"polygon": [[1, 1]]}, headers=ok).status_code == 422
        assert httpx.delete(base + "/api/operator/obstacles/vo99", headers=ok).status_code == 404
        assert httpx.delete(base + f"/api/operator/obstacles/{oid}", headers=ok).json() == {"deleted": oid}
        hx, hy = MUSEUM.home[:2]
        box = [[hx - 3, hy - 2], [hx + 3, hy - 2], [hx + 3, hy + 3], [hx - 3, hy + 3]]
        r = httpx.put(base + "/api/operator/boundary", json={"polygon": box}, headers=ok)
        assert r.status_code == 200 and r.json() == {"polygon": box, "museum_default": False}
        deadline = time.monotonic() + 3
        while time.monotonic() < deadline:                             # map.boundary, read by web_position too
            if not httpx.get(base + "/api/operator/boundary", headers=ok).json()["museum_default"]:
                break
            time.sleep(0.05)
        assert httpx.get(base + "/api/operator/boundary", headers=ok).json()["polygon"] == box
        r = httpx.delete(base + "/api/operator/boundary", headers=ok)
        assert r.status_code == 200 and r.json()["museum_default"] is True
        assert httpx.put(base + "/api/operator/boundary", json={"polygon": box}).status_code == 401
    r = httpx.get(base + "/api/operator/obstacles", headers=ok)                # the map is gone: 503, not a hang
    assert r.status_code == 503 and r.json()["error"] == "not_ready"


def test_image_proxy_without_pic_server(web):
    base, _ = web
    r = httpx.get(base + "/api/images/onboard/latest.jpg")
    assert r.status_code == 503 and r.json()["error"] == "not_ready"
    assert httpx.get(base + "/api/images/../../etc/passwd").status_code == 404


@pytest.mark.skipif(shutil.which("espeak-ng") is None, reason="espeak-ng not installed (make test installs it)")
def test_speech_clip_for_what_the_robot_says(web):
    base, probe = web
    text = "This is the Zuse Z22, one of the first computers built with transistors in Germany."
    now = time.time()
    probe.publish("hw.speaker", SpeakerState(t=now, playing="speech", kind="speech", text=text, started=now,
                                             until=now + speech_seconds(text), id="say-1", source="sim"))
    deadline = time.monotonic() + 10
    clip = ""
    while time.monotonic() < deadline and not clip:
        sound = httpx.get(base + "/api/state").json()["onboard"]["sound"]
        clip = (sound or {}).get("clip", "")
        time.sleep(0.1)
    assert sound["text"] == text and sound["kind"] == "speech" and clip
    r = httpx.get(f"{base}/api/speech/{clip}.wav")
    assert r.status_code == 200 and r.headers["content-type"] == "audio/wav" and r.content[:4] == b"RIFF"
    import io
    import wave

    with wave.open(io.BytesIO(r.content)) as w:
        seconds = w.getnframes() / w.getframerate()
    assert speech_seconds(text) - 0.05 <= seconds <= 1.1 * speech_seconds(text)
    assert httpx.get(f"{base}/api/speech/{'0' * 20}.wav").status_code == 404
    assert httpx.get(f"{base}/api/speech/..%2Fx.wav").status_code == 404


def test_demo_queues_through_the_rest_api_and_presses_buttons(redis_server_url, tmp_path):
    """RHINO_DEMO: simulated web users' requests reach tasks.request through POST /api/requests, and simulated
    visitors press the robot's buttons (hw.buttons, source "demo")."""
    url = f"{redis_server_url}/13"
    r = redis.Redis.from_url(url)
    r.flushdb()
    r.close()
    port = free_port()
    env = dict(os.environ, RHINO_ONBOARD_REDIS=url, RHINO_OFFBOARD_REDIS=url, PYTHONPATH=str(ROOT),
               RHINO_VAR_DIR=str(tmp_path), RHINO_DEMO="1", RHINO_WEB_POSITION_SELF_URL=f"http://127.0.0.1:{port}",
               RHINO_WEB_POSITION_DEMO_START_S="0", RHINO_WEB_POSITION_DEMO_REQUEST_EVERY_S="1",
               RHINO_WEB_POSITION_DEMO_BUTTON_EVERY_S="1")
    proc = subprocess.Popen([sys.executable, "-m", "uvicorn", "services.web_position.app:app", "--host", "127.0.0.1",
                             "--port", str(port), "--log-level", "warning"], cwd=ROOT, env=env,
                            stdout=open(tmp_path / "demo.log", "wb"), stderr=subprocess.STDOUT)
    probe = Probe(url)
    try:
        req = probe.wait_for("tasks.request", timeout=60)
        assert req.origin == "web" and req.source == "web_position" and req.user and req.items
        press = probe.wait_for("hw.buttons", timeout=20)
        assert press.source == "demo" and press.colour in ("red", "yellow", "green")
        q = httpx.get(f"http://127.0.0.1:{port}/api/queue").json()
        assert any(w["users"] == [req.user] for w in q["waiting"])
    finally:
        probe.close()
        proc.terminate()
        proc.wait(10)


def _tasks_state(base: str, probe, **kw) -> None:
    """Publish a tasks.state (standing in for tasks) and wait until web_position has it (its pending_requests)."""
    probe.publish("tasks.state", TasksState(t=time.time(), source="tasks", **kw))
    deadline = time.monotonic() + 5
    while httpx.get(base + "/api/queue").json()["pending_requests"] != kw.get("pending_requests", 0):
        assert time.monotonic() < deadline
        time.sleep(0.05)


def test_while_tasks_is_paused_for_a_battery_change_a_request_gets_409_with_the_reason(web):
    base, probe = web
    ok = {"x-operator-token": TOKEN}
    since = probe.last_id("tasks.request")
    assert httpx.post(base + "/api/operator/pause", json={"reason": 3}, headers=ok).status_code == 422
    assert httpx.post(base + "/api/operator/pause", json={}, headers=ok).status_code == 202
    assert httpx.delete(base + "/api/operator/pause", headers=ok).status_code == 202
    sent = [m for _, m in probe.read("tasks.request", since)]
    assert [(m.kind, m.reason, m.origin) for m in sent] == [("pause", "battery change", "operator"),
                                                            ("resume", "", "operator")]
    _tasks_state(base, probe, mode="paused", reason="battery change", out_of_service="battery change",
                 pending_requests=3)
    r = httpx.post(base + "/api/requests", json={"user": "ada", "items": [{"exhibit": "5"}]})
    assert r.status_code == 409 and r.json()["error"] == "out_of_service" and r.json()["reason"] == "battery change"
    _tasks_state(base, probe, mode="idle")                              # resumed
