"""The live feed's fan-out: one frame to every client; a slow client skips to the newest and never slows
the others; a hung client is dropped; events are never overwritten."""

import asyncio

from services.web_position.fanout import Client, ClientGone, Fanout


class Recorder:
    def __init__(self, gate: asyncio.Event | None = None) -> None:
        self.frames: list[str] = []
        self.gate = gate

    async def __call__(self, frame: str) -> None:
        if self.gate is not None:
            await self.gate.wait()
        self.frames.append(frame)


async def test_slow_client_skips_to_the_newest_and_does_not_slow_the_others():
    fan = Fanout(drop_after_s=60)
    fast = [Client(Recorder()) for _ in range(50)]
    gate = asyncio.Event()
    slow_rec = Recorder(gate)
    slow = Client(slow_rec)
    tasks = [asyncio.create_task(fan.run_client(c)) for c in fast + [slow]]
    for c in fast + [slow]:
        fan.add(c)
    for i in range(10):
        fan.broadcast(f"s{i}")
        await asyncio.sleep(0)          # every fast client's sender runs once per frame
        await asyncio.sleep(0)
    assert all(c.send.frames == [f"s{i}" for i in range(10)] for c in fast)
    assert slow_rec.frames == []        # stuck in its first send
    gate.set()
    await asyncio.sleep(0.01)
    # the slow client got its first frame and then only the newest one: 8 skipped, counted
    assert slow_rec.frames == ["s0", "s9"] and slow.missed == 8 and fan.counts["missed"] == 8
    for t in tasks:
        t.cancel()


async def test_hung_client_is_dropped_and_events_are_kept():
    fan = Fanout(drop_after_s=5.0)
    hung = Client(Recorder(asyncio.Event()))
    ok = Client(Recorder())
    for c in (hung, ok):
        fan.add(c)
    tasks = [asyncio.create_task(fan.run_client(c)) for c in (hung, ok)]
    fan.broadcast("a", now=0.0)
    await asyncio.sleep(0)
    fan.broadcast("e1", event=True, now=1.0)
    fan.broadcast("b", now=2.0)
    fan.broadcast("e2", event=True, now=3.0)
    await asyncio.sleep(0.01)
    assert ok.send.frames == ["a", "e1", "e2", "b"]       # events first, never overwritten
    dropped = fan.broadcast("c", now=hung.sending_since + 6.0)
    assert dropped == [hung] and hung.closed and len(fan) == 1 and fan.counts["dropped_slow"] == 1
    for t in tasks:
        t.cancel()


async def test_gone_client_is_removed():
    async def gone(frame: str) -> None:
        raise ClientGone("closed")

    fan = Fanout()
    c = Client(gone)
    fan.add(c)
    task = asyncio.create_task(fan.run_client(c))
    fan.broadcast("x")
    await asyncio.wait_for(task, 1.0)
    assert c.closed and len(fan) == 0


def test_full_fanout_and_greedy_peers_are_refused():
    fan = Fanout(max_clients=3, per_peer=2)
    a = [Client(Recorder(), "1.2.3.4") for _ in range(3)]
    assert fan.add(a[0]) and fan.add(a[1]) and not fan.add(a[2])          # two per address
    assert fan.add(Client(Recorder(), "5.6.7.8")) and not fan.add(Client(Recorder(), "9.9.9.9"))
    assert fan.counts["refused_peer"] == 1 and fan.counts["refused_full"] == 1
    fan.remove(a[0])
    fan.remove(a[0])                                                      # twice: counted once
    assert fan.peers == {"1.2.3.4": 1, "5.6.7.8": 1} and fan.add(a[2])
