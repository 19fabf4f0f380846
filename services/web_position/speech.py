"""The robot's explanations as sound for the kiosk page (§5.1: pre-recorded speech): every text the robot
says is recorded once with espeak-ng, timed to last what shared.speech.speech_seconds says (the time the
task control waits for it), and cached under var/speech/ by a hash of the text.

espeak-ng's length at a given words-per-minute setting differs from the rule by the words' lengths, so a
clip is recorded once at the rule's rate, then (if more than 5 % off) once more at the rate that corrects
it, and padded with silence to the rule's length: the clip ends when the robot's speech ends.
"""

from __future__ import annotations

import hashlib
import logging
import shutil
import subprocess
import tempfile
import wave
from pathlib import Path

from shared.speech import PAUSE_S, WORDS_PER_SECOND, speech_seconds

log = logging.getLogger("rhino.web_position.speech")

ESPEAK = "espeak-ng"
MAX_TEXT = 4000          # characters recorded (the rest is captioned only)


def clip_id(text: str) -> str:
    """The cache name of a text's clip (hex, 20 characters)."""
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:20]


def available() -> bool:
    return shutil.which(ESPEAK) is not None


def wav_seconds(path: Path) -> float:
    with wave.open(str(path), "rb") as w:
        return w.getnframes() / float(w.getframerate())


def _espeak(text: str, wpm: int, out: Path) -> None:
    subprocess.run([ESPEAK, "-s", str(wpm), "-w", str(out), "--stdin"], input=text.encode("utf-8"),
                   check=True, capture_output=True, timeout=60)


def _pad(src: Path, dst: Path, lead_s: float, total_s: float) -> None:
    """dst = `lead_s` of silence, src, then silence up to `total_s` (never shortened)."""
    with wave.open(str(src), "rb") as r:
        params = r.getparams()
        frames = r.readframes(r.getnframes())
    rate, width, ch = params.framerate, params.sampwidth, params.nchannels
    lead = int(lead_s * rate)
    n = lead + len(frames) // (width * ch)
    tail = max(0, int(total_s * rate) - n)
    with wave.open(str(dst), "wb") as w:
        w.setnchannels(ch)
        w.setsampwidth(width)
        w.setframerate(rate)
        w.writeframes(b"\0" * (lead * width * ch) + frames + b"\0" * (tail * width * ch))


def record(text: str, cache: Path) -> Path | None:
    """The clip of `text` in `cache` (recorded now if missing); None when espeak-ng is not installed."""
    text = text.strip()[:MAX_TEXT]
    if not text or not available():
        return None
    cache.mkdir(parents=True, exist_ok=True)
    dst = cache / f"{clip_id(text)}.wav"
    if dst.exists():
        return dst
    target = speech_seconds(text)
    speak_s = target - PAUSE_S
    wpm = int(round(WORDS_PER_SECOND * 60))
    with tempfile.TemporaryDirectory(dir=cache) as tmp:
        raw = Path(tmp) / "raw.wav"
        _espeak(text, wpm, raw)
        got = wav_seconds(raw)
        if speak_s > 0 and abs(got - speak_s) > 0.05 * speak_s:
            wpm = int(min(450, max(80, round(wpm * got / speak_s))))
            _espeak(text, wpm, raw)
        out = Path(tmp) / "clip.wav"
        _pad(raw, out, PAUSE_S / 2, target)
        out.replace(dst)
    log.info("recorded %s (%.1f s, %d wpm): %.40r", dst.name, wav_seconds(dst), wpm, text)
    return dst


def prune(cache: Path, keep: int = 500) -> int:
    """Delete the oldest clips beyond `keep`; returns how many went."""
    clips = sorted(cache.glob("*.wav"), key=lambda p: p.stat().st_mtime)
    gone = clips[:max(0, len(clips) - keep)]
    for p in gone:
        p.unlink(missing_ok=True)
    return len(gone)
