"""Museum files (sim/museums/*.toml): one loader for both the robot's side and the simulator (DESIGN §6).

The robot's modules take from a museum what the staff would hand the robot: the CAD map, exhibits,
tours and operational boundary (§4.1.2, Fig. 18). The simulator also takes what only the world knows
(stools' start positions). Every error names the file, the field and what was expected.

The file format is described field by field in sim/museums/README.md. A museum in a real building may
give its floor plan as an occupancy map instead of (or besides) walls: `floor_plan = "map.yaml"` (a ROS
map_server pair, e.g. from `rhino map-log`, path relative to the museum file). Its occupied cells are then
solids the laser sees, its unknown cells solids no sensor sees (the robot must not go where nobody has
looked), and exhibits, tours, the operational boundary and the home are drawn on it as usual.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from shared.geometry import GridSpec, normalize_angle
from shared.mapio import MapFileError, OccupancyMap, read_map
from shared.polygons import (  # noqa: F401  (re-exported: the loader's users import them from here)
    distance_to_segments,
    even_odd,
    orient,
    points_in_polygon,
    polygon_edges,
    polyline_segments,
    segment_distance,
    self_intersection,
    signed_area,
)
from shared.robot import DEFAULT_ROBOT

# Obstacle classes of `static_segments`, shared with the simulator's ray caster (sim/kernels.py).
WALL, EXHIBIT, GLASS, PLATE = 0, 1, 2, 3

MAX_VIEWPOINTS = 12            # §5: "up to 12 different viewpoints were admissible" per exhibit
POSE_CLEARANCE = DEFAULT_ROBOT.radius   # m; the robot's body must fit at every pose it is sent to
_AREA_EPS = 1e-6               # m^2; a polygon with less area is degenerate
_MITRE_LIMIT = 4.0             # corners whose mitre reaches beyond this * half thickness are bevelled

REPO_ROOT = Path(__file__).resolve().parents[1]
MUSEUMS_DIR = REPO_ROOT / "sim" / "museums"
DEFAULT_MUSEUM = "bonn"


class MuseumError(ValueError):
    """A museum file that cannot be used; the message names the file, the field and what was expected."""


@dataclass(frozen=True)
class Exhibit:
    """An exhibit: a solid, laser-visible object with an approach pose the robot explains it from."""

    id: str                          # "1".."13", "crew"
    name: str
    position: tuple[float, float]    # centre, m
    footprint: np.ndarray            # (N, 2) polygon in world coordinates, counter-clockwise; may be empty
    approach: tuple[float, float, float]   # pose the robot stops at (x, y, theta facing the exhibit)
    short_text: str
    long_text: str
    links: tuple[str, ...] = ()
    viewpoints: tuple[tuple[float, float, float], ...] = ()   # extra poses (up to 12) for web users
    web_only: bool = False           # "the crew": reachable from the web only, never part of a tour


@dataclass(frozen=True)
class Region:
    """A named polygon: glass case, metal plate, hazard area."""

    id: str
    polygon: np.ndarray              # (N, 2), counter-clockwise, closed implicitly


@dataclass(frozen=True)
class Stool:
    id: str
    position: tuple[float, float]
    radius: float = 0.2


@dataclass(frozen=True)
class CameraMount:
    id: str
    pose: tuple[float, float, float]
    height: float = 3.0
    fov: float = 1.2                 # rad, horizontal
    tilt: float = -0.35              # rad, up from the horizontal (negative: looking down)


@dataclass(frozen=True)
class Museum:
    name: str
    path: str
    walls: tuple[np.ndarray, ...]    # polylines, each (N, 2)
    wall_thickness: float
    exhibits: tuple[Exhibit, ...]
    tours: dict[str, tuple[str, ...]]
    glass_cases: tuple[Region, ...]
    plates: tuple[Region, ...]
    stools: tuple[Stool, ...]
    boundary: np.ndarray             # (N, 2) operational boundary polygon
    hazards: tuple[Region, ...]
    home: tuple[float, float, float]
    cameras: tuple[CameraMount, ...] = ()
    bounds: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)  # x_min, y_min, x_max, y_max of all
    description: str = ""
    floor_plan: OccupancyMap | None = field(default=None, repr=False, compare=False)   # a real building's map
    floor_plan_path: str = ""

    def exhibit(self, exhibit_id: str) -> Exhibit:
        for e in self.exhibits:
            if e.id == exhibit_id:
                return e
        raise KeyError(exhibit_id)

    def exhibit_ids(self) -> tuple[str, ...]:
        """Ids of every exhibit in file order, the web-only ones included."""
        return tuple(e.id for e in self.exhibits)

    def tour(self, name: str) -> tuple[Exhibit, ...]:
        """The exhibits of a tour, in the order they are visited."""
        return tuple(self.exhibit(i) for i in self.tours[name])


@dataclass(frozen=True)
class CadMap:
    """The robot's hand-made map derived from a museum file, on one grid (arrays indexed [iy, ix]).

    visible:  solid and seen by the lasers (walls, exhibits): what localization ray-traces in.
    invisible: solid but seen by no laser (glass cases, metal plates): obstacle-server material.
    outside:  beyond the operational boundary.
    """

    grid: GridSpec
    visible: np.ndarray = field(repr=False)
    invisible: np.ndarray = field(repr=False)
    outside: np.ndarray = field(repr=False)

    @property
    def solid(self) -> np.ndarray:
        return self.visible | self.invisible

    def occupancy(self) -> np.ndarray:
        """P_CAD as float32: 1 where solid, 0 elsewhere (the boundary is a separate layer)."""
        return self.solid.astype(np.float32)


def _thicken_polyline(points: np.ndarray, half: float) -> list[np.ndarray]:
    """The outline of a wall: its polyline thickened by `half` on each side, with mitred corners.

    An open polyline gives one ring (left side, end cap, right side backwards, end cap); a closed one
    (first point == last point) gives two rings, outer and inner, to be filled by the even-odd rule.
    """
    p = np.asarray(points, dtype=np.float64)
    closed = len(p) > 3 and np.allclose(p[0], p[-1])
    if closed:
        p = p[:-1]
    d = (np.roll(p, -1, axis=0) - p) if closed else (p[1:] - p[:-1])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    normals = np.column_stack([-d[:, 1], d[:, 0]])    # left of the direction of travel
    left, right = [], []
    for k in range(len(p)):
        if closed:
            n_in, n_out = normals[k - 1], normals[k]
        else:
            n_in = normals[max(k - 1, 0)]
            n_out = normals[min(k, len(normals) - 1)]
        m = n_in + n_out
        m_len = np.linalg.norm(m)
        cos_half = m_len / 2.0
        if m_len > 1e-9 and 1.0 / cos_half <= _MITRE_LIMIT:
            offset = (m / m_len) * (half / cos_half)
            left.append(p[k] + offset)
            right.append(p[k] - offset)
        else:
            # A sharp corner: bevel it rather than let the mitre shoot far out.
            left.extend([p[k] + half * n_in, p[k] + half * n_out])
            right.extend([p[k] - half * n_in, p[k] - half * n_out])
    left_a, right_a = np.array(left), np.array(right)
    if closed:
        return [left_a, right_a[::-1]]
    return [np.vstack([left_a, right_a[::-1]])]


# --------------------------------------------------------------------------------------------------
# Solids: the static shapes a museum is made of, shared by the validation, the CAD map and the rays
# --------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class _Solid:
    """One static solid: filled rings (even-odd) plus, for a wall, its centre line thickened by `half`."""

    kind: int
    label: str                                # field path, for error messages
    rings: tuple[np.ndarray, ...]
    centre: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))   # wall centre-line segments
    half: float = 0.0

    @property
    def edges(self) -> np.ndarray:
        return np.vstack([polygon_edges(r) for r in self.rings])

    def clearance(self, points: np.ndarray) -> np.ndarray:
        """Signed distance (K,) from points to the solid: negative inside."""
        edges = self.edges
        d = distance_to_segments(points, edges).min(axis=1)
        d = np.where(even_odd(points, edges), -d, d)
        if len(self.centre):
            d = np.minimum(d, distance_to_segments(points, self.centre).min(axis=1) - self.half)
        return d


def _solids(museum: Museum) -> list[_Solid]:
    """Every static solid of a museum: walls, exhibit footprints, glass cases, plates."""
    half = museum.wall_thickness / 2.0
    out = [_Solid(WALL, f"walls[{k}]", tuple(_thicken_polyline(w, half)), polyline_segments(w), half)
           for k, w in enumerate(museum.walls)]
    out += [_Solid(EXHIBIT, f"exhibits[{k}] ({e.id!r})", (e.footprint,))
            for k, e in enumerate(museum.exhibits) if len(e.footprint)]
    out += [_Solid(GLASS, f"glass_cases[{k}] ({g.id!r})", (g.polygon,))
            for k, g in enumerate(museum.glass_cases)]
    out += [_Solid(PLATE, f"plates[{k}] ({p.id!r})", (p.polygon,)) for k, p in enumerate(museum.plates)]
    return out


def solid_clearance(museum: Museum, points: np.ndarray) -> np.ndarray:
    """Distance (K,) from each point to the nearest static solid, negative inside one."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    solids = _solids(museum)
    if not solids:
        return np.full(len(pts), np.inf)
    return np.min([s.clearance(pts) for s in solids], axis=0)


def static_segments(museum: Museum) -> tuple[np.ndarray, np.ndarray]:
    """Outlines of every static solid as segments (M, 4) with int32 classes WALL/EXHIBIT/GLASS/PLATE.

    A wall contributes the outline of its thickened shape, so a beam stops at the wall's surface.
    """
    solids = _solids(museum)
    if not solids:
        return np.zeros((0, 4)), np.zeros(0, dtype=np.int32)
    segs = [s.edges for s in solids]
    kinds = [np.full(len(e), s.kind, dtype=np.int32) for s, e in zip(solids, segs, strict=True)]
    return np.vstack(segs).astype(np.float64), np.concatenate(kinds)


# --------------------------------------------------------------------------------------------------
# The CAD map (§3.2.3, §4.1.2): the museum rasterised onto the robot's grid
# --------------------------------------------------------------------------------------------------

def cad_map(museum: Museum, resolution: float = 0.15, margin: float = 0.5) -> CadMap:
    """Rasterise a museum into the hand-made CAD map of §4.1.2 (Fig. 18), conservatively.

    A cell is solid if its centre lies inside a solid or the solid's outline passes through it at all,
    so that no thin wall slips between cell centres; `outside` marks centres beyond the boundary.
    """
    if not (math.isfinite(resolution) and resolution > 0):
        raise ValueError(f"cad_map: resolution: expected a positive number of metres, got {resolution!r}")
    grid = GridSpec.covering(*museum.bounds, resolution=resolution, margin=margin)
    visible = np.zeros(grid.shape, dtype=bool)
    invisible = np.zeros(grid.shape, dtype=bool)
    for solid in _solids(museum):
        _rasterise_solid(grid, solid, visible if solid.kind in (WALL, EXHIBIT) else invisible)
    if museum.floor_plan is not None:
        _rasterise_floor_plan(grid, museum.floor_plan, visible, invisible)
    return CadMap(grid, visible, invisible, outside_boundary(grid, museum.boundary))


def outside_boundary(grid: GridSpec, boundary: np.ndarray) -> np.ndarray:
    """Cells whose centre lies beyond an operational boundary polygon (§4.1.2), as a bool grid."""
    xs, ys = grid.cell_to_world(np.arange(grid.nx), np.arange(grid.ny))
    return ~_fill_even_odd(xs, ys, polygon_edges(np.asarray(boundary, dtype=np.float64)))


def _rasterise_floor_plan(grid: GridSpec, plan: OccupancyMap, visible: np.ndarray, invisible: np.ndarray) -> None:
    """Occupied cells of a floor plan into `visible` (every cell that holds an occupied cell's centre, or whose
    centre lies in one: no thin wall slips through at any resolution), unknown ones into `invisible` (by the
    cell's centre only, so that the few cells no beam happened to cross do not fill the floor)."""
    pg = plan.grid
    occupied, unknown = plan.occupied, plan.unknown
    iy, ix = np.nonzero(occupied)
    if len(ix):
        cx, cy = pg.cell_to_world(ix, iy)
        gx, gy = grid.world_to_cell(np.asarray(cx), np.asarray(cy))
        keep = grid.contains_cell(gx, gy)
        visible[gy[keep], gx[keep]] = True
    xs, ys = grid.cell_centers()
    px, py = pg.world_to_cell(xs, ys)
    inside = pg.contains_cell(px, py)
    qx, qy = np.where(inside, px, 0), np.where(inside, py, 0)
    visible |= inside & occupied[qy, qx]
    invisible |= ~inside | (unknown[qy, qx] & inside)


def _rasterise_solid(grid: GridSpec, solid: _Solid, out: np.ndarray) -> None:
    """Mark one solid's cells in `out`: centres inside, centres within reach of a wall, outline cells."""
    edges = solid.edges
    xy = edges.reshape(-1, 2)
    (x_lo, y_lo), (x_hi, y_hi) = xy.min(axis=0), xy.max(axis=0)
    ix0, iy0, ix1, iy1 = _window(grid, x_lo, y_lo, x_hi, y_hi)
    if ix0 < ix1 and iy0 < iy1:
        xs, ys = grid.cell_to_world(np.arange(ix0, ix1), np.arange(iy0, iy1))
        out[iy0:iy1, ix0:ix1] |= _fill_even_odd(xs, ys, edges)
    for seg in solid.centre:
        _mark_near_segment(grid, seg, solid.half, out)
    ix, iy = _supercover(grid, edges)
    keep = grid.contains_cell(ix, iy)
    out[iy[keep], ix[keep]] = True


def _window(grid: GridSpec, x_lo: float, y_lo: float, x_hi: float, y_hi: float) -> tuple[int, int, int, int]:
    """Index ranges [ix0, ix1) x [iy0, iy1) of the cells that intersect a box, clipped to the grid."""
    ix0, iy0 = grid.world_to_cell(x_lo, y_lo)
    ix1, iy1 = grid.world_to_cell(x_hi, y_hi)
    return max(ix0, 0), max(iy0, 0), min(ix1 + 1, grid.nx), min(iy1 + 1, grid.ny)


def _mark_near_segment(grid: GridSpec, seg: np.ndarray, half: float, out: np.ndarray) -> None:
    """Mark cells whose centre lies within `half` of a segment (the thick wall of §4.1.2's CAD map)."""
    x0, y0, x1, y1 = (float(v) for v in seg)
    ix0, iy0, ix1, iy1 = _window(grid, min(x0, x1) - half, min(y0, y1) - half, max(x0, x1) + half,
                                 max(y0, y1) + half)
    if ix0 >= ix1 or iy0 >= iy1:
        return
    xs, ys = grid.cell_to_world(np.arange(ix0, ix1), np.arange(iy0, iy1))
    out[iy0:iy1, ix0:ix1] |= segment_distance(xs[None, :], ys[:, None], x0, y0, x1, y1) <= half


def _fill_even_odd(xs: np.ndarray, ys: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Crossing-number rule over a lattice of cell centres (len(ys), len(xs)), one row strip per edge.

    For every edge, each row whose centre line it straddles gets one crossing at x_cross; a centre is
    inside if an odd number of crossings lie to its right. Counting crossings per (row, column) and a
    cumulative sum from the right does this for all centres at once.
    """
    nx, ny = len(xs), len(ys)
    counts = np.zeros((ny, nx + 1), dtype=np.int32)
    rows_all, cols_all = [], []
    for x0, y0, x1, y1 in edges:
        if y0 == y1:
            continue
        r0 = int(np.searchsorted(ys, min(y0, y1), side="left"))    # first row with y >= y_min
        r1 = int(np.searchsorted(ys, max(y0, y1), side="left"))    # rows with y < y_max
        if r0 >= r1:
            continue
        yy = ys[r0:r1]
        x_cross = x0 + (yy - y0) * (x1 - x0) / (y1 - y0)
        rows_all.append(np.arange(r0, r1))
        cols_all.append(np.searchsorted(xs, x_cross, side="left"))  # centres with x < x_cross: [0, col)
    if rows_all:
        rows, cols = np.concatenate(rows_all), np.concatenate(cols_all)
        np.add.at(counts, (rows, cols), 1)
    # crossings right of centre j = sum over columns > j of counts
    right = np.cumsum(counts[:, ::-1], axis=1)[:, ::-1]
    return (right[:, 1:] % 2) == 1


def _supercover(grid: GridSpec, segments: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every cell (ix, iy) that a set of segments passes through, as a 4-connected chain per segment.

    The segment is cut where it crosses grid lines; the midpoint of each piece lies in one traversed
    cell. Where two consecutive cells are only diagonal neighbours (the segment runs through a cell
    corner) the cell beside them is added as well, so that no 4-connected path slips through.
    """
    res, ox, oy = grid.resolution, grid.origin_x, grid.origin_y
    all_ix, all_iy = [], []
    for x0, y0, x1, y1 in segments:
        ts = [np.array([0.0, 1.0])]
        for a, b, o in ((x0, x1, ox), (y0, y1, oy)):
            if a != b:
                k_lo, k_hi = sorted(((a - o) / res, (b - o) / res))
                lines = np.arange(math.ceil(k_lo), math.floor(k_hi) + 1) * res + o
                ts.append((lines - a) / (b - a))
        t = np.unique(np.clip(np.concatenate(ts), 0.0, 1.0))
        mids = np.concatenate([[0.0], (t[:-1] + t[1:]) / 2.0, [1.0]])
        ix, iy = grid.world_to_cell(x0 + mids * (x1 - x0), y0 + mids * (y1 - y0))
        diag = (ix[1:] != ix[:-1]) & (iy[1:] != iy[:-1])
        all_ix += [ix, ix[1:][diag]]
        all_iy += [iy, iy[:-1][diag]]
    if not all_ix:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    return np.concatenate(all_ix), np.concatenate(all_iy)


# --------------------------------------------------------------------------------------------------
# Loading: TOML -> validated dataclasses
# --------------------------------------------------------------------------------------------------

def museum_path(name_or_path: str | Path) -> Path:
    """A museum's file: a bare name ("bonn", "carnegie") means sim/museums/<name>.toml, else a path."""
    p = Path(name_or_path)
    if p.suffix == "" and len(p.parts) == 1:
        candidate = MUSEUMS_DIR / f"{p}.toml"
        if candidate.is_file():
            return candidate
        known = ", ".join(sorted(f.stem for f in MUSEUMS_DIR.glob("*.toml")))
        raise MuseumError(f"{p}: museum: expected one of {known} or a path to a .toml file, got {str(p)!r}")
    return p


def load_default_museum() -> Museum:
    """The default museum: the Deutsches Museum Bonn hall of the 1997 deployment (§1, Fig. 18)."""
    return load_museum(museum_path(DEFAULT_MUSEUM))


def load_museum(path: str | Path) -> Museum:
    """Read, validate and convert one museum file; any problem raises MuseumError naming the field."""
    p = Path(path)
    r = _Reader(p.name)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        reason = exc.strerror or str(exc)
        raise MuseumError(f"{p.name}: file: expected a readable museum file, got {reason}") from None
    except UnicodeDecodeError:
        raise MuseumError(f"{p.name}: file: expected UTF-8 text, got undecodable bytes") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        msg = str(exc)
        m = re.search(r"\(at line (\d+), column (\d+)\)", msg)
        where = f"line {m.group(1)}, column {m.group(2)}" if m else "end of file"
        msg = re.sub(r"\s*\(at [^)]*\)\s*$", "", msg)
        raise MuseumError(f"{p.name}: {where}: expected valid TOML, got a syntax error: {msg}") from None
    museum = _parse_museum(r, data, str(p.resolve()))
    _check_museum(r, museum)
    return museum


class _Reader:
    """Field-by-field checks that raise MuseumError as `file: path: expected X, got Y`."""

    def __init__(self, file: str) -> None:
        self.file = file

    def fail(self, path: str, expected: str, got: str) -> NoReturn:
        raise MuseumError(f"{self.file}: {path}: expected {expected}, got {got}")

    def table(self, value: Any, path: str, fields: dict[str, tuple[bool, str]]) -> dict[str, Any]:
        """A table with the given fields (name -> (required, what it holds)); unknown keys are errors."""
        where = path or "top level"
        if not isinstance(value, dict):
            self.fail(where, "a table", _show(value))
        for key in value:
            if key not in fields:
                self.fail(_join(path, key), f"one of the keys {', '.join(fields)}", f"unknown key {key!r}")
        for key, (required, what) in fields.items():
            if required and key not in value:
                self.fail(_join(path, key), what, "nothing (the field is missing)")
        return value

    def items(self, value: Any, path: str, what: str) -> list[Any]:
        if not isinstance(value, list):
            self.fail(path, f"an array of {what}", _show(value))
        return value

    def string(self, value: Any, path: str) -> str:
        if not isinstance(value, str) or not value.strip():
            self.fail(path, "a non-empty string", _show(value))
        return value.strip()

    def boolean(self, value: Any, path: str) -> bool:
        if not isinstance(value, bool):
            self.fail(path, "true or false", _show(value))
        return value

    def number(self, value: Any, path: str, what: str = "a number", ok: Callable[[float], bool] | None = None
               ) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            self.fail(path, what, _show(value))
        if not math.isfinite(value):
            finite = "a finite number" if what == "a number" else f"a finite number: {what}"
            self.fail(path, finite, _show(value))
        if ok is not None and not ok(float(value)):
            self.fail(path, what, _show(value))
        return float(value)

    def numbers(self, value: Any, path: str, n: int, what: str) -> tuple[float, ...]:
        if not isinstance(value, list) or len(value) != n:
            self.fail(path, f"{what} ({n} numbers)", _show(value))
        return tuple(self.number(v, f"{path}[{i}]") for i, v in enumerate(value))

    def point(self, value: Any, path: str) -> tuple[float, float]:
        x, y = self.numbers(value, path, 2, "[x, y]")
        return (x, y)

    def pose(self, value: Any, path: str) -> tuple[float, float, float]:
        x, y, theta = self.numbers(value, path, 3, "[x, y, theta]")
        return (x, y, float(normalize_angle(theta)))

    def points(self, value: Any, path: str, minimum: int, what: str) -> np.ndarray:
        if not isinstance(value, list) or len(value) < minimum:
            n = f"{len(value)} point{'s' * (len(value) != 1)}" if isinstance(value, list) else _show(value)
            self.fail(path, f"{what} of at least {minimum} [x, y] points", n)
        pts = np.array([self.point(v, f"{path}[{i}]") for i, v in enumerate(value)], dtype=np.float64)
        step = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        if np.any(step == 0.0):
            i = int(np.flatnonzero(step == 0.0)[0]) + 1
            self.fail(f"{path}[{i}]", "a point distinct from the one before", _show(value[i]))
        return pts

    def polygon(self, value: Any, path: str) -> np.ndarray:
        """A simple polygon with area, as points or as a rectangle/regular polygon table; made CCW."""
        if isinstance(value, dict):
            pts = self._shape(value, path)
        else:
            pts = self.points(value, path, 3, "a polygon")
            if len(pts) > 3 and np.array_equal(pts[0], pts[-1]):
                pts = pts[:-1]     # a closing vertex repeated; polygons close implicitly
        crossing = self_intersection(pts)
        if crossing is not None:
            i, j = crossing
            self.fail(path, "a simple polygon (edges meet only at shared corners)",
                      f"edge {i} -> {(i + 1) % len(pts)} meeting edge {j} -> {(j + 1) % len(pts)}")
        area = signed_area(pts)
        if abs(area) < _AREA_EPS:
            self.fail(path, "a polygon with non-zero area", f"area {abs(area):.3g} m^2")
        return pts if area > 0 else pts[::-1].copy()

    def _shape(self, value: dict, path: str) -> np.ndarray:
        """{center, size, angle} (a rectangle) or {center, radius, sides, angle} (a regular polygon)."""
        if "size" in value:
            t = self.table(value, path, {"center": (True, "[x, y]"), "size": (True, "[width, height]"),
                                         "angle": (False, "an angle in radians")})
            w, h = self.numbers(t["size"], f"{path}.size", 2, "[width, height] in metres")
            for i, v in enumerate((w, h)):
                if v <= 0:
                    self.fail(f"{path}.size[{i}]", "a positive length in metres", _show(v))
            corners = np.array([[-w, -h], [w, -h], [w, h], [-w, h]]) / 2.0
        elif "radius" in value:
            t = self.table(value, path, {"center": (True, "[x, y]"), "radius": (True, "a radius in metres"),
                                         "sides": (False, "an integer >= 3"),
                                         "angle": (False, "an angle in radians")})
            rad = self.number(t["radius"], f"{path}.radius", "a positive radius in metres", lambda v: v > 0)
            sides = t.get("sides", 12)
            if isinstance(sides, bool) or not isinstance(sides, int) or not 3 <= sides <= 64:
                self.fail(f"{path}.sides", "an integer from 3 to 64", _show(sides))
            a = 2.0 * np.pi * np.arange(sides) / sides
            corners = rad * np.column_stack([np.cos(a), np.sin(a)])
        else:
            self.fail(path, "a list of [x, y] points, {center, size[, angle]} or "
                      "{center, radius[, sides, angle]}", _show(value))
        cx, cy = self.point(t["center"], f"{path}.center")
        ang = self.number(t.get("angle", 0.0), f"{path}.angle", "an angle in radians")
        c, s = math.cos(ang), math.sin(ang)
        return np.column_stack([cx + c * corners[:, 0] - s * corners[:, 1],
                                cy + s * corners[:, 0] + c * corners[:, 1]])


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _show(value: Any) -> str:
    """A short rendering of a found value for error messages."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, dict):
        keys = ", ".join(map(str, value))
        return f"a table {{{keys}}}" if keys else "an empty table"
    if isinstance(value, str):
        text = repr(value)
        return "an empty string" if not value.strip() else (text if len(text) <= 60 else text[:57] + "...'")
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


_TOP = {
    "name": (True, "the museum's name (a string)"),
    "description": (False, "a string"),
    "wall_thickness": (False, "the walls' thickness in metres (a positive number; required without a floor_plan)"),
    "home": (True, "[x, y, theta] (3 numbers)"),
    "boundary": (True, "the operational boundary polygon (a list of [x, y] points)"),
    "walls": (False, "an array of wall tables [[walls]] (required without a floor_plan)"),
    "floor_plan": (False, "a map_server YAML file (path relative to the museum file)"),
    "exhibits": (True, "an array of exhibit tables [[exhibits]]"),
    "tours": (False, "a table of tours: name = [exhibit ids]"),
    "glass_cases": (False, "an array of region tables [[glass_cases]]"),
    "plates": (False, "an array of region tables [[plates]]"),
    "stools": (False, "an array of stool tables [[stools]]"),
    "hazards": (False, "an array of region tables [[hazards]]"),
    "cameras": (False, "an array of camera tables [[cameras]]"),
}
_WALL = {"id": (False, "a string"), "points": (True, "a polyline of at least 2 [x, y] points"),
         "closed": (False, "true or false")}
_EXHIBIT = {
    "id": (True, "a string"),
    "name": (True, "a string"),
    "position": (False, "[x, y] (2 numbers)"),
    "footprint": (False, "a polygon"),
    "approach": (True, "[x, y, theta] (3 numbers)"),
    "short_text": (True, "a string"),
    "long_text": (True, "a string"),
    "links": (False, "an array of strings"),
    "viewpoints": (False, "an array of [x, y, theta] poses"),
    "web_only": (False, "true or false"),
}
_REGION = {"id": (True, "a string"), "polygon": (True, "a polygon (a list of [x, y] points)")}
_STOOL = {"id": (True, "a string"), "position": (True, "[x, y] (2 numbers)"),
          "radius": (False, "a radius in metres")}
_CAMERA = {"id": (True, "a string"), "pose": (True, "[x, y, theta] (3 numbers)"),
           "height": (False, "a height in metres"), "fov": (False, "a horizontal field of view in radians"),
           "tilt": (False, "an angle in radians up from the horizontal")}


def _parse_museum(r: _Reader, data: dict, path: str) -> Museum:
    """Convert the parsed TOML into dataclasses, checking every field on its own."""
    top = r.table(data, "", _TOP)
    if "wall_thickness" not in top and "floor_plan" not in top:
        r.fail("wall_thickness", "the walls' thickness in metres (a positive number)", "nothing (the field is missing)")
    thickness = r.number(top.get("wall_thickness", 0.2), "wall_thickness", "a thickness in metres, 0 < t <= 2",
                         lambda v: 0 < v <= 2)
    plan, plan_path = _parse_floor_plan(r, top, path)
    if "walls" not in top and plan is None:
        r.fail("walls", "an array of wall tables [[walls]] (or a floor_plan)", "nothing (the field is missing)")
    walls = tuple(_parse_wall(r, w, f"walls[{k}]")
                  for k, w in enumerate(r.items(top.get("walls", []), "walls", "walls")))
    if not walls and plan is None:
        r.fail("walls", "at least one wall (or a floor_plan)", "an empty array")
    exhibits = tuple(_parse_exhibit(r, e, f"exhibits[{k}]")
                     for k, e in enumerate(r.items(top["exhibits"], "exhibits", "exhibits")))
    regions = {key: tuple(_parse_region(r, g, f"{key}[{k}]")
                          for k, g in enumerate(r.items(top.get(key, []), key, "regions")))
               for key in ("glass_cases", "plates", "hazards")}
    stools = tuple(_parse_stool(r, s, f"stools[{k}]")
                   for k, s in enumerate(r.items(top.get("stools", []), "stools", "stools")))
    cameras = tuple(_parse_camera(r, c, f"cameras[{k}]")
                    for k, c in enumerate(r.items(top.get("cameras", []), "cameras", "cameras")))
    tours = _parse_tours(r, top.get("tours", {}))
    boundary = r.polygon(top["boundary"], "boundary")
    home = r.pose(top["home"], "home")
    description = r.string(top["description"], "description") if "description" in top else ""
    museum = Museum(
        name=r.string(top["name"], "name"), path=path, walls=tuple(w for w, _ in walls),
        wall_thickness=thickness, exhibits=exhibits, tours=tours, glass_cases=regions["glass_cases"],
        plates=regions["plates"], stools=stools, boundary=boundary, hazards=regions["hazards"], home=home,
        cameras=cameras, description=description, floor_plan=plan, floor_plan_path=plan_path,
    )
    _check_unique(r, "walls", [wid for _, wid in walls])
    return replace(museum, bounds=_bounds(museum))


def _parse_floor_plan(r: _Reader, top: dict, museum_file: str) -> tuple[OccupancyMap | None, str]:
    """The floor plan named by `floor_plan`, read (relative paths from the museum file's folder)."""
    if "floor_plan" not in top:
        return None, ""
    name = r.string(top["floor_plan"], "floor_plan")
    p = Path(name)
    if not p.is_absolute():
        p = Path(museum_file).parent / p
    try:
        plan = read_map(p)
    except (MapFileError, OSError) as exc:
        r.fail("floor_plan", "a readable map_server YAML + PGM pair", str(exc))
    if not plan.occupied.any():
        r.fail("floor_plan", "a map with occupied cells (walls)", f"{p.name} with none")
    return plan, str(p.resolve())


def _parse_wall(r: _Reader, value: Any, path: str) -> tuple[np.ndarray, str | None]:
    t = r.table(value, path, _WALL)
    pts = r.points(t["points"], f"{path}.points", 2, "a polyline")
    closed = r.boolean(t.get("closed", False), f"{path}.closed")
    if closed:
        if len(pts) < 3:
            r.fail(f"{path}.points", "at least 3 points for a closed wall", f"{len(pts)} points")
        if np.array_equal(pts[0], pts[-1]):
            pts = pts[:-1]
        pts = np.vstack([pts, pts[:1]])
    wid = r.string(t["id"], f"{path}.id") if "id" in t else None
    return pts, wid


def _parse_exhibit(r: _Reader, value: Any, path: str) -> Exhibit:
    t = r.table(value, path, _EXHIBIT)
    footprint = r.polygon(t["footprint"], f"{path}.footprint") if "footprint" in t else np.zeros((0, 2))
    if "position" in t:
        position = r.point(t["position"], f"{path}.position")
    elif len(footprint):
        position = _centroid(footprint)
    else:
        r.fail(f"{path}.position", "[x, y] (required when the exhibit has no footprint)",
               "nothing (the field is missing)")
    links = tuple(r.string(s, f"{path}.links[{i}]")
                  for i, s in enumerate(r.items(t.get("links", []), f"{path}.links", "strings")))
    views = r.items(t.get("viewpoints", []), f"{path}.viewpoints", "[x, y, theta] poses")
    if len(views) > MAX_VIEWPOINTS:
        r.fail(f"{path}.viewpoints", f"at most {MAX_VIEWPOINTS} viewpoints", f"{len(views)}")
    return Exhibit(
        id=r.string(t["id"], f"{path}.id"), name=r.string(t["name"], f"{path}.name"), position=position,
        footprint=footprint, approach=r.pose(t["approach"], f"{path}.approach"),
        short_text=r.string(t["short_text"], f"{path}.short_text"),
        long_text=r.string(t["long_text"], f"{path}.long_text"), links=links,
        viewpoints=tuple(r.pose(v, f"{path}.viewpoints[{i}]") for i, v in enumerate(views)),
        web_only=r.boolean(t.get("web_only", False), f"{path}.web_only"),
    )


def _parse_region(r: _Reader, value: Any, path: str) -> Region:
    t = r.table(value, path, _REGION)
    return Region(id=r.string(t["id"], f"{path}.id"), polygon=r.polygon(t["polygon"], f"{path}.polygon"))


def _parse_stool(r: _Reader, value: Any, path: str) -> Stool:
    t = r.table(value, path, _STOOL)
    radius = r.number(t.get("radius", 0.2), f"{path}.radius", "a radius in metres, 0 < r <= 1",
                      lambda v: 0 < v <= 1)
    return Stool(id=r.string(t["id"], f"{path}.id"), position=r.point(t["position"], f"{path}.position"),
                 radius=radius)


def _parse_camera(r: _Reader, value: Any, path: str) -> CameraMount:
    t = r.table(value, path, _CAMERA)
    return CameraMount(
        id=r.string(t["id"], f"{path}.id"), pose=r.pose(t["pose"], f"{path}.pose"),
        height=r.number(t.get("height", 3.0), f"{path}.height", "a height in metres, > 0", lambda v: v > 0),
        fov=r.number(t.get("fov", 1.2), f"{path}.fov", "a field of view in radians, 0 < fov < pi",
                     lambda v: 0 < v < math.pi),
        tilt=r.number(t.get("tilt", -0.35), f"{path}.tilt", "a tilt in radians, -1.2 <= tilt <= 1.2",
                      lambda v: -1.2 <= v <= 1.2),
    )


def _parse_tours(r: _Reader, value: Any) -> dict[str, tuple[str, ...]]:
    if not isinstance(value, dict):
        r.fail("tours", "a table of tours: name = [exhibit ids]", _show(value))
    tours = {}
    for name, ids in value.items():
        items = r.items(ids, f"tours.{name}", "exhibit ids")
        if not items:
            r.fail(f"tours.{name}", "at least one exhibit id", "an empty array")
        tours[name] = tuple(r.string(x, f"tours.{name}[{i}]") for i, x in enumerate(items))
    return tours


def _centroid(polygon: np.ndarray) -> tuple[float, float]:
    """Area centroid of a polygon."""
    x, y = polygon[:, 0], polygon[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    a = cross.sum() / 2.0
    return (float(((x + xn) * cross).sum() / (6 * a)), float(((y + yn) * cross).sum() / (6 * a)))


def _bounds(m: Museum) -> tuple[float, float, float, float]:
    """The box around everything in the museum, walls widened by their half thickness."""
    half = m.wall_thickness / 2.0
    pts = [m.boundary, np.array([m.home[:2]])]
    if m.walls:
        pts += [np.vstack(m.walls) + [[-half, -half]], np.vstack(m.walls) + [[half, half]]]
    if m.floor_plan is not None:
        x0, x1, y0, y1 = m.floor_plan.grid.extent
        pts.append(np.array([[x0, y0], [x1, y1]]))
    for e in m.exhibits:
        pts += [e.footprint, np.array([e.position, e.approach[:2]]), np.array([v[:2] for v in e.viewpoints])]
    pts += [g.polygon for g in (*m.glass_cases, *m.plates, *m.hazards)]
    pts += [np.array([s.position]) + [[-s.radius, -s.radius], [s.radius, s.radius]] for s in m.stools]
    pts += [np.array([c.pose[:2]]) for c in m.cameras]
    allp = np.vstack([p.reshape(-1, 2) for p in pts if np.size(p)])
    (x0, y0), (x1, y1) = allp.min(axis=0), allp.max(axis=0)
    return (float(x0), float(y0), float(x1), float(y1))


# --------------------------------------------------------------------------------------------------
# Checks across fields: ids, tours, poses against solids and boundary, hazards beyond the boundary
# --------------------------------------------------------------------------------------------------

def _check_museum(r: _Reader, m: Museum) -> None:
    for key, items in (("exhibits", m.exhibits), ("glass_cases", m.glass_cases), ("plates", m.plates),
                       ("hazards", m.hazards), ("stools", m.stools), ("cameras", m.cameras)):
        _check_unique(r, key, [x.id for x in items])
    _check_tours(r, m)
    solids = _solids(m)
    poses = [(f"exhibits[{k}].approach", e.approach) for k, e in enumerate(m.exhibits)]
    poses += [(f"exhibits[{k}].viewpoints[{i}]", v) for k, e in enumerate(m.exhibits)
              for i, v in enumerate(e.viewpoints)]
    poses += [("home", m.home)]
    _check_poses(r, m, solids, poses)
    if m.floor_plan is not None:
        _check_floor_plan_poses(r, m.floor_plan, poses)
    if m.stools:
        xy = np.array([s.position for s in m.stools])
        clearance, nearest = _nearest_solids(solids, xy)
        for k, s in enumerate(m.stools):
            if clearance[k] < s.radius:
                r.fail(f"stools[{k}].position",
                       f"a stool clear of every solid (its radius is {s.radius:g} m)",
                       f"({xy[k, 0]:.2f}, {xy[k, 1]:.2f}), {max(clearance[k], 0.0):.2f} m from {nearest[k]}")
    for k, h in enumerate(m.hazards):
        if _overlaps(h.polygon, m.boundary):
            r.fail(f"hazards[{k}].polygon", "a hazard area outside the operational boundary",
                   "a polygon that reaches into the boundary")


def _check_unique(r: _Reader, key: str, ids: list[str | None]) -> None:
    seen: dict[str, int] = {}
    for k, i in enumerate(ids):
        if i is None:
            continue
        if i in seen:
            r.fail(f"{key}[{k}].id", f"an id not used before in {key}", f"{i!r} (also {key}[{seen[i]}].id)")
        seen[i] = k


def _check_tours(r: _Reader, m: Museum) -> None:
    by_id = {e.id: e for e in m.exhibits}
    tour_ids = ", ".join(e.id for e in m.exhibits if not e.web_only)
    for name, ids in m.tours.items():
        for i, x in enumerate(ids):
            where = f"tours.{name}[{i}]"
            if x not in by_id:
                r.fail(where, f"the id of an exhibit ({tour_ids})", f"{x!r}, which is no exhibit")
            if by_id[x].web_only:
                r.fail(where, "an exhibit that tours may visit (not web_only)", f"{x!r}, which is web_only")
            if x in ids[:i]:
                r.fail(where, "each exhibit at most once per tour", f"{x!r} again")


def _nearest_solids(solids: list[_Solid], xy: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """For each point: the clearance to the nearest solid (negative inside) and that solid's label."""
    if not solids:
        return np.full(len(xy), np.inf), [""] * len(xy)
    per_solid = np.array([s.clearance(xy) for s in solids])      # (n_solids, n_points)
    nearest = per_solid.argmin(axis=0)
    return per_solid.min(axis=0), [solids[i].label for i in nearest]


def _check_poses(r: _Reader, m: Museum, solids: list[_Solid], poses: list[tuple[str, tuple]]) -> None:
    """Poses the robot is sent to: inside the boundary and clear of every solid by the robot's radius."""
    xy = np.array([p[:2] for _, p in poses], dtype=np.float64)
    inside = points_in_polygon(xy, m.boundary)
    edge = distance_to_segments(xy, polygon_edges(m.boundary)).min(axis=1)
    clearance, nearest = _nearest_solids(solids, xy)
    need = POSE_CLEARANCE
    for k, (path, _) in enumerate(poses):
        at = f"({xy[k, 0]:.2f}, {xy[k, 1]:.2f})"
        if not inside[k]:
            r.fail(path, "a pose inside the operational boundary", f"{at}, which lies outside it")
        if edge[k] < need:
            r.fail(path, f"a pose at least {need:g} m inside the operational boundary",
                   f"{at}, {edge[k]:.2f} m from its edge")
        if clearance[k] < 0:
            r.fail(path, f"a pose at least {need:g} m from every solid",
                   f"{at}, which lies inside {nearest[k]}")
        if clearance[k] < need:
            r.fail(path, f"a pose at least {need:g} m from every solid",
                   f"{at}, only {clearance[k]:.2f} m from {nearest[k]}")


def _check_floor_plan_poses(r: _Reader, plan: OccupancyMap, poses: list[tuple[str, tuple]]) -> None:
    """Poses the robot is sent to: on the floor plan's known free floor, POSE_CLEARANCE from its walls."""
    g = plan.grid
    occ_y, occ_x = np.nonzero(plan.occupied)
    wx, wy = g.cell_to_world(occ_x, occ_y)
    walls = np.column_stack([np.atleast_1d(wx), np.atleast_1d(wy)])
    for path, pose in poses:
        x, y = pose[0], pose[1]
        at = f"({x:.2f}, {y:.2f})"
        ix, iy = g.world_to_cell(x, y)
        if not g.contains_cell(ix, iy) or not plan.free[iy, ix]:
            what = "an occupied" if g.contains_cell(ix, iy) and plan.occupied[iy, ix] else "an unknown"
            r.fail(path, "a pose on the floor plan's known free floor", f"{at}, {what} cell")
        d = float(np.min(np.hypot(walls[:, 0] - x, walls[:, 1] - y))) - 0.5 * g.resolution
        if d < POSE_CLEARANCE:
            r.fail(path, f"a pose at least {POSE_CLEARANCE:g} m from the floor plan's walls",
                   f"{at}, {max(d, 0.0):.2f} m from an occupied cell")


def _overlaps(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two polygons share interior area (touching along edges or corners does not count)."""
    def strictly_inside(pts: np.ndarray, poly: np.ndarray) -> np.ndarray:
        near_edge = distance_to_segments(pts, polygon_edges(poly)).min(axis=1) <= 1e-6
        return points_in_polygon(pts, poly) & ~near_edge

    if strictly_inside(a, b).any() or strictly_inside(b, a).any():
        return True
    ea, eb = polygon_edges(a), polygon_edges(b)
    i, j = np.meshgrid(np.arange(len(ea)), np.arange(len(eb)), indexing="ij")
    p1, p2, q1, q2 = ea[i.ravel(), 0:2], ea[i.ravel(), 2:4], eb[j.ravel(), 0:2], eb[j.ravel(), 2:4]
    if ((orient(p1, p2, q1) * orient(p1, p2, q2) < 0)
            & (orient(q1, q2, p1) * orient(q1, q2, p2) < 0)).any():
        return True
    # Same outline or edges lying on each other: probe a lattice of a's interior.
    (x0, y0), (x1, y1) = a.min(axis=0), a.max(axis=0)
    gx, gy = np.meshgrid(np.linspace(x0, x1, 41)[1:-1], np.linspace(y0, y1, 41)[1:-1])
    probe = np.column_stack([gx.ravel(), gy.ravel()])
    probe = probe[strictly_inside(probe, a)]
    return bool(len(probe)) and bool(strictly_inside(probe, b).any())


# --------------------------------------------------------------------------------------------------
# GET /world
# --------------------------------------------------------------------------------------------------

def museum_to_json(museum: Museum) -> dict[str, Any]:
    """The whole museum as plain JSON types (lists, not arrays), for GET /world and the web map (§5)."""
    def poly(a: np.ndarray) -> list[list[float]]:
        return np.asarray(a, dtype=np.float64).tolist()

    def region(g: Region) -> dict[str, Any]:
        return {"id": g.id, "polygon": poly(g.polygon)}

    return {
        "name": museum.name,
        "description": museum.description,
        "file": Path(museum.path).name,
        "wall_thickness": museum.wall_thickness,
        "walls": [poly(w) for w in museum.walls],
        "exhibits": [
            {"id": e.id, "name": e.name, "position": list(e.position), "footprint": poly(e.footprint),
             "approach": list(e.approach), "short_text": e.short_text, "long_text": e.long_text,
             "links": list(e.links), "viewpoints": [list(v) for v in e.viewpoints], "web_only": e.web_only}
            for e in museum.exhibits
        ],
        "tours": {name: list(ids) for name, ids in museum.tours.items()},
        "glass_cases": [region(g) for g in museum.glass_cases],
        "plates": [region(p) for p in museum.plates],
        "hazards": [region(h) for h in museum.hazards],
        "stools": [{"id": s.id, "position": list(s.position), "radius": s.radius} for s in museum.stools],
        "boundary": poly(museum.boundary),
        "home": list(museum.home),
        "cameras": [{"id": c.id, "pose": list(c.pose), "height": c.height, "fov": c.fov,
                     "tilt": c.tilt}
                    for c in museum.cameras],
        "bounds": list(museum.bounds),
        "floor_plan": Path(museum.floor_plan_path).name if museum.floor_plan_path else None,
    }
