"""The on-board interface's logic (§5.1, §5.3, Table 5): what the buttons, sounds and the camera head are
asked to do, validated, and turned into hardware commands. Pure: no bus, no clock.

The camera head follows one directive at a time: `track` keeps it on a world point while the robot moves
(panTiltSetTrackPoint, the next exhibit), `hold` keeps a direction relative to the robot, `travel` points
along the planner's desired direction of travel (§5.3: "during all this, the robot uses its cameras to
indicate the desired direction of travel"). A directive with `for_s` passes: the previous one returns after.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shared.errors import InvalidInput
from shared.geometry import angle_diff, compose, relative
from shared.history import PoseEstimate as TimedPose
from shared.history import PoseHistory
from shared.hmi import HEAD_LIMITS, SOUNDS, STOP, HeadLimits, sound_names
from shared.messages import BUTTON_COLOURS, PanTiltRequest, SayRequest, SoundRequest, SpeakerCommand
from shared.speech import speech_seconds

PRIORITY_SPEECH = 2


def validate_colour(colour: str) -> str:
    """A button colour of the robot's four (Fig. 23), else InvalidInput."""
    if colour not in BUTTON_COLOURS:
        raise InvalidInput(f"colour: expected one of {list(BUTTON_COLOURS)}, got {colour!r}", field="colour")
    return colour


def sound_command(req: SoundRequest, now: float) -> SpeakerCommand:
    """The speaker command for interaction.sound (a catalogue sound or "stop"), else InvalidInput."""
    if req.name == STOP:
        return SpeakerCommand(t=now, action="stop", id=req.id)
    snd = SOUNDS.get(req.name)
    if snd is None:
        raise InvalidInput(f"name: expected one of {list(sound_names())}, got {req.name!r}", field="name")
    pr = snd.priority if req.priority is None else req.priority
    if not 0 <= pr <= 9:
        raise InvalidInput(f"priority: expected 0..9, got {pr}", field="priority")
    return SpeakerCommand(t=now, kind=snd.kind, name=snd.name, seconds=snd.seconds, priority=pr, loops=snd.loops,
                          id=req.id)


def say_command(req: SayRequest, now: float) -> SpeakerCommand:
    """The speaker command that speaks a text for shared.speech.speech_seconds(text)."""
    if not req.text.strip():
        raise InvalidInput("text: expected words to speak, got an empty text", field="text")
    return SpeakerCommand(t=now, kind="speech", name="speech", text=req.text, seconds=speech_seconds(req.text),
                          priority=PRIORITY_SPEECH, id=req.id)


def validate_pantilt(req: PanTiltRequest, limits: HeadLimits = HEAD_LIMITS) -> PanTiltRequest:
    """A directive the head can follow: finite numbers, a point to track, a direction within its range."""
    def bad(field: str, why: str) -> InvalidInput:
        return InvalidInput(f"{field}: {why}", field=field)

    if not math.isfinite(req.tilt) or not limits.tilt_min <= req.tilt <= limits.tilt_max:
        raise bad("tilt", f"expected a finite angle in [{limits.tilt_min:.3f}, {limits.tilt_max:.3f}] rad, "
                          f"got {req.tilt!r}")
    if req.mode == "track":
        for name in ("x", "y"):
            v = getattr(req, name)
            if v is None or not math.isfinite(v):
                raise bad(name, f"expected a finite world coordinate to track, got {v!r}")
    elif req.mode == "hold":
        pan = 0.0 if req.pan is None else req.pan
        if not math.isfinite(pan) or not limits.pan_min <= pan <= limits.pan_max:
            raise bad("pan", f"expected a finite angle in [{limits.pan_min:.3f}, {limits.pan_max:.3f}] rad, "
                             f"got {req.pan!r}")
    if req.for_s is not None and not math.isfinite(req.for_s):
        raise bad("for_s", f"expected a finite duration, got {req.for_s!r}")
    return req


@dataclass
class HeadTarget:
    pan: float
    tilt: float
    reachable: bool      # False: the wanted direction lies outside the head's range and was clipped
    mode: str


class HeadDirector:
    """The directive the camera head follows and the angles it asks for (§5.1 track, §5.3 travel)."""

    def __init__(self, limits: HeadLimits = HEAD_LIMITS) -> None:
        self.limits = limits
        # until told otherwise the head shows where the robot is going (along the path, else straight ahead)
        self.base = PanTiltRequest(t=0.0, mode="travel")
        self.passing: PanTiltRequest | None = None
        self.passing_until = -math.inf

    def set(self, req: PanTiltRequest, now: float) -> None:
        """Follow a validated directive from now on (a passing one only for req.for_s seconds)."""
        validate_pantilt(req, self.limits)
        if req.for_s is not None:
            self.passing, self.passing_until = req, now + req.for_s
        else:
            self.base, self.passing, self.passing_until = req, None, -math.inf

    def active(self, now: float) -> PanTiltRequest:
        if self.passing is not None and now <= self.passing_until:
            return self.passing
        self.passing = None
        return self.base

    def target(self, now: float, pose: tuple[float, float, float] | None, travel: float | None) -> HeadTarget | None:
        """The head angles the active directive wants with the robot at `pose` and the desired direction of
        travel `travel` (world, rad; None unknown); None while a world-frame directive has no pose."""
        d = self.active(now)
        if d.mode == "hold":
            pan = 0.0 if d.pan is None else d.pan
        else:
            if pose is None:
                return None
            if d.mode == "track":
                bearing = math.atan2(d.y - pose[1], d.x - pose[0])
            else:
                bearing = pose[2] if travel is None else travel
            pan = float(angle_diff(bearing, pose[2]))
        cp, ct = self.limits.clip(pan, d.tilt)
        return HeadTarget(cp, ct, abs(cp - pan) < 1e-9, d.mode)


class PoseEstimate:
    """The robot's map pose now: the last localize.belief pose moved on by the odometry since (smooth
    between the belief's updates, like the paper's position tracking between scans). The odometry it is
    moved on from is the odometry at the belief's own instant (interpolated), not at its arrival: a belief
    comes a scan's processing and the bus's transit late, and paired with the odometry at its arrival it
    puts the robot where it was then (turning at 1 rad/s, 0.3 s late: the head 17° off what it tracks)."""

    def __init__(self, horizon_s: float = 5.0) -> None:
        self.belief: np.ndarray | None = None
        self.belief_t: float | None = None
        self.odom_at_belief: np.ndarray | None = None
        self.odom: np.ndarray | None = None
        self.history = PoseHistory(horizon=horizon_s)

    def _odom_at(self, t: float | None) -> np.ndarray | None:
        if self.odom is None:
            return None
        h = self.history.interpolate(t) if t is not None else None
        return self.odom.copy() if h is None else np.array([h.x, h.y, h.theta])

    def on_belief(self, pose: tuple[float, float, float], t: float | None = None) -> None:
        """A belief of time t (None: of now)."""
        self.belief = np.asarray(pose, dtype=np.float64)
        self.belief_t = t
        self.odom_at_belief = self._odom_at(t)

    def on_odom(self, pose: tuple[float, float, float], t: float | None = None) -> None:
        """Odometry of time t (None: kept as the latest only, not for looking up a belief's instant)."""
        self.odom = np.asarray(pose, dtype=np.float64)
        if t is not None:
            self.history.add(TimedPose(t, *self.odom.tolist()))
        if self.belief is not None and self.odom_at_belief is None:
            self.odom_at_belief = self._odom_at(self.belief_t)

    def now(self) -> tuple[float, float, float] | None:
        if self.belief is None:
            return None
        if self.odom is None or self.odom_at_belief is None:
            return tuple(float(v) for v in self.belief)
        p = compose(self.belief, relative(self.odom_at_belief, self.odom))
        return float(p[0]), float(p[1]), float(p[2])
