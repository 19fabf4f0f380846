"""Statistics of a simulated deployment (the paper's §6 figures): it may read the ground truth.

A node like any other, but on the evaluation side: it reads `sim.truth` and what the robot's
modules publish, and summarises distance travelled, collisions by what was hit, hazard entries and,
once localization runs, the error of the robot's belief against the truth.
"""

from __future__ import annotations

import bisect
import math

import numpy as np

from shared.bus import Bus
from shared.geometry import angle_diff
from shared.messages import Belief, Truth
from shared.node import Node, on


class Statistics(Node):
    name = "statistics"

    def __init__(self, bus: Bus, clock=None) -> None:
        super().__init__(bus, clock if clock is not None else bus.clock)
        self.truth_t: list[float] = []
        self.truth_pose: list[tuple[float, float, float]] = []
        self.contacts: list[dict] = []
        self.hazards: list[dict] = []
        self.distance = 0.0
        self.max_speed = 0.0
        self.loc_err: list[float] = []
        self.loc_err_theta: list[float] = []
        self.beliefs = 0
        self.reinitialized = 0

    @on("sim.truth", start="all")
    def on_truth(self, msg: Truth) -> None:
        self.truth_t.append(msg.t)
        self.truth_pose.append((msg.pose.x, msg.pose.y, msg.pose.theta))
        self.contacts += [c.model_dump() for c in msg.contacts]
        self.hazards += [h.model_dump() for h in msg.hazards]
        self.distance = msg.distance
        self.max_speed = max(self.max_speed, abs(msg.v))

    def truth_at(self, t: float) -> tuple[float, float, float] | None:
        i = bisect.bisect_left(self.truth_t, t)
        best = None
        for j in (i - 1, i):
            if 0 <= j < len(self.truth_t) and (best is None or abs(self.truth_t[j] - t) < abs(self.truth_t[best] - t)):
                best = j
        if best is None or abs(self.truth_t[best] - t) > 0.15:
            return None
        return self.truth_pose[best]

    @on("localize.belief", start="all")
    def on_belief(self, msg: Belief) -> None:
        self.beliefs += 1
        self.reinitialized += int(msg.reinitialized)
        truth = self.truth_at(msg.t)
        if truth is None:
            return
        self.loc_err.append(math.hypot(msg.pose.x - truth[0], msg.pose.y - truth[1]))
        self.loc_err_theta.append(abs(float(angle_diff(msg.pose.theta, truth[2]))))

    def summary(self) -> dict:
        by_what: dict[str, int] = {}
        for c in self.contacts:
            by_what[c["what"]] = by_what.get(c["what"], 0) + 1
        km = self.distance / 1000.0
        out = {"distance_m": round(self.distance, 6), "max_speed_mps": round(self.max_speed, 6),
               "collisions": dict(sorted(by_what.items())), "collisions_total": len(self.contacts),
               "collisions_per_km": round(len(self.contacts) / km, 6) if km > 0 else None,
               "hazard_entries": len(self.hazards), "truth_samples": len(self.truth_t)}
        if self.beliefs:
            e = np.asarray(self.loc_err) if self.loc_err else np.zeros(0)
            out["localization"] = {
                "beliefs": self.beliefs, "reinitialized": self.reinitialized,
                "mean_err_cm": round(float(e.mean()) * 100, 4) if e.size else None,
                "max_err_cm": round(float(e.max()) * 100, 4) if e.size else None,
                "mean_err_deg": round(math.degrees(float(np.mean(self.loc_err_theta))), 4) if e.size else None}
        return out
