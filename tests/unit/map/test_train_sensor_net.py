"""`rhino train-sensor-net` (§3.2.2): patterns from the simulator, progress per epoch, loadable weights."""

from __future__ import annotations

import numpy as np

from compose.cli import main
from compose.commands.train_sensor_net import generate_patterns, sensible_truth, split_by_pose
from services.map.interpretation import InterpretationNetwork, default_ring
from services.map.obstacles import rasterise_polygon
from shared.museum import cad_map, load_default_museum
from shared.polygons import distance_to_segments, points_in_polygon, polygon_edges


def test_tiny_training_run_writes_weights_and_reports_progress(tmp_path, capsys):
    out = tmp_path / "sonar.npz"
    rc = main(["train-sensor-net", "--sensor", "sonar", "--museums", "bonn", "--samples", "20", "--epochs", "2",
               "--cells-per-pose", "100", "--hidden", "8", "--seed", "3", "--out", str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "epoch   1/2" in text and "epoch   2/2" in text and "held-out loss" in text and "hand-made" in text
    net = InterpretationNetwork.load(out)
    assert net.ring.compatible(default_ring("sonar")) and [w.shape for w in net.weights] == [(6, 8), (8, 1)]
    assert net.meta["museums"] == ["bonn"] and net.meta["samples"] == 20 and net.meta["epochs"] == 2


def test_bad_arguments_exit_2_with_a_message(tmp_path, capsys):
    assert main(["train-sensor-net", "--hidden", "a,b", "--out", str(tmp_path / "w.npz")]) == 2
    assert "--hidden" in capsys.readouterr().err
    assert main(["train-sensor-net", "--museums", "atlantis", "--samples", "10", "--epochs", "1",
                 "--out", str(tmp_path / "w.npz")]) == 2
    assert "atlantis" in capsys.readouterr().err
    assert not (tmp_path / "w.npz").exists()


def test_patterns_are_labelled_by_what_the_sensor_can_detect():
    museum = load_default_museum()
    grid = cad_map(museum, 0.15).grid
    sonar, laser = sensible_truth(museum, grid, "sonar"), sensible_truth(museum, grid, "laser")
    cad = cad_map(museum, 0.15)
    assert np.array_equal(laser, cad.visible)                   # glass and plates: not sensible to lasers
    only_sonar = sonar & ~laser                                 # glass echoes sound, not light
    gx, gy = grid.cell_centers()
    centres = np.column_stack([gx[only_sonar], gy[only_sonar]])
    near_glass = np.zeros(len(centres), bool)
    for g in museum.glass_cases:
        near_glass |= distance_to_segments(centres, polygon_edges(g.polygon)).min(axis=1) <= 0.15 * 0.75
        near_glass |= points_in_polygon(centres, g.polygon)
    assert only_sonar.sum() > 20 and near_glass.all()
    for p in museum.plates:                                     # plates lie below every sensor
        (ix0, iy0, ix1, iy1), cells = rasterise_polygon(p.polygon, grid)
        inside = np.zeros(grid.shape, bool)
        inside[iy0:iy1, ix0:ix1] = cells
        assert not sonar[inside & ~cad.visible].any()
    data = generate_patterns("bonn", "laser", 30, np.random.Generator(np.random.PCG64(2)), cells_per_pose=200)
    assert data.x.shape == (30 * 200, 6) and 0.02 < data.y.mean() < 0.5
    assert np.all((data.x[:, 0] >= 0) & (data.x[:, 0] <= 1.0)) and np.all((data.x[:, 1] >= 0) & (data.x[:, 1] < 1))
    train, held = split_by_pose(data, 0.2)
    assert len(held.y) == 6 * 200 and held.pose.max() == 5
