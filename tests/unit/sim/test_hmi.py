"""The simulated on-board interface (sim.hmi, §5.1): head limits and speed, the speaker's priorities."""

import math

import pytest

from shared.hmi import HEAD_LIMITS, SOUNDS
from shared.messages import SpeakerCommand
from sim.hmi import Hmi, PanTiltHead, Speaker


def test_head_moves_at_its_speed_and_stops_at_its_limits():
    h = PanTiltHead()
    h.command(math.radians(90), math.radians(-90))
    assert h.target_tilt == pytest.approx(HEAD_LIMITS.tilt_min)
    h.step(0.5)
    assert h.pan == pytest.approx(HEAD_LIMITS.pan_speed * 0.5)        # 60° in half a second
    assert h.tilt == pytest.approx(-HEAD_LIMITS.tilt_speed * 0.5)
    h.step(2.0)
    assert h.pan == pytest.approx(math.radians(90)) and h.tilt == pytest.approx(math.radians(-45))
    h.command(math.radians(200), 0.0)                                  # beyond its range: clipped
    h.step(10.0)
    assert h.pan == pytest.approx(math.radians(160))
    with pytest.raises(ValueError):
        h.command(math.nan, 0.0)


def clip(kind, seconds, name="", loops=False, text="", priority=None, id=""):
    pr = priority if priority is not None else {"horn": 3, "speech": 2, "music": 1, "sound": 2}[kind]
    return SpeakerCommand(t=0.0, kind=kind, name=name or kind, seconds=seconds, loops=loops, text=text,
                          priority=pr, id=id)


def test_horn_preempts_speech_which_resumes_with_its_remaining_time_music_loops_underneath():
    sp = Speaker()
    sp.play(0.0, clip("music", SOUNDS["music"].seconds, loops=True))
    sp.advance(1.0, 1.0)
    sp.play(1.0, clip("speech", 4.0, text="hello there", id="x"))
    sp.advance(2.0, 1.0)                                  # 1 s of the 4 s explanation heard
    sp.play(2.0, clip("horn", 1.0))
    assert sp.current().kind == "horn"
    sp.advance(2.5, 0.5)
    assert sp.state(2.5).playing == "horn" and sp.state(2.5).until == pytest.approx(3.0)
    sp.advance(3.0, 0.5)
    st = sp.state(3.0)
    assert st.kind == "speech" and st.id == "x" and st.until == pytest.approx(6.0)   # 3 s left, not 2
    sp.advance(6.5, 3.5)
    st = sp.state(6.5)
    assert st.kind == "music" and st.until == 0.0       # speech over: the music plays on (loops)
    sp.advance(100.0, 93.5)
    assert sp.state(100.0).kind == "music"
    sp.play(100.0, SpeakerCommand(t=100.0, action="stop"))
    assert sp.current() is None and sp.state(100.0).playing == ""


def test_new_speech_replaces_speech_and_stop_by_id_leaves_the_rest():
    sp = Speaker()
    sp.play(0.0, clip("speech", 5.0, id="a"))
    sp.play(0.0, clip("speech", 2.0, id="b"))
    sp.play(0.0, clip("music", 30.0, loops=True, id="m"))
    assert [c.id for c in sp.clips] == ["b", "m"]
    sp.play(0.0, SpeakerCommand(t=0.0, action="stop", id="b"))
    assert sp.current().id == "m"


def test_buttons_know_only_the_four_colours():
    hmi = Hmi()
    assert hmi.press(1.0, "red").colour == "red"
    with pytest.raises(ValueError):
        hmi.press(1.0, "purple")
    assert hmi.presses == [(1.0, "red")]
