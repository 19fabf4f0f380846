"""Physical behaviour of the simulated lasers, sonar ring and infrared (what a robot engineer expects)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from shared.robot import DEFAULT_ROBOT
from sim import sensors
from sim.sensors import EXHIBIT, GLASS, PERSON, PLATE, STOOL, WALL, Infrared, Laser, Sonar

R = DEFAULT_ROBOT.radius
NO_CIRCLES = (np.zeros((0, 3)), np.zeros(0, dtype=np.int32))


def wall(x, half=20.0):
    """A vertical segment at x spanning y in [-half, half]."""
    return [x, -half, x, half]


def world(*segs_and_cls, circles=()):
    segs = np.array([s for s, _ in segs_and_cls], dtype=np.float64).reshape(-1, 4)
    seg_cls = np.array([c for _, c in segs_and_cls], dtype=np.int32)
    circ = np.array([c for c, _ in circles], dtype=np.float64).reshape(-1, 3)
    circ_cls = np.array([k for _, k in circles], dtype=np.int32)
    return segs, seg_cls, circ, circ_cls


def rotated_wall(dist_from_rim, incidence, half_length=4.0):
    """A wall crossing the robot's +x axis dist_from_rim beyond the rim, its normal at `incidence`."""
    px = R + dist_from_rim
    ux, uy = -math.sin(incidence), math.cos(incidence)
    return [px - half_length * ux, -half_length * uy, px + half_length * ux, half_length * uy]


def noiseless(spec):
    return dataclasses.replace(spec, dropout_prob=0.0, short_prob=0.0)


def merged(frames):
    front, rear = frames
    return np.concatenate([front, rear]).astype(np.float64) / 1000.0


@pytest.fixture
def rng():
    return np.random.default_rng(1234)


# ---- frames --------------------------------------------------------------------------------------

def test_laser_frames_dtype_length_and_max_range_encoding(rng):
    spec = noiseless(DEFAULT_ROBOT.laser)
    front, rear = Laser(spec).scan((0.0, 0.0, 0.3), *world(), rng)
    for frame in (front, rear):
        assert frame.dtype == np.uint16 and frame.shape == (spec.beams_per_device,)
    assert (front == round(spec.max_range * 1000)).all() and (rear == 10000).all()


def test_laser_frame_order_matches_spec_angles(rng):
    """Beam i of front+rear points at spec.angles()[i]; a person right behind shows in rear beams 84..95."""
    spec = noiseless(DEFAULT_ROBOT.laser)
    front_a, rear_a = sensors.laser_angles(spec)
    np.testing.assert_allclose(np.concatenate([front_a, rear_a]), spec.angles())
    assert front_a[0] == pytest.approx(math.radians(-89.5)) and rear_a[0] == pytest.approx(math.radians(90.5))
    front, rear = Laser(spec).scan((0.0, 0.0, 0.0), *world(circles=[((-3.0, 0.0, 0.3), PERSON)]), rng)
    assert (front == 10000).all()
    assert np.flatnonzero(rear < 10000).tolist() == list(range(rear.size // 2 - 6, rear.size // 2 + 6))


# ---- laser visibility ----------------------------------------------------------------------------

@pytest.mark.parametrize("use_grid", [True, False])
@pytest.mark.parametrize("theta", [0.0, 2.0])
def test_laser_sees_wall_at_right_distance(rng, use_grid, theta):
    """A wall 5 m ahead reads 5 m / cos(beam angle) on the beams that hit it, within noise."""
    laser = Laser(DEFAULT_ROBOT.laser, use_grid=use_grid)
    c, s = math.cos(theta), math.sin(theta)
    # The wall x = 5 in the robot frame, written in the world frame of a robot at (1, 2, theta).
    p0 = (1 + c * 5 + s * 20, 2 + s * 5 - c * 20)
    p1 = (1 + c * 5 - s * 20, 2 + s * 5 + c * 20)
    r = merged(laser.scan((1.0, 2.0, theta), *world(([*p0, *p1], WALL)), rng))
    a = DEFAULT_ROBOT.laser.angles()
    ahead = np.abs(a) < math.radians(60)
    err = r[ahead] - 5.0 / np.cos(a[ahead])
    assert np.median(np.abs(err)) < 0.05
    assert (r[~ahead & (np.abs(a) > math.radians(80))] == 10.0).mean() > 0.95


def test_laser_sees_person_in_front_of_wall(rng):
    laser = Laser(noiseless(DEFAULT_ROBOT.laser))
    r = laser.true_ranges((0, 0, 0), *world((wall(5.0), WALL), circles=[((3.0, 0.0, 0.25), PERSON)]))
    mid = DEFAULT_ROBOT.laser.beams_per_device // 2
    assert r[mid] == pytest.approx(2.75, abs=3e-3) and r[mid - 1] == pytest.approx(2.75, abs=3e-3)
    assert r[mid + 30] == pytest.approx(5.0 / math.cos(math.radians(30.5)), abs=1e-9)


@pytest.mark.parametrize("invisible", [GLASS, PLATE])
def test_laser_reads_wall_behind_glass_or_plate(rng, invisible):
    laser = Laser(DEFAULT_ROBOT.laser)
    scene = world((wall(5.0), WALL), ([3.0, -2.0, 3.0, 2.0], invisible))
    r = merged(laser.scan((0.0, 0.0, 0.0), *scene, rng))
    a = DEFAULT_ROBOT.laser.angles()
    ahead = np.abs(a) < math.radians(30)
    assert np.median(np.abs(r[ahead] - 5.0 / np.cos(a[ahead]))) < 0.05
    assert (np.abs(r[ahead] - 3.0 / np.cos(a[ahead])) < 0.2).sum() <= 1   # at most a spurious reading


def test_laser_sees_stool_and_exhibit():
    laser = Laser(DEFAULT_ROBOT.laser)
    r = laser.true_ranges((0, 0, 0), *world((wall(4.0, half=0.5), EXHIBIT),
                                            circles=[((0.0, 2.0, 0.2), STOOL)]))
    a = DEFAULT_ROBOT.laser.angles()
    assert r[np.argmin(np.abs(a))] == pytest.approx(4.0 / math.cos(math.radians(0.5)))
    assert r[np.argmin(np.abs(a - math.pi / 2))] == pytest.approx(1.8, abs=1e-3)


def test_laser_grid_rebuilds_when_the_world_changes():
    laser = Laser(DEFAULT_ROBOT.laser)
    ahead = DEFAULT_ROBOT.laser.beams_per_device // 2
    segs, seg_cls, circ, circ_cls = world((wall(5.0), WALL))
    assert laser.true_ranges((0, 0, 0), segs, seg_cls, circ, circ_cls)[ahead] == pytest.approx(5.0, abs=1e-3)
    segs[0] = wall(3.0)   # edited in place: the cached grid must notice
    assert laser.true_ranges((0, 0, 0), segs, seg_cls, circ, circ_cls)[ahead] == pytest.approx(3.0, abs=1e-3)
    assert segs.flags.writeable


# ---- sonar ---------------------------------------------------------------------------------------

def sonar_front(segs_and_cls, circles=(), theta=0.0, noise_seed=None):
    sonar = Sonar(DEFAULT_ROBOT.sonar, R)
    scene = world(*segs_and_cls, circles=circles)
    if noise_seed is None:
        return sonar.true_ranges((0.0, 0.0, theta), *scene)[0]
    return float(sonar.scan((0.0, 0.0, theta), *scene, np.random.default_rng(noise_seed))[0])


def test_sonar_sees_glass_head_on_but_not_at_45_degrees():
    spec = DEFAULT_ROBOT.sonar
    assert sonar_front([(rotated_wall(2.0, 0.0), GLASS)]) == pytest.approx(2.0, abs=1e-9)
    assert sonar_front([(rotated_wall(2.0, 0.0), GLASS)], noise_seed=1) == pytest.approx(2.0, abs=0.2)
    assert sonar_front([(rotated_wall(2.0, math.radians(45)), GLASS)]) == spec.max_range
    # Glass is solid to sound: at 45° it deflects the ping, so the wall behind is not heard either.
    assert sonar_front([(rotated_wall(2.0, math.radians(45)), GLASS), (rotated_wall(4.0, 0.0), WALL)]) == (
        spec.max_range)


def test_sonar_sees_wall_at_20_degrees_but_misses_it_at_60():
    spec = DEFAULT_ROBOT.sonar
    # The sub-ray of the 25° cone closest to the wall's normal arrives at 20° - 12.5° = 7.5°.
    expected = 2.0 * math.cos(math.radians(20)) / math.cos(math.radians(7.5))
    assert sonar_front([(rotated_wall(2.0, math.radians(20)), WALL)]) == pytest.approx(expected, abs=1e-9)
    assert sonar_front([(rotated_wall(2.0, math.radians(20)), WALL)], noise_seed=2) == pytest.approx(
        expected, abs=0.25)
    assert sonar_front([(rotated_wall(2.0, math.radians(60)), WALL)]) == spec.max_range
    missed = sonar_front([(rotated_wall(2.0, math.radians(60)), WALL)], noise_seed=3)
    assert missed == np.float32(spec.max_range)


def test_sonar_ignores_plates_and_sees_people_round():
    spec = DEFAULT_ROBOT.sonar
    assert sonar_front([(rotated_wall(1.0, 0.0), PLATE)]) == spec.max_range
    # A person off the axis (but inside the cone) echoes from its nearest point, at normal incidence.
    got = sonar_front([], circles=[((3.0, 0.4, 0.25), PERSON)])
    assert got == pytest.approx(math.hypot(3.0 - R, 0.4) - 0.25, abs=1e-9)


def test_sonar_clips_to_min_range_and_output_dtype(rng):
    spec = DEFAULT_ROBOT.sonar
    out = Sonar(spec, R).scan((0.0, 0.0, 0.0), *world((rotated_wall(0.02, 0.0), WALL)), rng)
    assert out.dtype == np.float32 and out.shape == (spec.count,)
    assert spec.min_range <= out[0] < spec.min_range + 0.1
    assert ((out >= np.float32(spec.min_range)) & (out <= np.float32(spec.max_range))).all()


def test_sonar_transducer_faces_outward_at_its_angle():
    """Transducer k looks along theta + k * 15°: a wall ahead of a robot turned 90° faces transducer 18."""
    sonar = Sonar(DEFAULT_ROBOT.sonar, R)
    r = sonar.true_ranges((0.0, 0.0, math.pi / 2), *world((wall(2.0 + R), WALL)))
    assert np.argmin(r) == 18 and r[18] == pytest.approx(2.0, abs=1e-9)


# ---- infrared ------------------------------------------------------------------------------------

def test_infrared_sees_wall_at_30cm_not_at_80cm_never_glass(rng):
    spec = DEFAULT_ROBOT.infrared
    ir = Infrared(spec, R)
    # The two infrared sensors nearest the heading sit at ±7.5°.
    near = ir.scan((0.0, 0.0, 0.0), *world((wall(R + 0.3), WALL)), rng)
    assert near.dtype == np.float32 and near.shape == (spec.count,)
    front = [0, spec.count - 1]
    expected = (R + 0.3 - R * math.cos(math.radians(7.5))) / math.cos(math.radians(7.5))
    np.testing.assert_allclose(near[front], expected, atol=4 * spec.sigma)
    assert (ir.scan((0.0, 0.0, 0.0), *world((wall(R + 0.8), WALL)), rng) == np.float32(spec.max_range)).all()
    assert (ir.scan((0.0, 0.0, 0.0), *world((wall(R + 0.1), GLASS)), rng) == np.float32(spec.max_range)).all()
    person = ir.scan((0.0, 0.0, 0.0), *world(circles=[((0.0, R + 0.45, 0.25), PERSON)]), rng)
    assert (person < spec.max_range).sum() >= 2


# ---- determinism and noise -----------------------------------------------------------------------

def busy_scene():
    people = [((1.5, 0.5, 0.25), PERSON), ((-1, 1, 0.2), STOOL)]
    return world((wall(4.0), WALL), (wall(-3.0), EXHIBIT), ([-5.0, 3.0, 5.0, 3.0], WALL),
                 ([-5.0, -2.0, 5.0, -2.0], GLASS), circles=people)


@pytest.mark.parametrize("make", [lambda: Laser(DEFAULT_ROBOT.laser), lambda: Sonar(DEFAULT_ROBOT.sonar, R),
                                  lambda: Infrared(DEFAULT_ROBOT.infrared, R)], ids=["laser", "sonar", "ir"])
def test_readings_deterministic_for_a_seed(make):
    pose, scene = (3.6, 0.2, 0.4), busy_scene()   # the wall at x = 4 is within infrared reach
    sensor = make()
    def run(seed):
        out = sensor.scan(pose, *scene, np.random.default_rng(seed))
        return np.concatenate(out) if isinstance(out, tuple) else out
    a, b, c = run(7), run(7), run(8)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_laser_noise_statistics_on_a_wall_at_5m():
    """Over 2,000 scans: mean error < 1 cm and std within 30 % of sigma_fixed + sigma_rel * r."""
    spec = DEFAULT_ROBOT.laser
    laser = Laser(spec)
    scene = world((wall(5.0), WALL))
    truth = laser.true_ranges((0.0, 0.0, 0.0), *scene)
    beams = np.flatnonzero(np.abs(spec.angles()) < math.radians(5))   # ~5 m away
    rng = np.random.default_rng(99)
    readings = np.empty((2000, beams.size))
    n_max = 0
    for i in range(2000):
        r = merged(laser.scan((0.0, 0.0, 0.0), *scene, rng))
        readings[i] = r[beams]
        n_max += int(((r == spec.max_range) & (truth < spec.max_range)).sum())
    sigma = spec.sigma_fixed + spec.sigma_rel * truth[beams]
    err = readings - truth[beams]
    good = np.abs(err) < 5 * sigma     # dropouts and spurious short readings are not Gaussian
    assert good.mean() > 0.99
    assert abs(err[good].mean()) < 0.01
    assert abs(err[good].std() / (spec.sigma_fixed + spec.sigma_rel * 5.0) - 1.0) < 0.3
    assert abs((err / sigma)[good].std() - 1.0) < 0.3
    # Dropouts read max range; there are about dropout_prob of them among the wall's beams.
    n_wall = 2000 * int((truth < spec.max_range).sum())
    assert 0.5 * spec.dropout_prob < n_max / n_wall < 1.5 * spec.dropout_prob


def test_class_codes_extend_the_museum_loader():
    from shared import museum
    assert (museum.WALL, museum.EXHIBIT, museum.GLASS, museum.PLATE) == (WALL, EXHIBIT, GLASS, PLATE)
    assert len({WALL, EXHIBIT, GLASS, PLATE, PERSON, STOOL}) == sensors.N_CLASSES == 6


def test_laser_on_the_default_museum_sees_its_walls():
    """On the real museum, a scan from home hits something on most beams, all within range."""
    from shared.museum import load_default_museum, static_segments
    m = load_default_museum()
    segs, seg_cls = static_segments(m)
    laser = Laser(DEFAULT_ROBOT.laser)
    grid = laser.true_ranges(m.home, segs, seg_cls, *NO_CIRCLES)
    brute = Laser(DEFAULT_ROBOT.laser, use_grid=False).true_ranges(m.home, segs, seg_cls, *NO_CIRCLES)
    np.testing.assert_array_equal(grid, brute)
    assert (grid > 0.3).all() and (grid < DEFAULT_ROBOT.laser.max_range).mean() > 0.5


def test_masks_document_what_each_sensor_sees():
    bits = lambda m: {c for c in range(sensors.N_CLASSES) if m >> c & 1}
    assert bits(sensors.LASER_MASK) == {WALL, EXHIBIT, PERSON, STOOL}
    assert bits(sensors.SONAR_MASK) == {WALL, EXHIBIT, GLASS, PERSON, STOOL}
    assert bits(sensors.IR_MASK) == {WALL, EXHIBIT, PERSON, STOOL}


@pytest.mark.parametrize("segs, seg_cls, circles, circ_cls", [
    (np.zeros((2, 3)), np.zeros(2), *NO_CIRCLES),
    (np.zeros((2, 4)), np.zeros(3), *NO_CIRCLES),
    (np.full((1, 4), np.nan), np.zeros(1), *NO_CIRCLES),
    (np.zeros((1, 4)), np.array([9]), *NO_CIRCLES),
    (np.zeros((0, 4)), np.zeros(0), np.array([[1.0, 1.0, 0.0]]), np.array([PERSON])),
])
def test_bad_world_arrays_raise_value_error(segs, seg_cls, circles, circ_cls, rng):
    with pytest.raises(ValueError):
        Laser(DEFAULT_ROBOT.laser).scan((0, 0, 0), segs, seg_cls, circles, circ_cls, rng)
    with pytest.raises(ValueError):
        Sonar(DEFAULT_ROBOT.sonar, R).scan((0, 0, 0), segs, seg_cls, circles, circ_cls, rng)
