"""Museum files, their loader and the CAD map derived from them (shared/museum/, DESIGN §6)."""

from __future__ import annotations

import json
import math
import re
import time
from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage

from shared.geometry import GridSpec, angle_diff
from shared.museum import (
    EXHIBIT,
    GLASS,
    PLATE,
    POSE_CLEARANCE,
    WALL,
    CadMap,
    Exhibit,
    Museum,
    MuseumError,
    Region,
    _fill_even_odd,
    _supercover,
    cad_map,
    distance_to_segments,
    load_default_museum,
    load_museum,
    museum_path,
    museum_to_json,
    points_in_polygon,
    polygon_edges,
    signed_area,
    solid_clearance,
    static_segments,
)
from shared.museum.checks import check_file

README = Path(__file__).resolve().parents[2] / "sim" / "museums" / "README.md"


@pytest.fixture(scope="module")
def bonn() -> Museum:
    return load_default_museum()


@pytest.fixture(scope="module")
def carnegie() -> Museum:
    return load_museum(museum_path("carnegie"))


@pytest.fixture(scope="module", params=["bonn", "carnegie"])
def shipped(request) -> Museum:
    return load_museum(museum_path(request.param))


def _cell(cad: CadMap, x: float, y: float) -> tuple[int, int]:
    ix, iy = cad.grid.world_to_cell(x, y)
    assert cad.grid.contains_cell(ix, iy)
    return ix, iy


def _disk_free(cad: CadMap, x: float, y: float, radius: float) -> bool:
    """No solid or outside cell whose centre lies within `radius` of (x, y)."""
    cx, cy = cad.grid.cell_centers()
    near = np.hypot(cx - x, cy - y) <= radius
    return not (cad.solid[near].any() or cad.outside[near].any())


def _plain_museum(**overrides) -> Museum:
    """A hand-made museum built directly from the dataclasses (no file, no validation)."""
    base = dict(
        name="hand-made", path="hand-made.toml", walls=(), wall_thickness=0.2, exhibits=(), tours={},
        glass_cases=(), plates=(), stools=(), boundary=np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]),
        hazards=(), home=(0.5, 0.5, 0.0), bounds=(0.0, 0.0, 6.0, 4.0),
    )
    base.update(overrides)
    return Museum(**base)


def _exhibit(eid: str, footprint) -> Exhibit:
    fp = np.asarray(footprint, dtype=np.float64)
    return Exhibit(id=eid, name=eid, position=tuple(fp.mean(axis=0)), footprint=fp, approach=(0.0, 0.0, 0.0),
                   short_text="s", long_text="l")


# --------------------------------------------------------------------------------------------------
# The shipped museums
# --------------------------------------------------------------------------------------------------

def test_bonn_has_13_exhibits_the_crew_and_36_viewpoints_on_9_to_12(bonn):
    ids = bonn.exhibit_ids()
    assert sorted(i for i in ids if i != "crew") == sorted(str(k) for k in range(1, 14))
    assert ids.count("crew") == 1
    crew = bonn.exhibit("crew")
    assert crew.web_only and crew.name == "The crew"
    assert [e.id for e in bonn.exhibits if e.web_only] == ["crew"]
    views = {e.id: len(e.viewpoints) for e in bonn.exhibits}
    assert all(views[i] == 9 for i in ("9", "10", "11", "12"))
    assert sum(views.values()) == 36
    assert set(bonn.tours) == {"tour1", "tour2"}
    for name, tour in bonn.tours.items():
        assert 6 <= len(tour) <= 9, name
        assert "crew" not in tour
        assert [e.id for e in bonn.tour(name)] == list(tour)


def test_bonn_has_the_paper_s_obstacles(bonn):
    assert bonn.name == "Deutsches Museum Bonn"
    assert len(bonn.glass_cases) >= 4
    assert len(bonn.plates) == 2
    assert len(bonn.stools) == 6
    assert [h.id for h in bonn.hazards] == ["staircase"]
    assert 1 <= len(bonn.cameras) <= 2
    x0, y0, x1, y1 = bonn.bounds
    assert 27 <= x1 - x0 <= 33 and 27 <= y1 - y0 <= 33
    # Plates lie in the centre of the hall (§3.1.6): within the middle half of the bounds.
    for p in bonn.plates:
        cx, cy = p.polygon.mean(axis=0)
        assert x0 + 0.25 * (x1 - x0) < cx < x1 - 0.25 * (x1 - x0), p.id
        assert y0 + 0.25 * (y1 - y0) < cy < y1 - 0.25 * (y1 - y0), p.id
    # Some glass cases hold an exhibit's footprint.
    holding = [g.id for g in bonn.glass_cases for e in bonn.exhibits
               if len(e.footprint) and points_in_polygon(e.footprint, g.polygon).all()]
    assert len(holding) >= 2


def test_bonn_walls_are_not_all_orthogonal(bonn):
    angles = []
    for w in bonn.walls:
        d = np.diff(w, axis=0)
        angles += list(np.arctan2(d[:, 1], d[:, 0]) % (math.pi / 2))
    odd = [a for a in angles if min(a, math.pi / 2 - a) > math.radians(5)]
    assert len(odd) >= 4


def test_carnegie_is_a_different_museum(carnegie, bonn):
    assert carnegie.name != bonn.name
    assert 8 <= len([e for e in carnegie.exhibits if not e.web_only]) <= 10
    assert carnegie.exhibit("crew").web_only
    assert len(carnegie.tours) >= 1
    assert 2 <= len(carnegie.glass_cases) <= 3 and len(carnegie.plates) == 1
    assert len(carnegie.stools) >= 1 and len(carnegie.hazards) >= 1
    # The skeletons are large polygons.
    assert max(abs(signed_area(e.footprint)) for e in carnegie.exhibits if len(e.footprint)) > 8.0


def test_every_pose_has_room_and_faces_its_exhibit(shipped):
    for e in shipped.exhibits:
        poses = [e.approach, *e.viewpoints]
        xy = np.array([p[:2] for p in poses])
        assert (solid_clearance(shipped, xy) >= 0.6).all(), e.id
        assert (distance_to_segments(xy, polygon_edges(shipped.boundary)).min(axis=1) >= 0.6).all(), e.id
        for s in shipped.stools:   # stools do not start on a pose
            assert (np.hypot(*(xy - s.position).T) >= 0.6 + s.radius).all(), (e.id, s.id)
        for x, y, th in poses:
            facing = math.atan2(e.position[1] - y, e.position[0] - x)
            assert abs(angle_diff(th, facing)) < 0.05, e.id
    assert solid_clearance(shipped, np.array([shipped.home[:2]]))[0] >= 0.6


@pytest.mark.parametrize("resolution", [0.15, 0.05])
def test_every_approach_pose_is_free_in_the_cad_map(shipped, resolution):
    cad = cad_map(shipped, resolution=resolution)
    for e in shipped.exhibits:
        for x, y, _ in (e.approach, *e.viewpoints):
            ix, iy = _cell(cad, x, y)
            assert not cad.solid[iy, ix] and not cad.outside[iy, ix], e.id
        if resolution == 0.05:
            assert _disk_free(cad, e.approach[0], e.approach[1], 0.6), e.id
    ix, iy = _cell(cad, *shipped.home[:2])
    assert not cad.solid[iy, ix] and not cad.outside[iy, ix]


def test_all_poses_are_connected_with_room_for_the_robot(shipped):
    """Main routes keep >= 1.2 m of width: every pose is reachable with 0.6 m clearance on each side."""
    cad = cad_map(shipped, resolution=0.05)
    clearance = ndimage.distance_transform_edt(~(cad.solid | cad.outside)) * cad.grid.resolution
    labels, _ = ndimage.label(clearance >= 0.6)
    poses = [shipped.home, *(p for e in shipped.exhibits for p in (e.approach, *e.viewpoints))]
    components = set()
    for x, y, _ in poses:
        ix, iy = _cell(cad, x, y)
        components.add(int(labels[iy, ix]))
    assert len(components) == 1 and 0 not in components


def test_bonn_has_narrow_passages(bonn):
    """At least two passages narrower than 1.8 m, which the robot (0.52 m) still passes (§1)."""
    cad = cad_map(bonn, resolution=0.05)
    clearance = ndimage.distance_transform_edt(~(cad.solid | cad.outside)) * cad.grid.resolution
    # Where the free space needs 1.9 m of width, the narrow passages close and the hall falls apart into
    # >= 3 rooms (lobby, main hall, north room); test_all_poses_are_connected... shows they stay >= 1.2 m.
    wide, _ = ndimage.label(clearance >= 0.95)
    sizes = np.bincount(wide.ravel())[1:] * cad.grid.resolution ** 2
    assert (sizes > 20.0).sum() >= 3


def test_the_corridor_museums_back_room_has_one_way_in():
    """sim/museums/corridor.toml: closing the 2 m corridor (x 14-20) parts the hall from the back room."""
    m = load_museum(museum_path("corridor"))
    cad = cad_map(m, resolution=0.05)
    free = ~(cad.solid | cad.outside)
    cx, _ = cad.grid.cell_centers()
    labels, _ = ndimage.label(free)
    home, room = _cell(cad, *m.home[:2]), _cell(cad, *m.exhibit("4").approach[:2])
    assert labels[home[1], home[0]] == labels[room[1], room[0]] != 0
    cut, _ = ndimage.label(free & ~((cx > 16.9) & (cx < 17.1)))
    assert cut[home[1], home[0]] != cut[room[1], room[0]]
    assert {e.id for e in m.exhibits if e.position[0] > 20.0} == {"4", "5", "6"}


def test_walls_are_closed(shipped):
    """No free 4-connected path leads from outside the building to its inside."""
    cad = cad_map(shipped, resolution=0.15)
    labels, _ = ndimage.label(~cad.solid)
    ix, iy = _cell(cad, *shipped.home[:2])
    assert labels[0, 0] != 0 and labels[0, 0] != labels[iy, ix]


@pytest.mark.parametrize("resolution", [0.15, 0.05])
def test_glass_and_plates_are_invisible(shipped, resolution):
    cad = cad_map(shipped, resolution=resolution)
    cx, cy = cad.grid.cell_centers()
    footprints = [e.footprint for e in shipped.exhibits if len(e.footprint)]
    for region in (*shipped.glass_cases, *shipped.plates):
        (x0, y0), (x1, y1) = region.polygon.min(axis=0), region.polygon.max(axis=0)
        box = (cx >= x0) & (cx <= x1) & (cy >= y0) & (cy <= y1)
        centres = np.column_stack([cx[box], cy[box]])
        # cells inside the region that no exhibit footprint can touch (a footprint may stand in a case)
        clear = points_in_polygon(centres, region.polygon)
        for fp in footprints:
            clear &= ~points_in_polygon(centres, fp)
            clear &= distance_to_segments(centres, polygon_edges(fp)).min(axis=1) > 0.75 * resolution
        assert clear.any(), region.id
        assert cad.invisible[box][clear].all(), region.id
        assert not cad.visible[box][clear].any(), region.id


def test_boundary_contains_home_and_leaves_the_hazards_out(shipped):
    cad = cad_map(shipped, resolution=0.15)
    ix, iy = _cell(cad, *shipped.home[:2])
    assert not cad.outside[iy, ix]
    assert points_in_polygon(np.array([shipped.home[:2]]), shipped.boundary)[0]
    cx, cy = cad.grid.cell_centers()
    centres = np.column_stack([cx.ravel(), cy.ravel()])
    for h in shipped.hazards:
        inside = points_in_polygon(centres, h.polygon)
        assert inside.sum() > 10
        assert cad.outside.ravel()[inside].all(), h.id
        assert not cad.solid.ravel()[inside].any(), h.id      # a staircase is no wall: reachable
    if shipped.name.startswith("Deutsches"):
        assert [h.id for h in shipped.hazards] == ["staircase"]


def test_cad_map_at_5cm_is_fast(bonn):
    best = math.inf
    for _ in range(3):
        t0 = time.perf_counter()
        cad = cad_map(bonn, resolution=0.05)
        best = min(best, time.perf_counter() - t0)
    assert best < 0.5
    assert cad.visible.shape == cad.grid.shape and cad.visible.dtype == bool
    x0, y0, x1, y1 = bonn.bounds
    gx0, gx1, gy0, gy1 = cad.grid.extent
    assert gx0 <= x0 - 0.5 + 1e-9 and gy0 <= y0 - 0.5 + 1e-9
    assert gx1 >= x1 + 0.5 - 1e-9 and gy1 >= y1 + 0.5 - 1e-9
    assert cad.occupancy().dtype == np.float32


def test_museum_to_json_is_plain_json(shipped):
    data = museum_to_json(shipped)
    text = json.dumps(data, allow_nan=False)
    back = json.loads(text)
    assert back["name"] == shipped.name
    assert len(back["exhibits"]) == len(shipped.exhibits)
    first = back["exhibits"][0]
    assert {"id", "name", "position", "footprint", "approach", "short_text", "long_text", "viewpoints",
            "web_only", "links"} <= set(first)
    assert back["tours"] == {k: list(v) for k, v in shipped.tours.items()}
    for key in ("boundary", "home", "cameras", "bounds", "walls", "glass_cases", "plates", "hazards"):
        assert key in back
    assert len(back["boundary"]) == len(shipped.boundary)


def test_museum_path_resolves_names():
    assert museum_path("bonn").name == "bonn.toml" and museum_path("bonn").is_file()
    assert museum_path("carnegie").parent == museum_path("bonn").parent
    assert museum_path("some/where/else.toml") == Path("some/where/else.toml")
    with pytest.raises(MuseumError, match="expected one of"):
        museum_path("louvre")


def test_the_readme_examples_load_and_pass_the_check(tmp_path):
    text = README.read_text(encoding="utf-8")
    examples = re.findall(r"## Example[^\n]*\n.*?```toml\n(.*?)```", text, re.S)
    assert len(examples) == 2
    museums = []
    for k, example in enumerate(examples):
        f = tmp_path / f"example{k}.toml"
        f.write_text(example, encoding="utf-8")
        museums.append(load_museum(f))
        assert check_file(f)[1] == [], k
    octagon, tiny = museums
    assert tiny.exhibit("1").footprint.shape == (4, 2)
    assert tiny.tours == {"short": ("1",)}
    assert octagon.wall_labels[1] == "walls[1] ('gallery')" and octagon.glass_cases[0].id == "case"


# --------------------------------------------------------------------------------------------------
# cad_map and static_segments on tiny hand-made museums
# --------------------------------------------------------------------------------------------------

def test_cad_map_of_a_tiny_museum_is_exactly_the_expected_cells():
    m = _plain_museum(
        wall_thickness=0.1,
        walls=(np.array([[0.2, 2.7], [2.8, 2.7]]),),                           # thin: between centres
        exhibits=(_exhibit("e", [[3.3, 0.3], [4.6, 0.3], [4.6, 1.2], [3.3, 1.2]]),),
        glass_cases=(Region("g", np.array([[0.6, 0.6], [1.4, 0.6], [1.0, 1.4]])),),   # covers no centre
        plates=(Region("p", np.array([[5.2, 2.2], [5.8, 2.2], [5.8, 2.8], [5.2, 2.8]])),),
        boundary=np.array([[0.1, 0.1], [4.9, 0.1], [4.9, 3.9], [0.1, 3.9]]),
    )
    cad = cad_map(m, resolution=1.0, margin=0.0)
    assert cad.grid == GridSpec(0.0, 0.0, 1.0, 6, 4)
    visible = np.zeros((4, 6), dtype=bool)
    visible[2, 0:3] = True                  # the wall, row y in [2, 3)
    visible[0:2, 3:5] = True                # the exhibit
    invisible = np.zeros((4, 6), dtype=bool)
    invisible[0:2, 0:2] = True              # the glass triangle touches four cells, none at its centre
    invisible[2, 5] = True                  # the plate
    outside = np.zeros((4, 6), dtype=bool)
    outside[:, 5] = True
    np.testing.assert_array_equal(cad.visible, visible)
    np.testing.assert_array_equal(cad.invisible, invisible)
    np.testing.assert_array_equal(cad.outside, outside)
    np.testing.assert_array_equal(cad.solid, visible | invisible)


def test_thick_wall_marks_cells_within_half_thickness():
    m = _plain_museum(wall_thickness=1.0, walls=(np.array([[1.0, 2.0], [5.0, 2.0]]),),
                      boundary=np.array([[0.0, 0.0], [6.0, 0.0], [6.0, 4.0], [0.0, 4.0]]))
    cad = cad_map(m, resolution=0.1, margin=0.0)
    cx, cy = cad.grid.cell_centers()
    near = distance_to_segments(np.column_stack([cx.ravel(), cy.ravel()]), np.array([[1.0, 2.0, 5.0, 2.0]]))
    within = (near.reshape(cx.shape) <= 0.5)
    assert cad.visible[within].all()
    # ... and nothing further than half a thickness plus one cell diagonal away
    assert not cad.visible[near.reshape(cx.shape) > 0.5 + 0.1 * math.sqrt(2)].any()


@pytest.mark.parametrize("angle_deg", [0.0, 17.0, 33.3, 45.0, 61.0, 89.0, 123.0])
@pytest.mark.parametrize("resolution", [0.15, 0.3])
def test_a_thin_wall_is_a_closed_barrier_at_coarse_resolution(angle_deg, resolution):
    """A 2 cm wall at any angle leaves no 4-connected gap even on a coarse grid (§4.1.2)."""
    a = math.radians(angle_deg)
    c = np.array([3.0, 3.0])
    d = 5.0 * np.array([math.cos(a), math.sin(a)])
    box = np.array([[0.0, 0.0], [6.0, 0.0], [6.0, 6.0], [0.0, 6.0], [0.0, 0.0]])
    m = _plain_museum(wall_thickness=0.02, walls=(box, np.array([c - d, c + d])),
                      boundary=box[:4], bounds=(-0.01, -0.01, 6.01, 6.01))
    cad = cad_map(m, resolution=resolution, margin=0.3)
    labels, _ = ndimage.label(~cad.solid)       # 4-connectivity
    normal = np.array([-math.sin(a), math.cos(a)])
    left, right = c + 1.5 * normal, c - 1.5 * normal
    li, ri = _cell(cad, *left), _cell(cad, *right)
    assert labels[li[1], li[0]] != 0 and labels[ri[1], ri[0]] != 0
    assert labels[li[1], li[0]] != labels[ri[1], ri[0]]


def test_static_segments_of_a_tiny_museum():
    square = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 3.0], [0.0, 3.0], [0.0, 0.0]])
    m = _plain_museum(
        wall_thickness=0.2,
        walls=(square, np.array([[1.0, 1.0], [3.0, 1.0]]), np.array([[0.5, 2.0], [1.5, 2.0], [1.5, 2.8]])),
        exhibits=(_exhibit("e", [[2.0, 2.0], [2.5, 2.0], [2.5, 2.5], [2.0, 2.5]]),),
        glass_cases=(Region("g", np.array([[3.0, 2.0], [3.5, 2.0], [3.2, 2.5]])),),
        plates=(Region("p", np.array([[0.5, 0.3], [1.0, 0.3], [1.2, 0.6], [0.7, 0.8], [0.4, 0.6]])),),
    )
    segs, kinds = static_segments(m)
    assert segs.dtype == np.float64 and segs.shape == (8 + 4 + 6 + 4 + 3 + 5, 4)
    assert kinds.dtype == np.int32
    assert (kinds == WALL).sum() == 18 and (kinds == EXHIBIT).sum() == 4
    assert (kinds == GLASS).sum() == 3 and (kinds == PLATE).sum() == 5
    wall = segs[kinds == WALL]
    # The closed square: its outer and inner faces, 0.1 m either side of the centre line.
    xs = {round(v, 6) for v in wall[:8, [0, 2]].ravel()}
    assert xs == {-0.1, 4.1, 0.1, 3.9}
    # The straight wall: both long sides and both end caps (a rectangle, not its centre line).
    rect = wall[8:12]
    assert {round(v, 6) for v in rect[:, [1, 3]].ravel()} == {0.9, 1.1}
    assert {round(v, 6) for v in rect[:, [0, 2]].ravel()} == {1.0, 3.0}
    # The bent wall's outline has mitred corners at (1.4, 2.1) and (1.6, 1.9).
    corners = {(round(x, 6), round(y, 6)) for x, y in wall[12:18, 0:2]}
    assert {(1.4, 2.1), (1.6, 1.9), (0.5, 2.1), (0.5, 1.9), (1.4, 2.8), (1.6, 2.8)} == corners
    # Each polygon's edges in order.
    np.testing.assert_allclose(segs[kinds == EXHIBIT], polygon_edges(m.exhibits[0].footprint))
    np.testing.assert_allclose(segs[kinds == PLATE], polygon_edges(m.plates[0].polygon))


@pytest.mark.parametrize("resolution", [0.15, 0.05])
def test_static_segments_lie_on_the_cad_map_s_solid_cells(shipped, resolution):
    """What the simulator's rays hit is solid in the robot's map, in the right layer."""
    segs, kinds = static_segments(shipped)
    assert set(np.unique(kinds)) == {WALL, EXHIBIT, GLASS, PLATE}
    cad = cad_map(shipped, resolution=resolution)
    t = np.linspace(0.0, 1.0, 41)[None, :]
    px = segs[:, 0:1] + t * (segs[:, 2:3] - segs[:, 0:1])
    py = segs[:, 1:2] + t * (segs[:, 3:4] - segs[:, 1:2])
    ix, iy = cad.grid.world_to_cell(px, py)
    seen = (kinds == WALL) | (kinds == EXHIBIT)
    assert cad.visible[iy[seen], ix[seen]].all()
    assert cad.invisible[iy[~seen], ix[~seen]].all()


def test_fill_even_odd_agrees_with_points_in_polygon():
    rng = np.random.default_rng(7)
    xs, ys = np.linspace(-2, 2, 57), np.linspace(-2, 2, 43)
    gx, gy = np.meshgrid(xs, ys)
    centres = np.column_stack([gx.ravel(), gy.ravel()])
    for _ in range(25):
        n = int(rng.integers(3, 12))
        ang = np.sort(rng.uniform(0, 2 * np.pi, n))
        rad = rng.uniform(0.3, 1.9, n)
        poly = np.column_stack([rad * np.cos(ang), rad * np.sin(ang)])
        expected = points_in_polygon(centres, poly).reshape(gx.shape)
        np.testing.assert_array_equal(_fill_even_odd(xs, ys, polygon_edges(poly)), expected)


def test_supercover_contains_every_cell_a_segment_passes():
    """Against a brute-force reference: dense samples along random segments."""
    rng = np.random.default_rng(3)
    grid = GridSpec(-1.0, -1.0, 0.3, 20, 20)
    for _ in range(200):
        seg = rng.uniform(-0.9, 4.9, 4)
        ix, iy = _supercover(grid, seg[None, :])
        cover = set(zip(ix.tolist(), iy.tolist(), strict=True))
        t = np.linspace(0, 1, 20001)
        px, py = seg[0] + t * (seg[2] - seg[0]), seg[1] + t * (seg[3] - seg[1])
        ref = set(zip(*grid.world_to_cell(px, py), strict=True))
        assert {(int(a), int(b)) for a, b in ref} <= cover
        # and nothing far from the segment
        cx, cy = grid.cell_to_world(ix, iy)
        d = distance_to_segments(np.column_stack([cx, cy]), seg[None, :])
        assert (d <= 0.3 * math.sqrt(2) / 2 + 1e-9).all()


# --------------------------------------------------------------------------------------------------
# The loader: good and bad files
# --------------------------------------------------------------------------------------------------

TINY = """\
name = "Tiny"
wall_thickness = 0.2
home = [1.0, 1.0, 0.0]
boundary = [[0.3, 0.3], [9.7, 0.3], [9.7, 5.7], [2.5, 5.7], [2.5, 4.0], [0.3, 4.0]]

[[walls]]
id = "outer"
points = [[0, 0], [10, 0], [10, 6], [0, 6]]
closed = true

[[exhibits]]
id = "1"
name = "Steam engine"
footprint = [[4, 2], [5, 2], [5, 3], [4, 3]]
approach = [4.5, 4.0, -1.5708]
short_text = "A steam engine."
long_text = "A steam engine. It is old."

[[exhibits]]
id = "2"
name = "Loom"
position = [7.5, 1.3]
approach = [7.5, 2.5, -1.5708]
short_text = "A loom."
long_text = "A Jacquard loom. It read punched cards."
viewpoints = [[6.5, 1.3, 0.0]]

[[exhibits]]
id = "crew"
name = "The crew"
position = [9.0, 5.0]
approach = [8.0, 4.5, 0.5]
short_text = "The team."
long_text = "Web only."
web_only = true

[tours]
main = ["1", "2"]

[[glass_cases]]
id = "g1"
polygon = [[7, 1], [8, 1], [8, 1.6], [7, 1.6]]

[[plates]]
id = "p1"
polygon = [[1.5, 2.0], [3.0, 2.0], [3.0, 3.0], [1.5, 3.0]]

[[hazards]]
id = "staircase"
polygon = [[0.4, 4.3], [2.2, 4.3], [2.2, 5.6], [0.4, 5.6]]

[[stools]]
id = "s1"
position = [6.0, 4.0]

[[cameras]]
id = "cam"
pose = [0.3, 3.0, 0.0]
"""


def _write(tmp_path: Path, text: str, name: str = "tiny.toml") -> Path:
    f = tmp_path / name
    f.write_text(text, encoding="utf-8")
    return f


def _edit(old: str, new: str) -> str:
    assert TINY.count(old) == 1, old
    return TINY.replace(old, new)


def test_tiny_museum_loads_and_converts(tmp_path):
    m = load_museum(_write(tmp_path, TINY))
    assert m.name == "Tiny" and m.path.endswith("tiny.toml")
    assert [e.id for e in m.exhibits] == ["1", "2", "crew"]
    e1 = m.exhibit("1")
    assert e1.footprint.dtype == np.float64 and e1.footprint.shape == (4, 2)
    assert e1.position == pytest.approx((4.5, 2.5))      # centroid of the footprint
    assert m.exhibit("2").footprint.shape == (0, 2)
    assert m.walls[0].shape == (5, 2) and np.array_equal(m.walls[0][0], m.walls[0][-1])
    assert m.tours == {"main": ("1", "2")}
    assert m.stools[0].radius == 0.2 and m.cameras[0].height == 3.0
    assert m.bounds == pytest.approx((-0.1, -0.1, 10.1, 6.1))
    for poly in (m.boundary, e1.footprint, m.glass_cases[0].polygon, m.hazards[0].polygon):
        assert signed_area(poly) > 0


def test_clockwise_polygons_are_turned_counter_clockwise_and_shapes_expand(tmp_path):
    text = _edit("polygon = [[7, 1], [8, 1], [8, 1.6], [7, 1.6]]",
                 "polygon = [[7, 1], [7, 1.6], [8, 1.6], [8, 1], [7, 1]]")       # clockwise, closed
    text = text.replace("footprint = [[4, 2], [5, 2], [5, 3], [4, 3]]",
                        "footprint = { center = [4.5, 2.5], size = [1.0, 0.6], angle = 0.5 }")
    text = text.replace("position = [7.5, 1.3]",
                        "footprint = { center = [7.5, 1.3], radius = 0.25, sides = 6 }")
    m = load_museum(_write(tmp_path, text))
    g = m.glass_cases[0].polygon
    assert g.shape == (4, 2) and signed_area(g) == pytest.approx(0.6)
    fp = m.exhibit("1").footprint
    assert signed_area(fp) == pytest.approx(0.6)
    assert np.hypot(*(fp[1] - fp[0])) == pytest.approx(1.0)
    assert math.atan2(*(fp[1] - fp[0])[::-1]) == pytest.approx(0.5)
    hexagon = m.exhibit("2").footprint
    assert hexagon.shape == (6, 2) and np.hypot(*(hexagon - [7.5, 1.3]).T) == pytest.approx(np.full(6, 0.25))


def test_headings_are_normalised(tmp_path):
    m = load_museum(_write(tmp_path, _edit("home = [1.0, 1.0, 0.0]", "home = [1.0, 1.0, 7.0]")))
    assert m.home[2] == pytest.approx(7.0 - 2 * math.pi)


_GLASS = "polygon = [[7, 1], [8, 1], [8, 1.6], [7, 1.6]]"
_HAZARD = "polygon = [[0.4, 4.3], [2.2, 4.3], [2.2, 5.6], [0.4, 5.6]]"
_APPROACH_1 = "approach = [4.5, 4.0, -1.5708]"
_APPROACH_2 = "approach = [7.5, 2.5, -1.5708]"
_VIEWS = "viewpoints = [[6.5, 1.3, 0.0]]"
_TOUR = 'main = ["1", "2"]'
_WALL = '[[walls]]\nid = "outer"\npoints = [[0, 0], [10, 0], [10, 6], [0, 6]]\nclosed = true\n'

# case -> (file text, field path the message must name, a detail it must contain)
BAD = {
    "missing field": (_edit(_APPROACH_1 + "\n", ""), "exhibits[0].approach", "missing"),
    "missing top-level field": (_edit("wall_thickness = 0.2\n", ""), "wall_thickness", "missing"),
    "wrong type": (_edit("wall_thickness = 0.2", 'wall_thickness = "thick"'), "wall_thickness", "'thick'"),
    "bool as number": (_edit("home = [1.0, 1.0, 0.0]", "home = [1.0, true, 0.0]"), "home[1]", "true"),
    "short pose": (_edit(_APPROACH_1, "approach = [1.0, 2.0]"), "exhibits[0].approach",
                   "[x, y, theta] (3 numbers), got [1.0, 2.0]"),
    "NaN": (_edit("home = [1.0, 1.0, 0.0]", "home = [nan, 1.0, 0.0]"), "home[0]", "finite"),
    "infinity": (_edit("position = [9.0, 5.0]", "position = [inf, 5.0]"), "exhibits[2].position[0]",
                 "finite"),
    "self-intersecting polygon": (_edit(_GLASS, "polygon = [[7, 1], [8, 1.6], [8, 1], [7, 1.6]]"),
                                  "glass_cases[0].polygon", "simple polygon"),
    "two-point polygon": (_edit(_GLASS, "polygon = [[7, 1], [8, 1]]"), "glass_cases[0].polygon",
                          "at least 3"),
    "zero-area polygon": (_edit(_GLASS, "polygon = [[7, 1], [8, 1], [7.5, 1.0000001]]"),
                          "glass_cases[0].polygon", "non-zero area"),
    "collinear polygon": (_edit(_GLASS, "polygon = [[7, 1], [8, 1], [9, 1]]"), "glass_cases[0].polygon",
                          "simple polygon"),
    "repeated vertex": (_edit(_GLASS, "polygon = [[7, 1], [8, 1], [8, 1], [8, 1.6], [7, 1.6]]"),
                        "glass_cases[0].polygon[2]", "distinct"),
    "duplicate id": (_edit('id = "2"', 'id = "1"'), "exhibits[1].id", "not used before"),
    "tour with unknown exhibit": (_edit(_TOUR, 'main = ["1", "2", "7"]'), "tours.main[2]", "'7'"),
    "tour with the crew": (_edit(_TOUR, 'main = ["1", "crew"]'), "tours.main[1]", "web_only"),
    "tour visiting twice": (_edit(_TOUR, 'main = ["1", "2", "1"]'), "tours.main[2]", "at most once"),
    "approach inside a glass case": (_edit(_APPROACH_2, "approach = [7.5, 1.3, -1.5708]"),
                                     "exhibits[1].approach", "inside glass_cases[0]"),
    "approach too close to a plate": (_edit(_APPROACH_1, "approach = [3.15, 2.5, 0.0]"),
                                      "exhibits[0].approach", "0.26 m from every solid"),
    "approach outside the boundary": (_edit("approach = [8.0, 4.5, 0.5]", "approach = [1.0, 5.0, 0.5]"),
                                      "exhibits[2].approach", "inside the operational boundary"),
    "viewpoint in a wall": (_edit(_VIEWS, "viewpoints = [[6.5, 1.3, 0.0], [9.95, 3.0, 0]]"),
                            "exhibits[1].viewpoints[1]", "(9.95, 3.00)"),
    "viewpoint in an exhibit": (_edit(_VIEWS, "viewpoints = [[4.5, 2.5, 0.0]]"), "exhibits[1].viewpoints[0]",
                                "inside exhibits[0] ('1')"),
    "too many viewpoints": (_edit(_VIEWS, "viewpoints = [" + ", ".join(["[6.5, 1.3, 0.0]"] * 13) + "]"),
                            "exhibits[1].viewpoints", "at most 12"),
    "home in the exhibit": (_edit("home = [1.0, 1.0, 0.0]", "home = [4.5, 2.5, 0.0]"), "home", "exhibits[0]"),
    "hazard inside the boundary": (_edit(_HAZARD, "polygon = [[0.4, 3.3], [2.2, 3.3], [2.2, 5.6], [0.4, 5.6]]"
                                         ),
                                   "hazards[0].polygon", "outside the operational boundary"),
    "stool in a wall": (_edit("position = [6.0, 4.0]", "position = [9.95, 4.0]"), "stools[0].position",
                        "clear of every solid"),
    "unknown key": (_edit('name = "Steam engine"', 'name = "Steam engine"\ncolour = "red"'),
                    "exhibits[0].colour", "unknown key 'colour'"),
    "unknown top-level key": (_edit('name = "Tiny"', 'name = "Tiny"\nowner = "us"'), "owner", "unknown key"),
    "wall of one point": (_edit("points = [[0, 0], [10, 0], [10, 6], [0, 6]]", "points = [[0, 0]]"),
                          "walls[0].points", "at least 2"),
    "no walls": (_edit(_WALL, "walls = []\n"), "walls", "at least one wall"),
    "fov out of range": (_edit("pose = [0.3, 3.0, 0.0]", "pose = [0.3, 3.0, 0.0]\nfov = 4.0"),
                         "cameras[0].fov", "field of view"),
    "exhibit without position or footprint": (_edit("position = [7.5, 1.3]\n", ""), "exhibits[1].position",
                                              "missing"),
    "empty name": (_edit('name = "Tiny"', 'name = "  "'), "name", "non-empty string"),
    "rectangle without size": (_edit(_GLASS, "polygon = { center = [7.5, 1.3] }"), "glass_cases[0].polygon",
                               "{center, size"),
    "negative rectangle": (_edit(_GLASS, "polygon = { center = [7.5, 1.3], size = [1.0, -0.6] }"),
                           "glass_cases[0].polygon.size[1]", "positive"),
    "tours not a table": ('tours = "all"\n' + _edit("[tours]\n" + _TOUR, ""), "tours", "'all'"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_files_name_the_file_the_field_and_what_was_expected(tmp_path, case):
    text, field_path, detail = BAD[case]
    f = _write(tmp_path, text, "bad_museum.toml")
    with pytest.raises(MuseumError) as info:
        load_museum(f)
    msg = str(info.value)
    assert msg.startswith(f"bad_museum.toml: {field_path}: expected"), msg
    assert detail in msg, msg


def test_toml_syntax_error_gives_line_and_column(tmp_path):
    text = _edit('main = ["1", "2"]', 'main = ["1" "2"]')     # a comma missing
    with pytest.raises(MuseumError) as info:
        load_museum(_write(tmp_path, text))
    msg = str(info.value)
    assert msg.startswith("tiny.toml: line ") and "column" in msg and "expected valid TOML" in msg, msg
    line = int(re.search(r"line (\d+)", msg).group(1))
    assert text.splitlines()[line - 1].startswith("main")


def test_missing_file_is_a_museum_error(tmp_path):
    with pytest.raises(MuseumError, match=r"nowhere\.toml: file: expected a readable museum file"):
        load_museum(tmp_path / "nowhere.toml")


def test_pose_clearance_is_the_robot_radius():
    assert POSE_CLEARANCE == pytest.approx(0.26)
