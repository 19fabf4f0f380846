"""One live feed for many viewers (§5.2: thousands watched at once): one reader of the bus, one encoded
message, fanned out to every client through a per-client latest slot.

Each client has a slot holding the newest state not yet sent and a short queue of events (arrivals are
never overwritten); its own sender task sends what is in the slot. A slow client therefore skips to the
newest state (counted as missed) and is dropped when one send takes longer than `drop_after_s`; it never
slows the tick or the other clients. `NaiveFanout` is the baseline of bench/web.py: it encodes for every
client and sends to one after the other, so the slowest client sets everyone's pace.
"""

from __future__ import annotations

import asyncio
import json
import time
from collections import deque
from collections.abc import Awaitable, Callable
from typing import Any

Send = Callable[[str], Awaitable[None]]


class ClientGone(Exception):
    """The client's connection closed while a frame was being sent to it."""


class Client:
    __slots__ = ("send", "slot", "events", "wake", "sending_since", "sent", "missed", "closed", "peer")

    def __init__(self, send: Send, peer: str = "") -> None:
        self.send = send
        self.slot: str | None = None
        self.events: deque[str] = deque(maxlen=16)
        self.wake = asyncio.Event()
        self.sending_since: float | None = None
        self.sent = 0
        self.missed = 0
        self.closed = False
        self.peer = peer


class Fanout:
    """Latest-slot fan-out of pre-encoded text frames."""

    name = "latest_slot"

    def __init__(self, drop_after_s: float = 10.0, max_clients: int = 20_000, per_peer: int = 100) -> None:
        self.clients: set[Client] = set()
        self.drop_after_s = drop_after_s
        self.max_clients = max_clients
        self.per_peer = per_peer
        self.peers: dict[str, int] = {}
        self.counts = {"connected": 0, "dropped_slow": 0, "refused_full": 0, "refused_peer": 0, "missed": 0,
                       "sent": 0, "broadcasts": 0, "events": 0}

    def __len__(self) -> int:
        return len(self.clients)

    def add(self, client: Client) -> bool:
        if len(self.clients) >= self.max_clients:
            self.counts["refused_full"] += 1
            return False
        if self.peers.get(client.peer, 0) >= self.per_peer:
            self.counts["refused_peer"] += 1
            return False
        self.clients.add(client)
        self.peers[client.peer] = self.peers.get(client.peer, 0) + 1
        self.counts["connected"] += 1
        return True

    def remove(self, client: Client) -> None:
        client.closed = True
        client.wake.set()
        if client in self.clients:
            self.clients.discard(client)
            left = self.peers.get(client.peer, 1) - 1
            if left > 0:
                self.peers[client.peer] = left
            else:
                self.peers.pop(client.peer, None)

    def broadcast(self, frame: str, event: bool = False, now: float | None = None) -> list[Client]:
        """Put one encoded frame in every client's slot (or event queue); returns the clients to drop
        because their send has hung for longer than `drop_after_s`."""
        now = time.monotonic() if now is None else now
        slow = []
        self.counts["events" if event else "broadcasts"] += 1
        for c in self.clients:
            if c.sending_since is not None and now - c.sending_since > self.drop_after_s:
                slow.append(c)
                continue
            if event:
                c.events.append(frame)
            else:
                if c.slot is not None:
                    c.missed += 1
                    self.counts["missed"] += 1
                c.slot = frame
            c.wake.set()
        for c in slow:
            self.counts["dropped_slow"] += 1
            self.remove(c)
        return slow

    async def run_client(self, client: Client) -> None:
        """The client's sender: events first, then the newest state; returns when the client is closed."""
        while not client.closed:
            await client.wake.wait()
            client.wake.clear()
            while not client.closed and (client.events or client.slot is not None):
                if client.events:
                    frame = client.events.popleft()
                else:
                    frame, client.slot = client.slot, None
                client.sending_since = time.monotonic()
                try:
                    await client.send(frame)
                except ClientGone:
                    self.remove(client)
                    return
                client.sending_since = None
                client.sent += 1
                self.counts["sent"] += 1


class NaiveFanout(Fanout):
    """The baseline: encode the state for each client and send to them one after the other."""

    name = "naive"

    async def broadcast_state(self, state: dict[str, Any]) -> None:
        for c in list(self.clients):
            try:
                await c.send(json.dumps(state, separators=(",", ":")))
                c.sent += 1
                self.counts["sent"] += 1
            except ClientGone:
                self.remove(c)

    async def run_client(self, client: Client) -> None:
        while not client.closed:
            await client.wake.wait()
            client.wake.clear()
