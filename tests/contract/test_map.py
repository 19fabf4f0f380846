"""Contract of the map service against a real Redis: beliefs and scans in, stamped map.update out, HTTP
maps and virtual obstacles, 4xx for bad bodies, malformed bus messages skipped."""

import io
import math
import time

import numpy as np
import pytest
from fastapi.testclient import TestClient
from PIL import Image

from services.map.app import create_app
from services.map.node import MapSettings
from shared.messages import Belief, LaserScan, MapUpdate, Pose, RangeScan
from shared.museum import cad_map, load_default_museum
from shared.robot import DEFAULT_ROBOT
from tests.contract.probe import Probe, assert_stamped

HOME = (5.3, 2.6, math.pi / 2)          # the default museum's home, facing north over free floor
CAD = cad_map(load_default_museum(), 0.15)
GRID = CAD.grid


@pytest.fixture
def service(redis_url):
    probe = Probe(redis_url)
    settings = MapSettings(onboard_redis=redis_url, offboard_redis=redis_url)
    with TestClient(create_app(settings)) as client:
        yield client, probe
    probe.close()


def belief(t: float, pose=HOME, entropy: float = 1.0) -> Belief:
    x, y, th = pose
    return Belief(t=t, pose=Pose(x=x, y=y, theta=th), mean=Pose(x=x, y=y, theta=th), cov=np.eye(3) * 1e-4,
                  entropy=entropy, updated_cells=10, hypotheses=np.array([[x, y, th, 1.0]]), source="localize")


def laser_scan(t: float, ahead: float = 2.0) -> LaserScan:
    """Nothing in range but one obstacle straight ahead (beams 89 and 90 straddle the heading)."""
    spec = DEFAULT_ROBOT.laser
    r = np.full(360, spec.max_range, np.float32)
    r[89:91] = ahead
    return LaserScan(t=t, ranges=r, angle_min=float(spec.angles()[0]), angle_increment=math.pi / 180,
                     range_min=spec.min_range, range_max=spec.max_range, odom=Pose(x=0.0, y=0.0, theta=0.0),
                     source="laser")


def sonar_scan(t: float, n: int = 24) -> RangeScan:
    s = DEFAULT_ROBOT.sonar
    return RangeScan(t=t, ranges=np.full(n, 1.5, np.float32), angles=(np.arange(n) * 2 * math.pi / n).astype(
        np.float32), range_min=s.min_range, range_max=s.max_range, cone=s.cone, odom=Pose(x=0, y=0, theta=0),
        source="base")


def cell_of(x: float, y: float) -> tuple[int, int]:
    return GRID.world_to_cell(x, y)


class MapView:
    """The integrated map as a subscriber rebuilds it from map.update."""

    def __init__(self, probe: Probe) -> None:
        self.probe = probe
        self.since = "0-0"
        self.map: np.ndarray | None = None
        self.updates: list[MapUpdate] = []

    def pump(self) -> None:
        for rid, m in self.probe.read("map.update", self.since):
            self.since = rid
            self.updates.append(m)
            if m.full:
                self.map = np.zeros((m.ny, m.nx), np.float32)
            if self.map is not None:
                self.map[m.iy0:m.iy1, m.ix0:m.ix1] = m.cells

    def wait(self, pred, timeout: float = 10.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.pump()
            if self.map is not None and pred(self.map):
                return
            time.sleep(0.05)
        raise AssertionError("the integrated map never satisfied the condition")


def test_first_update_is_the_full_stamped_map(service):
    client, probe = service
    assert client.get("/health").json()["status"] == "ok"
    m = probe.wait_for("map.update", lambda m: m.full)
    assert_stamped(m, "map")
    assert (m.nx, m.ny, m.resolution) == (GRID.nx, GRID.ny, GRID.resolution)
    assert (m.origin_x, m.origin_y) == pytest.approx((GRID.origin_x, GRID.origin_y))
    assert (m.ix0, m.iy0, m.ix1, m.iy1) == (0, 0, GRID.nx, GRID.ny) and m.cells.shape == (GRID.ny, GRID.nx)
    # CAD solids and everything beyond the operational boundary are occupied; free floor is not
    assert np.all(m.cells[CAD.solid] == 1.0) and np.all(m.cells[CAD.outside] == 1.0)
    hx, hy = cell_of(*HOME[:2])
    assert m.cells[hy, hx] < 0.5
    st = client.get("/status").json()
    assert st["service"] == "map" and "integrate_pending" in st["handlers"] and st["version"] >= 1


def test_a_laser_obstacle_appears_in_map_update_with_its_region(service):
    client, probe = service
    view = MapView(probe)
    view.wait(lambda m: True)
    ox, oy = cell_of(HOME[0], HOME[1] + 2.0)
    for _ in range(3):
        now = time.time()
        probe.publish("localize.belief", belief(now))
        probe.publish("laser.scan", laser_scan(now))
        time.sleep(0.05)
    view.wait(lambda m: m[oy, ox] > 0.5)
    u = next(u for u in view.updates if not u.full and u.ix0 <= ox < u.ix1 and u.iy0 <= oy < u.iy1)
    assert_stamped(u, "map")
    assert u.cells.shape == (u.iy1 - u.iy0, u.ix1 - u.ix0) and u.changed_cells > 0
    assert [a.version for a in view.updates] == sorted(a.version for a in view.updates)
    laser = np.load(io.BytesIO(client.get("/map/laser?format=npy").content))
    assert laser[oy, ox] > 0.5
    # the cells the beam crossed became freer than the prior (the integrated map keeps the sonar's prior)
    fx, fy = cell_of(HOME[0], HOME[1] + 1.0)
    assert laser[fy, fx] < 0.1 and view.map[fy, fx] == pytest.approx(0.1)
    assert client.get("/status").json()["scans_integrated"]["laser"] == 3


def test_scans_at_an_uncertain_or_missing_pose_are_not_mapped(service):
    client, probe = service
    now = time.time()
    probe.publish("localize.belief", belief(now, entropy=50.0))
    probe.publish("laser.scan", laser_scan(now, ahead=3.0))
    probe.publish("laser.scan", laser_scan(now - 3.0, ahead=3.0))   # no belief near its time
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        sk = client.get("/status").json()["scans_skipped"]
        if sk["uncertain"] >= 1 and sk["no_pose"] >= 1:
            break
        time.sleep(0.1)
    assert sk["uncertain"] == 1 and sk["no_pose"] >= 1
    laser = np.load(io.BytesIO(client.get("/map/laser?format=npy").content))
    ox, oy = cell_of(HOME[0], HOME[1] + 3.0)
    assert laser[oy, ox] < 0.5


def test_sonar_scans_are_mapped_and_bad_ones_skipped(service):
    client, probe = service
    now = time.time()
    probe.publish("localize.belief", belief(now))
    probe.publish("sonar", sonar_scan(now, n=5))          # not the robot's ring: logged and skipped
    probe.publish_raw("sonar", b"\xc1garbage")
    probe.publish_raw("laser.scan", b"\x00\x01")
    probe.publish_raw("localize.belief", b"junk")
    probe.publish("sonar", sonar_scan(now))
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        st = client.get("/status").json()
        if st["scans_integrated"]["sonar"] >= 1 and st["scans_skipped"]["invalid"] >= 1:
            break
        time.sleep(0.1)
    assert st["scans_integrated"]["sonar"] == 1 and st["scans_skipped"]["invalid"] == 1
    assert st["malformed"] >= 3 and client.get("/health").json()["status"] == "ok"
    sonar = np.load(io.BytesIO(client.get("/map/sonar?format=npy").content))
    prior = np.where(CAD.solid | CAD.outside, 0.5, 0.1)
    gx, gy = GRID.cell_centers()
    d = np.hypot(gx - HOME[0], gy - HOME[1])
    changed = np.abs(sonar - prior) > 0.01
    # every reading is 1.5 m: cells up to the echo plus the hidden margin (0.5 m) are updated, none beyond
    assert changed[d < 1.9].mean() > 0.9 and not changed[d > 2.1].any()


def test_every_layer_as_png_and_npy(service):
    client, _ = service
    for layer in ("cad", "laser", "sonar", "virtual", "integrated"):
        r = client.get(f"/map/{layer}")
        assert r.status_code == 200 and r.headers["content-type"] == "image/png"
        img = Image.open(io.BytesIO(r.content))
        assert img.size == (GRID.nx, GRID.ny)
        r = client.get(f"/map/{layer}", params={"format": "npy"})
        assert r.status_code == 200
        a = np.load(io.BytesIO(r.content))
        assert a.shape == (GRID.ny, GRID.nx) and a.dtype == np.float32 and 0 <= a.min() and a.max() <= 1
    r = client.get("/map/elevation")
    assert r.status_code == 404 and r.json()["error"] == "not_found" and "integrated" in r.json()["layers"]
    r = client.get("/map/laser", params={"format": "jpeg"})
    assert r.status_code == 422 and r.json()["error"] == "invalid_input"


def test_virtual_obstacles_appear_and_go(service):
    client, probe = service
    view = MapView(probe)
    view.wait(lambda m: True)
    square = [[10.0, 4.0], [11.0, 4.0], [11.0, 5.0], [10.0, 5.0]]
    cx, cy = cell_of(10.5, 4.5)
    assert view.map[cy, cx] < 0.5
    r = client.post("/virtual-obstacles", json={"polygon": square, "label": "rope barrier"})
    assert r.status_code == 200
    oid = r.json()["id"]
    assert r.json()["cells"] >= 36
    view.wait(lambda m: m[cy, cx] == 1.0)
    listed = client.get("/virtual-obstacles").json()["obstacles"]
    assert [o["id"] for o in listed] == [oid] and listed[0]["label"] == "rope barrier"
    virtual = np.load(io.BytesIO(client.get("/map/virtual?format=npy").content))
    assert virtual[cy, cx] == 1.0
    r = client.delete(f"/virtual-obstacles/{oid}")
    assert r.status_code == 200 and r.json() == {"deleted": oid}
    view.wait(lambda m: m[cy, cx] < 0.5)
    r = client.delete(f"/virtual-obstacles/{oid}")
    assert r.status_code == 404 and r.json()["error"] == "not_found"


@pytest.mark.parametrize("body, reason", [
    ({"polygon": [[1, 1], [3, 3], [3, 1], [1, 2]]}, "self_intersecting"),
    ({"polygon": [[1, 1], [2, 2], [3, 3]]}, "degenerate"),
    ({"polygon": [[1, 1], [2, 1]]}, "too_few_vertices"),
    ({"polygon": [[1, 1], [2, 1], [2, 1], [1, 2]]}, "repeated_vertex"),
    ({"polygon": [[1, 1], [200, 1], [2, 2]]}, "outside_map"),
])
def test_bad_polygons_get_422_with_the_reason(service, body, reason):
    client, _ = service
    r = client.post("/virtual-obstacles", json=body)
    assert r.status_code == 422
    j = r.json()
    assert j["error"] == "invalid_input" and j["reason"] == reason and j["detail"]


def test_malformed_bodies_get_422_never_500(service):
    client, _ = service
    for body in [{"polygon": "square"}, {"polygon": [[1, 2, 3], [1, 2, 3], [4, 5, 6]]}, {"label": "x"},
                 {"polygon": [[1, 1], [2, 1], [2, 2]], "colour": "red"}, [], None,
                 {"polygon": [["a", 1], [2, 1], [2, 2]]}, {"polygon": [[1, 1]] * 600}]:
        r = client.post("/virtual-obstacles", json=body)
        assert r.status_code == 422 and r.json()["error"] == "invalid_input", body
    r = client.post("/virtual-obstacles", content=b"{nope", headers={"content-type": "application/json"})
    assert r.status_code == 422
    r = client.post("/virtual-obstacles", content=b'{"polygon": [[1, NaN], [2, 1], [2, 2]]}',
                    headers={"content-type": "application/json"})
    assert r.status_code == 422 and r.json().get("reason") in ("not_finite", None)
    assert client.get("/health").json()["status"] == "ok"


def test_the_operator_redraws_the_operational_boundary(service):
    """PUT /boundary: beyond it every cell is a virtual obstacle in map.update and map.boundary carries it;
    a boundary that would leave the robot outside is refused; DELETE restores the museum file's."""
    client, probe = service
    view = MapView(probe)
    view.wait(lambda m: True)
    museum = client.get("/boundary").json()
    assert museum["museum_default"] is True and len(museum["polygon"]) >= 3
    probe.publish("localize.belief", belief(time.time()))              # the robot at home (5.3, 2.6)
    time.sleep(0.3)
    lobby = [[0.5, 0.5], [7.0, 0.5], [7.0, 6.5], [0.5, 6.5]]
    since = probe.last_id("map.boundary")
    r = client.put("/boundary", json={"polygon": lobby})
    assert r.status_code == 200 and r.json()["museum_default"] is False
    msg = probe.wait_for("map.boundary", since=since)
    assert_stamped(msg, "map")
    assert np.allclose(msg.polygon, lobby) and not msg.museum_default
    hall_x, hall_y = cell_of(12.0, 10.0)                 # free hall floor, now beyond the boundary
    view.wait(lambda m: m[hall_y, hall_x] == 1.0)
    inx, iny = cell_of(4.0, 3.5)
    assert view.map[iny, inx] < 0.5                      # inside stays free
    assert client.get("/boundary").json()["polygon"] == lobby
    # the robot stands at (5.3, 2.6): a boundary round the hall only would leave it outside
    r = client.put("/boundary", json={"polygon": [[10, 8], [14, 8], [14, 12], [10, 12]]})
    assert r.status_code == 422 and r.json()["reason"] == "robot_outside"
    assert client.get("/boundary").json()["polygon"] == lobby       # nothing changed
    for body in [{"polygon": [[1, 1], [2, 2], [3, 3]]}, {"polygon": "lobby"}, {}, {"polygon": lobby, "x": 1}]:
        assert client.put("/boundary", json=body).status_code == 422, body
    r = client.delete("/boundary")
    assert r.status_code == 200 and r.json()["museum_default"] is True
    view.wait(lambda m: m[hall_y, hall_x] < 0.5)
    assert client.get("/boundary").json() == museum
