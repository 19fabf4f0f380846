"""detection core (§3.1.7, §5.3): unexpected endpoints, who is in the way, the progress criterion, the horn."""

import math

import numpy as np
import pytest

from services.detection.core import (
    ClearanceLookup,
    HornTrigger,
    ProgressMonitor,
    distance_to_polyline,
    in_the_way,
    unexpected_endpoints,
)


def test_unexpected_endpoints_label_or_short_reading_not_max_range_in_world_frame():
    ranges = np.array([2.0, 3.0, 10.0, 4.0, 5.0], np.float32)
    angles = np.array([0.0, 0.5, 1.0, 1.5, -1.0], np.float32)
    labels = np.array([2, 0, 2, 1, 1], np.uint8)
    dh = np.array([0.1, 0.0, 0.1, 0.0, 0.0], np.float32)
    ps = np.array([0.99, 0.1, 0.99, 0.95, np.nan], np.float32)
    pts = unexpected_endpoints(ranges, angles, labels, dh, ps, (1.0, 1.0, math.pi / 2), None, 10.0, 0.9)
    # beam 0 (label), beam 3 (P_short 0.95); beam 2 is a max-range reading; scan order from angle 0 up
    assert pts == pytest.approx(np.array([[1.0, 3.0], [1.0 - 4.0 * math.sin(1.5), 1.0 + 4.0 * math.cos(1.5)]]),
                                abs=1e-5)
    labels_only = unexpected_endpoints(ranges, angles, labels, dh, ps, (0.0, 0.0, 0.0), None, 10.0, None)
    assert labels_only.shape == (1, 2)


def test_in_the_way_is_near_the_next_metres_of_the_path():
    path = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [3.0, 3.0]])
    people = np.array([[1.5, 0.5], [1.5, 1.0], [3.0, 2.5], [-1.0, 0.0]])
    way = in_the_way(people, (0.0, 0.0, 0.0), path, 2.0, 0.75)
    assert way.tolist() == [True, False, False, False]     # beside the path; too far aside; too far on; behind
    assert distance_to_polyline(np.array([[1.0, 1.0]]), path)[0] == pytest.approx(1.0)
    # no path: the line straight ahead
    assert in_the_way(people, (0.0, 0.0, math.pi), None, 2.0, 0.5).tolist() == [False, False, False, True]


def test_progress_fails_when_the_robot_gains_too_little_along_its_way():
    pm = ProgressMonitor(window_s=0.5, min_progress=0.2)
    for k in range(5):
        pm.add(k * 0.125, (k * 0.1, 0.0, 0.0), 0.0)          # 0.8 m/s along the way
    assert pm.progress(0.5) == pytest.approx(0.4) and not pm.failing(0.5)
    for k in range(5, 10):
        pm.add(k * 0.125, (0.5, 0.0, 0.0), 0.0)               # stopped
    assert pm.failing(1.125)
    pm.add(1.25, (0.5, 0.0, 0.0), None)                      # no goal: no judgement
    assert pm.progress(1.25) is None and not pm.failing(1.25)


def test_one_horn_per_person_per_interval_even_when_found_again_as_a_new_track():
    h = HornTrigger(interval_s=10.0)
    xy = np.array([[1.0, 0.0], [5.0, 5.0]])
    way = np.array([True, False])
    assert h.decide(0.0, np.array([7, 8]), xy, way, failing=False) == []      # progress fine: no horn
    assert h.decide(1.0, np.array([7, 8]), xy, way, failing=True) == [7]
    assert h.decide(2.0, np.array([7, 8]), xy, way, failing=True) == []
    assert h.decide(3.0, np.array([9]), xy[:1] + 0.1, way[:1], failing=True) == []   # same place, new id
    assert h.decide(10.5, np.array([9]), xy[:1], way[:1], failing=True) == []         # its horn was at 1.0
    assert h.decide(11.5, np.array([9]), xy[:1], way[:1], failing=True) == [9]
    assert h.blown == 2 and h.suppressed == 1


def test_the_clearance_lookup_decides_exactly_as_solid_clearance_and_mostly_without_it():
    from shared.museum import load_default_museum, solid_clearance, static_segments

    museum = load_default_museum()
    rng = np.random.default_rng(7)
    x0, y0, x1, y1 = museum.bounds
    segs, _ = static_segments(museum)
    # random points, points just off the solids' outlines (the hard cases), and points off the lattice's range
    free = rng.uniform([x0 - 1, y0 - 1], [x1 + 1, y1 + 1], (3000, 2))
    k = rng.integers(0, len(segs), 3000)
    u = rng.uniform(0, 1, (3000, 1))
    on = segs[k, :2] + u * (segs[k, 2:] - segs[k, :2]) + rng.normal(0, 0.15, (3000, 2))
    pts = np.vstack([free, on])
    lookup = ClearanceLookup(museum)
    for margin in (0.12, 0.5):
        got = lookup.at_least(pts, margin)
        assert np.array_equal(got, solid_clearance(museum, pts) >= margin)
    assert lookup.exact_points < 0.35 * 2 * len(pts)       # the lattice decided most of them
