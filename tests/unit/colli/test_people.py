"""Reaction to people (§5.3): nearest person ahead, where people are heading, bracing against pushes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.colli import core, people
from services.colli.core import DwaParams, Obstacles
from services.colli.people import PeopleWatch
from shared.museum import cad_map, load_default_museum

P = DwaParams()


def pts(xy, radius=P.obstacle_radius, kind=core.LASER) -> Obstacles:
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    return Obstacles(xy, np.full(len(xy), radius), np.full(len(xy), kind, dtype=np.uint8))


def test_nearest_person_ahead_and_in_the_way():
    assert people.nearest_person(np.array([[-1.0, 0.0], [1.0, 0.5]]), P) == pytest.approx(math.sqrt(1.25) - P.radius)
    assert people.nearest_person(np.array([[-1.0, 0.0]]), P) == math.inf                     # behind
    assert people.nearest_person(np.array([[0.5, P.people_corridor + 0.1]]), P) == math.inf   # beside the way
    assert people.nearest_person(np.zeros((0, 2)), P) == math.inf


def test_predict_people_extrapolates_matched_points():
    prev = np.array([[2.0, 1.5], [5.0, 5.0]])
    cur = np.array([[2.0, 1.3], [9.0, 9.0]])          # one person walked 0.2 m toward the path; one new point
    ahead = people.predict_people(cur, prev, dt=0.25, horizon=1.0)
    assert ahead[0] == pytest.approx([2.0, 1.3 - 0.8])  # 0.8 m/s for 1 s
    assert ahead[1] == pytest.approx([9.0, 9.0])        # unmatched: stays
    fast = people.predict_people(np.array([[0.0, 0.4]]), np.array([[0.0, 0.0]]), dt=0.1, horizon=1.0)
    assert np.hypot(*fast[0]) == pytest.approx(0.4 + 2.0)   # 4 m/s is clipped to 2 m/s
    assert people.predict_people(cur, np.zeros((0, 2)), 0.25, 1.0) == pytest.approx(cur)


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


def test_watch_slows_for_a_person_walking_into_the_way(known):
    """A visitor 1.5 m to the side, walking toward the robot's way: the watch sees them coming."""
    watch = PeopleWatch(known, P)
    pose = np.array([10.0, 8.5, 0.0])                           # open floor, facing east
    at = lambda y: pts([[0.6, y], [0.6, y + 0.05]])             # noqa: E731
    first = watch.update(0.0, at(1.5), pose, (0, 0, 0), 0.5, 0.5, None)
    assert first.people_dist == math.inf                        # beside the way, standing for all it knows
    second = watch.update(0.25, at(1.3), pose, (0, 0, 0), 0.5, 0.5, None)
    assert second.people_dist < 0.6                             # heading into it at 0.8 m/s
    assert second.brace_target is None


def test_watch_braces_when_pushed_backwards(known):
    watch = PeopleWatch(known, P)
    pose = np.array([10.0, 8.5, 0.0])
    press = pts([[0.35, 0.0], [0.33, 0.08]])                    # someone pressing on the front
    view = watch.update(0.0, press, pose, (0.0, 0.0, 0.0), -0.2, 0.0, None)
    push_from = people.press_bearing(press, P)
    heading = math.atan2(view.brace_target[1], view.brace_target[0])
    assert abs(math.cos(heading - push_from)) < 1e-9            # wheels across the push
    assert watch.braces == 1
    # still pressed: the brace is held; nobody pressing for brace_hold seconds: released
    assert watch.update(1.0, press, pose, (0.0, 0.0, 0.0), 0.0, 0.0, None).brace_target is not None
    assert watch.update(1.5 + P.brace_hold, Obstacles.empty(), pose, (0, 0, 0), 0.0, 0.0, None).brace_target is None
    # a wall the map knows pressing on the bumper is no push
    wall = PeopleWatch(known, P).update(0.0, pts([[0.3, 0.0]]), np.array([0.42, 10.0, math.pi]), (0, 0, 0),
                                        -0.2, 0.0, None)
    assert wall.brace_target is None
