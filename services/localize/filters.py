"""Beyond the Markov assumption (§3.1.6): which readings of a scan to incorporate, and when the belief is lost.

Each filter sees per-beam statistics of the scan under the current belief P and returns the beams to use:

- `NoFilter`: every reading (the plain Markov update, eq. 4).
- `EntropyGainFilter`: the entropy gain filter of §3.1.6: only readings with ΔH(P | o_i) <= 0 (eq. 10),
  i.e. readings that confirm the belief, plus a random subset always incorporated so that the robot can
  recover from a wrong belief.
- `DistanceFilter`: its successor named in §3.1.6 and §9 (Fox, Burgard and Thrun's distance filter):
  a reading is discarded when, under P, it is almost surely shorter than the map allows
  (P_short > threshold): an unmodeled obstacle such as a person. Readings longer than expected are kept,
  since no person can lengthen a reading: they are what betrays a wrong belief.

`ConsistencyMonitor` watches the incorporated readings: when, scan after scan, a large part of them
reaches further than the map allows under the belief, the belief is inconsistent with the world and
probability mass is re-injected (global localization, the kidnapped robot problem of §3.1.1).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

LABEL_USED, LABEL_FILTERED, LABEL_UNEXPECTED, LABEL_SKIPPED = 0, 1, 2, 3
FILTERS = ("none", "entropy", "distance")


@dataclass(frozen=True)
class BeamStats:
    """Per-beam statistics of one scan under the belief (arrays over the scan's beams; NaN if not computed).

    predictive: P(o_i) = Σ_ξ P(ξ) P(o_i | ξ)^w; entropy_gain: ΔH(P | o_i) in nats (eq. 10);
    p_short / p_long: probability under P that o_i is shorter / longer than an undisturbed reading.
    """

    predictive: np.ndarray
    entropy_gain: np.ndarray
    p_short: np.ndarray
    p_long: np.ndarray
    is_max: np.ndarray
    entropy: float = float("nan")


class BeamFilter(Protocol):
    """Selects the readings a scan contributes to the belief (§3.1.6)."""

    name: str

    def select(self, stats: BeamStats, candidates: np.ndarray,
               rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Boolean masks over the beams: the candidate beams to incorporate, and those of them that are an
        unbiased sample of the scan (what the consistency monitor may judge the belief by)."""
        ...


@dataclass(frozen=True)
class NoFilter:
    name: str = "none"

    def select(self, stats: BeamStats, candidates: np.ndarray,
               rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        return candidates.copy(), candidates.copy()


@dataclass(frozen=True)
class EntropyGainFilter:
    """Keep o_i if it decreases the entropy, ΔH(P | o_i) < 0 (eq. 10), plus `random_fraction` of the
    candidates drawn at random.

    "Decreases" means by more than `relative` times H(P): a person's reading tells nothing about where
    the robot is, so its ΔH is within rounding of zero, and with a belief as sharp as the fine grid makes
    it its sign is chance. A belief on a single state (H = 0) cannot change at all; every reading passes.
    The readings that pass agree with the belief by construction; only the random ones can show that it
    is wrong, so they alone are the monitor's sample."""

    random_fraction: float = 0.1
    relative: float = 0.01
    name: str = "entropy"

    def select(self, stats: BeamStats, candidates: np.ndarray,
               rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        h = stats.entropy if np.isfinite(stats.entropy) else 0.0
        if h < 1e-9:
            used = candidates.copy()
        else:
            used = candidates & (stats.entropy_gain < -self.relative * h)
        probe = np.zeros_like(candidates)
        idx = np.flatnonzero(candidates)
        n_rand = int(round(self.random_fraction * len(idx)))
        if n_rand > 0:
            probe[rng.choice(idx, n_rand, replace=False)] = True
            used |= probe
        return used, probe


@dataclass(frozen=True)
class DistanceFilter:
    """Discard o_i if P_short(o_i) = Σ_ξ P(ξ) P(o_i shorter than an undisturbed reading | ξ) > threshold.

    No obstacle can make a reading longer, so the kept readings are a fair sample of what could show
    the belief to be wrong. Fox et al. used 0.99; with a belief as sharp as the 15 cm / 2° grid makes it,
    a small tail of the belief on a cell where a person stands where a wall would be keeps that reading
    at 0.99, and one such scan drags the belief onto the "wall" the people form (§3.1.6), so the default
    here is 0.6 (more likely shorter than the map allows than not). 0.4 (kept only if expected under most
    of the mass) gave a max error of 30 cm against 56 cm among 40 visitors for 10 simulated minutes but
    36 cm against 25 cm along a featureless corridor (wall readings the grid's cell centres make look short
    were dropped); the crowd is handled instead by leaving out the readings that end on tracked people
    and that part of the belief finds short (MarkovLocalizer._people_gate): at 0.6, in bench/localize.py's
    10 minutes among 40 visitors with the localizer's own tracks, 5.8 cm mean and 45 cm max (the gate as
    it was, off wherever people took most of a scan: 52 cm mean, 28 m max after a re-localization)."""

    threshold: float = 0.6
    name: str = "distance"

    def select(self, stats: BeamStats, candidates: np.ndarray,
               rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        used = candidates & ~(stats.p_short > self.threshold)
        return used, used.copy()


def make_filter(name: str, random_fraction: float = 0.1, distance_threshold: float = 0.6,
                entropy_relative: float = 0.01) -> BeamFilter:
    if name == "none":
        return NoFilter()
    if name == "entropy":
        return EntropyGainFilter(random_fraction=random_fraction, relative=entropy_relative)
    if name == "distance":
        return DistanceFilter(threshold=distance_threshold)
    raise ValueError(f"filter: expected one of {FILTERS}, got {name!r}")


def beam_labels(candidates: np.ndarray, used: np.ndarray, stats: BeamStats, gamma: float) -> np.ndarray:
    """Per-beam labels for localize.beams: used, filtered, unexpected obstacle, skipped (not considered).

    An unexpected obstacle (§3.1.7, the inverse of the entropy gain filter) is a reading with ΔH > γ that
    is also shorter than the map allows (P_short > 1/2): with a belief as sharp as the fine grid makes it,
    readings of walls that pull towards a neighbouring cell raise the entropy too, and only the nature of
    the surprise (something in front of the wall) tells a person from them, as the novelty filters of §9 do.
    """
    labels = np.full(candidates.shape, LABEL_SKIPPED, dtype=np.uint8)
    labels[candidates & used] = LABEL_USED
    labels[candidates & ~used] = LABEL_FILTERED
    with np.errstate(invalid="ignore"):
        labels[candidates & (stats.entropy_gain > gamma) & (stats.p_short > 0.5)] = LABEL_UNEXPECTED
    return labels


@dataclass
class ConsistencyMonitor:
    """Detects a belief the scans contradict: `scans` consecutive scans in which more than `fraction` of the
    incorporated, non-max readings are longer than the map allows (P_long > long_prob) under the belief."""

    long_prob: float = 0.9
    fraction: float = 0.3
    scans: int = 3
    min_beams: int = 8
    streak: int = field(default=0, init=False)
    last_fraction: float = field(default=0.0, init=False)

    def observe(self, stats: BeamStats, probe: np.ndarray) -> bool:
        """Feed one scan's probe readings; True when the belief has been inconsistent for `scans` scans in a
        row."""
        pick = probe & ~stats.is_max & np.isfinite(stats.p_long)
        n = int(pick.sum())
        if n < self.min_beams:
            return False
        self.last_fraction = float(np.mean(stats.p_long[pick] > self.long_prob))
        self.streak = self.streak + 1 if self.last_fraction > self.fraction else 0
        if self.streak >= self.scans:
            self.streak = 0
            return True
        return False

    def reset(self) -> None:
        self.streak = 0
        self.last_fraction = 0.0
