"""A minimal Foxglove WebSocket client written from the protocol's published specification (ws-protocol,
subprotocol foxglove.sdk.v1): serverInfo and advertise arrive as JSON text, a client subscribes with
{"op": "subscribe", ...}, and each message arrives as a binary frame: opcode 0x01, uint32 subscription id,
uint64 log time (ns), payload. Protobuf payloads are decoded from the FileDescriptorSet the advertisement
carries (base64). Deliberately independent of the SDK's own code."""

from __future__ import annotations

import asyncio
import base64
import json
import struct
import threading
import time

import websockets
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01


def _message_class(schema_name: str, schema_b64: str):
    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(schema_b64))
    pool = descriptor_pool.DescriptorPool()
    for fd in fds.file:
        pool.Add(fd)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


class LiveClient:
    """Subscribes to `topic` in a thread of its own; `received` holds (log_time_ns, decoded message, recv time)."""

    def __init__(self, url: str, topic: str) -> None:
        self.url, self.topic = url, topic
        self.received: list[tuple[int, object, float]] = []
        self.advertised: dict[str, dict] = {}
        self.subscribed = threading.Event()
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> LiveClient:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)

    def _run(self) -> None:
        try:
            asyncio.run(self._main())
        except BaseException as e:  # noqa: BLE001 - reported to the test through .error
            self.error = e

    async def _main(self) -> None:
        async with websockets.connect(self.url, subprotocols=[SUBPROTOCOL], max_size=None) as ws:
            cls = None
            while not self._stop.is_set():
                try:
                    frame = await asyncio.wait_for(ws.recv(), timeout=0.2)
                except TimeoutError:
                    continue
                if isinstance(frame, str):
                    msg = json.loads(frame)
                    if msg.get("op") == "advertise":
                        for ch in msg["channels"]:
                            self.advertised[ch["topic"]] = ch
                        ch = self.advertised.get(self.topic)
                        if ch is not None and cls is None:
                            cls = _message_class(ch["schemaName"], ch["schema"])
                            await ws.send(json.dumps({"op": "subscribe",
                                                      "subscriptions": [{"id": 1, "channelId": ch["id"]}]}))
                            self.subscribed.set()
                    continue
                if frame[0] == MESSAGE_DATA and cls is not None:
                    sub, log_time = struct.unpack_from("<IQ", frame, 1)
                    if sub == 1:
                        self.received.append((log_time, cls.FromString(frame[13:]), time.perf_counter()))
