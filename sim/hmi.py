"""The robot's on-board interface hardware (§5.1, Fig. 23): four buttons with lamps, a speaker, the screen
and the pan-tilt camera head, simulated like the motors.

In (on the on-board bus, from the interaction service): `hw.lamps` (which buttons are lit), `hw.screen`
(what the screen shows), `hw.speaker.cmd` (play a clip or stop), `hw.pantilt.cmd` (where the head should
point). Out: `hw.buttons` (a press), `hw.speaker` (what plays, on every change and every second) and
`hw.pantilt` (the head's angles, at a steady rate). The head has its own limits and speed; the speaker plays
one clip at a time: the highest priority wins, a clip it pre-empts waits (music keeps looping).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from shared.hmi import HEAD_LIMITS, HeadLimits
from shared.messages import (
    BUTTON_COLOURS,
    ButtonLamps,
    ButtonPress,
    PanTiltCommand,
    PanTiltState,
    ScreenRequest,
    SpeakerCommand,
    SpeakerState,
)
from shared.node import on


@dataclass
class PanTiltHead:
    """The camera head: moves toward its target at its maximum speed, never beyond its limits."""

    limits: HeadLimits = HEAD_LIMITS
    pan: float = 0.0
    tilt: float = 0.0
    target_pan: float = 0.0
    target_tilt: float = 0.0

    def command(self, pan: float, tilt: float) -> None:
        """A new target; non-finite angles are refused (ValueError), the rest clipped to the limits."""
        if not (math.isfinite(pan) and math.isfinite(tilt)):
            raise ValueError(f"pan-tilt: expected finite angles, got pan={pan!r}, tilt={tilt!r}")
        self.target_pan, self.target_tilt = self.limits.clip(pan, tilt)

    def step(self, dt: float) -> None:
        """Move for dt seconds toward the target."""
        if dt <= 0:
            return
        lim = self.limits
        self.pan += min(max(self.target_pan - self.pan, -lim.pan_speed * dt), lim.pan_speed * dt)
        self.tilt += min(max(self.target_tilt - self.tilt, -lim.tilt_speed * dt), lim.tilt_speed * dt)


@dataclass
class Clip:
    """One thing the speaker was asked to play; `left` counts down only while it is heard."""

    kind: str
    name: str
    text: str
    priority: int
    seconds: float
    loops: bool
    id: str
    order: int
    started: float = math.nan
    left: float = 0.0


@dataclass
class Speaker:
    """One clip audible at a time (§5.1): the highest priority, the newest among equals. A new clip replaces
    one of its own kind; a pre-empted clip waits with its remaining time (music keeps its loop)."""

    clips: list[Clip] = field(default_factory=list)
    played: int = 0
    _order: int = 0

    def play(self, now: float, cmd: SpeakerCommand) -> None:
        """Queue a clip (a stop command silences everything, or only the clip `cmd.id` if given)."""
        if cmd.action == "stop":
            self.clips = [c for c in self.clips if cmd.id and c.id != cmd.id]
            return
        if cmd.seconds <= 0 and not cmd.loops:
            return
        self._order += 1
        self.clips = [c for c in self.clips if c.kind != cmd.kind]
        name = cmd.name or cmd.kind
        self.clips.append(Clip(cmd.kind, name, cmd.text, cmd.priority, cmd.seconds, cmd.loops, cmd.id,
                               self._order, left=cmd.seconds))
        self.played += 1

    def current(self) -> Clip | None:
        """The clip heard now."""
        return max(self.clips, key=lambda c: (c.priority, c.order)) if self.clips else None

    def advance(self, now: float, dt: float) -> None:
        """Let dt seconds of the audible clip pass; a finished clip goes, a looping one starts over."""
        while dt > 1e-12:
            c = self.current()
            if c is None:
                return
            if math.isnan(c.started):
                c.started = now - dt
            used = min(dt, c.left)
            c.left -= used
            dt -= used
            if c.left <= 1e-9:
                if c.loops and c.seconds > 0:
                    c.left = c.seconds
                else:
                    self.clips.remove(c)
        c = self.current()
        if c is not None and math.isnan(c.started):
            c.started = now

    def key(self, now: float) -> tuple[str, str, str, float]:
        """(playing, kind, id, started) of state(now), without building the message (asked every step)."""
        c = self.current()
        if c is None:
            return ("", "", "", 0.0)
        return (c.name, c.kind, c.id, c.started if not math.isnan(c.started) else now)

    def state(self, now: float) -> SpeakerState:
        c = self.current()
        if c is None:
            return SpeakerState(t=now)
        until = 0.0 if c.loops else now + c.left
        started = c.started if not math.isnan(c.started) else now
        return SpeakerState(t=now, playing=c.name, kind=c.kind, text=c.text[:2000], started=started,
                            until=until, id=c.id)


@dataclass
class Hmi:
    """Buttons, lamps, screen, speaker and head together, as the robot carries them."""

    head: PanTiltHead = field(default_factory=PanTiltHead)
    speaker: Speaker = field(default_factory=Speaker)
    lit: tuple[str, ...] = ()
    screen: ScreenRequest | None = None
    presses: list[tuple[float, str]] = field(default_factory=list)
    t: float | None = None

    def press(self, now: float, colour: str) -> ButtonPress:
        """A visitor presses a button (ValueError for a colour the robot has no button of)."""
        if colour not in BUTTON_COLOURS:
            raise ValueError(f"button: expected one of {list(BUTTON_COLOURS)}, got {colour!r}")
        self.presses.append((now, colour))
        return ButtonPress(t=now, colour=colour)

    def advance(self, now: float) -> None:
        dt = 0.0 if self.t is None else now - self.t
        self.t = now
        self.head.step(dt)
        self.speaker.advance(now, dt)

    def head_state(self, now: float) -> PanTiltState:
        h = self.head
        return PanTiltState(t=now, pan=h.pan, tilt=h.tilt, target_pan=h.target_pan, target_tilt=h.target_tilt)


class HmiHardware:
    """Mixin for the sim node: the interface hardware's topics (sim.node calls `hmi_tick` every step)."""

    hmi: Hmi
    hmi_pantilt_period: float = 0.1
    _hmi_next: dict[str, float]
    _hmi_last_speaker: tuple = ()

    def hmi_init(self) -> None:
        self.hmi = Hmi()
        self._hmi_next = {"pantilt": 0.0, "speaker": 0.0}
        self._hmi_last_speaker = ()
        self.hmi_rejected = 0

    @on("hw.pantilt.cmd")
    def on_pantilt_cmd(self, msg: PanTiltCommand) -> None:
        self.hmi.advance(self.clock.now())
        self.hmi.head.command(msg.pan, msg.tilt)

    @on("hw.speaker.cmd")
    def on_speaker_cmd(self, msg: SpeakerCommand) -> None:
        now = self.clock.now()
        self.hmi.advance(now)
        self.hmi.speaker.play(now, msg)
        if msg.action == "play" and msg.kind == "horn":
            self.horn_heard()

    def horn_heard(self) -> None:
        """The visitors hear the horn (the sim node's world; none without one)."""
        self.horns = getattr(self, "horns", 0) + 1
        world = getattr(self, "world", None)
        if world is not None:
            self.horns_heeded = getattr(self, "horns_heeded", 0) + world.hear_horn()

    @on("hw.screen")
    def on_screen(self, msg: ScreenRequest) -> None:
        self.hmi.screen = msg
        self.hmi.lit = tuple(msg.lit)

    @on("hw.lamps")
    def on_lamps(self, msg: ButtonLamps) -> None:
        self.hmi.lit = tuple(msg.lit)

    async def press_button(self, colour: str) -> ButtonPress:
        """A visitor at the robot presses a button: hw.buttons carries it."""
        msg = self.hmi.press(self.clock.now(), colour)
        await self.publish("hw.buttons", msg)
        return msg

    async def hmi_tick(self, now: float) -> None:
        """Advance head and speaker to now and publish their states when due (speaker also on a change)."""
        self.hmi.advance(now)
        nxt = self._hmi_next
        if now >= nxt["pantilt"] - 1e-9:
            nxt["pantilt"] = max(nxt["pantilt"] + self.hmi_pantilt_period, now)
            await self.publish("hw.pantilt", self.hmi.head_state(now))
        key = self.hmi.speaker.key(now)
        if key != self._hmi_last_speaker or now >= nxt["speaker"] - 1e-9:
            self._hmi_last_speaker = key
            nxt["speaker"] = now + 1.0
            await self.publish("hw.speaker", self.hmi.speaker.state(now))

    def hmi_truth(self) -> dict:
        """The interface as it is (for GET /truth and tests): head angles, what plays, lamps, screen."""
        h, sp = self.hmi.head, self.hmi.speaker.current()
        return {"pan": h.pan, "tilt": h.tilt, "target_pan": h.target_pan, "target_tilt": h.target_tilt,
                "playing": sp.name if sp else "", "lit": list(self.hmi.lit),
                "screen": self.hmi.screen.model_dump(mode="json", include={"title", "text", "image", "lit"})
                if self.hmi.screen else None}
