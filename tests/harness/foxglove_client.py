"""A minimal Foxglove WebSocket client for tests: what the Foxglove app does when it opens a live connection.

It speaks the protocol of foxglove/ws-protocol's ``docs/spec.md`` (JSON ``serverInfo``, ``advertise``,
``subscribe``; binary message data: opcode 0x01, u32 subscription id, u64 log time, payload; time: 0x02, u64),
under the subprotocol ``foxglove.sdk.v1``, the name foxglove-sdk's server accepts for ``foxglove.websocket.v1``.

foxglove-sdk 0.30.3's server sometimes answers a subscription sent right after a channel's advertisement with
the status "Unknown channel ID: N" (a race in the server: the channel is known a moment later); the client then
subscribes to it again, once.
"""

from __future__ import annotations

import base64
import json
import re
import struct
import time
from dataclasses import dataclass, field
from types import SimpleNamespace, TracebackType
from typing import Any

from mcap_protobuf.decoder import DecoderFactory
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
_UNKNOWN = re.compile(r"Unknown channel ID: (\d+)")
_FACTORY = DecoderFactory()


def protobuf_decoder(name: str, descriptor_set: bytes) -> Any:
    """A decoder of protobuf message ``name`` from its serialized FileDescriptorSet (an advertised schema)."""
    schema = SimpleNamespace(id=hash((name, descriptor_set)), name=name, encoding="protobuf", data=descriptor_set)
    decoder = _FACTORY.decoder_for("protobuf", schema)
    assert decoder is not None, name
    return decoder


def decode_message(message: Any) -> Any:
    """A foxglove-sdk message (opaque) as the protobuf message a client decodes from its bytes."""
    schema = type(message).get_schema()
    return protobuf_decoder(schema.name, bytes(schema.data))(message.encode())


@dataclass
class Received:
    """What a client saw."""

    server_info: dict[str, Any] | None = None
    channels: dict[int, dict[str, Any]] = field(default_factory=dict)  # advertised, by channel id
    messages: dict[str, list[tuple[int, bytes]]] = field(default_factory=dict)  # topic -> [(log time ns, payload)]
    times_ns: list[int] = field(default_factory=list)
    closed: bool = False


class FoxgloveClient:
    """Context manager: connected to ``url`` (retrying until ``connect_timeout_s``); subscribes to every
    channel advertised whose topic passes ``want(topic)``."""

    def __init__(self, url: str, want: Any = lambda topic: True, connect_timeout_s: float = 120.0) -> None:
        self.want = want
        self.seen = Received()
        self._subscriptions: dict[int, int] = {}  # subscription id -> channel id
        self._retried: set[int] = set()
        deadline = time.monotonic() + connect_timeout_s
        while True:
            try:
                self.ws: ClientConnection = connect(url, subprotocols=SUBPROTOCOLS, proxy=None, open_timeout=5,
                                                    max_size=None, legacy=True)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.5)

    def run(self, until_s: float, done: Any = lambda seen: False) -> Received:
        """Receive (subscribing as channels appear) until the server closes, ``done(seen)`` or ``until_s`` wall s."""
        deadline = time.monotonic() + until_s
        while time.monotonic() < deadline and not done(self.seen):
            try:
                self._handle(self.ws.recv(timeout=min(1.0, max(0.01, deadline - time.monotonic()))))
            except TimeoutError:
                continue
            except ConnectionClosed:  # also a subscription sent as the server closed
                self.seen.closed = True
                break
        return self.seen

    def _handle(self, frame: str | bytes) -> None:
        if isinstance(frame, bytes):
            if frame[0] == 0x01:
                sub_id, log_time = struct.unpack_from("<IQ", frame, 1)
                topic = self.seen.channels[self._subscriptions[sub_id]]["topic"]
                self.seen.messages.setdefault(topic, []).append((log_time, frame[13:]))
            elif frame[0] == 0x02:
                self.seen.times_ns.append(struct.unpack_from("<Q", frame, 1)[0])
            return
        msg = json.loads(frame)
        if msg["op"] == "serverInfo":
            self.seen.server_info = msg
        elif msg["op"] == "advertise":
            for ch in msg["channels"]:
                self.seen.channels[ch["id"]] = ch
            self._subscribe([ch["id"] for ch in msg["channels"] if self.want(ch["topic"])])
        elif msg["op"] == "status" and (m := _UNKNOWN.search(msg["message"])) and int(m[1]) not in self._retried:
            self._retried.add(int(m[1]))
            time.sleep(0.05)
            self._subscribe([int(m[1])])

    def _subscribe(self, channel_ids: list[int]) -> None:
        subscriptions = []
        for channel_id in channel_ids:
            sub_id = len(self._subscriptions) + 1
            self._subscriptions[sub_id] = channel_id
            subscriptions.append({"id": sub_id, "channelId": channel_id})
        if subscriptions:
            self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))

    def channel(self, topic: str) -> dict[str, Any]:
        """The advertisement of ``topic``."""
        return next(ch for ch in self.seen.channels.values() if ch["topic"] == topic)

    def decode(self, topic: str) -> list[Any]:
        """Every message received on ``topic``, decoded (protobuf from the advertised descriptor set, or JSON)."""
        ch = self.channel(topic)
        payloads = [p for _, p in self.seen.messages.get(topic, [])]
        if ch["encoding"] == "json":
            return [json.loads(p) for p in payloads]
        assert ch["encoding"] == "protobuf", ch
        decoder = protobuf_decoder(ch["schemaName"], base64.b64decode(ch["schema"]))
        return [decoder(p) for p in payloads]

    def __enter__(self) -> FoxgloveClient:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.ws.close()
