"""Real robot logs end to end: a map from a corrected Intel excerpt (rhino map-log), its raw bag excerpt
localized in it through the localize core (rhino localize-log), scored (rhino score-relations); the metric
on hand-computed relations; a museum on a real floor plan with virtual obstacles and the boundary."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from compose.cli import main
from services.localize.assets import GridParams, build_localizer, load_model
from services.localize.core import LocalizerConfig
from services.localize.motion import MotionModel
from services.localize.realmap import REAL_MODEL_PATH, known_free_states, occupancy_layers
from services.map.logmap import LogMapParams, map_from_scans
from services.map.node import MapNode, MapSettings
from shared.bus import InMemoryBus
from shared.clock import SimClock
from shared.geometry import GridSpec
from shared.logs import ScanRecord, read_records
from shared.mapio import OccupancyMap, write_map
from shared.museum import MuseumError, cad_map, load_museum
from shared.relations import read_track, relation_errors

DATA = Path(__file__).resolve().parents[1] / "data" / "real"
INTEL_OFFSET = 976052857.337284


@pytest.fixture(scope="module")
def intel_map(tmp_path_factory):
    out = tmp_path_factory.mktemp("intel") / "intel.yaml"
    assert main(["map-log", str(DATA / "intel-corrected-60.log.gz"), "--resolution", "0.05", "--out", str(out)]) == 0
    return out


def test_map_localize_and_score_a_stretch_of_intel(intel_map, tmp_path, capsys):
    track = tmp_path / "intel.track"
    rc = main(["localize-log", str(DATA / "intel-orig-120.bag"), "--map", str(intel_map), "--out", str(track),
               "--start-from", str(DATA / "intel-corrected-60.log.gz"), "--time-offset", str(INTEL_OFFSET),
               "--cache-dir", str(tmp_path / "cache"), "--quiet"])
    assert rc == 0
    stamps, poses = read_track(track)
    assert len(stamps) == 112                  # from the raw scan at the first corrected stamp to the end
    corrected = [r for r in read_records(DATA / "intel-corrected-60.log.gz")[0] if isinstance(r, ScanRecord)]
    ct = np.array([s.t for s in corrected]) + INTEL_OFFSET
    errs = []
    for t, s in zip(ct, corrected, strict=True):
        k = int(np.argmin(np.abs(stamps - t)))
        if abs(stamps[k] - t) < 0.005:
            errs.append(math.hypot(poses[k, 0] - s.odom[0], poses[k, 1] - s.odom[1]))
    assert len(errs) >= 5 and max(errs) < 0.15 and float(np.median(errs)) < 0.06
    # relations among these scans, built from the corrected poses themselves (a self-consistent truth)
    rel = []
    for a, b in zip(range(len(errs) - 1), range(1, len(errs)), strict=True):
        pa, pb = corrected[a].odom, corrected[b].odom
        c, s_ = math.cos(pa[2]), math.sin(pa[2])
        dx, dy = pb[0] - pa[0], pb[1] - pa[1]
        rel.append(f"{ct[a]:.6f} {ct[b]:.6f} {c * dx + s_ * dy:.6f} {-s_ * dx + c * dy:.6f} 0 0 0 "
                   f"{(pb[2] - pa[2] + math.pi) % (2 * math.pi) - math.pi:.6f}")
    rel_file = tmp_path / "stretch.relations"
    rel_file.write_text("\n".join(rel) + "\n")
    capsys.readouterr()
    assert main(["score-relations", str(track), str(rel_file), "--json"]) == 0
    score = json.loads(capsys.readouterr().out)
    assert score["relations"] == len(rel) and score["skipped"] == 0
    assert score["trans_abs_m"][0] < 0.1 and score["rot_abs_deg"][0] < 3.0


def test_localize_log_refuses_bad_arguments_with_one_line(intel_map, tmp_path, capsys):
    bag = str(DATA / "intel-orig-120.bag")
    out = str(tmp_path / "t.track")
    assert main(["localize-log", bag, "--map", str(intel_map), "--out", out]) == 2
    assert "exactly one of" in capsys.readouterr().err
    assert main(["localize-log", bag, "--map", str(tmp_path / "none.yaml"), "--out", out, "--global"]) == 2
    assert "none.yaml: no such map file" in capsys.readouterr().err
    assert main(["localize-log", bag, "--map", str(intel_map), "--out", out, "--start-from",
                 str(DATA / "intel-corrected-60.log.gz")]) == 2        # relative stamps without the offset
    assert "--time-offset" in capsys.readouterr().err


def test_score_relations_against_hand_computed_errors(tmp_path, capsys):
    track = tmp_path / "hand.track"
    # the robot drives 1 m along x, then turns 90° on the spot; the estimate is 0.1 m short, then 0.2 rad over
    track.write_text("# stamp x y theta\n0.0 0 0 0\n1.0 0.9 0 0\n2.0 0.9 0 1.7707963\n")
    rel = tmp_path / "hand.relations"
    rel.write_text("# t1 t2 x y z roll pitch yaw\n0.0 1.0 1 0 0 0 0 0\n1.0 2.0 0 0 0 0 0 1.5707963\n"
                   "5.0 6.0 1 0 0 0 0 0\n")
    assert main(["score-relations", str(track), str(rel), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["relations"] == 2 and s["skipped"] == 1
    assert s["trans_abs_m"] == pytest.approx([0.05, 0.05], abs=1e-6)               # 0.1 and 0: mean, std
    assert s["trans_sq_m2"][0] == pytest.approx(0.005, abs=1e-6)
    assert s["rot_abs_deg"] == pytest.approx([math.degrees(0.1), math.degrees(0.1)], abs=1e-4)
    stamps, poses = read_track(track)
    trans, rot, ok = relation_errors(stamps, poses, np.loadtxt(rel, usecols=(0, 1, 2, 3, 7)))
    assert ok.tolist() == [True, True, False] and trans == pytest.approx([0.1, 0.0], abs=1e-6)
    assert main(["score-relations", str(track), str(tmp_path / "none.relations")]) == 2
    assert "none.relations: no such file" in capsys.readouterr().err


# --------------------------------------------------------------------------------------------------
# a museum on a real floor plan
# --------------------------------------------------------------------------------------------------

def _room_plan(tmp_path: Path) -> Path:
    """A 10 x 6 m room at 5 cm with a wall across its middle (a 1.5 m door); the outside never seen."""
    g = GridSpec(-1.0, -1.0, 0.05, 240, 160)
    occ = np.full(g.shape, np.nan, dtype=np.float32)
    xs, ys = g.cell_centers()
    inside = (xs > 0) & (xs < 10) & (ys > 0) & (ys < 6)
    occ[inside] = 0.02
    wall = ((np.abs(xs) < 0.05) | (np.abs(xs - 10) < 0.05) | (np.abs(ys) < 0.05) | (np.abs(ys - 6) < 0.05))
    wall &= (xs > -0.1) & (xs < 10.1) & (ys > -0.1) & (ys < 6.1)
    wall |= (np.abs(xs - 5) < 0.05) & (ys < 4.5) & (ys > 0)
    occ[wall] = 0.98
    _, yaml = write_map(tmp_path / "plan.yaml", OccupancyMap(g, occ))
    return yaml


MUSEUM = """name = "real floor"
floor_plan = "plan.yaml"
home = [2.0, 3.0, 0.0]
boundary = [[0.5, 0.5], [9.5, 0.5], [9.5, 5.5], [0.5, 5.5]]
[[exhibits]]
id = "1"
name = "a poster"
position = [8.0, 3.0]
approach = [7.0, 3.0, 0.0]
short_text = "A poster."
long_text = "A poster on the wall."
"""


def test_a_museum_on_a_floor_plan_gets_its_walls_unknown_space_and_layers(tmp_path):
    _room_plan(tmp_path)
    (tmp_path / "real.toml").write_text(MUSEUM)
    m = load_museum(tmp_path / "real.toml")
    assert m.walls == () and m.floor_plan is not None
    cad = cad_map(m, 0.15)

    def cell(x, y):
        ix, iy = cad.grid.world_to_cell(x, y)
        return iy, ix

    assert cad.visible[cell(5.0, 2.0)] and cad.visible[cell(10.0, 3.0)]       # the walls, seen by the laser
    assert not cad.solid[cell(5.0, 5.2)]                                       # the door
    assert cad.invisible[cell(-0.6, 3.0)] and not cad.visible[cell(-0.6, 3.0)]   # never seen: not floor
    assert not cad.solid[cell(3.0, 3.0)] and cad.outside[cell(0.3, 3.0)] and not cad.outside[cell(3.0, 3.0)]
    # the localizer on the museum: free space is the known floor inside the walls only
    model = load_model(REAL_MODEL_PATH, "laser")
    asm = build_localizer(m, {"laser": model}, GridParams(0.2, 10.0, 0.05, 0.15), LocalizerConfig(),
                          MotionModel(), np.random.default_rng(0), 0.2, None)
    g = asm.localizer.grid
    xs, ys = g.cell_x, g.cell_y
    assert g.n_free > 500 and xs.min() > 0 and xs.max() < 10 and ys.min() > 0 and ys.max() < 6


async def test_the_map_service_draws_virtual_obstacles_and_the_boundary_on_a_floor_plan(tmp_path):
    _room_plan(tmp_path)
    (tmp_path / "real.toml").write_text(MUSEUM)
    clock = SimClock()
    node = MapNode(InMemoryBus(clock=clock), clock, MapSettings(museum=str(tmp_path / "real.toml"), use_sonar=False))

    def at(layer, x, y):
        ix, iy = node.grid.world_to_cell(x, y)
        return float(layer[iy, ix])

    assert at(node.layer("cad"), 5.0, 2.0) == 1.0 and at(node.layer("cad"), 3.0, 3.0) == 0.0
    assert at(node.layer("virtual"), 0.3, 3.0) == 1.0           # beyond the operational boundary
    assert at(node.layer("virtual"), 3.0, 3.0) == 0.0
    ob = node.add_virtual_obstacle([[6.0, 1.0], [7.0, 1.0], [7.0, 2.0], [6.0, 2.0]], "rope")
    assert at(node.layer("virtual"), 6.5, 1.5) == 1.0 and at(node.integrated(), 6.5, 1.5) == 1.0
    node.remove_virtual_obstacle(ob.id)
    assert at(node.layer("virtual"), 6.5, 1.5) == 0.0


def test_floor_plan_errors_name_the_file_and_the_field(tmp_path):
    _room_plan(tmp_path)
    (tmp_path / "a.toml").write_text(MUSEUM.replace("plan.yaml", "missing.yaml"))
    with pytest.raises(MuseumError, match=r"a.toml: floor_plan: expected a readable map_server"):
        load_museum(tmp_path / "a.toml")
    (tmp_path / "b.toml").write_text(MUSEUM.replace("approach = [7.0, 3.0, 0.0]", "approach = [5.0, 2.0, 0.0]"))
    with pytest.raises(MuseumError, match=r"b.toml: exhibits\[0\].approach: expected a pose on the floor plan"):
        load_museum(tmp_path / "b.toml")
    (tmp_path / "c.toml").write_text(MUSEUM.replace('floor_plan = "plan.yaml"\n', "wall_thickness = 0.2\n"))
    with pytest.raises(MuseumError, match=r"c.toml: walls: expected an array of wall tables"):
        load_museum(tmp_path / "c.toml")


def test_real_map_free_space_excludes_unknown_cells(tmp_path):
    from shared.mapio import read_map

    plan = read_map(_room_plan(tmp_path))
    layers = occupancy_layers(plan, 0.1)
    ok = known_free_states(plan, layers, 0.15)
    g = layers.coarse.grid
    xs, ys = g.cell_centers()
    assert not ok[(xs < 0) | (xs > 10) | (ys < 0) | (ys > 6)].any()
    assert ok[(np.abs(xs - 2.55) < 0.05) & (np.abs(ys - 3.05) < 0.05)].all()
    assert not ok[(np.abs(xs - 5.0) < 0.12) & (ys < 4.4) & (ys > 0.2)].any()     # within clearance of the wall


def test_log_map_of_the_excerpt_has_walls_where_the_corrected_scans_hit():
    scans = [r for r in read_records(DATA / "intel-corrected-60.log.gz")[0] if isinstance(r, ScanRecord)]
    m = map_from_scans(scans, LogMapParams(resolution=0.05))
    s = scans[0]
    hit = s.ranges < 20
    a = s.odom[2] + s.angles[hit]
    hx, hy = s.odom[0] + s.ranges[hit] * np.cos(a), s.odom[1] + s.ranges[hit] * np.sin(a)
    ix, iy = m.grid.world_to_cell(hx, hy)
    assert m.occupied[iy, ix].mean() > 0.8
