"""`rhino chaos` (issue 18): under the supervisor of `rhino up`, kill -9 of services (plan first, while the
robot drives; tasks second, with a web request sent while it is down), a Redis restart and a link cut, while
a web client asks for tours and a viewer watches. Nothing acknowledged is lost, and the robot reaches the
goal whose planner was killed on the way."""

from __future__ import annotations

import io
import json

from compose.commands.chaos import Chaos, plan_faults, print_report

MINUTES = 1.0          # the faults' part; start-up of the 10 services (~40 s) and the settling come on top


def test_the_fault_schedule_is_seeded_and_complete():
    services = ["sim", "base", "plan", "tasks", "localize", "router"]
    a = plan_faults(7, 120.0, 15.0, services)
    assert a == plan_faults(7, 120.0, 15.0, services) and a != plan_faults(8, 120.0, 15.0, services)
    kills = [f for f in a if f.kind == "kill"]
    assert [f.target for f in kills[:2]] == ["plan", "tasks"]
    assert all(f.target != "sim" for f in kills) and all(f.t <= 100.0 for f in kills)
    assert [f.kind for f in a].count("redis") == 1 and [f.kind for f in a].count("link") == 1
    assert 5 <= len(kills) <= 9


def test_a_chaos_run_loses_nothing_acknowledged():
    report = Chaos(MINUTES, seed=3, kill_every=10.0, request_every=5.0, port_offset=2300, settle_s=90.0).run()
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
    # plan was killed while the robot drove to the first request's exhibit: it got there all the same
    assert report["first_request"] == "served"
    assert report["viewer_frames"] > 0
