"""Visitors and the robot's horn (§5.3): asked, people in its way make room; with horn_heed 0 nobody does."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared.bus import InMemoryBus
from shared.clock import SimClock
from shared.messages import SpeakerCommand
from shared.museum import load_default_museum
from sim.node import SimNode, SimSettings
from sim.staging import stand_visitor
from sim.visitors import VisitorParams
from sim.world import World

OPEN_SPOT = (5.5, 11.5)      # Bonn: > 3.5 m from every solid


def line_offset(w: World, i: int) -> tuple[float, float]:
    """Visitor i in the robot's frame: (ahead, to the left)."""
    x, y, th = w.truth()["pose"]
    px, py = w.truth()["visitors"][i]
    c, s = math.cos(th), math.sin(th)
    return (px - x) * c + (py - y) * s, -(px - x) * s + (py - y) * c


def stood_in_the_way(heed: float) -> World:
    w = World(load_default_museum(), seed=5, visitors=1, mix={"wander": 1.0},
              visitor_params=VisitorParams(horn_heed=heed))
    w.kidnap(OPEN_SPOT[0], OPEN_SPOT[1], 0.0)
    stand_visitor(w, 0, OPEN_SPOT[0] + 1.2, OPEN_SPOT[1] + 0.1)     # on the robot's line, 1.2 m ahead
    return w


@pytest.mark.parametrize("heed", [1.0, 0.0])
def test_a_visitor_in_the_way_makes_room_at_the_horn_only_if_heeding(heed):
    w = stood_in_the_way(heed)
    w.kidnap(OPEN_SPOT[0], OPEN_SPOT[1], math.pi)     # facing away: the visitor stands behind it, is not asked
    assert w.hear_horn() == 0
    w.kidnap(OPEN_SPOT[0], OPEN_SPOT[1], 0.0)
    n = w.hear_horn()
    for _ in range(150):                      # 3 s
        w.step()
    ahead, left = line_offset(w, 0)
    r = float(w.crowd.radius[0])
    if heed:
        assert n == 1
        # off the robot's line by its radius, one's own and more, on the side one stood, not further ahead
        assert left >= w.profile.radius + r + 0.35
        assert abs(ahead - 1.2) < 0.3
    else:
        assert n == 0
        assert abs(left - 0.1) < 0.05 and abs(ahead - 1.2) < 0.05


@pytest.mark.parametrize("behaviour", ["block", "wall", "herd"])
def test_visitors_out_to_challenge_the_robot_do_not_make_room(behaviour):
    w = World(load_default_museum(), seed=5, visitors=1, mix={behaviour: 1.0},
              visitor_params=VisitorParams(horn_heed=1.0))
    w.kidnap(OPEN_SPOT[0], OPEN_SPOT[1], 0.0)
    for _ in range(750):                      # 15 s: they walk up to the robot and take their places
        w.step()
    ahead, left = line_offset(w, 0)
    assert 0 < ahead < 4.0 and abs(left) < 1.5, (ahead, left)      # where the horn asks
    assert w.hear_horn() == 0 and w.crowd.yield_until[0] == -np.inf


def test_the_sim_node_passes_its_horn_to_the_visitors():
    clock = SimClock()
    settings = SimSettings(museum="bonn", seed=5, visitors=1, mix={"wander": 1.0}, horn_heed=1.0,
                           start=[OPEN_SPOT[0], OPEN_SPOT[1], 0.0])
    node = SimNode(InMemoryBus(clock=clock), clock, settings)
    stand_visitor(node.world, 0, OPEN_SPOT[0] + 1.2, OPEN_SPOT[1] - 0.1)
    node.on_speaker_cmd(SpeakerCommand(t=0.0, kind="speech", name="speech", text="hello", seconds=1.0))
    assert getattr(node, "horns", 0) == 0
    node.on_speaker_cmd(SpeakerCommand(t=0.0, kind="horn", name="horn", seconds=1.0))
    assert node.horns == 1 and node.horns_heeded == 1
    assert np.isfinite(node.world.crowd.yield_until[0])
