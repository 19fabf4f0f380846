"""Recording benchmark (robotics-ecosystem issue): what MCAP recording and the live Foxglove bridge cost.

(a) Recording overhead: the whole deployment (every node of compose/museum.toml) in lockstep, the robot
    sent across the museum, run for --seconds simulated seconds without the recorder (the baseline) and
    with it writing an MCAP file; wall times alternate between the two, median of --repeats each, and the
    ratio is record_slowdown_ratio. If the simulator renders camera images (hw.camera.request exists), an
    on-board and a scene image are asked for every 15 s, the web's default refresh (§5.2).
(b) File size per simulated hour, from the recordings of (a) (zstd chunks); the uncompressed size of one
    run is reported beside it on stderr.
(c) Live-bridge latency for one subscriber: the deployment paced to real time with the bridge serving a
    spec-written WebSocket client subscribed to the scan; delay from the recorder's log call to the
    client's receipt of the same message (matched by log time), p99.
Last line of stdout: one JSON object with exactly the issue's keys; the details go to stderr.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from compose.lockstep import Lockstep  # noqa: E402
from services.recorder.node import RecorderNode, RecorderSettings  # noqa: E402
from shared.messages import TOPICS, PlanGoal, Pose  # noqa: E402
from shared.museum import load_default_museum  # noqa: E402
from tests.integration.foxglove_ws_client import LiveClient  # noqa: E402

SEED = 1999
WEB_REFRESH_S = 15.0


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


async def _deployment(seed: int) -> Lockstep:
    ls = Lockstep.from_deployment(overrides={"seed": seed})
    await ls.start()
    far = load_default_museum().exhibit("12").approach
    await ls.bus.publish("plan.goal", PlanGoal(t=ls.clock.now(), goals=[Pose(x=far[0], y=far[1], theta=far[2])],
                                               label="bench", source="bench"))
    return ls


async def _ask_for_images(ls: Lockstep, n: int) -> None:
    if "hw.camera.request" not in TOPICS:
        return
    schema = TOPICS["hw.camera.request"]
    for cam in ("onboard", "scene"):
        fields = {"t": ls.clock.now(), "camera": cam, "source": "bench"}
        if "id" in schema.model_fields:
            fields["id"] = f"bench-{n}-{cam}"
        await ls.bus.publish("hw.camera.request", schema(**fields))


async def run_once(seconds: float, seed: int, out: Path | None, compressed: bool = True) -> tuple[float, int]:
    """Wall time of `seconds` simulated seconds, and the recording's size in bytes (0 without one)."""
    ls = await _deployment(seed)
    rec = None
    if out is not None:
        rec = RecorderNode(ls.bus, ls.clock, RecorderSettings(live=False,
                                                              compression="zstd" if compressed else "none"))
        ls.nodes.append(rec)
        await rec.start_lockstep()
        rec.start_recording(out)
    t0 = time.perf_counter()
    n = 0
    while ls.clock.now() < seconds:
        if ls.clock.now() >= n * WEB_REFRESH_S:
            await _ask_for_images(ls, n)
            n += 1
        await ls.run_for(min(1.0, seconds - ls.clock.now()))
    wall = time.perf_counter() - t0
    size = 0
    if rec is not None:
        rec.stop_recording()
        size = out.stat().st_size
    await ls.stop()
    return wall, size


async def bridge_latency(seconds: float, seed: int) -> list[float]:
    """Per scan, ms from the recorder's log call to the spec client's receipt, at real-time pace."""
    ls = await _deployment(seed)
    rec = RecorderNode(ls.bus, ls.clock, RecorderSettings(live=True, live_port=0))
    ls.nodes.append(rec)
    await rec.start_lockstep()
    sent: dict[int, float] = {}
    live = rec.live
    orig_log = live.log

    def timed_log(topic, msg, t, metadata=None):
        orig_log(topic, msg, t, metadata)
        if topic == "/laser/scan":
            sent[int(round(t * 1e9))] = time.perf_counter()

    live.log = timed_log
    client = LiveClient(f"ws://127.0.0.1:{rec.server.port}", "/laser/scan").start()
    if not client.subscribed.wait(10):
        raise RuntimeError(f"the bridge client did not subscribe: {client.error}")
    while "/laser/scan" not in live.subscribed:
        await asyncio.sleep(0.01)
    wall0, sim0 = time.perf_counter(), ls.clock.now()
    while ls.clock.now() - sim0 < seconds:
        await ls.run_for(0.05)
        ahead = (ls.clock.now() - sim0) - (time.perf_counter() - wall0)
        await asyncio.sleep(max(0.0, ahead))
    await asyncio.sleep(0.5)
    client.stop()
    await ls.stop()
    lat = [(recv - sent[lt]) * 1000.0 for lt, _, recv in client.received if lt in sent]
    log(f"bridge: {len(sent)} scans logged, {len(client.received)} received, {len(lat)} matched")
    return lat


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=120.0, help="simulated seconds per run")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--bridge-seconds", type=float, default=30.0)
    ap.add_argument("--seed", type=int, default=SEED)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="rhino-record-bench-"))
    asyncio.run(run_once(5.0, args.seed, None))             # numba caches and imports warmed up
    base, rec, sizes = [], [], []
    for i in range(args.repeats):
        w, _ = asyncio.run(run_once(args.seconds, args.seed, None))
        base.append(w)
        w, size = asyncio.run(run_once(args.seconds, args.seed, tmp / f"run{i}.mcap"))
        rec.append(w)
        sizes.append(size)
        log(f"repeat {i}: without {base[-1]:.2f} s, with recorder {rec[-1]:.2f} s, {size / 1e6:.2f} MB")
    _, raw = asyncio.run(run_once(args.seconds, args.seed, tmp / "raw.mcap", compressed=False))
    ratio = statistics.median(rec) / statistics.median(base)
    mb_h = statistics.median(sizes) / args.seconds * 3600.0 / 1e6
    log(f"uncompressed: {raw / args.seconds * 3600 / 1e6:.1f} MB per hour; zstd: {mb_h:.1f} MB per hour; "
        f"images {'on' if 'hw.camera.request' in TOPICS else 'absent (no camera topic)'}")
    lat = asyncio.run(bridge_latency(args.bridge_seconds, args.seed))
    p50, p99 = (float(np.percentile(lat, q)) for q in (50, 99)) if lat else (float("nan"),) * 2
    log(f"bridge latency p50 {p50:.2f} ms, p99 {p99:.2f} ms over {len(lat)} scans")
    print(json.dumps({"record_slowdown_ratio": round(ratio, 4), "mcap_mb_per_hour": round(mb_h, 2),
                      "bridge_latency_ms_p99": round(p99, 3)}))


if __name__ == "__main__":
    main()
