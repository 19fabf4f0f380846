"""One short simulated deployment (`rhino deploy`), run twice with the same seed as two processes at once,
shared by tests/integration/test_deploy.py and tests/browser/test_deploy_report.py (session scope: registered
once, in tests/conftest.py; a fixture imported into two test modules would be two fixtures and run twice).

The two runs take minutes of CPU each and need nothing from the tests: tests/conftest.py starts them in the
background as soon as the session has collected a test that uses them, and runs those tests last, so that
the runs go on beside the rest of the suite instead of before it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HOURS = 10 / 60       # 10 simulated minutes (issue 18): visitors, presses, web tours served, the Internet night
SEED = 11
# a battery change of 2 minutes from 4.8 simulated minutes on: the web request of seed 11 at 301 s falls in it,
# the one of 261 s is being served when it begins (the operator's pause keeps it and serves it after)
BATTERY_AT_H, BATTERY_MIN = 0.08, 2.0


RUNS = pytest.StashKey[tuple[Path, list[subprocess.Popen]]]()


def start_runs(out: Path) -> tuple[Path, list[subprocess.Popen]]:
    """Start the two `rhino deploy` runs into `out` (each one's output in run<k>.out)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), OPENBLAS_NUM_THREADS="1")
    procs = []
    for k in range(2):
        cmd = [sys.executable, "-m", "compose.cli", "deploy", "--museum", "bonn", "--hours", str(HOURS),
               "--seed", str(SEED), "--json", str(out / f"run{k}.json"), "--quiet",
               "--battery-at", str(BATTERY_AT_H), "--battery-minutes", str(BATTERY_MIN)]
        if k == 0:
            cmd += ["--report", str(out / "report")]
        with open(out / f"run{k}.out", "wb") as log:       # a file, not a pipe nobody reads while it runs
            procs.append(subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT))
    return out, procs


def stop_runs(procs: list[subprocess.Popen]) -> None:
    """Kill runs still going (the session ended before a test waited for them)."""
    for p in procs:
        if p.poll() is None:
            p.kill()
            p.wait()


@pytest.fixture(scope="session")
def deployed_day(request, tmp_path_factory):
    """Two `rhino deploy` runs of the same seed; the first also writes the HTML report. (results, report dir)."""
    if RUNS not in request.config.stash:               # not started after collection: now (killed at the end)
        request.config.stash[RUNS] = start_runs(tmp_path_factory.mktemp("deploy"))
    out, procs = request.config.stash[RUNS]
    for k, p in enumerate(procs):
        p.wait(timeout=1800)
        assert p.returncode == 0, (out / f"run{k}.out").read_text(errors="replace")[-3000:]
    runs = [json.loads((out / f"run{k}.json").read_text()) for k in range(2)]
    return runs, out / "report"
