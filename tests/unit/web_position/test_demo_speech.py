"""The demo's simulated visitors and web users (seeded), and the recorded speech's length."""

import shutil

import numpy as np
import pytest

from services.web_position import speech
from services.web_position.demo import DemoPolicy, Press, WebRequest
from shared.museum import load_default_museum
from shared.speech import speech_seconds

MUSEUM = load_default_museum()
EXHIBITS = [(e.id, len(e.viewpoints)) for e in MUSEUM.exhibits]


def run(seed: int, seconds: int, mode: str = "idle", lit=("red", "yellow", "green")):
    p = DemoPolicy(np.random.default_rng(seed), EXHIBITS, request_every_s=20.0, button_every_s=60.0)
    return [a for t in range(seconds) for a in p.step(1.0, mode, list(lit), queued=0, first=t == 0)]


def test_demo_is_seeded_and_at_its_rates():
    assert run(3, 600) == run(3, 600)
    acts = run(4, 3600)
    reqs = [a for a in acts if isinstance(a, WebRequest)]
    presses = [a for a in acts if isinstance(a, Press)]
    assert 3600 / 20 * 0.75 < len(reqs) < 3600 / 20 * 1.25        # Poisson, mean 180
    assert 3600 / 60 * 0.6 < len(presses) < 3600 / 60 * 1.4       # mean 60
    assert isinstance(acts[0], WebRequest)                          # something to see at once
    ids = dict(EXHIBITS)
    for r in reqs:
        assert 1 <= len(r.items) <= 3 and len({i["exhibit"] for i in r.items}) == len(r.items)
        for it in r.items:
            assert it["viewpoint"] is None or 0 <= it["viewpoint"] < ids[it["exhibit"]]
    assert {p.colour for p in presses} <= {"red", "yellow", "green"}      # idle: tours or help


def test_demo_presses_only_lit_buttons_at_an_exhibit():
    presses = [a for a in run(5, 1200, mode="explaining", lit=("green", "blue")) if isinstance(a, Press)]
    assert presses and {p.colour for p in presses} <= {"green", "blue"}


@pytest.mark.skipif(shutil.which("espeak-ng") is None, reason="espeak-ng not installed (make test installs it)")
@pytest.mark.parametrize("text", [
    "Welcome.",
    "The Wankel engine is a rotary engine in which a triangular rotor turns inside an oval housing.",
    MUSEUM.exhibit("9").long_text,
])
def test_clip_lasts_what_the_speech_rule_says(text, tmp_path):
    # The clip is recorded at the rule's rate, re-recorded at a corrected rate when more than 5 % off, then
    # padded to the rule's length: it can only overshoot by what the second recording still missed. 10 %
    # (and 0.3 s for one-word texts, where espeak's own lead-in dominates) bounds that with room to spare.
    path = speech.record(text, tmp_path)
    want = speech_seconds(text)
    got = speech.wav_seconds(path)
    assert want - 0.05 <= got <= want + max(0.1 * want, 0.3)
    assert speech.record(text, tmp_path) == path and len(list(tmp_path.glob("*.wav"))) == 1     # cached
