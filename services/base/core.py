"""The base driver's logic: velocity limits, the watchdog, bumper stops and dead reckoning (§2, §4.1).

Pure functions and small state objects; no bus, no clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shared.geometry import normalize_angle


@dataclass(frozen=True)
class Limits:
    v_max: float
    w_max: float


def clamp_command(v: float, w: float, limits: Limits) -> tuple[float, float, bool]:
    """The command within the robot's limits, and whether it had to be clamped."""
    cv = min(max(v, -limits.v_max), limits.v_max)
    cw = min(max(w, -limits.w_max), limits.w_max)
    return cv, cw, (cv != v or cw != w)


def watchdog_expired(last_cmd_t: float | None, now: float, timeout: float) -> bool:
    """True when no command arrived for `timeout` seconds: the base stops by itself."""
    return last_cmd_t is None or now - last_cmd_t > timeout


def bumper_allows(v: float, pressed: np.ndarray, angles: np.ndarray, cone: float = math.radians(75.0)) -> bool:
    """A translation may not push toward a pressed bumper segment (§4.1: tactile sensors are the last resort).

    A synchro drive moves along its heading, so a segment at robot-frame angle a is approached when the
    direction of travel lies within `cone` of it. Sliding past a segment pressed at the side, backing
    away, and turning on the spot (the body is round) are all allowed: a visitor leaning on the robot's
    flank must not freeze it.
    """
    if not pressed.any() or v == 0.0:
        return True
    travel = 0.0 if v > 0 else math.pi
    off = np.abs((angles[pressed] - travel + math.pi) % (2 * math.pi) - math.pi)
    return bool(np.all(off >= cone))


class Odometer:
    """Dead reckoning from cumulative encoder counts of the translation and rotation motors."""

    def __init__(self, ticks_per_m: float, ticks_per_rad: float, v_limit: float = 1.5,
                 w_limit: float = 3.0, slack_m: float = 0.02, slack_rad: float = 0.05) -> None:
        self.ticks_per_m = ticks_per_m
        self.ticks_per_rad = ticks_per_rad
        # a report implying more than these speeds is an encoder fault, not motion
        self.v_limit, self.w_limit = v_limit, w_limit
        self.slack_m, self.slack_rad = slack_m, slack_rad
        self.x = self.y = self.theta = 0.0
        self.v = self.w = 0.0
        self._last: tuple[int, int] | None = None
        self._last_t: float | None = None
        self.rejected = 0

    def update(self, trans_ticks: int, rot_ticks: int, t: float) -> bool:
        """Integrate one report; False (and nothing changes) if the counts jump beyond physical limits."""
        if self._last is None:
            self._last, self._last_t = (trans_ticks, rot_ticks), t
            return True
        ds = (trans_ticks - self._last[0]) / self.ticks_per_m
        dth = (rot_ticks - self._last[1]) / self.ticks_per_rad
        dt = t - self._last_t
        if (dt < 0 or abs(ds) > self.v_limit * dt + self.slack_m
                or abs(dth) > self.w_limit * dt + self.slack_rad):
            self.rejected += 1
            self._last, self._last_t = (trans_ticks, rot_ticks), t   # resynchronise, do not integrate
            return False
        # the arc is approximated by a step along the mean heading of the interval
        mid = self.theta + 0.5 * dth
        self.x += ds * math.cos(mid)
        self.y += ds * math.sin(mid)
        self.theta = float(normalize_angle(self.theta + dth))
        if dt > 0:
            self.v, self.w = ds / dt, dth / dt
        self._last, self._last_t = (trans_ticks, rot_ticks), t
        return True
