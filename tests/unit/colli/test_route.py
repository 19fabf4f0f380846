"""Route following in colli's core (§4.2, §5.3): route commitment, the target on the route, waiting at a
blocked passage; and the people terms of the safety check (personal space, predicted walkers)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.colli import core, people
from services.colli.core import DwaParams, Obstacles, PassageWait, RouteCommitment
from shared.messages import PlanPath, Pose
from shared.museum import cad_map, load_default_museum

P = DwaParams()


def _path(t: float, pts, cost: float, goal=(8.0, 10.0), label: str = "tour", state: str = "ok") -> PlanPath:
    return PlanPath(t=t, state=state, points=np.asarray(pts, dtype=float), cost=cost, label=label,
                    goal=Pose(x=goal[0], y=goal[1], theta=0.0), goals=[Pose(x=goal[0], y=goal[1], theta=0.0)])


_XS = np.arange(15.0, 19.0, 0.08)
WALLS = np.vstack([np.column_stack([_XS, np.full(len(_XS), 4.0)]), np.column_stack([_XS, np.full(len(_XS), 6.0)])])
TWO = np.array([[16.8, 4.5], [16.85, 4.35], [16.85, 4.65], [16.8, 5.5], [16.85, 5.35], [16.85, 5.65]])
ONE = np.array([[16.8, 5.0], [16.85, 4.85], [16.85, 5.15]])
EAST = np.column_stack([np.linspace(2, 8, 40), np.full(40, 10.0)])
NORTH = np.vstack([np.column_stack([np.full(20, 2.0), np.linspace(10, 13, 20)]),
                   np.column_stack([np.linspace(2, 8, 20), np.full(20, 13.0)])])


def test_route_commitment_against_a_flapping_planner():
    """A costlier detour the planner offers for a moment is not followed; offered for switch_s it is;
    a cheaper route or a new request is taken at once."""
    rc = RouteCommitment(switch_s=3.0, tolerance=1.0, length=3.0)
    rc.offer(_path(0.0, EAST, 20.0))
    assert rc.followed.cost == 20.0
    rc.offer(_path(0.25, NORTH, 26.0))                          # people block the way east for a moment
    assert rc.followed.cost == 20.0 and rc.candidate is not None
    rc.offer(_path(0.5, EAST + [0.1, 0.0], 19.5))              # and it is back: the same route, refreshed
    assert rc.followed.cost == 19.5 and rc.candidate is None
    for k in range(12):                                         # the detour for 2.75 s: not yet
        rc.offer(_path(1.0 + 0.25 * k, NORTH, 26.0))
    assert rc.followed.cost == 19.5 and rc.switches == 0
    rc.offer(_path(4.0, NORTH, 26.0))                           # planned 3 s: taken
    assert rc.followed.cost == 26.0 and rc.switches == 1
    rc.offer(_path(9.0, EAST, 20.0))                            # cheaper: at once
    assert rc.followed.cost == 20.0 and rc.switches == 2
    rc.offer(_path(9.25, NORTH, 30.0, goal=(2.0, 13.0), label="next"))   # a new request: at once
    assert rc.followed.label == "next"
    # an unreachable plan does not replace the route; it is held for that goal, not for another
    gone = _path(9.5, np.zeros((0, 2)), math.inf, goal=(2.0, 13.0), label="next", state="unreachable")
    rc.offer(gone)
    assert rc.followed.label == "next" and rc.followed.points.size
    route, held, why = rc.route_for(gone, 10.0)
    assert route is rc.followed and held and why == ""
    other = _path(9.5, np.zeros((0, 2)), math.inf, goal=(5.0, 5.0), label="other", state="unreachable")
    assert rc.route_for(other, 10.0) == (None, False, "plan unreachable")
    assert rc.route_for(gone, 9.25 + rc.hold_s + 1.0) == (None, False, "plan unreachable")   # held so long
    assert rc.route_for(_path(11.0, EAST, 20.0, state="arrived"), 11.0) == (None, False, "arrived")
    ok = _path(11.0, EAST, 20.0, goal=(2.0, 13.0), label="next")
    assert rc.route_for(ok, 11.0)[:2] == (rc.followed, False)


def test_a_detour_round_a_closed_way_is_taken_at_once():
    """The planner marks a path a detour when the way followed now crosses impassable cells (PlanPath.detour):
    waiting switch_s for it would only lead the robot into the blockage."""
    rc = RouteCommitment(switch_s=3.0, tolerance=1.0, length=3.0)
    rc.offer(_path(0.0, EAST, 20.0))
    detour = _path(0.25, NORTH, 26.0)
    detour.detour = True
    rc.offer(detour)
    assert rc.followed is detour and rc.candidate is None and rc.switches == 1


def test_route_target_and_goal_distance():
    """The target lies on the route in the robot's frame, at most lookahead beyond its nearest point."""
    pose = np.array([2.0, 10.0, math.pi / 2])                   # on the route's start, facing north
    target, goal_dist = core.route_target(EAST, np.array([8.0, 10.0]), pose, Obstacles.empty(), 1.2)
    assert target[1] == pytest.approx(-1.2, abs=0.16) and abs(target[0]) < 1e-9    # to its right: east
    assert goal_dist == pytest.approx(6.0)
    assert core.route_target(EAST, None, pose, Obstacles.empty(), 1.2)[1] == pytest.approx(6.0)


def test_first_blocked_and_back_along():
    path = np.column_stack([np.linspace(-1.0, 6.0, 71), np.zeros(71)])   # straight ahead, 0.1 m apart
    assert core.first_blocked(path, np.array([[3.0, 0.1]]), 0.21, 4.0) == 39      # x = 2.9: 0.14 m off
    assert core.first_blocked(path, np.array([[3.0, 0.3]]), 0.21, 4.0) is None    # beside the way
    assert core.first_blocked(path, np.array([[4.5, 0.0]]), 0.21, 4.0) is None    # beyond the reach
    assert core.first_blocked(path, np.array([[-0.5, 0.0]]), 0.21, 4.0) is None   # behind the robot
    assert core.first_blocked(path, np.zeros((0, 2)), 0.21, 4.0) is None
    assert path[core.back_along(path, 40, 1.0)][0] == pytest.approx(2.0)
    assert core.back_along(path, 40, 5.0) == 10                 # not behind the robot: where it is
    assert core.back_along(path, 5, 1.0) == 10


LINE = np.column_stack([np.full(19, 17.0), np.linspace(4.1, 5.9, 19)])    # across the corridor at x = 17
ROUTE = np.column_stack([np.linspace(10.0, 25.0, 151), np.full(151, 5.0)])    # along it, y = 5


def _seen(pose, what=LINE):
    """What the laser shows from pose (robot frame): the blockage and the corridor's walls."""
    return core.world_to_robot(pose, what), core.world_to_robot(pose, WALLS)


def test_passage_wait_drives_to_a_place_before_the_blockage_waits_and_goes_on():
    """Route east along y = 5 through the corridor; something closes it at x = 17, the planner finds no way."""
    w = PassageWait()
    pose = np.array([14.0, 5.0, 0.0])
    xy, walls = _seen(pose)
    assert w.update(0.0, False, ROUTE, pose, xy, None, walls) is None          # the planner has a way: follow
    spot, why = w.update(1.0, True, ROUTE, pose, xy, None, walls)
    assert spot[0] == pytest.approx(3.0 - w.clearance - w.back, abs=0.06) and abs(spot[1]) < 1e-9   # 1 m before
    assert why.startswith("passage blocked by an obstacle at (17.0, 5.0) for 0 s")
    pose = np.array([15.8, 5.0, 0.0])                                      # there: it stands
    xy, walls = _seen(pose)
    spot, why = w.update(41.0, True, ROUTE, pose, xy, None, walls)
    assert spot is None and "for 40 s: waiting" in why and w.waits == 1
    # the laser turned away from it for a moment: still waiting; for longer than forget_s: it is gone
    assert w.update(42.0, True, ROUTE, pose, np.zeros((0, 2)), None, walls)[0] is None
    assert w.update(45.0, True, ROUTE, pose, np.zeros((0, 2)), None, walls) is None
    assert w.update(46.0, False, ROUTE, pose, np.zeros((0, 2)), None, walls) is None   # the planner has a way


def test_passage_wait_for_people_is_limited_then_it_tries_again():
    """People who stand in the way because the robot stands (escorts, blockers) are waited for people_wait_s,
    then it follows the route for retry_s (the DWA keeps it safe), then it waits again."""
    w = PassageWait(people_wait_s=10.0, retry_s=5.0)
    pose = np.array([15.0, 5.0, 0.0])
    xy, walls = _seen(pose)
    walked = np.ones(len(LINE), dtype=bool)
    assert w.update(0.0, True, ROUTE, pose, xy, walked, walls)[1].startswith("passage blocked by people at (17.0, 5.0)")
    assert w.update(10.0, True, ROUTE, pose, xy, walked, walls) is not None
    assert w.update(10.5, True, ROUTE, pose, xy, walked, walls) is None          # tries again ...
    assert w.update(15.0, True, ROUTE, pose, xy, walked, walls) is None
    assert "for 0 s" in w.update(15.75, True, ROUTE, pose, xy, walked, walls)[1]  # ... and waits again
    # an obstacle that stays put is waited for as long as the route is held
    s = PassageWait(people_wait_s=10.0)
    assert s.update(0.0, True, ROUTE, pose, xy, ~walked, walls)[1].startswith("passage blocked by an obstacle")
    assert s.update(100.0, True, ROUTE, pose, xy, ~walked, walls) is not None


def test_personal_space_grows_with_speed_and_people_points_keep_it():
    assert P.personal_space(0.0) == P.people_space
    assert P.personal_space(0.8) == pytest.approx(P.people_space + 0.8 * P.people_space_gain)
    obs = Obstacles(np.array([[1.0, 0.0], [2.0, 0.0]]), np.full(2, P.obstacle_radius), np.zeros(2, np.uint8))
    pred = Obstacles(np.array([[1.5, 0.5]]), np.array([0.5]), np.full(1, core.PREDICTED, np.uint8))
    out, mask = core.with_people(obs, np.array([True, False]), pred, 0.2)
    assert out.radius.tolist() == pytest.approx([P.obstacle_radius + 0.2, P.obstacle_radius, 0.5])
    assert mask.tolist() == [True, False, True] and out.kind[-1] == core.PREDICTED
    with pytest.raises(core.InvalidReading):
        core.with_people(obs, np.array([True]), pred, 0.2)
    # the room grows with the speed: full ahead, people_space_side of it beside, fading to none straight behind
    at = np.array([[1.0, 0.0], [1.0, 1.0], [0.0, 0.7], [-1.0, 0.3], [-1.0, 0.0]])
    s, c = P.people_space_side, -1.0 / math.hypot(1.0, 0.3)
    assert 0.0 < s < 1.0
    assert P.personal_space_at(at, 0.8) == pytest.approx(
        P.people_space + 0.8 * P.people_space_gain * np.array([1.0, s + (1 - s) * math.sqrt(0.5), s, s * (1 + c), 0]))
    assert P.personal_space_at(at, -0.2) == pytest.approx(np.full(5, P.people_space))
    flat = DwaParams(people_space_side=0.0)          # by the bearing alone: none beside
    assert flat.personal_space_at(at, 0.8) == pytest.approx(
        flat.people_space + 0.8 * flat.people_space_gain * np.array([1.0, math.sqrt(0.5), 0.0, 0.0, 0.0]))
    per, _ = core.with_people(obs, np.array([True, True]), pred, np.array([0.1, 0.3]))
    assert per.radius.tolist() == pytest.approx([P.obstacle_radius + 0.1, P.obstacle_radius + 0.3, 0.5])


def test_a_person_beside_the_way_is_passed_slowly_not_at_full_speed():
    """A visitor standing 0.45 m beside the line, a little ahead (bearing 61 degrees): at 0.8 m/s the robot
    would pass 0.13 m from them, which the personal space beside it rules out (the side-swipes at 0.55 and
    0.8 m/s); at 0.3 m/s it passes. By the bearing alone (people_space_side 0) 0.8 m/s was admissible."""
    xy = np.array([[0.25, 0.45]])
    obs = Obstacles(xy, np.full(1, P.obstacle_radius), np.zeros(1, np.uint8))
    vs, ws, target = np.array([0.3, 0.8]), np.array([0.0]), np.array([3.0, 0.0])

    def admissible(params: DwaParams, v: float) -> bool:
        near, _ = core.with_people(obs, np.array([True]), Obstacles.empty(), params.personal_space_at(xy, v))
        ev = core.evaluate(vs, ws, near, target, params)
        return bool(ev.admissible[list(vs).index(v), 0])

    assert not admissible(P, 0.8) and admissible(P, 0.3)
    assert admissible(DwaParams(people_space_side=0.0), 0.8)


def test_swept_people_over_the_stopping_time():
    """A walker 2 m ahead crossing from the left at 1 m/s is an obstacle all along the next horizon s of
    its way; a standing one (below predict_noise) adds nothing; speeds are capped."""
    xy = np.array([[2.0, 1.0], [2.0, 1.1], [3.0, -2.0]])
    labels = np.array([0, 0, 1])
    vel = np.array([[0.5, -1.0], [0.05, 0.0]])          # its motion along the robot's heading is left out
    out = people.swept_people(xy, labels, vel, 1.0, 0.5, P)
    steps = int(round(1.0 / P.predict_step))
    assert len(out) == 2 * steps and (out.kind == core.PREDICTED).all()
    assert out.xy[:, 1].min() == pytest.approx(0.0) and np.allclose(out.xy[:, 0], 2.0)
    assert out.radius[0] == pytest.approx(P.obstacle_radius + P.personal_space_at(out.xy[:1], 0.5)[0])
    fast = people.swept_people(xy[:1], labels[:1], np.array([[0.0, -5.0]]), 1.0, 0.0, P)
    assert fast.xy[:, 1].min() == pytest.approx(1.0 - P.predict_speed)
    assert len(people.swept_people(xy, labels, np.zeros((2, 2)), 1.0, 0.5, P)) == 0
    # never inside the robot's own centre: that would rule out every escape
    into = people.swept_people(np.array([[0.5, 0.0]]), np.array([0]), np.array([[-1.0, 0.0]]), 1.0, 0.0, P)
    assert (np.hypot(into.xy[:, 0], into.xy[:, 1]) > 0.5 * P.radius).all()


def test_swept_people_follow_a_walker_pacing_beside_and_drifting_in():
    """An escort walking beside the robot at 0.7 m/s and drifting in toward it at 0.2 m/s (slower than
    predict_noise, once the motion along the robot's heading is left out) walks: swept along the drift over
    the whole horizon, toward the robot's side. Standing still with the same 0.2 m/s of tracker noise
    they stand."""
    xy = np.array([[0.1, 0.75], [0.2, 0.7], [0.3, 0.75]])
    labels = np.zeros(3, dtype=np.int64)
    out = people.swept_people(xy, labels, np.array([[0.7, -0.2]]), 1.5, 0.7, P)
    assert len(out) > 0 and (out.kind == core.PREDICTED).all()
    assert out.xy[:, 1].min() == pytest.approx(0.7 - 0.2 * 1.5)          # the nearest point, drifted in
    assert np.allclose(np.unique(np.round(out.xy[:, 0], 9)), [0.1, 0.2, 0.3])   # no motion along the heading
    assert len(people.swept_people(xy, labels, np.array([[0.0, -0.2]]), 1.5, 0.7, P)) == 0
    # walking the robot's way and no more: nothing to sweep
    assert len(people.swept_people(xy, labels, np.array([[0.7, 0.0]]), 1.5, 0.7, P)) == 0


def test_a_walker_crossing_ahead_slows_the_evaluation_only_with_prediction():
    """Straight ahead at 0.8 m/s the robot could stop before a walker 2.5 m off its line now; swept over the
    stopping time the walker stands on the line and the fastest straight pairs lose their clearance."""
    xy = np.array([[1.6, 1.4]])
    vel = np.array([[0.0, -1.2]])
    now = Obstacles(xy, np.full(1, P.obstacle_radius), np.zeros(1, np.uint8))
    vs, ws = np.array([0.8]), np.array([0.0])
    free = core.evaluate(vs, ws, now, np.array([3.0, 0.0]), P)
    pred = people.swept_people(xy, np.array([0]), vel, P.stopping_time(0.8), 0.8, P)
    both, _ = core.with_people(now, np.array([True]), pred, P.personal_space(0.8))
    swept = core.evaluate(vs, ws, both, np.array([3.0, 0.0]), P)
    assert free.dist[0, 0] == P.clearance_cap
    assert swept.dist[0, 0] < 1.6


def test_the_watch_tells_people_who_walked_from_obstacles_that_stay_put(known):
    """A track that was once walking stays a person when it stands; a stool never moved."""
    from services.colli.people import PeopleWatch
    watch = PeopleWatch(known, P)
    pose = np.array([10.0, 8.5, 0.0])
    blob = lambda x, y: np.array([[x, y - 0.1], [x - 0.03, y], [x, y + 0.1]])  # noqa: E731
    obs = lambda xy: Obstacles(xy, np.full(len(xy), P.obstacle_radius), np.zeros(len(xy), np.uint8))  # noqa: E731
    for k, x in enumerate((2.0, 1.8, 1.6, 1.6, 1.6)):                  # walks 0.8 m/s, then stands
        both = np.vstack([blob(x, 0.0), blob(2.5, 1.5)])
        view = watch.update(0.25 * k, obs(both), pose, (0.0, 0.0, 0.0), 0.0, None)
    assert view.moved.tolist() == [True] * 3 + [False] * 3
    assert view.unexpected.shape == (6, 2)


@pytest.fixture(scope="module")
def known():
    return core.KnownSolids.from_cad(cad_map(load_default_museum(), 0.1))


def test_passage_explain_keeps_the_time_across_a_flipping_plan():
    """People standing in the corridor: the planner flips between a path and none; the robot says how long
    the passage has been blocked, counted from the first sighting, whichever the plan said."""
    w = PassageWait()
    pose = np.array([15.0, 5.0, 0.0])
    xy, walls = _seen(pose)
    walked = np.ones(len(LINE), dtype=bool)
    assert w.explain(0.0, ROUTE, pose, xy, walked, walls).startswith("passage blocked by people at (17.0, 5.0)")
    assert w.update(3.0, True, ROUTE, pose, xy, walked, walls)[1].startswith(
        "passage blocked by people at (17.0, 5.0) for 3 s")
    assert w.update(5.0, False, ROUTE, pose, xy, walked, walls) is None      # a path again
    assert w.explain(6.0, ROUTE, pose, xy, walked, walls).endswith("for 6 s")
    assert w.explain(6.0, ROUTE, pose, np.zeros((0, 2)), None, walls).endswith("for 6 s")   # unseen a moment
    assert w.explain(9.0, ROUTE, pose, np.zeros((0, 2)), None, walls) == ""                 # gone


def test_passage_wait_ignores_what_it_first_meets_at_its_elbows():
    """Visitors crowding the robot block its route within first_m: that is no passage to wait for."""
    w = PassageWait(first_m=1.5)
    pose = np.array([16.0, 5.0, 0.0])                                      # 1 m before the line
    xy, walls = _seen(pose)
    assert w.update(0.0, True, ROUTE, pose, xy, None, walls) is None and w.where is None
    assert w.explain(0.0, ROUTE, pose, xy, None, walls) == ""
    far = np.array([14.0, 5.0, 0.0])                                       # seen from 3 m: waited for
    assert w.update(1.0, True, ROUTE, far, *_seen(far)[:1], None, _seen(far)[1]) is not None
    assert w.update(3.0, True, ROUTE, pose, xy, None, walls)[0] is None   # and still when it comes near


def test_passage_width_and_a_blockage_with_a_way_past_it():
    """Across a 2 m corridor (walls at y = 4 and 6, route along y = 5): two stools side by side leave 0.7 m
    between their faces' points, too little for the robot; one stool in the middle leaves 0.85 m either
    side: the DWA drives past it; in open floor nothing beyond a visitor is closed."""
    route = np.column_stack([np.linspace(10.0, 25.0, 151), np.full(151, 5.0)])
    pose = np.array([14.0, 5.0, 0.0])
    rf = lambda q: core.world_to_robot(pose, q)  # noqa: E731
    path = rf(route)
    assert core.first_blocked(path, rf(TWO), 0.36, 4.0) is not None
    assert core.first_blocked(path, rf(ONE), 0.36, 4.0) is not None
    j = 68                                                                      # x = 16.8, across the stools
    assert core.passage_width(path, j, rf(WALLS), rf(TWO), 0.3, 2.0) == pytest.approx(0.7, abs=0.01)
    assert core.passage_width(path, j, rf(WALLS), rf(ONE), 0.3, 2.0) == pytest.approx(0.85, abs=0.01)
    assert core.passage_width(path, j, np.zeros((0, 2)), rf(ONE), 0.3, 2.0) == pytest.approx(1.85, abs=0.01)
    w = PassageWait(passable=0.75)
    assert w.update(0.0, True, route, pose, rf(ONE), None, rf(WALLS)) is None
    assert w.update(0.0, True, route, pose, rf(TWO), None, rf(WALLS)) is not None
