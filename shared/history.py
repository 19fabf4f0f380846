"""Time-stamped poses (odometry or beliefs) for lookup by time: one history for every module that must
know where the robot was at a reading's instant (§3.2.1: a scan mapped at the pose of its own time; the
laser stamping a scan with the odometry at its time)."""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass


@dataclass(frozen=True)
class PoseEstimate:
    """A pose at time t (s); `entropy` of the belief it came from (0 for odometry)."""

    t: float
    x: float
    y: float
    theta: float
    entropy: float = 0.0


class PoseHistory:
    """Poses oldest first, at most `horizon` s and `max_len` entries. A pose older than the newest is
    dropped, unless it is more than `restart_gap` s older: then its source restarted (a new time line)
    and the history starts again rather than mix two."""

    def __init__(self, horizon: float = 10.0, max_len: int = 400, restart_gap: float = 1.0) -> None:
        self.horizon = horizon
        self.max_len = max_len
        self.restart_gap = restart_gap
        self._t: list[float] = []
        self._p: list[PoseEstimate] = []

    def __len__(self) -> int:
        return len(self._p)

    def add(self, p: PoseEstimate) -> None:
        if self._t and p.t < self._t[-1]:
            if self._t[-1] - p.t > self.restart_gap:
                self._t.clear()
                self._p.clear()
            else:
                return
        self._t.append(p.t)
        self._p.append(p)
        drop = 0
        while drop < len(self._t) and (self._t[drop] < p.t - self.horizon or len(self._t) - drop > self.max_len):
            drop += 1
        if drop:
            del self._t[:drop]
            del self._p[:drop]

    def latest(self) -> PoseEstimate | None:
        return self._p[-1] if self._p else None

    def nearest(self, t: float) -> PoseEstimate | None:
        """The entry closest in time to t."""
        if not self._p:
            return None
        i = bisect.bisect_left(self._t, t)
        cands = [j for j in (i - 1, i) if 0 <= j < len(self._p)]
        return self._p[min(cands, key=lambda j: abs(self._t[j] - t))]

    def interpolate(self, t: float) -> PoseEstimate | None:
        """Linear interpolation at t (clamped to the ends), angles along the short way."""
        if not self._p:
            return None
        i = bisect.bisect_left(self._t, t)
        if i == 0:
            return self._p[0]
        if i >= len(self._p):
            return self._p[-1]
        a, b = self._p[i - 1], self._p[i]
        f = 0.0 if b.t == a.t else (t - a.t) / (b.t - a.t)
        dth = math.remainder(b.theta - a.theta, 2 * math.pi)
        return PoseEstimate(t, a.x + f * (b.x - a.x), a.y + f * (b.y - a.y),
                            math.remainder(a.theta + f * dth, 2 * math.pi), a.entropy)
