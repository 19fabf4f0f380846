"""One short simulated deployment (`rhino deploy`), run twice with the same seed as two processes at once,
shared by tests/integration/test_deploy.py and tests/browser/test_deploy_report.py (session scope: registered
once, in tests/conftest.py; a fixture imported into two test modules would be two fixtures and run twice)."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HOURS = 10 / 60       # 10 simulated minutes (issue 18): visitors, presses, web tours served, the Internet night
SEED = 11
WARM_HOURS = 0.003    # 11 simulated seconds: every module has called its numba kernels once
# numba kernel files every deployment calls: when one has no cache newer than its source, the cache is cold
STACK_KERNELS = ("services/plan/kernels.py", "services/map/kernels.py", "services/localize/kernels.py",
                 "services/colli/kernels.py", "sim/kernels.py")


def _kernel_cache_is_warm() -> bool:
    """Whether numba's cache (the __pycache__ beside each source, or NUMBA_CACHE_DIR) holds an index newer
    than each of STACK_KERNELS."""
    user_dir = os.environ.get("NUMBA_CACHE_DIR")
    for rel in STACK_KERNELS:
        src = ROOT / rel
        if user_dir:          # numba's UserProvidedCacheLocator: <dir>/<parent>_<sha1 of the source's directory>
            parent = str(src.parent.resolve())
            cache = Path(user_dir) / f"{src.parent.name}_{hashlib.sha1(parent.encode()).hexdigest()}"
        else:
            cache = src.parent / "__pycache__"
        stamp = src.stat().st_mtime
        if not any(f.stat().st_mtime >= stamp for f in cache.glob(f"{src.stem}.*.nbi")):
            return False
    return True


@pytest.fixture(scope="session")
def deployed_day(tmp_path_factory):
    """Two `rhino deploy` runs of the same seed; the first also writes the HTML report. (results, report dir)."""
    out = tmp_path_factory.mktemp("deploy")
    env = dict(os.environ, PYTHONPATH=str(ROOT), OPENBLAS_NUM_THREADS="1")
    if not _kernel_cache_is_warm():
        # a clean clone: one short deployment compiles the kernels into the cache first, so the two runs
        # load them instead of compiling them twice at once (about 70 s of CPU each)
        warm = subprocess.run([sys.executable, "-m", "compose.cli", "deploy", "--museum", "bonn", "--hours",
                               str(WARM_HOURS), "--seed", str(SEED), "--json", str(out / "warm.json"), "--quiet"],
                              cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, timeout=1800)
        assert warm.returncode == 0, warm.stdout.decode()[-3000:]
    procs = []
    for k in range(2):
        cmd = [sys.executable, "-m", "compose.cli", "deploy", "--museum", "bonn", "--hours", str(HOURS),
               "--seed", str(SEED), "--json", str(out / f"run{k}.json"), "--quiet"]
        if k == 0:
            cmd += ["--report", str(out / "report")]
        procs.append(subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT))
    for p in procs:
        text, _ = p.communicate(timeout=1800)
        assert p.returncode == 0, text.decode()[-3000:]
    runs = [json.loads((out / f"run{k}.json").read_text()) for k in range(2)]
    return runs, out / "report"
