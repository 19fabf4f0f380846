"""services.map.logmap: occupancy maps from scans at known poses, written and read back as map_server pairs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.map.logmap import LogMapParams, map_extent, map_from_scans
from shared.logs import ScanRecord
from shared.mapio import read_map, write_map

ROOM = (0.0, 0.0, 6.0, 4.0)          # x0, y0, x1, y1: the walls' inner faces
ANGLES = np.linspace(-math.pi / 2, math.pi / 2, 181)


def _ranges(pose, angles, room=ROOM):
    """Distance from the pose to the room's walls along each beam (exact ray-box exit)."""
    x, y, th = pose
    x0, y0, x1, y1 = room
    a = th + angles
    c, s = np.cos(a), np.sin(a)
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = np.where(c > 0, (x1 - x) / c, np.where(c < 0, (x0 - x) / c, np.inf))
        ty = np.where(s > 0, (y1 - y) / s, np.where(s < 0, (y0 - y) / s, np.inf))
    return np.minimum(tx, ty).astype(np.float32)


def _scans(poses):
    return [ScanRecord("laser", float(k), _ranges(p, ANGLES), ANGLES, 81.83, p) for k, p in enumerate(poses)]


POSES = [(1.5, 2.0, 0.0), (4.5, 2.0, math.pi), (3.0, 1.0, math.pi / 2), (3.0, 3.0, -math.pi / 2)]


def test_walls_are_occupied_the_floor_free_and_what_no_beam_saw_unknown():
    m = map_from_scans(_scans(POSES), LogMapParams(resolution=0.05, margin=0.5))
    g = m.grid

    def at(x, y):
        ix, iy = g.world_to_cell(x, y)
        return ix, iy

    for x, y in [(6.01, 2.0), (0.01, 1.0), (3.0, 4.01), (2.0, 0.01)]:        # at each wall face
        ix, iy = at(x, y)
        assert m.occupied[iy, ix], (x, y)
    for x, y in [(3.0, 2.0), (1.0, 1.0), (5.0, 3.0)]:
        ix, iy = at(x, y)
        assert m.free[iy, ix], (x, y)
    ix, iy = at(6.4, 2.0)                                                       # behind a wall
    assert m.unknown[iy, ix]
    # the grid covers the hits and the margin, nothing more
    x0, x1, y0, y1 = g.extent
    assert x0 == pytest.approx(-0.5, abs=0.06) and x1 == pytest.approx(6.5, abs=0.06)
    assert y0 == pytest.approx(-0.5, abs=0.06) and y1 == pytest.approx(4.5, abs=0.06)


def test_no_return_readings_only_clear_and_do_not_widen_the_map():
    p = (3.0, 2.0, 0.0)
    r = _ranges(p, ANGLES)
    r[80:100] = 81.83                               # no echo straight ahead
    scans = [ScanRecord("laser", 0.0, r, ANGLES, 81.83, p)]
    params = LogMapParams(resolution=0.05, margin=0.5, max_beam=10.0)
    m = map_from_scans(scans, params)
    ix, iy = m.grid.world_to_cell(6.01, 2.0)
    assert not m.occupied[iy, ix]                   # the wall ahead was not seen
    assert m.occupancy[iy, m.grid.world_to_cell(5.5, 2.0)[0]] < 0.5        # ... but the beams cleared it
    assert map_extent(scans, params).extent[1] == pytest.approx(6.5, abs=0.06)


def _wall_x(m, y: float) -> float:
    """x of the farthest occupied cell centre in the row at y."""
    _, iy = m.grid.world_to_cell(0.0, y)
    ix = np.flatnonzero(m.occupied[iy])
    return float(m.grid.cell_to_world(ix.max(), iy)[0])


def test_the_laser_offset_on_the_robot_moves_the_hits():
    scans = _scans([(2.9, 2.0, 0.0)])
    # ranges were taken from x = 2.9; if the laser sits 0.1 m ahead of the robot, the wall is 0.1 m further
    plain = map_from_scans(scans, LogMapParams(resolution=0.05, margin=0.5))
    moved = map_from_scans(scans, LogMapParams(resolution=0.05, margin=0.5, laser_offset=(0.1, 0.0, 0.0)))
    assert _wall_x(plain, 2.0) == pytest.approx(6.0, abs=0.05)
    assert _wall_x(moved, 2.0) - _wall_x(plain, 2.0) == pytest.approx(0.1, abs=0.01)


def test_unevenly_spaced_beams_are_refused():
    a = ANGLES.copy()
    a[5] += 0.01
    with pytest.raises(ValueError, match="evenly spaced"):
        map_from_scans([ScanRecord("laser", 0.0, _ranges(POSES[0], a), a, 81.83, POSES[0])])


def test_write_and_read_round_trip(tmp_path):
    m = map_from_scans(_scans(POSES), LogMapParams(resolution=0.05, margin=0.5))
    pgm, yaml = write_map(tmp_path / "room.yaml", m)
    assert pgm.read_bytes().startswith(b"P5") and "resolution: 0.05" in yaml.read_text()
    back = read_map(yaml)
    assert back.grid == m.grid
    between = ~m.unknown & ~m.occupied & ~m.free          # map_server reads these as unknown
    assert np.array_equal(back.unknown, m.unknown | between)
    assert np.array_equal(back.occupied, m.occupied) and np.array_equal(back.free, m.free)
    known = ~back.unknown
    assert np.max(np.abs(back.occupancy[known] - m.occupancy[known])) <= 0.5 / 255 + 1e-6
