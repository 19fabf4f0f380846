"""compose/deploy/statistics: collisions, localization tracks, motion and request outcomes."""

import numpy as np
import pytest

from compose.deploy.statistics import (
    Detours,
    LocTrack,
    Motion,
    Requests,
    collision_table,
    collisions,
    request_outcome,
    robot_collisions,
    served_ratio,
    way_blocked,
)


def _c(t, what, ident, rt=0.0, ot=0.0, v=0.0):
    return {"t": t, "what": what, "id": ident, "robot_toward": rt, "other_toward": ot, "robot_v": v}


def test_contacts_merged_and_people_only_when_the_robot_drove_into_them():
    cs = [_c(1.0, "person", "3", rt=0.3, v=0.3), _c(1.5, "person", "3", rt=0.3, v=0.3),   # one collision
          _c(4.0, "person", "3", ot=0.8),                                              # they walked in
          _c(5.0, "glass", "g1", rt=0.2, v=0.2), _c(9.0, "wall", "w", v=0.0)]
    cols = collisions(cs)
    assert len(cols) == 4
    t = collision_table(cols)
    assert t["person"] == 1 and t["person_walked_into_robot"] == 1
    assert t["glass"] == 1 and t["wall"] == 1 and t["plate"] == 0
    assert robot_collisions(t) == 3


def test_a_stool_carried_into_the_standing_robot_is_not_its_collision():
    # carnegie seed 2026 at 249 s: a visitor brought stool s1 at 0.47 m/s against the robot standing still
    cols = collisions([_c(249.37, "stool", "s1", rt=0.0, ot=0.467, v=0.0), _c(300.0, "stool", "s2", rt=0.2, v=0.2),
                       _c(310.0, "stool", "s3", rt=0.2, ot=0.1, v=0.2)])     # the robot faster toward it: its own
    t = collision_table(cols)
    assert t["stool"] == 2 and t["stool_carried_into_robot"] == 1 and robot_collisions(t) == 2


def test_lost_and_recovered():
    loc = LocTrack()
    for k in range(20):                    # 2 s above 1 m: not lost yet
        loc.add(k * 0.1, 1.5 if 5 <= k < 25 else 0.1)
    assert loc.lost == 0
    for k in range(20, 60):
        loc.add(k * 0.1, 1.5 if k < 50 else 0.2)
    s = loc.summary()
    assert s["times_lost"] == 1 and s["recovered"] == 1 and not s["lost_at_end"]
    assert s["max_cm"] == pytest.approx(150.0)


def test_motion_mean_speed_while_moving():
    m = Motion()
    for k in range(11):                    # 1 s still, then 1 s at 0.5 m/s
        t = k * 0.2
        v = 0.0 if t < 1.0 else 0.5
        m.add(t, 0.0, 0.0, 0.0, v, max(0.0, t - 1.0) * 0.5)
    s = m.summary()
    assert s["distance_m"] == pytest.approx(0.5)
    assert s["mean_speed_mps"] == pytest.approx(0.5 / 1.0, rel=0.21)
    assert m.pose_at(0.41) == (0.0, 0.0, 0.0) and m.pose_at(5.0) is None


def test_motion_speed_by_mode():
    m = Motion()
    odo = 0.0
    for k in range(21):                    # 1 s at 0.4 m/s in web mode, then 1 s at 0.8 m/s guiding
        t = k * 0.1
        mode, v = ("web", 0.4) if t <= 1.0 else ("guide", 0.8)
        odo += v * 0.1 if k else 0.0
        m.add(t, 0.0, 0.0, 0.0, v, odo, mode)
    s = m.summary()
    assert s["by_mode"]["web"] == {"moving_s": 1.0, "distance_m": 0.4, "mean_speed_mps": 0.4}
    assert s["by_mode"]["guide"] == {"moving_s": 1.0, "distance_m": 0.8, "mean_speed_mps": 0.8}
    assert s["mean_speed_mps"] == pytest.approx(0.6)


def test_request_outcomes_from_the_journal():
    assert request_outcome({"items": {"a": "explained", "b": "explained"}}) == ("served", "")
    assert request_outcome({"items": {"a": "explained", "b": "visiting"}}) == ("open", "")
    assert request_outcome({"items": {"a": "skipped"}, "reasons": {"a": "unreachable"}}) == ("failed", "unreachable")
    assert request_outcome({"items": {"a": "cancelled"}, "cancelled": True}) == ("failed", "cancelled")
    # what tasks journals for a request made while the operator paused it (core.Queue.add while held)
    assert request_outcome({"items": {"a": "skipped", "b": "skipped"},
                            "reasons": {"a": "battery change", "b": "battery change"}}) == ("failed", "battery change")


def test_battery_change_failures_are_failures_with_the_reason_and_left_out_of_the_targets_ratio():
    r = Requests()
    recs = [{"id": "r1", "origin": "web", "t": 1.0, "items": {"a": "pending"}},
            {"id": "r2", "origin": "web", "t": 1.5, "items": {"b": "skipped"}, "reasons": {"b": "battery change"}}]
    snap = {"queue": {"records": recs}}
    r.journal(2.0, snap)
    assert r.counts() == (0, 1) and r.summary()["open_at_end"] == 1
    recs[0] = {"id": "r1", "origin": "web", "t": 1.0, "items": {"a": "explained"}, "done_t": {"a": 3.0}}
    recs.append({"id": "r3", "origin": "button", "t": 2.5, "items": {"c": "skipped"}, "reasons": {"c": "unreachable"}})
    r.journal(3.0, snap)
    r.refuse(4.0, "r4", "web", "battery change", "ada")        # web_position's 409: tasks never saw it
    assert r.counts() == (1, 3)
    s = r.summary(excused=("battery change",))
    assert s["served"] == 1 and s["failed"] == 3 and s["failed_excused"] == 2 and s["refused_before_tasks"] == 1
    assert s["failed_reasons"] == {"battery change": 2, "unreachable": 1}
    assert s["by_origin"] == {"button": {"served": 0, "failed": 1, "open": 0},
                              "web": {"served": 1, "failed": 2, "open": 0}}
    assert s["served_ratio"] == 0.25 and s["served_ratio_excused"] == 0.5 and s["items_explained"] == 1
    assert r.summary()["served_ratio_excused"] == 0.25          # nothing excused unless named
    assert [(rid, w) for _, rid, w in r.timeline] == [("r1", "queued"), ("r2", "queued"), ("r2", "failed"),
                                                      ("r1", "served"), ("r3", "queued"), ("r3", "failed"),
                                                      ("r4", "refused")]
    assert served_ratio(0, 2, 2) is None and served_ratio(0, 0) is None and served_ratio(399, 5, 4) == 0.9975


def test_way_blocked_only_by_what_the_sensors_see_on_the_straight_way():
    target = (2.0, 0.0)
    person_ahead = np.array([[1.0, 0.2]])
    assert way_blocked(target, person_ahead, np.array([6], np.uint8))          # a predicted person, 0.2 m off
    assert not way_blocked(target, person_ahead, np.array([4], np.uint8))      # a map solid (virtual): not
    assert not way_blocked(target, np.array([[1.0, 0.5]]), np.array([0], np.uint8))   # 0.5 m beside the way
    assert not way_blocked(target, np.array([[-0.5, 0.0]]), np.array([0], np.uint8))  # behind the robot
    assert not way_blocked(target, np.array([[2.5, 0.0]]), np.array([0], np.uint8))   # beyond the target
    assert not way_blocked(None, person_ahead, np.array([0], np.uint8))


def test_local_detours_are_episodes_of_driving_round_and_global_ones_the_planners_flag():
    d = Detours()
    for k in range(8):                       # 2 s driving with the way blocked: one local detour
        d.colli(10.0 + 0.25 * k, 0.3, True)
    d.colli(12.0, 0.3, False)
    for k in range(8):                       # blocked again 0.5 s later: the same detour
        d.colli(12.25 + 0.25 * k, 0.3, True)
    for k in range(8):                       # standing still while blocked: waiting, not a detour
        d.colli(20.0 + 0.25 * k, 0.0, True)
    d.colli(30.0, 0.3, True)                 # a glimpse (shorter than LOCAL_MIN_S): none
    d.colli(30.25, 0.3, True)
    assert d.local == 1
    d.colli(40.0, 0.3, True)
    d.colli(40.5, 0.3, True)
    assert d.local == 2
    for flag in (False, True, True, False, True, False):
        d.plan(flag)
    assert d.global_ == 2
