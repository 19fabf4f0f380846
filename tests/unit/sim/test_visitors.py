"""The visitors (paper §1, §5.3): each behaviour does what it says, people push, nobody passes walls."""

from __future__ import annotations

import heapq
import math

import numpy as np
import pytest

from shared.museum import load_default_museum, load_museum, museum_path, solid_clearance
from shared.robot import DEFAULT_ROBOT
from sim.navfield import _dijkstra as dijkstra_kernel
from sim.navfield import build_nav_grid, distance_field, flow_field
from sim.visitors import BEHAVIOURS, PRESSING, VisitorParams, counts_from_mix
from sim.world import World
from tests.unit.sim.test_world import test_hall

DT = 0.02
OPEN_SPOT = (5.5, 11.5)      # Bonn: > 3.5 m from every solid
NEAR_STAIRS = (8.0, 19.0)    # Bonn: open floor ~8 m south-east of the staircase


@pytest.fixture(scope="module")
def bonn():
    return load_default_museum()


def run(w: World, seconds: float) -> None:
    for _ in range(int(round(seconds / DT))):
        w.step()


def robot_frame(w: World, pts: np.ndarray) -> np.ndarray:
    """Points (N, 2) in the robot's frame: x ahead, y to the left."""
    x, y, th = w.truth()["pose"]
    c, s = math.cos(th), math.sin(th)
    d = np.asarray(pts) - [x, y]
    return np.column_stack([d[:, 0] * c + d[:, 1] * s, -d[:, 0] * s + d[:, 1] * c])


def staged(museum, behaviour: str, n: int, pose, seed: int = 3, **params) -> World:
    """A robot standing at `pose` and n visitors of one behaviour."""
    w = World(museum, seed=seed, visitor_params=VisitorParams(**params) if params else None)
    w.kidnap(*pose)
    w.set_visitors(n, {behaviour: 1.0})
    return w


def test_open_spots_are_open(bonn):
    assert solid_clearance(bonn, np.array([OPEN_SPOT, NEAR_STAIRS])).min() > 3.0


# --------------------------------------------------------------------------------------------------
# The mix
# --------------------------------------------------------------------------------------------------

def test_counts_from_mix():
    assert counts_from_mix(10, {"wander": 0.5, "block": 0.5}) == {"wander": 5, "block": 5}
    assert sum(counts_from_mix(7, {"wander": 1, "crowd": 1, "follow": 1}).values()) == 7
    assert counts_from_mix(50, None)["wander"] == 40
    assert counts_from_mix(0, {"herd": 1.0}) == {"herd": 0}
    for bad in [{"dance": 1.0}, {"wander": -1.0}, {"wander": 0.0}, {}, {"wander": float("nan")}]:
        with pytest.raises(ValueError, match="mix"):
            counts_from_mix(5, bad)
    with pytest.raises(ValueError, match="count"):
        counts_from_mix(-1, None)


def test_set_visitors_replaces_the_crowd(bonn):
    w = World(bonn, seed=1, visitors=10)
    assert len(w.truth()["visitors"]) == 10
    w.set_visitors(4, {"block": 1.0})
    tr = w.truth()
    assert tr["behaviours"] == ["block"] * 4 and len(tr["visitors"]) == 4
    assert np.hypot(*(tr["visitors"] - tr["pose"][:2]).T).min() >= 2.0     # spawned away from the robot
    assert len(w.geometry()[0]) == 4 + len(bonn.stools)
    with pytest.raises(ValueError, match="mix"):
        w.set_visitors(3, {"nobody": 1.0})
    assert len(w.truth()["visitors"]) == 4                                   # refused: unchanged
    run(w, 1.0)


# --------------------------------------------------------------------------------------------------
# Each behaviour within 20 simulated seconds
# --------------------------------------------------------------------------------------------------

def test_block_stands_in_front(bonn):
    w = staged(bonn, "block", 3, (*OPEN_SPOT, 0.4))
    run(w, 20.0)
    p = robot_frame(w, w.truth()["visitors"])
    assert (p[:, 0] > 0.5).all() and (np.hypot(p[:, 0], p[:, 1]) < 1.5).all(), p
    assert (np.abs(p[:, 1]) < 0.8).all()            # in its way, not beside it


def test_block_keeps_stepping_in_front_of_a_moving_robot(bonn):
    w = staged(bonn, "block", 1, (*OPEN_SPOT, 0.0))
    run(w, 10.0)
    w.set_motor(0.0, 0.5)                          # the robot turns away; the blocker follows round
    run(w, 3.0)
    w.set_motor(0.0, 0.0)
    run(w, 5.0)
    p = robot_frame(w, w.truth()["visitors"])
    assert p[0, 0] > 0.5 and abs(p[0, 1]) < 0.5


def test_crowd_rings_the_robot(bonn):
    w = staged(bonn, "crowd", 6, (*OPEN_SPOT, 0.5))
    run(w, 20.0)
    d = np.hypot(*(w.truth()["visitors"] - OPEN_SPOT).T)
    assert (d > DEFAULT_ROBOT.radius + 0.2).all() and (d < 1.5).all(), d
    p = robot_frame(w, w.truth()["visitors"])
    angles = np.sort(np.arctan2(p[:, 1], p[:, 0]))
    gaps = np.diff(np.concatenate([angles, angles[:1] + 2 * math.pi]))
    assert gaps.max() < math.radians(150)           # all round it, not in a clump


def test_follow_stays_behind(bonn):
    w = staged(bonn, "follow", 3, (*OPEN_SPOT, 0.0))
    run(w, 20.0)
    p = robot_frame(w, w.truth()["visitors"])
    assert (p[:, 0] < -0.6).all() and (np.hypot(p[:, 0], p[:, 1]) < 2.0).all(), p
    w.set_motor(0.4, 0.0)
    run(w, 8.0)
    p = robot_frame(w, w.truth()["visitors"])
    assert (p[:, 0] < -0.5).all() and (np.hypot(p[:, 0], p[:, 1]) < 2.5).all(), p


def test_wall_lines_up_across_the_heading(bonn):
    w = staged(bonn, "wall", 5, (*OPEN_SPOT, 0.3))
    run(w, 20.0)
    p = robot_frame(w, w.truth()["visitors"])
    assert (p[:, 0] > 1.2).all() and (p[:, 0] < 2.8).all(), p
    assert np.ptp(p[:, 0]) < 0.4                    # on one line ...
    assert np.ptp(p[:, 1]) > 1.8                    # ... across the robot's path
    assert p[:, 1].min() < 0.0 < p[:, 1].max()


def test_herd_stands_away_from_the_staircase_and_pushes(bonn):
    stairs = np.asarray(bonn.hazards[0].polygon).mean(axis=0)
    start = np.array(NEAR_STAIRS)
    u = (start - stairs) / np.linalg.norm(start - stairs)
    # The robot stands still facing the staircase, so they push it along its wheels.
    w = staged(bonn, "herd", 3, (*start, math.atan2(-u[1], -u[0])))
    w.set_motor(0.0, 0.0)
    while not (w.crowd.phase == PRESSING).all() and w.t < 20.0:     # until all three press on it
        w.step()
    assert w.t < 20.0
    run(w, 1.0)
    tr = w.truth()
    robot = np.array(tr["pose"][:2])
    away = (robot - stairs) / np.linalg.norm(robot - stairs)
    assert ((tr["visitors"] - robot) @ away > 0.1).all()       # on the far side from the stairs
    run(w, 4.0)
    moved = np.linalg.norm(start - stairs) - np.linalg.norm(np.array(w.truth()["pose"][:2]) - stairs)
    assert moved > 1.0                                           # a robot commanded to stand still moves
    assert any(c["what"] == "person" for c in w.all_contacts)    # because people press on it


def test_herd_sideways_still_presses(bonn):
    stairs = np.asarray(bonn.hazards[0].polygon).mean(axis=0)
    start = np.array(NEAR_STAIRS)
    u = (start - stairs) / np.linalg.norm(start - stairs)
    w = staged(bonn, "herd", 5, (*start, math.atan2(u[1], u[0]) + math.pi / 2))
    run(w, 20.0)
    assert sum(c["what"] == "person" for c in w.all_contacts) >= 3
    assert np.linalg.norm(np.array(w.truth()["pose"][:2]) - start) > 0.05


def test_pushed_against_a_thin_wall_nobody_passes_through():
    """Five herders press the robot into the hall's 0.1 m partition (the staircase is beyond it)."""
    hall = test_hall()
    w = World(hall, seed=2)
    w.kidnap(4.5, 1.5, 0.0)
    w.set_visitors(5, {"herd": 1.0})
    run(w, 25.0)
    tr = w.truth()
    assert any(c["what"] == "wall" and c["id"] == "1" for c in w.all_contacts)   # pressed onto it
    assert tr["x"] <= 6.0 - 0.05 - DEFAULT_ROBOT.radius + 0.01
    people = tr["visitors"]
    beside = people[:, 1] < 3.0 + 0.05 + w.crowd.radius
    assert (people[beside, 0] < 6.0 - 0.05 - w.crowd.radius[beside] + 0.02).all()


def test_wanderers_visit_exhibits_and_stay_out_of_solids(bonn):
    w = World(bonn, seed=5, visitors=25, mix={"wander": 1.0})
    radii = w.crowd.radius
    for _ in range(6):
        run(w, 10.0)
        assert (solid_clearance(bonn, w.truth()["visitors"]) > radii - 0.03).all()
    arrivals = w.crowd.arrivals
    assert len(arrivals) >= 10
    assert len({a["visitor"] for a in arrivals}) >= 8
    fields = w.crowd.fields
    for a in arrivals:
        k = fields.ids.index(a["exhibit"])
        assert w.crowd.exhibit_distance(np.array([a["x"], a["y"]]), k) < 1.5


def test_wanderers_carry_stools_to_exhibits(bonn):
    w = World(bonn, seed=6, visitors=40, mix={"wander": 1.0},
              visitor_params=VisitorParams(stool_pick=1.0, stool_reach=3.0, linger=(2.0, 5.0)))
    run(w, 120.0)
    picks = [e for e in w.stool_log if e["action"] == "pick"]
    drops = [e for e in w.stool_log if e["action"] == "drop" and e["exhibit"] is not None]
    assert picks and drops
    fields = w.crowd.fields
    for d in drops:
        k = fields.ids.index(d["exhibit"])
        assert w.crowd.exhibit_distance(np.array([d["x"], d["y"]]), k) < 1.5
    stools = w.truth()["stools"]
    assert (solid_clearance(bonn, stools) > 0.15).all()


def test_visitors_in_the_carnegie_museum():
    museum = load_museum(museum_path("carnegie"))
    w = World(museum, seed=1, visitors=30, mix={b: 1.0 for b in BEHAVIOURS})
    w.set_motor(0.3, 0.1)
    run(w, 20.0)
    tr = w.truth()
    assert (solid_clearance(museum, tr["visitors"]) > w.crowd.radius - 0.03).all()


# --------------------------------------------------------------------------------------------------
# The navigation fields against a slow, obvious reference
# --------------------------------------------------------------------------------------------------

def reference_dijkstra(cost: np.ndarray, sources: np.ndarray, res: float) -> np.ndarray:
    ny, nx = cost.shape
    dist = np.full((ny, nx), np.inf)
    heap = []
    for iy, ix in zip(*np.nonzero(sources), strict=True):
        dist[iy, ix] = 0.0
        heap.append((0.0, int(iy), int(ix)))
    heapq.heapify(heap)
    while heap:
        d, iy, ix = heapq.heappop(heap)
        if d > dist[iy, ix]:
            continue
        for dx, dy in [(1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)]:
            jx, jy = ix + dx, iy + dy
            if not (0 <= jx < nx and 0 <= jy < ny) or not np.isfinite(cost[jy, jx]):
                continue
            step = res
            if dx and dy:
                if not (np.isfinite(cost[iy, jx]) and np.isfinite(cost[jy, ix])):
                    continue
                step = res * math.sqrt(2)
            nd = d + step * 0.5 * (cost[iy, ix] + cost[jy, jx])
            if nd < dist[jy, jx]:
                dist[jy, jx] = nd
                heapq.heappush(heap, (nd, jy, jx))
    return dist


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_dijkstra_matches_reference(seed):
    rng = np.random.default_rng(seed)
    cost = rng.choice([1.0, 1.5, 5.0, np.inf], size=(23, 31), p=[0.6, 0.15, 0.1, 0.15])
    src = np.zeros(cost.shape, dtype=bool)
    src[rng.integers(0, 23, 3), rng.integers(0, 31, 3)] = True
    src &= np.isfinite(cost)
    got = dijkstra_kernel(cost, src, 0.25)
    want = reference_dijkstra(cost, src, 0.25)
    assert np.array_equal(np.isinf(got), np.isinf(want))
    assert np.allclose(got[np.isfinite(want)], want[np.isfinite(want)])


def test_dijkstra_edge_cases():
    cost = np.ones((4, 5))
    assert np.isinf(dijkstra_kernel(cost, np.zeros((4, 5), dtype=bool), 0.25)).all()   # no source
    src = np.zeros((4, 5), dtype=bool)
    src[0, 0] = True
    cost[:, 2] = np.inf                                                                  # a full wall
    d = dijkstra_kernel(cost, src, 0.25)
    assert np.isinf(d[:, 2:]).all() and np.isfinite(d[:, :2]).all()


def test_fields_stay_inside_the_museum(bonn):
    nav = build_nav_grid(bonn)
    g = nav.grid
    ix, iy = g.world_to_cell(-0.4, 15.0)           # beyond the outer wall
    assert not nav.interior[iy, ix]
    src = np.zeros(g.shape, dtype=bool)
    sx, sy = g.world_to_cell(*OPEN_SPOT)
    src[sy, sx] = True
    d = distance_field(nav, src)
    assert np.isinf(d[iy, ix]) and np.isfinite(d[nav.interior]).all()
    f = flow_field(d)
    # Every arrow points to a neighbour with a smaller distance.
    ys, xs = np.nonzero(np.isfinite(d) & (d > 0))
    nxs = xs + np.rint(f[ys, xs, 0] / np.maximum(np.abs(f[ys, xs, 0]), 1e-9)).astype(int) * (
        np.abs(f[ys, xs, 0]) > 0.1)
    nys = ys + np.rint(f[ys, xs, 1] / np.maximum(np.abs(f[ys, xs, 1]), 1e-9)).astype(int) * (
        np.abs(f[ys, xs, 1]) > 0.1)
    assert (d[nys, nxs] < d[ys, xs]).all()
    with pytest.raises(ValueError, match="shape"):
        distance_field(nav, np.zeros((3, 3), dtype=bool))


def test_walkers_bend_their_way_round_the_robot():
    from sim.visitors import _pass_robot
    need = DEFAULT_ROBOT.radius + 0.25 + 0.3

    def miss(g, q, rv=(0.0, 0.0)):
        u = np.subtract(g, rv)
        tc = -np.dot(q, u) / np.dot(u, u)
        return float(np.hypot(*(np.asarray(q) + u * tc)))

    # straight at a standing robot: bent so that the closest approach is `need` exactly
    g = _pass_robot(1.0, 0.0, -3.0, 0.05, 0.0, 0.0, need)
    assert g[1] > 0.0 and miss(g, (-3.0, 0.05)) == pytest.approx(need, rel=0.05)   # on its own side
    head_on = _pass_robot(1.0, 0.0, -3.0, 0.0, 0.0, 0.0, need)
    assert head_on[1] < 0.0                                  # steps to its right
    # passing wide, walking away, or too far ahead in time: unchanged
    assert _pass_robot(1.0, 0.0, -3.0, 1.5, 0.0, 0.0, need) == (1.0, 0.0)
    assert _pass_robot(1.0, 0.0, 3.0, 0.0, 0.0, 0.0, need) == (1.0, 0.0)
    assert _pass_robot(0.5, 0.0, -3.0, 0.0, 0.0, 0.0, need) == (0.5, 0.0)    # closest approach in 6 s
    # a robot driving toward a standing person: the person steps aside too
    g = _pass_robot(0.0, 0.0, 1.5, 0.0, 0.8, 0.0, need)
    assert abs(g[1]) > 0.1


def test_wanderers_do_not_walk_into_a_standing_robot(bonn):
    w = World(bonn, seed=5, visitors=30, mix={"wander": 1.0})
    w.kidnap(12.0, 8.0, 0.0)                 # open floor on the way between several exhibits
    run(w, 120.0)
    assert len(w.crowd.arrivals) >= 10       # they went about their visit
    assert [c for c in w.all_contacts if c["what"] == "person"] == []
