"""The scheduler (§4.3, §5.2: "the task planner schedules exhibits so as to minimize the travel distance"):
Table 4's internet_tourguide program, searched for its least-cost execution.

Up to `exact_limit` pending items the search is exact (A* with memoisation on the fluent state, guided by
Held-Karp's exact cost to go over the subsets of the requests: dynamic programming over the situation
tree); an exact search that would hold the task control longer than its budget gives way to the bounded
one. Beyond that: the greedy descent (each choice its nearest continuation) taken on the distance matrix,
improved by 2-opt and Or-opt moves and an iterated local search (double bridges; numba kernels), and
replayed through the program, so that the schedule stays one of its executions; for a program that does
not admit it, GOLOG's own bounded search with each choice limited to the k nearest continuations,
improved the same way. A Lagrangian (Held-Karp)
spanning-tree bound says how far from the optimum it can at most be.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from services.tasks import kernels
from services.tasks.domain import HOME, NO_PATH_COST, Places, initial
from services.tasks.golog import Action, Call, Library, Program, State
from services.tasks.search import SearchLimit, bounded, follow, least_cost
from services.tasks.syntax import program_text


class NoExecution(ValueError):
    """The program has no execution from this situation."""

    code = "no_execution"


ILS_KICKS = 40           # iterated local search rounds beyond the exact limit (~3 ms for 49 items)


@dataclass(frozen=True)
class Schedule:
    """The plan: the visits in order, the actions, the travel cost and what is known of the optimum."""
    order: tuple[str, ...]
    actions: tuple[Action, ...]
    cost: float
    bound: float                 # a lower bound of the optimal cost (= cost when exact)
    exact: bool
    legs: tuple[float, ...]      # travel cost to each visit, then home
    unreachable: tuple[str, ...] = ()
    ms: float = 0.0
    expanded: int = 0
    method: str = ""
    extra: dict = field(default_factory=dict)


# --------------------------------------------------------------------------------------------------
# Bounds

def mst_weight(d: np.ndarray) -> float:
    """Weight of a minimum spanning tree of the complete graph with symmetric weights d (Prim)."""
    return float(kernels.mst_degrees(np.ascontiguousarray(d, dtype=np.float64), np.zeros(len(d), np.int64)))


def _tree_degrees(w: np.ndarray) -> tuple[float, np.ndarray]:
    deg = np.zeros(len(w), np.int64)
    return float(kernels.mst_degrees(np.ascontiguousarray(w, dtype=np.float64), deg)), deg


def path_bound(d: np.ndarray, start: int, end: int, upper: float | None = None, iterations: int = 80) -> float:
    """A lower bound of the cheapest path start → every node → end (Held-Karp's Lagrangian relaxation):
    a Hamiltonian path is a spanning tree with degree 1 at its ends and 2 elsewhere, so for any node
    penalties π, MST(d_ij + π_i + π_j) - Σ π_i·deg*_i is a lower bound; subgradient ascent raises it
    (step λ (upper - bound) / |g|², λ halved when the bound stalls). Asymmetric costs: min(d_ij, d_ji)."""
    n = len(d)
    if n <= 2:
        return float(d[start, end]) if start != end else 0.0
    sym = np.minimum(d, d.T)
    np.fill_diagonal(sym, np.inf)
    target = np.full(n, 2)
    target[start] = target[end] = 1
    pi = np.zeros(n)
    best, lam, stall = -math.inf, 2.0, 0
    for _ in range(iterations):
        tree, deg = _tree_degrees(sym + pi[:, None] + pi[None, :])
        lb = tree - float(np.dot(pi, target))
        if lb > best + 1e-9:
            best, stall = lb, 0
        else:
            stall += 1
            if stall >= 5:
                lam, stall = lam / 2.0, 0
        g = deg - target
        gg = float(np.dot(g, g))
        if gg == 0 or lam < 1e-4:
            break               # a tree with the degrees of a path: the bound is the optimum
        gap = (upper - lb) if upper is not None and upper > lb else 0.01 * abs(lb) + 1e-6
        pi = pi + lam * gap / gg * g
    return best


def _remaining(state: State, places: Places) -> list[str]:
    here = state["robotLocation"]
    return [here] + [e for e in state["request"] if math.isfinite(places.cost(here, e))] + [HOME]


def mst_heuristic(places: Places):
    """h(s): a lower bound of the travel left. The remaining drives are a path from where the robot is,
    through the reachable pending requests R, to home; such a path is a spanning tree of R ∪ {here, home}
    (≥ its MST), and also a spanning path of R (≥ MST(R)) plus one edge from here into R and one from R
    home. The larger of the two is admissible."""
    m = np.where(np.isfinite(places.matrix), places.matrix, NO_PATH_COST)     # as the domain costs it
    sym = np.ascontiguousarray(np.minimum(m, m.T))
    index = places.index
    home = index[HOME]

    def h(state: State) -> float:
        here = index[state["robotLocation"]]
        rest = np.fromiter((r for r in dict.fromkeys(index[k] for k in _remaining(state, places)[1:-1])
                            if r != here and r != home), np.int64)
        return float(kernels.path_bound(sym, here, home, rest))

    return h


def held_karp_heuristic(places: Places, items: list[str]):
    """h(s): the exact travel left when the program visits every pending request and then drives home —
    the cheapest path from where the robot is through the reachable requests to home, read off Held-Karp's
    table of costs to go over the subsets of `items` (computed once, O(2^n n²) in a kernel). As admissible
    as the spanning-tree bound (the same assumption: every request is visited) and as tight as can be, so
    A* expands little more than the optimal execution. Requests outside `items`: the spanning-tree bound."""
    m = np.where(np.isfinite(places.matrix), places.matrix, NO_PATH_COST)
    np.fill_diagonal(m, 0.0)
    index = places.index
    idx = np.array([index[e] for e in items], np.int64)
    home = index[HOME]
    g = kernels.held_karp_to_go(np.ascontiguousarray(m[np.ix_(idx, idx)]), np.ascontiguousarray(m[idx, home]))
    bit = {e: i for i, e in enumerate(items)}
    rows: dict[str, list[float]] = {}
    fallback = mst_heuristic(places)

    def h(state: State) -> float:
        here = state["robotLocation"]
        row = rows.get(here)
        if row is None:
            row = rows[here] = m[index[here], idx].tolist()
        mask, ks = 0, []
        for e in state["request"]:
            i = bit.get(e)
            if i is None:
                return fallback(state)
            if math.isfinite(places.cost(here, e)):
                mask |= 1 << i
                ks.append(i)
        if not mask:
            return float(m[index[here], home])
        return min(row[k] + g[mask ^ (1 << k), k] for k in ks)

    return h


# --------------------------------------------------------------------------------------------------
# Improving a visiting order (start and end fixed)

def path_cost(d: np.ndarray, path: np.ndarray) -> float:
    return float(d[path[:-1], path[1:]].sum())


def two_opt_reference(d: np.ndarray, path: np.ndarray) -> np.ndarray:
    """(numpy reference of kernels.two_opt) Reverse the segment whose reversal shortens the path most, until
    none does (ends fixed; costs may be asymmetric: a reversed segment is costed in its new direction)."""
    path = path.copy()
    n = len(path)
    while n > 3:
        fwd = d[path[:-1], path[1:]]               # edge k: path[k] -> path[k+1]
        bwd = d[path[1:], path[:-1]]
        F = np.concatenate([[0.0], np.cumsum(fwd)])
        B = np.concatenate([[0.0], np.cumsum(bwd)])
        i = np.arange(1, n - 1)[:, None]           # segment path[i..j], 1 <= i < j <= n-2
        j = np.arange(1, n - 1)[None, :]
        ok = j > i
        ii, jj = np.broadcast_to(i, ok.shape), np.broadcast_to(j, ok.shape)
        old = d[path[ii - 1], path[ii]] + (F[jj] - F[ii]) + d[path[jj], path[jj + 1]]
        new = d[path[ii - 1], path[jj]] + (B[jj] - B[ii]) + d[path[ii], path[jj + 1]]
        gain = np.where(ok, old - new, -np.inf)
        gain = np.where(np.isfinite(gain), gain, -np.inf)
        k = int(np.argmax(gain))
        if gain.flat[k] <= 1e-9:
            break
        a, b = int(ii.flat[k]), int(jj.flat[k])
        path[a:b + 1] = path[a:b + 1][::-1]
    return path


def or_opt_reference(d: np.ndarray, path: np.ndarray, max_len: int = 3) -> tuple[np.ndarray, bool]:
    """(numpy reference of kernels.or_opt) Move a run of up to max_len visits (either direction) to the best
    other place in the path."""
    path = path.copy()
    n = len(path)
    improved = False
    for L in range(1, max_len + 1):
        i = 1
        while i + L <= n - 1:
            seg = path[i:i + L]
            prev, nxt = path[i - 1], path[i + L]
            inner = path_cost(d, seg) if L > 1 else 0.0
            remove = d[prev, seg[0]] + inner + d[seg[-1], nxt] - d[prev, nxt]
            rest = np.concatenate([path[:i], path[i + L:]])
            a, b = rest[:-1], rest[1:]
            ins_f = d[a, seg[0]] + inner + d[seg[-1], b] - d[a, b]
            rinner = path_cost(d, seg[::-1]) if L > 1 else 0.0
            ins_r = d[a, seg[-1]] + rinner + d[seg[0], b] - d[a, b]
            ins = np.minimum(ins_f, ins_r)
            ins[i - 1] = np.inf                       # its own place
            k = int(np.argmin(ins))
            if np.isfinite(ins[k]) and ins[k] < remove - 1e-9:
                s = seg if ins_f[k] <= ins_r[k] else seg[::-1]
                path = np.concatenate([rest[:k + 1], s, rest[k + 1:]])
                improved = True
            else:
                i += 1
    return path, improved


def two_opt(d: np.ndarray, path: np.ndarray) -> np.ndarray:
    """2-opt with the ends fixed (kernels.two_opt)."""
    return kernels.two_opt(np.ascontiguousarray(d, dtype=np.float64), np.asarray(path, dtype=np.int64))


def or_opt(d: np.ndarray, path: np.ndarray, max_len: int = 3) -> tuple[np.ndarray, bool]:
    """Or-opt with the ends fixed (kernels.or_opt)."""
    out, better = kernels.or_opt(np.ascontiguousarray(d, dtype=np.float64), np.asarray(path, dtype=np.int64),
                                 max_len)
    return out, bool(better)


def kicks_for(n: int, count: int, seed: int = 0) -> np.ndarray:
    """(count, 3) sorted cut positions 1 <= a < b < c <= n - 1 for the double bridges of a path of n nodes."""
    rng = np.random.default_rng(seed)
    if n < 5:
        return np.zeros((0, 3), np.int64)
    return np.sort(np.array([rng.choice(np.arange(1, n), 3, replace=False) for _ in range(count)]), axis=1)


def improve(d: np.ndarray, path: np.ndarray, rounds: int = 20, kicks: int = 0, seed: int = 0) -> np.ndarray:
    """2-opt and Or-opt, alternately, until neither shortens the path; then `kicks` rounds of iterated local
    search (double bridge, descend again, keep the shorter) — deterministic for a seed."""
    d = np.ascontiguousarray(d, dtype=np.float64)
    path = np.asarray(path, dtype=np.int64)
    if kicks and len(path) >= 5:
        return kernels.iterated_local_search(d, path, kicks_for(len(path), kicks, seed), rounds)
    return kernels.local_opt(d, path, rounds)


def improve_reference(d: np.ndarray, path: np.ndarray, rounds: int = 20, kicks: int = 0,
                      seed: int = 0) -> np.ndarray:
    """(numpy reference of improve and kernels.iterated_local_search)"""
    def descend(p):
        for _ in range(rounds):
            p = two_opt_reference(d, p)
            p, better = or_opt_reference(d, p)
            if not better:
                break
        return p

    best = descend(np.asarray(path, dtype=np.int64))
    if not kicks or len(best) < 5:
        return best
    for a, b, c in kicks_for(len(best), kicks, seed):
        cand = descend(np.concatenate([best[:a], best[b:c], best[a:b], best[c:]]))
        if path_cost(d, cand) < path_cost(d, best) - 1e-9:
            best = cand
    return best


# --------------------------------------------------------------------------------------------------
# The scheduler

def nearest_order(d: np.ndarray, start: int, items: list[int]) -> list[int]:
    """The items in nearest-neighbour order from start (each next the nearest of those left; ties: the first)."""
    left = np.array(items, dtype=np.int64)
    out, here = [], start
    while len(left):
        k = int(np.argmin(d[here, left]))
        here = int(left[k])
        out.append(here)
        left = np.delete(left, k)
    return out


def visits(actions: tuple[Action, ...]) -> tuple[str, ...]:
    return tuple(a[1] for a in actions if a[0] == "explain")


def legs_of(places: Places, start: str, order: tuple[str, ...]) -> tuple[float, ...]:
    stops = (start,) + order + (HOME,)
    return tuple(places.cost(a, b) for a, b in zip(stops[:-1], stops[1:], strict=True))


def tour_actions(start: str, order: tuple[str, ...]) -> tuple[Action, ...]:
    """Table 4's actions for a visiting order: drive(e), explain(e) for each, then drive(home)."""
    out: list[Action] = []
    here = start
    for e in order:
        if e != here:
            out.append(("drive", e))
        out.append(("explain", e))
        here = e
    if here != HOME:
        out.append(("drive", HOME))
    return tuple(out)


def plan_schedule(lib: Library, places: Places, start: str, pending: list[str], exact_limit: int = 12,
                  k: int = 3, program: str | Program = "internet_tourguide", state: dict | None = None,
                  exact_budget_s: float = 0.5) -> Schedule:
    """The least-cost execution of a program (Table 4's by default) for the pending items from `start`, or
    from the fluents `state` (see the module docstring). An exact search that would hold the task control
    longer than exact_budget_s of CPU time gives way to the bounded one (method "bounded (exact: ...)")."""
    t0 = time.perf_counter()
    reach = [e for e in dict.fromkeys(pending) if math.isfinite(places.cost(start, e))]
    unreachable = tuple(e for e in dict.fromkeys(pending) if e not in reach)
    s0 = initial(lib, at=start, request=reach) if state is None else lib.domain.initial(
        **{**state, "robotLocation": start, "request": frozenset(reach)})
    prog = Call(program) if isinstance(program, str) else program
    gave_up = ""
    if len(reach) <= exact_limit:
        try:
            ex = least_cost(prog, s0, lib, heuristic=held_karp_heuristic(places, list(dict.fromkeys(reach))),
                            budget_s=exact_budget_s)
        except SearchLimit as e:
            gave_up = f" (exact: {e})"
        else:
            if ex is None:
                raise NoExecution(f"{program_text(prog)[:80]} has no execution from {start}")
            order = visits(ex.actions)
            return Schedule(order, ex.actions, ex.cost, ex.cost, True, legs_of(places, start, order), unreachable,
                            (time.perf_counter() - t0) * 1000.0, ex.expanded, "exact")
    d = np.where(np.isfinite(places.matrix), places.matrix, NO_PATH_COST)
    home = places.index[HOME]
    # The greedy descent of the bounded search (each choice its nearest continuation) on the matrix, improved
    # by 2-opt and Or-opt, then replayed through the program: the schedule is one of its executions.
    first = nearest_order(d, places.index[start], [places.index[e] for e in reach])
    better = improve(d, np.array([places.index[start], *first, home]), kicks=ILS_KICKS)
    order = tuple(places.keys[i] for i in better[1:-1])
    rank = {e: i for i, e in enumerate(order)}
    with lib.limited(lambda state, o: rank.get(o, len(rank)), 1):
        rep = follow(prog, s0, lib, tour_actions(start, order))
    if rep is not None:
        actions, cost, method, expanded = rep.actions, rep.cost, "nearest+2opt+oropt", rep.expanded
    else:
        # Not an execution of this program (it does not just visit the requests): GOLOG's own bounded search,
        # its choices limited to the k nearest, then the same improvement where the program allows it.
        def nearest(state: State, o: str) -> float:
            return places.cost(state["robotLocation"], o)

        with lib.limited(nearest, k):
            ex = bounded(prog, s0, lib, k=k, max_expansions=2 * len(reach) + 4)
        if ex is None:
            raise NoExecution(f"{program_text(prog)[:80]} has no execution from {start}")
        idx = [places.index[start]] + [places.index[e] for e in visits(ex.actions)] + [home]
        better = improve(d, np.array(idx), kicks=ILS_KICKS)
        order = tuple(places.keys[i] for i in better[1:-1])
        actions, cost, method, expanded = ex.actions, ex.cost, "bounded", ex.expanded
        if order != visits(ex.actions):
            # The improved order must still be an execution of the program.
            rank = {e: i for i, e in enumerate(order)}
            with lib.limited(lambda state, o: rank.get(o, len(rank)), 1):
                rep = follow(prog, s0, lib, tour_actions(start, order))
            if rep is not None and rep.cost < ex.cost:
                actions, cost, method = rep.actions, rep.cost, "bounded+2opt+oropt"
            else:
                order = visits(ex.actions)
    sub = [places.index[start]] + [places.index[e] for e in reach] + [places.index[HOME]]
    uniq = list(dict.fromkeys(sub))
    dm = d[np.ix_(uniq, uniq)]
    dm = np.where(np.isfinite(dm), dm, NO_PATH_COST)
    bound = path_bound(dm, 0, len(uniq) - 1, cost) if places.index[start] != places.index[HOME] else \
        _closed_bound(dm, cost)
    return Schedule(order, actions, cost, min(bound, cost), False, legs_of(places, start, order), unreachable,
                    (time.perf_counter() - t0) * 1000.0, expanded, method + gave_up)


def _closed_bound(d: np.ndarray, upper: float) -> float:
    """From home back to home: a closed tour through home; bound it as a path home → ... → a copy of home."""
    n = len(d)
    e = np.zeros((n + 1, n + 1))
    e[:n, :n] = d
    e[n, :n] = d[0]
    e[:n, n] = d[:, 0]
    e[0, n] = e[n, 0] = np.inf
    e[n, n] = 0.0
    return path_bound(e, 0, n, upper)
