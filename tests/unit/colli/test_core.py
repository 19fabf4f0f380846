"""µDWA's core (§4.1): window, constraints, choice, real and virtual obstacle points, eq. 24."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.colli import core
from services.colli.core import DwaParams, Obstacles
from shared.geometry import GridSpec
from shared.museum import CadMap, cad_map, load_default_museum
from shared.polygons import distance_to_segments

P = DwaParams()
DV = P.acc_trans * P.dt      # 0.175 m/s per cycle
DW = P.acc_rot * P.dt        # 30 deg/s per cycle


def pts(xy, radius=P.obstacle_radius, kind=core.LASER) -> Obstacles:
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    return Obstacles(xy, np.full(len(xy), radius), np.full(len(xy), kind, dtype=np.uint8))


# ------------------------------------------------------------------------------------------------
# The dynamic window and the torque constraint

def test_dynamic_window_hand_computed():
    w = core.dynamic_window(0.5, 0.0, P)
    assert (w.v_lo, w.v_hi) == pytest.approx((0.5 - DV, 0.5 + DV))
    assert (w.w_lo, w.w_hi) == pytest.approx((-DW, DW))
    w = core.dynamic_window(0.0, P.w_max, P)                     # at rest, spinning at the limit
    assert (w.v_lo, w.v_hi, w.w_hi) == pytest.approx((0.0, DV, P.w_max))
    assert w.w_lo == pytest.approx(P.w_max - DW)
    w = core.dynamic_window(0.85, 0.0, P)                        # near v_max
    assert w.v_hi == pytest.approx(P.v_max)
    w = core.dynamic_window(0.8, 0.0, P, v_limit=0.3)            # a lower limit than one cycle can reach
    assert w.v_lo == w.v_hi == pytest.approx(0.8 - DV)
    w = core.dynamic_window(0.35, 0.0, P, v_limit=0.3)
    assert (w.v_lo, w.v_hi) == pytest.approx((0.35 - DV, 0.3))
    with pytest.raises(core.InvalidReading):
        core.dynamic_window(float("nan"), 0.0, P)


def test_controlled_stop_decelerates_at_the_torque_limit():
    assert core.controlled_stop(0.5, 0.3, P) == pytest.approx((0.5 - DV, 0.0))
    assert core.controlled_stop(0.1, -1.0, P) == pytest.approx((0.0, -1.0 + DW))
    v, w, n = 0.8, 1.2, 0
    while (v, w) != (0.0, 0.0):
        v, w = core.controlled_stop(v, w, P)
        n += 1
    assert n == 5            # 0.8 m/s takes ceil(0.8 / 0.175) = 5 cycles; 1.2 rad/s takes 3


def test_braking_need_hand_computed():
    b = P.brake_factor * P.acc_trans
    assert P.braking_need(0.8, 0.0) == pytest.approx(0.8 * 0.25 + 0.8 * 0.8 / (2 * b))
    # turning fast at low speed: the rotation sets the stopping time, the arc is still v * t / 2
    t_stop = 1.5 / (P.brake_factor * P.acc_rot)
    assert P.braking_need(0.2, 1.5) == pytest.approx(0.2 * 0.25 + 0.5 * 0.2 * t_stop)
    assert P.braking_need(0.0, 1.5) == 0.0


def test_params_are_validated():
    with pytest.raises(core.InvalidParameters, match="acc_trans"):
        DwaParams(acc_trans=0.0)
    with pytest.raises(core.InvalidParameters, match="window_n_v"):
        DwaParams(window_n_v=1)
    with pytest.raises(core.InvalidParameters, match="people_cone"):
        DwaParams(people_cone=math.pi / 2 + 0.01)
    with pytest.raises(core.InvalidParameters, match="brake_factor"):
        DwaParams(brake_factor=1.5)


# ------------------------------------------------------------------------------------------------
# Safety and choice

def test_wall_ahead_rules_out_fast_straight_motion():
    obs = pts([[1.0, y] for y in np.linspace(-1.5, 1.5, 31)])     # a wall 1 m ahead
    vs, ws = np.array([0.0, 0.2, 0.4, 0.6, 0.8]), np.array([0.0])
    ev = core.evaluate(vs, ws, obs, np.array([3.0, 0.0]), P)
    free = 1.0 - P.obstacle_radius
    assert ev.dist[1:, 0] == pytest.approx(free)
    need = np.array([P.braking_need(v, 0.0) for v in vs])
    assert np.array_equal(ev.admissible[:, 0], need <= free + 1e-9)
    assert ev.admissible[0, 0] and not ev.admissible[-1, 0]


def test_choice_is_in_the_window_and_admissible_on_random_scenes():
    rng = np.random.default_rng(1)
    for _ in range(40):
        xy = rng.uniform(-3, 3, (int(rng.integers(0, 60)), 2))
        xy = xy[np.hypot(xy[:, 0], xy[:, 1]) > 0.4]
        v, w = float(rng.uniform(0, 0.9)), float(rng.uniform(-1.5, 1.5))
        d = core.decide(v, w, pts(xy), rng.uniform(-4, 4, 2), float(rng.uniform(0.3, 0.9)), P)
        assert d.window.contains(d.v, d.w) or (d.v == 0.0 and d.window.w_lo <= d.w <= d.window.w_hi)
        if d.reason == "":
            i = int(np.argmin(np.abs(d.local.vs - d.v)))
            j = int(np.argmin(np.abs(d.local.ws - d.w)))
            assert d.local.admissible[i, j]
            assert P.braking_need(d.v, d.w) <= d.clearance + 1e-9
        else:
            assert d.reason.startswith("no admissible") and d.v == 0.0     # braking: the drive toward 0


def test_heading_turns_toward_the_target_and_avoids_the_obstacle():
    d = core.decide(0.0, 0.0, Obstacles.empty(), np.array([0.0, 2.0]), 0.8, P)     # target on the left
    assert d.w > 0
    d = core.decide(0.0, 0.0, Obstacles.empty(), np.array([0.0, -2.0]), 0.8, P)
    assert d.w < 0
    d = core.decide(0.5, 0.0, Obstacles.empty(), np.array([5.0, 0.0]), 0.8, P)      # free ahead: speed up
    assert d.v == pytest.approx(0.5 + DV) and abs(d.w) < 0.05


def rollout(posts_world, goal, seconds=12.0, params=P):
    """An ideal robot (it reaches each command within the cycle) driven by decide(); returns its path."""
    pose, v, w = np.array([0.0, 0.0, 0.0]), 0.6, 0.0
    path = [pose.copy()]
    for _ in range(int(seconds / params.dt)):
        obs = pts(core.world_to_robot(pose, np.asarray(posts_world, dtype=float)))
        target = core.world_to_robot(pose, np.asarray([goal], dtype=float))[0]
        d = core.decide(v, w, obs, target, 0.8, params)
        assert d.window.contains(d.v, d.w)
        v, w = d.v, d.w
        for _ in range(10):          # the arc, in small steps
            h = params.dt / 10
            pose = pose + [v * h * math.cos(pose[2]), v * h * math.sin(pose[2]), w * h]
            path.append(pose.copy())
    return np.array(path)


def _gap(path, posts):
    posts = np.asarray(posts, dtype=float)
    return np.hypot(path[:, None, 0] - posts[None, :, 0], path[:, None, 1] - posts[None, :, 1]).min()


def test_a_post_beside_the_way_is_passed_without_contact():
    """A post half in the way: the robot swerves round it and goes on to its target (§4.1.1)."""
    posts = [[2.0, 0.2], [2.0, 0.3], [2.05, 0.25]]
    path = rollout(posts, (6.0, 0.0))
    assert _gap(path, posts) > P.radius                          # never touched
    assert np.hypot(path[-1, 0] - 6.0, path[-1, 1]) < 0.6        # and got there


def test_a_post_dead_ahead_stops_the_robot_short_of_it():
    """Straight on to a target behind a post: the DWA alone stops in front (a local minimum; the
    planner's detour, §4.2, leads round it), it never drives into it."""
    posts = [[2.0, 0.0], [2.0, 0.05], [2.05, -0.05]]
    path = rollout(posts, (6.0, 0.0))
    assert _gap(path, posts) > P.radius
    assert path[-1, 0] < 2.0 - P.radius


def test_no_target_stops_under_control_and_everything_blocked_brakes():
    d = core.decide(0.6, 0.4, Obstacles.empty(), None, 0.8, P)
    assert (d.v, d.w) == pytest.approx((0.6 - DV, 0.0)) and d.reason == "no target"
    # a ring of points all round at 0.5 m: nothing but braking is safe
    a = np.linspace(-math.pi, math.pi, 72, endpoint=False)
    ring = pts(np.column_stack([0.5 * np.cos(a), 0.5 * np.sin(a)]))
    d = core.decide(0.6, 0.0, ring, np.array([3.0, 0.0]), 0.8, P)
    assert d.reason.startswith("no admissible") and d.v == 0.0


def test_a_robot_pushed_toward_a_person_commands_zero_not_the_push():
    """Visitors push the standing robot forward at 0.4 m/s toward a person 0.1 m ahead of its rim: no velocity
    is admissible, and the command is 0, not the window's lowest speed 0.4 - 0.175 m/s (with which the drive
    itself would carry on into the person)."""
    person = pts([[P.radius + 0.1, 0.0], [P.radius + 0.1, 0.1], [P.radius + 0.1, -0.1]])
    d = core.decide(0.4, 0.0, person, np.array([3.0, 0.0]), 0.8, P)
    assert d.window.v_lo == pytest.approx(0.4 - DV)
    assert d.reason.startswith("no admissible") and d.v == 0.0


def test_touching_from_behind_does_not_block_driving_off():
    behind = pts([[-0.3, 0.0]])
    d = core.decide(0.0, 0.0, behind, np.array([3.0, 0.0]), 0.8, P)
    assert d.v == pytest.approx(DV)
    ahead = pts([[0.3, 0.0]])
    ev = core.evaluate(np.array([0.1]), np.array([0.0]), ahead, None, P)
    assert not ev.admissible.any()


def test_a_visitor_leaning_on_the_side_blocks_only_motion_toward_them():
    """A point inside its radius beside the robot: driving on or turning away stays possible, turning into it
    does not (the robot may come only touch_tolerance closer than it already is)."""
    side = pts([[0.05, 0.29]])                                   # 3 cm from the rim, left, a little ahead
    assert core.effective_radius(side, P) == pytest.approx([math.hypot(0.05, 0.29) - P.touch_tolerance])
    vs, ws = np.array([0.3]), np.array([-1.0, 0.0, 1.0])
    ev = core.evaluate(vs, ws, side, np.array([3.0, 0.0]), P)
    assert ev.admissible[0, 0] and ev.admissible[0, 1]            # right turn, straight on
    assert not ev.admissible[0, 2]                                # into the visitor
    # a point within half the radius of the centre (a hypothesis inside a solid) keeps its radius
    core_pt = pts([[0.1, 0.0]])
    assert core.effective_radius(core_pt, P) == pytest.approx([P.obstacle_radius])
    assert not core.evaluate(vs, ws, core_pt, None, P).admissible.any()


# ------------------------------------------------------------------------------------------------
# Real readings as obstacle points

def test_laser_points_filter_and_motion():
    a = np.radians(np.arange(-90, 90, 1.0))
    r = np.full(len(a), 2.0)
    r[10] = 0.7            # a spurious short reading: no neighbour confirms it
    r[50] = 10.0           # no return
    r[60] = 0.1            # inside the robot's body
    r[100:104] = 1.0       # a real narrow obstacle over 4 beams
    obs = core.laser_points(r, a, 10.0, DwaParams(spacing=0.0))
    d = np.hypot(obs.xy[:, 0], obs.xy[:, 1])
    assert not np.isclose(d, 0.7).any() and not np.isclose(d, 0.1).any() and (d < 9).all()
    assert np.isclose(d, 1.0).sum() == 4 and len(obs) == len(a) - 3 and (obs.kind == core.LASER).all()
    # thinned along the contour, the same scan keeps far fewer points
    assert len(core.laser_points(r, a, 10.0, P)) < 0.6 * len(obs)
    # a reading taken before the robot moved 0.5 m forward lies 0.5 m closer now
    one = core.laser_points(np.array([2.0, 2.0, 2.0]), np.array([-0.01, 0.0, 0.01]), 10.0,
                            DwaParams(spacing=0.0), motion=np.array([-0.5, 0.0, 0.0]))
    assert one.xy[1] == pytest.approx([1.5, 0.0])
    # and one taken before it turned 90 degrees left now lies to its right
    one = core.laser_points(np.array([2.0, 2.0, 2.0]), np.array([-0.01, 0.0, 0.01]), 10.0,
                            DwaParams(spacing=0.0), motion=np.array([0.0, 0.0, -math.pi / 2]))
    assert one.xy[1] == pytest.approx([0.0, -2.0], abs=1e-12)
    with pytest.raises(core.InvalidReading):
        core.laser_points(np.ones(3), np.ones(4), 10.0, P)


def test_ring_and_tactile_points_hand_computed():
    rim = P.radius
    obs = core.ring_points(np.array([1.0, 6.5]), np.array([0.0, math.pi]), 6.5, P, core.INFRARED)
    assert obs.xy == pytest.approx(np.array([[rim + 1.0, 0.0]]))          # measured from the rim; 6.5 = no echo
    cone = math.radians(20)
    obs = core.ring_points(np.array([2.0]), np.array([math.pi / 2]), 6.5, P, core.SONAR, cone=cone, n_arc=3)
    expect = [[2.0 * math.cos(math.pi / 2 + o), rim + 2.0 * math.sin(math.pi / 2 + o)]
              for o in (-cone / 2, 0, cone / 2)]
    assert obs.xy == pytest.approx(np.array(expect)) and (obs.kind == core.SONAR).all()
    tac = core.tactile_points(np.array([True, False, False, True]), np.array([0, 1, 2, 3]) * math.pi / 2, P)
    assert tac.xy == pytest.approx(np.array([[rim, 0.0], [0.0, -rim]]), abs=1e-12)


def test_merge_drops_points_beyond_reach():
    m = core.merge([pts([[1.0, 0.0], [3.0, 0.0]]), pts([[0.0, 2.0]], radius=0.1, kind=core.BOUNDARY)], 2.5)
    assert len(m) == 2 and m.count(core.BOUNDARY) == 1 and m.count(core.LASER) == 1


# ------------------------------------------------------------------------------------------------
# Virtual sensors (§4.1.2)

def _box_map(res=0.05):
    """A 6 x 6 m map with an invisible 1 m box centred at (3, 4) and a boundary 0.5 m inside the edge."""
    grid = GridSpec(0.0, 0.0, res, int(6 / res), int(6 / res))
    xs, ys = grid.cell_centers()
    invisible = (np.abs(xs - 3.0) <= 0.5) & (np.abs(ys - 4.0) <= 0.5)
    outside = (xs < 0.5) | (xs > 5.5) | (ys < 0.5) | (ys > 5.5)
    return CadMap(grid, np.zeros(grid.shape, bool), invisible, outside)


def test_virtual_reading_of_a_certain_pose_is_the_ideal_distance():
    vs = core.CadVirtualSensors.from_cad(_box_map(), beams=360, max_range=4.0)
    r = vs.readings(np.array([[3.0, 2.0, math.pi / 2, 1.0]]))       # facing the box, 1.5 m from its face
    ahead = int(np.argmin(np.abs(r.angles)))
    assert r.solid[ahead] == pytest.approx(1.5, abs=0.05)
    behind = int(np.argmin(np.abs(np.abs(r.angles) - math.pi)))
    assert r.solid[behind] == pytest.approx(2.0, abs=1e-3)            # nothing but the map's edge behind
    assert r.boundary[behind] == pytest.approx(1.5, abs=0.05)          # the boundary at y = 0.5
    obs = r.obstacles(P)
    assert obs.count(core.VIRTUAL) > 0 and obs.count(core.BOUNDARY) > 0
    assert (obs.radius[obs.kind == core.BOUNDARY] == P.boundary_clearance).all()


def test_uncertain_belief_shrinks_virtual_readings_fig19():
    """Fig. 19: the more uncertain the belief, the shorter the conservative reading; it underestimates."""
    vs = core.CadVirtualSensors.from_cad(_box_map(), beams=360, max_range=4.0)
    true = np.array([3.0, 2.0, math.pi / 2])
    certain = vs.readings(np.array([[*true, 1.0]]))
    rng = np.random.default_rng(0)
    spread = np.column_stack([true[0] + rng.uniform(-0.5, 0.5, 40), true[1] + rng.uniform(-0.5, 0.5, 40),
                              np.full(40, true[2]), np.full(40, 0.5 / 40)])
    uncertain = vs.readings(np.vstack([[*true, 0.5], spread]))       # 50 % of the mass spread over +-0.5 m
    ahead = int(np.argmin(np.abs(certain.angles)))
    assert uncertain.solid[ahead] < certain.solid[ahead] - 0.2
    assert (uncertain.solid <= certain.solid + 1e-9).all()
    # eq. 24: with >= 99 % of the belief's mass the true distance is at least the reading
    ideal = vs.cast(spread[:, :3], vs.solid_occ, vs._solid_clear)
    assert ((ideal >= uncertain.solid[None, :] - 1e-9).mean(axis=0) >= 0.98).all()
    # the maximum-likelihood pose (eq. 20) would ignore the uncertainty: it reads as if certain
    ml = vs.readings(np.array([[*true, 1.0]]))
    assert ml.solid[ahead] == certain.solid[ahead]


def test_hypotheses_beyond_the_boundary_are_left_out_of_it():
    vs = core.CadVirtualSensors.from_cad(_box_map(), beams=36, max_range=4.0)
    inside = vs.readings(np.array([[1.0, 1.0, 0.0, 1.0]]))
    assert inside.boundary.min() == pytest.approx(0.5, abs=0.06)
    out = vs.readings(np.array([[0.2, 0.2, 0.0, 1.0]]))
    assert (out.boundary == 4.0).all()
    mixed = vs.readings(np.array([[0.2, 0.2, 0.0, 0.5], [1.0, 1.0, 0.0, 0.5]]))
    assert mixed.boundary == pytest.approx(inside.boundary)


def test_no_virtual_sensors_is_the_baseline():
    assert core.NoVirtualSensors().readings(np.array([[1.0, 1.0, 0.0, 1.0]])) is None


def test_hypotheses_are_validated_and_moved():
    with pytest.raises(core.InvalidReading):
        core.check_hypotheses(np.ones((3, 3)))
    with pytest.raises(core.InvalidReading):
        core.check_hypotheses(np.array([[0.0, 0.0, np.nan, 1.0]]))
    assert core.check_hypotheses(np.zeros((0, 4))) is None
    h = core.move_hypotheses(np.array([[1.0, 2.0, math.pi / 2, 0.3]]), np.array([1.0, 0.0, math.pi / 2]))
    assert h[0] == pytest.approx([1.0, 3.0, -math.pi, 0.3])    # 1 m forward while facing north, then turned


def test_conservative_reading_wrapper_validates():
    with pytest.raises(core.InvalidReading):
        core.conservative_reading(np.ones((2, 3)), np.ones(3))
    with pytest.raises(core.InvalidParameters):
        core.conservative_reading(np.ones((2, 3)), np.ones(2), confidence=1.0)
    assert core.conservative_reading(np.array([[1.0], [2.0]]), np.zeros(2)) == pytest.approx([1.0])


@pytest.fixture(scope="module")
def bonn_cad():
    return cad_map(load_default_museum(), 0.05)


def test_glass_case_in_the_bonn_museum_is_seen_only_by_virtual_sensors(bonn_cad):
    # case-ct-images: a 1 x 0.6 m glass case centred at (14.3, 4.9); the robot 1.2 m south of it, facing it
    sensors = core.CadVirtualSensors.from_cad(bonn_cad, max_range=2.85)
    r = sensors.readings(np.array([[14.3, 3.7, math.pi / 2, 1.0]]))
    ahead = int(np.argmin(np.abs(r.angles)))
    assert 0.7 < r.solid[ahead] < 1.0
    assert (r.boundary == 2.85).all()          # far from the boundary


def test_known_solids_tell_people_from_walls(bonn_cad):
    known = core.KnownSolids.from_cad(bonn_cad)
    # a point on the outer wall's face (x = 0.1) is explained; one in the open hall is not
    assert known.unexpected(np.array([[0.12, 10.0], [10.0, 10.0], [-50.0, 0.0]]), 0.3).tolist() == [False, True,
                                                                                                    False]


# ------------------------------------------------------------------------------------------------
# Target and speed limits

def test_speed_limit_by_people_goal_and_heading():
    assert core.speed_limit(0.8, P) == 0.8
    assert core.speed_limit(1.5, P) == P.v_max
    assert core.speed_limit(0.8, P, people_v=0.35) == pytest.approx(0.35)
    assert core.speed_limit(0.8, P, people_v=-1.0) == 0.0
    assert core.speed_limit(0.8, P, goal_dist=0.25) == pytest.approx(math.sqrt(P.acc_trans * 0.25))
    assert core.speed_limit(0.8, P, goal_dist=0.0) == pytest.approx(P.goal_creep)
    assert core.speed_limit(0.1, P, people_v=0.3) == 0.1             # already slower than people demand
    assert core.speed_limit(0.8, P, making_way=True) == pytest.approx(P.yield_speed)   # edging away from a press
    assert core.speed_limit(0.8, P, people_v=0.1, making_way=True) == pytest.approx(0.1)
    # a target off to the side: beyond 45 degrees slower the farther from straight ahead, none beyond 90
    # degrees (it turns on the spot)
    assert core.speed_limit(0.8, P, target=np.array([2.0, 0.0])) == pytest.approx(0.8)
    assert core.speed_limit(0.8, P, target=np.array([1.0, 1.0])) == pytest.approx(0.8)
    side = np.array([math.cos(math.radians(70)), math.sin(math.radians(70))])
    assert core.speed_limit(0.8, P, target=side) == pytest.approx(P.v_max * math.cos(math.radians(70)) / math.sqrt(0.5))
    assert core.speed_limit(0.8, P, target=np.array([-1.0, 0.5])) == 0.0


def test_same_route_tells_a_different_detour():
    straight = np.column_stack([np.linspace(0, 6, 61), np.zeros(61)])
    assert core.same_route(straight, straight[5:] + [0.0, 0.3], 3.0, 1.0)     # further on, a little aside
    left = np.column_stack([np.linspace(0, 3, 31), np.linspace(0, 3, 31)])
    assert not core.same_route(straight, left, 3.0, 1.0)                       # the other way round
    # compared from where the robot is now (b's start), not from where a began
    assert core.same_route(straight, straight[40:], 3.0, 0.01)
    assert not core.same_route(straight, np.zeros((0, 2)), 3.0, 1.0)


def test_visible_target_stays_in_plain_view():
    path = np.column_stack([np.linspace(0, 3, 31), np.zeros(31)])
    assert core.visible_target(path, Obstacles.empty(), 1.2) == pytest.approx([1.2, 0.0])
    # a path bending round a corner the robot cannot see past: the target stops short of the corner
    bend = np.vstack([np.column_stack([np.linspace(0, 1, 11), np.zeros(11)]),
                      np.column_stack([np.ones(10), np.linspace(0.1, 1.0, 10)])])
    corner = pts([[0.7, 0.45]])
    t = core.visible_target(bend, corner, 1.5)
    seg_dist = distance_to_segments(corner.xy, np.array([[0.0, 0.0, *t]]))[0, 0]
    assert seg_dist >= P.obstacle_radius and t[1] < 0.5
    assert core.visible_target(bend, Obstacles.empty(), 1.5)[1] > 0.5         # unobstructed: further on
    # nothing in view at all: the nearest point at least MIN_TARGET ahead (never one under the robot)
    wall = pts([[0.35, y] for y in np.linspace(-1, 1, 21)])
    t = core.visible_target(path, wall, 1.2)
    assert t == pytest.approx([core.MIN_TARGET, 0.0])
    assert core.visible_target(np.array([[0.1, 0.0]]), Obstacles.empty(), 1.2) == pytest.approx([0.1, 0.0])


def test_boundary_along_a_bearing(bonn_cad):
    """The operational boundary of the Bonn hall runs along y = 0.35 m in the south: from (10, 2) facing east
    it lies 1.65 m to the right (bearing -90 degrees), and nowhere within 3 m straight ahead."""
    vs = core.CadVirtualSensors.from_cad(bonn_cad)
    pose = np.array([10.0, 2.0, 0.0])
    assert vs.boundary_along(pose, -math.pi / 2, 3.0) == pytest.approx(1.65, abs=2 * bonn_cad.grid.resolution)
    assert vs.boundary_along(pose, 0.0, 3.0) == 3.0
    assert core.CadVirtualSensors.from_cad(bonn_cad, boundary=False).boundary_along(pose, -math.pi / 2, 3.0) == 3.0


def test_laser_points_reach():
    angles = np.radians(np.arange(-2.0, 3.0))
    far = np.full(5, 4.0)
    assert len(core.laser_points(far, angles, 10.0, P)) == 0                       # beyond the evaluation's reach
    assert len(core.laser_points(far, angles, 10.0, P, reach=5.0)) >= 2             # watched from further off


def test_people_holding_the_robot_are_named_not_silent():
    p = core.DwaParams()
    assert core.people_hold(0.0, 0.8, 0.0, p) == "waiting for people 0.8 m ahead to make way"
    assert core.people_hold(0.0, math.inf, 0.02, p) == "waiting for people ahead to make way"
    assert core.people_hold(0.5, 0.8, 0.0, p) == ""              # they allow it to drive on
    assert core.people_hold(0.0, 0.8, 0.4, p) == ""              # still braking: the DWA says why if it must
