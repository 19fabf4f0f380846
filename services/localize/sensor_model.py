"""The perceptual model P(o | dist(ξ)) of §3.1.2 (Fig. 4), its lookup tables and its maximum-likelihood fit.

A range reading o, given the distance d = dist(ξ) a noise-free sensor would measure at ξ in the map, is
drawn from a mixture (Fig. 4, right):

    hit    Gaussian N(o; d, σ), σ² = (sigma0 + sigma1 d)² + s²; what lies beyond max_range reads max range
    short  exponential λ e^(-λ o) on [0, d): a person or other unexpected obstacle in front of the wall
    rand   uniform on [0, max_range): anything else
    max    Dirac at max_range: no echo at all

with weights z_hit + z_short + z_rand + z_max = 1. s is how much dist varies inside the state cell ξ stands
for (the grid is 15 cm and 2°: a beam grazing a wall or passing an edge changes a lot across the cell),
so P(o | ξ) is the model averaged over the cell rather than taken at its centre; s is quantised into
`SPREAD_LEVELS`. The localizer uses the model as a lookup table over (measured bin, expected bin and
spread level); `fit_beam_model` estimates the parameters by maximum likelihood with EM from
(measurement, expected distance, spread) triples, which the bootstrapping of §3.1.2 produces from logs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from services.localize import kernels
from services.localize.errors import ModelError

SENSORS = ("laser", "sonar")
SPREAD_LEVELS = np.array([0.0, 0.03, 0.06, 0.12, 0.24, 0.48, 0.96, 1.92])   # m, within-cell spread of dist
MAX_FRACTION = 1.0 - 1e-4      # a reading at or above this fraction of max_range is a max-range reading
_SIGMA0_RANGE = (0.002, 3.0)    # m, the search range of the fit
_SIGMA1_RANGE = (0.0, 0.5)
_LAMBDA_RANGE = (0.01, 50.0)    # 1/m


@dataclass(frozen=True)
class BeamModel:
    """Parameters of P(o | dist) for one kind of range sensor (§3.1.2); metres."""

    sensor: str
    max_range: float
    z_hit: float
    z_short: float
    z_rand: float
    z_max: float
    sigma0: float
    sigma1: float
    lambda_short: float
    bin_size: float = 0.02
    info: dict[str, Any] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        validate_model(self)

    @property
    def weights(self) -> np.ndarray:
        return np.array([self.z_hit, self.z_short, self.z_rand, self.z_max])

    @property
    def n_bins(self) -> int:
        """Regular range bins below max range; bin n_bins is the max-range reading (or 'beyond range')."""
        return int(round(self.max_range / self.bin_size))

    def sigma(self, d: np.ndarray | float, spread: np.ndarray | float = 0.0) -> np.ndarray | float:
        """The hit component's standard deviation at expected distance d and within-cell spread."""
        return np.hypot(self.sigma0 + self.sigma1 * np.minimum(d, self.max_range), spread)

    def is_max(self, o: np.ndarray) -> np.ndarray:
        return np.asarray(o) >= self.max_range * MAX_FRACTION

    def components(self, o: np.ndarray, d: np.ndarray, spread: np.ndarray | float = 0.0) -> np.ndarray:
        """(4, N) unweighted likelihoods of each reading under hit, short, rand, max (densities per metre
        for readings below max range, probabilities for max-range readings)."""
        o = np.asarray(o, dtype=np.float64)
        d = np.asarray(d, dtype=np.float64)
        m = self.max_range
        is_max = self.is_max(o)
        beyond = d >= m
        sig = self.sigma(d, spread)
        out = np.zeros((4,) + o.shape)
        gauss = np.exp(-0.5 * ((o - d) / sig) ** 2) / (sig * math.sqrt(2 * math.pi))
        tail = 1.0 - kernels.normal_cdf(((m - d) / sig).ravel()).reshape(o.shape)
        out[0] = np.where(is_max, np.where(beyond, 1.0, tail), np.where(beyond, 0.0, gauss))
        lam = self.lambda_short
        reach = np.minimum(d, m)
        short = lam * np.exp(-lam * o) / -np.expm1(-lam * np.maximum(reach, 1e-6))
        out[1] = np.where(is_max | (o >= reach), 0.0, short)
        out[2] = np.where(is_max, 0.0, 1.0 / m)
        out[3] = np.where(is_max, 1.0, 0.0)
        return out

    def likelihood(self, o: np.ndarray, d: np.ndarray, spread: np.ndarray | float = 0.0) -> np.ndarray:
        """P(o | d) of the mixture for each pair (density below max range, probability at max range)."""
        return np.tensordot(self.weights, self.components(o, d, spread), axes=1)

    def to_dict(self) -> dict[str, Any]:
        return {"sensor": self.sensor, "max_range": self.max_range, "z_hit": self.z_hit, "z_short": self.z_short,
                "z_rand": self.z_rand, "z_max": self.z_max, "sigma0": self.sigma0, "sigma1": self.sigma1,
                "lambda_short": self.lambda_short, "bin_size": self.bin_size, "info": dict(self.info)}


def validate_model(m: BeamModel) -> None:
    """Raise ModelError naming the first parameter that cannot be used."""
    def need(ok: bool, name: str, what: str) -> None:
        if not ok:
            raise ModelError(f"{name}: expected {what}, got {getattr(m, name)!r}")

    need(m.sensor in SENSORS, "sensor", f"one of {SENSORS}")
    for name in ("max_range", "z_hit", "z_short", "z_rand", "z_max", "sigma0", "sigma1", "lambda_short",
                 "bin_size"):
        v = getattr(m, name)
        need(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v), name, "a finite number")
    need(0 < m.max_range <= 100, "max_range", "a range in (0, 100] m")
    for name in ("z_hit", "z_short", "z_rand", "z_max"):
        need(0 <= getattr(m, name) <= 1, name, "a weight in [0, 1]")
    total = m.z_hit + m.z_short + m.z_rand + m.z_max
    if abs(total - 1.0) > 1e-6:
        raise ModelError(f"z_hit + z_short + z_rand + z_max: expected 1, got {total!r}")
    need(m.z_rand > 0, "z_rand", "a weight > 0 (the uniform part keeps every reading possible)")
    need(m.sigma0 > 0, "sigma0", "a standard deviation > 0 m")
    need(m.sigma1 >= 0, "sigma1", "a growth of sigma per metre >= 0")
    need(m.lambda_short > 0, "lambda_short", "a rate > 0 per metre")
    need(0.001 <= m.bin_size <= 0.5, "bin_size", "a bin of 0.001 to 0.5 m")
    need(abs(m.max_range / m.bin_size - round(m.max_range / m.bin_size)) < 1e-6, "bin_size",
         f"a bin that divides max_range ({m.max_range} m) evenly")
    need(m.max_range / m.bin_size <= 5000, "bin_size", "at most 5000 bins over max_range")


def model_from_dict(data: Any, where: str = "model") -> BeamModel:
    """A BeamModel from parsed JSON; raises ModelError naming the field."""
    if not isinstance(data, dict):
        raise ModelError(f"{where}: expected a JSON object, got {type(data).__name__}")
    required = ("sensor", "max_range", "z_hit", "z_short", "z_rand", "z_max", "sigma0", "sigma1", "lambda_short")
    missing = [k for k in required if k not in data]
    if missing:
        raise ModelError(f"{where}: expected the fields {', '.join(required)}; missing {', '.join(missing)}")
    known = set(required) | {"bin_size", "info"}
    extra = sorted(set(data) - known)
    if extra:
        raise ModelError(f"{where}: unknown fields {', '.join(extra)}")
    info = data.get("info", {})
    if not isinstance(info, dict):
        raise ModelError(f"{where}: info: expected an object, got {type(info).__name__}")
    kw = {k: data[k] for k in required}
    kw["bin_size"] = data.get("bin_size", 0.02)
    try:
        return BeamModel(**kw, info=info)
    except ModelError as e:
        raise ModelError(f"{where}: {e}") from None
    except TypeError as e:
        raise ModelError(f"{where}: {e}") from None


# --------------------------------------------------------------------------------------------------
# Lookup tables over (measured bin, expected bin)
# --------------------------------------------------------------------------------------------------

def spread_level(spread: np.ndarray) -> np.ndarray:
    """Index into SPREAD_LEVELS of the level nearest (in log scale) to each spread (m); uint8."""
    s = np.asarray(spread, dtype=np.float64)
    with np.errstate(divide="ignore"):
        k = np.rint(np.log2(np.maximum(s, 1e-9) / SPREAD_LEVELS[1])) + 1
    return np.where(s < 0.5 * SPREAD_LEVELS[1], 0, np.clip(k, 1, len(SPREAD_LEVELS) - 1)).astype(np.uint8)


@dataclass(frozen=True)
class BeamTables:
    """The model discretised for the localizer's kernels (float32, [measured bin, expected code]).

    Bins 0..n-1 cover [b, b+1) * bin_size; bin n is a max-range reading (as measured) or "nothing within
    range" (as expected). An expected code is level * (n + 1) + expected bin, for the spread levels of
    SPREAD_LEVELS. `logp` is log P(z | code); `stats` packs, per pair, P^w, w * log P (w: the beam weight),
    P_short (an undisturbed reading would have been longer: the distance filter, §3.1.6) and P_long (it
    would have been shorter: the reading sees further than the map allows).
    """

    bin_size: float
    n_bins: int
    prob: np.ndarray = field(repr=False)
    logp: np.ndarray = field(repr=False)
    stats: np.ndarray = field(repr=False)
    weight: float = 1.0

    def measured_bins(self, ranges: np.ndarray, max_range: float) -> np.ndarray:
        """Bin index (int32) of each reading; max-range readings go to bin n_bins."""
        r = np.asarray(ranges, dtype=np.float64)
        b = np.clip((r / self.bin_size).astype(np.int64), 0, self.n_bins - 1)
        return np.where(r >= max_range * MAX_FRACTION, self.n_bins, b).astype(np.int32)

    def code(self, expected_bin: np.ndarray, level: np.ndarray) -> np.ndarray:
        return (np.asarray(level, dtype=np.int64) * (self.n_bins + 1) + expected_bin).astype(np.uint16)


def bin_probabilities(model: BeamModel, spread: float = 0.0) -> np.ndarray:
    """P(measured bin | expected bin) for one within-cell spread (m), (n+1, n+1); every column sums to 1."""
    n = model.n_bins
    w = model.bin_size
    m = model.max_range
    edges = np.arange(n + 1) * w                      # regular bin edges, edges[n] = max_range
    d = (np.arange(n) + 0.5) * w                      # expected distance at each regular bin's centre
    sig = model.sigma(d, spread)
    out = np.zeros((n + 1, n + 1))
    # hit: Gaussian mass per bin; what falls below 0 folds into bin 0, beyond max reads max range
    z = (edges[:, None] - d[None, :]) / sig[None, :]
    cdf = kernels.normal_cdf(z.ravel()).reshape(z.shape)
    hit = np.diff(cdf, axis=0)
    hit[0] += cdf[0]
    out[:n, :n] += model.z_hit * hit
    out[n, :n] += model.z_hit * (1.0 - cdf[n])
    out[n, n] += model.z_hit
    # short: exponential on [0, d), renormalised
    lam = model.lambda_short
    reach = np.append(d, m)
    lo = edges[:-1, None]
    hi = np.minimum(edges[1:, None], reach[None, :])
    mass = np.where(hi > lo, np.exp(-lam * lo) - np.exp(-lam * np.maximum(hi, lo)), 0.0)
    out[:n, :] += model.z_short * mass / -np.expm1(-lam * reach)[None, :]
    # rand and max
    out[:n, :] += model.z_rand * w / m
    out[n, :] += model.z_max
    return out


def beam_tables(model: BeamModel, weight: float = 1.0, short_margin: float = 0.0,
                long_margin: float = 0.0, margin_per_m: float = 0.0) -> BeamTables:
    """The lookup tables the kernels read, with each beam's likelihood raised to `weight` (§3.1.2).

    P_short is the probability that an undisturbed reading would have been longer than the measured one
    by more than `short_margin` + `margin_per_m` * d (the distance filter's test, §3.1.6); P_long that it
    would have been shorter by more than `long_margin` + `margin_per_m` * d (the consistency monitor's).
    The margins keep both tests from firing on the few centimetres (more, the further the wall) by which
    the belief's cell misses the robot's true pose: otherwise a belief a little off discards the very
    readings that would pull it back.
    """
    if not (math.isfinite(weight) and 0 < weight <= 1):
        raise ModelError(f"beam weight: expected a number in (0, 1], got {weight!r}")
    for name, v in (("short_margin", short_margin), ("long_margin", long_margin)):
        if not (math.isfinite(v) and 0 <= v <= model.max_range):
            raise ModelError(f"{name}: expected 0..max_range m, got {v!r}")
    if not (math.isfinite(margin_per_m) and 0 <= margin_per_m <= 1):
        raise ModelError(f"margin_per_m: expected 0..1, got {margin_per_m!r}")
    n = model.n_bins
    d = np.append((np.arange(n) + 0.5) * model.bin_size, np.inf)
    zc = (np.arange(n) + 0.5) * model.bin_size
    probs, stats = [], []
    for spread in SPREAD_LEVELS:
        p = np.maximum(bin_probabilities(model, float(spread)), 1e-300)
        logp = np.log(p)
        sig = model.sigma(np.minimum(d, model.max_range), float(spread))

        grow = margin_per_m * np.minimum(d, model.max_range)

        def below(margin: np.ndarray, sig: np.ndarray = sig) -> np.ndarray:
            u = (zc[:, None] - d[None, :] + margin[None, :]) / sig[None, :]
            return kernels.normal_cdf(np.nan_to_num(u, neginf=-1e9).ravel()).reshape(u.shape)

        p_short = np.zeros((n + 1, n + 1))
        p_long = np.zeros((n + 1, n + 1))
        p_short[:n, :] = 1.0 - below(short_margin + grow)   # undisturbed, longer than z + margin
        p_long[:n, :] = below(-(long_margin + grow))         # ... or shorter than z - margin: sees through a wall
        probs.append(p)
        stats.append(np.stack([np.exp(weight * logp), weight * logp, p_short, p_long], axis=-1))
    prob = np.concatenate(probs, axis=1)
    st = np.ascontiguousarray(np.concatenate(stats, axis=1), dtype=np.float32)
    return BeamTables(model.bin_size, n, prob, np.log(prob).astype(np.float32), st, weight)


# --------------------------------------------------------------------------------------------------
# Maximum-likelihood fit (EM over the mixture, §3.1.2)
# --------------------------------------------------------------------------------------------------

def log_likelihood(model: BeamModel, o: np.ndarray, d: np.ndarray, spread: np.ndarray | float = 0.0) -> float:
    """Mean log P(o | d) over the pairs (the fit's objective)."""
    return float(np.mean(np.log(np.maximum(model.likelihood(o, d, spread), 1e-300))))


def _golden(f, lo: float, hi: float, iters: int = 40) -> float:
    """The maximiser of a unimodal f on [lo, hi] by golden-section search."""
    g = (math.sqrt(5) - 1) / 2
    a, b = lo, hi
    c, e = b - g * (b - a), a + g * (b - a)
    fc, fe = f(c), f(e)
    for _ in range(iters):
        if fc > fe:
            b, e, fe = e, c, fc
            c = b - g * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, e, fe
            e = a + g * (b - a)
            fe = f(e)
    return (a + b) / 2


def _fit_sigma(o: np.ndarray, d: np.ndarray, spread: np.ndarray, r: np.ndarray, s0: float,
               s1: float) -> tuple[float, float]:
    """Maximise sum r * log N(o; d, hypot(s0 + s1 d, spread)) over (s0, s1) by coordinate ascent."""
    keep = r > 1e-6
    o, d, spread, r = o[keep], d[keep], spread[keep], r[keep]
    if r.sum() <= 0:
        return s0, s1
    e2 = (o - d) ** 2
    sp2 = spread ** 2

    def ll(a: float, b: float) -> float:
        v = (a + b * d) ** 2 + sp2
        return float(np.sum(r * (-0.5 * np.log(v) - 0.5 * e2 / v)))

    for _ in range(4):
        s0 = _golden(lambda a, b=s1: ll(a, b), *_SIGMA0_RANGE)
        s1 = _golden(lambda b, a=s0: ll(a, b), *_SIGMA1_RANGE)
    return s0, s1


def _fit_lambda(o: np.ndarray, d: np.ndarray, r: np.ndarray, lam: float) -> float:
    """Maximise sum r * log(λ e^(-λ o) / (1 - e^(-λ d))) over λ (the truncated exponential's MLE)."""
    keep = r > 1e-6
    o, d, r = o[keep], np.maximum(d[keep], 1e-3), r[keep]
    if r.sum() <= 0:
        return lam

    def ll(log_lam: float) -> float:
        la = math.exp(log_lam)
        return float(np.sum(r * (log_lam - la * o - np.log(-np.expm1(-la * d)))))

    return math.exp(_golden(ll, math.log(_LAMBDA_RANGE[0]), math.log(_LAMBDA_RANGE[1])))


def fit_beam_model(o: np.ndarray, d: np.ndarray, init: BeamModel, max_iter: int = 200, tol: float = 1e-7,
                   rng: np.random.Generator | None = None, max_pairs: int = 200_000,
                   spread: np.ndarray | None = None) -> BeamModel:
    """Maximum-likelihood parameters of the mixture for (measurement, expected distance[, within-cell
    spread]) triples, by EM.

    E-step: each pair's responsibility per component; M-step: weights are the mean responsibilities,
    (sigma0, sigma1) and lambda maximise their components' expected log-likelihood. Stops when the mean
    log-likelihood improves by less than `tol`. At most `max_pairs` pairs are used (a random subset).
    """
    o = np.asarray(o, dtype=np.float64).ravel()
    d = np.asarray(d, dtype=np.float64).ravel()
    sp = np.zeros_like(d) if spread is None else np.asarray(spread, dtype=np.float64).ravel()
    if o.shape != d.shape or sp.shape != d.shape:
        raise ModelError(f"fit: expected as many measurements as distances (and spreads), got {o.shape}, "
                         f"{d.shape} and {sp.shape}")
    ok = np.isfinite(o) & np.isfinite(d) & np.isfinite(sp) & (o >= 0) & (d >= 0) & (sp >= 0)
    o, d, sp = np.minimum(o[ok], init.max_range), np.minimum(d[ok], init.max_range), sp[ok]
    if len(o) < 100:
        raise ModelError(f"fit: expected at least 100 valid pairs, got {len(o)}")
    if len(o) > max_pairs:
        pick = (rng or np.random.default_rng(0)).choice(len(o), max_pairs, replace=False)
        o, d, sp = o[pick], d[pick], sp[pick]
    model = init
    prev = -math.inf
    it = 0
    while it < max_iter:
        it += 1
        comp = model.components(o, d, sp) * model.weights[:, None]
        total = np.maximum(comp.sum(axis=0), 1e-300)
        ll = float(np.mean(np.log(total)))
        r = comp / total
        z = r.mean(axis=1)
        z = np.maximum(z, [0.0, 0.0, 1e-6, 0.0])
        z = z / z.sum()
        below = ~model.is_max(o)
        s0, s1 = _fit_sigma(o[below], d[below], sp[below], r[0][below], model.sigma0, model.sigma1)
        lam = _fit_lambda(o, d, r[1], model.lambda_short)
        model = replace(model, z_hit=float(z[0]), z_short=float(z[1]), z_rand=float(z[2]),
                        z_max=float(1.0 - z[0] - z[1] - z[2]), sigma0=s0, sigma1=s1, lambda_short=lam)
        if ll - prev < tol:
            break
        prev = ll
    final = log_likelihood(model, o, d, sp)
    return replace(model, info={**init.info, "pairs": int(len(o)), "em_iterations": it,
                                "mean_log_likelihood": round(final, 6)})


def parameter_change(a: BeamModel, b: BeamModel) -> float:
    """The largest change between two models' parameters (weights absolute, lengths relative)."""
    dz = float(np.max(np.abs(a.weights - b.weights)))
    rel = [abs(a.sigma0 - b.sigma0) / max(a.sigma0, b.sigma0),
           abs(a.sigma1 - b.sigma1) / max(a.sigma1, b.sigma1, 1e-3),
           abs(a.lambda_short - b.lambda_short) / max(a.lambda_short, b.lambda_short)]
    return max(dz, *rel)


def initial_model(sensor: str, max_range: float, bin_size: float = 0.02) -> BeamModel:
    """The approximate model the bootstrapping starts from: wide, with generous outlier parts."""
    return BeamModel(sensor=sensor, max_range=max_range, z_hit=0.6, z_short=0.15, z_rand=0.15, z_max=0.1,
                     sigma0=0.2, sigma1=0.02, lambda_short=0.5, bin_size=bin_size,
                     info={"fitted": False})
