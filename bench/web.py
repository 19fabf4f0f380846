"""bench/web.py: the live feed for many viewers (§5.2: thousands watched at once), and the cameras' frame rate.

For N = 100, 1,000 and 5,000 WebSocket clients on loopback, in separate client processes, against a real
web_position (uvicorn) on a real Redis: the delay from a bus message to its receipt by every client (the
tasks.state arrival event, pushed at once: t on the bus -> receipt), p50 and p99, and the share of the feed's
updates missed (gaps in the frames' sequence numbers). The baseline in the same run is the naive fan-out
(the state encoded for each client and sent to one after the other). The cameras' frames per second come
from bench/camera.py's measure_camera_fps() when the camera renderer is there (null otherwise).

Every run is bounded in time and stops by itself. Last line: one JSON object with ws_clients, ws_p50_ms,
ws_p99_ms, ws_missed_ratio (each keyed by N) and camera_fps.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import multiprocessing as mp
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from compose.redis_server import free_port, start_redis_server  # noqa: E402
from compose.supervisor import PUBLIC_WS_ARGS as WS_ARGS  # noqa: E402  (the uvicorn options `rhino up` uses)
from shared.messages import Belief, Pose, ScheduledItem, TasksState  # noqa: E402
from tests.contract.probe import Probe  # noqa: E402

SIZES = (100, 1000, 5000)
BASELINE_SIZES = (100, 1000)
MEASURE_S = 10.0          # seconds of feed measured per run
EVENT_EVERY_S = 0.5       # arrival events published this often during the measurement
CONNECT_S = 150.0         # at most this long to connect every client


def log(*a) -> None:
    print(*a, file=sys.stderr, flush=True)


# --- a client process: many WebSocket connections in one asyncio loop ------------------------------------

def client_proc(url: str, n: int, ready: mp.Queue, go: mp.Event, done: mp.Event, out: mp.Queue) -> None:
    asyncio.run(_clients(url, n, ready, go, done, out))


async def _clients(url: str, n: int, ready, go, done, out) -> None:
    from websockets.asyncio.client import connect

    delays: list[float] = []
    server_part: list[float] = []   # bus -> the server's send (the rest is the network and this client)
    per_client = []          # (first seq, last seq, frames received) during the measurement

    async def one(k: int) -> None:
        ws = None
        for _attempt in range(3):
            async with handshakes:             # a bounded number of handshakes at once: no SYN flood
                try:
                    ws = await connect(url, open_timeout=30, max_size=2**22, ping_interval=None, compression=None,
                                       close_timeout=1)
                    break
                except Exception as e:  # noqa: BLE001 - any failure is a try that did not connect
                    errors[type(e).__name__] = errors.get(type(e).__name__, 0) + 1
        if ws is None:
            return
        connected.append(1)
        first = last = None
        got = 0
        try:
            async for raw in ws:
                if not go.is_set():
                    continue
                now = time.time()
                # the frames start {"type":"state","seq":N or {"type":"event","seq":N: read the seq cheaply
                i = raw.index('"seq":') + 6
                seq = int(raw[i:raw.index(",", i)])
                if raw.startswith('{"type":"event"'):
                    ev = json.loads(raw)
                    delays.append(now - ev["bus_t"])
                    server_part.append(ev["t"] - ev["bus_t"])
                first = seq if first is None else first
                last = seq
                got += 1
        except asyncio.CancelledError:
            pass
        except Exception:  # noqa: BLE001 - the server closed the connection (a dropped client)
            pass
        finally:
            per_client.append((first, last, got))
            ws.transport.abort()

    connected: list[int] = []
    errors: dict[str, int] = {}
    handshakes = asyncio.Semaphore(32)
    tasks = [asyncio.create_task(one(k)) for k in range(n)]
    t0 = time.monotonic()
    while len(connected) < n and time.monotonic() - t0 < CONNECT_S and not all(t.done() for t in tasks):
        await asyncio.sleep(0.1)
    if errors:
        log(f"client process: {len(connected)} of {n} connected; failed tries {errors}")
    ready.put(len(connected))
    while not done.is_set():
        await asyncio.sleep(0.1)
    for t in tasks:
        t.cancel()
    await asyncio.gather(*tasks, return_exceptions=True)
    out.put({"delays": delays, "server": server_part, "clients": per_client})


# --- one run --------------------------------------------------------------------------------------------

def run(n: int, fanout: str, redis_url: str, procs: int) -> dict:
    port = free_port()
    env = dict(os.environ, RHINO_ONBOARD_REDIS=redis_url, RHINO_OFFBOARD_REDIS=redis_url, PYTHONPATH=str(ROOT),
               RHINO_WEB_POSITION_FANOUT=fanout, RHINO_WEB_POSITION_MAX_CLIENTS=str(2 * n + 100),
               RHINO_WEB_POSITION_WS_PER_CLIENT=str(2 * n + 100),
               RHINO_LOG_LEVEL="WARNING", RHINO_WEB_POSITION_SPEECH="false")
    env.pop("RHINO_DEMO", None)
    server = subprocess.Popen([sys.executable, "-m", "uvicorn", "services.web_position.app:app", "--host",
                               "127.0.0.1", "--port", str(port), "--log-level", "error", "--backlog", "4096",
                               "--ws-ping-interval", "0", *WS_ARGS], cwd=ROOT, env=env,
                              stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    probe = Probe(redis_url)
    try:
        import httpx

        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            try:
                if httpx.get(f"http://127.0.0.1:{port}/health", timeout=0.5).status_code == 200:
                    break
            except httpx.HTTPError:
                time.sleep(0.2)
        ctx = mp.get_context("spawn")
        ready, out = ctx.Queue(), ctx.Queue()
        go, done = ctx.Event(), ctx.Event()
        shares = [n // procs + (1 if i < n % procs else 0) for i in range(procs)]
        workers = [ctx.Process(target=client_proc, args=(f"ws://127.0.0.1:{port}/ws/live", k, ready, go, done, out),
                               daemon=True) for k in shares if k]
        for w in workers:
            w.start()
        connected = sum(ready.get(timeout=CONNECT_S + 60) for _ in workers)
        time.sleep(1.0)
        go.set()
        t_end = time.monotonic() + MEASURE_S
        events = 0
        k = 0
        while time.monotonic() < t_end:
            k += 1
            probe.publish("localize.belief", Belief(t=time.time(), pose=Pose(x=5 + 0.01 * k, y=3, theta=0),
                                                    mean=Pose(x=5, y=3, theta=0), cov=np.eye(3) * 0.01, entropy=1.0,
                                                    updated_cells=0, hypotheses=np.array([[5.0, 3.0, 0.0, 1.0]]),
                                                    source="bench"))
            if k % int(EVENT_EVERY_S / 0.1) == 0:
                probe.publish("tasks.state", TasksState(t=time.time(), mode="explaining", event="arrived",
                                                        text=f"explaining exhibit {k % 13 + 1}",
                                                        current=ScheduledItem(exhibit=str(k % 13 + 1)),
                                                        source="bench"))
                events += 1
            time.sleep(0.1)
        time.sleep(1.0)
        done.set()
        results = [out.get(timeout=60) for _ in workers]
        for w in workers:
            w.join(10)
            if w.is_alive():
                w.terminate()
    finally:
        probe.close()
        server.terminate()
        try:
            server.wait(10)
        except subprocess.TimeoutExpired:
            server.kill()
    delays = np.array([d for r in results for d in r["delays"]]) * 1000.0
    server_ms = np.array([d for r in results for d in r["server"]]) * 1000.0
    expected = received = 0
    span = [c for r in results for c in r["clients"]]
    top = max((c[1] for c in span if c[1] is not None), default=0)
    low = min((c[0] for c in span if c[0] is not None), default=0)
    for _first, _last, got in span:
        expected += top - low + 1            # every frame of the measurement window, for every client
        received += got
    missed = 1.0 - received / expected if expected else 1.0
    ev_missed = 1.0 - len(delays) / (events * max(1, connected)) if events else 0.0
    return {"n": n, "fanout": fanout, "connected": connected,
            "p50_ms": round(float(np.percentile(delays, 50)), 2) if len(delays) else None,
            "p99_ms": round(float(np.percentile(delays, 99)), 2) if len(delays) else None,
            "missed_ratio": round(max(0.0, missed), 4), "events_missed_ratio": round(max(0.0, ev_missed), 4),
            "server_p50_ms": round(float(np.percentile(server_ms, 50)), 2) if len(server_ms) else None,
            "load": round(os.getloadavg()[0], 1)}


def camera_fps() -> float | None:
    try:
        sys.path.insert(0, str(ROOT / "bench"))
        from camera import measure_camera_fps  # type: ignore[import-not-found]
    except ImportError:
        log("no bench/camera.py (the camera renderer is not on this branch): camera_fps null")
        return None
    return round(float(measure_camera_fps()), 1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default=",".join(map(str, SIZES)))
    ap.add_argument("--baseline-sizes", default=",".join(map(str, BASELINE_SIZES)))
    ap.add_argument("--repeats", type=int, default=1, help="runs per size (medians)")
    ap.add_argument("--procs", type=int, default=4, help="client processes")
    args = ap.parse_args()
    sizes = [int(s) for s in args.sizes.split(",") if s]
    base_sizes = [int(s) for s in args.baseline_sizes.split(",") if s]
    with tempfile.TemporaryDirectory() as tmp:
        server = start_redis_server(Path(tmp))
        try:
            url = f"{server.url}/5"
            rows: dict[str, dict[int, list[dict]]] = {"latest_slot": {}, "naive": {}}
            for fanout, ns in (("latest_slot", sizes), ("naive", base_sizes)):
                for n in ns:
                    for _ in range(args.repeats):
                        r = run(n, fanout, url, min(args.procs, max(1, n // 50)))
                        log(f"  {fanout:<11} N={n:<5} connected {r['connected']:<5} p50 {r['p50_ms']} ms "
                            f"p99 {r['p99_ms']} ms missed {r['missed_ratio']:.4f} "
                            f"(events missed {r['events_missed_ratio']:.4f}; bus->server send p50 "
                            f"{r['server_p50_ms']} ms; load {r['load']})")
                        rows[fanout].setdefault(n, []).append(r)
        finally:
            server.stop()

    def med(fanout: str, key: str) -> dict[str, float | None]:
        out = {}
        for n, rs in rows[fanout].items():
            vals = [r[key] for r in rs if r[key] is not None]
            out[str(n)] = float(np.median(vals)) if vals else None
        return out

    print(json.dumps({"baseline_naive": {"ws_clients": med("naive", "connected"), "ws_p50_ms": med("naive", "p50_ms"),
                                         "ws_p99_ms": med("naive", "p99_ms"),
                                         "ws_missed_ratio": med("naive", "missed_ratio")}}))
    result = {"ws_clients": {k: int(v) if v is not None else None for k, v in med("latest_slot", "connected").items()},
              "ws_p50_ms": med("latest_slot", "p50_ms"), "ws_p99_ms": med("latest_slot", "p99_ms"),
              "ws_missed_ratio": med("latest_slot", "missed_ratio"), "camera_fps": camera_fps()}
    print(json.dumps(result))


if __name__ == "__main__":
    main()
