"""numba kernels of the scheduler's bounds (§4.3): Prim's minimum spanning tree on a dense matrix."""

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
