"""Contract of the plan service against a real Redis: map.update, localize.belief and plan.goal in,
plan.path out with stamps, every HTTP route, 4xx JSON errors, malformed messages skipped."""

import io
import time

import numpy as np
import pytest
from fastapi.testclient import TestClient
from PIL import Image

from services.plan.app import create_app
from services.plan.node import PlanSettings
from shared.messages import Belief, MapUpdate, PlanGoal, PlanPath, Pose
from shared.museum import cad_map, load_default_museum
from tests.contract.probe import Probe, assert_stamped

MUSEUM = load_default_museum()
HOME = MUSEUM.home
GOAL6 = list(MUSEUM.exhibit("6").approach)


@pytest.fixture
def service(redis_url):
    settings = PlanSettings(onboard_redis=redis_url, offboard_redis=redis_url, period=0.1, heartbeat_s=0.5)
    probe = Probe(redis_url)
    with TestClient(create_app(settings)) as client:
        yield client, probe
    probe.close()


def belief(x: float, y: float, theta: float = 0.0) -> Belief:
    return Belief(t=time.time(), pose=Pose(x=x, y=y, theta=theta), mean=Pose(x=x, y=y, theta=theta),
                  cov=np.eye(3) * 0.01, entropy=1.0, updated_cells=0, hypotheses=np.array([[x, y, theta, 1.0]]),
                  source="localize")


def test_health_status_and_errors(service):
    client, _ = service
    assert client.get("/health").json()["status"] == "ok"
    st = client.get("/status").json()
    assert st["service"] == "plan" and "cycle" in st["handlers"] and st["map_source"] == "cad"
    assert client.get("/no/such/route").json()["error"] == "not_found"
    for body in [{"goals": []}, {"goals": [[1, 2]]}, {"goals": [["a", 2, 0]]}, {"goals": [GOAL6], "x": 1},
                 {"goals": [GOAL6], "tolerance": -1}, [], None, {"goals": [[float("nan"), 1, 0]]}]:
        r = client.post("/goal", json=body) if body is None or not _has_nan(body) else client.post(
            "/goal", content=b'{"goals": [[NaN, 1, 0]]}', headers={"content-type": "application/json"})
        assert r.status_code == 422 and r.json()["error"] in ("invalid_input", "invalid_goal"), body
    r = client.post("/goal", content=b"{not json", headers={"content-type": "application/json"})
    assert r.status_code == 422
    for body in [{"poses": []}, {"poses": [[1, 2, 3, 4]]}, {}]:
        r = client.post("/distances", json=body)
        assert r.status_code == 422 and r.json()["error"] == "invalid_input"
    assert client.get("/value").status_code == 404          # no goal yet
    assert client.get("/value?scale=99").status_code == 422


def _has_nan(body) -> bool:
    return isinstance(body, dict) and any(isinstance(v, float) and v != v for g in body.get("goals", [])
                                          for v in g)


def test_goal_validation_names_the_goal_and_the_reason(service):
    client, _ = service
    r = client.post("/goal", json={"goals": [GOAL6, [100.0, 5.0, 0.0]]})
    assert r.status_code == 422 and r.json()["error"] == "outside_map" and "goal 1" in r.json()["detail"]
    r = client.post("/goal", json={"goals": [[3.0, 26.0, 0.0]]})              # the staircase corner
    assert r.status_code == 422 and r.json()["error"] == "outside_boundary"
    ex = MUSEUM.exhibit("2").position
    r = client.post("/goal", json={"goals": [[ex[0], ex[1], 0.0]]})           # inside an exhibit
    assert r.status_code == 422 and r.json()["error"] == "goal_occupied" and "goal 0" in r.json()["detail"]
    assert client.get("/goal").json()["goals"] == []                          # nothing was accepted


def test_goal_and_belief_give_a_stamped_path(service):
    client, probe = service
    since = probe.last_id("plan.path")
    probe.publish("localize.belief", belief(*HOME))
    probe.wait_for("plan.path", lambda m: m.state == "no_goal", since=since)
    r = client.post("/goal", json={"goals": [GOAL6], "label": "exhibit 6"})
    assert r.status_code == 200 and r.json()["accepted"]
    msg = probe.wait_for("plan.path", lambda m: m.state == "ok", since=since)
    assert isinstance(msg, PlanPath)
    assert_stamped(msg, "plan")
    assert msg.label == "exhibit 6" and msg.converged and msg.map_source == "cad"
    assert msg.points.shape[1] == 2 and np.allclose(msg.points[0], HOME[:2]) and np.allclose(msg.points[-1], GOAL6[:2])
    assert msg.goal.x == pytest.approx(GOAL6[0]) and msg.direction is not None
    straight = np.hypot(GOAL6[0] - HOME[0], GOAL6[1] - HOME[1])
    assert straight < msg.cost < 1.3 * straight
    path = client.get("/path").json()
    assert path["state"] == "ok" and len(path["points"]) >= 2
    png = client.get("/value")
    assert png.status_code == 200 and png.headers["content-type"] == "image/png"
    img = Image.open(io.BytesIO(png.content))
    assert img.size[0] > 300
    arr = np.load(io.BytesIO(client.get("/value?format=npy").content))
    assert arr.shape == (cad_map(MUSEUM, 0.15).grid.ny, cad_map(MUSEUM, 0.15).grid.nx) and np.isinf(arr).any()
    # arrived within the tolerance
    probe.publish("localize.belief", belief(GOAL6[0] + 0.1, GOAL6[1]))
    probe.wait_for("plan.path", lambda m: m.state == "arrived", since=since)
    assert client.delete("/goal").json()["cleared"]
    probe.wait_for("plan.path", lambda m: m.state == "no_goal", since=since)


def test_goal_over_the_bus_and_a_refused_one(service):
    client, probe = service
    since = probe.last_id("plan.path")
    probe.publish("localize.belief", belief(*HOME))
    probe.publish("plan.goal", PlanGoal(t=time.time(), goals=[Pose(x=GOAL6[0], y=GOAL6[1], theta=GOAL6[2])],
                                        label="tour", source="tasks"))
    msg = probe.wait_for("plan.path", lambda m: m.state == "ok" and m.label == "tour", since=since)
    assert msg.goal is not None
    probe.publish("plan.goal", PlanGoal(t=time.time(), goals=[Pose(x=-50, y=0, theta=0)], label="bad",
                                        source="tasks"))
    bad = probe.wait_for("plan.path", lambda m: m.label == "bad", since=since)
    assert bad.state == "invalid_goal" and "outside the map" in bad.reason and len(bad.points) == 0
    probe.publish("plan.goal", PlanGoal(t=time.time(), goals=[], source="tasks"))
    probe.wait_for("plan.path", lambda m: m.state == "no_goal", since=since)


def test_map_update_blocks_a_passage_and_unreachable(service):
    client, probe = service
    cad = cad_map(MUSEUM, 0.15)
    g = cad.grid
    since = probe.last_id("plan.path")
    probe.publish("localize.belief", belief(*HOME))
    client.post("/goal", json={"goals": [GOAL6]})
    first = probe.wait_for("plan.path", lambda m: m.state == "ok", since=since)
    # the lobby's only way out (between lobby-north's end at x = 7 and lobby-east at x ~ 8.6, y = 7)
    ix0, iy0 = g.world_to_cell(6.9, 6.5)
    ix1, iy1 = g.world_to_cell(8.8, 7.5)
    occ = (cad.solid | cad.outside).astype(np.float32)
    cells = occ[iy0:iy1, ix0:ix1].copy()
    cells[:] = 1.0
    since2 = probe.last_id("plan.path")
    probe.publish("map.update", MapUpdate(t=time.time(), ix0=ix0, iy0=iy0, ix1=ix1, iy1=iy1, cells=cells,
                                          resolution=g.resolution, origin_x=g.origin_x, origin_y=g.origin_y,
                                          nx=g.nx, ny=g.ny, source="map"))
    msg = probe.wait_for("plan.path", lambda m: m.state == "unreachable", since=since2)
    assert msg.map_source == "map" and len(msg.points) == 0 and msg.reason
    assert client.get("/path").json()["state"] == "unreachable"
    # malformed messages are logged and skipped; the node keeps running and keeps the last valid map
    probe.publish_raw("map.update", b"\xc1garbage")
    probe.publish("map.update", MapUpdate(t=time.time(), ix0=0, iy0=0, ix1=3, iy1=3, cells=np.full((2, 2), 0.5,
                  np.float32), resolution=g.resolution, origin_x=g.origin_x, origin_y=g.origin_y, nx=g.nx, ny=g.ny,
                  source="map"))
    probe.publish("map.update", MapUpdate(t=time.time(), ix0=0, iy0=0, ix1=2, iy1=2, cells=np.full((2, 2), 7.0,
                  np.float32), resolution=g.resolution, origin_x=g.origin_x, origin_y=g.origin_y, nx=g.nx, ny=g.ny,
                  source="map"))
    probe.publish("map.update", MapUpdate(t=time.time(), ix0=0, iy0=0, ix1=2, iy1=2, cells=np.zeros((2, 2),
                  np.float32), resolution=0.5, origin_x=0, origin_y=0, nx=10, ny=10, source="map"))
    probe.publish_raw("localize.belief", b"\x00\x01")
    # the passage opens again: the path comes back, as short as before
    since3 = probe.last_id("plan.path")
    probe.publish("map.update", MapUpdate(t=time.time(), ix0=ix0, iy0=iy0, ix1=ix1, iy1=iy1,
                                          cells=occ[iy0:iy1, ix0:ix1].copy(), resolution=g.resolution,
                                          origin_x=g.origin_x, origin_y=g.origin_y, nx=g.nx, ny=g.ny, source="map"))
    back = probe.wait_for("plan.path", lambda m: m.state == "ok", since=since3)
    assert back.cost == pytest.approx(first.cost)
    st = client.get("/status").json()
    assert st["map_rejected"] == 3 and st["map_updates"] == 2 and st["malformed"] >= 2
    assert client.get("/health").json()["status"] == "ok"


def test_distances_between_exhibits(service):
    client, _ = service
    poses = [list(MUSEUM.exhibit(i).approach) for i in ("1", "6", "9")] + [[3.0, 26.0, 0.0]]
    r = client.post("/distances", json={"poses": poses})
    assert r.status_code == 200
    m = r.json()["matrix"]
    assert len(m) == 4 and all(len(row) == 4 for row in m)
    for i in range(3):
        assert m[i][i] == 0.0
        for j in range(3):
            if i != j:
                d = np.hypot(poses[i][0] - poses[j][0], poses[i][1] - poses[j][1])
                assert d <= m[i][j] < 1.5 * d + 2.0
                assert m[i][j] == pytest.approx(m[j][i], rel=1e-9)    # free CAD floor: symmetric
    assert m[3][0] is None and m[0][3] is None                       # beyond the boundary: unreachable
    r = client.post("/distances", json={"poses": [[500.0, 0.0, 0.0]]})
    assert r.status_code == 422 and r.json()["error"] == "outside_map"
