"""detection node (§3.1.7, §5.3): localize.beams (the inverse entropy gain filter's unexpected readings, with
the pose they were taken from) in, detection.people out every scan; the horn (interaction.sound) when a person
blocks the way and progress fails, and meanwhile the camera head along the desired direction of travel
(interaction.pantilt "travel", a passing directive: task control's tracking returns after it).
plan.path says where the way is."""

from __future__ import annotations

import math
from collections import deque
from typing import ClassVar, Literal

import numpy as np
from pydantic import Field

from services.detection.core import ClearanceLookup, HornTrigger, ProgressMonitor, in_the_way, unexpected_endpoints
from shared.bus import Bus
from shared.clock import Clock
from shared.config import Settings
from shared.geometry import travel_direction
from shared.messages import BeamLabels, DetectedPeople, PanTiltRequest, PlanPath, Pose, SoundRequest
from shared.museum import load_museum, museum_path
from shared.node import Node, on
from shared.people import PeopleParams, PeopleTracker, people_from_endpoints
from shared.robot import DEFAULT_ROBOT


class DetectionSettings(Settings):
    env_prefix: ClassVar[str] = "RHINO_DETECTION_"
    side: Literal["onboard", "offboard"] = "offboard"
    gamma: float | None = Field(None, ge=0, le=10, description="also count ΔH > γ with P_short > 1/2 "
                                "(None: localize's unexpected-obstacle labels only)")
    p_short_min: float | None = Field(0.9, ge=0.5, le=1.0, description="also count readings shorter than the "
                                      "map allows with this probability (None: labels only)")
    wall_margin_m: float = Field(0.12, ge=0, le=1, description="endpoints this close to a solid of the museum "
                                 "file are that solid")
    horn_interval_s: float = Field(15.0, gt=0, le=3600, description="at most one horn per person this often")
    way_ahead_m: float = Field(2.0, gt=0, le=10, description="people this far along the path are in the way")
    way_width_m: float = Field(0.75, gt=0, le=5, description="... if this close to the path")
    progress_window_s: float = Field(0.5, gt=0, le=30, description="the progress criterion's window")
    min_progress_m: float = Field(0.2, ge=0, le=10, description="gained less along the path: no progress")
    look_s: float = Field(3.0, gt=0, le=60, description="the head looks along the way this long per blockage")
    path_stale_s: float = Field(6.0, gt=0, le=60, description="an older plan.path does not count")
    keep_s: float = Field(1.5, gt=0, le=30, description="a person unseen this long is forgotten")


SETTINGS = DetectionSettings


class DetectionNode(Node):
    name = "detection"

    def __init__(self, bus: Bus, clock: Clock, settings: DetectionSettings | None = None) -> None:
        super().__init__(bus, clock)
        self.settings = s = settings or DetectionSettings()
        self.museum = load_museum(museum_path(s.museum))
        self.clearance = ClearanceLookup(self.museum)
        self.people_params = PeopleParams(keep_s=s.keep_s)
        self.tracker = PeopleTracker(self.people_params)
        self.progress = ProgressMonitor(s.progress_window_s, s.min_progress_m)
        self.horn = HornTrigger(s.horn_interval_s)
        self.max_range = DEFAULT_ROBOT.laser.max_range
        self.path: PlanPath | None = None
        self.last_way: tuple[float, np.ndarray] | None = None
        self.latest: DetectedPeople | None = None
        self.blocked_since: float | None = None
        self.look_until = -math.inf
        self.horns: deque[dict] = deque(maxlen=50)
        self.counts = {"scans": 0, "detections": 0, "horns": 0, "blocked_scans": 0, "rejected_scans": 0}
        self.started_t: float | None = None

    async def setup(self) -> None:
        self.started_t = self.clock.now()

    @on("plan.path", latest_only=True)
    def on_path(self, msg: PlanPath) -> None:
        self.path = msg

    def _way(self, now: float) -> np.ndarray | None:
        """The path the robot wants to take: the current one, or while the planner has none for a moment
        (a person just closed the way: unreachable, replanning) the last one, if recent."""
        p, stale = self.path, self.settings.path_stale_s
        if p is None:
            return None
        if p.state == "ok" and len(p.points) >= 1:
            self.last_way = (p.t, p.points)
            return p.points if now - p.t <= stale else None
        if p.state in ("unreachable", "planning", "stale_map") and self.last_way is not None \
                and now - self.last_way[0] <= stale:
            return self.last_way[1]
        return None

    @on("localize.beams", latest_only=True)
    async def on_beams(self, msg: BeamLabels) -> None:
        n = len(msg.ranges)
        if len(msg.angles) != n or len(msg.labels) != n:
            self.counts["rejected_scans"] += 1
            self.log.warning("beams %d: %d ranges, %d angles, %d labels: skipped", msg.scan_seq, n,
                             len(msg.angles), len(msg.labels))
            return
        s = self.settings
        pose = (msg.pose.x, msg.pose.y, msg.pose.theta)
        pts = unexpected_endpoints(msg.ranges, msg.angles, msg.labels, msg.entropy_gain, msg.p_short, pose,
                                   s.gamma, self.max_range, s.p_short_min)
        if len(pts) and s.wall_margin_m > 0:
            pts = pts[self.clearance.at_least(pts, s.wall_margin_m)]
        found, size = people_from_endpoints(pts, pose[:2], self.people_params, with_size=True)
        self.tracker.update(msg.t, found, size)
        tracks, ids = self.tracker.tracks()
        self.counts["scans"] += 1
        self.counts["detections"] += len(tracks)
        way = self._way(msg.t)
        direction = None
        if way is not None:
            d = travel_direction(way, pose)
            direction = pose[2] if d is None else d
        self.progress.add(msg.t, pose, direction)
        blocking = in_the_way(tracks[:, :2], pose, way, s.way_ahead_m, s.way_width_m) if way is not None \
            else np.zeros(len(tracks), dtype=bool)
        failing = self.progress.failing(msg.t)
        blocked = bool(blocking.any()) and failing
        self.counts["blocked_scans"] += blocked
        if blocked and self.blocked_since is None:
            self.blocked_since = msg.t
        elif not blocked:
            self.blocked_since = None
        out = DetectedPeople(t=msg.t, tracks=tracks, ids=ids, scan_seq=msg.scan_seq,
                             pose=Pose(x=pose[0], y=pose[1], theta=pose[2]), blocking=blocked)
        self.latest = out
        await self.publish("detection.people", out)
        due = self.horn.decide(msg.t, ids, tracks[:, :2], blocking, failing)
        if due:
            self.counts["horns"] += 1
            self.horns.append({"t": msg.t, "ids": due, "progress": self.progress.progress(msg.t)})
            # stamped with the scan's time: the interval counts in the time of the data (a late scan is late)
            await self.publish("interaction.sound", SoundRequest(t=msg.t, name="horn", id=f"horn-{due[0]}"))
        if blocked and self.clock.now() >= self.look_until - 0.5 * s.look_s:
            # §5.3: during all this the cameras indicate the desired direction of travel
            self.look_until = self.clock.now() + s.look_s
            await self.publish("interaction.pantilt", PanTiltRequest(t=self.clock.now(), mode="travel",
                                                                     for_s=s.look_s))

    def people_view(self) -> dict:
        d = self.latest
        if d is None:
            return {"t": None, "people": [], "blocking": False}
        keys = ("x", "y", "vx", "vy", "still_s", "confidence")
        return {"t": d.t, "scan_seq": d.scan_seq, "blocking": d.blocking,
                "people": [{"id": int(i), **{k: float(v) for k, v in zip(keys, row, strict=True)}}
                           for i, row in zip(d.ids, d.tracks, strict=True)]}

    def figures(self) -> dict:
        up = self.clock.now() - (self.started_t if self.started_t is not None else self.clock.now())
        return {**self.counts, "detections_per_s": round(self.counts["detections"] / up, 3) if up > 0 else 0.0,
                "tracks": int(self.tracker.confirmed().sum()), "tracks_created": self.tracker.created,
                "objects": int(self.tracker.objects().sum()),
                "horns_suppressed": self.horn.suppressed,
                "clearance_exact_points": self.clearance.exact_points, "last_horns": list(self.horns)[-5:],
                "blocked_since": self.blocked_since}

    def report(self) -> dict:
        r = super().report()
        r.update(self.counts)
        r["tracks_created"] = self.tracker.created
        return r


def make_node(bus: Bus, clock: Clock, settings: DetectionSettings | None = None) -> DetectionNode:
    return DetectionNode(bus, clock, settings)
