"""The live feed's fast path: one pre-built WebSocket frame written to every viewer's real socket; a viewer whose
socket is full skips states (the next it gets is the newest) but keeps its events; a stuck one is dropped."""

from __future__ import annotations

import asyncio
import json
import socket

import pytest
from websockets.frames import Frame, Opcode
from websockets.streams import StreamReader

from services.web_position.core import text_frame
from services.web_position.fanout import Client, Fanout


def parse_frames(data: bytes) -> list[Frame]:
    """The frames in `data`, parsed by the websockets library's own frame reader (unmasked: from a server)."""
    reader = StreamReader()
    reader.feed_data(data)
    reader.feed_eof()
    out = []
    while reader.buffer:
        gen = Frame.parse(reader.read_exact, mask=False)
        try:
            next(gen)
            raise AssertionError("a partial frame")
        except StopIteration as e:
            out.append(e.value)
    return out


@pytest.mark.parametrize("n", [0, 125, 126, 65535, 65536, 200_000])
def test_text_frame_is_a_valid_websocket_frame(n):
    payload = json.dumps({"type": "state", "seq": 7, "pad": "é" * (n // 2)})[: max(n, 2)].encode()
    (f,) = parse_frames(text_frame(payload))
    assert f.opcode == Opcode.TEXT and f.fin and f.data == payload and not (f.rsv1 or f.rsv2 or f.rsv3)


async def _pair(rcvbuf: int | None = None):
    """A real loopback connection: the server side's asyncio transport and the client's socket."""
    got: asyncio.Future = asyncio.get_running_loop().create_future()

    async def on_conn(reader, writer):
        got.set_result(writer)

    server = await asyncio.start_server(on_conn, "127.0.0.1", 0)
    port = server.sockets[0].getsockname()[1]
    sock = socket.socket()
    if rcvbuf is not None:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
    sock.setblocking(False)
    await asyncio.get_running_loop().sock_connect(sock, ("127.0.0.1", port))
    writer = await got
    server.close()
    return writer, sock


async def _read_all(sock: socket.socket, settle: float = 0.05) -> bytes:
    loop = asyncio.get_running_loop()
    data = b""
    while True:
        try:
            chunk = await asyncio.wait_for(loop.sock_recv(sock, 1 << 20), settle)
        except TimeoutError:
            return data
        if not chunk:
            return data
        data += chunk


async def test_one_frame_to_every_socket_and_a_full_one_skips_to_the_newest():
    fan = Fanout(drop_after_s=60, max_buffer=1024)
    fast = [await _pair() for _ in range(5)]
    slow_writer, slow_sock = await _pair(rcvbuf=4096)
    slow_writer.transport.set_write_buffer_limits(high=1 << 30)      # the fan-out's own limit decides
    slow_writer.get_extra_info("socket").setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4096)
    clients = [Client(None, "a", w.transport) for w, _ in fast]        # type: ignore[arg-type]
    slow = Client(None, "b", slow_writer.transport)                   # type: ignore[arg-type]
    for c in clients + [slow]:
        assert fan.add(c)
    big = "x" * 100_000                                                 # one state overflows the slow socket
    fan.broadcast(json.dumps({"type": "state", "seq": 1, "pad": big}))
    await asyncio.sleep(0.05)
    assert slow_writer.transport.get_write_buffer_size() > 1024
    fan.broadcast(json.dumps({"type": "state", "seq": 2}))             # skipped by the full one
    fan.broadcast(json.dumps({"type": "event", "seq": 3}), event=True)  # kept for it
    fan.broadcast(json.dumps({"type": "state", "seq": 4}))             # skipped
    assert slow.missed == 2 and fan.counts["missed"] == 2 and len(slow.events) == 1
    for _, sock in fast:
        seqs = [json.loads(f.data)["seq"] for f in parse_frames(await _read_all(sock))]
        assert seqs == [1, 2, 3, 4]
    head = await _read_all(slow_sock)                                   # it reads now: the big one drains
    await asyncio.sleep(0.05)
    head += await _read_all(slow_sock)
    fan.broadcast(json.dumps({"type": "state", "seq": 5}))             # room again: the event, then the newest
    seqs = [json.loads(f.data)["seq"] for f in parse_frames(head + await _read_all(slow_sock))]
    assert seqs == [1, 3, 5] and fan.counts["dropped_slow"] == 0
    for w, s in fast + [(slow_writer, slow_sock)]:
        w.close()
        s.close()


async def test_a_socket_full_for_too_long_is_dropped_and_a_closed_one_removed():
    fan = Fanout(drop_after_s=5.0, max_buffer=1024)
    stuck_writer, stuck_sock = await _pair(rcvbuf=4096)
    stuck_writer.transport.set_write_buffer_limits(high=1 << 30)
    stuck_writer.get_extra_info("socket").setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4096)
    gone_writer, gone_sock = await _pair()
    stuck = Client(None, "a", stuck_writer.transport)                  # type: ignore[arg-type]
    gone = Client(None, "b", gone_writer.transport)                    # type: ignore[arg-type]
    fan.add(stuck)
    fan.add(gone)
    fan.broadcast("x" * 100_000, now=0.0)
    gone_writer.transport.close()
    assert fan.broadcast("a", now=1.0) == [] and gone not in fan.clients and gone.gone.is_set()
    assert fan.broadcast("b", now=4.0) == []                            # full since t=1: not yet
    assert fan.broadcast("c", now=6.5) == [stuck] and stuck.gone.is_set() and len(fan) == 0
    assert fan.counts["dropped_slow"] == 1 and stuck_writer.transport.is_closing()
    for s in (stuck_sock, gone_sock):
        s.close()


async def test_a_state_goes_out_in_slices_and_an_event_meanwhile_goes_out_at_once():
    fan = Fanout(drop_after_s=60)
    pairs = [await _pair() for _ in range(3)]
    for w, _ in pairs:
        fan.add(Client(None, "a", w.transport))                        # type: ignore[arg-type]
    task = asyncio.create_task(fan.broadcast_state(json.dumps({"type": "state", "seq": 1}), chunk=1))
    await asyncio.sleep(0)                                              # the first slice is out
    fan.broadcast(json.dumps({"type": "event", "seq": 2}), event=True)  # an arrival, read meanwhile
    await task
    got = sorted([[json.loads(f.data)["seq"] for f in parse_frames(await _read_all(s))] for _, s in pairs])
    assert got == [[1, 2], [2, 1], [2, 1]] and fan.counts["broadcasts"] == 1 and fan.counts["events"] == 1
    for w, s in pairs:
        w.close()
        s.close()
