"""A minimal Foxglove WebSocket client (the ``foxglove.websocket.v1`` protocol) for the tests.

foxglove-sdk 0.30 names that protocol ``foxglove.sdk.v1`` in the WebSocket handshake and refuses
a client that offers only the old name (HTTP 400 "Missing expected sec-websocket-protocol
header"); the client offers both, and the frames are those of the v1 specification.

It reads ``serverInfo`` and ``advertise``, subscribes to every advertised channel, and decodes
the binary message-data frames (opcode 1, then the subscription id as uint32 and the log time
as uint64, little-endian, then the payload): protobuf payloads by the FileDescriptorSet the
server advertised for the channel, JSON payloads with :func:`json.loads`.
"""

from __future__ import annotations

import base64
import json
import socket
import struct
import time
from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any

from google.protobuf import descriptor_pb2, descriptor_pool, json_format, message_factory
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect
from websockets.typing import Subprotocol

__all__ = [
    "SUBPROTOCOLS", "Channel", "FoxgloveClient", "Received", "free_port", "message_class",
]  # fmt: skip

#: the v1 protocol's subprotocol names, the specification's and foxglove-sdk 0.30's
SUBPROTOCOLS = ("foxglove.websocket.v1", "foxglove.sdk.v1")
_MESSAGE_DATA = 0x01


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


@dataclass(frozen=True)
class Channel:
    id: int
    topic: str
    encoding: str
    schema_name: str
    schema: str
    schema_encoding: str


@dataclass
class Received:
    """Decoded messages by topic, each as ``(log_time_ns, message as a dict)``."""

    server_info: dict[str, Any] = field(default_factory=dict)
    channels: dict[str, Channel] = field(default_factory=dict)
    messages: dict[str, list[tuple[int, dict[str, Any]]]] = field(
        default_factory=lambda: defaultdict(list)
    )


class FoxgloveClient:
    """Connect (retrying until ``timeout_s``), subscribe to everything, decode."""

    def __init__(self, url: str, *, timeout_s: float = 120.0) -> None:
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                opening = connect(
                    url,
                    subprotocols=[Subprotocol(p) for p in SUBPROTOCOLS],
                    max_size=None,
                    open_timeout=5,
                )
                self.ws: ClientConnection = opening.__enter__()
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)
        self.received = Received()
        self._by_subscription: dict[int, Channel] = {}
        self._decoders: dict[int, Any] = {}
        self._next_subscription = 1

    @property
    def subprotocol(self) -> str | None:
        return self.ws.subprotocol

    def _advertised(self, channels: list[dict[str, Any]]) -> None:
        subscriptions = []
        for c in channels:
            channel = Channel(
                id=int(c["id"]),
                topic=str(c["topic"]),
                encoding=str(c["encoding"]),
                schema_name=str(c["schemaName"]),
                schema=str(c.get("schema", "")),
                schema_encoding=str(c.get("schemaEncoding", "")),
            )
            self.received.channels[channel.topic] = channel
            sub = self._next_subscription
            self._next_subscription += 1
            self._by_subscription[sub] = channel
            if channel.encoding == "protobuf":
                self._decoders[sub] = _protobuf_class(channel)
            subscriptions.append({"id": sub, "channelId": channel.id})
        if subscriptions:
            self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))

    def read(self, *, until_closed: bool = True, limit: int | None = None) -> Received:
        """Handle frames until the server closes the connection (or ``limit`` data frames)."""
        frames = 0
        try:
            while limit is None or frames < limit:
                frame = self.ws.recv(timeout=None if until_closed else 10.0)
                if isinstance(frame, str):
                    op = json.loads(frame)
                    if op.get("op") == "serverInfo":
                        self.received.server_info = op
                    elif op.get("op") == "advertise":
                        self._advertised(op["channels"])
                    continue
                if frame[0] != _MESSAGE_DATA:
                    continue
                sub, log_time = struct.unpack_from("<IQ", frame, 1)
                payload = frame[13:]
                channel = self._by_subscription[sub]
                decoder = self._decoders.get(sub)
                if decoder is not None:
                    message = json_format.MessageToDict(
                        decoder.FromString(payload),
                        preserving_proto_field_name=True,
                        always_print_fields_with_no_presence=True,
                    )
                else:
                    message = json.loads(payload)
                self.received.messages[channel.topic].append((log_time, message))
                frames += 1
        except ConnectionClosed:
            pass
        return self.received

    def close(self) -> None:
        self.ws.close()


def _protobuf_class(channel: Channel) -> Any:
    """The message class of a protobuf channel, built from its advertised FileDescriptorSet."""
    return message_class(channel.schema_name, base64.b64decode(channel.schema))


def message_class(schema_name: str, descriptor_set: bytes) -> Any:
    """The protobuf message class ``schema_name`` of a serialised FileDescriptorSet."""
    files = descriptor_pb2.FileDescriptorSet.FromString(descriptor_set)
    pool = descriptor_pool.DescriptorPool()
    for proto in files.file:
        pool.Add(proto)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))
