"""bench/web.py: the live feed for many viewers (§5.2: thousands watched at once), and the cameras' frame rate.

For N = 100, 1,000 and 5,000 WebSocket clients on loopback, in separate client processes, against a real
web_position (uvicorn) on a real Redis: the delay from a bus message to its receipt by every client (the
tasks.state arrival event, pushed at once: t on the bus -> receipt), p50 and p99, and the share of the feed's
updates missed (gaps in the frames' sequence numbers). The baselines in the same run are the naive fan-out
(the state encoded for each client and sent to one after the other) and the latest-slot fan-out with every send
through ASGI (per-client framing: the server path before the pre-built frames). The cameras' frames per second come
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
ASGI_SIZES = (1000, 5000)
MEASURE_S = 10.0          # seconds of feed measured per run
EVENT_EVERY_S = 0.5       # arrival events published this often during the measurement
CONNECT_S = 150.0         # at most this long to connect every client
LATE_S = 2.0              # a frame not received this long after the measurement ends counts as missed


def log(*a) -> None:
    print(*a, file=sys.stderr, flush=True)


# --- a client process: many WebSocket connections in one asyncio loop ------------------------------------
# Each connection is a bare asyncio Protocol (uvloop when installed): the upgrade handshake, then the server's
# unmasked frames parsed from the byte stream; a frame's seq is read without decoding the JSON, events are
# decoded for their bus stamp. No task or library object per connection, so the clients cost little next to
# the server they measure.

HANDSHAKE = ("GET /ws/live HTTP/1.1\r\nHost: {host}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
             "Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n")


class Viewer(asyncio.Protocol):
    """One live-feed viewer: counts the frames it gets during the measurement and times the events."""

    def __init__(self, host: str, shared: dict) -> None:
        self.host, self.shared = host, shared
        self.buf = bytearray()
        self.open = False
        self.opened = asyncio.get_running_loop().create_future()
        self.seqs: list[int] = []
        self.transport = None

    def connection_made(self, transport) -> None:
        import base64

        self.transport = transport
        key = base64.b64encode(os.urandom(16)).decode()
        transport.write(HANDSHAKE.format(host=self.host, key=key).encode())

    def connection_lost(self, exc) -> None:
        if not self.opened.done():
            self.opened.set_exception(ConnectionError(str(exc) if exc else "closed during the handshake"))

    def data_received(self, data: bytes) -> None:
        now = time.time()
        buf = self.buf
        buf += data
        if not self.open:
            end = buf.find(b"\r\n\r\n")
            if end < 0:
                return
            if not buf.startswith(b"HTTP/1.1 101"):
                self.opened.set_exception(ConnectionError(bytes(buf[:40]).decode(errors="replace")))
                self.transport.abort()
                return
            del buf[:end + 4]
            self.open = True
            self.opened.set_result(True)
        go = self.shared["go"].is_set()
        pos, n = 0, len(buf)
        while n - pos >= 2:
            b1 = buf[pos + 1] & 0x7F
            h = 2
            if b1 == 126:
                if n - pos < 4:
                    break
                b1, h = int.from_bytes(buf[pos + 2:pos + 4], "big"), 4
            elif b1 == 127:
                if n - pos < 10:
                    break
                b1, h = int.from_bytes(buf[pos + 2:pos + 10], "big"), 10
            if n - pos < h + b1:
                break
            if buf[pos] == 0x81:                     # a whole text frame (the server never fragments)
                a = pos + h
                i = buf.find(b'"seq":', a, a + 64) + 6
                seq = int(buf[i:buf.find(b",", i)])
                if go and buf.startswith(b'{"type":"event"', a):
                    ev = json.loads(bytes(buf[a:a + b1]))
                    self.shared["delays"].append(now - ev["bus_t"])
                    self.shared["server"].append(ev["t"] - ev["bus_t"])
                self.seqs.append(seq)
            pos += h + b1
        if pos:
            del buf[:pos]


def client_proc(url: str, n: int, ready: mp.Queue, go: mp.Event, done: mp.Event, out: mp.Queue) -> None:
    try:
        import uvloop
    except ImportError:
        uvloop = None
    if uvloop is not None:
        uvloop.run(_clients(url, n, ready, go, done, out))
    else:
        asyncio.run(_clients(url, n, ready, go, done, out))


async def _clients(url: str, n: int, ready, go, done, out) -> None:
    from urllib.parse import urlparse

    u = urlparse(url)
    loop = asyncio.get_running_loop()
    shared = {"go": go, "delays": [], "server": []}
    viewers: list[Viewer] = []
    errors: dict[str, int] = {}
    handshakes = asyncio.Semaphore(64)        # a bounded number of handshakes at once: no SYN flood

    async def one() -> None:
        for _attempt in range(3):
            async with handshakes:
                try:
                    _, v = await asyncio.wait_for(loop.create_connection(lambda: Viewer(u.netloc, shared), u.hostname,
                                                                         u.port), 30)
                    await asyncio.wait_for(v.opened, 30)
                    viewers.append(v)
                    return
                except (OSError, ConnectionError, TimeoutError) as e:
                    errors[type(e).__name__] = errors.get(type(e).__name__, 0) + 1

    t0 = time.monotonic()
    await asyncio.wait_for(asyncio.gather(*(one() for _ in range(n))), CONNECT_S)
    if errors:
        log(f"client process: {len(viewers)} of {n} connected in {time.monotonic() - t0:.1f} s; failed tries {errors}")
    ready.put(len(viewers))
    while not done.is_set():
        await asyncio.sleep(0.1)
    for v in viewers:
        v.transport.abort()
    out.put({"delays": shared["delays"], "server": shared["server"],
             "clients": [v.seqs for v in viewers]})


# --- one run --------------------------------------------------------------------------------------------

def run(n: int, fanout: str, redis_url: str, procs: int) -> dict:
    port = free_port()
    env = dict(os.environ, RHINO_ONBOARD_REDIS=redis_url, RHINO_OFFBOARD_REDIS=redis_url, PYTHONPATH=str(ROOT),
               RHINO_WEB_POSITION_FANOUT="latest_slot" if fanout == "asgi" else fanout,
               RHINO_WEB_POSITION_RAW_FRAMES=str(fanout != "asgi").lower(),
               RHINO_WEB_POSITION_MAX_CLIENTS=str(2 * n + 100),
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
        seq0 = httpx.get(f"http://127.0.0.1:{port}/status", timeout=10).json()["seq"]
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
        st = httpx.get(f"http://127.0.0.1:{port}/status", timeout=10).json()
        seq1, cpu_us = st["seq"], st.get("fanout_cpu_us_per_client")
        time.sleep(LATE_S)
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
    # missed: of the frames the server sent during the measurement (its seq from just before the start signal to
    # the end), the share a client did not get within LATE_S after the end
    span = [c for r in results for c in r["clients"]]
    lo, hi = seq0 + 1, seq1
    expected = received = 0
    for seqs in span:
        expected += max(0, hi - lo + 1)      # every frame of the window, for every client
        received += len({q for q in seqs if lo <= q <= hi})
    missed = 1.0 - received / expected if expected else 1.0
    ev_missed = 1.0 - len(delays) / (events * max(1, connected)) if events else 0.0
    return {"n": n, "fanout": fanout, "connected": connected,
            "p50_ms": round(float(np.percentile(delays, 50)), 2) if len(delays) else None,
            "p99_ms": round(float(np.percentile(delays, 99)), 2) if len(delays) else None,
            "missed_ratio": round(max(0.0, missed), 4), "events_missed_ratio": round(max(0.0, ev_missed), 4),
            "server_p50_ms": round(float(np.percentile(server_ms, 50)), 2) if len(server_ms) else None,
            "load": round(os.getloadavg()[0], 1), "fanout_cpu_us_per_client": cpu_us}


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
    ap.add_argument("--asgi-sizes", default=",".join(map(str, ASGI_SIZES)),
                    help="the latest-slot fan-out with every send through ASGI (the previous server path)")
    ap.add_argument("--repeats", type=int, default=1, help="runs per size (medians)")
    ap.add_argument("--procs", type=int, default=4, help="client processes")
    args = ap.parse_args()
    sizes = [int(s) for s in args.sizes.split(",") if s]
    base_sizes = [int(s) for s in args.baseline_sizes.split(",") if s]
    asgi_sizes = [int(s) for s in args.asgi_sizes.split(",") if s]
    with tempfile.TemporaryDirectory() as tmp:
        server = start_redis_server(Path(tmp))
        try:
            url = f"{server.url}/5"
            rows: dict[str, dict[int, list[dict]]] = {"latest_slot": {}, "asgi": {}, "naive": {}}
            for fanout, ns in (("latest_slot", sizes), ("asgi", asgi_sizes), ("naive", base_sizes)):
                for n in ns:
                    for _ in range(args.repeats):
                        r = run(n, fanout, url, min(args.procs, max(1, n // 50)))
                        log(f"  {fanout:<11} N={n:<5} connected {r['connected']:<5} p50 {r['p50_ms']} ms "
                            f"p99 {r['p99_ms']} ms missed {r['missed_ratio']:.4f} "
                            f"(events missed {r['events_missed_ratio']:.4f}; bus->server send p50 "
                            f"{r['server_p50_ms']} ms; fan-out CPU {r['fanout_cpu_us_per_client']} us per client; "
                            f"load {r['load']})")
                        rows[fanout].setdefault(n, []).append(r)
        finally:
            server.stop()

    def med(fanout: str, key: str) -> dict[str, float | None]:
        out = {}
        for n, rs in rows[fanout].items():
            vals = [r[key] for r in rs if r[key] is not None]
            out[str(n)] = float(np.median(vals)) if vals else None
        return out

    def figures(fanout: str) -> dict:
        return {"ws_clients": med(fanout, "connected"), "ws_p50_ms": med(fanout, "p50_ms"),
                "ws_p99_ms": med(fanout, "p99_ms"), "ws_missed_ratio": med(fanout, "missed_ratio")}

    print(json.dumps({"baseline_naive": figures("naive"), "latest_slot_through_asgi": figures("asgi"),
                      "load_average": [round(x, 1) for x in os.getloadavg()]}))
    result = {"ws_clients": {k: int(v) if v is not None else None for k, v in med("latest_slot", "connected").items()},
              "ws_p50_ms": med("latest_slot", "p50_ms"), "ws_p99_ms": med("latest_slot", "p99_ms"),
              "ws_missed_ratio": med("latest_slot", "missed_ratio"), "camera_fps": camera_fps()}
    print(json.dumps(result))


if __name__ == "__main__":
    main()
