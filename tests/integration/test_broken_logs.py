"""Logs as they come (issue 16): stamps all equal, scans a metre apart, relations that match nothing, beam
conventions and misspelled PARAMs, a laser mounted off the robot's centre; through the rhino commands."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from compose.cli import main
from services.localize.realmap import _mounted, stamps_broken
from shared.logs import LogWriter, ScanRecord, read_records
from shared.relations import read_track

DATA = Path(__file__).resolve().parents[1] / "data" / "real"
INTEL_OFFSET = 976052857.337284


@pytest.fixture(scope="module")
def intel(tmp_path_factory):
    """The Intel excerpt's map, its raw scans, and the corrected poses (absolute stamps)."""
    d = tmp_path_factory.mktemp("intel")
    yaml = d / "intel.yaml"
    assert main(["map-log", str(DATA / "intel-corrected-60.log.gz"), "--resolution", "0.05", "--out", str(yaml)]) == 0
    raw = [r for r in read_records(DATA / "intel-orig-120.bag")[0] if isinstance(r, ScanRecord)]
    corrected = [r for r in read_records(DATA / "intel-corrected-60.log.gz")[0] if isinstance(r, ScanRecord)]
    t0 = corrected[0].t + INTEL_OFFSET
    k0 = int(np.argmin([abs(s.t - t0) for s in raw]))
    truth = {round(s.t + INTEL_OFFSET, 2): s.odom for s in corrected}
    return yaml, raw[k0:], corrected[0].odom, truth, d


def _write(path: Path, scans: list[ScanRecord], stamp=None) -> Path:
    with LogWriter(path) as w:
        w.header("test log")
        w.laser_params(scans[0].angles, scans[0].range_max)
        for k, s in enumerate(scans):
            w.write(dataclasses.replace(s, t=stamp(k, s) if stamp else s.t))
    return path


def _errors(track: Path, scans: list[ScanRecord], truth: dict) -> list[float]:
    _, poses = read_track(track)
    out = []
    for s, p in zip(scans, poses, strict=True):
        c = truth.get(round(s.t, 2))
        if c is not None:
            out.append(math.hypot(p[0] - c[0], p[1] - c[1]))
    return out


def _localize(intel, log: Path, out: Path, capsys) -> tuple[int, str]:
    yaml, _, start, _, d = intel
    capsys.readouterr()
    rc = main(["localize-log", str(log), "--map", str(yaml), "--out", str(out), "--start",
               ",".join(f"{v:.6f}" for v in start), "--cache-dir", str(d / "cache"), "--quiet"])
    return rc, capsys.readouterr().err


def test_stamps_all_zero_warn_and_fall_back_to_record_order(intel, tmp_path, capsys):
    _, scans, _, truth, _ = intel
    log = _write(tmp_path / "zero.log", scans, stamp=lambda k, s: 0.0)
    assert stamps_broken(np.zeros(5)) and not stamps_broken(np.arange(5.0))
    rc, err = _localize(intel, log, tmp_path / "zero.track", capsys)
    assert rc == 0 and "scan stamps are 0" in err and "record order" in err
    # tracked as well as with its stamps: the scans' own order carries the odometry
    errs = _errors(tmp_path / "zero.track", scans, truth)
    assert len(errs) >= 5 and max(errs) < 0.15


def test_score_relations_json_is_valid_when_nothing_matches(tmp_path, capsys):
    track = tmp_path / "t.track"
    track.write_text("0.0 0 0 0\n1.0 1 0 0\n")
    rel = tmp_path / "r.relations"
    rel.write_text("50.0 51.0 1 0 0 0 0 0\n")
    capsys.readouterr()
    assert main(["score-relations", str(track), str(rel), "--json"]) == 1
    out = capsys.readouterr().out
    assert "NaN" not in out
    s = json.loads(out)
    assert s["relations"] == 0 and s["trans_abs_m"] == [None, None]


def test_map_log_takes_the_beam_convention_and_a_misspelled_param_warns(intel, tmp_path, capsys):
    _, scans, _, _, _ = intel
    log = tmp_path / "plain.log"
    with LogWriter(log) as w:
        w.param("laser_front_laser_fvo", 180)                  # misspelled: ignored, but said
        w.param("laser_front_laser_dev", "/dev/ttyS0")          # a real CARMEN parameter: no warning
        for s in scans[:30]:
            w.write(s)
    records, problems = read_records(log)
    assert [p.line for p in problems] == [1] and "laser_front_laser_fov" in problems[0].message
    spread = [r for r in records if isinstance(r, ScanRecord)][0].angles
    step = [r for r in read_records(log, beam_angles="step")[0] if isinstance(r, ScanRecord)][0].angles
    n = len(spread)
    assert spread[-1] == pytest.approx(math.pi / 2)
    assert step[1] - step[0] == pytest.approx(math.radians(180 / (n - n % 2)))
    for conv in ("spread", "step"):
        assert main(["map-log", str(log), "--beam-angles", conv, "--out", str(tmp_path / f"{conv}.yaml")]) == 0


def test_the_laser_mounting_comes_from_the_log(tmp_path):
    log = tmp_path / "mounted.log"
    scan = ScanRecord("laser", 1.0, np.ones(181, dtype=np.float32), np.radians(np.arange(-90.0, 90.5, 1.0)), 20.0,
                      (1.0, 2.0, math.pi / 2))
    with LogWriter(log) as w:
        w.laser_params(scan.angles, 20.0)
        w.param("robot_frontlaser_offset", 0.3)
        w.param("robot_frontlaser_side_offset", -0.1)
        w.write(scan)
    rec = [r for r in read_records(log)[0] if isinstance(r, ScanRecord)][0]
    assert rec.laser == pytest.approx((0.3, -0.1, 0.0))
    # the localizer tracks the laser's position; the robot's comes back out
    at = _mounted(rec.odom, rec.laser, 1.0)
    assert at == pytest.approx((1.1, 2.3, math.pi / 2))
    assert _mounted(at, rec.laser, -1.0) == pytest.approx(rec.odom)
