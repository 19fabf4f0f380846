"""The motion update follows the motion model (§3.1.3): n small steps spread the belief as the model says,
with no numerical diffusion from the grid (closed-form moments of the model)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.localize.core import LocalizerConfig, MarkovLocalizer
from services.localize.motion import MotionModel
from services.localize.state_space import state_grid_over
from shared.geometry import GridSpec

SPEED = 0.6                                  # m/s: the time each step takes (the jitter grows with it)


@pytest.fixture(scope="module")
def open_floor():
    """A free floor of 24 m x 4 m at 10 cm and 2 degrees: nothing for the mass to hit."""
    grid = GridSpec.covering(-2.0, -2.0, 22.0, 2.0, 0.10)
    return state_grid_over(grid, 180, np.ones(grid.shape, dtype=bool))


def model_moments(motion: MotionModel, d: float, n: int) -> np.ndarray:
    """σ along, across and in heading after n straight steps of d (first order in the heading error).

    Step i moves along h_i = θ_{i-1} + e_r,i / 2, so y_n = d Σ_i h_i + Σ_i e_l,i and the rotational error
    of step j enters with weight n - j + 1/2: Var y = d² σ_r² (n³/3 - n/12) + n σ_l²."""
    st, sl, sr = motion.widths(d, 0.0, d / SPEED)
    return np.array([math.sqrt(n) * st, math.sqrt(d * d * sr * sr * (n ** 3 / 3 - n / 12) + n * sl * sl),
                     math.sqrt(n) * sr])


def belief_moments(loc: MarkovLocalizer) -> tuple[np.ndarray, np.ndarray]:
    ps = loc.poses()
    w = loc.p / loc.p.sum()
    mean = w @ ps
    mean[2] = math.atan2(w @ np.sin(ps[:, 2]), w @ np.cos(ps[:, 2]))
    dev = ps - mean
    dev[:, 2] = (dev[:, 2] + math.pi) % (2 * math.pi) - math.pi
    return mean, np.sqrt((w[:, None] * dev * dev).sum(axis=0))


@pytest.mark.parametrize("d", [0.02, 0.1, 0.3])
def test_n_steps_spread_like_the_model(open_floor, d):
    motion = MotionModel()
    loc = MarkovLocalizer(open_floor, {}, motion, LocalizerConfig(), np.random.default_rng(0))
    start = (0.03, 0.04, 0.0)
    loc.reset_pose(*start)
    done = 0
    for n in (1, 16, 64):
        for _ in range(n - done):
            assert loc.predict(np.array([d, 0.0, 0.0]), d / SPEED)
        done = n
        mean, sig = belief_moments(loc)
        want = model_moments(motion, d, n)
        ratio = sig / want
        # no more spread than the model's (the old trilinear splat gave 20x along the motion) ...
        assert (ratio <= 1.5).all(), (d, n, sig, want)
        # ... and not less where the model's spread reaches a sizeable part of a cell
        big = want >= np.array([0.3 * open_floor.resolution, 0.3 * open_floor.resolution, 0.3 * open_floor.dtheta])
        assert (ratio[big] >= 1 / 1.5).all(), (d, n, sig, want)
        # the mean follows the motion exactly: the sub-cell remainders add up
        assert mean[0] - start[0] == pytest.approx(n * d, abs=0.01 + 0.5 * want[1] ** 2 / max(n * d, 1e-9))
        assert abs(mean[1] - start[1]) < 0.01 and abs(mean[2]) < 0.005
        assert loc.p.sum() + loc.floor * loc.n_inactive == pytest.approx(1.0)


def test_hypotheses_hold_the_mass_of_a_spread_belief(open_floor):
    """Driven blind for 6 m, the belief spreads over most of a metre; localize.belief's hypotheses hold
    99 % of it at the grid's resolution, and their spread is the belief's (§4.1.2 needs the uncertainty)."""
    loc = MarkovLocalizer(open_floor, {}, MotionModel(), LocalizerConfig(), np.random.default_rng(0))
    loc.reset_pose(0.0, 0.0, 0.0)
    for _ in range(30):
        assert loc.predict(np.array([0.2, 0.0, 0.01]), 0.2 / SPEED)
    s = loc.summary()
    h = s.hypotheses
    assert h[:, 3].sum() >= 0.99 and s.residual <= 0.01
    assert (np.diff(h[:, 3]) <= 0).all()                   # the heaviest first
    assert len(h) > 30 and len(h) < len(loc.states)         # more than the old 30 clusters, fewer than the states
    w = h[:, 3] / h[:, 3].sum()
    mean = w @ h[:, :2]
    cov = ((h[:, :2] - mean) * w[:, None]).T @ (h[:, :2] - mean)
    assert np.allclose(mean, s.mean[:2], atol=0.02)
    assert np.sqrt(np.diag(cov)) == pytest.approx(np.sqrt(np.diag(s.cov)[:2]), rel=0.1)
    spread = np.ptp(h[:, 1])
    assert spread > 0.8                                      # reads as a metre of uncertainty across the track
    # a belief on one state is one hypothesis of weight 1
    loc.reset_pose(1.0, 0.5, 0.2)
    h1 = loc.summary().hypotheses
    assert h1.shape == (1, 4) and h1[0, 3] == 1.0 and np.allclose(h1[0, :3], (1.0, 0.5, 0.2))


@pytest.mark.parametrize("d, turn", [(1.0, 0.0), (1.0, 0.8)])
def test_a_long_step_spreads_like_the_model_within_the_budget(open_floor, d, turn):
    """A sparse log's metre between scans: the model's full spread, on at most motion_deposits nodes."""
    motion = MotionModel(trans_per_m=0.1, rot_per_rad=0.3, rot_per_m=0.05, jitter_xy=0.1, jitter_theta=0.03)
    cfg = LocalizerConfig(motion_deposits=20_000)
    loc = MarkovLocalizer(open_floor, {}, motion, cfg, np.random.default_rng(0))
    loc.reset_pose(2.0, 0.0, 0.0)
    for _ in range(3):
        assert loc.predict(np.array([d, 0.0, turn]), 1.0)
        assert len(loc.states) <= cfg.motion_deposits
    st, sl, sr = motion.widths(d, turn, 1.0)
    _, sig = belief_moments(loc)
    assert sig[2] == pytest.approx(math.sqrt(3) * sr, rel=0.2)          # heading: the model's, step by step
    assert loc.p.sum() + loc.floor * loc.n_inactive == pytest.approx(1.0)
