"""How long the robot's pre-recorded speech of a text lasts (§5.1): one rule for tasks, interaction and the web."""

from __future__ import annotations

WORDS_PER_SECOND = 2.5     # ~150 words a minute, a calm explaining voice
PAUSE_S = 0.6              # lead-in and trailing silence of a clip


def speech_seconds(text: str) -> float:
    """Seconds a spoken explanation of `text` takes (words at WORDS_PER_SECOND plus the clip's pauses)."""
    words = len(text.split())
    return 0.0 if words == 0 else PAUSE_S + words / WORDS_PER_SECOND
