"""The supervisor for real: `rhino up` starts every service healthy, a killed service comes back,
`rhino down` (or the supervisor's own death) leaves no process of the project alive."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from compose.deployment import load_deployment

ROOT = Path(__file__).resolve().parents[2]


def rhino(*args: str, env: dict, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "compose.cli", *args], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=timeout)


def status(env: dict) -> dict:
    return json.loads(rhino("status", "--json", env=env).stdout)


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as f:
        return f.read().split(")")[-1].split()[0] != "Z"


def wait(pred, timeout: float, what: str, step: float = 0.1):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        v = pred()
        if v:
            return v
        time.sleep(step)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


@pytest.fixture
def deployment_env(tmp_path):
    env = dict(os.environ)
    env.pop("RHINO_ONBOARD_REDIS", None)
    env.pop("RHINO_OFFBOARD_REDIS", None)
    env["RHINO_VAR_DIR"] = str(tmp_path / "var")
    env["RHINO_SIM_VISITORS"] = "2"
    env["PYTHONPATH"] = str(ROOT)
    return env


def start_up(env: dict, tmp_path: Path, only: str = "") -> tuple[subprocess.Popen, int]:
    offset = random.randint(200, 900) * 10
    out = open(tmp_path / "up.out", "w")
    proc = subprocess.Popen([sys.executable, "-m", "compose.cli", "up", "--port-offset", str(offset)]
                            + (["--only", only] if only else []), cwd=ROOT, env=env, stdout=out,
                            stderr=subprocess.STDOUT)
    return proc, offset


def all_healthy(env: dict, names: list[str]):
    st = status(env)
    if st.get("running") and all(st["services"].get(n, {}).get("health") == "ok" for n in names):
        return st
    return None


def test_up_kill_restart_down(deployment_env, tmp_path):
    env = deployment_env
    names = list(load_deployment().services)
    proc, offset = start_up(env, tmp_path)
    try:
        st = wait(lambda: all_healthy(env, names), 300, "every service healthy")   # a loaded machine
        assert set(st["services"]) == set(names)
        assert st["web"] == f"http://127.0.0.1:{8720 + offset}/"      # web_position (§5.2)
        out = (tmp_path / "up.out").read_text()
        assert "Web page: http://127.0.0.1:" in out
        table = rhino("status", env=env).stdout
        for n in names:
            assert n in table
        redis_pid = st["redis"]["pid"]
        assert redis_pid and alive(redis_pid)
        pids = {n: s["pid"] for n, s in st["services"].items()}

        # kill -9 one service: the supervisor restarts it and it is healthy again
        victim = "base"
        os.kill(pids[victim], signal.SIGKILL)
        t_kill = time.monotonic()

        def back():
            s = status(env)["services"][victim]
            return s if s["restarts"] >= 1 and s["health"] == "ok" and s["pid"] != pids[victim] else None

        wait(back, 30, "the killed service to come back")       # how fast is the benchmark's business
        print(f"restarted and healthy after {time.monotonic() - t_kill:.1f} s")
        assert "restarting base" in (tmp_path / "var" / "log" / "supervisor.log").read_text()
        assert (tmp_path / "var" / "log" / "base.log").exists()
        st = status(env)
        all_pids = [s["pid"] for s in st["services"].values()] + [redis_pid, proc.pid]

        r = rhino("down", env=env)
        assert r.returncode == 0 and "stopped" in r.stdout
        proc.wait(20)
        wait(lambda: not any(alive(p) for p in all_pids), 10, "every process to exit")
        assert status(env)["running"] is False
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_supervisor_killed_leaves_no_orphans(deployment_env, tmp_path):
    env = deployment_env
    names = ["sim", "base", "laser"]        # a few services and Redis: whether they die with it is the question
    proc, _ = start_up(env, tmp_path, only="laser")
    try:
        st = wait(lambda: all_healthy(env, names), 180, "the services healthy")
        assert set(st["services"]) == set(names)
        pids = [s["pid"] for s in st["services"].values()] + [st["redis"]["pid"]]
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
        wait(lambda: not any(alive(p) for p in pids), 15, "children to die with the supervisor")
        r = rhino("down", env=env)        # cleans up the stale state file
        assert r.returncode == 0
        assert status(env)["running"] is False
    finally:
        if proc.poll() is None:
            proc.kill()


def test_already_running_and_bad_setting(deployment_env, tmp_path):
    env = dict(deployment_env)
    assert status(env)["running"] is False
    r = rhino("status", env=env)
    assert r.returncode == 1 and "not running" in r.stdout
    # an invalid setting stops a service at start with one clear line in its log
    env["RHINO_CLOCK_SCALE"] = "-2"
    code = "import services.base.app"
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines()[-1] == ("rhino: invalid setting: RHINO_CLOCK_SCALE: expected greater than 0,"
                                                 " got '-2'")
