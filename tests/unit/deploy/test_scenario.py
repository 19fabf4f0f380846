"""compose/deploy/scenario: the day's events (paper §6), seeded and pure."""

import pytest

from compose.deploy.scenario import (
    BATTERY,
    ScenarioParams,
    choose_press,
    in_battery_change,
    schedule,
    visitors_at,
)

EXHIBITS = [(str(k), 3 if k % 2 else 0) for k in range(1, 14)]
STOOLS = ["s1", "s2", "s3"]


def test_same_seed_same_day_other_seed_other_day():
    p = ScenarioParams(hours=8)
    a, b, c = schedule(p, 4, EXHIBITS, STOOLS), schedule(p, 4, EXHIBITS, STOOLS), schedule(p, 5, EXHIBITS, STOOLS)
    assert a == b
    assert a != c


def test_the_day_has_everything_in_order():
    p = ScenarioParams(hours=8)
    ev = schedule(p, 1, EXHIBITS, STOOLS)
    assert [e.t for e in ev] == sorted(e.t for e in ev)
    kinds = {e.kind for e in ev}
    assert kinds >= {"crowd", "stool", "web", "press", "battery_start", "battery_end", "outage", "night"}
    night = next(e.t for e in ev if e.kind == "night")
    assert night == pytest.approx(7 * 3600)
    # nobody in the museum at night, nobody pressing buttons, web users more often than by day
    assert all(e.args["visitors"] == 0 for e in ev if e.kind == "crowd" and e.t >= night)
    assert not [e for e in ev if e.kind in ("press", "stool") and e.t >= night]
    day_web = sum(1 for e in ev if e.kind == "web" and e.t < night) / (night / 3600)
    night_web = sum(1 for e in ev if e.kind == "web" and e.t >= night) / 1.0
    assert night_web > 2 * day_web
    # peaks of 100+ and the episodes of §5.3 among the crowd draws
    assert max(e.args["visitors"] for e in ev if e.kind == "crowd") >= 100
    assert {e.args.get("episode") for e in ev if e.kind == "crowd"} - {None}
    # the battery changes at the set times, none of the presses inside them
    starts = [e.t for e in ev if e.kind == "battery_start"]
    assert starts == [2.5 * 3600, 5.0 * 3600]
    assert not [e for e in ev if e.kind == "press" and in_battery_change(ev, e.t)]
    assert in_battery_change(ev, 2.5 * 3600 + 10) and not in_battery_change(ev, 2.5 * 3600 + 700)
    # request ids unique, every item an exhibit of the museum
    ids = [e.args["request_id"] for e in ev if e.kind == "web"]
    assert len(ids) == len(set(ids))
    known = {eid for eid, _ in EXHIBITS}
    assert all(it["exhibit"] in known for e in ev if e.kind == "web" for it in e.args["items"])


def test_episode_mix_counts_the_group():
    from sim.visitors import counts_from_mix

    ev = schedule(ScenarioParams(hours=8, episodes_per_h=4), 2, EXHIBITS, STOOLS)
    eps = [e for e in ev if e.kind == "crowd" and "episode" in e.args]
    assert eps
    for e in eps:
        counts = counts_from_mix(e.args["visitors"], e.args["mix"])
        assert sum(counts.values()) == e.args["visitors"]
        assert 3 <= counts[e.args["episode"]] <= 8


def test_visitors_curve():
    p = ScenarioParams(hours=8)
    assert visitors_at(p, 0) < 30
    assert visitors_at(p, 0.125 * p.night_start_s) == p.peak_visitors
    assert visitors_at(p, p.night_start_s) == 0
    assert visitors_at(p, p.night_start_s - 1) < visitors_at(p, 0.625 * p.night_start_s)


def test_short_day_has_no_battery_change_beyond_its_end():
    ev = schedule(ScenarioParams(hours=0.1), 0, EXHIBITS, STOOLS)
    assert not [e for e in ev if e.kind.startswith("battery")]
    assert max(e.t for e in ev) < 360


def test_choose_press():
    assert choose_press("idle", [], 0.0) == "red"
    assert choose_press("idle", [], 0.99) == "green"
    assert choose_press("explaining", ["green", "blue"], 0.9) == "green"
    assert choose_press("explaining", ["green", "blue"], 0.1) == "blue"
    assert choose_press("driving", ["red"], 0.5) is None
    assert choose_press("explaining", [], 0.5) is None


def test_bad_params_refused():
    with pytest.raises(ValueError, match="hours"):
        ScenarioParams(hours=0)
    with pytest.raises(ValueError, match="peak_visitors"):
        ScenarioParams(base_visitors=50, peak_visitors=10)
    assert BATTERY == "battery change"
