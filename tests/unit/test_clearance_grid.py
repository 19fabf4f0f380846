"""shared/clearance_grid: the grid's threshold answers are solid_clearance's, near walls and cases too."""

import numpy as np
import pytest

from shared.clearance_grid import ClearanceGrid
from shared.museum import load_museum, museum_path, solid_clearance, static_segments


@pytest.mark.parametrize("name", ["bonn", "carnegie"])
def test_same_answers_as_solid_clearance(name):
    m = load_museum(museum_path(name))
    g = ClearanceGrid(m, resolution=0.1)
    rng = np.random.default_rng(7)
    x0, y0, x1, y1 = m.bounds
    anywhere = np.column_stack([rng.uniform(x0 - 3, x1 + 3, 800), rng.uniform(y0 - 3, y1 + 3, 800)])
    segs, _ = static_segments(m)
    k = rng.integers(0, len(segs), 800)
    u = rng.uniform(0, 1, (800, 1))
    on_outlines = segs[k, :2] + u * (segs[k, 2:] - segs[k, :2]) + rng.normal(0, 0.12, (800, 2))
    pts = np.vstack([anywhere, on_outlines])
    for threshold in (0.0, 0.12, 0.3):
        assert np.array_equal(g.at_least(pts, threshold), solid_clearance(m, pts) >= threshold)
    # asked again: decided by the grid now except the points within its slack of the threshold
    before = g.exact_points
    g.at_least(anywhere, 0.12)
    d = solid_clearance(m, anywhere)
    assert g.exact_points - before <= int((np.abs(d - 0.12) <= 2 * g.slack).sum() + (d != d).sum()) + \
        int(((anywhere[:, 0] < g.x0) | (anywhere[:, 1] < g.y0)).sum() +
            ((anywhere[:, 0] >= g.x0 + g.nx * g.resolution) | (anywhere[:, 1] >= g.y0 + g.ny * g.resolution)).sum())


def test_bad_resolution_refused():
    with pytest.raises(ValueError, match="resolution"):
        ClearanceGrid(load_museum(museum_path("bonn")), resolution=0.0)
