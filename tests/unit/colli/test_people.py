"""Reaction to people (§5.3): nearest person ahead, where people are heading, bracing against pushes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.colli import core, people
from services.colli.core import DwaParams, Obstacles
from services.colli.people import PeopleWatch
from shared.museum import cad_map, load_default_museum
from shared.people import cluster_endpoints, match_nearest

P = DwaParams()
P0 = DwaParams(people_turn=0.0)


def pts(xy, radius=P.obstacle_radius, kind=core.LASER) -> Obstacles:
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    return Obstacles(xy, np.full(len(xy), radius), np.full(len(xy), kind, dtype=np.uint8))


def test_nearest_person_ahead_and_in_the_way():
    assert people.nearest_person(np.array([[-1.0, 0.0], [1.0, 0.5]]), P) == pytest.approx(math.sqrt(1.25) - P.radius)
    assert people.nearest_person(np.array([[-1.0, 0.0]]), P) == math.inf                     # behind
    assert people.nearest_person(np.array([[0.5, P.people_corridor + 0.1]]), P) == math.inf   # beside the way
    assert people.nearest_person(np.zeros((0, 2)), P) == math.inf


def test_people_grouping_splits_at_gaps_and_wraps():
    """colli groups its unexpected laser points with the shared definition (gap 0.2 m)."""
    xy = np.array([[1.0, 0.0], [1.0, 0.1], [1.0, 0.2], [2.0, 2.0], [2.0, 2.1], [1.0, -0.1]])
    labels = cluster_endpoints(xy, 0.2)
    assert labels.tolist() == [0, 0, 0, 1, 1, 0]          # the last point closes the first person's contour
    assert cluster_endpoints(np.zeros((0, 2)), 0.2).shape == (0,)
    assert cluster_endpoints(np.array([[0.0, 0.0], [5.0, 0.0]]), 0.2).tolist() == [0, 1]


def test_people_matching_one_to_one_nearest_first():
    prev = np.array([[0.0, 0.0], [1.0, 0.0]])
    cur = np.array([[0.9, 0.0], [0.1, 0.0], [5.0, 5.0]])
    assert match_nearest(prev, cur, 0.5).tolist() == [1, 0, -1]
    # two candidates for one previous person: the nearer one continues it
    assert match_nearest(prev[:1], np.array([[0.3, 0.0], [0.1, 0.0]]), 0.5).tolist() == [-1, 0]
    assert match_nearest(np.zeros((0, 2)), cur, 0.5).tolist() == [-1, -1, -1]


def test_stop_short_speed_hand_computed():
    """The radial rule alone (people_turn 0: nobody ahead is taken to turn round)."""
    P = P0
    a, t = P.brake_factor * P.acc_trans, P.reaction
    # a person standing 1 m ahead of the rim: v T + v^2 / 2a = 1 - margin
    g = 1.0 - P.people_margin
    v = (-t + math.sqrt(t * t + 2 * g / a)) * a
    ahead = np.array([[1.0 + P.radius, 0.0]])
    assert people.stop_short_speed(ahead, np.zeros((1, 2)), P) == pytest.approx(v)
    # walking away is no faster than standing (they may stop); walking toward the robot slows it
    assert people.stop_short_speed(ahead, np.array([[1.0, 0.0]]), P) == pytest.approx(v)
    coming = people.stop_short_speed(ahead, np.array([[-1.0, 0.0]]), P)
    assert coming == pytest.approx((-(t + 1.0 / a) + math.sqrt((t + 1.0 / a) ** 2 + 2 * (g - t) / a)) * a)
    assert coming < 0.5 * v
    # already within the margin, or so fast they arrive within the reaction time: stand
    assert people.stop_short_speed(np.array([[P.radius + 0.02, 0.0]]), np.zeros((1, 2)), P) == 0.0
    assert people.stop_short_speed(np.array([[P.radius + 0.3, 0.0]]), np.array([[-2.0, 0.0]]), P) == 0.0
    # ahead but off the line: the robot's own travel brings the point no nearer than its offset |y|
    x, y = 0.8, 0.2
    d = x - math.sqrt((P.radius + P.people_margin) ** 2 - y * y)      # travel that leaves the margin
    v_off = (-t + math.sqrt(t * t + 2 * d / a)) * a
    assert people.stop_short_speed(np.array([[x, -y]]), np.zeros((1, 2)), P) == pytest.approx(v_off, rel=1e-9)
    rho = math.hypot(x, y)                  # the bearing's share of the travel would have allowed less
    assert v_off > (-t + math.sqrt(t * t + 2 * (rho - P.radius - P.people_margin) * rho / x / a)) * a
    # standing beside the way, the line passing it by more than the margin: no limit; walking toward it: a limit
    side = np.array([[0.6, P.radius + P.people_margin + 0.02]])
    assert people.stop_short_speed(side, np.zeros((1, 2)), P) == math.inf
    assert people.stop_short_speed(side, np.array([[0.0, -1.0]]), P) < 0.5
    # within the margin close beside (the line passes it): driving on is no nearer than a touch; ahead: stand
    close = np.array([[0.05, P.radius + 0.03]])
    assert people.stop_short_speed(close, np.zeros((1, 2)), P) == math.inf
    assert people.stop_short_speed(np.array([[0.2, P.radius - 0.05]]), np.zeros((1, 2)), P) == 0.0
    # beside, behind or far: no limit
    beside = np.array([[0.0, 0.5], [-1.0, 0.0], [P.radius + P.people_slow + 0.1, 0.0]])
    assert people.stop_short_speed(beside, np.array([[0.0, -2.0], [2.0, 0.0], [-2.0, 0.0]]), P) == math.inf
    assert people.stop_short_speed(np.zeros((0, 2)), np.zeros((0, 2)), P) == math.inf


def test_stop_short_speed_counts_on_people_ahead_turning_back():
    """A person ahead who stands or walks away may turn round: they are taken to close on the robot at
    people_turn cos^2(bearing) at least, so it stops short of them then too (a walker it followed closely at
    the standing bound turned back and met it at 0.26 m/s, corridor trial 15); straight beside: no change."""
    P = DwaParams(people_turn=0.3)          # off by default (see DwaParams.people_turn)
    a, t, c = P.brake_factor * P.acc_trans, P.reaction, P.people_turn

    def v_for(g: float, closing: float) -> float:        # v^2 / 2a + v (T + c / a) + c T = g
        b = t + closing / a
        return (-b + math.sqrt(b * b + 2 * (g - closing * t) / a)) * a

    g = 1.0 - P.people_margin
    ahead = np.array([[1.0 + P.radius, 0.0]])
    standing = people.stop_short_speed(ahead, np.zeros((1, 2)), P)
    assert standing == pytest.approx(v_for(g, c))
    assert standing < people.stop_short_speed(ahead, np.zeros((1, 2)), P0) - 0.2      # 0.64 against 0.90 m/s
    assert people.stop_short_speed(ahead, np.array([[1.0, 0.0]]), P) == pytest.approx(standing)   # walking away
    # one walking toward it faster than people_turn: the radial rule as before
    coming = people.stop_short_speed(ahead, np.array([[-1.0, 0.0]]), P)
    assert coming == pytest.approx(people.stop_short_speed(ahead, np.array([[-1.0, 0.0]]), P0))
    # at 45 degrees half of it: about to pass 0.15 m outside the robot's rim, it slows to 0.38 m/s
    diag = np.array([[0.41, 0.41]])
    half = people.stop_short_speed(diag, np.zeros((1, 2)), P)
    assert half == pytest.approx(people.stop_short_speed(diag, np.array([[-0.5 * c, -0.5 * c]]) / math.sqrt(2), P0))
    assert 0.3 < half < 0.45 and people.stop_short_speed(diag, np.zeros((1, 2)), P0) == math.inf
    # straight beside: nothing more
    assert people.stop_short_speed(np.array([[0.0, 0.35]]), np.zeros((1, 2)), P) == math.inf


def test_press_bearing_and_brace_heading():
    assert people.press_bearing(pts([[2.0, 0.0]]), P) is None
    b = people.press_bearing(pts([[0.35, 0.0], [0.3, 0.1], [0.3, -0.1]]), P)
    assert b == pytest.approx(0.0, abs=1e-9)                  # pressed from straight ahead
    # across the push: +-90 degrees; with no boundary near, the one needing less turn (tie: +90)
    assert abs(people.brace_heading(0.0, None, P)) == pytest.approx(math.pi / 2)
    angles = np.linspace(-math.pi, math.pi, 8, endpoint=False)
    boundary_left = np.where(np.abs(angles - math.pi / 2) < 0.5, 0.5, 4.0)
    r = core.VirtualReadings(angles, np.full(8, 4.0), boundary_left, 4.0)
    assert people.boundary_near(r, P)
    assert people.brace_heading(0.0, r, P) == pytest.approx(-math.pi / 2)   # away from the boundary on the left


@pytest.fixture(scope="module")
def known():
    return core.KnownSolids.from_cad(cad_map(load_default_museum(), 0.1))


def test_watch_slows_for_a_person_walking_toward_it(known):
    """A visitor 2 m ahead walking toward the robot at 1 m/s: the second sighting gives their velocity
    (odometry frame) and the watch lowers the speed below what a standing visitor would allow."""
    watch = PeopleWatch(known, P)
    pose = np.array([10.0, 8.5, 0.0])                           # open floor, facing east
    blob = lambda x: pts([[x, -0.1], [x - 0.03, 0.0], [x, 0.1]])  # noqa: E731
    first = watch.update(0.0, blob(2.0), pose, (0.0, 0.0, 0.0), 0.0, None)
    standing = people.stop_short_speed(np.array([[1.97, 0.0]]), np.zeros((1, 2)), P)
    assert first.people_v == pytest.approx(standing)            # one sighting: no velocity yet
    assert first.is_person.all() and first.people_dist == pytest.approx(1.97 - P.radius)
    second = watch.update(0.25, blob(1.75), pose, (0.0, 0.0, 0.0), 0.0, None)
    assert second.people_v < people.stop_short_speed(np.array([[1.72, 0.0]]), np.zeros((1, 2)), P) - 0.1
    # the robot drove 0.25 m toward a standing visitor: in the odometry frame nobody moved
    still = PeopleWatch(known, P)
    still.update(0.0, blob(2.0), pose, (0.0, 0.0, 0.0), 0.5, None)
    moved = still.update(0.25, blob(1.75), pose + [0.25, 0.0, 0.0], (0.25, 0.0, 0.0), 0.5, None)
    assert moved.people_v == pytest.approx(people.stop_short_speed(np.array([[1.72, 0.0]]), np.zeros((1, 2)), P))
    assert second.brace_target is None and second.make_way is None


def test_watch_braces_only_against_a_push_toward_the_boundary(known):
    """room(bearing): how far the boundary lies along a robot-frame bearing; here 3 m behind the robot."""
    def behind(bearing: float) -> float:
        return 3.0 if math.cos(bearing) < -0.9 else 50.0

    pose = np.array([10.0, 8.5, 0.0])
    press = pts([[0.35, 0.0], [0.33, 0.08]])                    # someone pressing on the front: pushes it back
    watch = PeopleWatch(known, P)
    view = watch.update(0.0, press, pose, (0.0, 0.0, 0.0), -0.2, None, room=behind)
    push_from = people.press_bearing(press, P)
    heading = math.atan2(view.brace_target[1], view.brace_target[0])
    assert abs(math.cos(heading - push_from)) < 1e-9            # wheels across the push
    assert watch.braces == 1 and view.make_way is None
    # still pressed: the brace is held; nobody pressing for brace_hold seconds: released
    assert watch.update(1.0, press, pose, (0.0, 0.0, 0.0), 0.0, None, room=behind).brace_target is not None
    assert watch.update(1.5 + P.brace_hold, Obstacles.empty(), pose, (0, 0, 0), 0.0, None,
                        room=behind).brace_target is None
    # the boundary farther than brace_range along the push, unknown, or ahead (someone between it and the
    # robot pushes it away from it): no brace
    def far(bearing: float) -> float:
        return P.brace_range + 0.5

    def ahead(bearing: float) -> float:
        return 0.5 if math.cos(bearing) > 0.9 else 50.0

    for room in (far, None, ahead):
        assert PeopleWatch(known, P).update(0.0, press, pose, (0, 0, 0), -0.2, None, room=room).brace_target is None
    # a wall the map knows pressing on the bumper is no push
    wall = PeopleWatch(known, P).update(0.0, pts([[0.3, 0.0]]), np.array([0.42, 10.0, math.pi]), (0, 0, 0),
                                        -0.2, None, room=behind)
    assert wall.brace_target is None


def test_watch_makes_way_for_people_pressing_on_a_robot_that_stands(known):
    """Visitors walking through the robot's place press on it; after yield_after seconds standing still it
    drives away from them for yield_hold seconds, then follows its way again."""
    watch = PeopleWatch(known, P)
    pose = np.array([10.0, 8.5, 0.0])
    press = pts([[0.34, 0.05], [0.33, -0.05]])                  # pressing on the front
    t = 0.0
    while t < P.yield_after - 0.01:
        assert watch.update(t, press, pose, (0, 0, 0), 0.0, None).make_way is None
        t += 0.25
    view = watch.update(P.yield_after, press, pose, (0, 0, 0), 0.0, None)
    assert view.make_way is not None and view.make_way[0] < -2.9   # away from the press: backwards
    assert watch.yields == 1
    later = watch.update(P.yield_after + P.yield_hold - 0.25, Obstacles.empty(), pose, (0, 0, 0), 0.3, None)
    assert later.make_way is not None                           # held while it drives away
    # held in the odometry frame: turned 90 degrees left since, the way away (west) lies to its left now
    turned = watch.update(P.yield_after + 1.0, Obstacles.empty(), pose, (0, 0, math.pi / 2), 0.3, None)
    assert turned.make_way == pytest.approx([0.0, 3.0], abs=0.01)
    assert watch.update(P.yield_after + P.yield_hold + 0.25, Obstacles.empty(), pose, (0, 0, 0), 0.3,
                        None).make_way is None
    # moving, or nobody pressing: it never makes way
    moving = PeopleWatch(known, P)
    assert all(moving.update(0.25 * k, press, pose, (0, 0, 0), 0.3, None).make_way is None for k in range(20))


def test_making_way_in_a_corridor_ends_when_the_way_to_the_target_opens(known):
    """The single corridor's loop (bench/colli: making way, waiting, making way for a minute): a visitor stands
    pressing on the front of the robot, whose target lies straight ahead. It makes way after yield_after s; the
    visitor steps aside to the wall (at the horn): it goes on toward its target at once, not yield_hold s later
    (the visitor comes back then). Standing beside its way, off the line to the target, a visitor who presses
    on it does not make it turn away; with no target the way away is held for yield_hold as before."""
    pose = np.array([10.0, 8.5, 0.0])
    target = np.array([1.2, 0.0])
    front = pts([[0.34, 0.05], [0.33, -0.05]])
    aside = pts([[0.2, 0.75], [0.3, 0.75]])                       # stepped aside to the wall, 0.75 m off the line
    watch = PeopleWatch(known, P)
    t = 0.0
    while t < P.yield_after - 0.01:
        assert watch.update(t, front, pose, (0, 0, 0), 0.0, None, target=target).make_way is None
        t += 0.25
    assert watch.update(P.yield_after, front, pose, (0, 0, 0), 0.0, None, target=target).make_way is not None
    t = P.yield_after + 0.5
    assert watch.update(t, front, pose, (0, 0, 0), 0.0, None, target=target).make_way is not None   # still there
    assert watch.update(t + 0.25, aside, pose, (0, 0, 0), 0.0, None, target=target).make_way is None
    assert watch.yields == 1 and watch.yield_heading is None
    # back in front: the yield_after wait starts again from when the way opened
    assert watch.update(t + 0.5, front, pose, (0, 0, 0), 0.0, None, target=target).make_way is None
    # pressing on its flank, beside its way (0.36 m off the line to the target): no turning away
    beside = pts([[0.02, 0.36], [-0.05, 0.36]])
    assert people.press_bearing(beside, P) is not None
    side_watch = PeopleWatch(known, P)
    for k in range(int(3 * P.yield_after / 0.25)):
        assert side_watch.update(0.25 * k, beside, pose, (0, 0, 0), 0.0, None, target=target).make_way is None
    assert people.way_to_target_blocked(front.xy, target, P) and not people.way_to_target_blocked(aside.xy, target, P)
    assert not people.way_to_target_blocked(beside.xy, target, P)
    assert not people.way_to_target_blocked(np.array([[-0.33, 0.0]]), target, P)          # pressing from behind
    assert people.way_to_target_blocked(np.array([[1.2, 0.2]]), target, P)                 # standing ahead
    assert not people.way_to_target_blocked(np.array([[1.6, 0.0]]), target, P)             # beyond yield_clear
    # with no target: held for yield_hold whoever stands where
    held = PeopleWatch(known, P)
    for k in range(int(P.yield_after / 0.25) + 1):
        held.update(0.25 * k, front, pose, (0, 0, 0), 0.0, None)
    assert held.update(P.yield_after + 0.5, aside, pose, (0, 0, 0), 0.0, None).make_way is not None


def test_track_gives_each_person_their_nearest_point_and_velocity(known):
    watch = PeopleWatch(known, P)
    a = np.array([[1.0, 0.9], [1.0, 1.0], [1.0, 1.1]])         # one person ahead-left ...
    b = np.array([[-2.0, -0.1], [-1.9, 0.0], [-2.0, 0.1]])     # ... one behind
    nearest, vel = watch.track(0.0, np.vstack([a, b]), (0.0, 0.0, 0.0))
    assert nearest.tolist() == [[1.0, 0.9], [-1.9, 0.0]] and not vel.any()
    # 0.25 s later, the robot turned 90 degrees left on the spot; the first person walked 0.1 m east (world)
    a2 = np.array([[0.9, -1.1], [1.0, -1.1], [1.1, -1.1]])     # robot frame after the turn
    b2 = np.array([[-0.1, 2.0], [0.0, 1.9], [0.1, 2.0]])
    nearest, vel = watch.track(0.25, np.vstack([a2, b2]), (0.0, 0.0, math.pi / 2))
    # east in the world is -y in the turned robot frame; a track's first velocity is its measurement, 0.4 m/s
    assert vel[0] == pytest.approx([0.0, -0.4], abs=1e-9)
    assert vel[1] == pytest.approx([0.0, 0.0], abs=1e-9)
    # from then on measurements are smoothed: the first person stops (world), the second walks 0.1 m north
    a3, b3 = a2 + [0.0, 0.0], b2 + [0.1, 0.0]
    nearest, vel = watch.track(0.5, np.vstack([a3, b3]), (0.0, 0.0, math.pi / 2))
    assert vel[0] == pytest.approx([0.0, -0.4 * watch.smoothing], abs=1e-9)
    assert vel[1] == pytest.approx([0.4 * (1 - watch.smoothing), 0.0], abs=1e-9)


def test_track_of_a_steady_walker_does_not_lag(known):
    """A visitor walking across 2 m ahead at 1 m/s: the velocity is theirs from the second sighting on (a track
    that started from 0 and smoothed made them 0.5, then 0.75 m/s: two cycles late for the prediction)."""
    watch = PeopleWatch(known, P)
    odom = (0.0, 0.0, 0.0)
    for k in range(4):
        _, vel = watch.track(0.25 * k, _blob(2.0, -0.5 + 0.25 * k), odom)
        assert vel[0] == pytest.approx([0.0, 1.0 if k else 0.0], abs=1e-9)


def _blob(x: float, y: float) -> np.ndarray:
    return np.array([[x, y - 0.1], [x - 0.03, y], [x, y + 0.1]])


def test_track_splits_people_side_by_side(known):
    """Two visitors shoulder to shoulder are one contour of laser points (no gap of 0.2 m between them) but
    0.9 m wide: two people, each with their own nearest point (one group whose centre jumps between them,
    as they part and join, is how a blocker cutting in beside the robot lost its velocity)."""
    watch = PeopleWatch(known, P)
    ys = np.arange(-0.45, 0.451, 0.05)                       # two bodies of radius 0.25 at y = -0.25, 0.25
    side_by_side = np.column_stack([2.25 - np.sqrt(np.maximum(0.0625 - (np.abs(ys) - 0.25) ** 2, 0.0)), ys])
    assert people.cluster_endpoints(side_by_side, watch.group_gap).max() == 0      # one contour
    nearest, _, labels = watch.track_labelled(0.0, side_by_side, (0.0, 0.0, 0.0))
    assert len(nearest) == 2
    left, right = labels[ys > 0.01], labels[ys < -0.01]
    assert len(set(left.tolist())) == 1 and len(set(right.tolist())) == 1 and left[0] != right[0]
    # one person (0.4 m across) stays one
    assert len(watch.track(0.25, _blob(2.0, 0.0), (0.0, 0.0, 0.0))[0]) == 1


def test_track_a_group_that_parts_keeps_its_velocity(known):
    """A person walking left at 1 m/s is followed; next cycle their points are two groups (a neighbour
    came apart from them, or the scan broke them up): the one the track continues and the other both walk
    on as the track did — the other is no new visitor standing still (which the old tracker made it)."""
    watch = PeopleWatch(known, P)
    odom = (0.0, 0.0, 0.0)
    watch.track(0.0, _blob(2.0, 0.0), odom)
    _, vel = watch.track(0.25, _blob(2.0, 0.25), odom)
    walking = vel[0].copy()
    assert walking == pytest.approx([0.0, 1.0], abs=1e-9)
    nearest, vel = watch.track(0.5, np.vstack([_blob(2.0, 0.35), _blob(2.0, 0.8)]), odom)
    assert len(nearest) == 2
    assert vel[1] == pytest.approx(walking, abs=1e-9)              # the part no track continued
    assert vel[0][1] > 0.0                                        # the continued one: its own measurement
    # a group far from every track is new: it stands until it is seen to move
    _, vel = watch.track(0.75, np.vstack([_blob(2.0, 0.45), _blob(2.0, 0.95), _blob(-3.0, 0.0)]), odom)
    assert vel[2] == pytest.approx([0.0, 0.0], abs=1e-12)
