"""The Kümmerle relation metric against hand-computed relations; track and relation files."""

import math

import numpy as np
import pytest

from shared.relations import TrackError, read_relations, read_track, relation_errors, score_relations, write_track


def test_exact_track_scores_zero():
    stamps = np.array([0.0, 1.0, 2.0])
    poses = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, math.pi / 2], [1.0, 1.0, math.pi / 2]])
    # motions in the frame of the first pose of each pair
    rel = np.array([[0.0, 1.0, 1.0, 0.0, math.pi / 2],
                    [1.0, 2.0, 1.0, 0.0, 0.0],          # moving +y in the world = +x in a frame facing +y
                    [0.0, 2.0, 1.0, 1.0, math.pi / 2]])
    s = score_relations(stamps, poses, rel)
    assert s.n == 3 and s.skipped == 0
    assert s.trans_abs[0] == pytest.approx(0.0, abs=1e-12) and s.rot_abs[0] == pytest.approx(0.0, abs=1e-12)


def test_known_errors():
    stamps = np.array([0.0, 1.0])
    # estimated: moved 1.1 m straight ahead and turned 2 degrees; truth: 1.0 m, no turn
    poses = np.array([[5.0, 5.0, math.pi], [3.9, 5.0, math.pi + math.radians(2)]])
    rel = np.array([[0.0, 1.0, 1.0, 0.0, 0.0]])
    trans, rot, ok = relation_errors(stamps, poses, rel)
    assert ok.all()
    assert trans[0] == pytest.approx(0.1, abs=1e-9)
    assert math.degrees(rot[0]) == pytest.approx(2.0, abs=1e-9)
    s = score_relations(stamps, poses, rel)
    assert s.trans_sq[0] == pytest.approx(0.01, abs=1e-9) and s.rot_sq[0] == pytest.approx(4.0, abs=1e-7)


def test_error_frame_is_the_true_motion():
    # truth: 1 m forward; estimate: 1 m forward and 0.2 m left. The error is 0.2 m whatever the heading.
    for heading in (0.0, 1.0, -2.5):
        c, s = math.cos(heading), math.sin(heading)
        poses = np.array([[0.0, 0.0, heading], [c * 1.0 - s * 0.2, s * 1.0 + c * 0.2, heading]])
        trans, rot, _ = relation_errors(np.array([0.0, 1.0]), poses, np.array([[0.0, 1.0, 1.0, 0.0, 0.0]]))
        assert trans[0] == pytest.approx(0.2, abs=1e-9) and rot[0] == pytest.approx(0.0, abs=1e-12)


def test_missing_stamps_are_skipped():
    stamps = np.array([0.0, 1.0])
    poses = np.zeros((2, 3))
    rel = np.array([[0.0, 1.0, 0.0, 0.0, 0.0], [0.0, 1.5, 0.0, 0.0, 0.0]])
    s = score_relations(stamps, poses, rel)
    assert s.n == 1 and s.skipped == 1


def test_files_round_trip_and_errors(tmp_path):
    t = np.array([976052896.784509, 976052905.167303])
    p = np.array([[1.0, 2.0, 0.5], [1.5, 2.5, -0.5]])
    write_track(tmp_path / "t.txt", t, p, header="test")
    t2, p2 = read_track(tmp_path / "t.txt")
    assert np.allclose(t2, t, atol=1e-6) and np.allclose(p2, p, atol=1e-6)
    (tmp_path / "r.relations").write_text("976052905.167303 976052911.885496 -0.056990 -0.128430 0 0 0 -1.682210\n")
    r = read_relations(tmp_path / "r.relations")
    assert r.shape == (1, 5) and r[0, 4] == pytest.approx(-1.68221)
    (tmp_path / "bad.txt").write_text("1 2 3\n")
    with pytest.raises(TrackError, match="bad.txt:1"):
        read_track(tmp_path / "bad.txt")
    (tmp_path / "bad.relations").write_text("# header\n1 2 x 0 0 0 0 0\n")
    with pytest.raises(TrackError, match="bad.relations:2"):
        read_relations(tmp_path / "bad.relations")


def test_real_relations_file_parses():
    from pathlib import Path

    path = Path(__file__).resolve().parents[3] / "shared" / "data" / "real" / "intel" / "intel.relations"
    if not path.exists():
        pytest.skip("the shared datasets are not beside the project")
    r = read_relations(path)
    assert r.shape == (2984, 5) and np.all(r[:, 1] > r[:, 0] - 1e3)
