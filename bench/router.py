"""router benchmark (paper §2: the radio link between the on-board and the off-board computers).

The whole deployment of compose/museum.toml in lockstep (sim, base, laser, localize, map, plan, colli
and the router between the two buses), every node the real one, lasers, sonars, odometry, beliefs,
beam labels, plans, colli's state and camera images (a web viewer asks pic_server for the on-board and
scene pair every second) flowing. The robot guides from home to exhibit 6 in the Bonn museum. Per run:
  * pose age on board: for each localize.belief that reaches on-board colli, the time from the laser
    scan it was computed from to its arrival on board (scan → link → localize → link → colli), ms;
    also, at each of colli's decisions, the age of the belief colli holds (adds the scan period, stderr);
  * scan age off board: for each laser.scan that reaches localize, the time since it was measured, ms;
  * link utilisation: the share of time the channel was sending, outside outages;
  * recovery: a 30 s outage of the link starting 8 s into the drive; the time from its end until the
    robot truly moves again (simulator truth, speed > 0.05 m/s).
Ages are counted outside outages and from 3 s after one. Lockstep: processing takes no time, so the
ages are the link's (and the scan period's) alone.
Variants: the router's link (priority classes, newest-only state, decimation, frames) and the baseline
of the same link as one FIFO queue, each at 2 Mbit/s and at 256 kbit/s, 20 ms latency. Medians over
REPEATS seeds. Last line of stdout: one JSON object (the router's figures).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from compose.lockstep import Lockstep  # noqa: E402
from shared.messages import Belief, LaserScan, PicViewer, PlanGoal, Pose, Truth  # noqa: E402
from shared.museum import load_default_museum  # noqa: E402
from shared.node import Node, on, periodic  # noqa: E402

MUSEUM = load_default_museum()
LATENCY = 0.02
OUTAGE_AT = 10.0          # s of simulated time (the goal is set at 2 s)
OUTAGE_S = 30.0
AFTER_S = 15.0            # driven after the outage
PLAIN_S = 40.0            # a run without outage
SETTLE_S = 3.0            # ages are not counted this long after an outage
REPEATS = 2


class OnBoard(Node):
    """The bench's eyes on board: truth (speed) and the beliefs as they reach colli."""

    name = "bench_onboard"

    def __init__(self, bus, clock, colli: Node, quiet) -> None:
        super().__init__(bus, clock)
        self.colli = colli
        self.quiet = quiet            # t -> True while ages are not counted
        self.speeds: list[tuple[float, float]] = []
        self.pose_age: list[float] = []
        self.held_age: list[float] = []
        self.truth_hz = 10.0    # sim.truth rate (SimSettings.truth_hz)

    @on("sim.truth")
    def on_truth(self, msg: Truth) -> None:
        self.speeds.append((msg.t, abs(msg.v)))

    @on("localize.belief")
    def on_belief(self, msg: Belief) -> None:
        now = self.clock.now()
        if not self.quiet(now):
            self.pose_age.append(now - msg.t)

    @periodic(0.25)
    def at_decision(self) -> None:
        b = getattr(self.colli, "belief", None)
        now = self.clock.now()
        if b is not None and not self.quiet(now):
            self.held_age.append(now - b.t)


class OffBoard(Node):
    """The bench's eyes off board: the scans as they reach localize."""

    name = "bench_offboard"

    def __init__(self, bus, clock, quiet) -> None:
        super().__init__(bus, clock)
        self.quiet = quiet
        self.scan_age: list[float] = []

    @on("laser.scan")
    def on_scan(self, msg: LaserScan) -> None:
        now = self.clock.now()
        if not self.quiet(now):
            self.scan_age.append(now - msg.t)


async def run(bandwidth: float, priorities: bool, seed: int, outage: bool) -> dict:
    ls = Lockstep.from_deployment(overrides={"museum": "bonn", "seed": seed, "visitors": 0,
                                             "bandwidth_bps": bandwidth, "latency_s": LATENCY,
                                             "priorities": priorities})
    t_end = OUTAGE_AT + OUTAGE_S + AFTER_S if outage else PLAIN_S
    back = OUTAGE_AT + OUTAGE_S

    def quiet(t: float) -> bool:
        return t < 4.0 or (outage and OUTAGE_AT <= t < back + SETTLE_S)

    on_eye = OnBoard(ls.bus_for("onboard"), ls.clock, ls.node("colli"), quiet)
    off_eye = OffBoard(ls.bus_for("offboard"), ls.clock, quiet)
    ls.nodes += [on_eye, off_eye]
    router = ls.node("router")
    await ls.start()
    await ls.run_until(2.0)
    target = MUSEUM.exhibit("6").approach
    await ls.bus_for("offboard").publish("plan.goal", PlanGoal(
        t=ls.clock.now(), goals=[Pose(x=target[0], y=target[1], theta=0.0)], label="6", source="bench"))
    # a web viewer watching the camera pair every second: on-board and scene JPEGs cross the link
    await ls.bus_for("offboard").publish("pic.viewer", PicViewer(t=ls.clock.now(), viewer="bench", period=1.0,
                                                                 source="bench"))
    await ls.settle()
    busy0 = 0.0
    if outage:
        await ls.run_until(OUTAGE_AT)
        busy_before = router.link.busy_s
        router.start_outage(OUTAGE_S)
        await ls.run_until(back)
        busy0 = router.link.busy_s - busy_before
    await ls.run_until(t_end)
    await ls.stop()
    moving = next((t for t, v in on_eye.speeds if t >= back and v > 0.05), math.inf) if outage else math.nan
    up_time = t_end - (OUTAGE_S if outage else 0.0)
    return {"pose_age_ms": np.array(on_eye.pose_age) * 1e3, "held_age_ms": np.array(on_eye.held_age) * 1e3,
            "scan_age_ms": np.array(off_eye.scan_age) * 1e3,
            "utilisation": (router.link.busy_s - busy0) / up_time,
            "recovery_s": moving - back if outage else math.nan,
            "driven_m": sum(v for _, v in on_eye.speeds) / on_eye.truth_hz,
            "image_bytes_per_s": router.link.figs.get(("to_offboard", "hw.camera.frame")) and
            router.link.figs[("to_offboard", "hw.camera.frame")].bytes_delivered / t_end}


def pct(a: np.ndarray, q: float) -> float:
    return float(np.percentile(a, q)) if len(a) else math.inf


def summarise(runs: list[dict]) -> dict:
    med = statistics.median
    return {"pose_age_ms_p50": med(pct(r["pose_age_ms"], 50) for r in runs),
            "pose_age_ms_p99": med(pct(r["pose_age_ms"], 99) for r in runs),
            "held_pose_age_ms_p50": med(pct(r["held_age_ms"], 50) for r in runs),
            "held_pose_age_ms_p99": med(pct(r["held_age_ms"], 99) for r in runs),
            "scan_age_ms_p50": med(pct(r["scan_age_ms"], 50) for r in runs),
            "scan_age_ms_p99": med(pct(r["scan_age_ms"], 99) for r in runs),
            "link_utilisation": med(r["utilisation"] for r in runs),
            "recovery_s": med(r["recovery_s"] for r in runs),
            "beliefs_on_board": med(len(r["pose_age_ms"]) for r in runs),
            "image_bytes_per_s": med(float(r["image_bytes_per_s"] or 0.0) for r in runs),
            "driven_m": med(r["driven_m"] for r in runs)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=REPEATS)
    args = ap.parse_args()
    seeds = [11 + k for k in range(args.repeats)]
    t0 = time.monotonic()
    results: dict[str, dict] = {}
    for name, bw, prio, outage in [("router_2M", 2e6, True, True), ("router_256k", 256e3, True, False),
                                   ("fifo_2M", 2e6, False, True), ("fifo_256k", 256e3, False, False)]:
        runs = [asyncio.run(run(bw, prio, s, outage)) for s in seeds]
        results[name] = summarise(runs)
        print(f"{name}: " + ", ".join(f"{k} {v:.3f}" for k, v in results[name].items()), file=sys.stderr,
              flush=True)
    print(f"took {time.monotonic() - t0:.0f} s wall, seeds {seeds}", file=sys.stderr)
    finite = {n: {k: (round(v, 3) if math.isfinite(v) else None) for k, v in r.items()} for n, r in results.items()}
    print(json.dumps({"variants": finite, "note": "None: not measured (no outage) or never (did not move again)"},
                     indent=1))
    r, k = results["router_2M"], results["router_256k"]
    print(json.dumps({"pose_age_ms_p50": round(r["pose_age_ms_p50"], 1),
                      "pose_age_ms_p99": round(r["pose_age_ms_p99"], 1),
                      "scan_age_ms_p99": round(r["scan_age_ms_p99"], 1),
                      "link_utilisation": round(r["link_utilisation"], 3),
                      "recovery_s_after_outage": round(r["recovery_s"], 2),
                      "pose_age_ms_p99_256k": round(k["pose_age_ms_p99"], 1)}))


if __name__ == "__main__":
    main()
