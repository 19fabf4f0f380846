"""Sensor interpretation P(c_xy | o) (§3.2.2, Fig. 10): the back-propagation network and a hand-made model.

Both inverse sensor models read the same encoding of a cell (§3.2.2: "an encoding of a specific x-y
location, encoded in polar coordinates, relative to the robot's local coordinate system", plus "the
four sensor readings that are geometrically closest"): for a ring of `count` readings at `spacing`
radians, a cell at distance rho and bearing beta (robot frame) lies between readings k0 and k0 + 1,
and its features are

    [rho / R, frac, z[k0 - 1], z[k0], z[k0 + 1], z[k0 + 2]] (readings / range_max)

with frac = (beta - angle0) / spacing - k0 in [0, 1). The encoding is rotation invariant, so one
network serves every transducer of the ring.

The network is trained with class-balanced cross-entropy: its output is then P(c | o) under a prior
of 0.5, which is exactly what the odds update of Table 3 assumes (eq. 18 with P(c_xy) = 0.5), so
readings that tell nothing about a cell (occluded cells) give ~0.5 and leave the map alone.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np

from shared.geometry import TWO_PI

N_FEATURES = 6                 # rho, frac, four closest readings
ENCODING = "polar4-v1"         # version tag of the encoding above, stored with the weights
P_EPS = 1e-4                   # probabilities are kept in [P_EPS, 1 - P_EPS] so log-odds stay finite
_BLOCK = 240                   # rows per matrix product in the forward pass (240 * 32 * 32 < 2^18)


class InterpretationError(ValueError):
    """Weights or sensor geometry that cannot be used for interpretation."""


@dataclass(frozen=True)
class RingGeometry:
    """A ring of range readings around the robot (sonar: 24 at 15°; the merged laser scan: 360 at 1°)."""

    sensor: str                   # "sonar" | "laser"
    count: int
    angle0: float                 # robot-frame direction of reading 0, rad
    spacing: float                # rad between adjacent readings; count * spacing == 2 pi
    range_max: float              # m, a reading with no return
    perceptual_range: float       # m, cells this close to the robot are interpreted (§3.2.2: 3-5 m)
    cone: float = 0.0             # rad, full opening angle of one transducer (sonar)
    rim_radius: float = 0.0       # m, transducers sit on the rim facing outward (sonar)

    def __post_init__(self) -> None:
        if self.count < 4:
            raise InterpretationError(f"a ring needs >= 4 readings, got {self.count}")
        if not (self.spacing > 0 and abs(self.count * self.spacing - TWO_PI) < 1e-3):
            raise InterpretationError(f"{self.count} readings at {self.spacing:.5f} rad do not make a full ring")
        if not (self.range_max > 0 and self.perceptual_range > 0):
            raise InterpretationError("range_max and perceptual_range must be positive")

    def compatible(self, other: RingGeometry) -> bool:
        """Whether scans of `other` can be read by a model made for this ring."""
        return (self.count == other.count and abs(self.spacing - other.spacing) < 1e-4
                and abs(math.remainder(self.angle0 - other.angle0, TWO_PI)) < 1e-4
                and abs(self.range_max - other.range_max) < 1e-3)


def ring_from_angles(sensor: str, angles: np.ndarray, range_max: float, perceptual_range: float,
                     cone: float = 0.0, rim_radius: float = 0.0) -> RingGeometry:
    """The ring geometry of a scan given its beam directions, or InterpretationError if not a uniform ring."""
    a = np.asarray(angles, dtype=np.float64).reshape(-1)
    n = a.shape[0]
    if n < 4 or not np.isfinite(a).all():
        raise InterpretationError(f"expected >= 4 finite beam angles, got {n}")
    spacing = TWO_PI / n
    expected = a[0] + spacing * np.arange(n)
    dev = np.abs(np.remainder(a - expected + math.pi, TWO_PI) - math.pi)
    if dev.max() > 1e-3:
        raise InterpretationError(f"beam angles are not a uniform ring of {n} (off by {dev.max():.4f} rad)")
    return RingGeometry(sensor, n, float(a[0]), spacing, float(range_max), float(perceptual_range),
                        float(cone), float(rim_radius))


def ring_position(dx: np.ndarray, dy: np.ndarray, theta: float,
                  ring: RingGeometry) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rho, k0, frac) of cells at world offsets (dx, dy) from a robot heading `theta`: the cell lies
    between readings k0 and k0 + 1, a fraction `frac` of the spacing past k0."""
    dx = np.asarray(dx, dtype=np.float64)
    dy = np.asarray(dy, dtype=np.float64)
    rho = np.hypot(dx, dy)
    phi = np.remainder(np.arctan2(dy, dx) - theta - ring.angle0, TWO_PI) / ring.spacing
    k0 = np.floor(phi).astype(np.int64)
    frac = phi - k0
    return rho, k0 % ring.count, frac


def encode_cells(dx: np.ndarray, dy: np.ndarray, theta: float, ranges: np.ndarray,
                 ring: RingGeometry) -> tuple[np.ndarray, np.ndarray]:
    """Features (N, 6) float32 of cells at world offsets (dx, dy) from a robot heading `theta` (§3.2.2),
    and each cell's k0 (the reading just before it)."""
    rho, k0, frac = ring_position(dx, dy, theta, ring)
    z = np.minimum(np.asarray(ranges, dtype=np.float64), ring.range_max) / ring.range_max
    out = np.empty((rho.shape[0], N_FEATURES), dtype=np.float32)
    out[:, 0] = rho / ring.perceptual_range
    out[:, 1] = frac
    n = ring.count
    for j, off in enumerate((-1, 0, 1, 2)):
        out[:, 2 + j] = z[(k0 + off) % n]
    return out, k0


class InverseSensorModel(Protocol):
    """P(c_xy | o) for encoded cells (§3.2.2): features (N, 6) -> probabilities (N,)."""

    ring: RingGeometry
    name: str

    def predict(self, features: np.ndarray) -> np.ndarray: ...


# --------------------------------------------------------------------------------------------------
# The hand-crafted models ("traditional approaches ... crafted by hand", §3.2.2)
# --------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class HandSonarModel:
    """A classic cone model: free inside the cone before the echo, occupied on the echo's arc, weighted
    toward 0.5 off the axis; a reading with no echo is free (less surely) out to the perceptual range.
    The two transducers whose axes are closest to the cell each contribute (summed in log-odds)."""

    ring: RingGeometry
    p_occ: float = 0.7
    p_free: float = 0.3
    p_free_no_echo: float = 0.4
    tolerance: float = 0.15       # m, half-width of the echo's arc
    name: str = "handmade"

    def predict(self, features: np.ndarray) -> np.ndarray:
        f = np.asarray(features, dtype=np.float64)
        ring = self.ring
        rho = f[:, 0] * ring.perceptual_range
        beta = f[:, 1] * ring.spacing           # angle from the axis of transducer k0
        cx, cy = rho * np.cos(beta), rho * np.sin(beta)
        half = 0.5 * ring.cone if ring.cone > 0 else 0.5 * ring.spacing
        l_total = np.zeros(f.shape[0])
        for j, axis in ((3, 0.0), (4, ring.spacing)):
            sx, sy = ring.rim_radius * math.cos(axis), ring.rim_radius * math.sin(axis)
            vx, vy = cx - sx, cy - sy
            r_s = np.hypot(vx, vy)
            alpha = np.abs(np.remainder(np.arctan2(vy, vx) - axis + math.pi, TWO_PI) - math.pi)
            inside = alpha <= half
            weight = np.where(inside, 1.0 - (alpha / half) ** 2, 0.0)
            z = f[:, j] * ring.range_max
            echo = z < ring.range_max - 1e-6
            lo = np.where(echo & (r_s < z - self.tolerance), _logit(self.p_free), 0.0)
            lo = np.where(echo & (np.abs(r_s - z) <= self.tolerance), _logit(self.p_occ), lo)
            lo = np.where(~echo & (r_s < ring.perceptual_range), _logit(self.p_free_no_echo), lo)
            l_total += weight * lo
        return _clip_p(_sigmoid(l_total)).astype(np.float32)


@dataclass(frozen=True)
class HandLaserModel:
    """A ray model per cell: its closest beam says free before the reading, occupied at it (±tolerance),
    nothing beyond; a max-range beam says free out to the perceptual range. (The map's laser layer runs
    the same model by walking each beam's cells, `kernels.laser_evidence`.)"""

    ring: RingGeometry
    p_occ: float = 0.9
    p_free: float = 0.3
    tolerance: float = 0.1
    name: str = "handmade"

    def predict(self, features: np.ndarray) -> np.ndarray:
        f = np.asarray(features, dtype=np.float64)
        rho = f[:, 0] * self.ring.perceptual_range
        z = np.where(f[:, 1] < 0.5, f[:, 3], f[:, 4]) * self.ring.range_max
        echo = z < self.ring.range_max - 1e-6
        p = np.full(f.shape[0], 0.5)
        p = np.where(echo & (rho < z - self.tolerance), self.p_free, p)
        p = np.where(echo & (np.abs(rho - z) <= self.tolerance), self.p_occ, p)
        p = np.where(~echo & (rho < self.ring.perceptual_range), self.p_free, p)
        return _clip_p(p).astype(np.float32)


def hand_model(ring: RingGeometry) -> HandSonarModel | HandLaserModel:
    """The hand-crafted inverse model for a ring."""
    return HandSonarModel(ring) if ring.sensor == "sonar" else HandLaserModel(ring)


# --------------------------------------------------------------------------------------------------
# The interpretation network (Fig. 10a): a multi-layer perceptron trained with back-propagation
# --------------------------------------------------------------------------------------------------

@dataclass
class InterpretationNetwork:
    """tanh hidden layers and a logistic output unit: features (N, 6) -> P(c_xy | o) (§3.2.2)."""

    ring: RingGeometry
    weights: list[np.ndarray]
    biases: list[np.ndarray]
    meta: dict = field(default_factory=dict)
    name: str = "network"

    @staticmethod
    def initial(ring: RingGeometry, hidden: tuple[int, ...], rng: np.random.Generator) -> InterpretationNetwork:
        """Small random weights (Glorot-uniform) from the caller's generator."""
        sizes = (N_FEATURES, *hidden, 1)
        ws, bs = [], []
        for a, b in zip(sizes[:-1], sizes[1:], strict=True):
            lim = math.sqrt(6.0 / (a + b))
            ws.append(rng.uniform(-lim, lim, (a, b)).astype(np.float32))
            bs.append(np.zeros(b, dtype=np.float32))
        return InterpretationNetwork(ring, ws, bs)

    def logits(self, features: np.ndarray) -> np.ndarray:
        x = np.asarray(features, dtype=np.float32)
        out = np.empty(x.shape[0], dtype=np.float32)
        # Row blocks keep every product below OpenBLAS's threading threshold: threaded GEMMs of this
        # size take 10-20 ms instead of 0.1 ms when the machine's cores are busy.
        for s in range(0, x.shape[0], _BLOCK):
            h = x[s:s + _BLOCK]
            for w, b in zip(self.weights[:-1], self.biases[:-1], strict=True):
                h = np.tanh(h @ w + b)
            out[s:s + _BLOCK] = (h @ self.weights[-1] + self.biases[-1])[:, 0]
        return out

    def predict(self, features: np.ndarray) -> np.ndarray:
        return _clip_p(_sigmoid(self.logits(features))).astype(np.float32)

    def copy(self) -> InterpretationNetwork:
        return InterpretationNetwork(self.ring, [w.copy() for w in self.weights], [b.copy() for b in self.biases],
                                     dict(self.meta))

    # --- persistence -----------------------------------------------------------------------------
    def save(self, path: str | Path) -> None:
        r = self.ring
        arrays = {f"w{i}": w for i, w in enumerate(self.weights)} | {f"b{i}": b for i, b in enumerate(self.biases)}
        meta = {"encoding": ENCODING, "sensor": r.sensor, "count": r.count, "angle0": r.angle0,
                "spacing": r.spacing, "range_max": r.range_max, "perceptual_range": r.perceptual_range,
                "cone": r.cone, "rim_radius": r.rim_radius, "layers": len(self.weights)} | self.meta
        import json
        import os

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        with open(tmp, "wb") as fh:
            np.savez(fh, meta=np.array(json.dumps(meta, sort_keys=True)), **arrays)
        os.replace(tmp, path)          # readers never see a half-written file

    @staticmethod
    def load(path: str | Path) -> InterpretationNetwork:
        """Weights written by `save` (`rhino train-sensor-net`); InterpretationError names what is wrong."""
        import json

        try:
            with np.load(path, allow_pickle=False) as z:
                meta = json.loads(str(z["meta"]))
                n = int(meta["layers"])
                # Own, contiguous float32 copies, independent of the archive.
                ws = [np.array(z[f"w{i}"], dtype=np.float32, order="C", copy=True) for i in range(n)]
                bs = [np.array(z[f"b{i}"], dtype=np.float32, order="C", copy=True) for i in range(n)]
        except (OSError, KeyError, ValueError, TypeError) as e:
            raise InterpretationError(f"{path}: cannot read interpretation weights: {e}") from e
        if meta.get("encoding") != ENCODING:
            raise InterpretationError(f"{path}: encoding {meta.get('encoding')!r}, expected {ENCODING!r}")
        prev = N_FEATURES
        for i, (w, b) in enumerate(zip(ws, bs, strict=True)):
            if w.ndim != 2 or w.shape[0] != prev or b.shape != (w.shape[1],) or not np.isfinite(w).all():
                raise InterpretationError(f"{path}: layer {i} has shape {w.shape} / {b.shape}")
            prev = w.shape[1]
        if prev != 1:
            raise InterpretationError(f"{path}: the last layer must have one output, has {prev}")
        ring = RingGeometry(meta["sensor"], int(meta["count"]), float(meta["angle0"]), float(meta["spacing"]),
                            float(meta["range_max"]), float(meta["perceptual_range"]), float(meta["cone"]),
                            float(meta["rim_radius"]))
        keep = {k: v for k, v in meta.items() if k not in ("encoding", "sensor", "count", "angle0", "spacing",
                                                          "range_max", "perceptual_range", "cone",
                                                          "rim_radius", "layers")}
        return InterpretationNetwork(ring, ws, bs, keep)


@dataclass(frozen=True)
class TrainingResult:
    network: InterpretationNetwork
    train_loss: list[float]
    heldout_loss: list[float]
    best_epoch: int


def class_weights(y: np.ndarray) -> np.ndarray:
    """Per-pattern weights giving both classes equal total weight (the 0.5 prior of Table 3)."""
    y = np.asarray(y, dtype=bool)
    n1 = max(int(y.sum()), 1)
    n0 = max(int((~y).sum()), 1)
    return np.where(y, 0.5 * len(y) / n1, 0.5 * len(y) / n0).astype(np.float32)


def balanced_log_loss(p: np.ndarray, y: np.ndarray) -> float:
    """Class-balanced mean negative log-likelihood (nats) of labels y under predictions p."""
    p = _clip_p(np.asarray(p, dtype=np.float64))
    y = np.asarray(y, dtype=bool)
    w = class_weights(y).astype(np.float64)
    ll = np.where(y, np.log(p), np.log1p(-p))
    return float(-(w * ll).sum() / w.sum())


def train_network(x: np.ndarray, y: np.ndarray, x_val: np.ndarray, y_val: np.ndarray, ring: RingGeometry,
                  rng: np.random.Generator, hidden: tuple[int, ...] = (32, 32), epochs: int = 20,
                  batch: int = 512, lr: float = 3e-3, weight_decay: float = 1e-5,
                  progress: Callable[[int, float, float], None] | None = None) -> TrainingResult:
    """Back-propagation (§3.2.2) of the class-balanced cross-entropy with Adam steps on shuffled minibatches.

    Keeps the weights of the epoch with the lowest held-out loss; `progress(epoch, train, heldout)` is
    called after every epoch.
    """
    x = np.ascontiguousarray(x, dtype=np.float32)
    y = np.asarray(y, dtype=bool)
    if x.ndim != 2 or x.shape[1] != N_FEATURES or len(x) != len(y) or len(x) == 0:
        raise InterpretationError(f"expected features (N, {N_FEATURES}) and N labels, got {x.shape}, {y.shape}")
    net = InterpretationNetwork.initial(ring, hidden, rng)
    w_pat = class_weights(y)
    yf = y.astype(np.float32)
    params = net.weights + net.biases
    m = [np.zeros_like(p) for p in params]
    v = [np.zeros_like(p) for p in params]
    b1, b2, eps = 0.9, 0.999, 1e-8
    step = 0
    best = (math.inf, net.copy(), 0)
    train_hist, val_hist = [], []
    for epoch in range(1, epochs + 1):
        order = rng.permutation(len(x))
        total, weight = 0.0, 0.0
        for s in range(0, len(x), batch):
            idx = order[s:s + batch]
            grads, loss = _backprop(net, x[idx], yf[idx], w_pat[idx])
            total += loss
            weight += float(w_pat[idx].sum())
            step += 1
            lr_t = lr * math.sqrt(1 - b2 ** step) / (1 - b1 ** step)
            for p, g, mi, vi in zip(params, grads, m, v, strict=True):
                g = g + weight_decay * p
                mi *= b1
                mi += (1 - b1) * g
                vi *= b2
                vi += (1 - b2) * g * g
                p -= (lr_t * mi / (np.sqrt(vi) + eps)).astype(np.float32)
        train_hist.append(total / max(weight, 1e-12))
        val = balanced_log_loss(net.predict(x_val), y_val) if len(x_val) else train_hist[-1]
        val_hist.append(val)
        if val < best[0]:
            best = (val, net.copy(), epoch)
        if progress is not None:
            progress(epoch, train_hist[-1], val)
    return TrainingResult(best[1], train_hist, val_hist, best[2])


def _backprop(net: InterpretationNetwork, x: np.ndarray, y: np.ndarray,
              w: np.ndarray) -> tuple[list[np.ndarray], float]:
    """Gradients of the summed weighted cross-entropy (divided by the batch weight) and the summed loss."""
    acts = [x]
    h = x
    for wi, bi in zip(net.weights[:-1], net.biases[:-1], strict=True):
        h = np.tanh(h @ wi + bi)
        acts.append(h)
    z = (h @ net.weights[-1] + net.biases[-1])[:, 0]
    p = _sigmoid(z)
    # log(1 + e^-|z|) form keeps the loss finite for confident outputs
    loss = float((w * (np.maximum(z, 0) - z * y + np.log1p(np.exp(-np.abs(z))))).sum())
    wsum = float(w.sum())
    delta = ((p - y) * w / wsum)[:, None].astype(np.float32)
    gw: list[np.ndarray] = [None] * len(net.weights)   # type: ignore[list-item]
    gb: list[np.ndarray] = [None] * len(net.biases)    # type: ignore[list-item]
    for layer in range(len(net.weights) - 1, -1, -1):
        gw[layer] = acts[layer].T @ delta
        gb[layer] = delta.sum(axis=0)
        if layer > 0:
            delta = (delta @ net.weights[layer].T) * (1.0 - acts[layer] ** 2)
    return gw + gb, loss


def _sigmoid(z: np.ndarray) -> np.ndarray:
    z = np.asarray(z)
    return np.where(z >= 0, 1.0 / (1.0 + np.exp(-np.abs(z))), np.exp(-np.abs(z)) / (1.0 + np.exp(-np.abs(z))))


def _logit(p: float) -> float:
    return math.log(p / (1.0 - p))


def _clip_p(p: np.ndarray) -> np.ndarray:
    return np.clip(p, P_EPS, 1.0 - P_EPS)


# Perceptual ranges (§3.2.2: "between 3 and 5 meters").
PERCEPTUAL_RANGE = {"sonar": 4.0, "laser": 5.0}


def default_ring(sensor: str, perceptual_range: float | None = None) -> RingGeometry:
    """The ring of the robot profile's sonars (24 at 15°, on the rim) or of the merged laser scan (360 at 1°)."""
    from shared.robot import DEFAULT_ROBOT

    if sensor == "sonar":
        s = DEFAULT_ROBOT.sonar
        return RingGeometry("sonar", s.count, float(s.angles()[0]), TWO_PI / s.count, s.max_range,
                            perceptual_range or PERCEPTUAL_RANGE["sonar"], s.cone, DEFAULT_ROBOT.radius)
    if sensor == "laser":
        s = DEFAULT_ROBOT.laser
        return RingGeometry("laser", s.n_beams, float(s.angles()[0]), TWO_PI / s.n_beams, s.max_range,
                            perceptual_range or PERCEPTUAL_RANGE["laser"])
    raise InterpretationError(f"sensor must be 'sonar' or 'laser', got {sensor!r}")


WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"


def weights_path(sensor: str, directory: str | Path | None = None) -> Path:
    """Where the shipped (or given) weights of a sensor's interpretation network live."""
    return Path(directory or WEIGHTS_DIR) / f"{sensor}.npz"
