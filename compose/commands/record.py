"""rhino record: the bus as an MCAP file (Foxglove schemas), from a running `rhino up` or a lockstep simulation.

With a deployment running (`rhino up`), it reads that deployment's off-board bus for `--seconds` (or until
Ctrl-C). With `--simulate`, it runs the whole deployment in simulated time (like `rhino simulate`) and
records it: same seed, same recording.
"""

from __future__ import annotations

import argparse
import asyncio
import signal
import sys
import time
from pathlib import Path


async def record_live(url: str, out: Path, seconds: float | None, museum: str) -> dict:
    """Record a running deployment's bus until `seconds` pass or the process is interrupted."""
    from services.recorder.node import RecorderNode, RecorderSettings
    from shared.bus import RedisBus
    from shared.clock import WallClock

    bus = RedisBus(url)
    node = RecorderNode(bus, WallClock(), RecorderSettings(museum=museum, live=False))
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    await node.start()
    node.start_recording(out)
    try:
        await asyncio.wait_for(stop.wait(), timeout=seconds)
    except TimeoutError:
        pass
    info = node.stop_recording() or {}
    await node.stop()
    await bus.close()
    return info


async def record_simulated(out: Path, minutes: float, seed: int, museum: str) -> dict:
    from compose.commands.simulate import simulate

    result = await simulate(museum, minutes, seed, progress=True, mcap=str(out))
    return result.get("recording", {})


def _run(args: argparse.Namespace) -> int:
    from compose.supervisor import read_state

    out = Path(args.out)
    if out.suffix != ".mcap":
        print(f"rhino record: --out: expected a file name ending in .mcap, got {args.out}", file=sys.stderr)
        return 2
    if args.seconds is not None and not args.seconds > 0:
        print(f"rhino record: --seconds: expected a positive number, got {args.seconds}", file=sys.stderr)
        return 2
    t0 = time.monotonic()
    if args.simulate:
        info = asyncio.run(record_simulated(out, args.minutes, args.seed, args.museum))
    else:
        state = read_state()
        if not state or not state.get("running", True) or not state.get("redis", {}).get("offboard"):
            print("rhino record: no deployment is running (start one with `rhino up`, or use --simulate)",
                  file=sys.stderr)
            return 2
        print(f"recording {state['redis']['offboard']} to {out} (Ctrl-C stops)", file=sys.stderr)
        info = asyncio.run(record_live(state["redis"]["offboard"], out, args.seconds, args.museum))
    size = out.stat().st_size if out.exists() else 0
    print(f"wrote {out}: {info.get('messages', 0)} messages on {len(info.get('channels', []))} channels, "
          f"{size / 1e6:.2f} MB in {time.monotonic() - t0:.1f} s", file=sys.stderr)
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("record", help="record the bus as an MCAP file (open it in Foxglove or Lichtblick)")
    p.add_argument("--out", required=True, help="the .mcap file to write")
    p.add_argument("--seconds", type=float, default=None, help="stop after this long (default: Ctrl-C)")
    p.add_argument("--simulate", action="store_true", help="record a lockstep simulation instead of `rhino up`")
    p.add_argument("--minutes", type=float, default=1.0, help="with --simulate: simulated minutes")
    p.add_argument("--seed", type=int, default=0, help="with --simulate: random seed")
    p.add_argument("--museum", default="bonn", help="museum name or file (for the scene drawn in the recording)")
    p.set_defaults(func=_run)
