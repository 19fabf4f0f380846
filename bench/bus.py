"""Bus benchmark: publish-then-read round trip of a laser-sized message over RedisBus and InMemoryBus.

The message is a LaserScan (360 float32 ranges + header). Round trip = from the publish call until
a subscriber on its own connection, waiting in a blocking read, holds the decoded message.
Throughput = one publisher and one subscriber process at once, each batching as a real node
does under load (publish_many pipelines, reads take what has arrived). Medians over repeated runs.
Last line: one JSON object.
"""

from __future__ import annotations

import asyncio
import json
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from compose.redis_server import start_redis_server  # noqa: E402
from shared.bus import InMemoryBus, RedisBus  # noqa: E402
from shared.messages import LaserScan, Pose  # noqa: E402

N_RT = 3000
N_TP = 20000
REPEATS = 5


def scan(i: int) -> LaserScan:
    return LaserScan(t=float(i), seq=i, source="bench", ranges=np.full(360, 3.5, dtype=np.float32),
                     angle_min=-1.562, angle_increment=0.01745, range_min=0.05, range_max=10.0,
                     odom=Pose(x=1.0, y=2.0, theta=0.3))


async def roundtrips(pub, sub, n: int) -> list[float]:
    """Latency from the publish call until a subscriber, waiting in a blocking read, holds the message."""
    msg = scan(0)
    since = await sub.last_id("laser.scan")
    out: list[float] = []
    go = asyncio.Event()
    sent_at = 0.0

    async def subscriber():
        nonlocal since
        while len(out) < n:
            envs = await sub.read({"laser.scan": since}, count=10, block=1.0)
            if envs:
                out.append((time.perf_counter() - sent_at) * 1e6)
                assert envs[-1].msg.seq == len(out) - 1
                since = envs[-1].id
                go.set()

    task = asyncio.create_task(subscriber())
    await asyncio.sleep(0.01)
    for i in range(n):
        msg.seq = i
        go.clear()
        sent_at = time.perf_counter()
        await pub.publish("laser.scan", msg)
        await go.wait()
    await task
    return out


def _subscriber_process(url: str, n: int, ready, result) -> None:
    """A subscriber in its own process (as a real node is): reads n messages, reports when the last came."""

    async def run():
        sub = RedisBus(url)
        since = "0-0"
        got = 0
        ready.set()
        while got < n:
            envs = await sub.read({"bench.tp": since}, count=1000, block=2.0)
            if envs:
                since = envs[-1].id
                got += sum(1 for e in envs if e.ok)
        result.put(time.time())
        await sub.close()

    asyncio.run(run())


async def throughput(url: str, n: int) -> float:
    """One publisher (pipelining 100 at a time) and one subscriber process: messages per second end to end."""
    import multiprocessing as mp

    pub = RedisBus(url, maxlen=n + 10)
    await pub.delete("bench.tp")
    ctx = mp.get_context("spawn")
    ready, result = ctx.Event(), ctx.Queue()
    proc = ctx.Process(target=_subscriber_process, args=(url, n, ready, result))
    proc.start()
    ready.wait(30)
    await asyncio.sleep(0.2)
    msgs = [scan(i) for i in range(100)]
    t0 = time.time()
    for k in range(0, n, 100):
        await pub.publish_many("bench.tp", msgs[: min(100, n - k)])
    t_last = result.get(timeout=60)
    proc.join(10)
    await pub.delete("bench.tp")
    await pub.close()
    return n / (t_last - t0)


async def main() -> dict:
    server = start_redis_server(Path("/tmp") / f"rhino-bench-redis-{int(time.time())}")
    url = f"{server.url}/0"
    try:
        rb, rsub = RedisBus(url, maxlen=1000), RedisBus(url)
        mb = InMemoryBus(maxlen=1000)
        await roundtrips(rb, rsub, 300)   # warm up connections and code paths
        await roundtrips(mb, mb, 300)
        p50s, p99s, mem50 = [], [], []
        for r in range(REPEATS):
            lat = await roundtrips(rb, rsub, N_RT)
            p50s.append(float(np.percentile(lat, 50)))
            p99s.append(float(np.percentile(lat, 99)))
            mem50.append(float(np.percentile(await roundtrips(mb, mb, N_RT), 50)))
            print(f"run {r + 1}/{REPEATS}: redis p50 {p50s[-1]:.0f} us p99 {p99s[-1]:.0f} us, "
                  f"in-memory p50 {mem50[-1]:.0f} us", file=sys.stderr)
        tps = []
        for r in range(REPEATS):
            tps.append(await throughput(url, N_TP))
            print(f"throughput run {r + 1}/{REPEATS}: {tps[-1]:.0f} msgs/s", file=sys.stderr)
        await rb.close()
        await rsub.close()
    finally:
        server.stop()
    return {"bus_roundtrip_us_p50": round(statistics.median(p50s), 1),
            "bus_roundtrip_us_p99": round(statistics.median(p99s), 1),
            "bus_msgs_per_s": round(statistics.median(tps)),
            "inmemory_roundtrip_us_p50": round(statistics.median(mem50), 1)}


if __name__ == "__main__":
    try:  # the services run on uvloop under uvicorn; measure the same event loop
        import uvloop

        result = uvloop.run(main())
    except ImportError:
        result = asyncio.run(main())
    print(json.dumps(result))
