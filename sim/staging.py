"""Staging for tests and benchmarks: put a visitor somewhere in the simulated museum and keep them standing
(a visitor who blocks the robot's way on purpose, §5.3), or let them walk on again. Touches only the world."""

from __future__ import annotations

import math

from sim.visitors import LINGERING, WANDER
from sim.world import World


def stand_visitor(world: World, i: int, x: float, y: float, until: float = math.inf) -> None:
    """Move wanderer `i` to (x, y) and have them stand there (lingering) until world time `until`."""
    crowd = world.crowd
    if not 0 <= i < crowd.n or crowd.behaviour[i] != WANDER:
        raise ValueError(f"stand_visitor: expected the index of a wandering visitor (0..{crowd.n - 1}), got {i}")
    world._check_inside("stand_visitor", x, y)
    hit = world._static_overlap(x, y, float(crowd.radius[i]))
    if hit is not None:
        raise ValueError(f"stand_visitor: a visitor at ({x:.2f}, {y:.2f}) would overlap {hit}")
    body = world._vis_bodies[i]
    body.position = (float(x), float(y))
    body.velocity = (0.0, 0.0)
    world._space.reindex_shapes_for_body(body)
    crowd.phase[i] = LINGERING
    crowd.timer[i] = until
    world._read_state()


def release_visitor(world: World, i: int) -> None:
    """Let a standing visitor walk on (to a new exhibit) at the next step."""
    world.crowd.timer[i] = world.t
