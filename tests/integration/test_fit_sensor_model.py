"""`rhino record-log` then `rhino fit-sensor-model` (§3.1.2): the EM-style bootstrap from a simulated log
recovers a laser model close to the simulator's, and bad input gets one clear line, not a traceback."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def rhino(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT), OPENBLAS_NUM_THREADS="1")
    return subprocess.run([sys.executable, "-m", "compose.cli", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=600)


def test_record_then_fit_recovers_a_sharp_laser_model(tmp_path):
    rec = rhino("record-log", "--minutes", "0.5", "--visitors", "5", "--seed", "2", "--out", "r.log.gz", "--quiet",
                cwd=tmp_path)
    assert rec.returncode == 0, rec.stderr
    fit = rhino("fit-sensor-model", "r.log.gz", "--out", "m.json", "--iterations", "3", "--quiet", cwd=tmp_path)
    assert fit.returncode == 0, fit.stderr
    m = json.loads((tmp_path / "m.json").read_text())
    assert m["sensor"] == "laser" and m["info"]["fitted"] is True and m["info"]["labelled_scans"] >= 50
    weights = [m["z_hit"], m["z_short"], m["z_rand"], m["z_max"]]
    assert abs(sum(weights) - 1.0) < 1e-6 and min(weights) > 0
    assert m["z_hit"] > 0.7                        # a clean laser: most readings are hits
    assert 0.005 < m["sigma0"] < 0.06              # the simulator's laser noise is a few cm
    # the service loads what the command wrote
    from services.localize.assets import load_model
    assert load_model(tmp_path / "m.json", "laser").sigma0 == m["sigma0"]


def test_bad_input_gets_one_line(tmp_path):
    missing = rhino("fit-sensor-model", "nothing.log", "--out", "m.json", cwd=tmp_path)
    assert missing.returncode == 2 and "Traceback" not in missing.stderr
    assert "nothing.log" in missing.stderr and not (tmp_path / "m.json").exists()
    (tmp_path / "bad.log").write_text("FLASER 3 1.0 oops\nODOM 1 2\n")
    bad = rhino("fit-sensor-model", "bad.log", "--out", "m.json", cwd=tmp_path)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr and not (tmp_path / "m.json").exists()
