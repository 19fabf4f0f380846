"""`rhino check-museum` and shared/museum/checks.py: what cannot work in a museum is named before start (issue 18)."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from compose.cli import main as rhino
from compose.commands.check_museum import refuse_bad_museum
from services.plan.core import MotionPlanner, occupancy_from_cad
from shared.museum import MUSEUMS_DIR, cad_map, load_museum, points_in_polygon, static_segments
from shared.museum.checks import check_file, cspace_free, errors, reachable_from
from shared.museum.validate import pose_items

SHIPPED = sorted(MUSEUMS_DIR.glob("*.toml")) + sorted((Path(__file__).resolve().parents[1] / "data").glob("*.toml"))

# A 12 x 8 m hall: exhibit 1 by the west wall, exhibit 2 in the east; a staircase beyond the boundary.
BASE = """\
name = "Check hall"
wall_thickness = 0.2
home = [2.0, 2.0, 0.0]
boundary = [[0.4, 0.4], [11.6, 0.4], [11.6, 7.6], [3.0, 7.6], [3.0, 5.5], [0.4, 5.5]]

[[walls]]
id = "outer"
points = [[0, 0], [12, 0], [12, 8], [0, 8]]
closed = true

[[exhibits]]
id = "1"
name = "Steam engine"
footprint = { center = [5.0, 4.0], size = [0.8, 0.6] }
approach = [5.0, 2.8, 1.5708]
short_text = "A steam engine."
long_text = "A steam engine. It is old."

[[exhibits]]
id = "2"
name = "Loom"
position = [10.0, 4.0]
approach = [8.8, 4.0, 0.0]
short_text = "A loom."
long_text = "A loom. It read cards."
viewpoints = [[10.0, 5.5, -1.5708]]

[[glass_cases]]
id = "g1"
polygon = { center = [5.0, 4.0], size = [1.2, 1.0] }

[[hazards]]
id = "staircase"
polygon = [[0.5, 5.8], [2.7, 5.8], [2.7, 7.5], [0.5, 7.5]]

[[stools]]
id = "s1"
position = [7.0, 6.5]
"""

# The loom's corner walled off: a room x 8..12, y 2..8 with no door.
_ROOM = '\n[[walls]]\nid = "room"\npoints = [[8.0, 8.0], [8.0, 2.5], [12.0, 2.5]]\n'


def _edit(old: str, new: str, text: str = BASE) -> str:
    assert text.count(old) == 1, old
    return text.replace(old, new)


# case -> (file text, severity, code, item the problem must name, words its reason must hold)
BAD = {
    "exhibit in a wall": (_edit("position = [10.0, 4.0]", "position = [12.05, 4.0]"), "error", "exhibit_in_wall",
                          "exhibits[1].position", "walls[0] ('outer')"),
    "closed room": (BASE.replace("[[exhibits]]\nid = \"2\"", _ROOM + "\n[[exhibits]]\nid = \"2\""), "error",
                    "unreachable", "exhibits[1].approach", "closed room"),
    "corridor narrower than the robot": (
        BASE.replace("[[exhibits]]\nid = \"2\"", '\n[[walls]]\nid = "room"\npoints = [[8.0, 8.0], [8.0, 3.0]]\n'
                     '\n[[walls]]\nid = "stub"\npoints = [[8.0, 2.4], [8.0, 0.0]]\n\n[[exhibits]]\nid = "2"'),
        "error", "unreachable", "exhibits[1].approach", "narrower than the robot"),
    "degrees angle": (_edit("approach = [8.8, 4.0, 0.0]", "approach = [8.8, 4.0, 270.0]"), "error",
                      "angle_in_degrees", "exhibits[1].approach[2]", "looks like degrees"),
    "stool in hazard": (_edit("position = [7.0, 6.5]", "position = [1.5, 6.5]"), "error", "stool_in_hazard",
                        "stools[0].position", "hazards[0] ('staircase')"),
    "stool outside the building": (_edit("position = [7.0, 6.5]", "position = [13.0, 6.5]"), "error",
                                   "stool_outside_building", "stools[0].position", "beyond the walls"),
    "glass overlapping a wall": (_edit("polygon = { center = [5.0, 4.0], size = [1.2, 1.0] }",
                                       "polygon = { center = [5.0, 7.8], size = [1.2, 1.0] }"),
                                 "error", "glass_in_wall", "glass_cases[0].polygon", "into walls[0] ('outer')"),
    "stool on a viewpoint": (_edit("position = [7.0, 6.5]", "position = [10.2, 5.6]"), "warning", "stool_on_pose",
                             "exhibits[1].viewpoints[0]", "stools[0] ('s1')"),
    "zero-length wall": (BASE + '\n[[walls]]\nid = "stub"\npoints = [[6.0, 6.0], [6.0, 6.0]]\n', "warning",
                         "zero_length_wall", "walls[1]", "left out"),
    "zero-length wall segment": (_edit("points = [[0, 0], [12, 0], [12, 8], [0, 8]]",
                                       "points = [[0, 0], [12, 0], [12, 0], [12, 8], [0, 8]]"), "warning",
                                 "zero_length_segment", "walls[0].points[2]", "dropped"),
    "boundary vertex repeated": (_edit("[11.6, 7.6], [3.0, 7.6]", "[11.6, 7.6], [11.6, 7.6], [3.0, 7.6]"),
                                 "warning", "zero_length_segment", "boundary[3]", "dropped"),
    "boundary edges crossing": (_edit("[11.6, 0.4], [11.6, 7.6]", "[11.6, 7.6], [11.6, 0.4]"), "error",
                                "unreadable", "boundary", "near (6.74, 4.47)"),
    "hazard reaching into the boundary": (_edit("[[0.5, 5.8], [2.7, 5.8]", "[[0.5, 5.0], [2.7, 5.0]"), "error",
                                          "hazard_in_boundary", "hazards[0].polygon", "reaches into the boundary"),
    "home near a boundary edge": (_edit("home = [2.0, 2.0, 0.0]", "home = [2.0, 0.5, 0.0]"), "error",
                                  "pose_near_boundary", "home", "0.10 m from its edge boundary[0] -> boundary[1]"),
    "viewpoint in a wall": (_edit("viewpoints = [[10.0, 5.5, -1.5708]]", "viewpoints = [[10.0, 7.95, -1.5708]]"),
                            "error", "pose_in_solid", "exhibits[1].viewpoints[0]", "inside walls[0] ('outer')"),
    "approach too close to a case for the planner": (
        _edit("approach = [5.0, 2.8, 1.5708]", "approach = [5.0, 3.2, 1.5708]"), "error", "pose_in_cspace",
        "exhibits[0].approach", "glass_cases[0] ('g1')"),
}


def _write(tmp_path: Path, text: str, name: str = "hall.toml") -> Path:
    f = tmp_path / name
    f.write_text(text, encoding="utf-8")
    return f


def test_the_base_museum_passes(tmp_path):
    museum, problems = check_file(_write(tmp_path, BASE))
    assert museum is not None and problems == []


@pytest.mark.parametrize("case", sorted(BAD))
def test_a_bad_museum_names_the_item_and_the_reason(tmp_path, case):
    text, severity, code, item, words = BAD[case]
    _, problems = check_file(_write(tmp_path, text))
    hits = [p for p in problems if p.code == code and p.item == item]
    assert hits, [(p.code, p.item, p.reason) for p in problems]
    assert hits[0].severity == severity
    assert words in hits[0].reason, hits[0].reason
    assert (severity == "error") == bool(errors(problems))


def test_problems_say_where_and_name_the_thing(tmp_path):
    _, problems = check_file(_write(tmp_path, BAD["closed room"][0]))
    p = next(p for p in problems if p.item == "exhibits[1].approach")
    assert p.where == pytest.approx((8.8, 4.0)) and p.name == "exhibit '2' approach"
    vp = next(p for p in problems if p.item == "exhibits[1].viewpoints[0]")
    assert vp.code == "unreachable" and vp.name == "exhibit '2' viewpoint 0"
    unreachable = {p.item for p in problems if p.code == "unreachable"}
    assert unreachable == {"exhibits[1].approach", "exhibits[1].viewpoints[0]"}


@pytest.mark.parametrize("path", SHIPPED, ids=[p.name for p in SHIPPED])
def test_every_shipped_museum_passes_and_every_pose_is_reachable_from_home(path):
    museum, problems = check_file(path)
    assert museum is not None
    assert problems == [], [(p.severity, p.item, p.reason) for p in problems]
    # ... and independently of the checker's messages: every pose lies in home's part of the C-space.
    cad = cad_map(museum, 0.15)
    reach = reachable_from(cspace_free(cad, 0.26 + 0.06), cad, museum.home[:2])
    for path_, _, (x, y, _) in pose_items(museum):
        ix, iy = cad.grid.world_to_cell(x, y)
        assert reach[iy, ix], path_


def test_rhino_check_museum_exit_code_and_json(tmp_path, capsys):
    good, bad = _write(tmp_path, BASE, "good.toml"), _write(tmp_path, BAD["stool in hazard"][0], "bad.toml")
    assert rhino(["check-museum", str(good)]) == 0
    assert "good.toml: 0 errors, 0 warnings" in capsys.readouterr().out
    assert rhino(["check-museum", str(bad)]) == 1
    out = capsys.readouterr().out
    assert out.startswith("ERROR   bad.toml: stools[0].position (stool 's1'): expected a stool out of hazards[0]")
    assert "[at (1.50, 6.50)]" in out
    assert rhino(["check-museum", "--json", str(bad)]) == 1
    doc = json.loads(capsys.readouterr().out)
    assert doc["file"] == "bad.toml" and doc["ok"] is False and doc["errors"] == 1
    assert doc["problems"][0]["code"] == "stool_in_hazard" and doc["problems"][0]["where"] == [1.5, 6.5]


def test_rhino_up_with_a_bad_museum_stops_with_that_message(tmp_path, capsys, monkeypatch):
    bad = _write(tmp_path, BAD["closed room"][0], "bad.toml")
    monkeypatch.setenv("RHINO_MUSEUM", "bonn")
    assert refuse_bad_museum("bonn") is False
    started = []
    monkeypatch.setattr("compose.supervisor.main_up", lambda **kw: started.append(kw) or 0)
    assert rhino(["up", "--museum", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "exhibits[1].approach (exhibit '2' approach): expected a pose the robot can reach from home" in err
    assert "not starting" in err and started == []
    broken = _write(tmp_path, BASE.replace('name = "Check hall"', 'name = "Check hall'), "broken.toml")
    assert rhino(["up", "--museum", str(broken)]) == 2
    err = capsys.readouterr().err
    assert "ERROR   broken.toml: line 1, column" in err and "expected valid TOML" in err and started == []


# --------------------------------------------------------------------------------------------------
# The format an operator drawing a real building needs: polygon walls, openings, boxes
# --------------------------------------------------------------------------------------------------

# An octagonal gallery (one polygon wall, radius 4 m) inside a 16 x 12 m hall, entered by one door on its
# west side; the robot's home is in the hall, the exhibit in the gallery.
OCTAGON = """\
name = "Octagon"
wall_thickness = 0.2
home = [1.5, 1.5, 0.0]
boundary = [[0.4, 0.4], [15.6, 0.4], [15.6, 11.6], [0.4, 11.6]]

[[walls]]
id = "hall"
shape = { center = [8.0, 6.0], size = [16.0, 12.0] }

[[walls]]
id = "gallery"
shape = { center = [9.0, 6.0], radius = 4.0, sides = 8, angle = 0.3927 }
openings = [{ at = [5.3, 6.0], width = 1.2 }]

[[boxes]]
id = "plinth"
center = [10.0, 6.0]
size = [0.8, 0.8]

[[boxes]]
id = "case"
kind = "glass_case"
center = [10.0, 6.0]
size = [1.2, 1.2]
angle = 0.5

[[exhibits]]
id = "1"
name = "Bust"
position = [10.0, 6.0]
approach = [8.6, 6.0, 0.0]
short_text = "A bust."
long_text = "A bust on a plinth."
"""


def test_an_octagonal_room_with_a_door_loads_and_the_robot_plans_through_the_door(tmp_path):
    m = load_museum(_write(tmp_path, OCTAGON, "octagon.toml"))
    # the hall is one closed rectangle; the gallery one open polyline (the door cut out of its loop); the
    # plinth a closed wall inside its outline; the case a glass region
    assert len(m.walls) == 3 and m.wall_labels == ("walls[0] ('hall')", "walls[1] ('gallery')", "boxes[0] ('plinth')")
    gallery = m.walls[1]
    assert not np.allclose(gallery[0], gallery[-1])
    ends = np.array([gallery[0], gallery[-1]])
    gap = np.hypot(*(ends[0] - ends[1]))
    assert gap == pytest.approx(1.2 + 0.2, abs=0.02)                 # clear width + the rounded ends
    assert np.all(np.abs(ends[:, 0] - 5.3) < 0.1)                   # cut at the west side, x = 9 - 4 cos(22.5 deg)
    assert [g.id for g in m.glass_cases] == ["case"]
    # the door is open on the CAD map and to the simulator's rays; the gallery's wall is there elsewhere
    cad = cad_map(m, 0.15)
    ix, iy = cad.grid.world_to_cell(5.3, 6.0)
    assert not cad.solid[iy - 2:iy + 3, ix].any()
    segs, _ = static_segments(m)
    through_door = _crossings(segs, (3.0, 6.0), (7.0, 6.0))
    through_wall = _crossings(segs, (9.0, 11.0), (9.0, 8.0))
    assert through_door == 0 and through_wall >= 2
    # the checker finds nothing wrong, and the planner's path from home to the exhibit goes through the door
    _, problems = check_file(tmp_path / "octagon.toml")
    assert problems == [], [(p.item, p.reason) for p in problems]
    planner = MotionPlanner(cad.grid, occupancy_from_cad(cad.solid, cad.outside), m.boundary)
    planner.set_goals([m.exhibit("1").approach])
    planner.iterate()
    result = planner.plan(*m.home[:2])
    assert result.state == "ok"
    door = np.hypot(result.points[:, 0] - 5.3, result.points[:, 1] - 6.0).min()
    assert door < 0.5
    # without the door the gallery is a closed room: its approach pose cannot be reached from home
    closed = OCTAGON.replace("openings = [{ at = [5.3, 6.0], width = 1.2 }]\n", "")
    _, problems = check_file(_write(tmp_path, closed, "closed.toml"))
    assert [(p.code, p.item) for p in errors(problems)] == [("unreachable", "exhibits[0].approach")]


def _crossings(segs: np.ndarray, a: tuple[float, float], b: tuple[float, float]) -> int:
    """How many segments the line a-b crosses."""
    p, r = np.asarray(a), np.asarray(b) - np.asarray(a)
    q, s = segs[:, :2], segs[:, 2:] - segs[:, :2]
    den = r[0] * s[:, 1] - r[1] * s[:, 0]
    ok = np.abs(den) > 1e-12
    qp = q - p
    t = np.where(ok, (qp[:, 0] * s[:, 1] - qp[:, 1] * s[:, 0]) / np.where(ok, den, 1), -1)
    u = np.where(ok, (qp[:, 0] * r[1] - qp[:, 1] * r[0]) / np.where(ok, den, 1), -1)
    return int(((t >= 0) & (t <= 1) & (u >= 0) & (u <= 1)).sum())


def test_openings_by_distance_along_the_wall_and_their_errors(tmp_path):
    text = OCTAGON.replace("openings = [{ at = [5.3, 6.0], width = 1.2 }]",
                           "openings = [{ at = 1.0, width = 0.9 }, { at = 10.0, width = 1.0 }]")
    m = load_museum(_write(tmp_path, text))
    assert m.wall_labels.count("walls[1] ('gallery')") == 2          # two doors: the loop in two pieces
    side = 2 * 4.0 * math.sin(math.pi / 8)
    total = sum(np.hypot(*np.diff(w, axis=0).T).sum() for w, lab in zip(m.walls, m.wall_labels, strict=True)
                if lab.startswith("walls[1]"))
    assert total == pytest.approx(8 * side - (0.9 + 0.2) - (1.0 + 0.2), abs=1e-6)
    bad = OCTAGON.replace("at = [5.3, 6.0]", "at = [8.0, 6.0]")     # 1 m inside the gallery: not on the wall
    _, problems = check_file(_write(tmp_path, bad, "bad.toml"))
    assert problems[0].item == "walls[1].openings[0].at" and "a point on the wall" in problems[0].reason


def test_the_readme_documents_the_new_fields():
    readme = (MUSEUMS_DIR / "README.md").read_text(encoding="utf-8")
    for word in ("openings", "[[boxes]]", "shape", "rhino check-museum"):
        assert word in readme, word


@pytest.mark.parametrize("name", ["bonn", "corridor"])
def test_the_checker_s_cspace_is_the_planner_s(name):
    """check-museum's C-space at 0.15 m is cell for cell the one services/plan plans in before map.update."""
    from services.plan.core import CostMap
    from shared.museum import museum_path
    m = load_museum(museum_path(name))
    cad = cad_map(m, 0.15)
    planner = CostMap(cad.grid, occupancy_from_cad(cad.solid, cad.outside))
    assert np.array_equal(cspace_free(cad, 0.26), planner.passable)


def test_the_simulator_drives_through_the_door_and_not_through_the_wall(tmp_path):
    """sim/world.py reads the derived polylines: the robot passes the door and is stopped by the gallery's wall."""
    from sim.world import World
    m = load_museum(_write(tmp_path, OCTAGON, "octagon.toml"))
    w = World(m)
    w.kidnap(3.5, 6.0, 0.0)                  # in the hall, facing the door (x = 5.3) and the gallery beyond
    w.set_motor(0.5, 0.0)
    for _ in range(int(8.0 / w.dt)):
        w.step()
    assert w.truth()["x"] > 6.5 and not w.pop_contacts()
    w.kidnap(9.0, 11.0, -math.pi / 2)        # in the hall north of the gallery, facing its wall (y = 9.7)
    w.set_motor(0.5, 0.0)
    for _ in range(int(6.0 / w.dt)):
        w.step()
    assert w.truth()["y"] > 9.7 + 0.1 + 0.2  # the body (radius 0.26) stopped at the wall's outer face
    assert [c["what"] for c in w.pop_contacts()][:1] == ["wall"]


def test_bonn_exhibit_12_s_viewpoints_lie_beyond_where_visitors_stand_to_look_at_it():
    """Issue 12: at 0.8-1.25 m from the Wankel engine's plate its viewpoints 4 and 6 had visitors on them on the
    integrated map for minutes; they now keep the visitors' reach + a person + the robot clear of the plate."""
    from shared.museum import load_default_museum, solid_clearance
    from sim.visitors import VisitorParams
    m = load_default_museum()
    vp = VisitorParams()
    plate = next(p for p in m.plates if p.id == "plate-wankel")
    e = m.exhibit("12")
    assert points_in_polygon(np.array([e.position]), plate.polygon)[0]
    only_plate = replace(m, walls=(), wall_labels=(), exhibits=(), glass_cases=(), plates=(plate,))
    clear = solid_clearance(only_plate, np.array([v[:2] for v in e.viewpoints]))
    assert (clear >= vp.exhibit_reach + vp.radius[1] + 0.2).all(), clear


def test_flood_and_dilate_agree_with_scipy():
    """The checker's numpy flood fill and dilation (no scipy at run time) against scipy.ndimage."""
    from scipy import ndimage

    from shared.museum.checks import EIGHT, FOUR, dilate, disk_offsets, flood
    rng = np.random.default_rng(7)
    for k in range(20):
        free = rng.random((40, 57)) < 0.62
        seed = np.zeros_like(free)
        iy, ix = np.argwhere(free)[k]
        seed[iy, ix] = True
        for structure in (EIGHT, FOUR):
            labels, _ = ndimage.label(free, structure=structure)
            assert np.array_equal(flood(free, seed, structure), labels == labels[iy, ix])
        disk = disk_offsets(0.26 + 0.01 * k, 0.15)
        assert np.array_equal(dilate(~free, disk), ndimage.binary_dilation(~free, structure=disk))


def test_a_wall_of_its_own_thickness_is_parallel_walls_whose_union_is_that_thick(tmp_path):
    from shared.museum import solid_clearance
    text = OCTAGON.replace('''id = "hall"
shape''', '''id = "hall"
thickness = 0.6
shape''')
    m = load_museum(_write(tmp_path, text))
    hall = [w for w, lab in zip(m.walls, m.wall_labels, strict=True) if lab == "walls[0] ('hall')"]
    assert len(hall) == 3                               # 0.2 m strands at -0.2, 0 and +0.2 m
    # the south wall's centre line is y = 0: solid up to 0.3 m on either side, free beyond
    xs = np.linspace(2.0, 14.0, 25)
    for y, inside in ((0.0, True), (0.15, True), (0.28, True), (-0.28, True), (0.33, False), (-0.33, False)):
        c = solid_clearance(m, np.column_stack([xs, np.full_like(xs, y)]))
        assert ((c < 0) if inside else (c > 0)).all(), y
    cad = cad_map(m, 0.05)
    ix, iy = cad.grid.world_to_cell(8.0, 0.25)
    assert cad.solid[iy, ix] and not cad.solid[cad.grid.world_to_cell(8.0, 0.4)[1], ix]
    _, problems = check_file(tmp_path / "hall.toml")
    assert problems == [], [(p.item, p.reason) for p in problems]
    thin = text.replace("thickness = 0.6", "thickness = 0.1")
    _, problems = check_file(_write(tmp_path, thin, "thin.toml"))
    assert problems[0].item == "walls[0].thickness" and "at least wall_thickness (0.2)" in problems[0].reason
