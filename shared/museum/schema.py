"""The museum's schema: what a museum file holds, as frozen dataclasses (DESIGN §6, sim/museums/README.md).

The robot's modules take from a museum what the staff would hand the robot: the CAD map, exhibits,
tours and operational boundary (§4.1.2, Fig. 18). The simulator also takes what only the world knows
(stools' start positions).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shared.mapio import OccupancyMap
from shared.robot import DEFAULT_ROBOT

# Obstacle classes of `static_segments`, shared with the simulator's ray caster (sim/kernels.py).
WALL, EXHIBIT, GLASS, PLATE = 0, 1, 2, 3

MAX_VIEWPOINTS = 12            # §5: "up to 12 different viewpoints were admissible" per exhibit
POSE_CLEARANCE = DEFAULT_ROBOT.radius   # m; the robot's body must fit at every pose it is sent to

REPO_ROOT = Path(__file__).resolve().parents[2]
MUSEUMS_DIR = REPO_ROOT / "sim" / "museums"
DEFAULT_MUSEUM = "bonn"


class MuseumError(ValueError):
    """A museum file that cannot be used; the message names the file, the field and what was expected."""


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a museum: an error (it cannot work) or a warning (it may not work as meant).

    `item` is the field path (`exhibits[11].viewpoints[4]`), `name` the thing in words (`exhibit '12'
    viewpoint 4`), `where` a point in the world frame to look at (or None); `code` is stable.
    """

    severity: str                     # "error" | "warning"
    code: str
    item: str
    expected: str
    got: str
    where: tuple[float, float] | None = None
    name: str = ""

    @property
    def reason(self) -> str:
        return f"expected {self.expected}, got {self.got}"

    def message(self, file: str) -> str:
        """The loader's one-line form: `FILE: FIELD: expected WHAT, got WHAT`."""
        return f"{file}: {self.item}: {self.reason}"

    def as_dict(self) -> dict[str, Any]:
        return {"severity": self.severity, "code": self.code, "item": self.item, "name": self.name,
                "reason": self.reason, "expected": self.expected, "got": self.got,
                "where": None if self.where is None else [round(self.where[0], 3), round(self.where[1], 3)]}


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
    # What the loader tolerated and fixed (zero-length wall segments dropped, angles that look like degrees):
    # `shared.museum.checks.check_museum` reports them.
    notes: tuple[Problem, ...] = field(default=(), repr=False, compare=False)
    wall_labels: tuple[str, ...] = field(default=(), repr=False, compare=False)   # field path of each wall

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
