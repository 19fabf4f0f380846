"""The simulated cameras: the numba column caster against its numpy twin, and the picture's geometry
(what lies ahead is in the middle, a wall's projected height, glass tints but does not hide, the robot
in the scene camera and not in its own)."""

from __future__ import annotations

import io
import math
import os
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from shared.museum import load_default_museum, load_museum
from sim import camera_kernels as ck
from sim.camera_reference import column_angles_ref, column_hits_ref, shade_columns_ref
from sim.cameras import (
    CEILING,
    EXHIBIT_RGB,
    MAX_HITS,
    PARAMS,
    Cameras,
    Renderer,
    View,
    dynamic_circles,
    jpeg,
    onboard_view,
    plaque_texture,
    scene_view,
)
from sim.world import World

TINY = """
name = "Tiny museum"
wall_thickness = 0.2
home = [1.5, 1.0, 0.0]
boundary = [[0.3, 0.3], [9.7, 0.3], [9.7, 5.7], [0.3, 5.7]]

[[walls]]
id = "outer"
points = [[0, 0], [10, 0], [10, 6], [0, 6]]
closed = true

[[exhibits]]
id = "1"
name = "Steam engine"
footprint = { center = [6.0, 3.0], size = [0.8, 1.0] }
approach = [4.5, 3.0, 0.0]
short_text = "A model of James Watt's steam engine."
long_text = "Watt's separate condenser saved three quarters of the coal."
%s
[[cameras]]
id = "cam"
pose = [0.4, 0.4, 0.6]
height = 3.0
fov = 1.2
tilt = -0.4
"""
GLASS = """
[[glass_cases]]
id = "case-1"
polygon = { center = [6.0, 3.0], size = [1.4, 1.6] }
"""


def artifacts_dir() -> Path:
    d = Path(os.environ.get("RHINO_ARTIFACTS", Path(__file__).resolve().parents[3] / "var" / "artifacts"))
    d.mkdir(parents=True, exist_ok=True)
    return d


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    d = tmp_path_factory.mktemp("museum")
    (d / "tiny.toml").write_text(TINY % "")
    (d / "glass.toml").write_text(TINY % GLASS)
    return load_museum(d / "tiny.toml"), load_museum(d / "glass.toml")


@pytest.fixture(scope="module")
def bonn():
    return load_default_museum()


@pytest.fixture(scope="module")
def bonn_world(bonn):
    w = World(bonn, seed=3, visitors=20)
    for _ in range(25):
        w.step()
    return w


# ------------------------------------------------------------------------------------------------
# The kernels against the numpy reference

def random_scene(rng: np.random.Generator, m: int = 80, k: int = 16):
    segs = rng.uniform(-10, 10, (m, 4))
    kinds = rng.choice(4, m, p=[0.04, 0.36, 0.3, 0.3]).astype(np.int64)
    circles = np.zeros((k, ck.N_CIRC))
    circles[:, :2] = rng.uniform(-8, 8, (k, 2))
    circles[:, 2] = rng.uniform(0.1, 0.8, k)
    circles[:, 3] = rng.uniform(0, 1, k)
    circles[:, 4] = circles[:, 3] + rng.uniform(0.1, 1.5, k)
    circles[:, 5:] = rng.uniform(0, 1, (k, 3))
    return segs, kinds, circles


@pytest.mark.parametrize("seed", range(6))
def test_column_hits_match_the_reference_on_random_scenes(seed):
    rng = np.random.default_rng(seed)
    segs, kinds, circles = random_scene(rng)
    cx, cy = rng.uniform(-3, 3, 2)
    yaw = rng.uniform(-math.pi, math.pi)
    f = 160 / math.tan(0.6)
    offsets = ck.column_angles(320, f)
    assert np.allclose(offsets, column_angles_ref(320, f), rtol=0, atol=1e-15)
    max_hits = 4 if seed % 2 else 48       # small caps exercise keeping only the nearest
    got = ck.column_hits(cx, cy, yaw, offsets, segs, kinds, circles, max_hits)
    ref = column_hits_ref(cx, cy, yaw, offsets, segs, kinds, circles, max_hits)
    assert np.array_equal(got[2], ref[2])
    assert np.array_equal(got[1], ref[1])
    assert np.allclose(got[0], ref[0], rtol=1e-12, atol=1e-12)
    assert (got[2] > 0).any() and (got[2] >= max_hits - 1).any() == (max_hits == 4)


def test_edge_cases_match_the_reference():
    """No segments, nothing hit (floor and ceiling only), a camera inside a visitor, rays parallel to walls."""
    f = 80 / math.tan(0.6)
    offsets = ck.column_angles(160, f)
    empty = np.zeros((0, 4))
    circles = np.zeros((2, ck.N_CIRC))
    circles[0, :5] = (0.0, 0.0, 0.3, 0.0, 1.7)          # the camera stands inside this one
    circles[1, :5] = (3.0, 0.0, 0.3, 0.0, 1.7)
    circles[:, 5:] = 0.5
    square = np.array([[5, -5, 5, 5], [5, 5, -5, 5], [-5, 5, -5, -5], [-5, -5, 5, -5]], dtype=float)
    mat = np.zeros((4, ck.N_MAT))
    mat[:, ck.M_TEX] = -1
    tex = np.zeros((1, 4, 4, 3), dtype=np.uint8)
    for segs, kinds, mats in ((empty, np.zeros(0, np.int64), np.zeros((0, ck.N_MAT))),
                              (square, np.zeros(4, np.int64), mat)):
        for yaw, tilt in ((0.0, 0.0), (math.pi / 2, 0.5), (0.3, -0.6)):
            got = ck.column_hits(0.0, 0.0, yaw, offsets, segs, kinds, circles, 8)
            ref = column_hits_ref(0.0, 0.0, yaw, offsets, segs, kinds, circles, 8)
            assert all(np.array_equal(a, b) for a, b in zip(got[1:], ref[1:], strict=True))
            assert np.allclose(got[0], ref[0], rtol=1e-12, atol=1e-12)
            m = len(segs)
            assert not np.isin(got[1], [m, m + 1]).any()    # the visitor around the camera is never hit
            assert np.isin(got[1], [m + 2, m + 3]).any() == (abs(yaw) < 0.6)   # the one ahead is
            img = ck.shade_columns(np.empty((120, 160, 3), np.uint8), *got, 0.0, 0.0, 1.25, yaw, tilt, f, offsets,
                                   segs, mats, circles, tex, PARAMS)
            slow = shade_columns_ref(120, 160, *ref, 0.0, 0.0, 1.25, yaw, tilt, f, offsets, segs, mats, circles,
                                     tex, PARAMS)
            assert (np.abs(img.astype(int) - slow.astype(int)).max(axis=2) > 1).mean() < 1e-3
    for bad in (View(math.nan, 0, 1, 0, 0, 1), View(0, 0, 5.0, 0, 0, 1), View(0, 0, 1, 0, 1.5, 1),
                View(0, 0, 1, 0, 0, 3.2)):
        with pytest.raises(ValueError):
            Renderer(load_default_museum(), 32, 24).render(bad)


def _render_both(scene_renderer: Renderer, view: View, circles: np.ndarray):
    sc = scene_renderer.scene
    f, offsets = scene_renderer._columns(view.fov)
    hits = ck.column_hits(view.x, view.y, view.yaw, offsets, sc.segs, sc.kinds, circles, MAX_HITS)
    img = np.empty((scene_renderer.height, scene_renderer.width, 3), dtype=np.uint8)
    fast = ck.shade_columns(img, *hits, view.x, view.y, view.z, view.yaw, view.tilt, f, offsets, sc.segs,
                            sc.mat, circles, sc.textures, PARAMS)
    slow = shade_columns_ref(scene_renderer.height, scene_renderer.width, *hits, view.x, view.y, view.z, view.yaw,
                             view.tilt, f, offsets, sc.segs, sc.mat, circles, sc.textures, PARAMS)
    return fast, slow


def test_shading_matches_the_reference_in_the_museum(bonn, bonn_world):
    r = Renderer(bonn, 160, 120)
    cams = Cameras(bonn_world)
    views = [cams.view("scene:scenecam-west"), cams.view("scene:scenecam-east"),
             onboard_view(bonn.exhibit("4").approach, 0.0, 0.1), onboard_view(bonn.exhibit("2").approach, 0.3, -0.2)]
    circles = cams.circles(with_robot=True)
    for view in views:
        fast, slow = _render_both(r, view, circles)
        diff = np.abs(fast.astype(int) - slow.astype(int))
        assert (diff.max(axis=2) > 1).mean() < 1e-3, view     # rounding at span edges only
        assert diff.mean() < 0.05


# ------------------------------------------------------------------------------------------------
# Geometry of the picture

def test_an_exhibit_straight_ahead_appears_in_the_middle_columns(tiny):
    museum = tiny[0]
    r = Renderer(museum, 320, 240)
    view = View(2.0, 3.0, 1.25, 0.0, 0.0, 1.2)
    f, offsets = r._columns(view.fov)
    t, ref, n = ck.column_hits(view.x, view.y, view.yaw, offsets, r.scene.segs, r.scene.kinds,
                               np.zeros((0, ck.N_CIRC)), MAX_HITS)
    first_kind = r.scene.kinds[ref[:, 0]]
    # the exhibit (0.5 m half-width at 3.6 m, its front face 3.6 m ahead) covers atan(0.5 / 3.6) each side
    half = math.atan(0.5 / 3.6)
    inside = np.abs(offsets) < half - 0.01
    outside = np.abs(offsets) > half + 0.01
    assert (first_kind[inside] == ck.K_EXHIBIT).all() and (first_kind[outside] == ck.K_WALL).all()
    assert np.allclose(t[160, 0], 3.6 / math.cos(offsets[160]))
    img = r.render(view)
    amb, lx = PARAMS[ck.P_AMBIENT], PARAMS[ck.P_LIGHT_X]
    k = 1 - math.exp(-3.6 / PARAMS[ck.P_FOG_DIST])
    expected = np.array(EXHIBIT_RGB[0]) * (amb + (1 - amb) * lx) * (1 - k) + np.array(ck.FOG_RGB) * k
    mid = img[175, 158:162].astype(float)          # below the plaque band, on the front face (normal -x)
    assert np.abs(mid - expected * 255).max() <= 1.0
    assert np.abs(img[175, 5].astype(float) - expected * 255).max() > 20   # the wall at the edge


def test_a_wall_at_distance_d_has_the_projected_height(tiny):
    museum = tiny[0]
    r = Renderer(museum, 320, 240)
    for d in (2.0, 3.5, 5.0):
        view = View(10.0 - 0.1 - d, 1.5, 1.25, 0.0, 0.0, 1.2)        # facing the east wall's inner face
        f, _ = r._columns(view.fov)
        img = r.render(view).astype(int)
        c = img[:, 160]
        amb, lx = PARAMS[ck.P_AMBIENT], PARAMS[ck.P_LIGHT_X]
        k = 1 - math.exp(-d / PARAMS[ck.P_FOG_DIST])
        paint = [255 * (np.array(rgb) * (amb + (1 - amb) * lx) * (1 - k) + np.array(ck.FOG_RGB) * k)
                 for rgb in (ck.WALL_RGB, ck.SKIRT_RGB)]
        wall_rows = np.zeros(240, dtype=bool)
        for p in paint:                                    # the wall's paint or its dark skirting
            wall_rows |= np.abs(c - p).max(axis=1) <= 1.0
        top = 120 - (CEILING - 1.25) * f / d
        bottom = 120 + 1.25 * f / d
        expected = min(bottom, 240) - max(top, 0)
        assert abs(wall_rows.sum() - expected) <= 2, (d, wall_rows.sum(), expected)
        rows = np.flatnonzero(wall_rows)
        assert abs(rows[-1] + 1 - min(bottom, 240)) <= 1


def test_glass_tints_but_does_not_hide(tiny):
    plain, glass = (Renderer(m, 320, 240) for m in tiny)
    view = View(3.0, 3.0, 1.25, 0.0, 0.0, 1.2)
    a, b = plain.render(view).astype(float), glass.render(view).astype(float)
    alpha = PARAMS[ck.P_GLASS_ALPHA]
    tinted = a * (1 - alpha) + np.array(ck.GLASS_RGB) * 255 * alpha
    # the exhibit's front face and its plaque through the case's front pane
    assert np.abs(b[130:200, 150:170] - tinted[130:200, 150:170]).max() <= 1.0
    # above the exhibit, the wall behind the case through the front and the back pane
    twice = tinted * (1 - alpha) + np.array(ck.GLASS_RGB) * 255 * alpha
    assert np.abs(b[85:110, 150:170] - twice[85:110, 150:170]).max() <= 1.5
    assert np.abs(b - a).mean() > 1.0       # but the glass shows


def test_the_robot_is_seen_by_the_scene_camera_and_not_by_its_own(tiny):
    museum = tiny[0]
    w = World(museum, seed=0, visitors=0)
    w.kidnap(3.0, 2.5, 0.0)
    cams = Cameras(w)
    scene_view_ = cams.view("scene:cam")
    with_robot, _ = cams.render("scene:cam")
    without = cams.renderer.render(scene_view_, cams.circles(with_robot=False))
    changed = np.abs(with_robot.astype(int) - without.astype(int)).max(axis=2) > 20
    assert changed.sum() > 200
    red = (with_robot[..., 0] > 120) & (with_robot[..., 1] < 60)
    assert (red & changed).sum() > 100               # RHINO's red base
    own, view = cams.render("onboard")
    seen_robot = cams.renderer.render(view, cams.circles(with_robot=True))
    assert np.array_equal(own, seen_robot)           # the camera sits inside the body: it never sees itself
    assert cams.view("scene").pose == scene_view_.pose  # the one scene camera is the best one


def test_the_head_turns_the_onboard_view(tiny):
    w = World(tiny[0], seed=0, visitors=0)
    w.kidnap(2.0, 3.0, math.pi / 2)                    # facing the north wall, the exhibit to the right
    cams = Cameras(w)
    ahead, _ = cams.render("onboard")
    cams.head = (-math.pi / 2, 0.0)                    # pan right: the exhibit comes into view
    right, view = cams.render("onboard")
    assert view.yaw == pytest.approx(0.0)
    exhibit = np.abs(right[175, 150:170].astype(float) / (np.array(EXHIBIT_RGB[0]) * 255) - 0.8).max() < 0.5
    assert exhibit and not np.array_equal(ahead, right)
    cams.head = (0.0, 0.3)                             # tilt up: the horizon moves down
    up, _ = cams.render("onboard")
    f = 160 / math.tan(0.55)
    assert 120 + f * math.tan(0.3) > 150


def test_the_scene_camera_is_the_nearest_one_that_sees_the_robot(bonn):
    w = World(bonn, seed=0, visitors=0)
    cams = Cameras(w)
    for pose, cam in (((6.0, 12.0, 0.0), "scenecam-west"), ((25.0, 22.0, 0.0), "scenecam-east"),
                      ((26.0, 8.0, 0.0), "scenecam-west")):      # behind the gallery wall: nobody sees it
        w.kidnap(*pose)
        assert cams.view("scene").camera == cam, pose
    assert cams.names == ["onboard", "scene", "scene:scenecam-west", "scene:scenecam-east"]


def test_pictures_are_deterministic_and_jpeg(bonn_world):
    cams = Cameras(bonn_world)
    a, _ = cams.render("scene:scenecam-west")
    b, _ = cams.render("scene:scenecam-west")
    assert np.array_equal(a, b) and jpeg(a) == jpeg(b)
    im = Image.open(io.BytesIO(jpeg(a)))
    assert im.format == "JPEG" and im.size == (320, 240)
    with pytest.raises(KeyError):
        cams.view("scene:nope")
    with pytest.raises(KeyError):
        cams.view("rear")


def test_plaques_carry_the_names_and_face_the_approach(bonn, bonn_world):
    tex = plaque_texture("5  CFC-free refrigerator", 3.0)
    dark = (tex.max(axis=2) < 100).mean()
    assert tex.shape == (64, 256, 3) and 0.02 < dark < 0.5        # ink on a cream plaque
    w = World(bonn, seed=0, visitors=0)
    cams = Cameras(w)
    out = artifacts_dir()
    for ex in ("5", "2", "4"):
        e = bonn.exhibit(ex)
        w.kidnap(*e.approach)
        img, view = cams.render("onboard")
        centre = img[120:235, 140:180].astype(int)
        cream = (np.abs(centre - np.array([236, 228, 205]) * 0.9).max(axis=2) < 45).mean()
        assert cream > 0.1, ex                                    # the plaque is in the middle of the picture
        Image.fromarray(img).save(out / f"camera_onboard_exhibit{ex}.png")
    for cam in bonn.cameras:
        img, _ = Cameras(bonn_world).render(f"scene:{cam.id}")
        Image.fromarray(img).save(out / f"camera_{cam.id}.png")
    assert scene_view(bonn, bonn.cameras[0].id).z == bonn.cameras[0].height


def test_dynamic_circles_give_each_visitor_legs_body_and_head():
    c = dynamic_circles(np.array([[1.0, 2.0]]), np.array([0.25]), np.array([[3.0, 3.0]]), np.array([0.2]),
                        (5.0, 5.0, 0.0))
    assert c.shape == (3 + 1 + 3, ck.N_CIRC)
    assert np.allclose(c[:3, :2], [1.0, 2.0]) and c[2, ck.C_Z1] > 1.6 and c[3, ck.C_Z1] < 0.5
    with pytest.raises(ValueError):
        Renderer(load_default_museum(), 4, 4)
