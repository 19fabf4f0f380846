"""GOLOG's planner as a search over executions (§4.3): of all executions of a program with nondeterministic
choices, the one of least total cost (STYLE lesson 15: search is a layer over the transition semantics,
not mixed into the constructs).

  * `least_cost`: exact. A* over configurations (remaining program, fluent state) with the costs of the
    domain's actions; a configuration reached again at no lower cost is not expanded again (memoisation
    on the fluent state: dynamic programming over the situation tree, Held-Karp for Table 4), and an
    admissible lower bound of the cost to go (`heuristic`) prunes the rest (branch and bound).
  * `bounded`: for large queues. Depth-first branch and bound in which every choice point is limited to
    its k cheapest continuations, within a budget of expansions; the first descent is the greedy one.
  * `follow`: whether an action sequence is an execution of the program (replays it step by step).
"""

from __future__ import annotations

import heapq
import itertools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

from services.tasks.golog import Action, Library, Program, State, final, steps

Heuristic = Callable[[State], float]


@dataclass(frozen=True)
class Execution:
    """The chosen execution: its actions, total cost, the state it ends in and how it was found."""
    actions: tuple[Action, ...]
    cost: float
    state: State
    exact: bool
    expanded: int


class SearchLimit(Exception):
    """The exact search exceeded its budget of expansions."""

    code = "search_limit"


def _zero(state: State) -> float:
    return 0.0


def least_cost(program: Program, state: State, lib: Library, heuristic: Heuristic | None = None,
               max_expansions: int = 2_000_000, budget_s: float = math.inf) -> Execution | None:
    """The least-cost execution of `program` from `state` (None: no execution); exact when `heuristic`
    never overestimates the cost to go. SearchLimit beyond max_expansions or budget_s of CPU time."""
    deadline = time.process_time() + budget_s
    h = heuristic or _zero
    hcache: dict[State, float] = {}

    def hv(s: State) -> float:
        v = hcache.get(s)
        if v is None:
            v = hcache[s] = h(s)
        return v

    start = (program, state)
    best = {start: 0.0}
    parent: dict[tuple, tuple] = {}
    tie = itertools.count()
    # Ties of f (to 1e-9 m, as sums in another order differ) go to the configuration more actions deep, then
    # to the one generated first: with a tight heuristic the optimal execution is followed down instead of
    # every equal-f prefix being expanded first, and equal-cost executions keep the program's choice order.
    depth = {start: 0}
    frontier: list = [(round(hv(state), 9), 0, next(tie), start, False, 0.0)]
    expanded = 0
    cost = lib.domain.cost
    while frontier:
        f, _, _, key, done, g = heapq.heappop(frontier)
        if done:
            return Execution(_path(parent, key), g, key[1], True, expanded)
        if g > best.get(key, math.inf):
            continue                     # reached again more cheaply since it was queued
        expanded += 1
        if expanded > max_expansions:
            raise SearchLimit(f"more than {max_expansions} configurations expanded")
        if expanded % 64 == 1 and time.process_time() > deadline:
            raise SearchLimit(f"{budget_s:g} s spent, {expanded} configurations expanded")
        p, s = key
        if final(p, s, lib):
            heapq.heappush(frontier, (round(g, 9), -depth[key], next(tie), key, True, g))
        for a, p2, s2 in steps(p, s, lib):
            c = cost(a, s)
            if not math.isfinite(c):
                continue
            key2, g2 = (p2, s2), g + c
            if g2 < best.get(key2, math.inf):
                best[key2] = g2
                parent[key2] = (key, a)
                depth[key2] = depth[key] + 1
                heapq.heappush(frontier, (round(g2 + hv(s2), 9), -depth[key2], next(tie), key2, False, g2))
    return None


def _path(parent: dict, key: tuple) -> tuple:
    out = []
    while key in parent:
        key, a = parent[key]
        out.append(a)
    return tuple(reversed(out))


def bounded(program: Program, state: State, lib: Library, k: int = 3, max_expansions: int = 2000,
            heuristic: Heuristic | None = None) -> Execution | None:
    """The best execution found when each choice point keeps its k cheapest continuations (not exact)."""
    h = heuristic or _zero
    cost = lib.domain.cost
    best: list = [math.inf, None, None]       # cost, actions, final state
    seen: dict[tuple, float] = {}
    expanded = 0
    stack: list = [(program, state, 0.0, ())]
    while stack:
        p, s, g, path = stack.pop()
        if g + h(s) >= best[0]:
            continue
        expanded += 1
        if expanded > max_expansions and best[1] is not None:
            break
        if final(p, s, lib):
            best[:] = [g, path, s]
            continue
        children = []
        for a, p2, s2 in steps(p, s, lib):
            c = cost(a, s)
            if math.isfinite(c):
                children.append((c, len(children), a, p2, s2))
        children.sort(key=lambda t: (t[0], t[1]))
        # Pushed in reverse so that the cheapest continuation is tried first (the greedy descent).
        for c, _, a, p2, s2 in reversed(children[:k]):
            key2, g2 = (p2, s2), g + c
            if g2 < seen.get(key2, math.inf) and g2 < best[0]:
                seen[key2] = g2
                stack.append((p2, s2, g2, path + (a,)))
    if best[1] is None:
        return None
    return Execution(best[1], best[0], best[2], False, expanded)


def follow(program: Program, state: State, lib: Library, actions: tuple[Action, ...]) -> Execution | None:
    """The execution doing exactly `actions` (and then stopping), None if the program does not allow it."""
    configs = [(program, state)]
    total = 0.0
    for a in actions:
        nxt = []
        for p, s in configs:
            for b, p2, s2 in steps(p, s, lib):
                if b == a:
                    nxt.append((p2, s2))
        if not nxt:
            return None
        total += lib.domain.cost(a, configs[0][1])
        configs = list(dict.fromkeys(nxt))
    for p, s in configs:
        if final(p, s, lib):
            return Execution(tuple(actions), total, s, False, len(actions))
    return None
