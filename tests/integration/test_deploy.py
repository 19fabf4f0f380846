"""`rhino deploy` (paper §6): the whole system through 10 simulated minutes, reproducibly."""

import pytest

from tests.deploy_day import HOURS


def _without_timing(r: dict) -> dict:
    return {k: v for k, v in r.items() if k not in ("timing", "report")}


def test_same_seed_same_json(deployed_day):
    (a, b), _ = deployed_day
    assert _without_timing(a) == _without_timing(b)


def test_the_day_happened(deployed_day):
    (a, _), report = deployed_day
    s = a["statistics"]
    assert s["hours"] == pytest.approx(HOURS, abs=1e-4)
    # the scenario's events were carried out: a crowd, presses, web requests, the night
    ev = s["scenario"]["events"]
    assert ev.get("web", 0) >= 1 and ev.get("press", 0) >= 1 and ev.get("night") == 1
    assert s["visitors_peak"] > 0
    # the robot moved (the truth's odometer) and localize tracked it against the truth
    assert s["distance_km"] > 0.002
    assert s["max_speed_mps"] <= 0.8 + 1e-6
    loc = s["localization"]
    assert loc["samples"] > 100 and loc["mean_cm"] < 30 and loc["times_lost"] == 0
    # every web request the scenario sent is accounted for: in the journal of tasks or refused by web_position
    assert s["requests"]["by_origin"]["web"]["served"] + s["requests"]["by_origin"]["web"]["failed"] + \
        s["requests"]["by_origin"]["web"]["open"] == s["scenario"]["web_sent"]
    assert s["hazard_entries"] == 0 and s["invisible_collisions"] == 0
    # a tour was given: a request served to the end (every item explained), exhibits explained by the robot
    assert s["requests"]["served"] >= 1 and s["exhibits_explained"] >= 1, s["requests"]
    # every node ran without a handler error
    assert all(n["errors"] == 0 for n in a["nodes"].values()), {k: n["errors"] for k, n in a["nodes"].items()}
    assert a["timing"]["node_steps"] > 0 and report.is_dir()


def test_a_battery_change_pauses_tasks_and_the_requests_made_then_fail_with_that_reason(deployed_day):
    (a, _), _ = deployed_day
    s, tasks = a["statistics"], a["nodes"]["tasks"]["tasks"]
    assert s["scenario"]["battery_changes"] == 1 and s["scenario"]["events"]["battery_end"] == 1
    assert tasks["operator_pauses"] == 1
    r = s["requests"]
    # the web request made during the change failed with the reason (refused by web_position or by tasks) ...
    assert r["failed_reasons"].get("battery change", 0) >= 1, r
    assert r["failed_excused"] == r["failed_reasons"]["battery change"]
    assert r["refused_before_tasks"] + tasks["refused_paused"] == r["failed_reasons"]["battery change"]
    # ... and those failures only: the one being served when it began was kept and served after it
    assert set(r["failed_reasons"]) == {"battery change"} and r["served_ratio_excused"] == 1.0, r
    assert r["served_ratio"] < 1.0
