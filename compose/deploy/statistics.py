"""The deployment's figures (paper §6, Table 6 and more): pure accumulators fed by the runner.

What happened physically comes from the simulator's truth (distance, speed, collisions, hazard entries,
the localization error); what became of the requests comes from the task control's journal on the bus
(a request made during a battery change is refused by tasks, journalled failed with that reason) and, for
the requests web_position turned away itself (409 out_of_service while tasks.state says the operator paused
tasks), from the runner (`Requests.refuse`). The served ratio is given both ways: with every failure (Table 6
counted the five requests lost to battery changes among its six) and with the failures other than battery
changes only (the issue's target: served >= 99.75 %, failures only for battery changes).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

MOVING = 0.05            # m/s: the robot counts as moving above this (Table 6's "mean speed while moving")
TOWARD = 0.05            # m/s: a person contact is the robot's doing if it drove toward them faster than this
SAME_CONTACT_S = 1.0     # contacts with one object closer in time than this are one collision
LOST_M = 1.0             # localization error above this ...
LOST_S = 3.0             # ... for this long: lost
FOUND_M = 0.5            # recovered once the error is below this again
INVISIBLE = ("glass", "plate")   # §3.2: obstacles the sensors cannot see
TRUTH_MATCH_S = 0.15
PLOT_EVERY_S = 1.0       # s between the trajectory samples kept for the report's plots
RECENT_SAMPLES = 200     # truth samples kept to match beliefs against (20 s at 10 Hz)
# local detours (§5.3 (2)): colli drives on although the straight way to its target is blocked by what the
# sensors see (laser, sonar, infrared, tactile, predicted people; not the map's solids the path goes round)
SENSED_KINDS = (0, 1, 2, 3, 6)   # colli.core's LASER, SONAR, INFRARED, TACTILE, PREDICTED
LOCAL_REACH = 2.0        # m of the way to the target looked at
LOCAL_CLEARANCE = 0.31   # m from the way's line: the robot's radius (0.26 m) and a margin
LOCAL_MIN_S = 0.5        # s of driving round it before it counts ...
LOCAL_GAP_S = 1.0        # ... and s of a clear way that end the detour


def who_moved(c: dict) -> str:
    """"robot" if it drove into the contact (forward, and toward it faster than the other came), else "other"."""
    rt, ot, v = c.get("robot_toward", 0.0), c.get("other_toward", 0.0), c.get("robot_v", 0.0)
    return "robot" if v > TOWARD and rt > TOWARD and rt >= ot else "other"


def collisions(contacts: list[dict]) -> list[dict]:
    """Contacts merged into collisions: one per object and touching episode (SAME_CONTACT_S apart at most)."""
    last: dict[tuple[str, str], float] = {}
    out = []
    for c in sorted(contacts, key=lambda c: c["t"]):
        key = (c["what"], str(c["id"]))
        if key in last and c["t"] - last[key] <= SAME_CONTACT_S:
            last[key] = c["t"]
            continue
        last[key] = c["t"]
        out.append({**c, "by": who_moved(c)})
    return out


def collision_table(cols: list[dict]) -> dict:
    """Collisions by kind; people only when the robot moved toward them (the paper's count), stools only
    unless a visitor carried one into the robot (it came toward the robot faster than the robot toward it)."""
    kinds = {"glass": 0, "plate": 0, "person": 0, "wall": 0, "stool": 0, "exhibit": 0}
    people_by_them = stools_by_them = 0
    for c in cols:
        if c["what"] == "person" and c["by"] != "robot":
            people_by_them += 1
            continue
        ot = c.get("other_toward", 0.0)
        if c["what"] == "stool" and ot > TOWARD and ot > c.get("robot_toward", 0.0):
            stools_by_them += 1
            continue
        kinds[c["what"]] = kinds.get(c["what"], 0) + 1
    return {**kinds, "person_walked_into_robot": people_by_them, "stool_carried_into_robot": stools_by_them}


def robot_collisions(table: dict) -> int:
    """The collisions of a collision_table that were the robot's doing (not those others brought about)."""
    return sum(v for k, v in table.items() if not k.endswith("_into_robot"))


def way_blocked(target: tuple[float, float] | None, obstacles: np.ndarray, kinds: np.ndarray,
                clearance: float = LOCAL_CLEARANCE, reach: float = LOCAL_REACH) -> bool:
    """Whether the straight way from the robot to its target (robot frame, m) passes within `clearance` of a
    sensed obstacle point (within `reach` ahead)."""
    if target is None or len(obstacles) == 0:
        return False
    d = math.hypot(target[0], target[1])
    if d < 1e-6:
        return False
    ux, uy = target[0] / d, target[1] / d
    pts = np.asarray(obstacles, dtype=np.float64)[np.isin(np.asarray(kinds), SENSED_KINDS)]
    if not len(pts):
        return False
    along = pts[:, 0] * ux + pts[:, 1] * uy
    across = np.abs(pts[:, 1] * ux - pts[:, 0] * uy)
    ahead = (along > 0.0) & (along < min(d, reach))
    return bool(np.any(ahead & (across < clearance)))


@dataclass
class Detours:
    """Local detours (colli drives round what blocks its way, §5.3 (2)) and global ones (the planner's path
    round a way now closed, plan.path.detour, §5.3 (3)), counted apart."""

    local: int = 0
    global_: int = 0
    _since: float | None = None      # the local detour under way: since when the way is blocked
    _last: float = -math.inf         # when it was last seen blocked
    _counted: bool = False
    _plan_detour: bool = False

    def colli(self, t: float, v: float, blocked: bool) -> None:
        """One colli.state: the chosen speed and whether the straight way to the target is blocked."""
        if not (blocked and v > MOVING):
            return
        if self._since is None or t - self._last > LOCAL_GAP_S:
            self._since, self._counted = t, False
        self._last = t
        if not self._counted and t - self._since >= LOCAL_MIN_S:
            self.local += 1
            self._counted = True

    def plan(self, detour: bool) -> None:
        """One plan.path: a new global detour where its flag rises."""
        self.global_ += detour and not self._plan_detour
        self._plan_detour = detour


@dataclass
class LocTrack:
    """Localization error against the truth over time: mean, p99, times lost and recovered."""

    errors: list[float] = field(default_factory=list)
    times: list[float] = field(default_factory=list)
    lost: int = 0
    recovered: int = 0
    _above_since: float | None = None
    _is_lost: bool = False

    def add(self, t: float, err: float) -> None:
        self.errors.append(err)
        self.times.append(t)
        if err > LOST_M:
            if self._above_since is None:
                self._above_since = t
            if not self._is_lost and t - self._above_since >= LOST_S:
                self._is_lost = True
                self.lost += 1
        else:
            self._above_since = None
            if self._is_lost and err < FOUND_M:
                self._is_lost = False
                self.recovered += 1

    def summary(self) -> dict:
        e = np.asarray(self.errors)
        if not len(e):
            return {"samples": 0, "mean_cm": None, "p99_cm": None, "max_cm": None, "times_lost": 0, "recovered": 0}
        return {"samples": int(len(e)), "mean_cm": round(float(e.mean()) * 100, 3),
                "p99_cm": round(float(np.percentile(e, 99)) * 100, 3), "max_cm": round(float(e.max()) * 100, 3),
                "times_lost": self.lost, "recovered": self.recovered, "lost_at_end": self._is_lost}


@dataclass
class Motion:
    """The truth's trajectory: distance, speed while moving; a sample per second kept for the plots (an 8-hour
    day: 28,800) and the last RECENT_S of samples to match beliefs against."""

    t: list[float] = field(default_factory=list)
    x: list[float] = field(default_factory=list)
    y: list[float] = field(default_factory=list)
    theta: list[float] = field(default_factory=list)
    v: list[float] = field(default_factory=list)
    distance: float = 0.0
    max_speed: float = 0.0
    moving_s: float = 0.0
    recent: deque = field(default_factory=lambda: deque(maxlen=RECENT_SAMPLES))   # (t, x, y, theta)
    by_mode: dict = field(default_factory=dict)    # colli's speed mode -> [s moving, m driven while moving]
    _last_t: float | None = None
    _kept_t: float = -math.inf

    def add(self, t: float, x: float, y: float, theta: float, v: float, odometer: float, mode: str = "") -> None:
        """One truth sample; `mode` the speed mode colli drives in (guide, web, ...), for the speed by mode."""
        if self._last_t is not None and abs(v) > MOVING:
            self.moving_s += t - self._last_t
            m = self.by_mode.setdefault(mode or "?", [0.0, 0.0])
            m[0] += t - self._last_t
            m[1] += odometer - self.distance
        self._last_t = t
        self.distance = odometer
        self.max_speed = max(self.max_speed, abs(v))
        self.recent.append((t, x, y, theta))
        if t - self._kept_t >= PLOT_EVERY_S - 1e-9:
            self._kept_t = t
            self.t.append(t)
            self.x.append(x)
            self.y.append(y)
            self.theta.append(theta)
            self.v.append(v)

    def pose_at(self, t: float) -> tuple[float, float, float] | None:
        """The truth's pose nearest to t among the recent samples (None if none within TRUTH_MATCH_S)."""
        best = None
        for s in reversed(self.recent):
            if best is None or abs(s[0] - t) < abs(best[0] - t):
                best = s
            if s[0] < t - TRUTH_MATCH_S:
                break
        if best is None or abs(best[0] - t) > TRUTH_MATCH_S:
            return None
        return best[1], best[2], best[3]

    def summary(self) -> dict:
        mean = self.distance / self.moving_s if self.moving_s > 0 else None
        by_mode = {k: {"moving_s": round(s, 2), "distance_m": round(d, 3),
                       "mean_speed_mps": round(d / s, 4) if s > 0 else None}
                   for k, (s, d) in sorted(self.by_mode.items())}
        return {"distance_m": round(self.distance, 3), "max_speed_mps": round(self.max_speed, 4),
                "mean_speed_mps": round(mean, 4) if mean is not None else None,
                "moving_s": round(self.moving_s, 2), "by_mode": by_mode}


def request_outcome(rec: dict) -> tuple[str, str]:
    """What became of one request record of the task control's journal: (served | failed | open, reason)."""
    items, reasons = rec.get("items", {}), rec.get("reasons", {})
    states = list(items.values())
    if rec.get("cancelled") or "cancelled" in states:
        return "failed", "cancelled"
    if any(s in ("pending", "scheduled", "visiting") for s in states):
        return "open", ""
    skipped = [k for k, s in items.items() if s == "skipped"]
    if skipped:
        return "failed", reasons.get(skipped[0], "skipped") or "skipped"
    return "served", ""


def served_ratio(served: int, failed: int, excused: int = 0) -> float | None:
    """Requests served over those served or failed, the `excused` failures (battery changes) left out of both."""
    done = served + failed - excused
    return round(served / done, 6) if done > 0 else None


@dataclass
class Requests:
    """Every request of the day by id: where it came from, when, and its latest state in the journal; and the
    requests web_position refused before they reached tasks (409 out_of_service: a battery change)."""

    records: dict[str, dict] = field(default_factory=dict)
    refused: dict[str, dict] = field(default_factory=dict)      # never queued: web_position's 409 (battery change)
    timeline: list[tuple[float, str, str]] = field(default_factory=list)   # (t, id, what) for the plot
    _outcome: dict[str, str] = field(default_factory=dict)

    def refuse(self, t: float, rid: str, origin: str, reason: str, user: str = "") -> None:
        """A request turned away before tasks saw it (web_position's 409 with tasks' out-of-service reason)."""
        self.refused[rid] = {"t": t, "origin": origin, "reason": reason, "user": user}
        self.timeline.append((t, rid, "refused"))

    def journal(self, t: float, snapshot: dict) -> None:
        for rec in snapshot.get("queue", {}).get("records", []):
            rid = rec.get("id")
            if not rid:
                continue
            self.records[rid] = rec
            out, _ = request_outcome(rec)
            if self._outcome.get(rid) != out:
                if rid not in self._outcome:
                    self.timeline.append((float(rec.get("t", t)), rid, "queued"))
                if out != "open":
                    self.timeline.append((t, rid, out))
                self._outcome[rid] = out

    def counts(self) -> tuple[int, int]:
        """(served, failed) so far, the refused ones among the failed (the progress bar's running counts)."""
        served = sum(1 for r in self._outcome.values() if r == "served")
        return served, sum(1 for r in self._outcome.values() if r == "failed") + len(self.refused)

    def summary(self, excused: tuple[str, ...] = ()) -> dict:
        """Served / failed by origin and reason; `excused`: the failure reasons the target allows (battery
        change), left out of `served_ratio_excused` (`served_ratio` counts every failure, as Table 6 did)."""
        by: dict[str, dict] = {}
        reasons: dict[str, int] = {}
        explained: set[tuple[str, str]] = set()
        for rec in self.records.values():
            origin = rec.get("origin", "?")
            out, why = request_outcome(rec)
            d = by.setdefault(origin, {"served": 0, "failed": 0, "open": 0})
            d[out] += 1
            if out == "failed":
                reasons[why] = reasons.get(why, 0) + 1
            for k, s in rec.get("items", {}).items():
                if s == "explained":
                    explained.add((k, str(rec.get("done_t", {}).get(k))))
        for r in self.refused.values():
            d = by.setdefault(r["origin"], {"served": 0, "failed": 0, "open": 0})
            d["failed"] += 1
            reasons[r["reason"]] = reasons.get(r["reason"], 0) + 1
        served = sum(d["served"] for d in by.values())
        failed = sum(d["failed"] for d in by.values())
        n_excused = sum(n for why, n in reasons.items() if why in excused)
        return {"by_origin": dict(sorted(by.items())), "served": served, "failed": failed,
                "failed_excused": n_excused, "refused_before_tasks": len(self.refused),
                "open_at_end": sum(d["open"] for d in by.values()),
                "served_ratio": served_ratio(served, failed),
                "served_ratio_excused": served_ratio(served, failed, n_excused),
                "failed_reasons": dict(sorted(reasons.items())), "items_explained": len(explained)}
