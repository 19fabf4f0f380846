"""Reaction to people (paper §5.3), as far as collision avoidance takes part in it.

Readings the CAD map does not explain are "most likely a person": near the way ahead they slow the robot
(behaviour 1), also where a visitor is heading, extrapolated from one cycle to the next. People who press
on the robot are braced against: a synchro drive is pushed easily along its wheels and hardly across
them, so pressed while being driven backwards, or pressed near the operational boundary (visitors who
try to push it toward the staircase), it turns its wheels across the push and holds that heading.
Pure: arrays in, decisions out; the watch keeps what it saw last cycle and the brace it holds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from services.colli import core
from services.colli.core import DwaParams, KnownSolids, Obstacles, VirtualReadings
from shared.geometry import angle_diff, normalize_angle, transform_points


def press_bearing(obstacles: Obstacles, params: DwaParams) -> float | None:
    """The bearing (robot frame) people press the robot from: real readings within params.press of the
    rim, averaged on the circle; None if nothing presses on it."""
    real = obstacles.kind <= core.TACTILE
    xy = obstacles.xy[real]
    pressing = np.hypot(xy[:, 0], xy[:, 1]) <= params.radius + params.press
    if not pressing.any():
        return None
    a = np.arctan2(xy[pressing, 1], xy[pressing, 0])
    return math.atan2(float(np.sin(a).sum()), float(np.cos(a).sum()))


def brace_heading(push_from: float, readings: VirtualReadings | None, params: DwaParams) -> float:
    """The heading (robot frame) that turns the wheels across a push from `push_from` (§5.3).

    A synchro drive is pushed easily along its wheels and hardly across them. Of the two headings across
    the push, the one leading away from a nearby operational boundary, else the one needing less turn.
    """
    options = (push_from + math.pi / 2, push_from - math.pi / 2)
    if readings is not None:
        near = readings.boundary < min(params.brace, readings.max_range)
        if near.any():
            b = readings.angles[near]
            toward = math.atan2(float(np.sin(b).sum()), float(np.cos(b).sum()))
            return float(normalize_angle(min(options, key=lambda h: math.cos(h - toward))))
    return float(normalize_angle(max(options, key=lambda h: math.cos(h))))


def boundary_near(readings: VirtualReadings | None, params: DwaParams) -> bool:
    """Whether the operational boundary is within params.brace of the robot."""
    return readings is not None and bool((readings.boundary < min(params.brace, readings.max_range)).any())


def predict_people(current: np.ndarray, previous: np.ndarray, dt: float, horizon: float, gate: float = 0.5,
                   max_speed: float = 2.0) -> np.ndarray:
    """Where the people points (N, 2, a fixed frame) will be after `horizon` seconds: each point's velocity
    is taken from its nearest neighbour among the points seen `dt` earlier (within `gate`), at most
    max_speed; points without a match stay where they are. A visitor hurrying in from the side is in the
    robot's way before it stands in it."""
    cur = np.asarray(current, dtype=np.float64).reshape(-1, 2)
    prev = np.asarray(previous, dtype=np.float64).reshape(-1, 2)
    if not len(cur) or not len(prev) or not dt > 0:
        return cur.copy()
    d = np.hypot(cur[:, None, 0] - prev[None, :, 0], cur[:, None, 1] - prev[None, :, 1])
    j = np.argmin(d, axis=1)
    matched = d[np.arange(len(cur)), j] <= gate
    vel = np.where(matched[:, None], (cur - prev[j]) / dt, 0.0)
    speed = np.hypot(vel[:, 0], vel[:, 1])
    vel *= np.minimum(1.0, max_speed / np.maximum(speed, 1e-12))[:, None]
    return cur + vel * horizon


def nearest_person(points: np.ndarray, params: DwaParams) -> float:
    """Distance from the robot's rim to the nearest person ahead (x > 0, within params.people_corridor of
    the line ahead: in the way or about to step into it), inf if none."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    ahead = p[(p[:, 0] > 0) & (np.abs(p[:, 1]) <= params.people_corridor)]
    if not len(ahead):
        return math.inf
    return float(max(np.hypot(ahead[:, 0], ahead[:, 1]).min() - params.radius, 0.0))


@dataclass
class PeopleView:
    """What the watch makes of one cycle: distance to the nearest person ahead, and a brace target (or None)."""

    people_dist: float
    brace_target: np.ndarray | None


@dataclass
class PeopleWatch:
    """Unexpected readings, where people are heading, and the brace against pushes (§5.3)."""

    known: KnownSolids
    params: DwaParams
    unexpected_m: float = 0.3           # a reading this far from every known solid is unexpected
    horizon: float = 1.0                # s ahead people's motion is extrapolated
    brace_enabled: bool = True
    brace: float | None = None          # the odometry-frame heading held against a push
    brace_until: float = -math.inf
    braces: int = 0
    _prev: tuple[float, np.ndarray | None] = field(default=(-math.inf, None), repr=False)

    def unexpected(self, obstacles: Obstacles, pose: np.ndarray | None) -> Obstacles:
        """The real readings (robot frame) that no solid of the CAD map explains, given the pose."""
        real = obstacles.kind <= core.TACTILE
        xy = obstacles.xy[real]
        if pose is None or not len(xy):
            return Obstacles.empty()
        keep = self.known.unexpected(transform_points(pose, xy), self.unexpected_m)
        return Obstacles(xy[keep], obstacles.radius[real][keep], obstacles.kind[real][keep])

    def update(self, now: float, obstacles: Obstacles, pose: np.ndarray | None, odom: tuple | None,
               v_odom: float, v_cmd: float, readings: VirtualReadings | None,
               labelled: np.ndarray | None = None) -> PeopleView:
        """One cycle. obstacles: every point, robot frame; pose: the robot's map pose now; odom: its odometry
        pose now; v_odom / v_cmd: measured and last commanded speed; labelled: points (robot frame) the
        localizer labelled as unexpected obstacles."""
        p = self.params
        people = self.unexpected(obstacles, pose)
        laser = people.xy[people.kind == core.LASER]
        parts = [laser] if labelled is None else [laser, np.asarray(labelled, dtype=np.float64).reshape(-1, 2)]
        if pose is not None:
            world = transform_points(pose, laser)
            prev_t, prev = self._prev
            if prev is not None and self.horizon > 0:
                ahead = predict_people(world, prev, now - prev_t, self.horizon)
                parts.append(core.world_to_robot(pose, ahead))
            self._prev = (now, world)
        dist = nearest_person(np.vstack(parts), p)
        return PeopleView(dist, self._brace(now, people, odom, v_odom, v_cmd, readings))

    def _brace(self, now: float, people: Obstacles, odom: tuple | None, v_odom: float, v_cmd: float,
               readings: VirtualReadings | None) -> np.ndarray | None:
        p = self.params
        if not self.brace_enabled or odom is None:
            return None
        push_from = press_bearing(people, p)
        if push_from is not None:
            if self.brace is not None:
                # Follow the push as it turns, on the side chosen when the brace began.
                across = (push_from + math.pi / 2, push_from - math.pi / 2)
                rel = float(angle_diff(self.brace, odom[2]))
                self.brace = float(normalize_angle(odom[2] + min(across, key=lambda h: -math.cos(h - rel))))
                self.brace_until = now + p.brace_hold
            elif (v_odom < -p.pushed_speed and v_cmd >= 0.0) or boundary_near(readings, p):
                self.brace = float(normalize_angle(odom[2] + brace_heading(push_from, readings, p)))
                self.braces += 1
                self.brace_until = now + p.brace_hold
        if self.brace is None:
            return None
        if now > self.brace_until:
            self.brace = None
            return None
        rel = float(angle_diff(self.brace, odom[2]))
        return 3.0 * np.array([math.cos(rel), math.sin(rel)])
