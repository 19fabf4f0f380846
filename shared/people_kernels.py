"""numba kernel of shared.people (§3.1.7): endpoint groups split into people and their centres, in one pass.

The same arithmetic as the numpy form (shared.people._people_numpy): a group's points in scan order, the split
where consecutive points jump most (np.hypot is libm's hypot, as here), a part's mean as the sum of its points in
order over their count. Widths are compared with libm's hypot, the numpy form uses Python's math.hypot (its
own, correctly rounded algorithm): the two may differ in the last bit, so a width within a few ulps of its limit
sends the whole scan back to the numpy form (`ok` False).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _near(w, limit):
    return abs(w - limit) <= 1e-12 * max(abs(limit), 1e-300) or math.isnan(w)


@njit(cache=True)
def people_parts(p, labels, min_points, max_width, person_width):
    """The parts of endpoints p (N, 2, scan order) grouped by dense `labels` (N,) that are people: the points
    in group order (q, (N, 2): p stably sorted by label), each part's mean (M, 2) and its slice q[start:end],
    in the order people_from_endpoints lists them; ok False when a width lies too near its limit to decide
    here (see the module's docstring)."""
    n = p.shape[0]
    n_lab = 0
    for i in range(n):
        if labels[i] + 1 > n_lab:
            n_lab = labels[i] + 1
    count = np.zeros(n_lab + 1, np.int64)
    for i in range(n):
        count[labels[i] + 1] += 1
    for k in range(n_lab):
        count[k + 1] += count[k]
    q = np.empty((n, 2))
    fill = count[:n_lab].copy()
    for i in range(n):                       # a stable counting sort: np.argsort(labels, kind="stable")
        k = labels[i]
        q[fill[k], 0] = p[i, 0]
        q[fill[k], 1] = p[i, 1]
        fill[k] += 1
    centres = np.empty((n, 2))
    starts = np.empty(n, np.int64)
    ends = np.empty(n, np.int64)
    m = 0
    stack = np.empty((2 * n + 2, 2), np.int64)
    for k in range(n_lab):
        g0, g1 = count[k], count[k + 1]
        if g1 - g0 < min_points:
            continue
        if g1 - g0 > 1:
            w = math.hypot(q[g1 - 1, 0] - q[g0, 0], q[g1 - 1, 1] - q[g0, 1])
            if _near(w, max_width):
                return q, centres[:0], starts[:0], ends[:0], False
            if w > max_width:
                continue
        top = 0
        stack[0, 0] = g0
        stack[0, 1] = g1
        top = 1
        while top > 0:                       # split_people, depth first, left part first
            top -= 1
            a, b = stack[top, 0], stack[top, 1]
            w = math.hypot(q[b - 1, 0] - q[a, 0], q[b - 1, 1] - q[a, 1]) if b - a > 1 else 0.0
            if b - a >= 4 and _near(w, person_width):
                return q, centres[:0], starts[:0], ends[:0], False
            if b - a >= 4 and not w <= person_width:
                best, cut = -1.0, -1
                for j in range(a + 1, b - 2):      # inner steps: between points j and j + 1 (np.argmax: the first)
                    st = math.hypot(q[j + 1, 0] - q[j, 0], q[j + 1, 1] - q[j, 1])
                    if math.isnan(st):
                        cut = j
                        break
                    if st > best or cut < 0:
                        best, cut = st, j
                c = cut + 1
                stack[top, 0] = c                   # the right part after the left one
                stack[top, 1] = b
                stack[top + 1, 0] = a
                stack[top + 1, 1] = c
                top += 2
                continue
            if b - a < min_points:
                continue
            s0, s1 = q[a, 0], q[a, 1]
            for j in range(a + 1, b):
                s0 += q[j, 0]
                s1 += q[j, 1]
            centres[m, 0] = s0 / (b - a)
            centres[m, 1] = s1 / (b - a)
            starts[m] = a
            ends[m] = b
            m += 1
    return q, centres[:m], starts[:m], ends[:m], True
