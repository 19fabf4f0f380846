"""The simulated world's physics: torque limits, collisions, hazards, odometry, determinism (DESIGN §6)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from shared.museum import Exhibit, Museum, Region, Stool, load_default_museum, solid_clearance
from shared.robot import DEFAULT_ROBOT
from sim import world as world_mod
from sim.world import ENCODER_TICKS_PER_M, ENCODER_TICKS_PER_RAD, OdometryError, World

P = DEFAULT_ROBOT
DT = 0.02


def square(cx: float, cy: float, half_x: float, half_y: float) -> np.ndarray:
    return np.array([[cx - half_x, cy - half_y], [cx + half_x, cy - half_y],
                     [cx + half_x, cy + half_y], [cx - half_x, cy + half_y]], dtype=np.float64)


def test_hall() -> Museum:
    """A 24 m x 10 m hall with 0.1 m walls, a partition, an exhibit, a glass case, a plate and a staircase.

    Kept small and exact so that physics tests know every distance:
    west wall surface at x = 0.05; partition x = 6 (+-0.05) for y in [0, 3];
    exhibit "A" footprint [1, 2] x [8.5, 9.5]; glass case [8, 9] x [5, 6] with exhibit "B" inside;
    plate [3, 4.5] x [5, 6] under exhibit "C"; hazard "stairs" [21, 23.8] x [0.5, 3] (beyond the boundary).
    """
    walls = (np.array([[0, 0], [24, 0], [24, 10], [0, 10], [0, 0]], dtype=np.float64),
             np.array([[6, 0], [6, 3]], dtype=np.float64))
    exhibits = (
        Exhibit("A", "Exhibit A", (1.5, 9.0), square(1.5, 9.0, 0.5, 0.5), (1.5, 7.9, math.pi / 2), "a", "A"),
        Exhibit("B", "Exhibit B", (8.5, 5.5), square(8.5, 5.5, 0.2, 0.2), (8.5, 4.4, math.pi / 2), "b", "B"),
        Exhibit("C", "Exhibit C", (3.75, 5.5), np.zeros((0, 2)), (3.75, 4.4, math.pi / 2), "c", "C"),
        Exhibit("D", "Exhibit D", (14.0, 8.0), square(14.0, 8.0, 0.6, 0.4), (14.0, 7.0, math.pi / 2), "d",
                "D"),
    )
    boundary = square(10.2, 5.0, 9.8, 4.6)
    m = Museum(
        name="test hall", path="<test>", walls=walls, wall_thickness=0.1, exhibits=exhibits,
        tours={"t": ("A", "B", "C", "D")},
        glass_cases=(Region("case-B", square(8.5, 5.5, 0.5, 0.5)),),
        plates=(Region("plate-C", square(3.75, 5.5, 0.75, 0.5)),),
        stools=(Stool("s1", (5.0, 2.0)), Stool("s2", (12.0, 6.0))),
        boundary=boundary,
        hazards=(Region("stairs", square(22.4, 1.75, 1.4, 1.25)),),
        home=(2.0, 2.0, 0.0),
    )
    return dataclasses.replace(m, bounds=(-0.05, -0.05, 24.05, 10.05))


test_hall.__test__ = False   # a helper, not a test


@pytest.fixture(scope="module")
def hall() -> Museum:
    return test_hall()


@pytest.fixture(scope="module")
def bonn() -> Museum:
    return load_default_museum()


def run(w: World, seconds: float) -> None:
    for _ in range(int(round(seconds / DT))):
        w.step()


def run_until(w: World, cond, limit: float) -> float:
    t0 = w.t
    while not cond() and w.t - t0 < limit:
        w.step()
    return w.t - t0


# --------------------------------------------------------------------------------------------------
# The drive's torque limits (§1, §4.1: at walking speed, turning or stopping on the spot is impossible)
# --------------------------------------------------------------------------------------------------

def test_acceleration_is_torque_limited(hall):
    w = World(hall)
    w.set_motor(0.9, 0.0)
    run(w, 0.5)
    assert 0.0 < w.truth()["v"] <= P.acc_trans * 0.5 + 0.005
    run(w, 1.5)
    assert w.truth()["v"] == pytest.approx(0.9, abs=0.005)


def test_set_points_are_clamped(hall):
    w = World(hall)
    w.set_motor(5.0, 10.0)
    run(w, 2.0)
    tr = w.truth()
    assert tr["v"] == pytest.approx(P.v_max, abs=0.005)
    assert tr["w"] == pytest.approx(P.w_max, abs=0.01)


def test_braking_takes_time_and_distance(hall):
    w = World(hall)
    w.kidnap(1.0, 7.0, 0.0)
    w.set_motor(0.8, 0.0)
    run(w, 2.0)
    x0 = w.truth()["x"]
    w.set_motor(0.0, 0.0)
    t_stop = run_until(w, lambda: w.truth()["v"] < 1e-4, 5.0)
    travelled = w.truth()["x"] - x0
    assert t_stop >= 0.8 / P.acc_trans - DT
    assert travelled >= P.braking_distance(0.8) - 0.02
    assert travelled > 0.1               # it cannot stop within 0.1 m from 0.8 m/s


def test_no_sharp_turn_at_speed(hall):
    w = World(hall)
    w.kidnap(1.0, 7.0, 0.0)
    w.set_motor(0.8, 0.0)
    run(w, 2.0)
    th0 = w.truth()["theta"]
    w.set_motor(0.8, P.w_max)
    run(w, 0.25)
    turned = abs(w.truth()["theta"] - th0)
    assert turned <= 0.5 * P.acc_rot * 0.25 ** 2 + 1e-3   # the most acc_rot allows from w = 0
    assert turned < math.radians(10.0)                       # far less than 90°
    assert w.truth()["w"] <= P.acc_rot * 0.25 + 1e-3


def test_rotation_follows_acc_rot(hall):
    w = World(hall)
    w.set_motor(0.0, P.w_max)
    run(w, 0.5)
    assert w.truth()["w"] == pytest.approx(P.acc_rot * 0.5, abs=0.01)
    run(w, 1.0)
    assert w.truth()["w"] == pytest.approx(P.w_max, abs=0.01)


# --------------------------------------------------------------------------------------------------
# Collisions with solids, visible or not (§1: glass cases and metal plates)
# --------------------------------------------------------------------------------------------------

def test_glass_case_is_solid_and_recorded(hall):
    w = World(hall)
    w.kidnap(6.5, 5.5, 0.0)              # 1.24 m from the case's west face
    w.set_motor(0.8, 0.0)
    run(w, 3.0)
    hits = [c for c in w.all_contacts if c["what"] == "glass"]
    assert len(hits) == 1
    c = hits[0]
    assert c["id"] == "case-B" and c["speed"] > 0.3
    assert c["x"] == pytest.approx(8.0, abs=0.02) and c["y"] == pytest.approx(5.5, abs=0.05)
    assert w.truth()["x"] < 8.0 - P.radius + 0.01      # stopped by it, not through it
    assert w.pop_contacts() == w.all_contacts and w.pop_contacts() == []


def test_metal_plate_is_solid_and_recorded(hall):
    w = World(hall)
    w.kidnap(1.8, 5.5, 0.0)
    w.set_motor(0.6, 0.0)
    run(w, 3.0)
    hits = [c for c in w.all_contacts if c["what"] == "plate"]
    assert len(hits) == 1 and hits[0]["id"] == "plate-C" and hits[0]["speed"] > 0.3
    assert w.truth()["x"] < 3.0 - P.radius + 0.01


@pytest.mark.parametrize("theta", [math.pi, 3 * math.pi / 4, -3 * math.pi / 4])
def test_wall_stops_the_robot(hall, theta):
    w = World(hall)
    w.kidnap(1.5, 4.0, theta)
    w.set_motor(P.v_max, 0.0)
    run(w, 3.0)                          # keeps pushing into the wall the whole time
    hits = [c for c in w.all_contacts if c["what"] == "wall"]
    assert hits and hits[0]["id"] == "0" and hits[0]["speed"] > 0.3
    assert w.truth()["x"] >= 0.05 + P.radius - 0.01      # the centre stays on the near side


def test_thin_partition_is_not_tunnelled(hall):
    w = World(hall)
    w.kidnap(4.0, 1.5, 0.0)              # partition (0.1 m thick) at x = 6
    w.set_motor(P.v_max, 0.0)
    run(w, 6.0)
    assert w.truth()["x"] <= 6.0 - 0.05 - P.radius + 0.01
    assert [c["what"] for c in w.all_contacts] == ["wall"]


def test_a_free_wall_end_is_flat_where_the_sensors_see_it(hall):
    """The partition (x = 6, y in [0, 3]) ends flat at y = 3, as its outline for the sensors and the CAD map
    does: a robot whose rim is 2 cm beyond the end stands free; 2 cm inside it, it overlaps the wall."""
    w = World(hall)
    w.kidnap(6.0, 3.0 + P.radius + 0.02, 0.0)
    assert w._static_overlap(6.0, 3.0 + P.radius - 0.02, P.radius) is not None
    assert w._static_overlap(6.0 + 0.05 + P.radius + 0.02, 2.0, P.radius) is None      # beside its face
    assert w._static_overlap(6.0 + 0.05 + P.radius - 0.02, 2.0, P.radius) is not None


def test_bumpers_name_the_touching_segment(hall):
    count = P.bumpers.count
    cases = [(math.pi, 0), (3 * math.pi / 4, 1), (-3 * math.pi / 4, count - 1), (0.0, count // 2)]
    for theta, segment in cases:
        w = World(hall)
        w.kidnap(0.7, 4.0, theta)
        assert not w.bumpers().any()
        w.set_motor(-0.3 if segment == count // 2 else 0.3, 0.0)
        run(w, 3.0)
        b = w.bumpers()
        assert b[segment], (theta, b)
        assert b.sum() <= 2


# --------------------------------------------------------------------------------------------------
# Hazards (the staircase beyond the boundary) and teleports
# --------------------------------------------------------------------------------------------------

def test_entering_a_hazard_is_recorded_once(hall):
    w = World(hall)
    w.kidnap(20.0, 1.75, 0.0)            # the staircase begins at x = 21
    w.set_motor(0.5, 0.0)
    run(w, 4.0)
    assert len(w.all_hazards) == 1
    h = w.all_hazards[0]
    assert h["id"] == "stairs" and h["x"] == pytest.approx(21.0, abs=0.02)
    assert w.pop_hazards() == [h] and w.pop_hazards() == []
    w.set_motor(-0.5, 0.0)               # back out and in again: a second entry
    run(w, 6.0)
    w.set_motor(0.5, 0.0)
    run(w, 6.0)
    assert len(w.all_hazards) == 2


def test_kidnap_refuses_solids(hall):
    w = World(hall)
    for x, y in [(0.2, 4.0), (8.5, 5.5), (3.0, 5.5), (1.5, 9.0), (6.0, 1.0)]:
        with pytest.raises(ValueError, match="overlap"):
            w.kidnap(x, y, 0.0)
    with pytest.raises(ValueError):
        w.kidnap(float("nan"), 1.0, 0.0)
    with pytest.raises(ValueError, match="bounds"):
        w.kidnap(100.0, 1.0, 0.0)
    w.kidnap(10.0, 8.0, 1.0)
    tr = w.truth()
    assert (tr["x"], tr["y"], tr["theta"], tr["v"], tr["w"]) == (10.0, 8.0, 1.0, 0.0, 0.0)


def test_kidnap_moves_people_out_from_under_the_robot(bonn):
    w = World(bonn, visitors=20, seed=4)
    people = w.truth()["visitors"]
    x, y = people[int(np.argmax(solid_clearance(bonn, people)))]
    w.kidnap(float(x), float(y), 0.0)
    gaps = np.hypot(*(w.truth()["visitors"] - [x, y]).T)
    assert gaps.min() >= P.radius + 0.2
    run(w, 1.0)
    assert np.hypot(w.truth()["x"] - x, w.truth()["y"] - y) < 0.2


def test_move_stool(hall):
    w = World(hall)
    with pytest.raises(ValueError, match="stools"):
        w.move_stool("nope", 5.0, 5.0)
    with pytest.raises(ValueError, match="overlap"):
        w.move_stool("s1", 8.5, 5.5)
    with pytest.raises(ValueError, match="overlap"):
        w.move_stool("s1", 6.05, 1.0)
    w.move_stool("s1", 10.0, 2.0)
    run(w, 1.0)
    assert w.truth()["stools"][0] == pytest.approx([10.0, 2.0], abs=1e-6)   # stays where it was put
    circles, cls, ids = w.geometry()
    assert circles[0].tolist() == pytest.approx([10.0, 2.0, 0.2])
    assert cls[0] == world_mod.STOOL and ids[0] == 0


def test_stool_is_pushed_and_recorded(hall):
    w = World(hall)
    w.kidnap(3.0, 2.0, 0.0)              # stool s1 at (5, 2)
    w.set_motor(0.5, 0.0)
    run(w, 4.0)
    hits = [c for c in w.all_contacts if c["what"] == "stool"]
    assert hits and hits[0]["id"] == "s1"
    assert w.truth()["stools"][0][0] > 5.1   # a 5 kg stool gives way to a 150 kg robot


# --------------------------------------------------------------------------------------------------
# Odometry (§3.1.3): systematic error the robot's nominal calibration does not know about
# --------------------------------------------------------------------------------------------------

def drive_square_run(museum: Museum, seed: int, err: OdometryError | None = None):
    """10 m straight along y = 7, then a full turn on the spot: (world, odometry pose, ticks, true turn)."""
    w = World(museum, seed=seed, odometry_error=err)
    w.kidnap(1.0, 7.0, 0.0)
    ticks = [w.encoder_ticks()]
    odo = np.array([1.0, 7.0, 0.0])
    heading = [0.0, 0.0]    # true heading: last wrapped value, unwrapped total

    def step() -> None:
        w.step()
        th = w.truth()["theta"]
        heading[1] += (th - heading[0] + math.pi) % (2 * math.pi) - math.pi
        heading[0] = th
        t, r = w.encoder_ticks()
        ds = (t - ticks[-1][0]) / ENCODER_TICKS_PER_M
        da = (r - ticks[-1][1]) / ENCODER_TICKS_PER_RAD
        odo[0] += ds * math.cos(odo[2] + da / 2)
        odo[1] += ds * math.sin(odo[2] + da / 2)
        odo[2] += da
        ticks.append((t, r))

    w.set_motor(0.8, 0.0)
    while w.truth()["odometer"] < 10.0 - P.braking_distance(0.8):
        step()
    w.set_motor(0.0, 0.0)
    while w.truth()["v"] > 1e-5:
        step()
    w.set_motor(0.0, P.w_max)
    while heading[1] < 2 * math.pi - 0.59:
        step()
    w.set_motor(0.0, 0.0)
    for _ in range(100):
        step()
    return w, odo, ticks, heading[1]


def test_odometry_carries_the_systematic_error(hall):
    err = OdometryError()
    w, odo, ticks, true_turn = drive_square_run(hall, seed=1, err=err)
    tr = w.truth()
    true_dist = tr["x"] - 1.0
    assert true_dist == pytest.approx(10.0, abs=0.1) and abs(tr["y"] - 7.0) < 1e-3
    counted = ticks[-1][0] / ENCODER_TICKS_PER_M
    # Per-step noise (1 % of each step) averages out to ~0.04 % over 10 m; the scale error does not.
    assert counted / true_dist - 1.0 == pytest.approx(err.trans_scale - 1.0, abs=0.0015)
    # Heading: the straight line's drift plus the turn's scale error (noise ~0.003 rad).
    assert true_turn == pytest.approx(2 * math.pi, abs=0.05)
    counted_turn = ticks[-1][1] / ENCODER_TICKS_PER_RAD
    assert counted_turn == pytest.approx(err.rot_scale * true_turn + err.drift_per_m * true_dist, abs=0.012)
    assert counted_turn - true_turn < -0.015
    # Integrated with the nominal calibration, the pose is off by about what the errors predict.
    assert odo[0] - tr["x"] == pytest.approx((err.trans_scale - 1.0) * true_dist, abs=0.015)
    assert abs(odo[0] - tr["x"]) > 0.02


def test_perfect_encoders_match_the_truth(hall):
    perfect = OdometryError(trans_scale=1.0, rot_scale=1.0, drift_per_m=0.0, trans_noise=0.0, rot_noise=0.0,
                            rot_noise_per_m=0.0)
    w, odo, _, _ = drive_square_run(hall, seed=1, err=perfect)
    tr = w.truth()
    assert odo[0] == pytest.approx(tr["x"], abs=2e-3) and odo[1] == pytest.approx(tr["y"], abs=2e-3)


def test_encoder_ticks_are_seeded(hall):
    a = drive_square_run(hall, seed=3)[2]
    b = drive_square_run(hall, seed=3)[2]
    c = drive_square_run(hall, seed=4)[2]
    assert a == b
    assert a[-1] != c[-1]


def test_encoder_constants_are_the_profiles():
    assert ENCODER_TICKS_PER_M == P.encoders.ticks_per_m == 10_000
    assert ENCODER_TICKS_PER_RAD == P.encoders.ticks_per_rad == 10_000


def test_odometry_error_is_validated():
    with pytest.raises(ValueError, match="trans_scale"):
        OdometryError(trans_scale=0.0)
    with pytest.raises(ValueError, match="rot_noise"):
        OdometryError(rot_noise=-1.0)


# --------------------------------------------------------------------------------------------------
# Determinism, crowds, solids
# --------------------------------------------------------------------------------------------------

def crowd_run(museum: Museum, seed: int, steps: int = 500) -> dict:
    w = World(museum, seed=seed, visitors=30)
    for k in range(steps):
        w.set_motor(0.5 if k < 250 else 0.2, 0.3 if k % 100 < 50 else -0.2)
        w.step()
    return w.truth() | {"ticks": w.encoder_ticks(), "contacts": list(w.all_contacts)}


def test_same_seed_same_world(bonn):
    a, b, c = crowd_run(bonn, 7), crowd_run(bonn, 7), crowd_run(bonn, 8)
    assert a["pose"] == b["pose"] and a["ticks"] == b["ticks"] and a["contacts"] == b["contacts"]
    assert np.array_equal(a["visitors"], b["visitors"]) and np.array_equal(a["stools"], b["stools"])
    assert a["behaviours"] == b["behaviours"]
    assert not np.array_equal(a["visitors"], c["visitors"])


def test_nothing_passes_through_solids(bonn):
    w = World(bonn, seed=2, visitors=50, mix={"wander": 0.7, "crowd": 0.1, "herd": 0.1, "block": 0.1})
    radii = w.crowd.radius
    for k in range(2000):
        w.set_motor(0.6, 0.4 * math.sin(k / 80.0))
        w.step()
        if k % 250 == 0:
            tr = w.truth()
            clear = solid_clearance(bonn, tr["visitors"])
            assert (clear > radii - 0.03).all(), clear.min()
    tr = w.truth()
    assert solid_clearance(bonn, np.array([[tr["x"], tr["y"]]]))[0] > P.radius - 0.03
    assert (solid_clearance(bonn, tr["visitors"]) > radii - 0.03).all()
    assert (solid_clearance(bonn, tr["stools"]) > 0.0).all()


def test_geometry_is_updated_in_place(bonn):
    w = World(bonn, seed=1, visitors=5)
    circles, cls, ids = w.geometry()
    assert circles.shape == (5 + len(bonn.stools), 3) and circles.dtype == np.float64
    assert cls.dtype == np.int32
    assert list(cls) == [world_mod.PERSON] * 5 + [world_mod.STOOL] * len(bonn.stools)
    assert list(ids) == list(range(5)) + list(range(len(bonn.stools)))
    before = circles.copy()
    run(w, 1.0)
    again = w.geometry()
    assert again[0] is circles
    assert not np.array_equal(before[:5, :2], circles[:5, :2])
    assert np.array_equal(circles[:5, :2], w.truth()["visitors"])


def test_classes_match_the_sensors():
    from sim import sensors
    assert (world_mod.PERSON, world_mod.STOOL) == (sensors.PERSON, sensors.STOOL)


def test_bad_arguments(hall):
    with pytest.raises(ValueError, match="dt"):
        World(hall, dt=0.0)
    with pytest.raises(ValueError, match="mix"):
        World(hall, visitors=3, mix={"dance": 1.0})
    w = World(hall)
    with pytest.raises(ValueError):
        w.set_motor(float("inf"), 0.0)
    with pytest.raises(ValueError, match="dt"):
        w.step(-1.0)
