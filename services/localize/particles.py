"""A plain particle filter (Monte Carlo localization) on the grid localizer's own perceptual model: the
baseline bench/localize.py measures grid Markov localization against (issue 16).

Particles are continuous poses; the motion update samples the motion model of §3.1.3 (the same widths and
the same banana geometry as kernels.motion_deposit); the perceptual update weighs each particle by
P(o | ξ)^w of every beam, looked up in the distance table of the state containing it (as the grid does);
low-variance resampling when the effective sample size drops below half. No reading filter, no injection
of random particles: the textbook filter. Pure: arrays in, arrays out; randomness from the Generator.
"""

from __future__ import annotations

import math

import numpy as np

from services.localize import kernels
from services.localize.core import SensorSetup, validate_scan
from services.localize.motion import MotionModel
from services.localize.state_space import THETA0, StateGrid
from shared.geometry import normalize_angle


class ParticleFilter:
    """N weighted particles (x, y, θ) over the free space of a state grid."""

    def __init__(self, grid: StateGrid, setup: SensorSetup, motion: MotionModel, n: int,
                 rng: np.random.Generator) -> None:
        if not (isinstance(n, int) and n >= 1):
            raise ValueError(f"n: expected a positive number of particles, got {n!r}")
        self.grid, self.setup, self.motion, self.n, self.rng = grid, setup, motion, n, rng
        self.reset_global()

    def reset_global(self) -> None:
        """Uniform over the free cells (and inside each cell) and every heading."""
        g = self.grid
        c = self.rng.integers(0, g.n_free, self.n)
        h = g.resolution / 2
        self.x = np.column_stack([g.cell_x[c] + self.rng.uniform(-h, h, self.n),
                                  g.cell_y[c] + self.rng.uniform(-h, h, self.n),
                                  self.rng.uniform(-math.pi, math.pi, self.n)])
        self.logw = np.zeros(self.n)

    def reset_pose(self, x: float, y: float, theta: float) -> None:
        self.x = np.tile(np.array([x, y, theta], dtype=np.float64), (self.n, 1))
        self.logw = np.zeros(self.n)

    def predict(self, delta: np.ndarray, dt: float = 0.0) -> None:
        """Each particle moved by the robot-frame motion with errors drawn from the motion model."""
        dx, dy, dth = (float(v) for v in delta)
        trans = math.hypot(dx, dy)
        sig_t, sig_l, sig_r = self.motion.widths(trans, dth, dt)
        phi = math.atan2(dy, dx) if trans > 1e-9 else 0.0
        er = self.rng.normal(0.0, sig_r, self.n) if sig_r > 0 else np.zeros(self.n)
        et = self.rng.normal(0.0, sig_t, self.n) if sig_t > 0 else np.zeros(self.n)
        el = self.rng.normal(0.0, sig_l, self.n) if sig_l > 0 else np.zeros(self.n)
        head = self.x[:, 2] + phi + 0.5 * er
        self.x[:, 0] += (trans + et) * np.cos(head) - el * np.sin(head)
        self.x[:, 1] += (trans + et) * np.sin(head) + el * np.cos(head)
        self.x[:, 2] = normalize_angle(self.x[:, 2] + dth + er)

    def states(self) -> np.ndarray:
        """The grid state containing each particle; -1 outside free space."""
        g = self.grid
        ix, iy = g.grid.world_to_cell(self.x[:, 0], self.x[:, 1])
        ix, iy = np.asarray(ix), np.asarray(iy)
        inside = (ix >= 0) & (iy >= 0) & (ix < g.grid.nx) & (iy < g.grid.ny)
        c = np.full(self.n, -1, dtype=np.int64)
        c[inside] = g.index[iy[inside], ix[inside]]
        k = np.floor((normalize_angle(self.x[:, 2]) - THETA0) / g.dtheta).astype(np.int64) % g.n_theta
        return np.where(c >= 0, c * g.n_theta + k, -1)

    def correct(self, ranges: np.ndarray, angles: np.ndarray, range_max: float) -> None:
        """Weigh every particle by the scan (all beams, eq. 4 on samples); resample if degenerate."""
        r, a = validate_scan(ranges, angles, range_max)
        st = self.setup
        zbins = st.tables.measured_bins(r, min(range_max, st.model.max_range))
        dir_idx = st.dir_index(self.grid, a)
        s = self.states()
        ok = s >= 0
        if not ok.any():
            self.reset_global()
            return
        ll = np.empty(int(ok.sum()))
        kernels.scan_loglik(s[ok], self.grid.n_theta, st.dist, dir_idx, zbins, np.arange(len(r), dtype=np.int64),
                            st.tables.logp, ll)
        self.logw[~ok] = -np.inf
        self.logw[ok] += st.tables.weight * ll
        self.logw -= self.logw.max()
        w = np.exp(self.logw)
        w /= w.sum()
        if 1.0 / np.sum(w * w) < self.n / 2:
            u = (self.rng.random() + np.arange(self.n)) / self.n
            pick = np.minimum(np.searchsorted(np.cumsum(w), u), self.n - 1)
            self.x = self.x[pick].copy()
            self.logw = np.zeros(self.n)

    def weights(self) -> np.ndarray:
        w = np.exp(self.logw - self.logw.max())
        return w / w.sum()

    def estimate(self) -> np.ndarray:
        """The weighted mean pose (circular in θ)."""
        w = self.weights()
        return np.array([w @ self.x[:, 0], w @ self.x[:, 1],
                         math.atan2(w @ np.sin(self.x[:, 2]), w @ np.cos(self.x[:, 2]))])
