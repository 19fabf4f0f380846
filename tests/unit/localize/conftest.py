"""A small test room, and localizers on it, for the localize unit tests."""

from __future__ import annotations

import numpy as np
import pytest

from services.localize.assets import GridParams, build_localizer
from services.localize.core import LocalizerConfig
from services.localize.motion import MotionModel
from services.localize.sensor_model import BeamModel
from shared.museum import load_museum

ROOM = """
name = "Test room"
wall_thickness = 0.2
home = [1.5, 1.0, 0.0]
boundary = [[0.3, 0.3], [5.7, 0.3], [5.7, 3.7], [0.3, 3.7]]

[[walls]]
id = "outer"
points = [[0, 0], [6, 0], [6, 4], [0, 4]]
closed = true

[[walls]]
id = "stub"
points = [[2.0, 4.0], [2.0, 3.0]]

[[exhibits]]
id = "1"
name = "Box"
footprint = { center = [4.2, 1.2], size = [0.8, 0.6] }
approach = [4.2, 2.2, -1.5708]
short_text = "A box."
long_text = "A box, for tests."

[[glass_cases]]
id = "case"
polygon = { center = [1.0, 3.0], size = [0.6, 0.4] }
"""

LASER = BeamModel("laser", 10.0, 0.8, 0.1, 0.05, 0.05, 0.05, 0.005, 0.7, 0.02)


@pytest.fixture(scope="session")
def room(tmp_path_factory):
    path = tmp_path_factory.mktemp("museum") / "room.toml"
    path.write_text(ROOM)
    return load_museum(path)


def make_localizer(room, filter: str = "none", resolution: float = 0.2, angular: float = 5.0,
                   motion: MotionModel | None = None, weight: float = 1.0, cache=None, **config):
    cfg = LocalizerConfig(filter=filter, **config)
    asm = build_localizer(room, {"laser": LASER}, GridParams(resolution, angular, 0.05, 0.1), cfg,
                          motion or MotionModel(), np.random.default_rng(3), weight, cache)
    return asm


@pytest.fixture(scope="session")
def room_asm(room, tmp_path_factory):
    """One localizer on the room (20 cm, 5 degrees); tests reset it before use."""
    return make_localizer(room, cache=tmp_path_factory.mktemp("cache"), global_states=5000)
