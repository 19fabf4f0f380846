"""Contract of the recorder against a real Redis: messages on the bus in, an MCAP file with Foxglove schemas
out; the operator routes (start, stop, list, download) with their 4xx; the live bridge's address; malformed
messages skipped."""

from __future__ import annotations

import io
import time

import numpy as np
import pytest
from fastapi.testclient import TestClient
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from services.recorder.app import create_app
from services.recorder.node import RecorderSettings
from shared.messages import Belief, LaserScan, Odometry, Pose
from tests.contract.probe import Probe


@pytest.fixture
def service(redis_url, tmp_path):
    settings = RecorderSettings(onboard_redis=redis_url, offboard_redis=redis_url, live=True, live_port=0,
                                out_dir=str(tmp_path))
    probe = Probe(redis_url)
    with TestClient(create_app(settings)) as client:
        yield client, probe, tmp_path
    probe.close()


def _scan(t: float, k: float) -> LaserScan:
    return LaserScan(t=t, ranges=np.full(360, k, np.float32), angle_min=-np.pi / 2 + np.pi / 360,
                     angle_increment=np.pi / 180, range_min=0.05, range_max=10.0, odom=Pose(x=0, y=0, theta=0),
                     source="laser", seq=1)


def _wait(pred, timeout=10.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return
        time.sleep(0.02)
    raise AssertionError("condition not met in time")


def test_routes_and_errors(service):
    client, _, _ = service
    assert client.get("/health").json()["status"] == "ok"
    bridge = client.get("/bridge").json()
    assert bridge["url"].startswith("ws://127.0.0.1:") and "/laser/scan" in bridge["channels"]
    assert client.delete("/recordings/current").status_code == 404           # nothing recording
    for body in [{"name": "../etc/passwd"}, {"name": "a/b"}, {"name": "x" * 81}, {"nme": "x"}, {"name": 5}]:
        r = client.post("/recordings", json=body)
        assert r.status_code == 422, body
    assert client.get("/recordings/nope.mcap").status_code == 404
    assert client.get("/recordings/..%2Fx.mcap").status_code == 404
    assert client.get("/status").json()["recording"] == {"recording": False}


def test_a_recording_holds_what_the_bus_carried(service):
    client, probe, tmp = service
    r = client.post("/recordings", json={"name": "visit"})
    assert r.status_code == 201 and r.json()["path"].endswith("visit.mcap")
    assert client.post("/recordings", json={}).status_code == 422              # one at a time
    t0 = time.time()
    probe.publish_raw("laser.scan", b"\x00garbage")                           # skipped, counted
    for i in range(5):
        probe.publish("odom", Odometry(t=t0 + 0.1 * i, x=0.1 * i, y=0, theta=0, v=1, w=0, source="base", seq=i + 1))
        probe.publish("laser.scan", _scan(t0 + 0.1 * i + 0.01, 1.0 + i))
    probe.publish("localize.belief", Belief(t=t0 + 0.5, pose=Pose(x=5, y=2, theta=1), mean=Pose(x=5, y=2, theta=1),
                                            cov=np.eye(3) * 0.01, entropy=1.0, updated_cells=1,
                                            hypotheses=np.array([[5, 2, 1, 0.9], [5.5, 2, 1, 0.1]]),
                                            source="localize", seq=1))
    _wait(lambda: client.get("/status").json()["recording"].get("messages", 0) >= 5 + 10 + 4)
    info = client.delete("/recordings/current").json()
    assert info["bytes"] > 0
    listing = client.get("/recordings").json()
    assert [f["name"] for f in listing["files"]] == ["visit.mcap"] and not listing["current"]["recording"]
    data = client.get("/recordings/visit.mcap").content
    reader = make_reader(io.BytesIO(data), decoder_factories=[DecoderFactory()])
    scans = [(m.log_time, p) for _, ch, m, p in reader.iter_decoded_messages(topics=["/laser/scan"])]
    assert [round(float(p.ranges[0]), 6) for _, p in scans] == [1.0, 2.0, 3.0, 4.0, 5.0]
    assert scans[0][0] == round((t0 + 0.01) * 1e9)
    hyp = [p for _, _, _, p in make_reader(io.BytesIO(data), decoder_factories=[DecoderFactory()])
           .iter_decoded_messages(topics=["/localize/hypotheses"])]
    assert len(hyp) == 1 and [round(q.position.x, 3) for q in hyp[0].poses] == [5.0, 5.5]
    st = client.get("/status").json()
    assert st["handlers"]["on_scan"]["calls"] == 5
    assert (tmp / "visit.mcap").is_file()
