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
    for c in fast + [slow]:
        fan.add(c)
    for i in range(10):
        fan.broadcast(f"s{i}")                       # the fast ones are served within the broadcast
        if i == 4:
            fan.broadcast("e", event=True)
    assert all(c.send.frames == [f"s{i}" for i in range(5)] + ["e"] + [f"s{i}" for i in range(5, 10)] for c in fast)
    assert slow_rec.frames == [] and slow.sending_since is not None      # stuck in its first send
    assert fan.counts["sent_waiting"] == 0
    gate.set()
    await asyncio.sleep(0.01)
    # the slow client got its first frame, then the event, then only the newest state: 8 skipped, counted
    assert slow_rec.frames == ["s0", "e", "s9"] and slow.missed == 8 and fan.counts["missed"] == 8
    assert slow.sending_since is None and slow.task is None and fan.counts["sent_waiting"] == 1
    fan.broadcast("s10")
    assert slow_rec.frames[-1] == "s10" and fast[0].send.frames[-1] == "s10"


async def test_hung_client_is_dropped_and_events_are_kept():
    fan = Fanout(drop_after_s=5.0)
    hung = Client(Recorder(asyncio.Event()))
    ok = Client(Recorder())
    for c in (hung, ok):
        fan.add(c)
    fan.broadcast("a", now=0.0)
    fan.broadcast("e1", event=True, now=1.0)
    fan.broadcast("b", now=2.0)
    fan.broadcast("e2", event=True, now=3.0)
    assert ok.send.frames == ["a", "e1", "b", "e2"] and list(hung.events) == ["e1", "e2"] and hung.slot == "b"
    assert fan.broadcast("c", now=4.0) == []
    task = hung.task
    dropped = fan.broadcast("d", now=6.0)
    assert dropped == [hung] and hung.closed and len(fan) == 1 and fan.counts["dropped_slow"] == 1
    await asyncio.sleep(0)
    assert task.cancelled() and hung.gone.is_set() and ok.send.frames[-2:] == ["c", "d"]


async def test_gone_client_is_removed():
    async def gone(frame: str) -> None:
        raise ClientGone("closed")

    async def gone_later(frame: str) -> None:
        await asyncio.sleep(0.01)
        raise ClientGone("closed")

    fan = Fanout()
    c, d = Client(gone), Client(gone_later)
    fan.add(c)
    fan.add(d)
    fan.broadcast("x")
    assert c.closed and c.gone.is_set() and len(fan) == 1
    await asyncio.wait_for(fan.run_client(d), 1.0)
    assert d.closed and len(fan) == 0


def test_full_fanout_and_greedy_peers_are_refused():
    fan = Fanout(max_clients=3, per_peer=2)
    a = [Client(Recorder(), "1.2.3.4") for _ in range(3)]
    assert fan.add(a[0]) and fan.add(a[1]) and not fan.add(a[2])          # two per address
    assert fan.add(Client(Recorder(), "5.6.7.8")) and not fan.add(Client(Recorder(), "9.9.9.9"))
    assert fan.counts["refused_peer"] == 1 and fan.counts["refused_full"] == 1
    fan.remove(a[0])
    fan.remove(a[0])                                                      # twice: counted once
    assert fan.peers == {"1.2.3.4": 1, "5.6.7.8": 1} and fan.add(a[2])
