"""colli's turn on the spot for GOLEX (Table 5: robotTurnToPoint): inside the dynamic window every cycle,
ending within the tolerance without overshooting it."""

from __future__ import annotations

import math

import pytest

from services.colli.core import DwaParams, dynamic_window, turn_on_spot


@pytest.mark.parametrize("error", [math.pi, -2.0, 0.6, -0.2, 0.05])
def test_a_turn_on_the_spot_stays_in_the_window_and_ends_facing_the_heading(error):
    p = DwaParams()
    tol = math.radians(10)
    heading, v, w = 0.0, 0.3, 0.0            # still rolling forward when it arrived
    for _ in range(200):
        err = error - heading
        nv, nw = turn_on_spot(v, w, err, tol, p)
        win = dynamic_window(v, w, p, v_limit=0.0)
        assert win.contains(nv, nw)
        heading += 0.5 * (w + nw) * p.dt
        v, w = nv, nw
        assert abs(heading - error) <= max(abs(error), tol) + 1e-9       # never overshoots past the start error
    assert abs(heading - error) <= tol and abs(w) < 1e-9 and v == 0.0
