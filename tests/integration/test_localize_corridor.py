"""A 30 m featureless corridor between two different rooms (tests/data/corridor-hall.toml), in the simulator:
odometry carries the belief along it, and global localization started in its middle, where the scans fit
a whole stretch of it in both directions, finds the robot once the scans tell the ends apart (issue 16)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from compose.commands.record_log import Explorer
from compose.lockstep import Lockstep
from services.base.node import BaseNode, BaseSettings
from services.laser.node import LaserNode, LaserSettings
from services.localize.node import LocalizeNode, LocalizeSettings
from shared.bus import InMemoryBus
from shared.clock import SimClock
from sim.node import SimNode, SimSettings
from tests.integration.test_localize_global import Errors

MUSEUM = str(Path(__file__).resolve().parents[1] / "data" / "corridor-hall.toml")


async def drive(seconds: float, seed: int, start: list[float], **settings):
    clock = SimClock()
    bus = InMemoryBus(clock=clock)
    sim = SimNode(bus, clock, SimSettings(museum=MUSEUM, seed=seed, visitors=0, start=start))
    loc = LocalizeNode(bus, clock, LocalizeSettings(museum=MUSEUM, seed=seed, **settings))
    errors = Errors(bus, clock)
    ls = Lockstep([sim, BaseNode(bus, clock, BaseSettings()), LaserNode(bus, clock, LaserSettings()),
                   Explorer(bus, clock, sim.museum, seed=seed), loc, errors], bus, clock)
    await ls.start()
    await ls.run_for(seconds)
    await ls.stop()
    return loc, np.array([r[:3] for r in errors.rows]), np.array(errors.truth)


async def test_odometry_carries_the_belief_along_the_corridor():
    loc, err, truth = await drive(50.0, 1, [2.0, 1.5, 0.0], initial_pose=[2.0, 1.5, 0.0])
    assert truth[:, 1].max() > 30.0                       # the robot drove through the corridor's middle
    t16, t26 = truth[np.argmax(truth[:, 1] > 16.0), 0], truth[np.argmax(truth[:, 1] > 26.0), 0]
    middle = (err[:, 0] >= t16) & (err[:, 0] <= t26)
    assert len(err[middle]) > 20 and err[middle, 1].max() < 0.25        # where the scans say nothing
    # Known shortfall (issue 16): where the far end comes into view (x ~ 29 m) the estimate jumps up to
    # 1.3 m along the corridor for a few scans before the end pins it again.
    assert err[:, 1].mean() < 0.25 and err[-20:, 1].max() < 0.15
    assert loc.counts["reinitializations"] == 0


async def test_global_localization_in_the_corridor_resolves_at_its_end():
    loc, err, truth = await drive(30.0, 2, [18.0, 3.5, 0.0])
    t_end = truth[np.argmax(truth[:, 1] > 30.0), 0]        # from here the laser sees the east room's mouth
    t_room = truth[np.argmax(truth[:, 1] > 36.0), 0]       # and here the robot is in it
    assert 0 < t_end < t_room
    after = err[err[:, 0] >= t_room]
    assert len(after) > 20
    assert after[:, 1].max() < 0.3 and after[:, 2].max() < math.radians(10)   # found, and it stays found
