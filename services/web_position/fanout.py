"""One live feed for many viewers (§5.2: thousands watched at once): one reader of the bus, one encoded
message, fanned out to every client through a per-client latest slot.

The fast path: the update is encoded once as JSON and once as a WebSocket frame (core.text_frame), and
one loop writes those same bytes straight to every viewer's socket (the connection's asyncio transport,
found under uvicorn's sans-I/O WebSocket protocol with compression off) — no per-client encoding, no
per-client coroutine or task. A viewer whose socket already holds more than `max_buffer` unsent bytes
skips that state (counted as missed: the next one it gets is the newest); its events wait (never
overwritten) until it has room; one that stays full for longer than `drop_after_s` is dropped.

Clients without a reachable transport take the ASGI path: a broadcast hands the one frame to every
client. A client whose connection takes it at once (the usual case: the socket's buffer has room) is
done within the broadcast, without a task of its own. A client whose
send has to wait (a slow link, a full buffer) gets a task that finishes that send; meanwhile its slot keeps
only the newest state (the ones in between are counted as missed) and its event queue keeps the arrivals
(never overwritten); the task sends those when the link frees. A client whose send hangs for longer than
`drop_after_s` is dropped. So a slow client skips to the newest state and never slows the tick or the others.
`NaiveFanout` is the baseline of bench/web.py: it encodes for every client and awaits the sends one after the
other, so the slowest client sets everyone's pace.
"""

from __future__ import annotations

import asyncio
import json
import time
from collections import deque
from collections.abc import Awaitable, Callable, Coroutine
from typing import Any

from services.web_position.core import text_frame

Send = Callable[[str], Awaitable[None]]


class ClientGone(Exception):
    """The client's connection closed while a frame was being sent to it."""


class Client:
    __slots__ = ("send", "slot", "events", "gone", "sending_since", "task", "sent", "missed", "closed", "peer",
                 "transport", "full_since")

    def __init__(self, send: Send, peer: str = "", transport: Any = None) -> None:
        self.send = send
        self.transport = transport                   # the socket's asyncio transport: frames written as bytes
        self.full_since: float | None = None         # fast path: since when its buffer is above max_buffer
        self.slot: str | None = None
        self.events: deque[str] = deque(maxlen=16)
        self.gone = asyncio.Event()
        self.sending_since: float | None = None      # a send is under way (it had to wait)
        self.task: asyncio.Task | None = None
        self.sent = 0
        self.missed = 0
        self.closed = False
        self.peer = peer


class Fanout:
    """Latest-slot fan-out of pre-encoded text frames."""

    name = "latest_slot"
    raw = True                                     # may write pre-built frames straight to the transports

    def __init__(self, drop_after_s: float = 10.0, max_clients: int = 20_000, per_peer: int = 100,
                 max_buffer: int = 256 * 1024) -> None:
        self.clients: set[Client] = set()
        self.max_buffer = max_buffer
        self.cpu_s = 0.0                                 # CPU time spent handing frames to clients
        self.handled = 0                                 # clients handed a frame (or skipped) so far
        self.drop_after_s = drop_after_s
        self.max_clients = max_clients
        self.per_peer = per_peer
        self.peers: dict[str, int] = {}
        self.counts = {"connected": 0, "dropped_slow": 0, "refused_full": 0, "refused_peer": 0, "missed": 0,
                       "sent": 0, "sent_waiting": 0, "broadcasts": 0, "events": 0, "raw_clients": 0}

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
        if client.transport is not None:
            self.counts["raw_clients"] += 1
        return True

    def remove(self, client: Client) -> None:
        client.closed = True
        client.gone.set()
        if client.task is not None and client.task is not asyncio.current_task():
            client.task.cancel()
        if client in self.clients:
            self.clients.discard(client)
            left = self.peers.get(client.peer, 1) - 1
            if left > 0:
                self.peers[client.peer] = left
            else:
                self.peers.pop(client.peer, None)

    def broadcast(self, frame: str, event: bool = False, now: float | None = None) -> list[Client]:
        """Hand one encoded frame to every client (a state, or an event that is never overwritten); returns
        the clients dropped because their send has hung for longer than `drop_after_s`."""
        self.counts["events" if event else "broadcasts"] += 1
        raw = text_frame(frame.encode()) if self.counts["raw_clients"] else b""
        return self._deliver(list(self.clients), frame, raw, event, time.monotonic() if now is None else now)

    async def broadcast_state(self, frame: str, chunk: int = 500) -> list[Client]:
        """A state to every client in slices of `chunk`, the loop getting a turn between slices, so an event
        that arrives meanwhile (read from the bus between two slices) goes out at once instead of waiting
        for thousands of sockets; returns the clients dropped."""
        self.counts["broadcasts"] += 1
        raw = text_frame(frame.encode()) if self.counts["raw_clients"] else b""
        clients = list(self.clients)
        dropped: list[Client] = []
        for i in range(0, len(clients), chunk):
            if i:
                await asyncio.sleep(0)
            part = [c for c in clients[i:i + chunk] if not c.closed]
            dropped += self._deliver(part, frame, raw, False, time.monotonic())
        return dropped

    def _deliver(self, clients: list[Client], frame: str, raw: bytes, event: bool, now: float) -> list[Client]:
        cpu0 = time.thread_time()
        slow: list[Client] = []
        gone: list[Client] = []
        counts = self.counts
        limit, drop_after = self.max_buffer, self.drop_after_s
        written = missed = 0
        for c in clients:
            t = c.transport
            if t is not None:                       # the fast path: the same bytes to every socket
                if t.is_closing():
                    gone.append(c)
                elif t.get_write_buffer_size() > limit:
                    if c.full_since is None:
                        c.full_since = now
                    elif now - c.full_since > drop_after:
                        slow.append(c)
                        continue
                    if event:
                        c.events.append(raw)        # type: ignore[arg-type]
                    else:
                        c.missed += 1
                        missed += 1
                else:
                    c.full_since = None
                    if c.events:
                        t.writelines(list(c.events))
                        written += len(c.events)
                        c.events.clear()
                    t.write(raw)
                    written += 1
            elif c.sending_since is None:
                self._start(c, frame, now)
            elif now - c.sending_since > drop_after:
                slow.append(c)
            elif event:
                c.events.append(frame)
            else:
                if c.slot is not None:
                    c.missed += 1
                    missed += 1
                c.slot = frame
        counts["sent"] += written
        counts["missed"] += missed
        self.cpu_s += time.thread_time() - cpu0          # the fan-out's own CPU time (not the waits for a core)
        self.handled += len(clients)
        for c in gone:
            self.remove(c)
        for c in slow:
            counts["dropped_slow"] += 1
            if c.transport is not None:
                c.transport.abort()                 # a stuck socket: no closing handshake to wait for
            self.remove(c)
        return slow

    def offer(self, c: Client, frame: str) -> None:
        """One frame for one client (the newest state on connecting), by the same rules as a broadcast."""
        if c.transport is not None:
            if not c.transport.is_closing():
                c.transport.write(text_frame(frame.encode()))
                self.counts["sent"] += 1
        elif c.sending_since is None:
            self._start(c, frame, time.monotonic())
        else:
            c.slot = frame

    def _start(self, c: Client, frame: str, now: float) -> None:
        """Run the send as far as it goes now; if it has to wait, a task finishes it."""
        coro = c.send(frame)
        try:
            waiting = coro.send(None)               # type: ignore[union-attr]
        except StopIteration:
            c.sent += 1
            self.counts["sent"] += 1
            return
        except ClientGone:
            self.remove(c)
            return
        c.sending_since = now
        c.task = asyncio.get_running_loop().create_task(self._finish(c, coro, waiting))  # type: ignore[arg-type]

    async def _finish(self, c: Client, coro: Coroutine, waiting: Any) -> None:
        """Drive a send that had to wait to its end, then send what came meanwhile (events first)."""
        try:
            while True:
                try:
                    if waiting is None:             # a bare yield: just give the loop a turn
                        await asyncio.sleep(0)
                    else:
                        await asyncio.shield(waiting)
                except asyncio.CancelledError:
                    coro.close()
                    raise
                except Exception:  # noqa: BLE001 - the send sees the same outcome when resumed below
                    pass
                try:
                    waiting = coro.send(None)
                except StopIteration:
                    break
            c.sent += 1
            self.counts["sent"] += 1
            self.counts["sent_waiting"] += 1
            while not c.closed and (c.events or c.slot is not None):
                if c.events:
                    frame = c.events.popleft()
                else:
                    frame, c.slot = c.slot, None
                c.sending_since = time.monotonic()
                await c.send(frame)
                c.sent += 1
                self.counts["sent"] += 1
        except ClientGone:
            self.remove(c)
        finally:
            c.sending_since = None
            c.task = None

    async def run_client(self, client: Client) -> None:
        """Returns when the client is gone (closed, dropped or refused a frame)."""
        await client.gone.wait()


class NaiveFanout(Fanout):
    """The baseline: encode the state for each client and send to them one after the other."""

    name = "naive"
    raw = False

    async def broadcast_state(self, state: dict[str, Any], chunk: int = 0) -> None:  # type: ignore[override]
        for c in list(self.clients):
            try:
                await c.send(json.dumps(state, separators=(",", ":")))
                c.sent += 1
                self.counts["sent"] += 1
            except ClientGone:
                self.remove(c)
