"""The simulated cameras (the paper's meteor and scenecam, §5.2): the on-board camera on the pan-tilt
head and the museum's fixed scene cameras, rendered as hardware from the world's true state.

A perspective view by column casting (sim/camera_kernels.py): walls from floor to ceiling, exhibits
as coloured blocks with their names legible on a plaque (Pillow rasterises each name once into a
texture), glass cases as glass (a tint with bright rims; what is behind stays visible), metal plates
as flat patches on the tiled floor, visitors as coloured cylinders with heads, stools, and the robot
itself in the scene cameras. Frames are JPEG via Pillow. The same world state gives the same image.
"""

from __future__ import annotations

import io
import math
import textwrap
from dataclasses import dataclass

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from shared.messages import CameraFrame, Pose
from shared.museum import EXHIBIT, GLASS, PLATE, WALL, Museum, polygon_edges, static_segments
from sim import camera_kernels as ck

DEFAULT_WIDTH, DEFAULT_HEIGHT = 320, 240
CEILING = 4.5                  # m; walls reach it
EXHIBIT_HEIGHT = 1.3           # m; the museum file gives footprints, not heights
GLASS_HEIGHT = 1.9
PLATE_HEIGHT = 0.02
PLAQUE_Z = (0.78, 1.18)        # m; the plaque's band on the exhibit's front face
PLAQUE_MAX_W = 1.4             # m
PLAQUE_TEX = (64, 256)         # texture rows, columns (each plaque is stretched into it)
MAX_HITS = 48                  # faces kept per column (the nearest)
ONBOARD_HEIGHT = 1.25          # m; the camera on RHINO's pan-tilt head
ONBOARD_FOV = 1.1              # rad, horizontal
ONBOARD_FORWARD = 0.12         # m; the head sits ahead of the body's centre
HEAD_TILT_LIMIT = 1.2          # rad up or down
PARAMS = np.array([CEILING, 25.0, 0.18, 0.55, 0.6, 0.8, 0.55])   # see camera_kernels.P_*

EXHIBIT_RGB = [(0.55, 0.25, 0.20), (0.20, 0.35, 0.55), (0.30, 0.50, 0.30), (0.60, 0.50, 0.25),
               (0.45, 0.30, 0.50), (0.25, 0.50, 0.55), (0.55, 0.40, 0.35), (0.35, 0.35, 0.40)]
PLATE_RGB = (0.55, 0.57, 0.60)
SHIRT_RGB = [(0.80, 0.20, 0.20), (0.20, 0.40, 0.80), (0.90, 0.75, 0.20), (0.25, 0.65, 0.35),
             (0.60, 0.30, 0.70), (0.95, 0.55, 0.20), (0.30, 0.70, 0.80), (0.85, 0.85, 0.85)]
TROUSERS_RGB = (0.18, 0.20, 0.28)
SKIN_RGB = (0.85, 0.68, 0.55)
STOOL_RGB = (0.50, 0.32, 0.18)
# RHINO, a B21: red base, dark upper body, black camera head
ROBOT_PARTS = ((1.0, 0.0, 0.75, (0.75, 0.12, 0.10)), (0.85, 0.75, 1.05, (0.25, 0.25, 0.27)),
               (0.4, 1.05, 1.30, (0.08, 0.08, 0.08)))


@dataclass(frozen=True)
class View:
    """Where a camera is and where it looks: position (m), yaw (world, rad), tilt (up, rad), fov (rad)."""

    x: float
    y: float
    z: float
    yaw: float
    tilt: float
    fov: float
    camera: str = ""           # which camera: "onboard" or the scene camera's id

    @property
    def pose(self) -> tuple[float, float, float]:
        return (self.x, self.y, self.yaw)


def onboard_view(pose: tuple[float, float, float], pan: float = 0.0, tilt: float = 0.0) -> View:
    """The on-board camera from the robot's true pose and the pan-tilt head's angles (robot frame)."""
    x, y, th = pose
    tilt = min(max(tilt, -HEAD_TILT_LIMIT), HEAD_TILT_LIMIT)     # the head's mechanical stop
    return View(x + ONBOARD_FORWARD * math.cos(th), y + ONBOARD_FORWARD * math.sin(th), ONBOARD_HEIGHT,
                math.remainder(th + pan, 2 * math.pi), tilt, ONBOARD_FOV, "onboard")


def scene_view(museum: Museum, camera_id: str) -> View:
    """A museum-file scene camera; KeyError for an unknown id."""
    for c in museum.cameras:
        if c.id == camera_id:
            return View(c.pose[0], c.pose[1], c.height, c.pose[2], c.tilt, c.fov, c.id)
    raise KeyError(camera_id)


def check_view(view: View) -> None:
    """A view the kernels can draw: finite, the camera between floor and ceiling, tilt within +-1.3 rad."""
    vals = (view.x, view.y, view.z, view.yaw, view.tilt, view.fov)
    if not all(isinstance(v, int | float) and math.isfinite(v) for v in vals):
        raise ValueError(f"view: expected finite x, y, z, yaw, tilt, fov, got {vals}")
    if not (0 < view.z < CEILING and abs(view.tilt) <= 1.3 and 0 < view.fov < math.pi):
        raise ValueError(f"view: expected 0 < z < {CEILING} m, |tilt| <= 1.3 rad, 0 < fov < pi, got z={view.z}, "
                         f"tilt={view.tilt}, fov={view.fov}")


def sees(view: View, x: float, y: float) -> bool:
    """Whether a floor point lies within the camera's horizontal field of view."""
    return abs(math.remainder(math.atan2(y - view.y, x - view.x) - view.yaw, 2 * math.pi)) < view.fov / 2


def plaque_texture(text: str, aspect: float, shape: tuple[int, int] = PLAQUE_TEX) -> np.ndarray:
    """An exhibit's name set on a cream plaque of width/height `aspect`, stretched into `shape` (rows, cols).

    The text is wrapped into the number of lines that lets it be set largest.
    """
    rows = 128
    cols = max(32, int(round(rows * aspect)))
    pad = 8
    best = None
    for n_lines in range(1, 5):
        lines = textwrap.wrap(text, width=max(1, math.ceil(len(text) / n_lines)), break_long_words=True)
        probe = ImageFont.load_default(size=40)
        widths = [probe.getlength(line) for line in lines]
        size = min(40 * (cols - 2 * pad) / max(max(widths), 1.0), (rows - 2 * pad) / (1.15 * len(lines)))
        if best is None or size > best[0]:
            best = (size, lines)
    size, lines = best
    font = ImageFont.load_default(size=max(6, int(size)))
    im = Image.new("RGB", (cols, rows), (236, 228, 205))
    draw = ImageDraw.Draw(im)
    draw.rectangle([1, 1, cols - 2, rows - 2], outline=(90, 80, 60), width=3)
    line_h = 1.15 * font.size
    y = (rows - line_h * len(lines)) / 2
    for line in lines:
        w = font.getlength(line)
        draw.text(((cols - w) / 2, y), line, fill=(25, 22, 18), font=font)
        y += line_h
    return np.asarray(im.resize((shape[1], shape[0]), Image.Resampling.LANCZOS), dtype=np.uint8)


class Scene:
    """The museum's static faces with their materials, built once (segments, materials, plaque textures)."""

    def __init__(self, museum: Museum) -> None:
        self.museum = museum
        segs, kinds = static_segments(museum)
        self.segs = np.ascontiguousarray(segs, dtype=np.float64)
        self.kinds = np.ascontiguousarray(kinds, dtype=np.int64)
        mat = np.zeros((len(segs), ck.N_MAT))
        mat[:, ck.M_KIND] = kinds
        mat[:, ck.M_TEX] = -1
        mat[:, ck.M_ZTOP] = np.select([kinds == WALL, kinds == EXHIBIT, kinds == GLASS, kinds == PLATE],
                                      [CEILING, EXHIBIT_HEIGHT, GLASS_HEIGHT, PLATE_HEIGHT])
        mat[kinds == PLATE, ck.M_R:ck.M_B + 1] = PLATE_RGB
        # static_segments lists walls, then exhibit footprints, glass cases and plates, in file order
        n_glass = sum(len(polygon_edges(g.polygon)) for g in museum.glass_cases)
        n_plate = sum(len(polygon_edges(p.polygon)) for p in museum.plates)
        n_exh = sum(len(polygon_edges(e.footprint)) for e in museum.exhibits if len(e.footprint))
        start = len(segs) - n_glass - n_plate - n_exh
        textures = []
        self.plaques: dict[str, int] = {}       # exhibit id -> segment index carrying its plaque
        for k, e in enumerate(e for e in museum.exhibits if len(e.footprint)):
            edges = polygon_edges(e.footprint)
            idx = np.arange(start, start + len(edges))
            start += len(edges)
            mat[idx, ck.M_R:ck.M_B + 1] = EXHIBIT_RGB[k % len(EXHIBIT_RGB)]
            j = idx[_front_edge(edges, e.approach[:2])]
            length = float(np.hypot(*(segs[j, 2:] - segs[j, :2])))
            width = min(0.9 * length, PLAQUE_MAX_W)
            mat[j, ck.M_TEX] = len(textures)
            mat[j, ck.M_U0], mat[j, ck.M_U1] = (length - width) / 2, (length + width) / 2
            mat[j, ck.M_Z0], mat[j, ck.M_Z1] = PLAQUE_Z
            textures.append(plaque_texture(f"{e.id}  {e.name}", width / (PLAQUE_Z[1] - PLAQUE_Z[0])))
            self.plaques[e.id] = int(j)
        self.mat = mat
        self.textures = (np.stack(textures) if textures
                         else np.zeros((1, *PLAQUE_TEX, 3), dtype=np.uint8))


def _front_edge(edges: np.ndarray, toward: tuple[float, float]) -> int:
    """The edge of a counter-clockwise polygon whose outward side faces the point best (the approach pose)."""
    ex, ey = edges[:, 2] - edges[:, 0], edges[:, 3] - edges[:, 1]
    length = np.hypot(ex, ey)
    nx, ny = ey / length, -ex / length
    mx, my = (edges[:, 0] + edges[:, 2]) / 2, (edges[:, 1] + edges[:, 3]) / 2
    vx, vy = toward[0] - mx, toward[1] - my
    d = np.hypot(vx, vy) + 1e-12
    return int(np.argmax((nx * vx + ny * vy) / d + 1e-3 * length))


def dynamic_circles(people: np.ndarray, people_radius: np.ndarray, stools: np.ndarray,
                    stool_radius: np.ndarray, robot: tuple[float, float, float] | None) -> np.ndarray:
    """Cylinders (K, 8) for visitors (legs, body, head), stools and the robot's body parts."""
    rows = []
    for i, ((x, y), r) in enumerate(zip(np.asarray(people).reshape(-1, 2), np.asarray(people_radius).reshape(-1),
                                        strict=True)):
        shirt = SHIRT_RGB[i % len(SHIRT_RGB)]
        rows += [(x, y, 0.75 * r, 0.0, 0.85, *TROUSERS_RGB), (x, y, r, 0.85, 1.45, *shirt),
                 (x, y, 0.45 * r, 1.45, 1.72, *SKIN_RGB)]
    for (x, y), r in zip(np.asarray(stools).reshape(-1, 2), np.asarray(stool_radius).reshape(-1), strict=True):
        rows.append((x, y, 0.9 * r, 0.0, 0.45, *STOOL_RGB))
    if robot is not None:
        from shared.robot import DEFAULT_ROBOT

        for scale, z0, z1, rgb in ROBOT_PARTS:
            rows.append((robot[0], robot[1], scale * DEFAULT_ROBOT.radius, z0, z1, *rgb))
    return np.array(rows, dtype=np.float64).reshape(-1, ck.N_CIRC)


class Renderer:
    """Renders views of one museum at a fixed image size (numba column casting)."""

    def __init__(self, museum: Museum, width: int = DEFAULT_WIDTH, height: int = DEFAULT_HEIGHT) -> None:
        if not (16 <= width <= 2048 and 16 <= height <= 2048):
            raise ValueError(f"image size: expected 16..2048 pixels each way, got {width} x {height}")
        self.scene = Scene(museum)
        self.width, self.height = width, height
        self._offsets: dict[float, tuple[float, np.ndarray]] = {}

    def _columns(self, fov: float) -> tuple[float, np.ndarray]:
        got = self._offsets.get(fov)
        if got is None:
            f = 0.5 * self.width / math.tan(0.5 * fov)
            got = self._offsets[fov] = (f, ck.column_angles(self.width, f))
        return got

    def render(self, view: View, circles: np.ndarray | None = None) -> np.ndarray:
        """The view as an (H, W, 3) uint8 image; `circles` from dynamic_circles (empty: nobody there)."""
        check_view(view)
        sc = self.scene
        circ = np.zeros((0, ck.N_CIRC)) if circles is None else np.ascontiguousarray(circles, dtype=np.float64)
        f, offsets = self._columns(view.fov)
        hit_t, hit_ref, n_hits = ck.column_hits(view.x, view.y, view.yaw, offsets, sc.segs, sc.kinds, circ, MAX_HITS)
        img = np.empty((self.height, self.width, 3), dtype=np.uint8)
        return ck.shade_columns(img, hit_t, hit_ref, n_hits, view.x, view.y, view.z, view.yaw, view.tilt, f,
                                offsets, sc.segs, sc.mat, circ, sc.textures, PARAMS)


def jpeg(img: np.ndarray, quality: int = 80) -> bytes:
    """An image as JPEG bytes (Pillow; fixed settings, so the same image gives the same bytes)."""
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="JPEG", quality=quality, optimize=False)
    return buf.getvalue()


class Cameras:
    """The simulator's cameras on a World: `take(names)` renders each at the world's current instant."""

    def __init__(self, world, width: int = DEFAULT_WIDTH, height: int = DEFAULT_HEIGHT) -> None:
        self.world = world
        self.museum: Museum = world.museum
        self.renderer = Renderer(self.museum, width, height)
        self.head = (0.0, 0.0)            # pan, tilt of the head; looking ahead until hw.pantilt says more

    @property
    def names(self) -> list[str]:
        return ["onboard", "scene"] + [f"scene:{c.id}" for c in self.museum.cameras]

    def view(self, name: str) -> View:
        """The view of a camera by name: onboard, scene (the scene camera that sees the robot best), scene:<id>."""
        pose = self.world.truth()["pose"]
        if name == "onboard":
            return onboard_view(pose, *self.head)
        if name == "scene":
            if not self.museum.cameras:
                raise KeyError(name)
            views = [scene_view(self.museum, c.id) for c in self.museum.cameras]
            seeing = [v for v in views if sees(v, pose[0], pose[1]) and self._clear(v, pose[0], pose[1])]
            return min(seeing, key=lambda v: math.hypot(v.x - pose[0], v.y - pose[1])) if seeing else views[0]
        if name.startswith("scene:"):
            return scene_view(self.museum, name.removeprefix("scene:"))
        raise KeyError(name)

    def _clear(self, view: View, x: float, y: float) -> bool:
        """Whether no wall stands between a camera and a floor point (segments crossing the line of sight)."""
        sc = self.renderer.scene
        w = sc.segs[sc.kinds == WALL]
        ax, ay, bx, by = view.x, view.y, x, y

        def side(px, py, qx, qy, rx, ry):
            return np.sign((qx - px) * (ry - py) - (qy - py) * (rx - px))

        s1 = side(ax, ay, bx, by, w[:, 0], w[:, 1]) * side(ax, ay, bx, by, w[:, 2], w[:, 3])
        s2 = side(w[:, 0], w[:, 1], w[:, 2], w[:, 3], ax, ay) * side(w[:, 0], w[:, 1], w[:, 2], w[:, 3], bx, by)
        return not bool(((s1 < 0) & (s2 < 0)).any())

    def circles(self, with_robot: bool) -> np.ndarray:
        """The world's visitors, stools and (for a scene camera) the robot, as cylinders."""
        circles, cls, _ = self.world.geometry()
        from sim.world import PERSON, STOOL

        people, stools = circles[cls == PERSON], circles[cls == STOOL]
        pose = self.world.truth()["pose"] if with_robot else None
        return dynamic_circles(people[:, :2], people[:, 2], stools[:, :2], stools[:, 2], pose)

    def render(self, name: str) -> tuple[np.ndarray, View]:
        """One camera's image now and its view; KeyError for an unknown camera."""
        view = self.view(name)
        return self.renderer.render(view, self.circles(with_robot=name != "onboard")), view

    def take(self, names: list[str], t: float, request_id: str, quality: int = 80) -> list[CameraFrame]:
        """One JPEG frame per camera named, every one rendered before the world moves on (one instant);
        an unknown camera or a view the renderer refuses gives a frame with `error` set and no picture."""
        frames = []
        for name in dict.fromkeys(names):
            try:
                img, view = self.render(name)
            except KeyError:
                err = f"no camera {name!r}; cameras are {self.names}"
            except ValueError as e:
                err = str(e)
            else:
                frames.append(CameraFrame(
                    t=t, id=request_id, camera=name, camera_id=view.camera,
                    jpeg=np.frombuffer(jpeg(img, quality), dtype=np.uint8), width=img.shape[1], height=img.shape[0],
                    pose=Pose(x=view.x, y=view.y, theta=view.yaw), z=view.z, tilt=view.tilt, fov=view.fov))
                continue
            frames.append(CameraFrame(t=t, id=request_id, camera=name, jpeg=np.zeros(0, np.uint8), error=err))
        return frames
