"""Loading a museum file: TOML -> validated dataclasses (DESIGN §6); the format is sim/museums/README.md."""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from shared.mapio import MapFileError, OccupancyMap, read_map
from shared.museum.reader import Reader, show
from shared.museum.schema import (
    DEFAULT_MUSEUM,
    MAX_VIEWPOINTS,
    MUSEUMS_DIR,
    CameraMount,
    Exhibit,
    Museum,
    MuseumError,
    Region,
    Stool,
)
from shared.museum.validate import load_problems, unique_problems
from shared.museum.walls import box_corners, cut_openings, project, strands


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
    museum = parse_museum(path)
    for problem in load_problems(museum):
        if problem.severity == "error":
            raise MuseumError(problem.message(Path(path).name))
    return museum


def parse_museum(path: str | Path) -> Museum:
    """Read and convert one museum file, every field checked on its own (MuseumError on the first bad one),
    but not the rules across fields (see validate.load_problems and checks.check_museum)."""
    p = Path(path)
    r = Reader(p.name)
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
    return _parse_museum(r, data, str(p.resolve()))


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
    "boxes": (False, "an array of box tables [[boxes]]"),
}
_WALL = {"id": (False, "a string"), "points": (False, "a polyline of at least 2 [x, y] points"),
         "shape": (False, "a polygon: {center, size[, angle]} or {center, radius[, sides, angle]}"),
         "closed": (False, "true or false"), "openings": (False, "an array of {at, width} tables"),
         "thickness": (False, "the wall's own thickness in metres (>= wall_thickness)")}
_OPENING = {"at": (True, "the opening's centre: a distance along the wall (m) or a point [x, y] on it"),
            "width": (True, "the opening's clear width in metres"), "id": (False, "a string")}
_BOX = {"id": (True, "a string"), "center": (True, "[x, y] (2 numbers)"), "size": (True, "[width, depth] in metres"),
        "angle": (False, "an angle in radians"), "kind": (False, "plinth, glass_case or plate")}
BOX_KINDS = ("plinth", "glass_case", "plate")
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


def _parse_museum(r: Reader, data: dict, path: str) -> Museum:
    """Convert the parsed TOML into dataclasses, checking every field on its own."""
    top = r.table(data, "", _TOP)
    if "wall_thickness" not in top and "floor_plan" not in top:
        r.fail("wall_thickness", "the walls' thickness in metres (a positive number)", "nothing (the field is missing)")
    thickness = r.number(top.get("wall_thickness", 0.2), "wall_thickness", "a thickness in metres, 0 < t <= 2",
                         lambda v: 0 < v <= 2)
    plan, plan_path = _parse_floor_plan(r, top, path)
    if "walls" not in top and plan is None:
        r.fail("walls", "an array of wall tables [[walls]] (or a floor_plan)", "nothing (the field is missing)")
    wall_tables = r.items(top.get("walls", []), "walls", "walls")
    if not wall_tables and plan is None:
        r.fail("walls", "at least one wall (or a floor_plan)", "an empty array")
    walls: list[tuple[np.ndarray, str]] = []
    wall_ids: list[str | None] = []
    for k, w in enumerate(wall_tables):
        pieces, wid = _parse_wall(r, w, f"walls[{k}]", thickness)
        walls += pieces
        wall_ids.append(wid)
    if wall_tables and not walls and plan is None:
        r.fail("walls", "at least one wall of non-zero length", "only walls whose points all coincide")
    boxes = [_parse_box(r, b, f"boxes[{k}]", thickness)
             for k, b in enumerate(r.items(top.get("boxes", []), "boxes", "boxes"))]
    exhibits = tuple(_parse_exhibit(r, e, f"exhibits[{k}]")
                     for k, e in enumerate(r.items(top["exhibits"], "exhibits", "exhibits")))
    regions = {key: tuple(_parse_region(r, g, f"{key}[{k}]")
                          for k, g in enumerate(r.items(top.get(key, []), key, "regions")))
               for key in ("glass_cases", "plates", "hazards")}
    for kind, ident, poly, label in boxes:
        if kind == "plinth":
            walls.append((poly, label))
        else:
            key = {"glass_case": "glass_cases", "plate": "plates"}[kind]
            regions[key] += (Region(id=ident, polygon=poly),)
    stools = tuple(_parse_stool(r, s, f"stools[{k}]")
                   for k, s in enumerate(r.items(top.get("stools", []), "stools", "stools")))
    cameras = tuple(_parse_camera(r, c, f"cameras[{k}]")
                    for k, c in enumerate(r.items(top.get("cameras", []), "cameras", "cameras")))
    tours = _parse_tours(r, top.get("tours", {}))
    boundary = r.polygon(top["boundary"], "boundary", repeats="drop")
    home = r.pose(top["home"], "home")
    description = r.string(top["description"], "description") if "description" in top else ""
    museum = Museum(
        name=r.string(top["name"], "name"), path=path, walls=tuple(w for w, _ in walls),
        wall_labels=tuple(label for _, label in walls),
        wall_thickness=thickness, exhibits=exhibits, tours=tours, glass_cases=regions["glass_cases"],
        plates=regions["plates"], stools=stools, boundary=boundary, hazards=regions["hazards"], home=home,
        cameras=cameras, description=description, floor_plan=plan, floor_plan_path=plan_path,
    )
    for problem in unique_problems("walls", wall_ids) + unique_problems("boxes", [b[1] for b in boxes]):
        r.fail(problem.item, problem.expected, problem.got)
    return replace(museum, bounds=museum_bounds(museum), notes=tuple(r.notes))


def _parse_floor_plan(r: Reader, top: dict, museum_file: str) -> tuple[OccupancyMap | None, str]:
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


def _parse_wall(r: Reader, value: Any, path: str, thickness: float) -> tuple[list[tuple[np.ndarray, str]], str | None]:
    """One wall table: its centre line (points, or a closed polygon shape) with its openings cut out, as
    polylines each labelled with the field path; zero-length segments are dropped and noted."""
    t = r.table(value, path, _WALL)
    wid = r.string(t["id"], f"{path}.id") if "id" in t else None
    label = f"{path} ({wid!r})" if wid else path
    if ("points" in t) == ("shape" in t):
        r.fail(path, "either points (a polyline) or shape (a polygon)",
               "both" if "points" in t else "neither (the field points is missing)")
    if "shape" in t:
        if not isinstance(t["shape"], dict):
            r.fail(f"{path}.shape", "{center, size[, angle]} or {center, radius[, sides, angle]}", show(t["shape"]))
        pts = r.polygon(t["shape"], f"{path}.shape")
        closed = r.boolean(t.get("closed", True), f"{path}.closed")
        if not closed:
            r.fail(f"{path}.closed", "true (a shape is a closed wall)", "false")
    else:
        pts = r.points(t["points"], f"{path}.points", 2, "a polyline", repeats="drop")
        closed = r.boolean(t.get("closed", False), f"{path}.closed")
        if len(pts) < 2:
            r.notes = [n for n in r.notes if not n.item.startswith(f"{path}.points[")]   # one note says it all
            r.note("warning", "zero_length_wall", path, "a wall of non-zero length",
                   "a wall whose points all coincide; it was left out", (float(pts[0, 0]), float(pts[0, 1])))
            return [], wid
        if closed and np.array_equal(pts[0], pts[-1]):
            pts = pts[:-1]
    if closed:
        if len(pts) < 3:
            r.fail(f"{path}.points", "at least 3 points for a closed wall", f"{len(pts)} points")
        pts = np.vstack([pts, pts[:1]])
    gaps = []
    for i, o in enumerate(r.items(t.get("openings", []), f"{path}.openings", "{at, width} tables")):
        where = f"{path}.openings[{i}]"
        o = r.table(o, where, _OPENING)
        width = r.number(o["width"], f"{where}.width", "a clear width in metres, > 0", lambda v: v > 0)
        if isinstance(o["at"], list):
            xy = r.point(o["at"], f"{where}.at")
            s_at, off = project(pts, xy)
            if off > thickness / 2.0 + 0.5:
                r.fail(f"{where}.at", f"a point on the wall (within {thickness / 2.0 + 0.5:g} m of its centre line)",
                       f"({xy[0]:.2f}, {xy[1]:.2f}), {off:.2f} m from it")
        else:
            s_at = r.number(o["at"], f"{where}.at", "a distance along the wall in metres, >= 0", lambda v: v >= 0)
            total = float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
            if s_at > total:
                r.fail(f"{where}.at", f"a distance along the wall, at most its length {total:.2f} m", f"{s_at:g}")
        # The simulator and the CAD map round a wall's ends by half its thickness: cut that much more.
        half_cut = (width + thickness) / 2.0
        gaps.append((s_at - half_cut, s_at + half_cut))
    pieces = cut_openings(pts, closed, gaps)
    if not pieces:
        r.fail(f"{path}.openings", "openings that leave some of the wall standing", "openings wider than the wall")
    if "thickness" in t:
        own = r.number(t["thickness"], f"{path}.thickness",
                       f"a thickness in metres, at least wall_thickness ({thickness:g}) and at most 2",
                       lambda v: thickness <= v <= 2)
        pieces = [s for p in pieces for s in strands(p, own, thickness)]
    return [(p, label) for p in pieces], wid


def _parse_box(r: Reader, value: Any, path: str, thickness: float) -> tuple[str, str, np.ndarray, str]:
    """A box: (kind, id, polygon, label); a plinth's polygon is the closed wall just inside its outline."""
    t = r.table(value, path, _BOX)
    ident = r.string(t["id"], f"{path}.id")
    center = r.point(t["center"], f"{path}.center")
    w, h = r.numbers(t["size"], f"{path}.size", 2, "[width, depth] in metres")
    for i, v in enumerate((w, h)):
        if v <= 0:
            r.fail(f"{path}.size[{i}]", "a positive length in metres", show(v))
    angle = r.angle(r.number(t.get("angle", 0.0), f"{path}.angle", "an angle in radians"), f"{path}.angle", center)
    kind = t.get("kind", "plinth")
    if kind not in BOX_KINDS:
        r.fail(f"{path}.kind", f"one of {', '.join(BOX_KINDS)}", show(kind))
    if kind != "plinth":
        return kind, ident, box_corners(center, (w, h), angle), f"{path} ({ident!r})"
    if min(w, h) <= thickness:
        r.fail(f"{path}.size", f"a plinth wider and deeper than the walls are thick ({thickness:g} m)",
               f"[{w:g}, {h:g}]")
    ring = box_corners(center, (w - thickness, h - thickness), angle)
    return kind, ident, np.vstack([ring, ring[:1]]), f"{path} ({ident!r})"


def _parse_exhibit(r: Reader, value: Any, path: str) -> Exhibit:
    t = r.table(value, path, _EXHIBIT)
    footprint = r.polygon(t["footprint"], f"{path}.footprint") if "footprint" in t else np.zeros((0, 2))
    if "position" in t:
        position = r.point(t["position"], f"{path}.position")
    elif len(footprint):
        position = centroid(footprint)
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


def _parse_region(r: Reader, value: Any, path: str) -> Region:
    t = r.table(value, path, _REGION)
    return Region(id=r.string(t["id"], f"{path}.id"), polygon=r.polygon(t["polygon"], f"{path}.polygon"))


def _parse_stool(r: Reader, value: Any, path: str) -> Stool:
    t = r.table(value, path, _STOOL)
    radius = r.number(t.get("radius", 0.2), f"{path}.radius", "a radius in metres, 0 < r <= 1",
                      lambda v: 0 < v <= 1)
    return Stool(id=r.string(t["id"], f"{path}.id"), position=r.point(t["position"], f"{path}.position"),
                 radius=radius)


def _parse_camera(r: Reader, value: Any, path: str) -> CameraMount:
    t = r.table(value, path, _CAMERA)
    return CameraMount(
        id=r.string(t["id"], f"{path}.id"), pose=r.pose(t["pose"], f"{path}.pose"),
        height=r.number(t.get("height", 3.0), f"{path}.height", "a height in metres, > 0", lambda v: v > 0),
        fov=r.number(t.get("fov", 1.2), f"{path}.fov", "a field of view in radians, 0 < fov < pi",
                     lambda v: 0 < v < math.pi),
        tilt=r.number(t.get("tilt", -0.35), f"{path}.tilt", "a tilt in radians, -1.2 <= tilt <= 1.2",
                      lambda v: -1.2 <= v <= 1.2),
    )


def _parse_tours(r: Reader, value: Any) -> dict[str, tuple[str, ...]]:
    if not isinstance(value, dict):
        r.fail("tours", "a table of tours: name = [exhibit ids]", show(value))
    tours = {}
    for name, ids in value.items():
        items = r.items(ids, f"tours.{name}", "exhibit ids")
        if not items:
            r.fail(f"tours.{name}", "at least one exhibit id", "an empty array")
        tours[name] = tuple(r.string(x, f"tours.{name}[{i}]") for i, x in enumerate(items))
    return tours


def centroid(polygon: np.ndarray) -> tuple[float, float]:
    """Area centroid of a polygon."""
    x, y = polygon[:, 0], polygon[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    a = cross.sum() / 2.0
    return (float(((x + xn) * cross).sum() / (6 * a)), float(((y + yn) * cross).sum() / (6 * a)))


def museum_bounds(m: Museum) -> tuple[float, float, float, float]:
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
