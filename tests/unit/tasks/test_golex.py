"""GOLEX's decision core (Table 5, §5.1, §5.2) driven step by step with what plan and localize would report;
the queue's merging, cancellation and idempotency; the journal's round trip."""

from __future__ import annotations

import math

import numpy as np

from services.tasks.core import Queue
from services.tasks.golex import GolexParams, Inputs, PathInfo, PoseInfo, TaskControl
from shared.museum import load_default_museum

MUSEUM = load_default_museum()


class FakeRobot:
    """Answers GOLEX's directives as plan and localize would: a goal is reached `drive_s` later, a turn at
    once; goals in `unreachable` are reported unreachable. Distances: 1.2 x the straight line. `blocked`
    discs (x, y, r) are occupied on the map: a goal in one is refused, a pose in one has no path to it."""

    def __init__(self, ctl: TaskControl, drive_s: float = 10.0, unreachable: set[str] = frozenset(),
                 invalid: set[str] = frozenset()) -> None:
        self.ctl = ctl
        self.drive_s = drive_s
        self.unreachable = unreachable
        self.invalid = invalid
        self.invalid_at: dict[str, tuple[float, float]] = {}     # only this pose of the item is refused
        self.blocked: list[tuple[float, float, float]] = []
        self.t = 0.0
        self.goal = None
        self.goal_t = 0.0
        self.theta = 0.0
        self.at = tuple(MUSEUM.home[:2])     # where the robot is: the last goal it reached
        self.entropy = 1.0
        self.log: list[tuple[str, object]] = []
        self.presses: list[str] = []

    def inputs(self) -> Inputs:
        path = None
        if self.goal is not None and self.goal.goals:
            g = self.goal
            key = g.label.split("-", 2)[2]
            if key in self.invalid and self.invalid_at.get(key, (g.goals[0].x, g.goals[0].y)) == (
                    g.goals[0].x, g.goals[0].y) or self.in_blocked(g.goals[0].x, g.goals[0].y):
                state = "invalid_goal"
            elif key in self.unreachable:
                state = "unreachable"
            else:
                state = "arrived" if self.t - self.goal_t >= self.drive_s else "ok"
                if state == "arrived":
                    self.at = (g.goals[0].x, g.goals[0].y)
            path = PathInfo(state, g.label, max(0.0, 10.0 - (self.t - self.goal_t)), self.t)
        x, y = self.at
        pose = PoseInfo(x, y, self.theta, self.entropy, self.t)
        presses, self.presses = self.presses, []
        return Inputs(path=path, pose=pose, presses=presses)

    def in_blocked(self, x: float, y: float) -> bool:
        return any(math.hypot(x - bx, y - by) < r for bx, by, r in self.blocked)

    def run(self, seconds: float, dt: float = 0.5) -> None:
        end = self.t + seconds
        while self.t < end:
            for topic, msg in self.ctl.step(self.t, self.inputs()):
                self.log.append((topic, msg))
                if topic == "plan.goal":
                    self.goal, self.goal_t = msg, self.t
                elif topic == "colli.turn":
                    self.theta = msg.theta
                elif topic == "plan.distances.request":
                    p = msg.poses
                    m = 1.2 * np.hypot(*(p[:, None, :2] - p[None, :, :2]).transpose(2, 0, 1))
                    m[:, [self.in_blocked(x, y) for x, y in p[:, :2]]] = np.inf
                    self.ctl.on_distances(msg.query_id, m, self.t)
            self.t += dt

    def actions(self) -> list[str]:
        """drive(x) for each plan.goal with a goal, explain(x) for each say of an exhibit text."""
        out = []
        for topic, msg in self.log:
            if topic == "plan.goal" and msg.goals:
                out.append(f"drive({msg.label.split('-', 2)[2]})")
            elif topic == "interaction.say" and msg.id.startswith("tasks-say"):
                ex = next(e for e in MUSEUM.exhibits if e.short_text == msg.text or e.long_text == msg.text)
                out.append(f"{'explain' if ex.short_text == msg.text else 'more'}({ex.id})")
        return out


def control(**kw) -> TaskControl:
    return TaskControl(MUSEUM, GolexParams(**kw))


def test_fig_21_requests_for_1_and_12_from_home():
    ctl = control()
    bot = FakeRobot(ctl)
    ctl.add_request("r1", "ada", ["1", "12"], "web", 0.0)
    bot.run(200)
    assert bot.actions() == ["drive(1)", "explain(1)", "drive(12)", "explain(12)", "drive(home)"]
    rec = ctl.queue.get("r1")
    assert rec.items == {"1": "explained", "12": "explained"}
    assert ctl.mode() == "idle" and ctl.location == "home"
    topics = [t for t, _ in bot.log]
    first_goal = topics.index("plan.goal")
    # Table 5's drive macro: pan-tilt track, horn, music, then the goal; a turn after arrival.
    assert topics[first_goal - 3:first_goal] == ["interaction.pantilt", "interaction.sound", "interaction.sound"]
    assert "colli.turn" in topics and ("colli.mode", "web") in [(t, getattr(m, "mode", "")) for t, m in bot.log]
    turn = next(m for t, m in bot.log if t == "colli.turn")
    assert math.isclose(turn.theta, MUSEUM.exhibit("1").approach[2]) and turn.tolerance <= math.radians(10)


def test_fig_22_a_request_for_5_while_explaining_1_is_served_before_12():
    ctl = control()
    bot = FakeRobot(ctl)
    ctl.add_request("r1", "ada", ["1", "12"], "web", 0.0)
    while ctl.mode() != "explaining":
        bot.run(0.5)
    ctl.add_request("r2", "bob", ["5"], "web", bot.t)
    bot.run(300)
    assert bot.actions() == ["drive(1)", "explain(1)", "drive(5)", "explain(5)", "drive(12)", "explain(12)",
                             "drive(home)"]


def test_web_items_get_the_camera_stop_and_the_speech_duration():
    ctl = control()
    bot = FakeRobot(ctl, drive_s=5.0)
    ctl.add_request("r1", "ada", ["3"], "web", 0.0)
    bot.run(120)
    from shared.speech import speech_seconds

    say = next(m for t, m in bot.log if t == "interaction.say")
    i_say = next(i for i, (t, _) in enumerate(bot.log) if t == "interaction.say")
    goals = [i for i, (t, m) in enumerate(bot.log) if t == "plan.goal" and m.goals]
    assert len(goals) == 2 and goals[1] > i_say
    # drive(home) only after speech + 30 s for the cameras: recorded by the control's own timeline
    assert ctl.queue.get("r1").done_t["3"] >= 5.0 + speech_seconds(say.text) + 30.0


def test_an_unreachable_exhibit_is_skipped_with_its_reason_and_the_tour_goes_on():
    ctl = control(unreachable_s=5.0, defer_s=30.0)
    bot = FakeRobot(ctl, unreachable={"5"})
    ctl.add_request("r1", "ada", ["5", "1"], "web", 0.0)
    bot.run(300)
    rec = ctl.queue.get("r1")
    assert rec.items["5"] == "skipped" and "unreachable" in rec.reasons["5"]
    assert rec.items["1"] == "explained"
    assert "explain(5)" not in bot.actions() and bot.actions()[-1] == "drive(home)"


def test_lost_localization_pauses_until_it_recovers():
    ctl = control()
    bot = FakeRobot(ctl, drive_s=20.0)
    ctl.add_request("r1", "ada", ["2"], "web", 0.0)
    bot.run(3)
    assert ctl.mode() == "driving"
    bot.entropy = 9.0
    bot.run(2)
    assert ctl.mode() == "paused" and ("colli.mode", "stop") in [(t, getattr(m, "mode", "")) for t, m in bot.log]
    bot.run(30)
    assert ctl.mode() == "paused"                      # it waits, however long
    bot.entropy = 1.0
    bot.run(1)
    assert ctl.mode() == "driving"
    assert [(t, m.mode) for t, m in bot.log if t == "colli.mode"][-1] == ("colli.mode", "web")
    bot.run(200)
    assert ctl.queue.get("r1").items["2"] == "explained"


def test_several_users_asking_for_one_item_are_served_by_one_visit():
    ctl = control()
    bot = FakeRobot(ctl)
    ctl.add_request("r1", "ada", ["9@3", "1"], "web", 0.0)
    ctl.add_request("r2", "bob", ["9@3"], "web", 0.0)
    assert ctl.queue.pending() == ["9@3", "1"]
    bot.run(300)
    assert bot.actions().count("drive(9@3)") == 1
    assert ctl.queue.get("r1").items["9@3"] == ctl.queue.get("r2").items["9@3"] == "explained"


def test_cancel_drops_items_nobody_else_wants():
    q = Queue()
    q.add("a", "ada", ["1", "2"], "web", 0.0)
    q.add("b", "bob", ["2"], "web", 0.0)
    assert q.cancel("a", 1.0) == ["1"]                 # 2 stays: bob wants it
    assert q.pending() == ["2"] and q.get("a").items == {"1": "cancelled", "2": "cancelled"}
    assert q.cancel("a", 2.0) == []                    # twice: nothing more


def test_idempotency_keys_and_request_ids_queue_nothing_twice():
    q = Queue()
    first = q.add("a", "ada", ["1"], "web", 0.0, idempotency_key="k1")
    again = q.add("b", "ada", ["1", "3"], "web", 1.0, idempotency_key="k1")
    assert again.duplicate and again.record is first.record and q.pending() == ["1"]
    assert q.add("a", "ada", ["5"], "web", 2.0).duplicate


def test_the_queue_is_bounded_by_the_distinct_items():
    q = Queue(history=10)
    for i in range(300):
        q.add(f"r{i}", f"u{i}", ["1", "9@2"], "web", float(i))
    assert q.pending() == ["1", "9@2"]
    q.mark("1", "explained", 400.0)
    q.mark("9@2", "explained", 400.0)
    q.add("new", "x", ["2"], "web", 401.0)
    assert len(q.records) <= 11


def test_the_journal_round_trip_continues_mid_drive_without_revisiting():
    ctl = control()
    bot = FakeRobot(ctl)
    ctl.add_request("r1", "ada", ["1", "12", "5"], "web", 0.0)
    while not (ctl.mode() == "driving" and ctl.queue.get("r1").items.get("1") == "explained"):
        bot.run(0.5)
    snap = ctl.snapshot()
    import json

    snap = json.loads(json.dumps(snap))                # what the journal carries
    ctl2 = TaskControl(MUSEUM, GolexParams())
    ctl2.restore(snap)
    bot.ctl = ctl2
    done_before = bot.actions()
    bot.run(400)
    after = bot.actions()[len(done_before):]
    assert after[0] == done_before[-1]                 # the same drive, taken up again
    visits = [a for a in done_before + after if a.startswith("explain")]
    assert sorted(visits) == ["explain(1)", "explain(12)", "explain(5)"]     # each once
    assert ctl2.queue.get("r1").items == {"1": "explained", "12": "explained", "5": "explained"}


def test_a_battery_change_pause_keeps_the_queue_and_refuses_new_requests_with_the_reason():
    """§6: the requests that failed for battery changes were the ones made during the change."""
    q = Queue()
    q.add("a", "ada", ["1", "2"], "web", 0.0)
    q.hold("battery change")
    late = q.add("b", "bob", ["5"], "web", 10.0, idempotency_key="kb")
    assert late.refused == "battery change" and not late.duplicate
    assert q.get("b").items == {"5": "skipped"} and q.get("b").reasons == {"5": "battery change"}
    assert q.pending() == ["1", "2"] and q.get("a").items == {"1": "pending", "2": "pending"}   # kept
    assert q.add("a", "ada", ["1", "2"], "web", 11.0).duplicate          # a retry of a kept one: still queued
    q2 = Queue.restore(q.snapshot())                                    # the journal (a kill -9 while paused)
    assert q2.held == "battery change" and q2.pending() == ["1", "2"] and q2.get("b").items == {"5": "skipped"}
    q2.release()
    retry = q2.add("c", "bob", ["5"], "web", 20.0, idempotency_key="kb")     # bob tries again after the change
    assert retry.refused == "" and not retry.duplicate and q2.pending() == ["1", "2", "5"]


def test_while_paused_no_item_is_started_and_on_resume_the_kept_queue_is_served():
    ctl = control()
    bot = FakeRobot(ctl)
    ctl.add_request("r1", "ada", ["1", "12"], "web", 0.0)
    ctl.queue.hold("battery change")
    bot.run(300)
    assert bot.actions() == [] and ctl.mode() == "paused"
    assert ctl.state_message(bot.t).reason == "battery change"
    assert ctl.add_request("r2", "bob", ["5"], "web", bot.t).refused == "battery change"
    ctl.queue.release()
    bot.run(300)
    assert bot.actions() == ["drive(1)", "explain(1)", "drive(12)", "explain(12)", "drive(home)"]
    assert ctl.queue.get("r1").items == {"1": "explained", "12": "explained"}
    assert ctl.queue.get("r2").items == {"5": "skipped"}                 # refused during the change: not visited


def test_a_pause_mid_visit_ends_the_action_in_progress_and_starts_no_other():
    ctl = control()
    bot = FakeRobot(ctl)
    ctl.add_request("r1", "ada", ["1", "12"], "web", 0.0)
    while not bot.actions():
        bot.run(0.5)
    assert bot.actions() == ["drive(1)"]
    ctl.queue.hold("battery change")
    bot.run(300)
    assert bot.actions() == ["drive(1)"] and ctl.queue.pending() == ["1", "12"] and ctl.mode() == "paused"
    ctl.queue.release()
    bot.run(300)
    assert bot.actions() == ["drive(1)", "explain(1)", "drive(12)", "explain(12)", "drive(home)"]


def press(bot: FakeRobot, colour: str, then: float = 0.5) -> None:
    bot.presses.append(colour)
    bot.run(then)


def test_on_board_tour_buttons_more_or_move_on_and_the_5_s_default():
    ctl = control()
    bot = FakeRobot(ctl, drive_s=3.0)
    bot.run(1)
    assert ctl.lamps == ["red", "yellow", "green"]
    press(bot, "red", then=1.5)                            # Tour 1
    assert ctl.tour == "tour1" and ctl.speed_mode == "guide"
    tour = list(MUSEUM.tours["tour1"])
    while ctl.current is None or ctl.current.phase != "offer":
        bot.run(0.5)
    assert ctl.lamps == ["green", "blue"]
    press(bot, "green")                                    # more: the long text of the first exhibit
    while ctl.current is None or ctl.current.phase != "offer" or ctl.current.action[1] != tour[1]:
        bot.run(0.5)
    press(bot, "blue")                                     # move on
    while ctl.current is None or ctl.current.phase != "offer" or ctl.current.action[1] != tour[2]:
        bot.run(0.5)
    t_offer = bot.t
    while ctl.current is not None and ctl.current.phase == "offer":
        bot.run(0.5)
    assert 4.5 <= bot.t - t_offer <= 6.0                  # no press: move on after five seconds
    acts = bot.actions()
    assert acts[:4] == [f"drive({tour[0]})", f"explain({tour[0]})", f"more({tour[0]})", f"drive({tour[1]})"]
    assert f"more({tour[1]})" not in acts
    # Blue while driving ends the tour: home.
    while ctl.mode() != "driving":
        bot.run(0.5)
    press(bot, "blue")
    bot.run(0.5)
    # on the way home the screen no longer offers "more / move on": its buttons are dark
    screens = [m for t, m in bot.log if t == "interaction.screen"]
    assert screens[-1].lit == [] and "returning" in screens[-1].text and ctl.mode() == "returning"
    bot.run(100)
    assert ctl.tour == "" and ctl.location == "home" and bot.actions()[-1] == "drive(home)"
    screens = [m for t, m in bot.log if t == "interaction.screen"]
    assert screens[-1].lit == ["red", "yellow", "green"]       # waiting at the entrance: the tours offered


def test_idle_buttons_help_and_queue_and_a_press_during_a_web_tour_is_answered():
    ctl = control()
    bot = FakeRobot(ctl)
    bot.run(1)
    press(bot, "green")
    assert any(t == "interaction.say" and m.id == "help" for t, m in bot.log)
    press(bot, "blue")
    assert any(t == "interaction.screen" and m.title == "What I am doing" for t, m in bot.log)
    ctl.add_request("r1", "ada", ["13", "8"], "web", bot.t)
    bot.run(3)
    press(bot, "green")
    answer = [m for t, m in bot.log if t == "interaction.screen" and m.title == "Busy"]
    assert answer and "2 items are queued" in answer[-1].text and ctl.tour == ""
    press(bot, "red")                                       # a tour: after the web item in progress (below)
    answer = [m for t, m in bot.log if t == "interaction.screen" and m.title == "tour1: next"]
    assert answer and "2 items are queued" in answer[-1].text and ctl.tour == "" and ctl.tour_next == "tour1"


def test_visitors_at_the_robot_get_their_tour_between_two_web_items():
    """Issue 18: tasks took the tour buttons only while idle, so with web users queueing all day the visitors
    on board never got a tour. A press during web items starts the tour after the item in progress (its
    explanation and camera stop are not cut short), the web's items wait and are served after the tour."""
    ctl = control(offer_s=1.0, camera_stop_s=5.0)
    bot = FakeRobot(ctl, drive_s=3.0)
    ctl.add_request("r1", "ada", ["13", "8", "5"], "web", 0.0)
    while ctl.mode() != "explaining":
        bot.run(0.5)
    first = ctl.current.action[1]
    say = [m for t, m in bot.log if t == "interaction.screen"][-1]
    assert say.lit == ["red", "yellow"]                      # the tours offered during a web item
    press(bot, "yellow")
    assert ctl.tour == "" and ctl.current.action == ("explain", first)
    bot.run(600)
    acts = bot.actions()
    tour = list(MUSEUM.tours["tour2"])
    explained = [a[8:-1] for a in acts if a.startswith("explain(")]
    assert explained[0] == first
    assert explained[1:1 + len(tour)] == tour                # the whole tour right after it, then the web's items
    # the web's items the tour passed were explained there (one visit for all, §5.2); the others after it
    assert sorted(explained[1 + len(tour):]) == sorted({"13", "8", "5"} - {first} - set(tour))
    assert ctl.queue.get("r1").items == {"13": "explained", "8": "explained", "5": "explained"}
    assert ctl.tour == "" and ctl.location == "home"


def test_tours_and_web_items_alternate():
    """A second press right after a tour does not starve the web: one web item comes first."""
    ctl = control(offer_s=1.0, camera_stop_s=2.0)
    bot = FakeRobot(ctl, drive_s=3.0)
    ctl.add_request("r1", "ada", ["13", "8", "5", "2"], "web", 0.0)
    while ctl.mode() != "explaining":
        bot.run(0.5)
    press(bot, "red")
    while not ctl.tour:
        bot.run(0.5)
    while ctl.tour:
        bot.run(0.5)
    press(bot, "red")                                        # again, as soon as the tour is over
    bot.run(900)
    acts = [a for a in bot.actions() if a.startswith("explain(")]
    tour = [f"explain({e})" for e in MUSEUM.tours["tour1"]]
    k = len(tour)
    assert acts[1:1 + k] == tour and acts[1 + k] not in tour and acts[2 + k:2 + 2 * k] == tour


def test_visitors_standing_on_the_pose_the_robot_explains_from_nearby():
    """The robot got within near_m of the item's pose and no nearer for near_wait_s (visitors on it): it
    explains from there instead of failing the drive after stall_s (issue 18: failures only for batteries)."""
    ctl = control(camera_stop_s=1.0, near_m=1.0, near_wait_s=10.0, stall_s=90.0)
    bot = FakeRobot(ctl)
    ex = MUSEUM.exhibit("5").approach
    ctl.add_request("r1", "ada", ["5"], "web", 0.0)

    plain = bot.inputs

    def stuck_inputs() -> Inputs:                             # plan leads on, the robot stays 0.7 m short
        inp = plain()
        g = bot.goal
        if g is not None and g.goals and g.label.endswith("-5"):
            inp.path = PathInfo("ok", g.label, 0.7, bot.t)
            bot.at = (ex[0] - 0.7, ex[1])
            inp.pose = PoseInfo(ex[0] - 0.7, ex[1], 0.0, 1.0, bot.t)
        return inp

    bot.inputs = stuck_inputs
    bot.run(200)
    rec = ctl.queue.get("r1")
    assert rec.items == {"5": "explained"} and ctl.counts["skipped"] == 0
    goals = [m for t, m in bot.log if t == "plan.goal"]
    i_clear = next(i for i, m in enumerate(goals) if not m.goals)
    assert goals[i_clear - 1].label.endswith("-5")           # the goal withdrawn there, then the turn
    assert any(t == "colli.turn" and math.isclose(m.theta, ex[2]) for t, m in bot.log)


def test_cancelling_the_item_driven_to_turns_the_robot_to_the_next():
    ctl = control()
    bot = FakeRobot(ctl, drive_s=20.0)
    ctl.add_request("r1", "ada", ["1"], "web", 0.0)
    ctl.add_request("r2", "bob", ["12"], "web", 0.0)
    bot.run(3)
    assert ctl.current.action == ("drive", "1")
    assert ctl.cancel_request("r1", bot.t) == ["1"]
    bot.run(100)
    assert bot.actions()[:3] == ["drive(1)", "drive(12)", "explain(12)"]
    assert ctl.queue.get("r1").items == {"1": "cancelled"} and ctl.queue.get("r2").items == {"12": "explained"}


def test_an_item_without_a_path_is_asked_for_again_before_it_is_skipped():
    ctl = control(defer_s=60.0, retry_s=5.0)
    bot = FakeRobot(ctl, drive_s=5.0)
    blocked = {"on": True}
    answer = ctl.on_distances

    def distances(qid, m, now, error=""):
        keys = ctl.query["keys"] if ctl.query else []
        if blocked["on"] and "5" in keys:
            m = m.copy()
            m[:, keys.index("5")] = np.inf              # visitors stand at 5's pose
        return answer(qid, m, now, error)

    ctl.on_distances = distances
    ctl.add_request("r1", "ada", ["5", "1"], "web", 0.0)
    bot.run(55)
    assert ctl.queue.get("r1").items == {"5": "pending", "1": "explained"}      # 5 waits, 1 is served
    bot.run(30)
    assert ctl.queue.get("r1").items == {"5": "skipped", "1": "explained"}      # still no path after 60 s
    assert "60 s" in ctl.queue.get("r1").reasons["5"]
    ctl.add_request("r2", "bob", ["5"], "web", bot.t)
    bot.run(20)
    assert ctl.queue.get("r2").items == {"5": "pending"}
    blocked["on"] = False                                                      # the visitors walked away
    bot.run(80)
    assert ctl.queue.get("r2").items == {"5": "explained"}


def test_an_occupied_goal_is_tried_again_after_the_others_and_skipped_only_after_defer_s():
    ctl = control(unreachable_s=5.0, retry_s=10.0, defer_s=120.0)
    bot = FakeRobot(ctl, drive_s=5.0)
    ex5 = MUSEUM.exhibit("5")
    crowd = [(*ex5.approach[:2], 2.5)]                          # a crowd round 5: no free pose near it either
    bot.blocked = list(crowd)
    ctl.add_request("r1", "ada", ["5", "1"], "web", 0.0)
    bot.run(70)
    assert ctl.queue.get("r1").items == {"5": "pending", "1": "explained"}       # 1 first, 5 still wanted
    bot.blocked = []                                             # they walked on
    bot.run(120)
    assert ctl.queue.get("r1").items == {"5": "explained", "1": "explained"}
    bot.blocked = list(crowd)
    ctl.add_request("r2", "bob", ["5"], "web", bot.t)
    bot.run(250)
    assert ctl.queue.get("r2").items == {"5": "skipped"} and "for 120 s" in ctl.queue.get("r2").reasons["5"]


def test_a_goal_too_near_an_obstacle_on_the_map_gets_the_nearest_free_pose_facing_the_exhibit_and_keeps_it():
    ctl = control(unreachable_s=10.0, retry_s=5.0)
    bot = FakeRobot(ctl, drive_s=5.0)
    vp = MUSEUM.exhibit("9").viewpoints[3]
    ctl.add_request("r1", "ada", ["9@3"], "web", 0.0)
    bot.run(2.0)                                 # on its way to the file's pose
    bot.blocked = [(vp[0], vp[1], 0.2)]          # which the map now holds (an exhibit drawn thicker, a visitor)
    bot.run(60)
    assert ctl.queue.get("r1").items == {"9@3": "explained"}
    goals = [m.goals[0] for t, m in bot.log if t == "plan.goal" and m.goals and m.label.endswith("9@3")]
    assert (goals[0].x, goals[0].y) == vp[:2] and len(goals) == 2            # refused, then the free pose
    g = goals[-1]
    ex = MUSEUM.exhibit("9").position
    off = math.hypot(g.x - vp[0], g.y - vp[1])
    assert 0.2 <= off < 0.5 and not bot.in_blocked(g.x, g.y)                  # the nearest free candidate
    assert abs(math.atan2(ex[1] - g.y, ex[0] - g.x) - g.theta) < 1e-9          # facing the exhibit
    assert bot.theta == g.theta and "free pose" in ctl.reason
    # asked for again later: the free pose at once; and it survives a restart (the journal)
    ctl.add_request("r2", "bob", ["9@3"], "web", bot.t)
    bot.run(60)
    assert ctl.queue.get("r2").items == {"9@3": "explained"}
    again = [m.goals[0] for t, m in bot.log if t == "plan.goal" and m.goals and m.label.endswith("9@3")]
    assert len(again) == 3 and (again[-1].x, again[-1].y) == (g.x, g.y)       # not refused first this time
    fresh = control()
    fresh.restore(ctl.snapshot())
    assert fresh.poses["9@3"] == ctl.poses["9@3"]


def test_a_visitor_standing_on_a_tour_exhibits_pose_the_tour_uses_a_free_pose_near_it_and_goes_on():
    ctl = control(offer_s=1.0)
    bot = FakeRobot(ctl, drive_s=5.0)
    first = MUSEUM.tours["tour1"][0]
    ap = MUSEUM.exhibit(first).approach
    bot.blocked = [(ap[0], ap[1], 0.4)]          # somebody stands right there
    assert ctl.start_tour("tour1", 0.0) == ""
    bot.run(30)
    assert ctl.tour_left[:1] != [first] and ctl.counts["skipped"] == 0
    assert bot.actions()[:3] == [f"drive({first})", f"drive({first})", f"explain({first})"]   # refused, then
    goals = [m.goals[0] for t, m in bot.log if t == "plan.goal" and m.goals and m.label.endswith(f"-{first}")]
    assert bot.in_blocked(goals[0].x, goals[0].y) and not bot.in_blocked(goals[-1].x, goals[-1].y)


def test_a_crowd_round_a_tour_exhibit_is_waited_for_tour_wait_s_then_the_exhibit_is_skipped():
    ctl = control(offer_s=1.0, tour_wait_s=40.0)
    bot = FakeRobot(ctl, drive_s=5.0)
    first, second = MUSEUM.tours["tour1"][:2]
    for ex in (first, second):
        ap = MUSEUM.exhibit(ex).approach
        bot.blocked.append((ap[0], ap[1], 3.0))        # crowds round both, no free pose near either
    assert ctl.start_tour("tour1", 0.0) == ""
    bot.run(30)
    assert ctl.current is not None and ctl.current.action == ("drive", first) and ctl.counts["skipped"] == 0
    bot.blocked.pop(0)                                 # the first crowd walks on: it is explained after all
    bot.run(15)
    assert f"explain({first})" in bot.actions() and ctl.counts["skipped"] == 0
    bot.run(60)                                        # the second's crowd stays: skipped after 40 s
    assert ctl.counts["skipped"] == 1 and second not in ctl.tour_left and "40 s" in ctl.reason


def test_with_no_free_pose_near_it_the_item_waits_then_is_skipped_and_the_requester_told_why():
    ctl = control(unreachable_s=4.0, retry_s=5.0, defer_s=40.0)
    bot = FakeRobot(ctl, drive_s=5.0)
    ex = MUSEUM.exhibit("7")
    bot.blocked = [(*ex.approach[:2], 3.0)]
    ctl.add_request("r1", "ada", ["7"], "web", 0.0)
    bot.run(30)
    assert ctl.queue.get("r1").items == {"7": "pending"} and ctl.alt_t.get("7") is not None
    bot.run(60)
    rec = ctl.queue.get("r1")
    assert rec.items == {"7": "skipped"} and "no path to it on the map for 40 s" in rec.reasons["7"]
    assert ctl.location == "home" or ctl.current is not None and ctl.current.action == ("drive", "home")


def test_drives_are_planned_from_where_the_robot_is_when_its_place_is_crowded_on_the_map():
    ctl = control()
    bot = FakeRobot(ctl, drive_s=5.0)
    answer = ctl.on_distances

    def distances(qid, m, now, error=""):
        keys = ctl.query["keys"] if ctl.query else []
        m = m.copy()
        if "home" in keys:
            m[keys.index("home"), :] = np.inf          # visitors crowd the home pose: no path from it
            m[keys.index("home"), keys.index("home")] = 0.0
        return answer(qid, m, now, error)

    ctl.on_distances = distances
    ctl.add_request("r1", "ada", ["2"], "web", 0.0)
    bot.run(60)
    assert ctl.queue.get("r1").items == {"2": "explained"} and not ctl.deferred
