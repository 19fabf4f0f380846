"""A scaled-clock deployment under `rhino up` (DESIGN §7): every process counts from the supervisor's one
clock epoch, so their clocks agree although they started seconds apart, and the robot drives to a goal
with time running five times faster than the wall clock (the base watchdog and colli's staleness checks
judge ages across processes)."""

from __future__ import annotations

import json
import random
import subprocess
import sys
import time
import urllib.request

from shared.museum import load_default_museum
from tests.integration.test_supervisor import ROOT, all_healthy, deployment_env, rhino, wait  # noqa: F401, F811

SCALE = 3.0
MUSEUM = load_default_museum()
NAV = ["sim", "base", "laser", "localize", "map", "plan", "colli"]     # what driving to a goal needs


def get(url: str) -> dict:
    with urllib.request.urlopen(url, timeout=5) as r:
        return json.loads(r.read())


def post(url: str, body: dict) -> dict:
    req = urllib.request.Request(url, data=json.dumps(body).encode(), headers={"Content-Type": "application/json"},
                                 method="POST")
    with urllib.request.urlopen(req, timeout=10) as r:
        return json.loads(r.read())


def test_a_scaled_clock_deployment_agrees_on_time_and_drives_to_a_goal(deployment_env, tmp_path):  # noqa: F811
    env = dict(deployment_env)
    env["RHINO_CLOCK_SCALE"] = str(SCALE)
    env["RHINO_SIM_VISITORS"] = "0"
    env["RHINO_LOCALIZE_INITIAL_POSE"] = json.dumps(list(MUSEUM.home))
    env["RHINO_LOCALIZE_ANGULAR_RESOLUTION_DEG"] = "10"          # a smaller state grid: a quicker start
    offset = random.randint(200, 900) * 10
    out = open(tmp_path / "up.out", "w")
    proc = subprocess.Popen([sys.executable, "-m", "compose.cli", "up", "--port-offset", str(offset), "--only",
                             "plan,colli"], cwd=ROOT, env=env, stdout=out, stderr=subprocess.STDOUT)
    try:
        # both sides: the router joins their buses, and its clock must agree too
        st = wait(lambda: all_healthy(env, NAV + ["router"]), 300, "the navigation services healthy")
        assert set(st["services"]) == set(NAV) | {"router"}
        urls = {n: s["url"] for n, s in st["services"].items()}
        uptimes = sorted(s["uptime_s"] for s in st["services"].values() if s.get("uptime_s"))
        # each clock's offset from SCALE x wall time: equal for all when they share one epoch
        # (the best of 3 reads each: a reading is uncertain by SCALE x its round trip, and a busy service
        # answers late)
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

        x, y, th = MUSEUM.home
        goal = [x, y + 2.4, th]                                      # 2.4 m north in the lobby
        r = post(f"{urls['plan']}/goal", {"goals": [goal], "tolerance": 0.3, "label": "scaled"})
        assert r["accepted"]
        states: list[str] = []

        def at_rest_at_goal():
            """Arrived (plan), and the simulator's robot stands still within 0.5 m of the goal."""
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
            path, truth = wait(at_rest_at_goal, 90, "the robot at rest at the goal", step=0.5)
        except AssertionError:
            colli = get(f"{urls['colli']}/status")
            pose = get(urls["sim"] + "/truth")["pose"]
            raise AssertionError(f"not at rest at the goal in 90 s: plan states {states}, truth {pose}, "
                                 f"colli {json.dumps(colli)[:1500]}") from None
        assert path["label"] == "scaled"
        assert not [c for c in truth.get("contacts", []) if c.get("what") in ("wall", "exhibit", "glass")]
    finally:
        rhino("down", env=env)
        if proc.poll() is None:
            proc.kill()
            proc.wait()
