"""The on-board interface's constants (§5.1, Table 5), one definition for the interaction service and the
simulated hardware: the sound catalogue (names, priorities, lengths: horn over speech over music, music
loops) and the pan-tilt camera head's range and speed."""

from __future__ import annotations

import math
from dataclasses import dataclass

PRIORITY_HORN, PRIORITY_SPEECH, PRIORITY_MUSIC = 3, 2, 1


@dataclass(frozen=True)
class Sound:
    """A pre-recorded sound: its kind, its priority on the speaker and how long one play lasts (s)."""

    name: str
    kind: str              # horn | music | sound
    priority: int
    seconds: float
    loops: bool = False


SOUNDS: dict[str, Sound] = {
    "horn": Sound("horn", "horn", PRIORITY_HORN, 1.0),
    "music": Sound("music", "music", PRIORITY_MUSIC, 30.0, loops=True),   # the James Bond theme, looped
    "chime": Sound("chime", "sound", PRIORITY_SPEECH, 0.8),
}
STOP = "stop"          # SoundRequest name that silences the speaker


def sound_names() -> tuple[str, ...]:
    """Every name interaction.sound accepts (the catalogue and "stop")."""
    return (*SOUNDS, STOP)


@dataclass(frozen=True)
class HeadLimits:
    """The pan-tilt head's range (rad, robot frame: pan 0 straight ahead, positive to the left) and speed."""

    pan_min: float = math.radians(-160.0)
    pan_max: float = math.radians(160.0)
    tilt_min: float = math.radians(-45.0)
    tilt_max: float = math.radians(30.0)
    pan_speed: float = math.radians(120.0)     # rad/s
    tilt_speed: float = math.radians(60.0)

    def clip(self, pan: float, tilt: float) -> tuple[float, float]:
        """The commanded angles within the head's range."""
        return min(max(pan, self.pan_min), self.pan_max), min(max(tilt, self.tilt_min), self.tilt_max)

    def within(self, pan: float, tilt: float, slack: float = 1e-9) -> bool:
        """Whether both angles are finite and inside the range."""
        return (math.isfinite(pan) and math.isfinite(tilt) and self.pan_min - slack <= pan <= self.pan_max + slack
                and self.tilt_min - slack <= tilt <= self.tilt_max + slack)


HEAD_LIMITS = HeadLimits()
