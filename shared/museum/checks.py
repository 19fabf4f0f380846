"""What cannot work in a museum file, found before anything starts (`rhino check-museum`, `rhino up`, issue 18).

`check_museum(museum)` lists every Problem: the loader's own rules (validate.py) and the notes it took
(zero-length walls dropped, angles that look like degrees), then what only shows on the robot's map: poses in
the planner's configuration space (§4.2: cells closer than the robot's radius to an occupied cell of the CAD
map, at the planner's resolution), poses the robot cannot reach from home (a flood fill of that C-space with
colli's margin added: closed rooms, walled-up doors, passages narrower than the robot), glass cases and
stools overlapping walls, stools and exhibits outside the building, stools in hazards, exhibit footprints in
walls, approach headings that face away from the exhibit.
"""

from __future__ import annotations

import math
import re
from dataclasses import replace
from pathlib import Path

import numpy as np

from shared.geometry import GridSpec
from shared.museum.cadmap import CadMap, cad_map
from shared.museum.loader import parse_museum
from shared.museum.schema import WALL, Museum, MuseumError, Problem
from shared.museum.solids import Solid, museum_solids
from shared.museum.validate import load_problems, nearest_solids, overlap_point, pose_items
from shared.polygons import distance_to_segments, points_in_polygon, polygon_edges
from shared.robot import DEFAULT_ROBOT

PLAN_RESOLUTION = 0.15     # m; the planner's and the map's default grid (RHINO_PLAN_RESOLUTION)
MARGIN = 0.06              # m; colli keeps this beyond the robot's radius (RHINO_COLLI_MARGIN)
FACING_TOLERANCE = math.radians(45.0)   # an approach heading further off the exhibit's bearing is noted


def check_file(path: str | Path, resolution: float = PLAN_RESOLUTION, radius: float = DEFAULT_ROBOT.radius,
               margin: float = MARGIN) -> tuple[Museum | None, list[Problem]]:
    """Read a museum file and check it: (the museum, or None if it does not parse, and its problems)."""
    try:
        museum = parse_museum(path)
    except MuseumError as exc:
        return None, [_from_message(str(exc), Path(path).name)]
    return museum, check_museum(museum, resolution, radius, margin)


def check_museum(museum: Museum, resolution: float = PLAN_RESOLUTION, radius: float = DEFAULT_ROBOT.radius,
                 margin: float = MARGIN) -> list[Problem]:
    """Every problem of a museum, errors first, each naming the item, the reason and where."""
    out = list(museum.notes) + load_problems(museum)
    out += _solid_problems(museum)
    cad = cad_map(museum, resolution)
    out += _placement_problems(museum, cad)
    out += _cspace_problems(museum, cad, radius, margin)
    out += _heading_problems(museum)
    named = [p if p.name else _with_name(p, museum) for p in out]
    return sorted(named, key=lambda p: p.severity != "error")


def errors(problems: list[Problem]) -> list[Problem]:
    """The problems that make a museum unusable (rhino up refuses to start on any)."""
    return [p for p in problems if p.severity == "error"]


# --- C-space: poses and reachability as the planner sees them -------------------------------------------

def disk_offsets(radius: float, resolution: float) -> np.ndarray:
    """The structuring element of the planner's C-space: cell offsets whose square lies closer than
    `radius` to the centre cell's centre (services/plan/core.py CostMap: "closer than the robot's radius
    to an occupied cell's square is impassable")."""
    m = int(math.ceil(radius / resolution + 0.5))
    d = np.arange(-m, m + 1)
    dx, dy = np.meshgrid(d, d)
    gap = np.hypot(np.maximum(np.abs(dx) - 0.5, 0.0), np.maximum(np.abs(dy) - 0.5, 0.0)) * resolution
    return gap < radius


def dilate(mask: np.ndarray, structure: np.ndarray) -> np.ndarray:
    """`mask` grown by a (2m+1) x (2m+1) structuring element: one shifted OR per offset in it."""
    m = np.asarray(mask, dtype=bool)
    out = m.copy()
    ny, nx = m.shape
    r = structure.shape[0] // 2
    for dy, dx in np.argwhere(structure) - r:
        if (dx or dy) and abs(dy) < ny and abs(dx) < nx:
            src_y, dst_y = (slice(0, ny - dy), slice(dy, ny)) if dy >= 0 else (slice(-dy, ny), slice(0, ny + dy))
            src_x, dst_x = (slice(0, nx - dx), slice(dx, nx)) if dx >= 0 else (slice(-dx, nx), slice(0, nx + dx))
            out[dst_y, dst_x] |= m[src_y, src_x]
    return out


EIGHT = np.ones((3, 3), dtype=bool)                              # the planner's moves
FOUR = np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], dtype=bool)     # what a supercover wall closes


def flood(free: np.ndarray, seeds: np.ndarray, structure: np.ndarray = EIGHT) -> np.ndarray:
    """The cells of `free` connected to the seed cells (a bool grid) through `structure`'s neighbours."""
    free = np.asarray(free, dtype=bool)
    region = seeds & free
    while True:
        grown = dilate(region, structure) & free
        if np.array_equal(grown, region):
            return region
        region = grown


def cspace_free(cad: CadMap, radius: float) -> np.ndarray:
    """Cells the robot's centre may occupy on the CAD map: not within `radius` of a solid or outside cell."""
    return ~dilate(cad.solid | cad.outside, disk_offsets(radius, cad.grid.resolution))


def reachable_from(free: np.ndarray, cad: CadMap, xy: tuple[float, float], reach: float = 0.0) -> np.ndarray:
    """The cells of `free` 8-connected (the planner's moves) to the cell of xy, or (if that is not free) to
    the nearest free cell within `reach` of it; all False if there is none."""
    g = cad.grid
    ix, iy = g.world_to_cell(xy[0], xy[1])
    if not g.contains_cell(ix, iy):
        return np.zeros_like(free)
    if not free[iy, ix]:
        k = int(math.ceil(reach / g.resolution))
        y0, x0 = max(iy - k, 0), max(ix - k, 0)
        yy, xx = np.nonzero(free[y0:iy + k + 1, x0:ix + k + 1])
        if not len(xx):
            return np.zeros_like(free)
        j = int(np.argmin((xx + x0 - ix) ** 2 + (yy + y0 - iy) ** 2))
        ix, iy = int(xx[j] + x0), int(yy[j] + y0)
    seed = np.zeros_like(free, dtype=bool)
    seed[iy, ix] = True
    return flood(free, seed)


def _cspace_problems(m: Museum, cad: CadMap, radius: float, margin: float) -> list[Problem]:
    """Poses the planner refuses (§4.2's C-space) or cannot reach from home with colli's margin."""
    out: list[Problem] = []
    g = cad.grid
    res = g.resolution
    free = cspace_free(cad, radius)
    wide = cspace_free(cad, radius + margin)
    home = m.home[:2]
    reach = reachable_from(wide, cad, home, radius + margin)
    poses = pose_items(m)
    solids = museum_solids(m)
    xy = np.array([p[:2] for _, _, p in poses], dtype=np.float64)
    _, nearest = nearest_solids(solids, xy)
    edge = distance_to_segments(xy, polygon_edges(m.boundary)).min(axis=1)
    geo = np.minimum(_clearances(solids, xy), edge)
    for k, (path, name, pose) in enumerate(poses):
        ix, iy = g.world_to_cell(pose[0], pose[1])
        at = f"({pose[0]:.2f}, {pose[1]:.2f})"
        pt = (float(pose[0]), float(pose[1]))
        what = "the boundary's edge" if edge[k] <= geo[k] + 1e-9 else nearest[k]
        if not g.contains_cell(ix, iy):
            continue                     # outside the map: the loader's boundary rule names it
        if not free[iy, ix]:
            out.append(Problem("error", "pose_in_cspace", path,
                               f"a pose the planner accepts: more than the robot's radius {radius:g} m from every "
                               f"occupied cell of the CAD map at {res:g} m",
                               f"{at}, where the robot's body reaches an occupied cell (of {what}, "
                               f"{geo[k]:.2f} m away)", pt, name))
            continue
        if path == "home":
            if not wide[iy, ix]:
                out.append(Problem("warning", "pose_near_cspace", path,
                                   f"a home with colli's margin ({radius + margin:g} m) clear of occupied cells",
                                   f"{at}, {geo[k]:.2f} m from {what}", pt, name))
            continue
        if not wide[iy, ix]:
            out.append(Problem("warning", "pose_near_cspace", path,
                               f"a pose with colli's margin ({radius + margin:g} m) clear of occupied cells at "
                               f"{res:g} m (the integrated map draws solids thicker)",
                               f"{at}, {geo[k]:.2f} m from {what}", pt, name))
            if _reachable_near(reach, g, pose, radius + margin):
                continue
        if not reach[iy, ix]:
            out.append(Problem("error", "unreachable", path,
                               f"a pose the robot can reach from home ({home[0]:.2f}, {home[1]:.2f})",
                               f"{at}, cut off: a closed room, a walled-up door or a passage narrower than the "
                               f"robot with its margins ({2 * (radius + margin):.2f} m at {res:g} m cells)",
                               pt, name))
    return out


def _reachable_near(reach: np.ndarray, g: GridSpec, pose: tuple[float, float, float], r: float) -> bool:
    """Whether a reachable cell lies within r of the pose (the robot gets there and the rest is colli's)."""
    ix, iy = g.world_to_cell(pose[0], pose[1])
    k = int(math.ceil(r / g.resolution))
    win = reach[max(iy - k, 0):iy + k + 1, max(ix - k, 0):ix + k + 1]
    return bool(win.any())


def _clearances(solids: list[Solid], xy: np.ndarray) -> np.ndarray:
    """Signed distance of each point to the nearest solid (inf without solids)."""
    if not solids or not len(xy):
        return np.full(len(xy), np.inf)
    return np.min([s.clearance(xy) for s in solids], axis=0)


# --- solids against each other ---------------------------------------------------------------------------

def _penetration(polygon: np.ndarray, wall: Solid, step: float = 0.02) -> tuple[float, tuple[float, float]]:
    """How deep (m) a polygon reaches into a wall (0 if not at all, touching included) and where: its outline
    sampled every `step` and the wall's centre-line points inside it, against the centre line thickened by
    half the thickness (as the CAD map marks a wall)."""
    pts = [polygon]
    for (x0, y0, x1, y1) in polygon_edges(polygon):
        n = max(int(math.hypot(x1 - x0, y1 - y0) / step), 1)
        t = np.linspace(0.0, 1.0, n + 1)
        pts.append(np.column_stack([x0 + t * (x1 - x0), y0 + t * (y1 - y0)]))
    probe = np.vstack(pts)
    c = wall.centre
    (bx0, by0), (bx1, by1) = probe.min(axis=0) - wall.half, probe.max(axis=0) + wall.half
    near = ((np.maximum(c[:, 0], c[:, 2]) >= bx0) & (np.minimum(c[:, 0], c[:, 2]) <= bx1)
            & (np.maximum(c[:, 1], c[:, 3]) >= by0) & (np.minimum(c[:, 1], c[:, 3]) <= by1))
    if not near.any():
        return 0.0, (float(probe[0, 0]), float(probe[0, 1]))
    c = c[near]
    ends = np.vstack([c[:, :2], c[:, 2:]])
    probe = np.vstack([probe, ends[points_in_polygon(ends, polygon)]])   # a wall running through the polygon
    depth = wall.half - distance_to_segments(probe, c).min(axis=1)
    k = int(np.argmax(depth))
    return max(float(depth[k]), 0.0), (float(probe[k, 0]), float(probe[k, 1]))


def _boxes_meet(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether the bounding boxes of two point sets overlap."""
    (ax0, ay0), (ax1, ay1) = a.min(axis=0), a.max(axis=0)
    (bx0, by0), (bx1, by1) = b.min(axis=0), b.max(axis=0)
    return ax0 <= bx1 and bx0 <= ax1 and ay0 <= by1 and by0 <= ay1


def _solid_problems(m: Museum) -> list[Problem]:
    """Cases, plates and exhibits reaching into the building's walls; footprints across a case's outline."""
    out: list[Problem] = []
    # The building's walls; a plinth (a box) may stand in a case and carry an exhibit.
    walls = [s for s in museum_solids(m) if s.kind == WALL and s.label.startswith("walls[")]
    tol = 0.01   # m; drawing round-off
    for key, regions, code in (("glass_cases", m.glass_cases, "glass_in_wall"), ("plates", m.plates, "plate_in_wall")):
        for k, g in enumerate(regions):
            for w in walls:
                depth, at = _penetration(g.polygon, w)
                if depth > tol:
                    out.append(Problem("error", code, f"{key}[{k}].polygon",
                                       "a case clear of the walls (touching is fine)",
                                       f"a polygon reaching {depth:.2f} m into {w.label} at ({at[0]:.2f}, {at[1]:.2f})",
                                       at, f"{key[:-1].replace('_', ' ')} {g.id!r}"))
                    break
    for k, e in enumerate(m.exhibits):
        name = f"exhibit {e.id!r}"
        for w in walls:
            if len(e.footprint):
                depth, at = _penetration(e.footprint, w)
            else:
                depth, at = -float(w.clearance(np.array([e.position]))[0]), e.position
            if depth > tol:
                field = "footprint" if len(e.footprint) else "position"
                out.append(Problem("error", "exhibit_in_wall", f"exhibits[{k}].{field}",
                                   "an exhibit clear of the walls",
                                   f"one reaching {depth:.2f} m into {w.label} at ({at[0]:.2f}, {at[1]:.2f})",
                                   (float(at[0]), float(at[1])), name))
                break
        for j, g in enumerate(m.glass_cases):
            if not len(e.footprint) or not _boxes_meet(e.footprint, g.polygon):
                continue
            inside = points_in_polygon(e.footprint, g.polygon)
            at = overlap_point(e.footprint, g.polygon)
            if at is not None and not inside.all():
                out.append(Problem("warning", "exhibit_across_case", f"exhibits[{k}].footprint",
                                   f"an exhibit wholly inside glass_cases[{j}] ({g.id!r}) or clear of it",
                                   f"a footprint crossing its outline near ({at[0]:.2f}, {at[1]:.2f})", at, name))
    return out


def _placement_problems(m: Museum, cad: CadMap) -> list[Problem]:
    """Stools and exhibits inside the building (not beyond its walls); stools out of hazards and off poses."""
    out: list[Problem] = []
    g = cad.grid
    edge = np.zeros(g.shape, dtype=bool)
    edge[0], edge[-1], edge[:, 0], edge[:, -1] = True, True, True, True
    beyond = flood(~cad.solid, edge, FOUR)          # the open floor reached from the map's edge

    def outside(xy) -> bool:
        ix, iy = g.world_to_cell(xy[0], xy[1])
        return (not g.contains_cell(ix, iy)) or bool(beyond[iy, ix])

    for k, s in enumerate(m.stools):
        name, at = f"stool {s.id!r}", (float(s.position[0]), float(s.position[1]))
        if outside(s.position):
            out.append(Problem("error", "stool_outside_building", f"stools[{k}].position",
                               "a stool inside the building (within its walls)",
                               f"({at[0]:.2f}, {at[1]:.2f}), beyond the walls", at, name))
        for j, h in enumerate(m.hazards):
            circle = np.column_stack([s.position[0] + s.radius * np.cos(np.linspace(0, 2 * np.pi, 16)),
                                      s.position[1] + s.radius * np.sin(np.linspace(0, 2 * np.pi, 16))])
            if points_in_polygon(np.vstack([[s.position], circle]), h.polygon).any():
                out.append(Problem("error", "stool_in_hazard", f"stools[{k}].position",
                                   f"a stool out of hazards[{j}] ({h.id!r})",
                                   f"({at[0]:.2f}, {at[1]:.2f}), in it", at, name))
    for path, name, (x, y, _) in pose_items(m):
        for k, s in enumerate(m.stools):
            gap = math.hypot(x - s.position[0], y - s.position[1]) - s.radius
            if gap < DEFAULT_ROBOT.radius + MARGIN:
                out.append(Problem("warning", "stool_on_pose", path,
                                   f"a pose clear of the stools' start positions by the robot's radius + margin "
                                   f"({DEFAULT_ROBOT.radius + MARGIN:g} m)",
                                   f"({x:.2f}, {y:.2f}), {max(gap, 0.0):.2f} m from stools[{k}] ({s.id!r}): "
                                   "blocked until a visitor moves it", (float(x), float(y)), name))
    for i, (x, y) in enumerate(m.boundary):
        if outside((x, y)):
            out.append(Problem("warning", "boundary_beyond_walls", f"boundary[{i}]",
                               "a boundary vertex inside the building (the robot's centre stays within it)",
                               f"({x:.2f}, {y:.2f}), beyond the walls", (float(x), float(y)), "boundary"))
    for k, e in enumerate(m.exhibits):
        if outside(e.position):
            at = (float(e.position[0]), float(e.position[1]))
            out.append(Problem("error", "exhibit_outside_building", f"exhibits[{k}].position",
                               "an exhibit inside the building (within its walls)",
                               f"({at[0]:.2f}, {at[1]:.2f}), beyond the walls", at, f"exhibit {e.id!r}"))
    return out


def _heading_problems(m: Museum) -> list[Problem]:
    """Approach poses and viewpoints whose heading does not face the exhibit (GOLEX turns to the heading)."""
    out: list[Problem] = []
    for k, e in enumerate(m.exhibits):
        for path, name, (x, y, th) in [(f"exhibits[{k}].approach", f"exhibit {e.id!r} approach", e.approach)] + [
                (f"exhibits[{k}].viewpoints[{i}]", f"exhibit {e.id!r} viewpoint {i}", v)
                for i, v in enumerate(e.viewpoints)]:
            if math.hypot(e.position[0] - x, e.position[1] - y) < 1e-6:
                continue
            bearing = math.atan2(e.position[1] - y, e.position[0] - x)
            off = abs((th - bearing + math.pi) % (2 * math.pi) - math.pi)
            if off > FACING_TOLERANCE:
                hint = ""
                as_deg = math.radians(th)
                if abs((as_deg - bearing + math.pi) % (2 * math.pi) - math.pi) < math.radians(5.0):
                    hint = " (read as degrees it would face it: radians expected)"
                out.append(Problem("warning", "heading_away", f"{path}[2]",
                                   f"a heading facing the exhibit (bearing {bearing:.2f} rad)",
                                   f"{th:.2f} rad, {math.degrees(off):.0f} deg off{hint}", (x, y), name))
    return out


# --- messages --------------------------------------------------------------------------------------------

def _with_name(p: Problem, m: Museum) -> Problem:
    """Give a problem whose item is a field path the thing's name in words (exhibit '12' viewpoint 4)."""
    mt = re.match(r"(\w+)\[(\d+)\](?:\.(\w+)(?:\[(\d+)\])?)?", p.item)
    if not mt:
        return p
    key, k = mt.group(1), int(mt.group(2))
    lists = {"exhibits": m.exhibits, "glass_cases": m.glass_cases, "plates": m.plates, "hazards": m.hazards,
             "stools": m.stools, "cameras": m.cameras}
    if key not in lists or k >= len(lists[key]):
        return replace(p, name=p.item.split(".")[0])
    ident = lists[key][k].id
    name = f"{key[:-1].replace('_', ' ')} {ident!r}"
    if key == "exhibits" and mt.group(3) == "viewpoints" and mt.group(4) is not None:
        name += f" viewpoint {mt.group(4)}"
    elif key == "exhibits" and mt.group(3) == "approach":
        name += " approach"
    return replace(p, name=name)


def _from_message(msg: str, file: str) -> Problem:
    """A MuseumError's `FILE: FIELD: expected X, got Y` as an error Problem."""
    body = msg[len(file) + 2:] if msg.startswith(f"{file}: ") else msg
    item, _, rest = body.partition(": ")
    expected, _, got = rest.removeprefix("expected ").partition(", got ")
    return Problem("error", "unreadable", item, expected or rest, got)


def format_problems(file: str, problems: list[Problem]) -> str:
    """The human-readable list: one line per problem, `ERROR   item (name): reason [at (x, y)]`."""
    lines = []
    for p in problems:
        where = f" [at ({p.where[0]:.2f}, {p.where[1]:.2f})]" if p.where is not None else ""
        name = f" ({p.name})" if p.name else ""
        lines.append(f"{p.severity.upper():7s} {file}: {p.item}{name}: {p.reason}{where}")
    n_err = len(errors(problems))
    n_warn = len(problems) - n_err
    lines.append(f"{file}: {n_err} error{'s' * (n_err != 1)}, {n_warn} warning{'s' * (n_warn != 1)}")
    return "\n".join(lines)
