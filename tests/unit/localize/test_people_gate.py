"""Readings that end on tracked people are left out of the correction (§3.1.6; issue 16, crowds): the
kernel against numpy, the core's gate on a scan where a row of visitors reads like a wall, and the
localizer's own short-term tracks (shared.people) plus detection's."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.localize import kernels
from services.localize.filters import LABEL_FILTERED
from services.localize.people import PeopleGate, solid_clearance_grid
from tests.unit.localize.conftest import make_localizer
from tests.unit.localize.test_core import ANGLES, scan_at

POSE = (2.6, 2.0, 0.0)
ROW_X = 5.55                  # visitors standing shoulder to shoulder 0.35 m in front of the east wall (x 5.9)


def test_ends_near_matches_numpy():
    rng = np.random.default_rng(7)
    r = rng.uniform(0.1, 10.0, 400)
    r[::17] = 10.0                                            # max-range readings end nowhere
    a = rng.uniform(-math.pi, math.pi, 400)
    pose = np.array([1.0, -2.0, 0.7])
    people = rng.uniform(-6, 8, (9, 2))
    got = kernels.ends_near(r, a, 10.0, pose, people, 0.8)
    ex, ey = pose[0] + r * np.cos(pose[2] + a), pose[1] + r * np.sin(pose[2] + a)
    d = np.hypot(ex[:, None] - people[None, :, 0], ey[:, None] - people[None, :, 1]).min(axis=1)
    want = (d <= 0.8) & (r < 10.0 - 1e-3)
    assert want.sum() > 10 and np.array_equal(got, want)
    assert not kernels.ends_near(r, a, 10.0, pose, np.zeros((0, 2)), 0.8).any()


def _row_scan(asm):
    """The true scan with the beams toward the east wall cut short by a row of people at x = ROW_X, and
    the row's people (every 0.5 m)."""
    ranges = scan_at(asm, *POSE).astype(np.float64)
    dx = np.cos(POSE[2] + ANGLES)
    hit_y = POSE[1] + (ROW_X - POSE[0]) * np.tan(POSE[2] + ANGLES)
    row = (dx > 0.1) & (np.abs(hit_y - 2.0) < 1.2) & ((ROW_X - POSE[0]) / np.maximum(dx, 1e-9) < ranges)
    ranges[row] = (ROW_X - POSE[0]) / dx[row]
    people = np.column_stack([np.full(5, ROW_X + 0.2), np.linspace(1.0, 3.0, 5)])
    return ranges, row, people


def _spread(loc):
    """A belief around POSE wide enough along x that some of it expects the east wall where the row stands
    (a robot that drove blind for a while)."""
    loc.reset_pose(*POSE)
    loc.predict(np.zeros(3), 100.0)
    loc.summary()                                     # the estimate the next scan's endpoints are seen from


def _posterior(loc, ranges, people=None):
    _spread(loc)
    corr = loc.correct("laser", ranges, ANGLES, 10.0, people=people)
    return corr, dict(zip(loc.states.tolist(), loc.p.tolist(), strict=True)), loc.summary().mean


def test_a_row_of_people_drags_the_distance_filter_but_not_the_people_gate(room):
    asm = make_localizer(room, filter="distance", distance_threshold=0.6)
    loc = asm.localizer
    ranges, row, people = _row_scan(asm)
    true = scan_at(asm, *POSE).astype(np.float64)
    assert row.sum() >= 30
    corr, _, dragged = _posterior(loc, ranges)
    assert corr.used[row].mean() > 0.9                     # the row reads like the wall seen from farther east
    _, _, clean = _posterior(loc, true)
    assert dragged[0] - clean[0] > 0.1                     # and pulls the belief toward it
    corr, gated, _ = _posterior(loc, ranges, people)
    assert not corr.used[row].any() and (corr.labels[row] == LABEL_FILTERED).all() and corr.on_people >= row.sum()
    _, gated_true, _ = _posterior(loc, true, people)
    # with the tracks the row's readings say nothing: the same posterior as if the wall had been seen
    assert gated.keys() == gated_true.keys()
    assert np.allclose([gated[k] for k in gated], [gated_true[k] for k in gated], rtol=1e-9)


def test_people_may_not_take_most_of_a_scan(room):
    asm = make_localizer(room, filter="distance", people_max_fraction=0.05)
    loc = asm.localizer
    ranges, row, people = _row_scan(asm)
    _spread(loc)
    corr = loc.correct("laser", ranges, ANGLES, 10.0, people=people)
    assert corr.on_people == 0 and corr.used[row].mean() > 0.5     # a "person" that is most of the scan is not one


def test_the_gate_tracks_people_from_short_readings_and_takes_detections(room):
    asm = make_localizer(room)
    fine = asm.layers.fine
    gate = PeopleGate(fine.grid, solid_clearance_grid(fine.solid, fine.grid.resolution))
    pose = np.array(POSE)
    ranges = scan_at(asm, *POSE).astype(np.float64)
    wall = np.flatnonzero(np.abs(ANGLES - 1.2) < 0.06)            # short-looking readings that end on a wall
    on_line = np.abs(ANGLES) < 1.0
    for k, t in enumerate(np.arange(0.0, 0.5, 0.125)):
        y = 2.0 + 0.5 * t                                        # someone 1.5 m ahead, walking north
        person = on_line & (np.abs(POSE[1] + 1.5 * np.tan(ANGLES) - y) < 0.2)
        r = ranges.copy()
        r[person] = 1.5 / np.cos(ANGLES[person])
        p_short = np.zeros(len(ranges))
        p_short[person] = 0.99
        p_short[wall] = 0.95
        gate.observe(t, pose, r, ANGLES, p_short, 10.0)
        if k == 0:
            assert len(gate.at(t)) == 0                          # one sighting is not yet a track
    at = gate.at(0.5)
    assert len(at) == 1 and at[0, 0] == pytest.approx(POSE[0] + 1.5 + 0.2, abs=0.1)
    assert at[0, 1] > 2.1                                        # carried along by its velocity
    gate.external(0.5, np.array([[4.0, 3.0, 1.0, 0.0, 0.0, 0.9]]))
    both = gate.at(0.75)
    assert len(both) == 2 and both[1, 0] == pytest.approx(4.25)
    # while detection's tracks are at hand they stand for the own ones: the own tracker rests
    gate.observe(0.625, pose, r, ANGLES, p_short, 10.0)
    only = gate.at(0.75)
    assert len(only) == 1 and only[0, 0] == pytest.approx(4.25)
    assert len(gate.at(2.0)) == 0                                # stale tracks are dropped
    for t in (2.0, 2.125):                                       # detection silent: own tracking resumes
        gate.observe(t, pose, r, ANGLES, p_short, 10.0)
    assert len(gate.at(2.125)) == 1
    with pytest.raises(ValueError):
        gate.external(1.0, np.array([[1.0, np.nan, 0.0, 0.0]]))


def _ring():
    """Tracked people along every wall of the room (every 0.5 m): nearly every reading ends near one."""
    return np.array([(x, y) for x in np.arange(0.5, 5.6, 0.5) for y in (0.35, 3.65)] +
                    [(0.35, y) for y in np.arange(0.5, 3.6, 0.5)])


def test_readings_on_people_that_the_belief_expects_stay(room):
    asm = make_localizer(room, filter="distance")
    loc = asm.localizer
    _, row, people = _row_scan(asm)
    true = scan_at(asm, *POSE).astype(np.float64)
    loc.reset_pose(*POSE)
    loc.summary()
    near = loc._on_people(true, ANGLES, 10.0, people)
    assert near[row].all()                                 # the wall behind the row's people ends near them ...
    corr = loc.correct("laser", true, ANGLES, 10.0, people=people)
    # ... but the belief expects it under all of its mass: it cannot pull the belief, and it stays
    assert corr.on_people == 0 and corr.used[row].all()


def test_the_gate_holds_where_people_surround_the_robot(room):
    asm = make_localizer(room, filter="distance")
    loc = asm.localizer
    ranges, row, people = _row_scan(asm)
    crowd = np.vstack([people, _ring()])
    loc.reset_pose(*POSE)
    loc.predict(np.zeros(3), 4.0)                          # a belief a few centimetres wide
    loc.summary()
    near = loc._on_people(ranges, ANGLES, 10.0, crowd)
    assert near.sum() > 0.8 * len(ranges)                  # people around nearly every reading's end
    corr = loc.correct("laser", ranges, ANGLES, 10.0, people=crowd)
    # the readings on people that part of the belief finds short are left out all the same (the row's among
    # them), the expected ones stay: most of the scan is still used
    assert not corr.used[row].any() and corr.on_people > row.sum() // 2
    assert corr.n_used > 0.6 * len(ranges)
    assert corr.on_people < near.sum() // 2
