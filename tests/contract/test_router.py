"""Contract of the router against real Redis: two buses (two database numbers, or two servers), what
crosses and what does not, the operator's link controls, work messages across a commanded outage,
and a bus whose server goes away and comes back without losing what waited for it."""

from __future__ import annotations

import time

import numpy as np
import pytest
import redis
from fastapi.testclient import TestClient

from compose.redis_server import start_redis_server
from services.router.app import create_app
from services.router.node import RouterSettings
from shared import codec
from shared.messages import Belief, ButtonPress, Odometry, Pose, TourRequest
from tests.contract.probe import Probe


def flushed(url: str) -> str:
    c = redis.Redis.from_url(url)
    c.flushdb()
    c.close()
    return url


@pytest.fixture
def two_buses(redis_server_url):
    return flushed(f"{redis_server_url}/10"), flushed(f"{redis_server_url}/11")


def service(on: str, off: str, **kw):
    return TestClient(create_app(RouterSettings(onboard_redis=on, offboard_redis=off, latency_s=0.01, **kw)))


def odom(t: float, x: float = 1.0) -> Odometry:
    return Odometry(t=t, x=x, y=2.0, theta=0.0, v=0.0, w=0.0, source="base")


def test_health_status_link_and_bad_input(two_buses):
    on, off = two_buses
    with service(on, off) as client:
        assert client.get("/health").json()["status"] == "ok"
        st = client.get("/status").json()
        assert st["service"] == "router" and st["side"] == "offboard" and st["single_bus"] is False
        assert st["sides"]["onboard"]["connected"] and st["sides"]["offboard"]["connected"]
        link = client.get("/link").json()
        assert link["up"] is True and link["bandwidth_bps"] == 2e6 and link["latency_s"] == 0.01
        for body in [{"bandwidth_bps": -5}, {"bandwidth_bps": 1e15}, {"latency_s": -1}, {"loss": 1.5},
                     {"jitter_s": "much"}, {"colour": "red"}, {"outage_s": 5}, {"outage": True, "outage_s": -1}]:
            r = client.post("/link", json=body)
            assert r.status_code == 422 and r.json()["error"] == "invalid_input", body
        r = client.post("/link", json={"bandwidth_bps": 256000, "latency_s": 0.05, "loss": 0.01})
        assert r.status_code == 200
        assert (r.json()["bandwidth_bps"], r.json()["latency_s"], r.json()["loss"]) == (256000, 0.05, 0.01)
        assert client.get("/no/such").status_code == 404
        assert "/link" in client.get("/openapi.json").json()["paths"]


def test_what_one_side_reads_crosses_marked_and_bad_messages_do_not(two_buses):
    on, off = two_buses
    pon, poff = Probe(on), Probe(off)
    with service(on, off) as client:
        pon.publish("odom", odom(time.time()))
        pon.publish_raw("odom", codec.encode({"t": 1.0, "x": "far"}))
        pon.publish("odom", odom(time.time(), x=3.0))
        msgs = []
        deadline = time.monotonic() + 5
        while len(msgs) < 2 and time.monotonic() < deadline:
            msgs = poff.read("odom")
            time.sleep(0.02)
        assert [m.x for _, m in msgs] == [1.0, 3.0]
        assert all(m.source == "base" for _, m in msgs)         # the bytes are the base's message
        raw = poff.r.xrange("odom")
        assert all(f[b"via"] == b"1" for _, f in raw)
        time.sleep(0.2)
        assert len(pon.r.xrange("odom")) == 3                   # nothing came back
        st = client.get("/status").json()
        assert st["rejected_messages"] == {"odom": 1}
        fig = client.get("/link").json()["topics"]["to_offboard"]["odom"]
        assert fig["delivered"] == 2 and fig["bytes"] > 100 and fig["age_s"] < 1.0
    pon.close()
    poff.close()


def test_work_messages_wait_out_a_commanded_outage_and_cross_once_in_order(two_buses):
    on, off = two_buses
    pon, poff = Probe(on), Probe(off)
    with service(on, off) as client:
        assert client.post("/link", json={"outage": True}).json()["up"] is False
        for k in range(3):
            pon.r.xadd("tasks.request", {b"d": codec.encode(TourRequest(t=time.time(), request_id=f"r{k}",
                                                                          kind="tour", tour="tour1",
                                                                          origin="onboard"))})
        time.sleep(0.5)
        assert poff.read("tasks.request") == []
        assert client.get("/link").json()["topics"]["to_offboard"]["tasks.request"]["queue"] == 3
        assert client.post("/link", json={"outage": False}).json()["up"] is True
        got = poff.wait_for("tasks.request", lambda m: m.request_id == "r2", timeout=5)
        assert got.request_id == "r2"
        time.sleep(0.2)
        assert [m.request_id for _, m in poff.read("tasks.request")] == ["r0", "r1", "r2"]
        assert pon.r.xpending("tasks.request", "router")["pending"] == 0
    pon.close()
    poff.close()


def test_a_bus_that_goes_away_is_retried_and_nothing_waiting_for_it_is_lost(tmp_path, redis_server_url):
    onboard = start_redis_server(tmp_path / "onboard")
    off = flushed(f"{redis_server_url}/12")
    on = f"{onboard.url}/0"
    poff = Probe(off)
    try:
        with service(on, off) as client:
            onboard.stop()
            poff.publish("hw.buttons", ButtonPress(t=time.time(), colour="red", source="kiosk"))

            def side():
                return client.get("/status").json()["sides"]["onboard"]

            deadline = time.monotonic() + 10
            while side()["connected"] and time.monotonic() < deadline:
                time.sleep(0.05)
            s = side()
            assert s["connected"] is False and s["error"] and s["down_since"] is not None
            p = Pose(x=1.0, y=2.0, theta=0.0)
            poff.publish("localize.belief", Belief(t=time.time(), pose=p, mean=p, cov=np.eye(3) * 0.01, entropy=1.0,
                                                   updated_cells=0, hypotheses=np.zeros((1, 4)), source="localize"))
            time.sleep(0.5)
            st = client.get("/status").json()
            assert st["waiting_for_side"]["onboard"] == 1 and st["skipped_side_away"] >= 1
            onboard = start_redis_server(tmp_path / "onboard", port=onboard.port)
            pon = Probe(on)
            msg = pon.wait_for("hw.buttons", timeout=15)
            assert msg.colour == "red" and msg.source == "kiosk"
            s = side()
            assert s["connected"] and s["reconnects"] >= 1
            time.sleep(0.2)
            assert len(pon.read("hw.buttons")) == 1
            assert pon.read("localize.belief") == []          # no stale pose when the side comes back
            pon.close()
    finally:
        poff.close()
        onboard.stop()
