"""The probabilistic motion model P(ξ | ξ', o) of §3.1.3 (Fig. 6).

Two independent, zero-centred Gaussians model translational and rotational error, with widths
proportional to the motion: σ_trans = trans_per_m * |Δs|, σ_rot = rot_per_rad * |Δθ| + rot_per_m * |Δs|.
The rotational error accumulates along the path, which bends the spread of a long motion into the
banana of Fig. 6. The widths must cover odometry's systematic error too (the simulated encoders
count translation 0.4 % long and rotation 0.6 % short, and drift 0.002 rad per metre).

On top, motion the encoders never see (visitors pushing the robot, §1; wheels slipping) is a random
walk: jitter_xy (m) and jitter_theta (rad) per square root of a second, in every direction. Without
it a belief concentrated on one cell could not follow a robot that is pushed while standing still.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class MotionModel:
    trans_per_m: float = 0.03      # σ of the translational error per metre travelled
    rot_per_rad: float = 0.03      # σ of the rotational error per radian turned
    rot_per_m: float = 0.01        # σ of the rotational error (rad) per metre travelled
    jitter_xy: float = 0.03        # σ of unseen motion, m per sqrt(s), along and across the heading
    jitter_theta: float = 0.01     # σ of unseen rotation, rad per sqrt(s)

    def __post_init__(self) -> None:
        for name in ("trans_per_m", "rot_per_rad", "rot_per_m", "jitter_xy", "jitter_theta"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0 <= v <= 1):
                raise ValueError(f"motion model {name}: expected a number in [0, 1], got {v!r}")

    def widths(self, trans: float, rot: float, dt: float = 0.0) -> tuple[float, float, float]:
        """(σ along the motion in m, σ across it in m, σ_rot in rad) for a motion of `trans` metres and
        `rot` radians that took `dt` seconds."""
        j = math.sqrt(max(dt, 0.0))
        sig_t = math.hypot(self.trans_per_m * abs(trans), self.jitter_xy * j)
        sig_r = math.hypot(self.rot_per_rad * abs(rot) + self.rot_per_m * abs(trans), self.jitter_theta * j)
        return sig_t, self.jitter_xy * j, sig_r


def quadrature(sigma: float, cell: float, max_nodes: int = 41) -> tuple[np.ndarray, np.ndarray]:
    """Nodes and weights of a zero-mean distribution of std `sigma`, for spreading mass over grid cells.

    Up to 0.7 cells: three nodes at -cell, 0, +cell with weights ε, 1 - 2ε, ε, ε = σ² / (2 cell²), whose
    variance is exactly σ² (a random-walk stencil: even a small σ reaches the neighbouring cells).
    Wider: equal spacing h = min(σ, cell) over ±4σ with normalised Gaussian weights (for h <= σ the
    samples' variance equals σ² to many digits, and no two nodes are more than a cell apart); if that takes
    more than max_nodes, max_nodes of them over ±4σ or, below 21, the Gauss-Hermite nodes of N(0, σ²).
    """
    if not math.isfinite(sigma) or sigma <= 1e-3 * cell:
        return np.zeros(1), np.ones(1)
    if sigma <= 0.7 * cell:
        eps = sigma * sigma / (2.0 * cell * cell)
        return np.array([-cell, 0.0, cell]), np.array([eps, 1.0 - 2.0 * eps, eps])
    h = min(sigma, cell)
    n = 2 * int(math.ceil(4.0 * sigma / h)) + 1
    if n > max_nodes and max_nodes < 21:
        # few nodes for a wide kernel: Gauss-Hermite nodes, exact in the variance (and in every moment up
        # to 2 max_nodes - 1) however few
        x, w = np.polynomial.hermite_e.hermegauss(max(1, int(max_nodes)))
        return sigma * x, w / w.sum()
    if n > max_nodes:
        n = max_nodes
        h = 8.0 * sigma / (n - 1)
    nodes = (np.arange(n) - (n - 1) / 2) * h
    w = np.exp(-0.5 * (nodes / sigma) ** 2)
    return nodes, w / w.sum()
