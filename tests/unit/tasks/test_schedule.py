"""The scheduler's pieces: the MST kernels against a reference, the Lagrangian bound below the optimum,
2-opt/Or-opt never worse, and the live scheduler exact up to 12 items and bounded beyond (§4.3)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy.sparse.csgraph import minimum_spanning_tree

from services.tasks import kernels
from services.tasks.domain import HOME, Places, library
from services.tasks.schedule import (
    held_karp_heuristic,
    improve,
    improve_reference,
    mst_heuristic,
    or_opt_reference,
    path_bound,
    path_cost,
    plan_schedule,
    two_opt_reference,
)


def reference_mst(d: np.ndarray) -> float:
    """scipy's MST (zero weights would be read as missing edges: shift every weight by a constant)."""
    n = len(d)
    w = d + 1.0
    np.fill_diagonal(w, 0.0)
    return float(minimum_spanning_tree(w).sum()) - (n - 1)


@pytest.mark.parametrize("n", [1, 2, 3, 7, 20])
def test_mst_kernels_match_the_reference(n):
    rng = np.random.default_rng(n)
    xy = rng.uniform(0, 10, (n, 2))
    d = np.hypot(*(xy[:, None] - xy[None]).transpose(2, 0, 1))
    deg = np.zeros(n, np.int64)
    assert math.isclose(kernels.mst_degrees(d, deg), reference_mst(d) if n > 1 else 0.0, abs_tol=1e-9)
    assert deg.sum() == 2 * max(n - 1, 0)
    idx = np.arange(n)[::2].copy()
    assert math.isclose(kernels.mst_subset(d, idx), reference_mst(d[np.ix_(idx, idx)]) if len(idx) > 1 else 0.0,
                        abs_tol=1e-9)


@pytest.mark.parametrize("seed", range(6))
def test_the_improvement_kernels_are_their_numpy_references(seed):
    rng = np.random.default_rng(50 + seed)
    n = int(rng.integers(3, 30))
    xy = rng.uniform(0, 20, (n, 2))
    d = np.hypot(*(xy[:, None] - xy[None]).transpose(2, 0, 1)) * rng.uniform(1, 1.3, (n, n))   # asymmetric
    if seed == 5:
        d[1, 2] = d[2, 1] = np.inf             # an edge without a path
    path = np.array([0, *rng.permutation(np.arange(1, n - 1)), n - 1])
    assert np.array_equal(kernels.two_opt(d, path), two_opt_reference(d, path))
    for max_len in (1, 3):
        got, better = kernels.or_opt(d, path, max_len)
        ref, ref_better = or_opt_reference(d, path, max_len)
        assert np.array_equal(got, ref) and bool(better) == ref_better


@pytest.mark.parametrize("seed", range(3))
def test_the_iterated_local_search_kernel_is_its_reference_and_never_worse(seed):
    rng = np.random.default_rng(80 + seed)
    n = 14
    xy = rng.uniform(0, 20, (n, 2))
    d = np.hypot(*(xy[:, None] - xy[None]).transpose(2, 0, 1)) * rng.uniform(1, 1.3, (n, n))
    path = np.array([0, *rng.permutation(np.arange(1, n - 1)), n - 1])
    got = improve(d, path, kicks=15, seed=seed)
    assert np.array_equal(got, improve_reference(d, path, kicks=15, seed=seed))
    assert path_cost(d, got) <= path_cost(d, improve(d, path)) + 1e-9 and sorted(got) == list(range(n))


@pytest.mark.parametrize("n", [1, 4, 9])
def test_held_karp_cost_to_go_is_the_brute_force_optimum_of_every_subset(n):
    rng = np.random.default_rng(n)
    d = rng.uniform(1, 10, (n, n))
    home = rng.uniform(1, 10, n)
    g = kernels.held_karp_to_go(d, home)
    for mask in range(1 << n):
        members = [k for k in range(n) if mask >> k & 1]
        for j in range(n):
            if mask >> j & 1:
                assert g[mask, j] == np.inf
                continue
            best = min(sum(d[a, b] for a, b in zip((j, *p)[:-1], p, strict=True)) + home[(j, *p)[-1]]
                       for p in itertools.permutations(members))
            assert math.isclose(g[mask, j], best, rel_tol=1e-12)


def test_the_held_karp_heuristic_is_exact_and_above_the_spanning_tree_bound():
    rng = np.random.default_rng(3)
    keys = [HOME] + [f"e{i}" for i in range(6)]
    xy = rng.uniform(0, 20, (len(keys), 2))
    places = Places(keys, np.hypot(*(xy[:, None] - xy[None]).transpose(2, 0, 1)))
    lib = library(places)
    items = keys[1:]
    h, mst = held_karp_heuristic(places, items), mst_heuristic(places)
    for here in ("e2", HOME):
        s = lib.domain.initial(robotLocation=here, request=frozenset(items[:4]))
        rest = [k for k in items[:4] if k != here]
        idx = [places.index[k] for k in [here, *rest, HOME]]
        assert math.isclose(h(s), brute_path(places.matrix[np.ix_(idx, idx)], 0, len(idx) - 1), rel_tol=1e-12)
        assert h(s) >= mst(s) - 1e-9


def brute_path(d: np.ndarray, start: int, end: int) -> float:
    mid = [i for i in range(len(d)) if i not in (start, end)]
    return min(path_cost(d, np.array([start, *p, end])) for p in itertools.permutations(mid))


@pytest.mark.parametrize("seed", range(5))
def test_the_bound_is_below_the_optimum_and_improvement_never_worse(seed):
    rng = np.random.default_rng(seed)
    n = 8
    xy = rng.uniform(0, 20, (n, 2))
    d = np.hypot(*(xy[:, None] - xy[None]).transpose(2, 0, 1)) * rng.uniform(1, 1.2, (n, n))
    np.fill_diagonal(d, 0)
    opt = brute_path(d, 0, n - 1)
    lb = path_bound(d, 0, n - 1, upper=opt * 1.1)
    assert lb <= opt + 1e-9 and lb >= 0.8 * opt
    start = np.array([0, *rng.permutation(np.arange(1, n - 1)), n - 1])
    better = improve(d, start)
    assert better[0] == 0 and better[-1] == n - 1 and sorted(better) == list(range(n))
    assert path_cost(d, better) <= path_cost(d, start) + 1e-9
    assert path_cost(d, better) >= opt - 1e-9


def grid_places(n: int, seed: int) -> Places:
    rng = np.random.default_rng(seed)
    keys = [HOME] + [str(i) for i in range(1, n + 1)]
    xy = rng.uniform(0, 30, (len(keys), 2))
    return Places(keys, np.hypot(*(xy[:, None] - xy[None]).transpose(2, 0, 1)))


def test_exact_up_to_the_limit_then_bounded_with_a_known_gap():
    places = grid_places(30, 4)
    lib = library(places)
    small = plan_schedule(lib, places, HOME, [str(i) for i in range(1, 8)])
    assert small.exact and small.bound == small.cost and small.method == "exact"
    d = places.matrix[:8, :8]                  # home and items 1..7
    assert math.isclose(small.cost, brute_path(d, 0, 0))
    big = plan_schedule(lib, places, HOME, [str(i) for i in range(1, 31)])
    assert not big.exact and sorted(big.order) == sorted(str(i) for i in range(1, 31))
    assert big.bound <= big.cost and big.cost <= 1.15 * big.bound          # the gap is known and small
    assert math.isclose(big.cost, sum(big.legs))
    assert big.actions[-1] == ("drive", HOME)


def test_twelve_items_exact_as_held_karp_and_an_exhausted_budget_falls_back_to_the_bounded_search():
    places = grid_places(12, 7)
    lib = library(places)
    items = [str(i) for i in range(1, 13)]
    s = plan_schedule(lib, places, HOME, items)
    g = kernels.held_karp_to_go(places.matrix[1:, 1:].copy(), places.matrix[1:, 0].copy())
    opt = min(places.matrix[0, 1 + k] + g[((1 << 12) - 1) ^ (1 << k), k] for k in range(12))
    assert s.exact and s.method == "exact" and math.isclose(s.cost, opt, rel_tol=1e-12)
    assert s.expanded < 200                      # guided by the exact cost to go, not enumerating
    quick = plan_schedule(lib, places, HOME, items, exact_budget_s=0.0)
    assert not quick.exact and quick.method.startswith("nearest+2opt+oropt (exact:")
    assert sorted(quick.order) == sorted(items) and quick.bound <= opt + 1e-9 <= quick.cost + 2e-9


def test_beyond_the_limit_a_program_that_does_not_just_visit_the_requests_gets_golog_s_bounded_search():
    places = grid_places(16, 2)
    lib = library(places)
    s = plan_schedule(lib, places, HOME, [str(i) for i in range(1, 15)], program="visitor_tour",
                      state={"tour": ("15", "16")})
    assert s.method.startswith("bounded") and s.order == ("15", "16")       # the tour's order, not the requests
    assert s.actions == (("drive", "15"), ("explain", "15"), ("offer_more", "15"), ("drive", "16"),
                         ("explain", "16"), ("offer_more", "16"), ("drive", HOME))


def test_unreachable_items_are_reported_not_scheduled():
    places = grid_places(5, 1)
    places.matrix[:, places.index["3"]] = np.inf
    lib = library(places)
    s = plan_schedule(lib, places, HOME, ["1", "3", "5"])
    assert s.unreachable == ("3",) and sorted(s.order) == ["1", "5"]


@pytest.mark.parametrize("seed", range(4))
def test_the_path_bound_kernel_is_its_reference_and_below_every_path(seed):
    rng = np.random.default_rng(seed)
    n = 7
    xy = rng.uniform(0, 20, (n, 2))
    d = np.hypot(*(xy[:, None] - xy[None]).transpose(2, 0, 1))
    here, home = (0, 1) if seed % 2 == 0 else (1, 1)
    rest = np.array([i for i in range(n) if i not in (here, home)], np.int64)
    ref_tree = reference_mst(d[np.ix_([here, home, *rest], [here, home, *rest])]) if here != home else \
        reference_mst(d[np.ix_([home, *rest], [home, *rest])])
    ref = max(ref_tree, reference_mst(d[np.ix_(rest, rest)]) + d[here, rest].min() + d[rest, home].min())
    assert math.isclose(kernels.path_bound(d, here, home, rest), ref, abs_tol=1e-9)
    best = min(path_cost(d, np.array([here, *p, home])) for p in itertools.permutations(rest))
    assert kernels.path_bound(d, here, home, rest) <= best + 1e-9


def test_no_path_home_for_a_moment_still_leaves_a_schedule():
    """Visitors crowding home make the planner's cost to it infinite: the tour is still planned, home last."""
    places = grid_places(4, 2)
    places.matrix[:, places.index[HOME]] = np.inf
    lib = library(places)
    s = plan_schedule(lib, places, "2", ["1", "3"])
    assert sorted(s.order) == ["1", "3"] and s.actions[-1] == ("drive", HOME) and not s.unreachable
