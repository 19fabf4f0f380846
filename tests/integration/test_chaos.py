"""`rhino chaos` (issue 18), under the supervisor of `rhino up`: 2 minutes of faults from a kill -9 of plan while
the robot drives to the first exhibit on: kill -9 of services (tasks first, with a web request sent while it is
down), a Redis restart and a link cut, while a web client asks for tours and a viewer watches. Nothing
acknowledged is lost, the robot reaches the goal whose planner was killed on the way, and it drives into
nothing while services are down (the base watchdog, colli's staleness checks, the firmware's watchdog)."""

from __future__ import annotations

import io
import json

from compose.commands.chaos import Chaos, merge_outcome, plan_faults, print_report

MINUTES = 2.0          # the faults' part; start-up of the 10 services and the settling come on top


def test_the_fault_schedule_is_seeded_and_complete():
    services = ["sim", "base", "plan", "tasks", "localize", "router"]
    a = plan_faults(7, 120.0, 15.0, services)
    assert a == plan_faults(7, 120.0, 15.0, services) and a != plan_faults(8, 120.0, 15.0, services)
    kills = [f for f in a if f.kind == "kill"]
    assert kills[0].target == "tasks"
    assert all(f.target != "sim" for f in kills) and all(f.t <= 100.0 for f in kills)
    assert [f.kind for f in a].count("redis") == 1 and [f.kind for f in a].count("link") == 1
    assert 5 <= len(kills) <= 9


def test_a_look_without_an_answer_keeps_what_tasks_last_said():
    # issue 18: tasks' event loop stalled 5 s in the accounting's last look; two GETs timed out and two requests
    # tasks held ("open", in its journal) were counted lost
    assert merge_outcome("open", "") == "open" and merge_outcome("lost", "") == "lost"
    assert merge_outcome("", "") == ""                       # never answered: still counted lost
    assert merge_outcome("open", "lost") == "lost" and merge_outcome("", "served") == "served"


def test_a_chaos_run_loses_nothing_acknowledged():
    report = Chaos(MINUTES, seed=3, kill_every=12.0, request_every=5.0, port_offset=2300, settle_s=60.0).run()
    out = io.StringIO()
    print_report(report, out)
    print(out.getvalue(), json.dumps(report))
    assert report["requests_acknowledged"] >= 4
    assert report["requests_lost"] == 0 == report["chaos_requests_lost"]
    # a request acknowledged while tasks was down was taken once tasks was back
    assert report["acknowledged_while_tasks_down"] >= 1
    assert report["taken_after_tasks_back"] == report["acknowledged_while_tasks_down"]
    # every killed service came back; Redis too; the link was cut
    assert report["kills"] >= 3 and all(t is not None for ts in report["restart_s"].values() for t in ts)
    assert report["restart_s"]["plan"] and report["redis_restart_s"] is not None and report["link_cut_s"] > 0
    # plan was killed while the robot drove to the first request's exhibit: restarted, it had the goal in force
    # (from plan.goal, nobody asked again) and planned on, and the robot got there (the exhibit explained)
    first = report["first_drive"]
    assert first["driving_when_killed"]
    back = first["plan_back"]
    assert back["goals"] == 1 and back["resumed"].get("plan.goal") == 1 and back["state"] not in ("no_goal", None)
    assert first["goal_reached_after_s"] is not None, first
    assert report["viewer_frames"] > 0
    # the robot drove into no wall, case or exhibit while services were down (contacts from the truth)
    kinds = report["collisions_by_kind"]
    assert not any(kinds.get(k) for k in ("wall", "glass", "plate", "exhibit")), report["collision_list"]
    assert report["hazard_entries"] == 0
