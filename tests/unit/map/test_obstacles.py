"""The obstacle-server (§4.1.2, Fig. 18): polygon validation, rasterisation, the virtual-obstacle layer."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.map.obstacles import (
    InvalidPolygon,
    ObstacleServer,
    OutsideMap,
    UnknownObstacle,
    rasterise_polygon,
    validate_polygon,
)
from shared.geometry import GridSpec
from shared.museum import CadMap, cad_map, load_default_museum

GRID = GridSpec(0.0, 0.0, 1.0, 10, 8)


@pytest.mark.parametrize("polygon, reason", [
    ([[1, 1], [2, 1]], "too_few_vertices"),
    ([[1, 1], [2, 1], [1, 1]], "too_few_vertices"),                   # closing vertex dropped: 2 left
    ([[1, 1], [2, 2], [3, 3]], "degenerate"),                          # collinear: no area
    ([[1, 1], [3, 3], [3, 1], [1, 2]], "self_intersecting"),           # a lopsided bow tie
    ([[1, 1], [2, 1], [2, 1], [2, 2]], "repeated_vertex"),
    ([[1, 1], [math.nan, 1], [2, 2]], "not_finite"),
    ([[1, 1], [math.inf, 1], [2, 2]], "not_finite"),
    ([[1, 1, 0], [2, 1, 0], [2, 2, 0]], "not_points"),
    ("square", "not_points"),
    ([[1, 1], [12, 1], [2, 2]], "outside_map"),
    ([[-0.5, 1], [2, 1], [2, 2]], "outside_map"),
])
def test_invalid_polygons_name_the_reason(polygon, reason):
    with pytest.raises(InvalidPolygon) as e:
        validate_polygon(polygon, GRID)
    assert e.value.reason == reason
    assert str(e.value)


def test_outside_map_is_an_invalid_polygon_with_the_vertex():
    with pytest.raises(OutsideMap, match="vertex 1"):
        validate_polygon([[1, 1], [20, 1], [2, 2]], GRID)


def test_valid_polygons_come_back_counter_clockwise_and_open():
    p = validate_polygon([[1, 1], [1, 3], [3, 3], [3, 1], [1, 1]], GRID)   # clockwise, closed
    assert p.shape == (4, 2)
    assert sorted(map(tuple, p.tolist())) == [(1, 1), (1, 3), (3, 1), (3, 3)]
    from shared.polygons import signed_area

    assert signed_area(p) == pytest.approx(4.0)
    edge = validate_polygon([[0, 0], [10, 0], [10, 8]], GRID)             # vertices on the extent: inside
    assert len(edge) == 3


def test_rasterise_square_on_cell_boundaries_and_a_thin_strip():
    region, mask = rasterise_polygon(np.array([[2.0, 1.0], [5.0, 1.0], [5.0, 3.0], [2.0, 3.0]]), GRID)
    cells = {(region[0] + x, region[1] + y) for y, x in np.argwhere(mask)}
    # centres inside: x 2..4, y 1..2; the outline on x = 5 and y = 3 touches cells x = 5 / y = 3 too
    inside = {(x, y) for x in range(2, 5) for y in range(1, 3)}
    assert inside <= cells
    assert cells <= {(x, y) for x in range(2, 6) for y in range(1, 4)}
    # a strip 5 cm wide between cell centres is not lost
    region, mask = rasterise_polygon(np.array([[1.1, 4.6], [6.9, 4.6], [6.9, 4.65], [1.1, 4.65]]), GRID)
    rows = {region[1] + y for y, _ in np.argwhere(mask)}
    cols = {region[0] + x for _, x in np.argwhere(mask)}
    assert rows == {4} and cols == set(range(1, 7))


def tiny_cad() -> CadMap:
    visible = np.zeros(GRID.shape, bool)
    invisible = np.zeros(GRID.shape, bool)
    outside = np.zeros(GRID.shape, bool)
    visible[0, :] = True
    invisible[4, 4] = True                  # a glass case
    outside[:, 9] = True                    # beyond the operational boundary
    return CadMap(GRID, visible, invisible, outside)


def test_server_layer_holds_invisible_solids_boundary_and_operator_polygons():
    srv = ObstacleServer(tiny_cad())
    base = srv.layer().copy()
    assert base[4, 4] == 1 and base[:, 9].all() and base[0, 0] == 0     # visible solids are CAD's, not here
    ob = srv.add([[1.2, 5.2], [2.8, 5.2], [2.8, 6.8], [1.2, 6.8]], "rope")
    assert ob.id == "vo1" and ob.label == "rope"
    lay = srv.layer()
    assert lay[5:7, 1:3].all() and lay.sum() == base.sum() + 4
    ob2 = srv.add([[5, 1], [6, 1], [6, 2]])
    assert ob2.id == "vo2"
    srv.remove("vo1")
    lay = srv.layer()
    assert not lay[5:7, 1:3].any() and lay[4, 4] == 1
    with pytest.raises(UnknownObstacle, match="vo1"):
        srv.remove("vo1")
    v = srv.version
    with pytest.raises(InvalidPolygon):
        srv.add([[1, 1], [3, 3], [3, 1], [1, 2]])
    assert srv.version == v and list(srv.obstacles) == ["vo2"]          # nothing half-added


def test_museum_boundary_keeps_the_staircase_out():
    museum = load_default_museum()
    cad = cad_map(museum, 0.15)
    srv = ObstacleServer(cad)
    stairs = museum.hazards[0].polygon.mean(axis=0)
    ix, iy = cad.grid.world_to_cell(*stairs)
    assert srv.layer()[iy, ix] == 1.0
    hx, hy = cad.grid.world_to_cell(*museum.home[:2])
    assert srv.layer()[hy, hx] == 0.0
