"""shared.people (§3.1.7): unexpected endpoints clustered into people, and people tracked over time."""

import math

import numpy as np
import pytest

from shared.people import (
    PeopleParams,
    PeopleTracker,
    cluster_endpoints,
    match_nearest,
    people_from_endpoints,
    split_labels,
)


def arc(cx: float, cy: float, sensor=(0.0, 0.0), r: float = 0.25, step_deg: float = 1.0) -> np.ndarray:
    """The laser endpoints on the near side of a disc (a person) seen from `sensor`, in scan order."""
    d = math.hypot(cx - sensor[0], cy - sensor[1])
    b = math.atan2(cy - sensor[1], cx - sensor[0])
    half = math.asin(r / d)
    angs = np.arange(b - half + 1e-3, b + half, math.radians(step_deg))
    pts = []
    for a in angs:
        ux, uy = math.cos(a), math.sin(a)
        ox, oy = sensor[0] - cx, sensor[1] - cy
        bq = ox * ux + oy * uy
        disc = bq * bq - (ox * ox + oy * oy - r * r)
        if disc >= 0:
            t = -bq - math.sqrt(disc)
            pts.append((sensor[0] + t * ux, sensor[1] + t * uy))
    return np.array(pts)


def test_two_people_apart_are_two_and_each_centre_lies_behind_the_seen_surface():
    a, b = arc(3.0, 0.0), arc(3.0, 1.2)
    people = people_from_endpoints(np.vstack([a, b]), (0.0, 0.0))
    assert people.shape == (2, 2)
    assert np.hypot(*(people[0] - (3.0, 0.0))) < 0.08 and np.hypot(*(people[1] - (3.0, 1.2))) < 0.08


def test_single_points_and_wide_clusters_are_not_people():
    wall = np.column_stack([np.full(40, 4.0), np.linspace(-1.0, 1.0, 40)])     # 2 m of something flat
    lone = np.array([[2.0, 3.0]])
    assert people_from_endpoints(np.vstack([wall, lone]), (0.0, 0.0)).shape == (0, 2)


def test_cluster_wraps_round_the_scan():
    pts = np.array([[1.0, 0.05], [1.0, 0.1], [0.0, 3.0], [1.0, -0.05]])
    assert cluster_endpoints(pts, 0.3).tolist() == [0, 0, 1, 0]


def test_match_is_one_to_one_nearest_first_within_the_gate():
    pred = np.array([[0.0, 0.0], [1.0, 0.0]])
    det = np.array([[0.9, 0.0], [0.2, 0.0], [5.0, 5.0]])
    assert match_nearest(pred, det, 0.5).tolist() == [1, 0, -1]


def test_a_walker_gets_its_velocity_a_stander_its_still_time_and_a_lost_one_goes():
    tr = PeopleTracker(PeopleParams(keep_s=1.0))
    for k in range(17):                          # 2 s at 8 Hz: one walks at 1 m/s along x, one stands
        t = k / 8.0
        tr.update(t, np.array([[t * 1.0, 0.0], [3.0, 3.0]]))
    tracks, ids = tr.tracks()
    assert ids.tolist() == [1, 2]
    walker, stander = tracks
    assert walker[2] == pytest.approx(1.0, abs=0.1) and abs(walker[3]) < 0.05
    assert walker[4] == 0.0 and stander[4] == pytest.approx(2.0, abs=0.2)
    assert stander[5] > 0.9
    tr.update(2.5, np.array([[3.0, 3.05]]))      # the walker is not seen for 0.5 s: it coasts on
    tracks, ids = tr.tracks()
    assert ids.tolist() == [1, 2] and tracks[0, 0] > 2.0
    tr.update(3.2, np.array([[3.0, 3.0]]))       # 1.2 s unseen: gone; the stander keeps its id
    tracks, ids = tr.tracks()
    assert ids.tolist() == [2]


def test_a_new_track_is_reported_only_once_confirmed():
    tr = PeopleTracker()
    tr.update(0.0, np.array([[1.0, 1.0]]))
    assert tr.tracks()[0].shape == (0, 6)
    tr.update(0.125, np.array([[1.0, 1.0]]))
    assert tr.tracks()[1].tolist() == [1]


def test_two_people_side_by_side_are_split_where_one_body_ends():
    a, b = arc(3.0, 0.0), arc(3.0, 0.55)          # surfaces 5 cm apart: one group of endpoints
    pts = np.vstack([a, b])
    assert cluster_endpoints(pts, 0.35).max() == 0
    people = people_from_endpoints(pts, (0.0, 0.0))
    assert people.shape == (2, 2)
    assert np.hypot(*(people[0] - (3.0, 0.0))) < 0.12 and np.hypot(*(people[1] - (3.0, 0.55))) < 0.12


def test_a_stool_sized_object_is_not_reported_once_its_size_is_known():
    """The laser's range noise (about 1.6 cm at 2 m, sim.sensors) makes a fit of the near side a little short."""
    tr = PeopleTracker()
    rng = np.random.default_rng(7)
    for k in range(10):
        pts = np.vstack([arc(2.0, 0.0, r=0.2), arc(2.0, 1.5, r=0.25)])
        pts += rng.normal(0.0, 0.016, (len(pts), 1)) * pts / np.hypot(*pts.T)[:, None]
        people, size = people_from_endpoints(pts, (0.0, 0.0), with_size=True)
        tr.update(k / 8.0, people, size)
    tracks, ids = tr.tracks()
    assert ids.tolist() == [2] and tr.objects().tolist() == [True, False]
    assert np.hypot(tracks[0, 0] - 2.0, tracks[0, 1] - 1.5) < 0.1


def test_split_labels_splits_groups_wider_than_a_person_also_across_the_scan_wrap():
    """Per point: one contour two people wide gets two labels, split where split_people splits it; a narrow
    group and one the scan's wrap joined (its tail at the scan's end) are handled alike."""
    a = np.column_stack([np.full(9, 1.0), np.linspace(-0.6, -0.2, 9)])
    b = np.column_stack([np.full(9, 1.0), np.linspace(0.05, 0.45, 9)])
    one = np.vstack([a, b])                               # 0.25 m jump between them, gap 0.35 m not exceeded
    lab = cluster_endpoints(one, 0.35)
    assert lab.max() == 0
    assert split_labels(one, lab, 0.65).tolist() == [0] * 9 + [1] * 9
    assert split_labels(a, cluster_endpoints(a, 0.35), 0.65).tolist() == [0] * 9       # 0.4 m: one person
    far = np.array([[5.0, 5.0], [5.0, 5.1]])
    wrapped = np.vstack([b, far, a])                      # b continues a across the wrap
    lab = cluster_endpoints(wrapped, 0.35)
    assert lab.tolist() == [0] * 9 + [1] * 2 + [0] * 9
    out = split_labels(wrapped, lab, 0.65)
    assert len(set(out[:9].tolist())) == 1 and len(set(out[11:].tolist())) == 1
    assert len({out[0], out[9], out[11]}) == 3
