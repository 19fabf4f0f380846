"""End to end in the simulator: from a uniform belief, with the robot moving among a few visitors, global
localization converges and then tracks, in the default museum and in the test museum (§3.1.1, Fig. 7)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from compose.commands.record_log import Explorer
from compose.lockstep import Lockstep
from services.base.node import BaseNode, BaseSettings
from services.laser.node import LaserNode, LaserSettings
from services.localize.node import LocalizeNode, LocalizeSettings
from shared.bus import InMemoryBus
from shared.clock import SimClock
from shared.messages import Belief, Truth
from shared.node import Node, on
from sim.node import SimNode, SimSettings


class Errors(Node):
    """Records the localization error of every belief against the simulator's truth (tests only)."""

    name = "errors"

    def __init__(self, bus, clock) -> None:
        super().__init__(bus, clock)
        self.truth: list[tuple[float, float, float, float]] = []
        self.rows: list[tuple[float, float, float, str]] = []

    @on("sim.truth")
    def on_truth(self, msg: Truth) -> None:
        self.truth.append((msg.t, msg.pose.x, msg.pose.y, msg.pose.theta))

    @on("localize.belief")
    def on_belief(self, msg: Belief) -> None:
        if not self.truth or msg.scan_seq < 0:
            return
        t, x, y, th = min(self.truth[-3:], key=lambda r: abs(r[0] - msg.t))
        err = math.hypot(msg.pose.x - x, msg.pose.y - y)
        dth = abs((msg.pose.theta - th + math.pi) % (2 * math.pi) - math.pi)
        self.rows.append((msg.t, err, dth, msg.status))


async def run(museum: str, seconds: float, seed: int, visitors: int = 3, **settings):
    clock = SimClock()
    bus = InMemoryBus(clock=clock)
    sim = SimNode(bus, clock, SimSettings(museum=museum, seed=seed, visitors=visitors))
    loc = LocalizeNode(bus, clock, LocalizeSettings(museum=museum, seed=seed, **settings))
    errors = Errors(bus, clock)
    nodes = [sim, BaseNode(bus, clock, BaseSettings()), LaserNode(bus, clock, LaserSettings()),
             Explorer(bus, clock, sim.museum, seed=seed), loc, errors]
    ls = Lockstep(nodes, bus, clock)
    await ls.start()
    await ls.run_for(seconds)
    await ls.stop()
    return sim, loc, np.array([r[:3] for r in errors.rows]), [r[3] for r in errors.rows]


@pytest.mark.parametrize("museum, seed", [("bonn", 1), ("carnegie", 2)])
async def test_global_localization_converges_and_tracks(museum, seed):
    sim, loc, err, status = await run(museum, 25.0, seed)
    assert status[0] == "global" and len(err) > 150                 # started from a uniform belief
    converged = np.flatnonzero((err[:, 1] < 0.15) & (err[:, 2] < math.radians(5)))
    assert len(converged) and converged[0] < 10                      # within a few scans
    after = err[converged[0]:]
    assert after[:, 1].max() < 0.3 and np.mean(after[:, 1]) < 0.08   # and it stays
    assert sim.world.truth()["odometer"] > 3.0                       # while the robot drove around
    assert loc.counts["reinitializations"] == 0 and loc.counts["rejected_scans"] == 0
