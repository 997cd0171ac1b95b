"""The Foxglove WebSocket server of a view: ``[HOST:]PORT``, waiting for a viewer, lingering.

:func:`start_view_server` binds foxglove-sdk's server (protocol ``foxglove.websocket.v1``) to
a view's context.  The server runs on foxglove-sdk's own threads: a run never waits for a
client, and a client that is slow or goes away loses messages (the oldest of its backlog
first), never the run.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

from roboloc.errors import ConfigError
from roboloc.view._sdk import mark_foxglove_started, require_foxglove

if TYPE_CHECKING:
    import foxglove
    from foxglove.websocket import ChannelView, Client, WebSocketServer

__all__ = [
    "DEFAULT_BACKLOG",
    "DEFAULT_HOST",
    "ServerAddress",
    "ViewServer",
    "parse_address",
    "start_view_server",
]

DEFAULT_HOST = "127.0.0.1"
#: Messages buffered per client before the oldest are dropped (foxglove-sdk's default is 1024,
#: which a replay faster than real time fills in a fraction of a second).
DEFAULT_BACKLOG = 65_536


@dataclass(frozen=True)
class ServerAddress:
    """Where the server listens."""

    host: str
    port: int

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"


def parse_address(text: str) -> ServerAddress:
    """``PORT`` or ``HOST:PORT`` (``0``: any free port).

    Raises:
        ConfigError: not a port number from 0 to 65535, or an empty host.
    """
    host, sep, port_text = text.rpartition(":")
    if not sep:
        host = DEFAULT_HOST
    host = host.strip("[]")
    try:
        port = int(port_text)
    except ValueError:
        port = -1
    if not 0 <= port <= 65535 or (sep and not host):
        raise ConfigError(
            f"The '--foxglove' parameter must be [HOST:]PORT with a port from 0 to 65535. Got "
            f"{text!r}."
        )
    return ServerAddress(host, port)


class _Subscriptions:
    """A foxglove ServerListener that notes when a client subscribes."""

    def __init__(self) -> None:
        self.subscribed = threading.Event()
        self.last = 0.0
        self.count = 0

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        self.count += 1
        self.last = time.monotonic()
        self.subscribed.set()

    def on_unsubscribe(self, client: Client, channel: ChannelView) -> None:
        return None


class ViewServer:
    """A running server; :meth:`stop` ends it (also as a context manager)."""

    def __init__(self, server: WebSocketServer, address: ServerAddress) -> None:
        self._server = server
        self.address = ServerAddress(address.host, server.port)
        self._listener: _Subscriptions | None = None

    def wait_for_client(self, timeout_s: float, *, settle_s: float = 0.5) -> bool:
        """Wait up to ``timeout_s`` for a client to subscribe, then until it has subscribed to
        all it wants (no new subscription for ``settle_s``); whether one did."""
        listener = self._listener
        if listener is None or timeout_s <= 0:
            return False
        if not listener.subscribed.wait(timeout_s):
            return False
        while time.monotonic() - listener.last < settle_s:
            time.sleep(settle_s / 5)
        return True

    def linger(self, seconds: float | None) -> None:
        """Keep serving: ``seconds`` more, or until Ctrl-C when None."""
        try:
            if seconds is None:
                while True:
                    time.sleep(3600.0)
            elif seconds > 0:
                time.sleep(seconds)
        except KeyboardInterrupt:
            pass

    def stop(self) -> None:
        self._server.stop()

    def __enter__(self) -> ViewServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def start_view_server(
    address: ServerAddress,
    context: foxglove.Context,
    *,
    name: str = "roboloc",
    backlog: int = DEFAULT_BACKLOG,
) -> ViewServer:
    """Serve the channels of ``context`` at ``address``.

    Raises:
        ConfigError: the port is in use (or the host cannot be bound).
    """
    fg = require_foxglove()
    mark_foxglove_started()
    listener = _Subscriptions()
    try:
        server = fg.start_server(
            name=name,
            host=address.host,
            port=address.port,
            context=context,
            server_listener=listener,
            message_backlog_size=backlog,
        )
    except RuntimeError as err:
        raise ConfigError(
            f"The '--foxglove' parameter must name a free port. Got {address.host}:"
            f"{address.port}, which cannot be bound ({err}); pick another port, or 0 for any."
        ) from err
    view = ViewServer(server, address)
    view._listener = listener
    return view
