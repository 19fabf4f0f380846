"""The tour-guide domain theory (§4.3): fluents, primitive actions and the cost of driving.

Fluents: robotLocation (a place: "home" or a tour item), request (the pending web items), explained,
tour (the on-board tour's remaining exhibits, in order) and wants_more (exhibits whose visitors asked for
the long text). Primitive actions: drive(l), explain(e), offer_more(e) (a sensing action: GOLEX waits for a
button and adds e to wants_more on "more") and explain_more(e). Derived predicates: next(e) (e can be
reached from where the robot is), tour_next(e) (the tour's next exhibit), place(l).
Places are item keys: an exhibit id ("9"), or an exhibit seen from one of its viewpoints ("9@3").
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from services.tasks.golog import ActionType, Domain, Effect, Library, State
from services.tasks.syntax import load, parse
from shared.requests import item_key, split_key  # noqa: F401  (the place of an item)

HOME = "home"
NO_PATH_COST = 1e6       # m: the cost of a drive the planner has no path for
PROGRAMS = Path(__file__).parent / "programs"
PROGRAM_FILES = ("internet_tourguide.golog", "visitor_tour.golog", "home.golog")


def _formula(text: str, params: tuple[str, ...], domain: Domain):
    """A precondition written in the program syntax, parsed as the test of a one-line procedure."""
    head = f"proc poss({', '.join(params)})" if params else "proc poss"
    procs = parse(f"{head} ?({text}) endProc", "<domain>", domain)
    return procs["poss"].body.cond


class Places:
    """The places the robot can be at and the travel cost between them (from plan's distance matrix)."""

    def __init__(self, keys: list[str], matrix: np.ndarray) -> None:
        m = np.asarray(matrix, dtype=np.float64)
        if m.shape != (len(keys), len(keys)):
            raise ValueError(f"a {len(keys)} x {len(keys)} matrix is needed, got {m.shape}")
        self.keys = list(keys)
        self.index = {k: i for i, k in enumerate(keys)}
        self.matrix = m
        self._rows: dict[str, dict[str, float]] | None = None

    def cost(self, a: str, b: str) -> float:
        if a == b:
            return 0.0
        rows = self._rows
        if rows is None:         # plain dicts: the interpreter asks for costs thousands of times a plan
            rows = self._rows = {k: dict(zip(self.keys, r, strict=True)) for k, r in
                                 zip(self.keys, self.matrix.tolist(), strict=True)}
        row = rows.get(a)
        return math.inf if row is None else row.get(b, math.inf)


def tour_domain(places: Places) -> Domain:
    """The domain theory over the given places."""
    fluents = {"robotLocation": HOME, "request": frozenset(), "explained": frozenset(), "tour": (),
               "wants_more": frozenset()}
    predicates = {
        "next": lambda s, e: math.isfinite(places.cost(s["robotLocation"], e)),
        "tour_next": lambda s, e: bool(s["tour"]) and s["tour"][0] == e,
        "place": lambda s, loc: loc in places.index,
    }

    def cost(a: tuple, s: State) -> float:
        # No path (yet) is a very long way, not an impossible action: going home must stay possible when
        # visitors crowd the way for a moment (requests without a path are left out by next(e)).
        if a[0] != "drive":
            return 0.0
        c = places.cost(s["robotLocation"], a[1])
        return c if math.isfinite(c) else NO_PATH_COST

    d = Domain(fluents=fluents, actions={}, predicates=predicates, cost=cost, constants=frozenset({HOME}))
    d.actions = {
        "drive": ActionType("drive", ("l",), _formula("place(l)", ("l",), d),
                            (Effect("set", "robotLocation", "l"),)),
        "explain": ActionType("explain", ("e",), _formula("robotLocation(e)", ("e",), d),
                              (Effect("del", "request", "e"), Effect("add", "explained", "e"),
                               Effect("del", "tour", "e"))),
        "offer_more": ActionType("offer_more", ("e",), _formula("robotLocation(e)", ("e",), d)),
        "explain_more": ActionType("explain_more", ("e",), _formula("robotLocation(e) and wants_more(e)",
                                                                     ("e",), d),
                                   (Effect("del", "wants_more", "e"),)),
    }
    return d


_PROCS: dict[tuple, dict] = {}


def library(places: Places, files: tuple[str, ...] = PROGRAM_FILES) -> Library:
    """The domain with the procedures of the program files (parsed once; GologSyntaxError names the file
    and line of a program that does not parse)."""
    d = tour_domain(places)
    key = tuple((f, (PROGRAMS / f).stat().st_mtime_ns) for f in files)
    procs = _PROCS.get(key)
    if procs is None:
        procs = _PROCS[key] = load([PROGRAMS / f for f in files], d)
    return Library(d, procs)


def initial(lib: Library, at: str = HOME, request: Mapping | list = (), tour: tuple = ()) -> State:
    return lib.domain.initial(robotLocation=at, request=frozenset(request), tour=tuple(tour))
