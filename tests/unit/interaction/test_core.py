"""The interaction core (§5.1, §5.3): validation, speech length, the head's directives and the pose estimate."""

import math

import numpy as np
import pytest

from services.interaction.core import (
    HeadDirector,
    PoseEstimate,
    say_command,
    sound_command,
    validate_colour,
    validate_pantilt,
)
from shared.errors import InvalidInput
from shared.geometry import travel_direction
from shared.hmi import HEAD_LIMITS
from shared.messages import PanTiltRequest, SayRequest, SoundRequest
from shared.speech import speech_seconds


def test_colours_and_sounds_are_validated():
    assert validate_colour("blue") == "blue"
    with pytest.raises(InvalidInput) as e:
        validate_colour("Blue")
    assert e.value.extra["field"] == "colour"
    horn = sound_command(SoundRequest(t=0, name="horn"), 1.0)
    assert (horn.kind, horn.priority, horn.loops) == ("horn", 3, False)
    music = sound_command(SoundRequest(t=0, name="music"), 1.0)
    assert (music.priority, music.loops) == (1, True)
    assert sound_command(SoundRequest(t=0, name="stop", id="x"), 1.0).action == "stop"
    with pytest.raises(InvalidInput):
        sound_command(SoundRequest(t=0, name="trumpet"), 1.0)
    text = "one two three four five"
    say = say_command(SayRequest(t=0, text=text, id="a"), 2.0)
    assert say.seconds == pytest.approx(speech_seconds(text)) == pytest.approx(0.6 + 5 / 2.5)
    with pytest.raises(InvalidInput):
        say_command(SayRequest(t=0, text="   "), 2.0)


@pytest.mark.parametrize("req,field", [
    (PanTiltRequest(t=0, mode="track", x=1.0), "y"),
    (PanTiltRequest(t=0, mode="track", x=math.nan, y=1.0), "x"),
    (PanTiltRequest(t=0, mode="hold", pan=math.radians(170)), "pan"),
    (PanTiltRequest(t=0, mode="hold", pan=0.0, tilt=math.radians(40)), "tilt"),
    (PanTiltRequest(t=0, mode="hold", pan=math.inf), "pan"),
])
def test_bad_pantilt_directives_name_the_field(req, field):
    with pytest.raises(InvalidInput) as e:
        validate_pantilt(req)
    assert e.value.extra["field"] == field


def test_track_keeps_the_point_as_the_robot_moves_and_passing_directives_expire():
    d = HeadDirector()
    assert d.target(0.0, None, None) is None                   # by default along the way: needs the pose
    assert d.target(0.0, (0.0, 0.0, 1.0), 1.5).pan == pytest.approx(0.5)
    assert d.target(0.0, (0.0, 0.0, 1.0), None).pan == 0.0     # no path: straight ahead
    d.set(PanTiltRequest(t=0, mode="track", x=10.0, y=10.0), 0.0)
    assert d.target(0.0, None, None) is None                   # no pose yet: no world-frame target
    assert d.target(0.0, (0.0, 0.0, 0.0), None).pan == pytest.approx(math.pi / 4)
    assert d.target(0.0, (10.0, 0.0, math.pi / 2), None).pan == pytest.approx(0.0)
    behind = d.target(0.0, (20.0, 10.0, 0.0), None)            # straight behind: beyond the head's 160°
    assert not behind.reachable and abs(behind.pan) == pytest.approx(HEAD_LIMITS.pan_max)
    d.set(PanTiltRequest(t=0, mode="travel", for_s=2.0), 1.0)
    assert d.target(2.0, (0.0, 0.0, 0.0), math.radians(-30)).pan == pytest.approx(math.radians(-30))
    assert d.target(2.0, (0.0, 0.0, 0.0), None).pan == 0.0    # no path: ahead
    assert d.target(3.5, (0.0, 0.0, 0.0), None).mode == "track"


def test_travel_direction_looks_along_the_path_ahead():
    path = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [2.0, 1.0], [2.0, 2.0]])
    assert travel_direction(path, (0.0, 0.0, 0.0), 1.5) == pytest.approx(0.0)   # the point 2 m on
    assert travel_direction(path, (1.0, 0.0, 0.0), 1.5) == pytest.approx(math.atan2(1.0, 1.0))
    assert travel_direction(path[:1], (0.0, 0.0, 0.0)) is None


def test_pose_estimate_moves_the_belief_on_by_odometry():
    p = PoseEstimate()
    assert p.now() is None
    p.on_odom((5.0, 5.0, math.pi / 2))                          # odometry frame differs from the map's
    p.on_belief((1.0, 2.0, 0.0))
    p.on_odom((5.0, 6.0, math.pi / 2))                          # 1 m forward in odometry
    x, y, th = p.now()
    assert (x, y, th) == pytest.approx((2.0, 2.0, 0.0))


def test_pose_estimate_moves_a_late_belief_on_from_the_odometry_of_its_own_instant():
    """The robot turns at 1 rad/s; the belief of t = 1.0 arrives at 1.3: the pose now is 0.3 rad on from it."""
    p = PoseEstimate()
    for k in range(14):
        t = 0.1 * k
        p.on_odom((0.0, 0.0, max(0.0, t - 0.5)), t)            # turning since t = 0.5
        if k == 13:
            p.on_belief((1.0, 2.0, 0.5), 1.0)                   # the map pose of t = 1.0 (odometry 0.5 then)
    assert p.now() == pytest.approx((1.0, 2.0, 0.5 + 0.3))        # (paired with the odometry at its arrival: 0.5)
    p.on_odom((0.0, 0.0, 0.9), 1.4)
    assert p.now() == pytest.approx((1.0, 2.0, 0.5 + 0.4))
