"""The checks across fields a museum must pass to load at all: ids, tours, poses against solids and the
boundary, stools clear of solids, hazards beyond the boundary (sim/museums/README.md, "Loading rules").

Each check returns Problems rather than raising, so that `rhino check-museum` lists them all; the loader
raises the first error as MuseumError.
"""

from __future__ import annotations

import numpy as np

from shared.mapio import OccupancyMap
from shared.museum.schema import POSE_CLEARANCE, Museum, Problem
from shared.museum.solids import Solid, museum_solids
from shared.polygons import distance_to_segments, orient, points_in_polygon, polygon_edges


def _error(code: str, item: str, expected: str, got: str, where: tuple[float, float] | None = None,
           name: str = "") -> Problem:
    return Problem("error", code, item, expected, got, where, name)


def pose_items(m: Museum) -> list[tuple[str, str, tuple[float, float, float]]]:
    """Every pose the robot is sent to, as (field path, name in words, pose): approaches, viewpoints, home."""
    out = []
    for k, e in enumerate(m.exhibits):
        out.append((f"exhibits[{k}].approach", f"exhibit {e.id!r} approach", e.approach))
        out += [(f"exhibits[{k}].viewpoints[{i}]", f"exhibit {e.id!r} viewpoint {i}", v)
                for i, v in enumerate(e.viewpoints)]
    out.append(("home", "home", m.home))
    return out


def load_problems(m: Museum) -> list[Problem]:
    """Every cross-field rule of the loader, broken ones as errors, in the order the loader checks them."""
    out: list[Problem] = []
    for key, items in (("exhibits", m.exhibits), ("glass_cases", m.glass_cases), ("plates", m.plates),
                       ("hazards", m.hazards), ("stools", m.stools), ("cameras", m.cameras)):
        out += unique_problems(key, [x.id for x in items])
    out += tour_problems(m)
    solids = museum_solids(m)
    poses = pose_items(m)
    out += pose_problems(m, solids, poses)
    if m.floor_plan is not None:
        out += floor_plan_pose_problems(m.floor_plan, poses)
    if m.stools:
        xy = np.array([s.position for s in m.stools])
        clearance, nearest = nearest_solids(solids, xy)
        for k, s in enumerate(m.stools):
            if clearance[k] < s.radius:
                out.append(_error("stool_in_solid", f"stools[{k}].position",
                                  f"a stool clear of every solid (its radius is {s.radius:g} m)",
                                  f"({xy[k, 0]:.2f}, {xy[k, 1]:.2f}), {max(clearance[k], 0.0):.2f} m from "
                                  f"{nearest[k]}", (float(xy[k, 0]), float(xy[k, 1])), f"stool {s.id!r}"))
    for k, h in enumerate(m.hazards):
        at = overlap_point(h.polygon, m.boundary)
        if at is not None:
            out.append(_error("hazard_in_boundary", f"hazards[{k}].polygon",
                              "a hazard area outside the operational boundary",
                              f"a polygon that reaches into the boundary (at ({at[0]:.2f}, {at[1]:.2f}))", at,
                              f"hazard {h.id!r}"))
    return out


def unique_problems(key: str, ids: list[str | None]) -> list[Problem]:
    """Ids used twice in one list (None: no id given)."""
    out, seen = [], {}
    for k, i in enumerate(ids):
        if i is None:
            continue
        if i in seen:
            out.append(_error("duplicate_id", f"{key}[{k}].id", f"an id not used before in {key}",
                              f"{i!r} (also {key}[{seen[i]}].id)"))
        seen.setdefault(i, k)
    return out


def tour_problems(m: Museum) -> list[Problem]:
    """Tours (§5.1) naming unknown or web-only exhibits, or one exhibit twice."""
    out = []
    by_id = {e.id: e for e in m.exhibits}
    tour_ids = ", ".join(e.id for e in m.exhibits if not e.web_only)
    for name, ids in m.tours.items():
        for i, x in enumerate(ids):
            where = f"tours.{name}[{i}]"
            if x not in by_id:
                out.append(_error("tour_unknown_exhibit", where, f"the id of an exhibit ({tour_ids})",
                                  f"{x!r}, which is no exhibit"))
            elif by_id[x].web_only:
                out.append(_error("tour_web_only", where, "an exhibit that tours may visit (not web_only)",
                                  f"{x!r}, which is web_only"))
            if x in ids[:i]:
                out.append(_error("tour_repeats", where, "each exhibit at most once per tour", f"{x!r} again"))
    return out


def nearest_solids(solids: list[Solid], xy: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """For each point: the clearance to the nearest solid (negative inside) and that solid's label."""
    if not solids:
        return np.full(len(xy), np.inf), [""] * len(xy)
    per_solid = np.array([s.clearance(xy) for s in solids])      # (n_solids, n_points)
    nearest = per_solid.argmin(axis=0)
    return per_solid.min(axis=0), [solids[i].label for i in nearest]


def pose_problems(m: Museum, solids: list[Solid], poses: list[tuple[str, str, tuple]]) -> list[Problem]:
    """Poses the robot is sent to: inside the boundary and clear of every solid by the robot's radius."""
    out: list[Problem] = []
    if not poses:
        return out
    xy = np.array([p[:2] for _, _, p in poses], dtype=np.float64)
    inside = points_in_polygon(xy, m.boundary)
    to_edges = distance_to_segments(xy, polygon_edges(m.boundary))
    edge, which = to_edges.min(axis=1), to_edges.argmin(axis=1)
    n_b = len(m.boundary)
    clearance, nearest = nearest_solids(solids, xy)
    need = POSE_CLEARANCE
    for k, (path, name, _) in enumerate(poses):
        at = f"({xy[k, 0]:.2f}, {xy[k, 1]:.2f})"
        pt = (float(xy[k, 0]), float(xy[k, 1]))
        if not inside[k]:
            out.append(_error("pose_outside_boundary", path, "a pose inside the operational boundary",
                              f"{at}, which lies outside it", pt, name))
        elif edge[k] < need:
            out.append(_error("pose_near_boundary", path, f"a pose at least {need:g} m inside the operational "
                              "boundary", f"{at}, {edge[k]:.2f} m from its edge boundary[{which[k]}] -> "
                              f"boundary[{(which[k] + 1) % n_b}]", pt, name))
        if clearance[k] < 0:
            out.append(_error("pose_in_solid", path, f"a pose at least {need:g} m from every solid",
                              f"{at}, which lies inside {nearest[k]}", pt, name))
        elif clearance[k] < need:
            out.append(_error("pose_near_solid", path, f"a pose at least {need:g} m from every solid",
                              f"{at}, only {clearance[k]:.2f} m from {nearest[k]}", pt, name))
    return out


def floor_plan_pose_problems(plan: OccupancyMap, poses: list[tuple[str, str, tuple]]) -> list[Problem]:
    """Poses the robot is sent to: on the floor plan's known free floor, POSE_CLEARANCE from its walls."""
    out: list[Problem] = []
    g = plan.grid
    occ_y, occ_x = np.nonzero(plan.occupied)
    wx, wy = g.cell_to_world(occ_x, occ_y)
    walls = np.column_stack([np.atleast_1d(wx), np.atleast_1d(wy)])
    for path, name, pose in poses:
        x, y = pose[0], pose[1]
        at = f"({x:.2f}, {y:.2f})"
        ix, iy = g.world_to_cell(x, y)
        if not g.contains_cell(ix, iy) or not plan.free[iy, ix]:
            what = "an occupied" if g.contains_cell(ix, iy) and plan.occupied[iy, ix] else "an unknown"
            out.append(_error("pose_off_floor_plan", path, "a pose on the floor plan's known free floor",
                              f"{at}, {what} cell", (x, y), name))
        d = float(np.min(np.hypot(walls[:, 0] - x, walls[:, 1] - y))) - 0.5 * g.resolution
        if d < POSE_CLEARANCE:
            out.append(_error("pose_near_floor_plan_wall", path,
                              f"a pose at least {POSE_CLEARANCE:g} m from the floor plan's walls",
                              f"{at}, {max(d, 0.0):.2f} m from an occupied cell", (x, y), name))
    return out


def overlaps(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two polygons share interior area (touching along edges or corners does not count)."""
    return overlap_point(a, b) is not None


def overlap_point(a: np.ndarray, b: np.ndarray) -> tuple[float, float] | None:
    """A point where two polygons share interior area (touching along edges or corners does not count)."""
    def strictly_inside(pts: np.ndarray, poly: np.ndarray) -> np.ndarray:
        near_edge = distance_to_segments(pts, polygon_edges(poly)).min(axis=1) <= 1e-6
        return points_in_polygon(pts, poly) & ~near_edge

    for pts, poly in ((a, b), (b, a)):
        hit = strictly_inside(pts, poly)
        if hit.any():
            x, y = pts[int(np.flatnonzero(hit)[0])]
            return float(x), float(y)
    ea, eb = polygon_edges(a), polygon_edges(b)
    i, j = np.meshgrid(np.arange(len(ea)), np.arange(len(eb)), indexing="ij")
    p1, p2, q1, q2 = ea[i.ravel(), 0:2], ea[i.ravel(), 2:4], eb[j.ravel(), 0:2], eb[j.ravel(), 2:4]
    d1, d2 = orient(p1, p2, q1), orient(p1, p2, q2)
    cross = (d1 * d2 < 0) & (orient(q1, q2, p1) * orient(q1, q2, p2) < 0)
    if cross.any():
        k = int(np.flatnonzero(cross)[0])
        t = d1[k] / (d1[k] - d2[k])                   # where edge q crosses the line of edge p
        x, y = q1[k] + t * (q2[k] - q1[k])
        return float(x), float(y)
    # Same outline or edges lying on each other: probe a lattice of a's interior.
    (x0, y0), (x1, y1) = a.min(axis=0), a.max(axis=0)
    gx, gy = np.meshgrid(np.linspace(x0, x1, 41)[1:-1], np.linspace(y0, y1, 41)[1:-1])
    probe = np.column_stack([gx.ravel(), gy.ravel()])
    probe = probe[strictly_inside(probe, a)]
    hit = strictly_inside(probe, b) if len(probe) else np.zeros(0, dtype=bool)
    if hit.any():
        x, y = probe[int(np.flatnonzero(hit)[0])]
        return float(x), float(y)
    return None
