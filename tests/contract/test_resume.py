"""Resume after kill -9 (issue 18), against a real Redis: a restarted node takes up the newest message of every
state topic it reads and replays incremental ones from their newest snapshot, so a drive in progress goes on.

plan is killed with SIGKILL in a subprocess; the others are restarted as a fresh instance on the same bus
(nothing in memory survives either way: the bus is the only state)."""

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
import redis
from fastapi.testclient import TestClient

from shared.messages import Belief, BoundaryUpdate, ColliModeRequest, MapUpdate, Pose
from shared.museum import cad_map, load_default_museum
from tests.contract.probe import Probe

ROOT = Path(__file__).resolve().parents[2]
MUSEUM = load_default_museum()
HOME = MUSEUM.home
GOAL6 = list(MUSEUM.exhibit("6").approach)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Service:
    """One service as `rhino up` runs it: uvicorn in its own process, killed with SIGKILL."""

    def __init__(self, name: str, redis_url: str, **env: str) -> None:
        self.name, self.port = name, free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.env = dict(os.environ, RHINO_ONBOARD_REDIS=redis_url, RHINO_OFFBOARD_REDIS=redis_url,
                        PYTHONPATH=str(ROOT), RHINO_LOG_LEVEL="WARNING", **env)
        self.proc: subprocess.Popen | None = None

    def start(self, timeout: float = 60.0) -> None:
        self.proc = subprocess.Popen([sys.executable, "-m", "uvicorn", f"services.{self.name}.app:app", "--host",
                                      "127.0.0.1", "--port", str(self.port), "--log-level", "warning"],
                                     cwd=ROOT, env=self.env)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                if httpx.get(f"{self.url}/health", timeout=1).status_code == 200:
                    return
            except httpx.HTTPError:
                pass
            time.sleep(0.1)
        self.kill()
        raise AssertionError(f"{self.name} did not become healthy")

    def kill(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGKILL)
            self.proc.wait()

    def get(self, path: str) -> dict:
        return httpx.get(f"{self.url}{path}", timeout=5).json()

    def post(self, path: str, body: dict) -> httpx.Response:
        return httpx.post(f"{self.url}{path}", json=body, timeout=10)


def belief(x: float, y: float, theta: float = 0.0) -> Belief:
    return Belief(t=time.time(), pose=Pose(x=x, y=y, theta=theta), mean=Pose(x=x, y=y, theta=theta),
                  cov=np.eye(3) * 0.01, entropy=1.0, updated_cells=0, hypotheses=np.array([[x, y, theta, 1.0]]),
                  source="localize")


def map_update(cells: np.ndarray, region: tuple[int, int, int, int], full: bool) -> MapUpdate:
    g = cad_map(MUSEUM, 0.15).grid
    ix0, iy0, ix1, iy1 = region
    return MapUpdate(t=time.time(), ix0=ix0, iy0=iy0, ix1=ix1, iy1=iy1, cells=cells, resolution=g.resolution,
                     origin_x=g.origin_x, origin_y=g.origin_y, nx=g.nx, ny=g.ny, full=full, source="map")


def test_plan_killed_mid_drive_resumes_the_goal_and_the_whole_map(redis_url):
    probe = Probe(redis_url)
    plan = Service("plan", redis_url, RHINO_PLAN_PERIOD="0.1", RHINO_PLAN_HEARTBEAT_S="0.5")
    cad = cad_map(MUSEUM, 0.15)
    g = cad.grid
    occ = (cad.solid | cad.outside).astype(np.float32)
    # the lobby's only way out, closed on a full map; a partial update elsewhere after it
    ix0, iy0 = g.world_to_cell(6.9, 6.5)
    ix1, iy1 = g.world_to_cell(8.8, 7.5)
    closed = occ.copy()
    closed[iy0:iy1, ix0:ix1] = 1.0
    try:
        plan.start()
        since = probe.last_id("plan.path")
        probe.publish("localize.belief", belief(*HOME))
        r = plan.post("/goal", {"goals": [GOAL6], "label": "by hand"})          # as an operator does
        assert r.status_code == 200 and r.json()["accepted"]
        first = probe.wait_for("plan.path", lambda m: m.state == "ok" and m.label == "by hand", since=since)
        probe.publish("map.update", map_update(closed, (0, 0, g.nx, g.ny), full=True))
        probe.wait_for("plan.path", lambda m: m.state == "unreachable", since=since)
        probe.publish("map.update", map_update(occ[0:4, 0:4].copy(), (0, 0, 4, 4), full=False))
        deadline = time.monotonic() + 10
        while plan.get("/status")["map_updates"] < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        goals_before = len(probe.read("plan.goal"))

        plan.kill()
        since = probe.last_id("plan.path")
        plan.start()
        # every path after the restart has the goal and the full map: never no_goal, never the CAD map's way out
        after = probe.wait_for("plan.path", since=since)
        assert after.state == "unreachable" and after.label == "by hand" and after.map_source == "map", after.reason
        st = plan.get("/status")
        assert st["resumed"]["plan.goal"] == 1 and st["resumed"]["map.update"] == 2 and st["map_updates"] == 2
        assert len(probe.read("plan.goal")) == goals_before          # nothing asked it again
        # the way out opens: the path to the same goal comes back, as long as before the kill
        since = probe.last_id("plan.path")
        probe.publish("map.update", map_update(occ, (0, 0, g.nx, g.ny), full=True))
        back = probe.wait_for("plan.path", lambda m: m.state == "ok", since=since)
        assert back.label == "by hand" and back.goal.x == pytest.approx(GOAL6[0])
        assert back.cost == pytest.approx(first.cost, rel=1e-6)
        assert all(m.state != "no_goal" for _, m in probe.read("plan.path", since))
    finally:
        plan.kill()
        probe.close()


def test_map_resumes_the_drawn_boundary_and_the_virtual_obstacles(redis_url):
    from services.map.app import create_app
    from services.map.node import MapSettings

    settings = MapSettings(onboard_redis=redis_url, offboard_redis=redis_url)
    fence = [[1.0, 1.0], [20.0, 1.0], [20.0, 20.0], [1.0, 20.0]]
    box = [[10.0, 10.0], [11.0, 10.0], [11.0, 11.0], [10.0, 11.0]]
    with TestClient(create_app(settings)) as client:
        assert client.put("/boundary", json={"polygon": fence}).status_code == 200
        ob = client.post("/virtual-obstacles", json={"polygon": box, "label": "rope"}).json()
        layer = client.get("/map/virtual?format=npy").content
    with TestClient(create_app(settings)) as client:          # a new process: nothing but the bus
        b = client.get("/boundary").json()
        assert b["museum_default"] is False and np.allclose(b["polygon"], fence)
        obs = client.get("/virtual-obstacles").json()["obstacles"]
        assert [(o["id"], o["label"]) for o in obs] == [(ob["id"], "rope")] and np.allclose(obs[0]["polygon"], box)
        assert client.get("/map/virtual?format=npy").content == layer
        again = client.post("/virtual-obstacles", json={"polygon": box}).json()
        assert again["id"] != ob["id"]                             # ids are not handed out twice
        assert client.delete(f"/virtual-obstacles/{ob['id']}").status_code == 200
    with TestClient(create_app(settings)) as client:
        assert [o["id"] for o in client.get("/virtual-obstacles").json()["obstacles"]] == [again["id"]]


def test_colli_resumes_the_speed_mode_and_the_boundary(redis_url):
    from services.colli.app import create_app
    from services.colli.node import ColliSettings

    settings = ColliSettings(onboard_redis=redis_url, offboard_redis=redis_url, map_resolution=0.1)
    probe = Probe(redis_url)
    fence = np.array([[5.0, 5.0], [11.5, 5.0], [11.5, 12.0], [5.0, 12.0]])
    probe.publish("map.boundary", BoundaryUpdate(t=time.time(), polygon=fence, source="map"))
    probe.publish("colli.mode", ColliModeRequest(t=time.time(), mode="web", v_max=0.35, source="tasks"))
    with TestClient(create_app(settings)) as client:
        st = client.get("/status").json()
        assert st["boundary"] == "drawn" and client.get("/mode").json()["mode"] == "web"
        assert client.post("/mode", json={"mode": "guide", "v_max": 0.6}).status_code == 200   # by hand
    with TestClient(create_app(settings)) as client:
        m = client.get("/mode").json()
        assert m["mode"] == "guide" and m["v_max"] == pytest.approx(0.6)
        assert client.get("/status").json()["boundary"] == "drawn"
    probe.close()


def test_localize_resumes_from_its_newest_belief_and_the_odometry_since(redis_url):
    from services.localize.app import create_app
    from services.localize.node import LocalizeSettings
    from tests.contract.test_localize import POSE, scan_msg, synthetic_scan

    settings = LocalizeSettings(onboard_redis=redis_url, offboard_redis=redis_url, museum="carnegie",
                                resolution=0.2, angular_resolution_deg=4.0)
    probe = Probe(redis_url)
    t0 = time.time()
    with TestClient(create_app(settings)) as client:
        assert client.post("/reset", json={"mode": "pose", "pose": list(POSE)}).status_code == 200
        since = probe.last_id("localize.belief")
        probe.publish("laser.scan", scan_msg(synthetic_scan(POSE), t0, odom=(0.0, 0.0, 0.0)))
        b = probe.wait_for("localize.belief", lambda m: m.scan_seq >= 0, since=since)
    # while localize is down the robot drives 1 m east; the next scan comes with that odometry
    moved = (POSE[0] + 1.0, POSE[1], POSE[2])
    with TestClient(create_app(settings)) as client:
        st = client.get("/status").json()
        assert st["resumed"] == 1
        got = client.get("/belief").json()
        assert got["scan_seq"] == b.scan_seq
        since = probe.last_id("localize.belief")
        probe.publish("laser.scan", scan_msg(synthetic_scan(moved), t0 + 3.0, odom=(1.0, 0.0, 0.0)))
        nb = probe.wait_for("localize.belief", lambda m: m.scan_seq >= 0, since=since)
        assert math.hypot(nb.pose.x - moved[0], nb.pose.y - moved[1]) < 0.15 and nb.status != "global"
    probe.close()


def test_router_restarted_forwards_the_newest_state_published_while_it_was_down(redis_server_url):
    from services.router.app import create_app
    from services.router.node import RouterSettings

    on, off = f"{redis_server_url}/10", f"{redis_server_url}/11"
    for url in (on, off):
        c = redis.Redis.from_url(url)
        c.flushdb()
        c.close()
    on_probe, off_probe = Probe(on), Probe(off)
    settings = RouterSettings(onboard_redis=on, offboard_redis=off, latency_s=0.01)
    with TestClient(create_app(settings)):
        off_probe.publish("colli.mode", ColliModeRequest(t=time.time(), mode="web", v_max=0.4, source="tasks"))
        on_probe.wait_for("colli.mode", lambda m: m.mode == "web")
    # the router is down when tasks changes the mode (once: tasks does not repeat it)
    off_probe.publish("colli.mode", ColliModeRequest(t=time.time(), mode="guide", v_max=0.8, source="tasks"))
    with TestClient(create_app(settings)):
        got = on_probe.wait_for("colli.mode", lambda m: m.mode == "guide")
        assert got.v_max == pytest.approx(0.8)
    assert [m.mode for _, m in on_probe.read("colli.mode")] == ["web", "guide"]
    on_probe.close()
    off_probe.close()


async def test_a_starting_node_takes_the_newest_state_and_replays_from_the_newest_snapshot(redis_url):
    from shared.bus import RedisBus
    from shared.clock import WallClock
    from shared.messages import PlanGoal
    from shared.node import Node, on, periodic

    class Reader(Node):
        name = "reader"

        def __init__(self, bus, clock):
            super().__init__(bus, clock)
            self.maps: list[tuple[bool, int]] = []
            self.goals: list[str] = []
            self.cycles_before_state = 0

        @on("map.update")
        def on_map(self, m):
            assert self.resuming == (not self.running)
            self.maps.append((m.full, m.ix1))

        @on("plan.goal")
        def on_goal(self, m):
            self.goals.append(m.label)

        @periodic(0.05)
        def tick(self):
            if not self.goals:
                self.cycles_before_state += 1

    bus = RedisBus(redis_url)
    occ = np.zeros((2, 2), np.float32)
    for full, ix1 in [(True, 1), (False, 2), (True, 3), (False, 4), (False, 5)]:
        await bus.publish("map.update", map_update(occ if not full else np.zeros((208, 208), np.float32),
                                                   (0, 0, 208, 208) if full else (0, 0, 2, 2), full)
                          .model_copy(update={"ix1": 208 if full else ix1, "version": ix1}))
    for label in ("a", "b"):
        await bus.publish("plan.goal", PlanGoal(t=time.time(), label=label))
    node = Reader(bus, WallClock())
    await node.start()
    try:
        assert node.goals == ["b"]                                        # the newest state only
        assert node.maps == [(True, 208), (False, 4), (False, 5)]          # from the newest full map, in order
        assert node.resumed == {"map.update": 3, "plan.goal": 1} and node.cycles_before_state == 0
    finally:
        await node.stop()
        await bus.close()


def test_base_resumes_the_odometry_pose_and_counts_the_motion_while_it_was_down(redis_url):
    from services.base.app import create_app
    from services.base.node import BaseSettings
    from shared.messages import EncoderTicks

    settings = BaseSettings(onboard_redis=redis_url, offboard_redis=redis_url)
    probe = Probe(redis_url)
    t0 = time.time()
    with TestClient(create_app(settings)):
        since = probe.last_id("odom")
        for k in range(6):                       # 0.1 m per 0.2 s, straight ahead
            probe.publish("hw.encoders", EncoderTicks(t=t0 + 0.2 * k, trans_ticks=1000 * k, rot_ticks=0, source="sim"))
        last = probe.wait_for("odom", lambda m: abs(m.t - (t0 + 1.0)) < 1e-6, since=since)
        assert last.x == pytest.approx(0.5)
    with TestClient(create_app(settings)):       # down for 1 s, in which the robot drove 0.3 m more
        since = probe.last_id("odom")
        probe.publish("hw.encoders", EncoderTicks(t=t0 + 2.0, trans_ticks=8000, rot_ticks=0, source="sim"))
        nxt = probe.wait_for("odom", since=since)
        assert nxt.x == pytest.approx(0.8) and nxt.y == pytest.approx(0.0)
    probe.close()
