"""ROS map_server PGM + YAML: writing and reading round trip, conventions, bad files."""

import numpy as np
import pytest

from shared.geometry import GridSpec
from shared.mapio import MapFileError, OccupancyMap, read_map, read_pgm, write_map


def test_round_trip(tmp_path):
    grid = GridSpec(-3.5, 2.25, 0.05, 4, 3)
    occ = np.array([[0.0, 1.0, np.nan, 0.0],
                    [1.0, 0.0, 0.0, 0.0],
                    [0.0, 0.0, 1.0, np.nan]], dtype=np.float32)
    pgm, yaml = write_map(tmp_path / "m.yaml", OccupancyMap(grid, occ))
    assert pgm.name == "m.pgm" and "origin: [-3.5, 2.25, 0.0]" in yaml.read_text()
    img = read_pgm(pgm)
    # row 0 of the image is the top of the map (iy = 2)
    assert img.shape == (3, 4) and img[0, 2] == 0 and img[0, 3] == 205 and img[2, 1] == 0 and img[2, 0] == 255
    m = read_map(yaml)
    assert m.grid == grid
    assert np.array_equal(np.isnan(m.occupancy), np.isnan(occ))
    assert np.allclose(np.nan_to_num(m.occupancy, nan=-1), np.nan_to_num(occ, nan=-1))
    assert m.occupied[1, 0] and m.free[0, 0] and m.unknown[0, 2]


def test_reads_a_third_party_map(tmp_path):
    # an ASCII PGM with maxval 15 and a YAML with comments and quotes, as other tools write them
    (tmp_path / "o.pgm").write_text("P2\n# made elsewhere\n2 2\n15\n0 15\n15 7\n")
    (tmp_path / "o.yaml").write_text("image: 'o.pgm'  # the picture\nresolution: 0.1\norigin: [1.0, 2.0, 0.0]\n"
                                     "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n")
    m = read_map(tmp_path / "o.yaml")
    assert m.grid.nx == 2 and m.grid.ny == 2 and m.grid.resolution == 0.1
    assert m.occupied[1, 0] and m.free[1, 1] and m.free[0, 0] and m.unknown[0, 1]


@pytest.mark.parametrize("yaml,match", [
    ("resolution: 0.1\norigin: [0, 0, 0]\n", "image"),
    ("image: x.pgm\nresolution: -1\norigin: [0, 0, 0]\n", "resolution > 0"),
    ("image: x.pgm\nresolution: 0.1\norigin: [0, 0, 0.5]\n", "yaw"),
    ("image: x.pgm\nresolution: 0.1\norigin: [a, b]\n", "list of numbers"),
    ("this is not yaml\n", "key: value"),
])
def test_bad_yaml(tmp_path, yaml, match):
    (tmp_path / "x.pgm").write_bytes(b"P5\n1 1\n255\n\x00")
    (tmp_path / "b.yaml").write_text(yaml)
    with pytest.raises(MapFileError, match=match):
        read_map(tmp_path / "b.yaml")


def test_truncated_pgm(tmp_path):
    (tmp_path / "t.pgm").write_bytes(b"P5\n10 10\n255\n\x00\x00")
    with pytest.raises(MapFileError, match="too short"):
        read_pgm(tmp_path / "t.pgm")
