"""The supervisor's start-up (compose/supervisor.py): a service slow to answer /health is not killed (a loaded
machine, a first numba compile), its dependents start anyway and the monitor marks it healthy once it answers;
one that exits before it is healthy is restarted with backoff. Real child processes (`sleep`, `sh -c exit`)
stand in for the services; only which of them answers /health is decided here."""

from __future__ import annotations

import io
import subprocess
import time

import pytest

from compose import supervisor as supmod
from compose.deployment import Deployment, ServiceSpec


class Harness:
    """A Supervisor of two services, "a" and "b" (b depends on a), whose processes run `cmds[name]` and whose
    /health answers ok while the name is in `answering` and the process lives."""

    def __init__(self, tmp_path, cmds: dict[str, list[str]]) -> None:
        specs = {"a": ServiceSpec("a", "onboard", "none:app", "none:node", 9001),
                 "b": ServiceSpec("b", "onboard", "none:app", "none:node", 9002, depends=("a",))}
        dep = Deployment("test", tmp_path / "test.toml", "b", specs)
        # named Redis servers: the supervisor starts none of its own
        env = {"RHINO_ONBOARD_REDIS": "redis://127.0.0.1:1/0", "RHINO_OFFBOARD_REDIS": "redis://127.0.0.1:1/1"}
        self.out = io.StringIO()
        self.sup = supmod.Supervisor(dep, vdir=tmp_path / "var", env=env, out=self.out)
        self.answering: set[str] = set()
        self.spawned: list[tuple[str, int, float]] = []      # (name, pid, when)
        harness = self

        def spawn(p: supmod.Proc) -> None:
            p.popen = subprocess.Popen(cmds[p.spec.name])
            p.started, p.state, p.healthy_since = time.time(), "starting", None
            harness.spawned.append((p.spec.name, p.popen.pid, time.monotonic()))

        def check_health(p: supmod.Proc, timeout: float = 0.5) -> bool:
            return p.spec.name in harness.answering and p.popen is not None and p.popen.poll() is None

        self.sup.spawn = spawn
        self.sup.check_health = check_health

    def proc(self, name: str) -> supmod.Proc:
        return next(p for p in self.sup.procs if p.spec.name == name)


@pytest.fixture
def short_timeout(monkeypatch):
    monkeypatch.setattr(supmod, "HEALTH_TIMEOUT", 0.5)


def test_a_slow_start_is_waited_for_and_its_dependents_start_anyway(tmp_path, short_timeout):
    h = Harness(tmp_path, {"a": ["sleep", "30"], "b": ["sleep", "30"]})
    h.answering.add("b")                          # a does not answer yet
    try:
        t0 = time.monotonic()
        assert h.sup.up() is False                # not all healthy ...
        a, b = h.proc("a"), h.proc("b")
        assert b.state == "healthy"               # ... but b started once a's wait was over
        assert [n for n, _, _ in h.spawned] == ["a", "b"]
        assert h.spawned[1][2] - t0 >= 0.5
        # a was not killed: the same process, still starting, no failure counted
        assert a.popen.poll() is None and a.state == "starting" and a.failures == 0
        assert "a            not healthy after 0 s; still starting" in h.out.getvalue()
        pid = a.pid
        h.answering.add("a")                      # it answers at last: the monitor marks it healthy
        h.sup.monitor_once()
        assert a.state == "healthy" and a.pid == pid and a.restarts == 0
        assert "a healthy again" in h.out.getvalue()
    finally:
        h.sup.down()
    assert all(p.popen.poll() is not None for p in h.sup.procs)


def test_a_start_that_exits_is_restarted_with_backoff(tmp_path, short_timeout):
    h = Harness(tmp_path, {"a": ["sh", "-c", "exit 3"], "b": ["sleep", "30"]})
    h.answering.add("b")                          # a exits before it could answer
    try:
        assert h.sup.up() is False
        a, b = h.proc("a"), h.proc("b")
        assert a.state == "crashed" and a.failures == 1 and a.restarts == 0
        assert "a            FAILED to become healthy" in h.out.getvalue()
        assert b.state == "healthy"               # its dependent started all the same
        h.sup.monitor_once()                      # within the first backoff: not yet
        assert a.restarts == 0 and [n for n, _, _ in h.spawned] == ["a", "b"]
        time.sleep(supmod.BACKOFF[0] + 0.05)
        h.sup.monitor_once()
        assert a.restarts == 1 and [n for n, _, _ in h.spawned] == ["a", "b", "a"]
        assert "restarting a (restart 1)" in h.out.getvalue()
    finally:
        h.sup.down()
