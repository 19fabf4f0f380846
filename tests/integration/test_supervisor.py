"""The supervisor for real: `rhino up` starts every service healthy, with time running SCALE times faster than
the wall clock (DESIGN §7): every process counts from the supervisor's one clock epoch, so their clocks agree
although they started seconds apart, and the robot drives to a goal (the base watchdog and colli's staleness
checks judge ages across processes); a killed service comes back; the supervisor killed with kill -9 leaves no
process of the project alive and `rhino down` cleans up after it. One `rhino up` of every service for all of it
(the suite's time; the orderly `rhino down` is tried in test_supervisor_two_buses.py)."""

from __future__ import annotations

import json
import os
import random
import re
import signal
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest

from compose.deployment import load_deployment
from shared.museum import load_default_museum

ROOT = Path(__file__).resolve().parents[2]
SCALE = 2.0          # colli decides every 0.25 s: 125 ms of wall time, within reach of a busy machine
MUSEUM = load_default_museum()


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


def get(url: str, timeout: float = 5.0, patience: float = 60.0) -> dict:
    """GET as JSON; a read that times out is tried again for `patience` s (a service busy for a while, e.g.
    compiling its numba kernels at its first cycles on a cold machine), then the last error is raised."""
    deadline = time.monotonic() + patience
    while True:
        try:
            with urllib.request.urlopen(url, timeout=timeout) as r:
                return json.loads(r.read())
        except (TimeoutError, urllib.error.URLError) as e:
            if isinstance(e, urllib.error.HTTPError) or time.monotonic() > deadline:
                raise
            time.sleep(0.5)


def answering(urls: dict[str, str], within: float = 1.0):
    """Every service answers /health within `within` s (none still busy with its first cycles)."""
    for u in urls.values():
        try:
            with urllib.request.urlopen(f"{u}/health", timeout=within) as r:
                if json.loads(r.read()).get("status") != "ok":
                    return False
        except (TimeoutError, urllib.error.URLError):
            return False
    return True


def post(url: str, body: dict) -> dict:
    req = urllib.request.Request(url, data=json.dumps(body).encode(), headers={"Content-Type": "application/json"},
                                 method="POST")
    with urllib.request.urlopen(req, timeout=10) as r:
        return json.loads(r.read())


def clocks_agree(st: dict) -> None:
    """Each clock's offset from SCALE x wall time: equal for all when they share one epoch (the best of 3 reads
    each: a reading is uncertain by SCALE x its round trip, and a busy service answers late)."""
    urls = {n: s["url"] for n, s in st["services"].items()}
    uptimes = sorted(s["uptime_s"] for s in st["services"].values() if s.get("uptime_s"))
    offsets, rtts = {}, {}
    for n, u in urls.items():
        best = None
        for _ in range(3):
            w0 = time.time()
            t = get(f"{u}/health")["t"]
            w1 = time.time()
            if best is None or w1 - w0 < best[1]:
                best = (t - SCALE * 0.5 * (w0 + w1), w1 - w0)
        offsets[n], rtts[n] = best
    spread = max(offsets.values()) - min(offsets.values())
    assert spread < 0.5 + SCALE * max(rtts.values()), f"clocks disagree by {spread:.2f} s: {offsets} {rtts}"
    assert len(uptimes) > 1 and SCALE * (uptimes[-1] - uptimes[0]) > 1.0      # they did start apart


def colli_keeps_up(colli_url: str, reads: int = 5):
    """colli's last `reads` decisions (0.3 s apart) were made on fresh odometry, laser and pose: the services
    keep up with the scaled clock (clocks that disagreed would make every message stale for good)."""
    for _ in range(reads):
        reason = get(f"{colli_url}/status").get("reason", "")
        if re.match(r"(stale|no) (odometry|laser|pose)", reason):
            return None
        time.sleep(0.3)
    return True


def drives_to_a_goal(urls: dict) -> None:
    """plan's goal 2.4 m north of home in the lobby: plan says arrived, and the simulator's robot stands still
    within 0.5 m of it without having touched a wall, an exhibit or a case."""
    wait(lambda: colli_keeps_up(urls["colli"]), 120, "colli deciding on fresh odometry, laser and pose", step=1.0)
    x, y, th = MUSEUM.home
    goal = [x, y + 2.4, th]
    r = post(f"{urls['plan']}/goal", {"goals": [goal], "tolerance": 0.3, "label": "scaled"})
    assert r["accepted"]
    states: list[str] = []

    def at_rest_at_goal():
        p = get(f"{urls['plan']}/path")
        if not states or states[-1] != p["state"]:
            states.append(p["state"])
        if p["state"] != "arrived":
            return None
        truth = get(f"{urls['sim']}/truth")
        pose = truth["pose"]
        near = abs(pose["x"] - goal[0]) < 0.5 and abs(pose["y"] - goal[1]) < 0.5
        return (p, truth) if near and abs(truth["v"]) < 0.02 else None

    try:
        path, truth = wait(at_rest_at_goal, 120, "the robot at rest at the goal", step=0.5)
    except AssertionError:
        colli = get(f"{urls['colli']}/status")
        pose = get(urls["sim"] + "/truth")["pose"]
        why = {k: colli.get(k) for k in ("reason", "stops", "cycle_ms", "command", "mode")}
        why["cycle"] = colli.get("handlers", {}).get("cycle")
        raise AssertionError(f"not at rest at the goal in 120 s: plan states {states}, truth {pose}, "
                             f"colli {json.dumps(why)[:2000]}") from None
    assert path["label"] == "scaled"
    assert not [c for c in truth.get("contacts", []) if c.get("what") in ("wall", "exhibit", "glass")]


def test_up_scaled_clock_drive_kill_restart_down(deployment_env, tmp_path):
    env = dict(deployment_env)
    env["RHINO_CLOCK_SCALE"] = str(SCALE)
    env["RHINO_SIM_VISITORS"] = "0"
    env["RHINO_DEMO"] = "0"                                        # nobody but this test sends the robot
    env["RHINO_LOCALIZE_INITIAL_POSE"] = json.dumps(list(MUSEUM.home))
    env["RHINO_LOCALIZE_ANGULAR_RESOLUTION_DEG"] = "10"          # a smaller state grid: a quicker start
    # Ages judged across processes with some room: a busy machine delivers a message a few hundred ms late, which
    # the scaled clock doubles; clocks that did not share the epoch would be off by SCALE x their start spread
    # (tens of seconds) and stop the robot all the same.
    env.update({"RHINO_COLLI_ODOM_STALE_S": "1.5", "RHINO_COLLI_LASER_STALE_S": "1.5",
                "RHINO_COLLI_BELIEF_STALE_S": "3", "RHINO_COLLI_PLAN_STALE_S": "4", "RHINO_BASE_WATCHDOG_S": "1.5"})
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

        # one clock for every process (the router's too, which joins the two sides' buses); a drive on it. The
        # clocks are read once every service answers promptly (a read is only as sure as its round trip).
        urls = {n: s["url"] for n, s in st["services"].items()}
        wait(lambda: answering(urls), 180, "every service answering /health within 1 s", step=1.0)
        clocks_agree(st)
        drives_to_a_goal(urls)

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
        children = [s["pid"] for s in st["services"].values()] + [redis_pid]

        # the supervisor killed (kill -9: no orderly stop): its children die with it (PR_SET_PDEATHSIG), Redis
        # too, and `rhino down` cleans up the stale state file (the orderly `rhino down` is
        # test_supervisor_two_buses's)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
        wait(lambda: not any(alive(p) for p in children), 15, "children to die with the supervisor")
        r = rhino("down", env=env)
        assert r.returncode == 0 and "stopped" in r.stdout
        assert status(env)["running"] is False
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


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
