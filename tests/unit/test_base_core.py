"""The base's bumper rule: no translation toward a pressed segment, everything else allowed (§4.1)."""

import numpy as np

from services.base.core import bumper_allows
from shared.robot import DEFAULT_ROBOT

ANGLES = DEFAULT_ROBOT.bumpers.angles()     # 8 segments at 0°, 45°, ..., 315°


def pressed(*segments: int) -> np.ndarray:
    p = np.zeros(ANGLES.size, dtype=bool)
    p[list(segments)] = True
    return p


def test_nothing_pressed_allows_everything():
    assert bumper_allows(0.8, pressed(), ANGLES) and bumper_allows(-0.3, pressed(), ANGLES)


def test_front_contact_refuses_forward_but_allows_backing_and_turning():
    assert not bumper_allows(0.2, pressed(0), ANGLES)
    assert not bumper_allows(0.2, pressed(1), ANGLES)      # front-left: forward pushes into it
    assert bumper_allows(-0.2, pressed(0), ANGLES)
    assert bumper_allows(0.0, pressed(0, 1, 7), ANGLES)    # turning on the spot


def test_flank_contact_lets_the_robot_slide_away():
    assert bumper_allows(0.3, pressed(2), ANGLES)          # a visitor leaning on the left side
    assert bumper_allows(-0.3, pressed(6), ANGLES)
    assert bumper_allows(0.3, pressed(3, 5), ANGLES)       # rear flanks


def test_rear_contact_refuses_backing():
    assert not bumper_allows(-0.1, pressed(4), ANGLES)
    assert bumper_allows(0.1, pressed(4), ANGLES)


def test_boxed_in_front_and_back_allows_only_turning():
    both = pressed(0, 4)
    assert not bumper_allows(0.1, both, ANGLES) and not bumper_allows(-0.1, both, ANGLES)
    assert bumper_allows(0.0, both, ANGLES)
