"""Field-by-field reading of a museum file's TOML values, each error as `file: path: expected X, got Y`."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, NoReturn

import numpy as np

from shared.geometry import normalize_angle
from shared.museum.schema import MuseumError, Problem
from shared.polygons import self_intersection, signed_area

AREA_EPS = 1e-6                # m^2; a polygon with less area is degenerate
FULL_TURN = 2.0 * math.pi + 1e-6   # rad; an angle beyond this was most likely written in degrees


class Reader:
    """Field-by-field checks that raise MuseumError as `file: path: expected X, got Y`."""

    def __init__(self, file: str) -> None:
        self.file = file
        self.notes: list[Problem] = []    # what was tolerated: reported by check_museum, not raised

    def note(self, severity: str, code: str, path: str, expected: str, got: str,
             where: tuple[float, float] | None = None) -> None:
        self.notes.append(Problem(severity, code, path, expected, got, where))

    def angle(self, value: float, path: str, where: tuple[float, float] | None = None) -> float:
        """An angle in radians as given; one beyond a full turn is noted as looking like degrees."""
        if abs(value) > FULL_TURN:
            self.note("error", "angle_in_degrees", path, "an angle in radians (|angle| <= 2 pi)",
                      f"{value:g}, which looks like degrees ({value:g} deg = {math.radians(value):.4f} rad)", where)
        return value

    def fail(self, path: str, expected: str, got: str) -> NoReturn:
        raise MuseumError(f"{self.file}: {path}: expected {expected}, got {got}")

    def table(self, value: Any, path: str, fields: dict[str, tuple[bool, str]]) -> dict[str, Any]:
        """A table with the given fields (name -> (required, what it holds)); unknown keys are errors."""
        where = path or "top level"
        if not isinstance(value, dict):
            self.fail(where, "a table", show(value))
        for key in value:
            if key not in fields:
                self.fail(join_path(path, key), f"one of the keys {', '.join(fields)}", f"unknown key {key!r}")
        for key, (required, what) in fields.items():
            if required and key not in value:
                self.fail(join_path(path, key), what, "nothing (the field is missing)")
        return value

    def items(self, value: Any, path: str, what: str) -> list[Any]:
        if not isinstance(value, list):
            self.fail(path, f"an array of {what}", show(value))
        return value

    def string(self, value: Any, path: str) -> str:
        if not isinstance(value, str) or not value.strip():
            self.fail(path, "a non-empty string", show(value))
        return value.strip()

    def boolean(self, value: Any, path: str) -> bool:
        if not isinstance(value, bool):
            self.fail(path, "true or false", show(value))
        return value

    def number(self, value: Any, path: str, what: str = "a number", ok: Callable[[float], bool] | None = None
               ) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            self.fail(path, what, show(value))
        if not math.isfinite(value):
            finite = "a finite number" if what == "a number" else f"a finite number: {what}"
            self.fail(path, finite, show(value))
        if ok is not None and not ok(float(value)):
            self.fail(path, what, show(value))
        return float(value)

    def numbers(self, value: Any, path: str, n: int, what: str) -> tuple[float, ...]:
        if not isinstance(value, list) or len(value) != n:
            self.fail(path, f"{what} ({n} numbers)", show(value))
        return tuple(self.number(v, f"{path}[{i}]") for i, v in enumerate(value))

    def point(self, value: Any, path: str) -> tuple[float, float]:
        x, y = self.numbers(value, path, 2, "[x, y]")
        return (x, y)

    def pose(self, value: Any, path: str) -> tuple[float, float, float]:
        x, y, theta = self.numbers(value, path, 3, "[x, y, theta]")
        self.angle(theta, f"{path}[2]", (x, y))
        return (x, y, float(normalize_angle(theta)))

    def points(self, value: Any, path: str, minimum: int, what: str, repeats: str = "refuse") -> np.ndarray:
        """At least `minimum` [x, y] points; a point repeating the one before is refused, or with
        repeats="drop" dropped and noted as a zero-length segment (a drawing's converter makes them)."""
        if not isinstance(value, list) or len(value) < minimum:
            n = f"{len(value)} point{'s' * (len(value) != 1)}" if isinstance(value, list) else show(value)
            self.fail(path, f"{what} of at least {minimum} [x, y] points", n)
        pts = np.array([self.point(v, f"{path}[{i}]") for i, v in enumerate(value)], dtype=np.float64)
        step = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        if np.any(step == 0.0):
            i = int(np.flatnonzero(step == 0.0)[0]) + 1
            if repeats != "drop":
                self.fail(f"{path}[{i}]", "a point distinct from the one before", show(value[i]))
            for i in np.flatnonzero(step == 0.0) + 1:
                self.note("warning", "zero_length_segment", f"{path}[{i}]",
                          "a point distinct from the one before (no zero-length segments)",
                          f"{show(value[i])} again; the repeated point was dropped",
                          (float(pts[i, 0]), float(pts[i, 1])))
            pts = pts[np.concatenate([[True], step > 0.0])]
        return pts

    def polygon(self, value: Any, path: str, repeats: str = "refuse") -> np.ndarray:
        """A simple polygon with area, as points or as a rectangle/regular polygon table; made CCW."""
        if isinstance(value, dict):
            pts = self._shape(value, path)
        else:
            pts = self.points(value, path, 3, "a polygon", repeats)
            if len(pts) < 3:
                self.fail(path, "a polygon of at least 3 distinct [x, y] points", f"{len(pts)} distinct points")
            if len(pts) > 3 and np.array_equal(pts[0], pts[-1]):
                pts = pts[:-1]     # a closing vertex repeated; polygons close implicitly
        crossing = self_intersection(pts)
        if crossing is not None:
            i, j = crossing
            x, y = _meeting_point(pts, i, j)
            self.fail(path, "a simple polygon (edges meet only at shared corners)",
                      f"edge {i} -> {(i + 1) % len(pts)} meeting edge {j} -> {(j + 1) % len(pts)} "
                      f"near ({x:.2f}, {y:.2f})")
        area = signed_area(pts)
        if abs(area) < AREA_EPS:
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
                    self.fail(f"{path}.size[{i}]", "a positive length in metres", show(v))
            corners = np.array([[-w, -h], [w, -h], [w, h], [-w, h]]) / 2.0
        elif "radius" in value:
            t = self.table(value, path, {"center": (True, "[x, y]"), "radius": (True, "a radius in metres"),
                                         "sides": (False, "an integer >= 3"),
                                         "angle": (False, "an angle in radians")})
            rad = self.number(t["radius"], f"{path}.radius", "a positive radius in metres", lambda v: v > 0)
            sides = t.get("sides", 12)
            if isinstance(sides, bool) or not isinstance(sides, int) or not 3 <= sides <= 64:
                self.fail(f"{path}.sides", "an integer from 3 to 64", show(sides))
            a = 2.0 * np.pi * np.arange(sides) / sides
            corners = rad * np.column_stack([np.cos(a), np.sin(a)])
        else:
            self.fail(path, "a list of [x, y] points, {center, size[, angle]} or "
                      "{center, radius[, sides, angle]}", show(value))
        cx, cy = self.point(t["center"], f"{path}.center")
        ang = self.angle(self.number(t.get("angle", 0.0), f"{path}.angle", "an angle in radians"), f"{path}.angle",
                         (cx, cy))
        c, s = math.cos(ang), math.sin(ang)
        return np.column_stack([cx + c * corners[:, 0] - s * corners[:, 1],
                                cy + s * corners[:, 0] + c * corners[:, 1]])


def _meeting_point(pts: np.ndarray, i: int, j: int) -> tuple[float, float]:
    """Where edges i and j of a polygon meet or come nearest (the midpoint of their closest vertices)."""
    n = len(pts)
    a, b = pts[[i, (i + 1) % n]], pts[[j, (j + 1) % n]]
    d = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2)
    ka, kb = np.unravel_index(int(np.argmin(d)), d.shape)
    denom = (a[1, 0] - a[0, 0]) * (b[1, 1] - b[0, 1]) - (a[1, 1] - a[0, 1]) * (b[1, 0] - b[0, 0])
    if abs(denom) > 1e-12:           # proper crossing: solve for it
        t = ((b[0, 0] - a[0, 0]) * (b[1, 1] - b[0, 1]) - (b[0, 1] - a[0, 1]) * (b[1, 0] - b[0, 0])) / denom
        if 0.0 <= t <= 1.0:
            x, y = a[0] + t * (a[1] - a[0])
            return float(x), float(y)
    x, y = (a[ka] + b[kb]) / 2.0
    return float(x), float(y)


def join_path(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def show(value: Any) -> str:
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
