"""collgraph (Table 1): the velocity space as a picture, like Fig. 17 of the paper.

Each control is a pixel block: translational velocity up, rotational velocity left (-w_max) to right
(+w_max). Velocities a hard constraint rules out are white; the others are grey, darker for a higher
value of the objective. The dynamic window is outlined and the chosen control is marked with a cross.
Only reads an evaluation; no plotting inside the core.
"""

from __future__ import annotations

import numpy as np

from services.colli.core import Evaluation, Window

WHITE = (255, 255, 255)
WINDOW_RGB = (30, 80, 200)
CROSS_RGB = (200, 30, 30)


def render(ev: Evaluation, window: Window | None, chosen: tuple[float, float] | None, scale: int = 6) -> np.ndarray:
    """An (H, W, 3) uint8 image, row 0 at v = 0 (flip rows when encoding so that v grows upward)."""
    score = np.asarray(ev.score, dtype=np.float64)
    nv, nw = score.shape
    ok = np.isfinite(score)
    grey = np.full(score.shape, 255.0)
    if ok.any():
        lo, hi = float(score[ok].min()), float(score[ok].max())
        span = hi - lo if hi > lo else 1.0
        grey[ok] = 225.0 - 185.0 * (score[ok] - lo) / span
    cells = np.repeat(np.repeat(grey, scale, axis=0), scale, axis=1).astype(np.uint8)
    img = np.repeat(cells[:, :, None], 3, axis=2)
    height, width = img.shape[:2]

    def col(w: float) -> int:
        return _pixel(w, ev.ws, scale, width)

    def row(v: float) -> int:
        return _pixel(v, ev.vs, scale, height)

    if window is not None:
        c0, c1 = sorted((col(window.w_lo), col(window.w_hi)))
        r0, r1 = sorted((row(window.v_lo), row(window.v_hi)))
        img[r0:r1 + 1, c0] = WINDOW_RGB
        img[r0:r1 + 1, c1] = WINDOW_RGB
        img[r0, c0:c1 + 1] = WINDOW_RGB
        img[r1, c0:c1 + 1] = WINDOW_RGB
    if chosen is not None:
        r, c = row(chosen[0]), col(chosen[1])
        arm = max(2, scale)
        for k in range(-arm, arm + 1):
            for dr, dc in ((k, k), (k, -k)):
                rr, cc = r + dr, c + dc
                if 0 <= rr < height and 0 <= cc < width:
                    img[rr, cc] = CROSS_RGB
    return img


def _pixel(value: float, axis: np.ndarray, scale: int, size: int) -> int:
    """The pixel of a value along an axis whose cells are centred on the grid's values."""
    if len(axis) < 2:
        return size // 2
    step = (axis[-1] - axis[0]) / (len(axis) - 1)
    f = (value - axis[0]) / step if step != 0 else 0.0
    return int(min(max(round((f + 0.5) * scale), 0), size - 1))
