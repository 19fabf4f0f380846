"""Pictures of arrays for HTTP endpoints (PNG) and raw arrays (.npy): one place, so no service re-writes it.

Grid arrays are indexed [iy, ix] with y up; images are drawn with north at the top, so rows flip.
"""

from __future__ import annotations

import io

import numpy as np
from PIL import Image


def gray_png(a: np.ndarray, vmin: float | None = None, vmax: float | None = None, invert: bool = True,
             flip_y: bool = True, nan_rgb: tuple[int, int, int] = (200, 60, 60)) -> bytes:
    """A 2-D array as a grey PNG: vmin..vmax maps to white..black when `invert` (occupancy-style).

    NaN and infinite cells are drawn in `nan_rgb` (unknown, unreachable)."""
    a = np.asarray(a, dtype=np.float64)
    if a.ndim != 2:
        raise ValueError(f"expected a 2-d array, got shape {a.shape}")
    finite = np.isfinite(a)
    lo = float(np.min(a[finite])) if vmin is None and finite.any() else (vmin or 0.0)
    hi = float(np.max(a[finite])) if vmax is None and finite.any() else (vmax if vmax is not None else 1.0)
    scale = (hi - lo) if hi > lo else 1.0
    g = np.clip((np.where(finite, a, lo) - lo) / scale, 0.0, 1.0)
    if invert:
        g = 1.0 - g
    v = (g * 255.0 + 0.5).astype(np.uint8)
    rgb = np.repeat(v[:, :, None], 3, axis=2)
    rgb[~finite] = nan_rgb
    return rgb_png(rgb, flip_y=flip_y)


def rgb_png(rgb: np.ndarray, flip_y: bool = True) -> bytes:
    """An (H, W, 3) uint8 array as PNG bytes."""
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"expected an (H, W, 3) array, got shape {rgb.shape}")
    img = Image.fromarray(np.ascontiguousarray(rgb[::-1] if flip_y else rgb).astype(np.uint8), "RGB")
    buf = io.BytesIO()
    img.save(buf, format="PNG", optimize=False)
    return buf.getvalue()


def npy_bytes(a: np.ndarray) -> bytes:
    """An array in NumPy's .npy format (for `?format=npy` endpoints)."""
    buf = io.BytesIO()
    np.save(buf, np.asarray(a), allow_pickle=False)
    return buf.getvalue()
