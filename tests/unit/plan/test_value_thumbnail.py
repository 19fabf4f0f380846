"""plan.value's thumbnail of V: the block minimum of the finite values, NaN where a block has none."""

import numpy as np

from services.plan.node import value_thumbnail


def test_block_minimum_and_unreachable_blocks():
    V = np.array([[1.0, 2.0, np.inf, np.inf, 7.0],
                  [3.0, 0.5, np.inf, np.inf, 6.0],
                  [9.0, 9.0, 4.0, np.nan, 8.0]])
    out = value_thumbnail(V, 2)
    assert out.shape == (2, 3) and out.dtype == np.float32
    np.testing.assert_array_equal(out[0], [0.5, np.nan, 6.0])
    np.testing.assert_array_equal(out[1], [9.0, 4.0, 8.0])
    np.testing.assert_array_equal(value_thumbnail(V, 1), np.where(np.isfinite(V), V, np.nan).astype(np.float32))
