"""The text syntax of GOLOG programs (§4.3, Table 4), close to the paper's, and its parser.

    # a comment, to the end of the line
    proc name(param, ...)        program        endProc

    program  :=  seq { "|" seq }                      nondeterministic choice of action (δ1 | δ2)
    seq      :=  stmt { ";" stmt }                    sequence
    stmt     :=  action-or-call                       drive(loc), goto(e), explain(e)
              |  "?" "(" formula ")"                  test
              |  "if" formula "then" program ["else" program] "endIf"
              |  "while" formula "do" program "endWhile"
              |  "(" "pi" VAR ")" seq                 choice of argument: scopes over the rest of the sequence
              |  "[" program "]"                      grouping
              |  "nil"                                the empty program
    formula  :=  conj { "or" conj } ;   conj := neg { "and" neg }
    neg      :=  "not" neg  |  "(" "some" VAR ")" formula  |  "(" formula ")"  |  "true"  |  "false"
              |  NAME "(" terms ")"                   a fluent or derived predicate: request(e)
              |  term ("=" | "!=") term
    term     :=  NAME | NUMBER | "string"             a NAME bound by proc, pi or some is a variable,
                                                      any other NAME a constant (home, ...)

The paper's ∃ is `(some x)`, π is `(pi x)`, ∧ `and`, ≠ `!=`. Errors name the file and the line.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from services.tasks.golog import (
    NIL,
    And,
    Atom,
    Call,
    Choice,
    Const,
    Domain,
    Eq,
    Exists,
    If,
    Not,
    Or,
    Pi,
    Prim,
    Proc,
    Seq,
    Test,
    Truth,
    Var,
    While,
)


class GologSyntaxError(ValueError):
    """A program text that does not parse: `file:line: reason`."""

    code = "golog_syntax"

    def __init__(self, file: str, line: int, reason: str) -> None:
        super().__init__(f"{file}:{line}: {reason}")
        self.file, self.line, self.reason = file, line, reason


@dataclass(frozen=True)
class Token:
    kind: str        # name, number, string, op, end
    text: str
    line: int


_TOKEN = re.compile(r"""(?P<comment>\#[^\n]*)|(?P<number>-?\d+(?:\.\d+)?)|(?P<name>[A-Za-z_][A-Za-z0-9_\-]*)
                        |(?P<string>"[^"\n]*")|(?P<op>!=|[();|?\[\],=])""", re.VERBOSE)
_SPACE = re.compile(r"\s*")
KEYWORDS = {"proc", "endProc", "if", "then", "else", "endIf", "while", "do", "endWhile", "pi", "some", "and",
            "or", "not", "true", "false", "nil"}


def tokenize(text: str, file: str) -> list[Token]:
    out: list[Token] = []
    pos, line = 0, 1
    while True:
        m = _SPACE.match(text, pos)
        line += text.count("\n", pos, m.end())
        pos = m.end()
        if pos >= len(text):
            break
        m = _TOKEN.match(text, pos)
        if m is None:
            raise GologSyntaxError(file, line, f"unexpected character {text[pos]!r}")
        if m.lastgroup != "comment":
            out.append(Token(m.lastgroup, m.group(m.lastgroup), line))
        pos = m.end()
    out.append(Token("end", "end of file", line))
    return out


class Parser:
    def __init__(self, text: str, file: str, domain: Domain | None = None,
                 known_procs: dict[str, int] | None = None) -> None:
        self.toks = tokenize(text, file)
        self.i = 0
        self.file = file
        self.domain = domain
        self.calls: list[tuple[str, int, int]] = []      # (name, arity, line) checked once all procs are known
        self.known = dict(known_procs or {})

    # --- tokens ------------------------------------------------------------------------------
    @property
    def tok(self) -> Token:
        return self.toks[self.i]

    def fail(self, reason: str, tok: Token | None = None):
        t = tok or self.tok
        raise GologSyntaxError(self.file, t.line, reason)

    def take(self, text: str | None = None, kind: str | None = None) -> Token:
        t = self.tok
        if (text is not None and t.text != text) or (kind is not None and t.kind != kind) or (
                kind == "name" and t.text in KEYWORDS):
            want = repr(text) if text is not None else ("a name" if kind == "name" else kind)
            self.fail(f"expected {want}, got {t.text!r}")
        self.i += 1
        return t

    def at(self, *texts: str) -> bool:
        return self.tok.text in texts and self.tok.kind in ("op", "name")

    def peek(self, k: int) -> Token:
        return self.toks[min(self.i + k, len(self.toks) - 1)]

    # --- procedures ----------------------------------------------------------------------------
    def procs(self) -> dict[str, Proc]:
        out: dict[str, Proc] = {}
        while self.tok.kind != "end":
            p = self.proc()
            if p.name in out:
                self.fail(f"procedure {p.name} defined twice (first on line {out[p.name].line})")
            out[p.name] = p
            self.known[p.name] = len(p.params)
        for name, arity, line in self.calls:
            self._check_call(name, arity, line)
        return out

    def proc(self) -> Proc:
        start = self.take("proc")
        name = self.take(kind="name").text
        params: list[str] = []
        if self.at("(") and self.peek(1).text != "pi":
            self.take("(")
            while not self.at(")"):
                params.append(self.take(kind="name").text)
                if not self.at(")"):
                    self.take(",")
            self.take(")")
        body = self.program(set(params))
        if self.tok.text != "endProc":
            self.fail(f"expected ';', '|' or 'endProc' to end procedure {name}, got {self.tok.text!r}")
        self.take("endProc")
        return Proc(name, tuple(params), body, start.line)

    def _check_call(self, name: str, arity: int, line: int) -> None:
        if self.domain is not None and name in self.domain.actions:
            want = len(self.domain.actions[name].params)
        elif name in self.known:
            want = self.known[name]
        else:
            known = sorted(set(self.known) | set(self.domain.actions if self.domain else ()))
            raise GologSyntaxError(self.file, line, f"{name}: no such primitive action or procedure "
                                                    f"(known: {', '.join(known)})")
        if want != arity:
            raise GologSyntaxError(self.file, line, f"{name} takes {want} arguments, got {arity}")

    # --- programs ------------------------------------------------------------------------------
    def program(self, scope: set[str]):
        left = self.seq(scope)
        while self.at("|"):
            self.take("|")
            left = Choice(left, self.seq(scope))
        return left

    def seq(self, scope: set[str]):
        if self.at("(") and self.peek(1).text == "pi":
            self.take("(")
            self.take("pi")
            var = self.take(kind="name").text
            self.take(")")
            return Pi(var, self.seq(scope | {var}))
        first = self.stmt(scope)
        if self.at(";"):
            self.take(";")
            return Seq(first, self.seq(scope))
        return first

    def stmt(self, scope: set[str]):
        t = self.tok
        if t.text == "?":
            self.take("?")
            self.take("(")
            f = self.formula(scope)
            self.take(")")
            return Test(f)
        if t.text == "if":
            self.take("if")
            cond = self.formula(scope)
            self.take("then")
            then = self.program(scope)
            orelse = NIL
            if self.at("else"):
                self.take("else")
                orelse = self.program(scope)
            self.take("endIf")
            return If(cond, then, orelse)
        if t.text == "while":
            self.take("while")
            cond = self.formula(scope)
            self.take("do")
            body = self.program(scope)
            self.take("endWhile")
            return While(cond, body)
        if t.text == "[":
            self.take("[")
            p = self.program(scope)
            self.take("]")
            return p
        if t.text == "nil":
            self.take("nil")
            return NIL
        if t.kind == "name" and t.text not in KEYWORDS:
            name = self.take(kind="name").text
            args = self.args(scope) if self.at("(") else ()
            self.calls.append((name, len(args), t.line))
            if self.domain is not None and name in self.domain.actions:
                return Prim(name, args)
            return Call(name, args)
        self.fail(f"expected an action, a procedure call, '?', 'if', 'while', '(pi x)' or '[', got {t.text!r}")

    def args(self, scope: set[str]) -> tuple:
        self.take("(")
        out = []
        while not self.at(")"):
            out.append(self.term(scope))
            if not self.at(")"):
                self.take(",")
        self.take(")")
        return tuple(out)

    def term(self, scope: set[str]):
        t = self.tok
        if t.kind == "number":
            self.i += 1
            return Const(t.text)       # exhibit ids are strings: "1" .. "13"
        if t.kind == "string":
            self.i += 1
            return Const(t.text[1:-1])
        if t.kind == "name" and t.text not in KEYWORDS:
            self.i += 1
            return Var(t.text) if t.text in scope else Const(t.text)
        self.fail(f"expected a term (a name, number or \"string\"), got {t.text!r}")

    # --- formulas ------------------------------------------------------------------------------
    def formula(self, scope: set[str]):
        left = self.conj(scope)
        while self.at("or"):
            self.take("or")
            left = Or(left, self.conj(scope))
        return left

    def conj(self, scope: set[str]):
        left = self.neg(scope)
        while self.at("and"):
            self.take("and")
            left = And(left, self.neg(scope))
        return left

    def neg(self, scope: set[str]):
        t = self.tok
        if t.text == "not":
            self.take("not")
            return Not(self.neg(scope))
        if t.text == "(" and self.peek(1).text == "some":
            self.take("(")
            self.take("some")
            var = self.take(kind="name").text
            self.take(")")
            return Exists(var, self.formula(scope | {var}))     # as far to the right as it goes
        if t.text == "(":
            self.take("(")
            f = self.formula(scope)
            self.take(")")
            return f
        if t.text in ("true", "false"):
            self.i += 1
            return Truth(t.text == "true")
        if t.kind == "name" and t.text not in KEYWORDS and self.peek(1).text == "(" and t.text not in scope:
            name = self.take(kind="name").text
            args = self.args(scope)
            if self.domain is not None and name not in self.domain.fluents and name not in self.domain.predicates:
                self.fail(f"{name}: no such fluent or predicate", t)
            return Atom(name, args)
        left = self.term(scope)
        if not self.at("=", "!="):
            self.fail(f"expected '=' or '!=' after {t.text!r}")
        op = self.take().text
        return Eq(left, self.term(scope), op == "!=")


def parse(text: str, file: str = "<program>", domain: Domain | None = None,
          known_procs: dict[str, int] | None = None) -> dict[str, Proc]:
    """The procedures of a program text; GologSyntaxError (file:line: reason) when it does not parse."""
    return Parser(text, file, domain, known_procs).procs()


def load(paths: list[Path], domain: Domain) -> dict[str, Proc]:
    """The procedures of several program files (each may call the others' procedures)."""
    texts = [(str(p), Path(p).read_text()) for p in paths]
    heads: dict[str, int] = {}
    for file, text in texts:            # first pass: every procedure's name and arity
        toks = tokenize(text, file)
        for k, t in enumerate(toks):
            if t.text == "proc" and k + 1 < len(toks):
                n = 0
                if toks[k + 2].text == "(":
                    j = k + 3
                    while j < len(toks) and toks[j].text != ")":
                        n += toks[j].kind == "name"
                        j += 1
                heads[toks[k + 1].text] = n
    out: dict[str, Proc] = {}
    for file, text in texts:
        for name, proc in parse(text, file, domain, heads).items():
            if name in out:
                raise GologSyntaxError(file, proc.line, f"procedure {name} already defined")
            out[name] = proc
    return out


# --------------------------------------------------------------------------------------------------
# Printing: a remaining program as text (the journal keeps GOLEX's position in the program this way)

def _term_text(t) -> str:
    return t.name if isinstance(t, Var) else '"' + str(t.value) + '"'


def _args_text(args: tuple) -> str:
    return "(" + ", ".join(_term_text(t) for t in args) + ")" if args else ""


def formula_text(f) -> str:
    if isinstance(f, Atom):
        return f.name + _args_text(f.args)
    if isinstance(f, Eq):
        return f"{_term_text(f.left)} {'!=' if f.negated else '='} {_term_text(f.right)}"
    if isinstance(f, Not):
        return f"not ({formula_text(f.arg)})"
    if isinstance(f, And):
        return f"({formula_text(f.left)} and {formula_text(f.right)})"
    if isinstance(f, Or):
        return f"({formula_text(f.left)} or {formula_text(f.right)})"
    if isinstance(f, Exists):
        return f"((some {f.var}) {formula_text(f.body)})"
    return "true" if f.value else "false"


def program_text(p) -> str:
    """The program in the syntax above; `parse_program(program_text(p))` gives p back."""
    if isinstance(p, (Prim, Call)):
        return p.name + _args_text(p.args)
    if isinstance(p, Test):
        return f"?({formula_text(p.cond)})"
    if isinstance(p, Seq):
        return f"[{program_text(p.first)} ; {program_text(p.second)}]"
    if isinstance(p, Choice):
        return f"[{program_text(p.left)} | {program_text(p.right)}]"
    if isinstance(p, If):
        return f"if {formula_text(p.cond)} then {program_text(p.then)} else {program_text(p.orelse)} endIf"
    if isinstance(p, While):
        return f"while {formula_text(p.cond)} do {program_text(p.body)} endWhile"
    if isinstance(p, Pi):
        return f"[(pi {p.var}) {program_text(p.body)}]"
    return "nil"


def parse_program(text: str, domain: Domain, known_procs: dict[str, int]):
    """A program printed by program_text, read back."""
    return parse(f"proc remaining_program {text} endProc", "<journal>", domain, known_procs)[
        "remaining_program"].body
