"""Contract of pic_server with the real sim node, both on a real Redis: idle without viewers, pictures at the
fastest viewer's period, the on-board and scene image of one instant paired, ETag/304, every route's 4xx."""

from __future__ import annotations

import io
import math
import time

import pytest
from fastapi.testclient import TestClient
from PIL import Image

from services.pic_server.app import create_app
from services.pic_server.node import PicServerSettings
from shared.messages import CameraRequest, PicViewer
from shared.museum import load_default_museum
from sim.app import create_app as create_sim_app
from sim.cameras import ONBOARD_FORWARD
from sim.node import SimSettings
from tests.contract.probe import Probe, assert_stamped

MUSEUM = load_default_museum()


@pytest.fixture(scope="module")
def stack(redis_server_url):
    import redis

    url = f"{redis_server_url}/10"
    redis.Redis.from_url(url).flushdb()
    sim = SimSettings(onboard_redis=url, offboard_redis=url, visitors=6)
    pic = PicServerSettings(onboard_redis=url, offboard_redis=url, tick=0.05, viewer_grace=0.5)
    probe = Probe(url)
    with TestClient(create_sim_app(sim)) as sim_client, TestClient(create_app(pic)) as client:
        yield client, sim_client, probe
    probe.close()


def test_idle_without_viewers_and_bad_input(stack):
    client, _, probe = stack
    assert client.get("/health").json()["status"] == "ok"
    time.sleep(0.5)
    assert probe.read("hw.camera.request") == []          # nobody watches: no pictures
    assert client.get("/viewers").json() == {"viewers": 0, "rate_period": None}
    r = client.get("/images/onboard/latest.jpg")
    assert r.status_code == 404 and r.json()["error"] == "not_found"
    for body in [{"period": 0.5}, {"period": 121}, {"period": "x"}, {"period": 5, "x": 1}, [], None]:
        r = client.post("/viewers/bob", json=body)
        assert r.status_code == 422 and r.json()["error"] == "invalid_input", body
    assert client.post("/viewers/a%20b", json={"period": 5}).status_code == 422
    assert client.get("/images/rear/latest.jpg").status_code == 422
    assert client.get("/images/onboard/latest.jpg?viewer=x&period=0").status_code == 422
    assert client.get("/images/pairs/nope").status_code == 404
    assert client.get("/images/pairs/nope/scene.jpg").status_code == 404
    assert client.get("/viewers/nobody").status_code == 404
    assert client.delete("/viewers/nobody").status_code == 404
    assert client.get("/images/pairs?limit=0").status_code == 422
    assert probe.read("hw.camera.request") == []          # bad input asked for nothing


def test_pairs_at_the_viewers_rate_taken_at_one_instant(stack):
    client, sim_client, probe = stack
    since = probe.last_id("pic.pair")
    r = client.post("/viewers/alice", json={"period": 1})
    assert r.status_code == 200 and r.json()["period"] == 1.0 and r.json()["rate_period"] == 1.0
    first = probe.wait_for("pic.pair", since=since, timeout=30)      # the first builds the cameras
    assert_stamped(first, "pic_server")
    second = probe.wait_for("pic.pair", lambda m: m.id != first.id, since=since, timeout=10)
    asked = [m.t for _, m in probe.read("hw.camera.request")]
    assert len(asked) >= 2 and min(b - a for a, b in zip(asked, asked[1:], strict=False)) >= 1.0 - 1e-6
    assert 0.5 < second.t - first.t < 5.0                   # a second apart (as alice asked), give or take load
    # the two frames of the pair: one request, one instant, on-board and scene
    frames = [m for _, m in probe.read("hw.camera.frame") if m.id == first.id]
    assert sorted(f.camera for f in frames) == ["onboard", "scene"]
    assert frames[0].t == frames[1].t == first.t
    onboard = next(f for f in frames if f.camera == "onboard")
    truth = sim_client.get("/truth").json()["pose"]        # the robot stands at home: nothing drives it
    assert math.isclose(onboard.pose.x, truth["x"] + ONBOARD_FORWARD * math.cos(truth["theta"]), abs_tol=0.02)
    assert math.isclose(onboard.z, 1.25) and first.scene_camera in {c.id for c in MUSEUM.cameras}
    meta = client.get(f"/images/pairs/{first.id}").json()
    assert meta["t"] == first.t and meta["onboard"]["etag"] == first.onboard_etag
    assert meta["onboard"]["bytes"] == first.onboard_bytes == len(onboard.jpeg)
    listing = client.get("/images/pairs").json()["pairs"]
    assert listing[-1]["t"] <= listing[0]["t"] and first.id in [p["id"] for p in listing]
    # the images, with caching headers
    r = client.get(meta["scene"]["url"])
    assert r.status_code == 200 and r.headers["content-type"] == "image/jpeg"
    assert r.headers["etag"] == first.scene_etag and "immutable" in r.headers["cache-control"]
    im = Image.open(io.BytesIO(r.content))
    assert im.format == "JPEG" and im.size == (first.width, first.height) == (320, 240)
    again = client.get(meta["scene"]["url"], headers={"If-None-Match": first.scene_etag})
    assert again.status_code == 304 and again.content == b""
    latest = client.get("/images/onboard/latest.jpg")
    assert latest.status_code == 200 and latest.headers["cache-control"] == "no-cache"
    tag = latest.headers["etag"]
    assert client.get("/images/onboard/latest.jpg", headers={"If-None-Match": tag}).status_code in (200, 304)
    r = client.get("/images/onboard/latest.jpg", headers={"If-None-Match": f'W/{tag}, "other"'})
    assert r.status_code == 304 or r.headers["etag"] != tag  # a newer picture may have come meanwhile
    assert client.delete("/viewers/alice").json()["left"]


def test_viewers_over_the_bus_and_default_period(stack):
    client, _, probe = stack
    probe.publish("pic.viewer", PicViewer(t=time.time(), viewer="carol", period=2.0, source="web_position"))
    probe.publish("pic.viewer", PicViewer(t=time.time(), viewer="dan", period=0.5, source="web_position"))
    probe.publish_raw("pic.viewer", b"\x00not msgpack")
    deadline = time.monotonic() + 5
    while client.get("/viewers/carol").status_code != 200 and time.monotonic() < deadline:
        time.sleep(0.05)
    assert client.get("/viewers/carol").json()["period"] == 2.0
    assert client.get("/viewers/dan").status_code == 404     # 0.5 s is too fast: counted and skipped
    st = client.get("/status").json()
    assert st["bad_viewer_messages"] == 1 and st["viewers"] >= 1 and st["period"] == 2.0
    probe.publish("pic.viewer", PicViewer(t=time.time(), viewer="carol", period=0, source="web_position"))
    client.get("/images/scene/latest.jpg?viewer=erin")     # a viewer without a period gets 15 s
    assert client.get("/viewers/erin").json()["period"] == 15.0
    assert client.delete("/viewers/erin").status_code == 200
    deadline = time.monotonic() + 5
    while client.get("/viewers").json()["viewers"] and time.monotonic() < deadline:
        time.sleep(0.05)
    assert client.get("/viewers").json()["rate_period"] is None
    time.sleep(0.3)
    since = probe.last_id("hw.camera.request")
    time.sleep(1.2)
    assert probe.read("hw.camera.request", since) == []     # everyone left: idle again


def test_the_sim_answers_an_unknown_camera_with_an_error_frame(stack):
    _, _, probe = stack
    since = probe.last_id("hw.camera.frame")
    probe.publish("hw.camera.request", CameraRequest(t=time.time(), id="x1", cameras=["scene:nope", "onboard"],
                                                     source="test"))
    bad = probe.wait_for("hw.camera.frame", lambda m: m.id == "x1" and m.camera == "scene:nope", since=since)
    good = probe.wait_for("hw.camera.frame", lambda m: m.id == "x1" and m.camera == "onboard", since=since)
    assert "no camera" in bad.error and len(bad.jpeg) == 0
    assert good.error == "" and good.t == bad.t and bytes(good.jpeg[:2]) == b"\xff\xd8"
    assert_stamped(good, "sim")
