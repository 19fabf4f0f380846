"""numba kernels of the scheduler (§4.3): Prim's minimum spanning tree on a dense matrix (the bounds) and
Held-Karp's dynamic programme (the exact search's cost to go)."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def mst_degrees(w: np.ndarray, deg: np.ndarray) -> float:
    """Weight of a minimum spanning tree of the complete graph on w (n, n) (symmetric; inf = no edge);
    deg[i] receives the degree of node i in that tree. O(n²) Prim."""
    n = w.shape[0]
    for i in range(n):
        deg[i] = 0
    if n < 2:
        return 0.0
    in_tree = np.zeros(n, np.bool_)
    key = np.empty(n)
    src = np.zeros(n, np.int64)
    for i in range(n):
        key[i] = w[0, i]
    in_tree[0] = True
    total = 0.0
    for _ in range(n - 1):
        j = -1
        best = np.inf
        for i in range(n):
            if not in_tree[i] and (j < 0 or key[i] < best):
                best = key[i]
                j = i
        total += best
        deg[j] += 1
        deg[src[j]] += 1
        in_tree[j] = True
        for i in range(n):
            if not in_tree[i] and w[j, i] < key[i]:
                key[i] = w[j, i]
                src[i] = j
    return total


@njit(cache=True)
def mst_subset(w: np.ndarray, idx: np.ndarray) -> float:
    """Weight of a minimum spanning tree over the nodes idx of w (the exact search's bound)."""
    n = idx.shape[0]
    if n < 2:
        return 0.0
    in_tree = np.zeros(n, np.bool_)
    key = np.empty(n)
    for i in range(n):
        key[i] = w[idx[0], idx[i]]
    in_tree[0] = True
    total = 0.0
    for _ in range(n - 1):
        j = -1
        best = np.inf
        for i in range(n):
            if not in_tree[i] and (j < 0 or key[i] < best):
                best = key[i]
                j = i
        total += best
        in_tree[j] = True
        for i in range(n):
            if not in_tree[i] and w[idx[j], idx[i]] < key[i]:
                key[i] = w[idx[j], idx[i]]
    return total


@njit(cache=True)
def path_bound(w: np.ndarray, here: int, home: int, rest: np.ndarray) -> float:
    """A lower bound of a path here → all of rest → home (rest excludes both): the larger of MST(rest ∪
    {here, home}) and MST(rest) + the cheapest edge here → rest + the cheapest edge rest → home."""
    n = rest.shape[0]
    if n == 0:
        return 0.0 if here == home else w[here, home]
    idx = np.empty(n + 2, np.int64)
    idx[0] = here
    idx[1] = home
    idx[2:] = rest
    tree = mst_subset(w, idx) if here != home else mst_subset(w, idx[1:])
    a = np.inf
    b = np.inf
    for i in range(n):
        a = min(a, w[here, rest[i]])
        b = min(b, w[rest[i], home])
    return max(tree, mst_subset(w, rest) + a + b)


@njit(cache=True)
def held_karp_to_go(d: np.ndarray, home: np.ndarray) -> np.ndarray:
    """Held-Karp's dynamic programme backwards: g[mask, j] = the cheapest path from item j through every
    item of `mask` (j not in it) to home, for d (n, n) the costs between the items and home (n,) the costs
    from each item home. O(2^n n²); g[mask, j] = inf where j is in mask."""
    n = d.shape[0]
    full = 1 << n
    g = np.full((full, n), np.inf)
    for j in range(n):
        g[0, j] = home[j]
    for mask in range(1, full):
        for j in range(n):
            if mask & (1 << j):
                continue
            best = np.inf
            for k in range(n):
                if mask & (1 << k):
                    c = d[j, k] + g[mask ^ (1 << k), k]
                    if c < best:
                        best = c
            g[mask, j] = best
    return g


@njit(cache=True)
def two_opt(d: np.ndarray, path: np.ndarray) -> np.ndarray:
    """schedule.two_opt_reference in one kernel: reverse the segment path[i..j] (ends fixed) whose reversal
    shortens the path most, costed in its new direction, until none does."""
    path = path.copy()
    n = path.shape[0]
    F = np.zeros(n)
    B = np.zeros(n)
    while n > 3:
        for k in range(n - 1):
            F[k + 1] = F[k] + d[path[k], path[k + 1]]
            B[k + 1] = B[k] + d[path[k + 1], path[k]]
        best, bi, bj = -np.inf, -1, -1
        for i in range(1, n - 1):
            for j in range(i + 1, n - 1):
                old = d[path[i - 1], path[i]] + (F[j] - F[i]) + d[path[j], path[j + 1]]
                new = d[path[i - 1], path[j]] + (B[j] - B[i]) + d[path[i], path[j + 1]]
                g = old - new
                if np.isfinite(g) and g > best:
                    best, bi, bj = g, i, j
        if bi < 0 or best <= 1e-9:
            break
        path[bi:bj + 1] = path[bi:bj + 1][::-1].copy()
    return path


@njit(cache=True)
def _seg_cost(d: np.ndarray, path: np.ndarray, i: int, L: int, reverse: bool) -> float:
    c = 0.0
    for m in range(L - 1):
        if reverse:
            c += d[path[i + L - 1 - m], path[i + L - 2 - m]]
        else:
            c += d[path[i + m], path[i + m + 1]]
    return c


@njit(cache=True)
def or_opt(d: np.ndarray, path: np.ndarray, max_len: int) -> tuple[np.ndarray, bool]:
    """schedule.or_opt_reference in one kernel: move a run of up to max_len visits (either direction) to
    the best other place in the path (first improving run, best place for it)."""
    path = path.copy()
    n = path.shape[0]
    improved = False
    rest = np.empty(n, np.int64)
    seg = np.empty(max_len, np.int64)
    for L in range(1, max_len + 1):
        i = 1
        while i + L <= n - 1:
            for m in range(L):
                seg[m] = path[i + m]
            prev, nxt = path[i - 1], path[i + L]
            inner = _seg_cost(d, path, i, L, False) if L > 1 else 0.0
            rinner = _seg_cost(d, path, i, L, True) if L > 1 else 0.0
            remove = d[prev, seg[0]] + inner + d[seg[L - 1], nxt] - d[prev, nxt]
            r = 0
            for m in range(n):
                if m < i or m >= i + L:
                    rest[r] = path[m]
                    r += 1
            best, bk, bfwd = np.inf, -1, True
            for k in range(r - 1):
                if k == i - 1:
                    continue                    # its own place
                a, b = rest[k], rest[k + 1]
                f = d[a, seg[0]] + inner + d[seg[L - 1], b] - d[a, b]
                rv = d[a, seg[L - 1]] + rinner + d[seg[0], b] - d[a, b]
                c = f if f <= rv else rv
                if c < best:
                    best, bk, bfwd = c, k, f <= rv
            if bk >= 0 and np.isfinite(best) and best < remove - 1e-9:
                out = 0
                for m in range(bk + 1):
                    path[out] = rest[m]
                    out += 1
                for m in range(L):
                    path[out] = seg[m] if bfwd else seg[L - 1 - m]
                    out += 1
                for m in range(bk + 1, r):
                    path[out] = rest[m]
                    out += 1
                improved = True
            else:
                i += 1
    return path, improved


@njit(cache=True)
def _path_cost(d: np.ndarray, path: np.ndarray) -> float:
    c = 0.0
    for k in range(path.shape[0] - 1):
        c += d[path[k], path[k + 1]]
    return c


@njit(cache=True)
def local_opt(d: np.ndarray, path: np.ndarray, rounds: int) -> np.ndarray:
    """2-opt and Or-opt, alternately, until neither shortens the path (at most `rounds` times)."""
    for _ in range(rounds):
        path = two_opt(d, path)
        path, better = or_opt(d, path, 3)
        if not better:
            break
    return path


@njit(cache=True)
def iterated_local_search(d: np.ndarray, path: np.ndarray, kicks: np.ndarray, rounds: int) -> np.ndarray:
    """Iterated local search from a local optimum: for each row (a, b, c) of kicks, exchange the segments
    path[a:b] and path[b:c] (a double bridge; the ends stay), descend to a local optimum again, keep it if
    it is shorter. Deterministic given the kicks (drawn by the caller from a seeded Generator)."""
    best = local_opt(d, path, rounds)
    best_cost = _path_cost(d, best)
    n = best.shape[0]
    for r in range(kicks.shape[0]):
        a, b, c = kicks[r, 0], kicks[r, 1], kicks[r, 2]
        if not (1 <= a < b < c <= n - 1):
            continue
        cand = best.copy()
        k = a
        for m in range(b, c):
            cand[k] = best[m]
            k += 1
        for m in range(a, b):
            cand[k] = best[m]
            k += 1
        cand = local_opt(d, cand, rounds)
        cost = _path_cost(d, cand)
        if cost < best_cost - 1e-9:
            best, best_cost = cand, cost
    return best
