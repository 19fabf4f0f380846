"""`rhino up` with two separate redis-server processes, one per side (RHINO_ONBOARD_REDIS and
RHINO_OFFBOARD_REDIS, DESIGN §5): each service is on its own side's bus, and the router carries what
the other side reads across."""

from __future__ import annotations

import random
import subprocess
import sys

import httpx
import redis

from compose.redis_server import start_redis_server
from tests.integration.test_supervisor import (
    ROOT,
    alive,
    deployment_env,  # noqa: F401  (the fixture)
    rhino,
    status,
    wait,
)


def test_up_with_one_redis_server_per_side(deployment_env, tmp_path):  # noqa: F811
    onboard = start_redis_server(tmp_path / "redis-onboard")
    offboard = start_redis_server(tmp_path / "redis-offboard")
    env = dict(deployment_env)
    env["RHINO_ONBOARD_REDIS"] = f"{onboard.url}/0"
    env["RHINO_OFFBOARD_REDIS"] = f"{offboard.url}/0"
    proc = None
    try:
        proc, offset = start_up_only(env, tmp_path, "router,base")
        names = ["sim", "base", "router"]

        def healthy():
            st = status(env)
            ok = st.get("running") and all(st["services"].get(n, {}).get("health") == "ok" for n in names)
            return st if ok else None

        st = wait(healthy, 120, "sim, base and router healthy")
        assert st["redis"]["embedded"] is False and st["redis"]["pid"] is None
        assert st["redis"]["onboard"] == env["RHINO_ONBOARD_REDIS"]
        assert st["redis"]["offboard"] == env["RHINO_OFFBOARD_REDIS"]
        router = httpx.get(f"{st['services']['router']['url']}/status", timeout=5).json()
        assert router["single_bus"] is False
        assert router["sides"]["onboard"]["connected"] and router["sides"]["offboard"]["connected"]
        r_on = redis.Redis.from_url(env["RHINO_ONBOARD_REDIS"])
        r_off = redis.Redis.from_url(env["RHINO_OFFBOARD_REDIS"])

        def crossed():
            return r_off.xlen("odom") > 5 and r_off.xlen("base.state") > 2

        wait(crossed, 30, "odometry and base state to cross to the off-board server")
        assert all(f.get(b"via") == b"1" for _, f in r_off.xrange("odom", count=20))
        assert not any(b"via" in f for _, f in r_on.xrange("odom", count=20))
        assert r_off.xlen("hw.encoders") == 0          # raw hardware topics stay on board
        assert r_on.xlen("hw.encoders") > 0
        r_on.close()
        r_off.close()
        pids = [s["pid"] for s in st["services"].values()]
        assert rhino("down", env=env).returncode == 0
        proc.wait(20)
        wait(lambda: not any(alive(p) for p in pids), 10, "every service to exit")
        # the two servers were not ours to stop
        assert onboard.proc.poll() is None and offboard.proc.poll() is None
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait()
        onboard.stop()
        offboard.stop()


def start_up_only(env: dict, tmp_path, only: str) -> tuple[subprocess.Popen, int]:
    offset = random.randint(200, 900) * 10
    out = open(tmp_path / "up.out", "w")
    proc = subprocess.Popen([sys.executable, "-m", "compose.cli", "up", "--port-offset", str(offset), "--only", only],
                            cwd=ROOT, env=env, stdout=out, stderr=subprocess.STDOUT)
    return proc, offset
