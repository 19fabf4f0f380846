"""A GOLOG interpreter (§4.3; Levesque, Reiter et al.; Reiter's *Knowledge in Action*).

The domain theory is data: fluents with their initial values, primitive actions with a precondition
(a formula over the fluents, `Poss(a, s)`) and successor-state effects (which fluents an action sets,
adds to or deletes from), and derived predicates computed from the fluents. A program is built of
primitive actions, tests `?(φ)`, sequence `δ1 ; δ2`, `if φ then δ1 else δ2`, `while φ do δ`,
nondeterministic choice of action `δ1 | δ2` and of argument `(π x) δ`, and calls of (recursive)
procedures.

Two semantics, one small function per construct each (STYLE lesson 15):
  * `do(δ, s)`: the evaluation semantics Do(δ, s, s'), a generator of every final situation s' —
    backtracking is Python's generator protocol, as Prolog's is in the Toronto interpreter;
  * `steps(δ, s)` / `final(δ, s)`: the transition semantics (one primitive action at a time, with the
    program that remains), on which the least-cost search of `search.py` runs and GOLEX executes online.
A situation is the fluent state plus the actions done so far (`s0`, then `do(a, s)`).
Variables are bound by substitution, as in Reiter's interpreter: `(π x) δ` tries δ[x := o] for the
objects o a leading test on x can bind (generate and test, as Prolog's unification does), else for
every object of the active domain.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

# --------------------------------------------------------------------------------------------------
# Terms and formulas

UNBOUND = object()


class _Node:
    """Program nodes are immutable and hashable (remaining programs are memoisation keys of the search);
    the hash is computed once."""

    __slots__ = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "_h", hash((type(self).__name__,) + tuple(
            getattr(self, f) for f in self.__dataclass_fields__)))

    def __hash__(self) -> int:
        return self._h


def _node(cls: type) -> type:
    """A frozen dataclass keeping _Node's cached hash (dataclass would generate a recursive one)."""
    cls = dataclass(frozen=True)(cls)
    cls.__hash__ = _Node.__hash__
    return cls


@_node
class Var(_Node):
    name: str

    def __str__(self) -> str:
        return self.name


@_node
class Const(_Node):
    value: Any

    def __str__(self) -> str:
        return str(self.value)


Term = Var | Const


@_node
class Atom(_Node):
    """A fluent or derived predicate applied to terms: request(e), robotLocation(l)."""
    name: str
    args: tuple[Term, ...] = ()


@_node
class Eq(_Node):
    """t1 = t2 (or t1 != t2 when `negated`)."""
    left: Term
    right: Term
    negated: bool = False


@_node
class Not(_Node):
    arg: Formula


@_node
class And(_Node):
    left: Formula
    right: Formula


@_node
class Or(_Node):
    left: Formula
    right: Formula


@_node
class Exists(_Node):
    var: str
    body: Formula


@_node
class Truth(_Node):
    value: bool = True


Formula = Atom | Eq | Not | And | Or | Exists | Truth


# --------------------------------------------------------------------------------------------------
# Programs

@_node
class Nil(_Node):
    """The empty program."""


@_node
class Prim(_Node):
    """A primitive action a(t1, ..., tn)."""
    name: str
    args: tuple[Term, ...] = ()


@_node
class Test(_Node):
    """?(φ): go on only where φ holds."""
    cond: Formula


@_node
class Seq(_Node):
    """δ1 ; δ2."""
    first: Any
    second: Any


@_node
class If(_Node):
    cond: Formula
    then: Any
    orelse: Any


@_node
class While(_Node):
    cond: Formula
    body: Any


@_node
class Choice(_Node):
    """δ1 | δ2: nondeterministic choice of action."""
    left: Any
    right: Any


@_node
class Pi(_Node):
    """(π x) δ: nondeterministic choice of argument."""
    var: str
    body: Any


@_node
class Call(_Node):
    """A call of a procedure p(t1, ..., tn)."""
    name: str
    args: tuple[Term, ...] = ()


Program = Nil | Prim | Test | Seq | If | While | Choice | Pi | Call
NIL = Nil()


@dataclass(frozen=True)
class Proc:
    """proc name(params) body endProc."""
    name: str
    params: tuple[str, ...]
    body: Any
    line: int = 0


Action = tuple     # ("drive", "1"): a ground primitive action


def show_action(a: Action) -> str:
    return f"{a[0]}({', '.join(str(x) for x in a[1:])})" if len(a) > 1 else str(a[0])


# --------------------------------------------------------------------------------------------------
# The domain theory

class GologError(Exception):
    """A program or domain that cannot be interpreted (unknown action, wrong arity, runaway recursion)."""

    code = "golog_error"


@dataclass(frozen=True)
class Effect:
    """One successor-state effect: `op` "set" (a functional fluent takes the value), "add" or "del" (the
    argument enters or leaves a relational fluent, a frozenset or an ordered tuple)."""
    op: str
    fluent: str
    arg: str          # the action's parameter whose value is used


@dataclass(frozen=True)
class ActionType:
    """A primitive action: its parameters, precondition axiom Poss(a(params), s) and effects."""
    name: str
    params: tuple[str, ...]
    precondition: Formula = Truth()
    effects: tuple[Effect, ...] = ()


class State(Mapping):
    """The values of the fluents in a situation: immutable, hashable (the search memoises on it)."""

    __slots__ = ("_d", "_h")

    def __init__(self, values: Mapping[str, Any]) -> None:
        self._d = dict(values)
        self._h = None

    def __getitem__(self, k: str) -> Any:
        return self._d[k]

    def __iter__(self):
        return iter(self._d)

    def __len__(self) -> int:
        return len(self._d)

    # The Mapping mixins go through __getitem__ and exceptions; the interpreter asks these on every step.
    def __contains__(self, k: object) -> bool:
        return k in self._d

    def get(self, k: str, default: Any = None) -> Any:
        return self._d.get(k, default)

    def values(self):
        return self._d.values()

    def items(self):
        return self._d.items()

    def keys(self):
        return self._d.keys()

    def __hash__(self) -> int:
        if self._h is None:
            self._h = hash(frozenset(self._d.items()))
        return self._h

    def __eq__(self, other: object) -> bool:
        return isinstance(other, State) and (self is other or self._d == other._d)

    def replace(self, changes: Mapping[str, Any]) -> State:
        d = dict(self._d)
        d.update(changes)
        return State(d)

    def __repr__(self) -> str:
        return f"State({self._d!r})"


Derived = Callable[..., bool]


@dataclass
class Domain:
    """A basic action theory: fluents (name -> initial value), primitive actions, derived predicates,
    the cost of each action (0 unless given) and the constants every program may mention."""
    fluents: dict[str, Any]
    actions: dict[str, ActionType]
    predicates: dict[str, Derived] = field(default_factory=dict)
    cost: Callable[[Action, State], float] = lambda a, s: 0.0
    constants: frozenset = frozenset()
    memo: dict = field(default_factory=dict, repr=False)      # truth of closed formulas per state

    def initial(self, **values: Any) -> State:
        unknown = set(values) - set(self.fluents)
        if unknown:
            raise GologError(f"unknown fluents {sorted(unknown)}")
        return State({**self.fluents, **values})

    def objects(self, state: State) -> list:
        """The active domain: every object a fluent mentions, and the constants (closed world)."""
        seen: dict = {}
        for v in state.values():
            for o in (v if isinstance(v, (frozenset, tuple)) else (v,)):
                if o is not None:
                    seen.setdefault(o, None)
        for c in sorted(self.constants, key=str):
            seen.setdefault(c, None)
        return list(seen)

    def poss(self, a: Action, state: State) -> bool:
        """Poss(a, s): the action's precondition axiom."""
        t = self.actions[a[0]]
        env = dict(zip(t.params, a[1:], strict=True))
        return any(True for _ in holds(t.precondition, state, self, env))

    def successor(self, a: Action, state: State) -> State:
        """The fluents in do(a, s) by the successor-state effects."""
        t = self.actions[a[0]]
        env = dict(zip(t.params, a[1:], strict=True))
        changes: dict[str, Any] = {}
        for e in t.effects:
            cur = changes.get(e.fluent, state[e.fluent])
            v = env[e.arg]
            if e.op == "set":
                changes[e.fluent] = v
            elif e.op == "add":
                changes[e.fluent] = cur | {v} if isinstance(cur, frozenset) else cur + (v,)
            else:
                changes[e.fluent] = cur - {v} if isinstance(cur, frozenset) else tuple(x for x in cur if x != v)
        return state.replace(changes)


@dataclass(frozen=True)
class Situation:
    """A situation: the fluents and the history of actions that led to it (s0 has none)."""
    state: State
    actions: tuple = ()

    def do(self, a: Action, domain: Domain) -> Situation:
        return Situation(domain.successor(a, self.state), self.actions + (a,))

    def __str__(self) -> str:
        s = "s0"
        for a in self.actions:
            s = f"do({show_action(a)}, {s})"
        return s


# --------------------------------------------------------------------------------------------------
# Formulas: holds(φ, s) as a generator of the bindings that make φ true

def value(t: Term, env: Mapping[str, Any]) -> Any:
    return t.value if isinstance(t, Const) else env.get(t.name, UNBOUND)


def holds(f: Formula, state: State, domain: Domain, env: Mapping[str, Any]) -> Iterator[dict]:
    """Every extension of env under which f holds in state (negation as failure; closed world)."""
    return _HOLDS[type(f)](f, state, domain, env)


def _holds_truth(f: Truth, state, domain, env):
    if f.value:
        yield dict(env)


def _holds_eq(f: Eq, state, domain, env):
    a, b = value(f.left, env), value(f.right, env)
    if a is UNBOUND or b is UNBOUND:
        raise GologError(f"{f.left} {'!=' if f.negated else '='} {f.right}: both sides must be bound")
    if (a == b) != f.negated:
        yield dict(env)


def _holds_atom(f: Atom, state, domain, env):
    vals = [value(t, env) for t in f.args]
    if f.name in state:
        yield from _match_fluent(state[f.name], f.args, vals, env)
        return
    pred = domain.predicates.get(f.name)
    if pred is None:
        raise GologError(f"{f.name}: neither a fluent nor a predicate of the domain")
    free = [i for i, v in enumerate(vals) if v is UNBOUND]
    if not free:
        if pred(state, *vals):
            yield dict(env)
        return
    if len(free) > 1:
        raise GologError(f"{f.name}: at most one unbound argument, got {len(free)}")
    i = free[0]
    for o in domain.objects(state):
        vals[i] = o
        if pred(state, *vals):
            yield {**env, f.args[i].name: o}


def _match_fluent(fv: Any, args, vals, env):
    """A functional fluent f(x) holds for its value; a relational one for each of its members."""
    if isinstance(fv, (frozenset, tuple)):
        if len(vals) != 1:
            raise GologError(f"relational fluents take one argument, got {len(vals)}")
        if vals[0] is not UNBOUND:
            if vals[0] in fv:
                yield dict(env)
            return
        for o in fv:
            yield {**env, args[0].name: o}
        return
    if len(vals) == 0:
        if fv:
            yield dict(env)
        return
    if vals[0] is UNBOUND:
        yield {**env, args[0].name: fv}
    elif vals[0] == fv:
        yield dict(env)


def _holds_not(f: Not, state, domain, env):
    for _ in holds(f.arg, state, domain, env):
        return
    yield dict(env)


def _holds_and(f: And, state, domain, env):
    for e in holds(f.left, state, domain, env):
        yield from holds(f.right, state, domain, e)


def _holds_or(f: Or, state, domain, env):
    yield from holds(f.left, state, domain, env)
    yield from holds(f.right, state, domain, env)


def _holds_exists(f: Exists, state, domain, env):
    inner = {k: v for k, v in env.items() if k != f.var}
    for _ in holds(f.body, state, domain, inner):
        yield dict(env)
        return


_HOLDS = {Truth: _holds_truth, Eq: _holds_eq, Atom: _holds_atom, Not: _holds_not, And: _holds_and,
          Or: _holds_or, Exists: _holds_exists}


def true_in(f: Formula, state: State, domain: Domain) -> bool:
    """Whether a closed formula holds (remembered per formula and state: the search asks again and again)."""
    memo = domain.memo
    key = (f, state)
    v = memo.get(key)
    if v is None:
        if len(memo) > 500_000:
            memo.clear()
        v = memo[key] = any(True for _ in holds(f, state, domain, {}))
    return v


# --------------------------------------------------------------------------------------------------
# Substitution δ[x := o]

def _sub_term(t: Term, x: str, o: Any) -> Term:
    return Const(o) if isinstance(t, Var) and t.name == x else t


def sub_formula(f: Formula, x: str, o: Any) -> Formula:
    if isinstance(f, Atom):
        return Atom(f.name, tuple(_sub_term(t, x, o) for t in f.args))
    if isinstance(f, Eq):
        return Eq(_sub_term(f.left, x, o), _sub_term(f.right, x, o), f.negated)
    if isinstance(f, Not):
        return Not(sub_formula(f.arg, x, o))
    if isinstance(f, (And, Or)):
        return type(f)(sub_formula(f.left, x, o), sub_formula(f.right, x, o))
    if isinstance(f, Exists):
        return f if f.var == x else Exists(f.var, sub_formula(f.body, x, o))
    return f


@lru_cache(maxsize=65536)
def substitute(p: Program, x: str, o: Any) -> Program:
    """δ[x := o]; bindings of x inside (π x) are left alone."""
    if isinstance(p, (Prim, Call)):
        return type(p)(p.name, tuple(_sub_term(t, x, o) for t in p.args))
    if isinstance(p, Test):
        return Test(sub_formula(p.cond, x, o))
    if isinstance(p, Seq):
        return Seq(substitute(p.first, x, o), substitute(p.second, x, o))
    if isinstance(p, Choice):
        return Choice(substitute(p.left, x, o), substitute(p.right, x, o))
    if isinstance(p, If):
        return If(sub_formula(p.cond, x, o), substitute(p.then, x, o), substitute(p.orelse, x, o))
    if isinstance(p, While):
        return While(sub_formula(p.cond, x, o), substitute(p.body, x, o))
    if isinstance(p, Pi):
        return p if p.var == x else Pi(p.var, substitute(p.body, x, o))
    return p


def ground(args: tuple[Term, ...], where: str) -> tuple:
    vals = tuple(value(t, {}) for t in args)
    if any(v is UNBOUND for v in vals):
        raise GologError(f"{where}: argument {args[[v is UNBOUND for v in vals].index(True)]} is not bound")
    return vals


def branches(p: Pi, state: State, lib: Library) -> list[tuple[Any, Program]]:
    """What (π x) δ tries: (o, δ[x := o]) for the objects a leading test ?(φ) on x binds — then φ[x := o]
    holds and the test is dropped (generate and test, as Prolog's unification does) — else for every
    object of the active domain. Under `Library.limited`, only the k best-ranked objects."""
    ranked = lib._ranked
    if lib.rank is not None:
        got = ranked.get((p, state))
        if got is not None:
            return got
    domain = lib.domain
    body = p.body
    test, rest = (body, NIL) if isinstance(body, Test) else (
        (body.first, body.second) if isinstance(body, Seq) and isinstance(body.first, Test) else (None, body))
    if test is not None and _mentions(test.cond, p.var):
        key = ("bind", test.cond, p.var, state)
        got = domain.memo.get(key)
        if got is None:
            got = _bindings(test.cond, p.var, state, domain)
            # A fixed order (not the sets' hash order): the same choices are tried first in every process.
            got = domain.memo[key] = got if got is _ALL else sorted(got, key=str)
        objects = got
        if objects is _ALL:              # x not bound by φ (e.g. under a negation): try every object
            objects, rest = sorted(domain.objects(state), key=str), body
    else:
        objects, rest = sorted(domain.objects(state), key=str), body
    if lib.rank is None:
        return [(o, substitute(rest, p.var, o)) for o in objects]
    rank = lib.rank
    best = sorted(objects, key=lambda o: rank(state, o))[:lib.k]
    out = ranked[(p, state)] = [(o, substitute(rest, p.var, o)) for o in best]
    return out


_ALL = ("<every object>",)


def _bindings(f: Formula, x: str, state: State, domain: Domain) -> list | tuple:
    # The usual shape, ?(r(x) and φ(x)) with r a relational fluent: its members are the candidates, each
    # checked by a direct evaluation of φ (the same answers as the generators below, without them).
    if isinstance(f, And) and isinstance(f.left, Atom) and len(f.left.args) == 1 and isinstance(
            f.left.args[0], Var) and f.left.args[0].name == x and isinstance(state.get(f.left.name), frozenset) \
            and _free(f.right) <= {x}:
        right, found = f.right, {}
        for o in state[f.left.name]:
            v = _check(right, state, domain, {x: o})
            if v is None:
                break
            if v:
                found[o] = None
        else:
            return list(found)
    found = {}
    for env in holds(f, state, domain, {}):
        if x not in env:
            return _ALL
        found.setdefault(env[x], None)
    return list(found)


@lru_cache(maxsize=4096)
def _free(f: Formula) -> frozenset:
    """The free variables of a formula."""
    if isinstance(f, Atom):
        return frozenset(t.name for t in f.args if isinstance(t, Var))
    if isinstance(f, Eq):
        return frozenset(t.name for t in (f.left, f.right) if isinstance(t, Var))
    if isinstance(f, Not):
        return _free(f.arg)
    if isinstance(f, (And, Or)):
        return _free(f.left) | _free(f.right)
    if isinstance(f, Exists):
        return _free(f.body) - {f.var}
    return frozenset()


def _check(f: Formula, state: State, domain: Domain, env: dict) -> bool | None:
    """Whether f holds under env, every free variable bound (None: a shape left to `holds`)."""
    if isinstance(f, Atom):
        vals = [value(t, env) for t in f.args]
        fv = state.get(f.name, UNBOUND)
        if fv is not UNBOUND:
            if isinstance(fv, (frozenset, tuple)):
                return len(vals) == 1 and vals[0] in fv if len(vals) == 1 else None
            return bool(fv) if not vals else (vals[0] == fv if len(vals) == 1 else None)
        pred = domain.predicates.get(f.name)
        return None if pred is None else bool(pred(state, *vals))
    if isinstance(f, And):
        a = _check(f.left, state, domain, env)
        return a if not a else _check(f.right, state, domain, env)
    if isinstance(f, Or):
        a = _check(f.left, state, domain, env)
        return a if a is None or a else _check(f.right, state, domain, env)
    if isinstance(f, Not):
        a = _check(f.arg, state, domain, env)
        return None if a is None else not a
    if isinstance(f, Eq):
        return (value(f.left, env) == value(f.right, env)) != f.negated
    if isinstance(f, Truth):
        return f.value
    return None


def _mentions(f: Formula, x: str) -> bool:
    if isinstance(f, Atom):
        return any(isinstance(t, Var) and t.name == x for t in f.args)
    if isinstance(f, Eq):
        return any(isinstance(t, Var) and t.name == x for t in (f.left, f.right))
    if isinstance(f, Not):
        return _mentions(f.arg, x)
    if isinstance(f, (And, Or)):
        return _mentions(f.left, x) or _mentions(f.right, x)
    if isinstance(f, Exists):
        return f.var != x and _mentions(f.body, x)
    return False


@dataclass
class Library:
    """A domain with the procedures of the loaded programs."""
    domain: Domain
    procs: dict[str, Proc] = field(default_factory=dict)
    max_depth: int = 200
    _bodies: dict = field(default_factory=dict, repr=False)
    rank: Callable[[State, Any], float] | None = None     # set by a bounded search: see `limited`
    k: int = 0
    _ranked: dict = field(default_factory=dict, repr=False)  # the limited choices made within `limited`

    @contextmanager
    def limited(self, rank: Callable[[State, Any], float], k: int):
        """Within the block, each (π x) of the transition semantics tries only its k best-ranked objects."""
        old = self.rank, self.k, self._ranked
        self.rank, self.k, self._ranked = rank, k, {}
        try:
            yield self
        finally:
            self.rank, self.k, self._ranked = old

    def body(self, call: Call) -> Program:
        """The procedure's body with its parameters replaced by the (ground) arguments."""
        got = self._bodies.get(call)
        if got is None:
            got = self._bodies[call] = self._body(call)
        return got

    def _body(self, call: Call) -> Program:
        proc = self.procs.get(call.name)
        if proc is None:
            raise GologError(f"{call.name}: no such procedure")
        vals = ground(call.args, call.name)
        if len(vals) != len(proc.params):
            raise GologError(f"{call.name}: expects {len(proc.params)} arguments, got {len(vals)}")
        body = proc.body
        for x, o in zip(proc.params, vals, strict=True):
            body = substitute(body, x, o)
        return body

    def action(self, p: Prim) -> Action:
        t = self.domain.actions.get(p.name)
        if t is None:
            raise GologError(f"{p.name}: no such primitive action")
        vals = ground(p.args, p.name)
        if len(vals) != len(t.params):
            raise GologError(f"{p.name}: expects {len(t.params)} arguments, got {len(vals)}")
        return (p.name,) + vals


# --------------------------------------------------------------------------------------------------
# Evaluation semantics: Do(δ, s, s')

def do(p: Program, s: Situation, lib: Library, depth: int = 0) -> Iterator[Situation]:
    """Every s' with Do(δ, s, s'), in the order the choices are tried (backtracking on demand)."""
    if depth > lib.max_depth:
        raise GologError(f"procedure calls nested deeper than {lib.max_depth}")
    return _DO[type(p)](p, s, lib, depth)


def _do_nil(p: Nil, s, lib, depth):
    yield s


def _do_prim(p: Prim, s, lib, depth):
    a = lib.action(p)
    if lib.domain.poss(a, s.state):
        yield s.do(a, lib.domain)


def _do_test(p: Test, s, lib, depth):
    if true_in(p.cond, s.state, lib.domain):
        yield s


def _do_seq(p: Seq, s, lib, depth):
    for s1 in do(p.first, s, lib, depth):
        yield from do(p.second, s1, lib, depth)


def _do_if(p: If, s, lib, depth):
    yield from do(p.then if true_in(p.cond, s.state, lib.domain) else p.orelse, s, lib, depth)


def _do_while(p: While, s, lib, depth):
    if not true_in(p.cond, s.state, lib.domain):
        yield s
        return
    for s1 in do(p.body, s, lib, depth):
        yield from _do_while(p, s1, lib, depth)


def _do_choice(p: Choice, s, lib, depth):
    yield from do(p.left, s, lib, depth)
    yield from do(p.right, s, lib, depth)


def _do_pi(p: Pi, s, lib, depth):
    for _, body in branches(p, s.state, lib):
        yield from do(body, s, lib, depth)


def _do_call(p: Call, s, lib, depth):
    yield from do(lib.body(p), s, lib, depth + 1)


_DO = {Nil: _do_nil, Prim: _do_prim, Test: _do_test, Seq: _do_seq, If: _do_if, While: _do_while,
       Choice: _do_choice, Pi: _do_pi, Call: _do_call}


# --------------------------------------------------------------------------------------------------
# Transition semantics: the next primitive action and what remains (for search and online execution)

Step = tuple  # (action, remaining program, state after the action)


def steps(p: Program, state: State, lib: Library, depth: int = 0) -> Iterator[Step]:
    """Every (a, δ', s') such that δ can do the primitive action a next (tests passing on the way)."""
    if depth > lib.max_depth:
        raise GologError(f"procedure calls nested deeper than {lib.max_depth}")
    return _STEPS[type(p)](p, state, lib, depth)


def final(p: Program, state: State, lib: Library, depth: int = 0) -> bool:
    """Final(δ, s): δ may stop here without doing anything more (remembered per program and state)."""
    if depth > lib.max_depth:
        raise GologError(f"procedure calls nested deeper than {lib.max_depth}")
    if lib.rank is not None:         # limited choice: not the full semantics, so not remembered
        return _FINAL[type(p)](p, state, lib, depth)
    memo = lib.domain.memo
    key = ("final", p, state)
    v = memo.get(key)
    if v is None:
        v = memo[key] = _FINAL[type(p)](p, state, lib, depth)
    return v


def _steps_nil(p, state, lib, depth):
    return iter(())


def _steps_prim(p: Prim, state, lib, depth):
    a = lib.action(p)
    if lib.domain.poss(a, state):
        yield a, NIL, lib.domain.successor(a, state)


def _steps_test(p: Test, state, lib, depth):
    return iter(())          # a test does no action: it only lets what follows go on (see _steps_seq)


def _steps_seq(p: Seq, state, lib, depth):
    for a, rest, s1 in steps(p.first, state, lib, depth):
        yield a, (p.second if isinstance(rest, Nil) else Seq(rest, p.second)), s1
    if final(p.first, state, lib, depth):
        yield from steps(p.second, state, lib, depth)


def _steps_if(p: If, state, lib, depth):
    yield from steps(p.then if true_in(p.cond, state, lib.domain) else p.orelse, state, lib, depth)


def _steps_while(p: While, state, lib, depth):
    if true_in(p.cond, state, lib.domain):
        for a, rest, s1 in steps(p.body, state, lib, depth):
            yield a, (p if isinstance(rest, Nil) else Seq(rest, p)), s1


def _steps_choice(p: Choice, state, lib, depth):
    yield from steps(p.left, state, lib, depth)
    yield from steps(p.right, state, lib, depth)


def _steps_pi(p: Pi, state, lib, depth):
    for _, body in branches(p, state, lib):
        yield from steps(body, state, lib, depth)


def _steps_call(p: Call, state, lib, depth):
    yield from steps(lib.body(p), state, lib, depth + 1)


def _final_nil(p, state, lib, depth):
    return True


def _final_prim(p, state, lib, depth):
    return False


def _final_test(p: Test, state, lib, depth):
    return true_in(p.cond, state, lib.domain)


def _final_seq(p: Seq, state, lib, depth):
    return final(p.first, state, lib, depth) and final(p.second, state, lib, depth)


def _final_if(p: If, state, lib, depth):
    return final(p.then if true_in(p.cond, state, lib.domain) else p.orelse, state, lib, depth)


def _final_while(p: While, state, lib, depth):
    return not true_in(p.cond, state, lib.domain) or final(p.body, state, lib, depth)


def _final_choice(p: Choice, state, lib, depth):
    return final(p.left, state, lib, depth) or final(p.right, state, lib, depth)


def _final_pi(p: Pi, state, lib, depth):
    return any(final(body, state, lib, depth) for _, body in branches(p, state, lib))


def _final_call(p: Call, state, lib, depth):
    return final(lib.body(p), state, lib, depth + 1)


_STEPS = {Nil: _steps_nil, Prim: _steps_prim, Test: _steps_test, Seq: _steps_seq, If: _steps_if,
          While: _steps_while, Choice: _steps_choice, Pi: _steps_pi, Call: _steps_call}
_FINAL = {Nil: _final_nil, Prim: _final_prim, Test: _final_test, Seq: _final_seq, If: _final_if,
          While: _final_while, Choice: _final_choice, Pi: _final_pi, Call: _final_call}


def executions(p: Program, s: Situation, lib: Library, limit: int = 100000) -> Iterable[tuple]:
    """The action sequences of every execution by the evaluation semantics (for tests and brute force)."""
    for n, s1 in enumerate(do(p, s, lib)):
        if n >= limit:
            return
        yield s1.actions[len(s.actions):]

