"""The SLAM benchmark's metric (Kümmerle et al. 2009): errors of relative motions against ground truth.

A relation (t1, t2, δ*) is the true motion from the pose at t1 to the pose at t2, written in the
frame of the pose at t1. From an estimated track, δ = pose(t1)⁻¹ ⊕ pose(t2); the error of a relation
is e = δ* ⁻¹ ⊕ δ, with translational error |e_xy| (m) and rotational error |e_θ| (deg). The paper
reports mean ± std of the absolute and of the squared errors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shared.geometry import normalize_angle


class TrackError(ValueError):
    """A track or relations file that cannot be read; names the file and the line."""


def read_relations(path: str | Path) -> np.ndarray:
    """Relations as (N, 5): t1, t2, dx, dy, dyaw (the file's z, roll, pitch are 0 and dropped)."""
    rows = []
    path = Path(path)
    for n, line in enumerate(path.read_text().splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.split()
        try:
            vals = [float(v) for v in parts]
        except ValueError:
            raise TrackError(f"{path}:{n}: expected 8 numbers (t1 t2 x y z roll pitch yaw), got {line!r}") from None
        if len(vals) != 8 or not all(math.isfinite(v) for v in vals):
            raise TrackError(f"{path}:{n}: expected 8 finite numbers (t1 t2 x y z roll pitch yaw), got {line!r}")
        rows.append((vals[0], vals[1], vals[2], vals[3], vals[7]))
    return np.array(rows, dtype=np.float64).reshape(-1, 5)


def write_track(path: str | Path, stamps: np.ndarray, poses: np.ndarray, header: str = "") -> None:
    """A track file: one `stamp x y theta` line per pose (stamps with microseconds)."""
    lines = [f"# {h}" for h in header.splitlines()] + ["# stamp x y theta"]
    lines += [f"{t:.6f} {x:.6f} {y:.6f} {th:.6f}" for t, (x, y, th) in zip(stamps, poses, strict=True)]
    Path(path).write_text("\n".join(lines) + "\n")


def read_track(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(stamps (N,), poses (N, 3)) from a track file, sorted by stamp."""
    path = Path(path)
    t, p = [], []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        try:
            vals = [float(v) for v in line.split()]
        except ValueError:
            raise TrackError(f"{path}:{n}: expected 'stamp x y theta', got {line!r}") from None
        if len(vals) != 4 or not all(math.isfinite(v) for v in vals):
            raise TrackError(f"{path}:{n}: expected 4 finite numbers 'stamp x y theta', got {line!r}")
        t.append(vals[0])
        p.append(vals[1:])
    order = np.argsort(np.asarray(t), kind="stable")
    return np.asarray(t, dtype=np.float64)[order], np.asarray(p, dtype=np.float64).reshape(-1, 3)[order]


@dataclass(frozen=True)
class RelationScore:
    n: int                      # relations scored
    skipped: int                # relations whose stamps the track does not have
    trans_abs: tuple[float, float]     # mean, std (m)
    trans_sq: tuple[float, float]      # m^2
    rot_abs: tuple[float, float]       # deg
    rot_sq: tuple[float, float]        # deg^2

    def as_dict(self) -> dict:
        """JSON-ready: an undefined figure (nothing scored) is None (null), never NaN (not JSON)."""
        def finite(v: tuple[float, float]) -> list[float | None]:
            return [x if math.isfinite(x) else None for x in v]

        return {"relations": self.n, "skipped": self.skipped,
                "trans_abs_m": finite(self.trans_abs), "trans_sq_m2": finite(self.trans_sq),
                "rot_abs_deg": finite(self.rot_abs), "rot_sq_deg2": finite(self.rot_sq)}


def _relative(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a⁻¹ ⊕ b for arrays of poses (N, 3)."""
    c, s = np.cos(a[:, 2]), np.sin(a[:, 2])
    dx, dy = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
    return np.stack([c * dx + s * dy, -s * dx + c * dy, normalize_angle(b[:, 2] - a[:, 2])], axis=1)


def relation_errors(stamps: np.ndarray, poses: np.ndarray, relations: np.ndarray,
                    tolerance: float = 0.005) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per relation the translational (m) and rotational (rad) error; mask of the relations scored.

    A relation is scored when the track has a pose within `tolerance` s of both of its stamps."""
    if len(stamps) == 0:
        return np.zeros(0), np.zeros(0), np.zeros(len(relations), dtype=bool)
    idx = []
    ok = np.ones(len(relations), dtype=bool)
    for col in (0, 1):
        t = relations[:, col]
        i = np.clip(np.searchsorted(stamps, t), 1, len(stamps) - 1) if len(stamps) > 1 else np.zeros(len(t), int)
        left = np.maximum(i - 1, 0)
        pick = np.where(np.abs(stamps[left] - t) <= np.abs(stamps[i] - t), left, i)
        ok &= np.abs(stamps[pick] - t) <= tolerance
        idx.append(pick)
    est = _relative(poses[idx[0][ok]], poses[idx[1][ok]])
    truth = relations[ok][:, 2:5]
    err = _relative(truth, est)
    return np.hypot(err[:, 0], err[:, 1]), np.abs(err[:, 2]), ok


def score_relations(stamps: np.ndarray, poses: np.ndarray, relations: np.ndarray,
                    tolerance: float = 0.005) -> RelationScore:
    """The Kümmerle metric of a track against relations."""
    trans, rot, ok = relation_errors(stamps, poses, relations, tolerance)
    deg = np.degrees(rot)

    def ms(a: np.ndarray) -> tuple[float, float]:
        return (float(a.mean()), float(a.std())) if a.size else (float("nan"), float("nan"))

    return RelationScore(int(ok.sum()), int((~ok).sum()), ms(trans), ms(trans ** 2), ms(deg), ms(deg ** 2))
