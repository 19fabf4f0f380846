"""kernels.posterior: the sequential path for small beliefs against the parallel one and a numpy reference."""

from __future__ import annotations

import numpy as np
import pytest

from services.localize import kernels


def _reference(p, ll, weight, same_prior):
    v = weight * ll + (0.0 if same_prior else np.log(p))
    top = v.max()
    e = np.exp(v - top)
    return top, e.sum(), e


@pytest.mark.parametrize("n", [1, 7, kernels.PARALLEL_MIN - 1, kernels.PARALLEL_MIN, 3 * kernels.PARALLEL_MIN + 5])
@pytest.mark.parametrize("same_prior", [True, False])
def test_posterior_matches_the_reference_on_both_paths(n, same_prior):
    rng = np.random.default_rng(n)
    p = rng.uniform(0.1, 1.0, n)
    p /= p.sum()
    ll = rng.normal(-50.0, 20.0, n)
    want_top, want_sum, want = _reference(p, ll, 0.2, same_prior)
    got = ll.copy()
    top, total = kernels.posterior(p, got, 0.2, same_prior)
    assert top == pytest.approx(want_top, rel=1e-12) and total == pytest.approx(want_sum, rel=1e-12)
    assert np.allclose(got, want, rtol=1e-12, atol=0)
    seq = ll.copy()
    par = ll.copy()
    assert kernels._log_posterior_seq(p, seq, 0.2, same_prior)[0] == pytest.approx(
        kernels._log_posterior_par(p, par, 0.2, same_prior, 1)[0], rel=1e-15)
    assert np.array_equal(seq, par)
