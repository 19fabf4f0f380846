"""Maps from recorded logs with corrected poses (§3.2.1 with the poses known): the map module's own
laser interpretation and odds update, run offline over a whole log, written as a map_server pair.

The poses come from the log (a SLAM-corrected log holds the corrected trajectory), so mapping is
pure occupancy estimation: each scan is walked beam by beam (`LaserMapper`), readings at or beyond
the "no return" value only clear the cells they pass, and cells no beam ever touched stay unknown.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from services.map.core import GridParams, LaserMapper, LaserRayModel, OccupancyGrid
from shared.geometry import GridSpec, compose
from shared.logs import ScanRecord
from shared.mapio import OccupancyMap


@dataclass(frozen=True)
class LogMapParams:
    resolution: float = 0.05
    max_beam: float = 30.0          # m: beams are used up to here (long free beams carry little, cost a lot)
    no_return: float = 80.0         # m: readings at or beyond this are "no return" (SICK logs use ~81.9)
    p_occ: float = 0.9
    p_free: float = 0.35
    margin: float = 1.0             # m around everything the beams hit
    laser_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)   # the laser's pose on the robot


def _laser_pose(s: ScanRecord, offset: tuple[float, float, float]) -> tuple[float, float, float]:
    p = compose(s.odom, offset) if any(offset) else s.odom
    return (float(p[0]), float(p[1]), float(p[2]))


def _uniform(s: ScanRecord) -> tuple[float, float]:
    a = np.asarray(s.angles, dtype=np.float64)
    inc = float(a[1] - a[0]) if a.size > 1 else 0.0
    if a.size > 2 and not np.allclose(np.diff(a), inc, atol=1e-6):
        raise ValueError(f"scan at t={s.t}: beam angles are not evenly spaced")
    return float(a[0]), inc


def map_extent(scans: list[ScanRecord], p: LogMapParams) -> GridSpec:
    """The grid that holds the robot's path and every obstacle a beam hit, at the map's resolution.

    Beams that returned nothing, or that reach far out through windows, may leave it: the cells
    beyond what was hit say only "free", which a map of the building does not need."""
    xs, ys = [], []
    for s in scans:
        x, y, th = _laser_pose(s, p.laser_offset)
        r = np.asarray(s.ranges, dtype=np.float64)
        hit = r < min(p.no_return, p.max_beam, float(s.range_max))
        a = th + np.asarray(s.angles)[hit]
        hx, hy = x + r[hit] * np.cos(a), y + r[hit] * np.sin(a)
        xs.append(x)
        ys.append(y)
        if hx.size:
            xs += [float(np.percentile(hx, 1)), float(np.percentile(hx, 99))]
            ys += [float(np.percentile(hy, 1)), float(np.percentile(hy, 99))]
    if not xs:
        raise ValueError("the log holds no laser scans")
    return GridSpec.covering(min(xs), min(ys), max(xs), max(ys), p.resolution, margin=p.margin)


def map_from_scans(scans: Iterable[ScanRecord], params: LogMapParams | None = None,
                   grid: GridSpec | None = None) -> OccupancyMap:
    """An occupancy map (P(occupied), NaN where never observed) from scans at their logged poses."""
    p = params or LogMapParams()
    scans = [s for s in scans if s.sensor == "laser"]
    spec = grid or map_extent(scans, p)
    occ = OccupancyGrid(spec, GridParams(p_min=0.02, p_max=0.98, people_cap=0.98, decay_tau=1e9))
    mapper = LaserMapper(occ, LaserRayModel(p_occ=p.p_occ, p_free=p.p_free, max_range=p.max_beam))
    for s in scans:
        a0, inc = _uniform(s)
        rmax = min(float(s.range_max), p.no_return) if math.isfinite(s.range_max) else p.no_return
        mapper.integrate(_laser_pose(s, p.laser_offset), s.ranges, a0, inc, 0.0, rmax)
    prob = occ.probability().astype(np.float32)
    prob[occ.logodds == occ.target] = np.nan
    return OccupancyMap(spec, prob)
