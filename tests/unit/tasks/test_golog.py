"""GOLOG semantics (§4.3): every construct, preconditions, backtracking, procedures, both semantics agreeing,
Table 4 on Fig. 21's requests, and the parser's file:line errors."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from services.tasks.domain import HOME, PROGRAMS, Places, library, tour_domain
from services.tasks.golog import (
    ActionType,
    Call,
    Domain,
    Effect,
    GologError,
    Library,
    Situation,
    executions,
    final,
    steps,
)
from services.tasks.search import bounded, follow, least_cost
from services.tasks.syntax import GologSyntaxError, load, parse

# --- a small counter/blocks domain for the constructs ---------------------------------------------


def counter_domain() -> Domain:
    """Fluents: at (a place), have (a set); actions go(p) (any place), pick(x) (only where x lies)."""
    d = Domain(fluents={"at": "a", "have": frozenset(), "x_at": "b"},
               actions={}, constants=frozenset({"a", "b", "c", "x"}))
    d.predicates = {"lies_here": lambda s, o: o == "x" and s["x_at"] == s["at"] and o not in s["have"]}
    from services.tasks.domain import _formula
    d.actions = {
        "go": ActionType("go", ("p",), _formula("p != x", ("p",), d), (Effect("set", "at", "p"),)),
        "pick": ActionType("pick", ("o",), _formula("lies_here(o)", ("o",), d), (Effect("add", "have", "o"),)),
        "noop": ActionType("noop", ()),
    }
    return d


def run(text: str, main: str = "main", d: Domain | None = None) -> list[tuple]:
    d = d or counter_domain()
    lib = Library(d, parse(text, "<test>", d))
    s0 = Situation(d.initial())
    return [tuple(map(_show, e)) for e in executions(Call(main), s0, lib)]


def _show(a: tuple) -> str:
    return f"{a[0]}({','.join(a[1:])})" if len(a) > 1 else a[0]


def test_sequence_and_primitive_actions():
    assert run("proc main go(b) ; go(c) endProc") == [("go(b)", "go(c)")]


def test_a_failed_precondition_blocks_the_action():
    assert run("proc main pick(x) endProc") == []                  # x lies at b, the robot is at a
    assert run("proc main go(b) ; pick(x) endProc") == [("go(b)", "pick(x)")]
    assert run("proc main go(x) endProc") == []                    # go's precondition: p != x


def test_tests_pass_or_stop_the_program():
    assert run("proc main ?(at(a)) ; go(b) endProc") == [("go(b)",)]
    assert run("proc main ?(at(b)) ; go(b) endProc") == []
    assert run("proc main go(b) ; ?((some o) lies_here(o)) endProc") == [("go(b)",)]


def test_if_then_else():
    prog = "proc main if at(a) then go(b) else go(c) endIf endProc"
    assert run(prog) == [("go(b)",)]
    assert run("proc main go(c) ; if at(a) then go(b) else go(a) endIf endProc") == [("go(c)", "go(a)")]
    assert run("proc main if at(b) then go(c) endIf endProc") == [()]


def test_while_loops_until_the_condition_fails():
    # The robot keeps moving until it stands where x lies.
    prog = "proc main while not (some o) lies_here(o) do go(b) endWhile ; pick(x) endProc"
    assert run(prog) == [("go(b)", "pick(x)")]


def test_nondeterministic_choice_of_action_gives_both_executions():
    assert run("proc main go(b) | go(c) endProc") == [("go(b)",), ("go(c)",)]


def test_choice_of_argument_tries_every_object_and_backtracks():
    # (pi p) go(p) ; pick(x): only p = b lets pick(x) follow; the others are backtracked over.
    out = run("proc main (pi p) go(p) ; pick(x) endProc")
    assert out == [("go(b)", "pick(x)")]
    every = run("proc main (pi p) go(p) endProc")
    assert sorted(every) == [("go(a)",), ("go(b)",), ("go(c)",)]         # x is excluded by go's precondition


def test_backtracking_over_a_choice_made_earlier():
    # The first alternative go(c) leads to a dead end (nothing lies at c): Do backtracks to go(b).
    assert run("proc main [go(c) | go(b)] ; pick(x) endProc") == [("go(b)", "pick(x)")]


def test_recursive_procedures():
    prog = """
    proc main fetch(x) endProc
    proc fetch(o) if lies_here(o) then pick(o) else go(b) ; fetch(o) endIf endProc
    """
    assert run(prog) == [("go(b)", "pick(x)")]
    with pytest.raises(GologError, match="deeper"):
        run("proc main loop endProc proc loop loop endProc")


def test_transition_semantics_agrees_with_do():
    prog = "proc main [(pi p) go(p) | noop] ; [pick(x) | go(a)] ; ?(not at(c)) endProc"
    d = counter_domain()
    lib = Library(d, parse(prog, "<t>", d))
    s0 = d.initial()
    by_do = sorted(executions(Call("main"), Situation(s0), lib))

    def walk(p, s, acc):
        out = [acc] if final(p, s, lib) else []
        for a, p2, s2 in steps(p, s, lib):
            out += walk(p2, s2, acc + (a,))
        return out

    assert sorted(walk(Call("main"), s0, ())) == by_do
    assert len(by_do) == 5          # go(a|b|c) or noop, then go(a); go(b) also then pick(x)


def test_situation_terms_read_like_the_paper():
    d = counter_domain()
    lib = Library(d, parse("proc main go(b) ; pick(x) endProc", "<t>", d))
    s = next(iter(__import__("services.tasks.golog", fromlist=["do"]).do(Call("main"), Situation(d.initial()), lib)))
    assert str(s) == "do(pick(x), do(go(b), s0))"
    assert s.state["have"] == frozenset({"x"}) and s.state["at"] == "b"


# --- Table 4 ------------------------------------------------------------------------------------------

def euclid_places(points: dict[str, tuple[float, float]]) -> Places:
    keys = list(points)
    xy = np.array([points[k] for k in keys])
    return Places(keys, np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1)))


def museum_places() -> Places:
    from shared.museum import load_default_museum

    m = load_default_museum()
    pts = {HOME: m.home[:2]} | {e.id: e.approach[:2] for e in m.exhibits}
    return euclid_places(pts)


def test_table_4_on_requests_1_and_12_from_home_is_fig_21():
    places = museum_places()
    lib = library(places)
    s0 = lib.domain.initial(request=frozenset({"1", "12"}))
    ex = least_cost(Call("internet_tourguide"), s0, lib)
    assert ex.actions == (("drive", "1"), ("explain", "1"), ("drive", "12"), ("explain", "12"), ("drive", HOME))
    assert ex.state["request"] == frozenset() and ex.state["explained"] == frozenset({"1", "12"})
    every = list(executions(Call("internet_tourguide"), Situation(s0), lib))
    assert len(every) == 2                          # 1 then 12, or 12 then 1: the planner chose the shorter
    costs = [sum(lib.domain.cost(a, s) for a, s in _replay(lib, s0, e)) for e in every]
    assert math.isclose(ex.cost, min(costs))


def test_fig_22_a_request_for_5_while_at_1_puts_5_before_12():
    places = museum_places()
    lib = library(places)
    s = lib.domain.initial(robotLocation="1", request=frozenset({"12", "5"}), explained=frozenset({"1"}))
    ex = least_cost(Call("internet_tourguide"), s, lib)
    assert [a for a in ex.actions if a[0] == "explain"] == [("explain", "5"), ("explain", "12")]


def test_an_unreachable_item_is_left_out_and_the_tour_goes_on():
    places = museum_places()
    places.matrix[:, places.index["7"]] = np.inf          # nothing leads to 7
    lib = library(places)
    s0 = lib.domain.initial(request=frozenset({"1", "7"}))
    ex = least_cost(Call("internet_tourguide"), s0, lib)
    assert ex.actions == (("drive", "1"), ("explain", "1"), ("drive", HOME))
    assert ex.state["request"] == frozenset({"7"})


def test_the_visitor_tour_program_follows_the_tour_order_and_offers_more():
    places = museum_places()
    lib = library(places)
    s0 = lib.domain.initial(tour=("3", "1"))
    ex = least_cost(Call("visitor_tour"), s0, lib)
    assert ex.actions == (("drive", "3"), ("explain", "3"), ("offer_more", "3"), ("drive", "1"),
                          ("explain", "1"), ("offer_more", "1"), ("drive", HOME))
    # Visitors who pressed "more" (the sensing result enters as wants_more) get the long text.
    s1 = lib.domain.initial(robotLocation="3", tour=("1",), wants_more=frozenset({"3"}))
    rest = least_cost(Call("visitor_tour"), s1, lib)
    assert rest is not None and rest.actions[0] == ("drive", "1")     # wants_more only matters after offer_more
    prog = Call("visitor_tour")
    s2 = lib.domain.initial(tour=("3",))
    seq = []
    p, s = prog, s2
    for _ in range(3):
        (a, p, s), = list(steps(p, s, lib))
        seq.append(a)
    assert seq[-1] == ("offer_more", "3")
    s = s.replace({"wants_more": frozenset({"3"})})          # GOLEX: the visitor pressed green
    assert [a for a, _, _ in steps(p, s, lib)] == [("explain_more", "3")]


def _replay(lib, s0, actions):
    s = s0
    for a in actions:
        yield a, s
        s = lib.domain.successor(a, s)


# --- the search against brute force ------------------------------------------------------------------

@pytest.mark.parametrize("seed", range(6))
def test_least_cost_search_matches_brute_force_on_random_queues(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 9))
    pts = {HOME: (0.0, 0.0)} | {str(i): tuple(rng.uniform(0, 30, 2)) for i in range(1, 13)}
    places = euclid_places(pts)
    places.matrix *= rng.uniform(1.0, 1.3, places.matrix.shape)         # asymmetric, like real paths
    np.fill_diagonal(places.matrix, 0.0)
    lib = library(places)
    items = [str(i) for i in rng.choice(np.arange(1, 13), n, replace=False)]
    start = HOME if seed % 2 == 0 else items[0]
    s0 = lib.domain.initial(robotLocation=start, request=frozenset(items))
    from services.tasks.schedule import mst_heuristic

    ex = least_cost(Call("internet_tourguide"), s0, lib, heuristic=mst_heuristic(places))
    todo = [i for i in items if i != start] if start != HOME else items
    best = math.inf
    for perm in itertools.permutations(todo):
        stops = [start] + list(perm) + [HOME]
        best = min(best, sum(places.cost(a, b) for a, b in itertools.pairwise(stops)))
    assert math.isclose(ex.cost, best, rel_tol=1e-9)
    # The bounded search finds an execution no better than the optimum; follow() accepts the optimum's actions.
    with lib.limited(lambda s, o: places.cost(s["robotLocation"], o), 2):
        bo = bounded(Call("internet_tourguide"), s0, lib, k=2)
    assert bo.cost >= ex.cost - 1e-9
    assert math.isclose(follow(Call("internet_tourguide"), s0, lib, ex.actions).cost, ex.cost)
    assert follow(Call("internet_tourguide"), s0, lib, ex.actions[:-1]) is None     # not final without home


# --- the parser ------------------------------------------------------------------------------------

def test_the_program_files_load():
    lib = library(museum_places())
    assert {"internet_tourguide", "goto", "visitor_tour", "home"} <= set(lib.procs)


@pytest.mark.parametrize("text, line, reason", [
    ("proc main\n  go(b) ;\nendProc", 3, "expected an action"),
    ("proc main\n  go(b)\n  go(c)\nendProc", 3, "expected ';', '|' or 'endProc'"),
    ("proc main\n  fly(b)\nendProc", 2, "fly: no such primitive action or procedure"),
    ("proc main\n\n  go(b, c)\nendProc", 3, "go takes 1 arguments, got 2"),
    ("proc main\n  ?(colour(b))\nendProc", 2, "colour: no such fluent or predicate"),
    ("proc main\n  while at(a) go(b) endWhile\nendProc", 2, "expected 'do'"),
    ("proc main go(b) endProc\nproc main go(c) endProc", 2, "defined twice"),
    ("proc main\n  go(b) $\nendProc", 2, "unexpected character '$'"),
    ("proc main\n  if at(a) then go(b)\nendProc", 3, "expected 'endIf'"),
])
def test_syntax_errors_name_the_file_and_line(text, line, reason):
    with pytest.raises(GologSyntaxError) as e:
        parse(text, "bad.golog", counter_domain())
    assert e.value.line == line and reason in e.value.reason, str(e.value)
    assert str(e.value).startswith(f"bad.golog:{line}: ")


def test_a_broken_program_file_fails_to_load_with_its_path(tmp_path):
    bad = tmp_path / "broken.golog"
    bad.write_text("# a comment\nproc broken\n  drive(home) ;;\nendProc\n")
    with pytest.raises(GologSyntaxError, match=r"broken.golog:3: "):
        load([PROGRAMS / "internet_tourguide.golog", bad], tour_domain(museum_places()))


def test_a_remaining_program_prints_and_parses_back_for_the_journal():
    from services.tasks.syntax import parse_program, program_text

    lib = library(museum_places())
    arity = {k: len(v.params) for k, v in lib.procs.items()}
    s = lib.domain.initial(tour=("3", "1"), request=frozenset({"9"}))
    p = Call("visitor_tour")
    for _ in range(5):
        assert parse_program(program_text(p), lib.domain, arity) == p
        (a, p, s), = list(steps(p, s, lib))
    text = program_text(lib.procs["internet_tourguide"].body)
    assert parse_program(text, lib.domain, arity) == lib.procs["internet_tourguide"].body
