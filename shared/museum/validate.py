"""The checks across fields a museum must pass to load at all: ids, tours, poses against solids and the
boundary, stools clear of solids, hazards beyond the boundary (sim/museums/README.md, "Loading rules")."""

from __future__ import annotations

import numpy as np

from shared.mapio import OccupancyMap
from shared.museum.reader import Reader
from shared.museum.schema import POSE_CLEARANCE, Museum
from shared.museum.solids import Solid, museum_solids
from shared.polygons import distance_to_segments, orient, points_in_polygon, polygon_edges


def check_on_load(r: Reader, m: Museum) -> None:
    """Every cross-field rule of the loader; the first broken one raises MuseumError through `r`."""
    for key, items in (("exhibits", m.exhibits), ("glass_cases", m.glass_cases), ("plates", m.plates),
                       ("hazards", m.hazards), ("stools", m.stools), ("cameras", m.cameras)):
        check_unique(r, key, [x.id for x in items])
    check_tours(r, m)
    solids = museum_solids(m)
    poses = [(f"exhibits[{k}].approach", e.approach) for k, e in enumerate(m.exhibits)]
    poses += [(f"exhibits[{k}].viewpoints[{i}]", v) for k, e in enumerate(m.exhibits)
              for i, v in enumerate(e.viewpoints)]
    poses += [("home", m.home)]
    check_poses(r, m, solids, poses)
    if m.floor_plan is not None:
        check_floor_plan_poses(r, m.floor_plan, poses)
    if m.stools:
        xy = np.array([s.position for s in m.stools])
        clearance, nearest = nearest_solids(solids, xy)
        for k, s in enumerate(m.stools):
            if clearance[k] < s.radius:
                r.fail(f"stools[{k}].position",
                       f"a stool clear of every solid (its radius is {s.radius:g} m)",
                       f"({xy[k, 0]:.2f}, {xy[k, 1]:.2f}), {max(clearance[k], 0.0):.2f} m from {nearest[k]}")
    for k, h in enumerate(m.hazards):
        if overlaps(h.polygon, m.boundary):
            r.fail(f"hazards[{k}].polygon", "a hazard area outside the operational boundary",
                   "a polygon that reaches into the boundary")


def check_unique(r: Reader, key: str, ids: list[str | None]) -> None:
    seen: dict[str, int] = {}
    for k, i in enumerate(ids):
        if i is None:
            continue
        if i in seen:
            r.fail(f"{key}[{k}].id", f"an id not used before in {key}", f"{i!r} (also {key}[{seen[i]}].id)")
        seen[i] = k


def check_tours(r: Reader, m: Museum) -> None:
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


def nearest_solids(solids: list[Solid], xy: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """For each point: the clearance to the nearest solid (negative inside) and that solid's label."""
    if not solids:
        return np.full(len(xy), np.inf), [""] * len(xy)
    per_solid = np.array([s.clearance(xy) for s in solids])      # (n_solids, n_points)
    nearest = per_solid.argmin(axis=0)
    return per_solid.min(axis=0), [solids[i].label for i in nearest]


def check_poses(r: Reader, m: Museum, solids: list[Solid], poses: list[tuple[str, tuple]]) -> None:
    """Poses the robot is sent to: inside the boundary and clear of every solid by the robot's radius."""
    xy = np.array([p[:2] for _, p in poses], dtype=np.float64)
    inside = points_in_polygon(xy, m.boundary)
    edge = distance_to_segments(xy, polygon_edges(m.boundary)).min(axis=1)
    clearance, nearest = nearest_solids(solids, xy)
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


def check_floor_plan_poses(r: Reader, plan: OccupancyMap, poses: list[tuple[str, tuple]]) -> None:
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


def overlaps(a: np.ndarray, b: np.ndarray) -> bool:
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
