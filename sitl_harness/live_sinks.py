"""Where the live view publishes: a Foxglove WebSocket server, or an MCAP file of the view's own topics.

:class:`LiveServer` serves a mission (``run --live``, ``serve --live``) or a replay to Foxglove and tells the view
whether anyone watches; :class:`SceneFile` takes the same channels into ``scene.mcap`` (``replay DIR --mcap``).
Both are a :class:`ViewSink` to :class:`sitl_harness.live_view.LiveView`, which draws without knowing which one it
feeds. Kept apart from the view and the mission: this is the transport, nothing here knows the scene.
"""

from __future__ import annotations

import ipaddress
import logging
import threading
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Protocol

import foxglove
from foxglove.websocket import Capability, ChannelView, Client

from sitl_harness.options import LIVE_PORT

__all__ = ["LiveOptions", "LiveServer", "SceneFile", "ViewSink", "is_loopback"]

_log = logging.getLogger("sitl_harness.live")  # the live view's one logger


def is_loopback(host: str) -> bool:
    """Whether ``host`` names a loopback address (``localhost`` included)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


@dataclass(frozen=True)
class LiveOptions:
    """Where the live view listens.

    Attributes
    ----------
    host : str
        Loopback by default; another address is served with a warning (anyone who reaches it sees the mission).
    port : int
        TCP port; 0 picks a free one (:attr:`LiveServer.port` tells which).
    """

    host: str = "127.0.0.1"
    port: int = LIVE_PORT



class LiveServer:
    """A Foxglove WebSocket server with its own logging context (a context manager: stopped on exit).

    Parameters
    ----------
    options : LiveOptions
    name : str
        Shown by Foxglove.

    Attributes
    ----------
    context : foxglove.Context
        Channels created in it are served (and only by this server).
    """

    def __init__(self, options: LiveOptions, name: str = "uav-search") -> None:
        if not is_loopback(options.host):
            _log.warning("warning: the live view listens on %s, not a loopback address: anyone who reaches it sees "
                         "the mission", options.host)
        self.host = options.host
        self.context = foxglove.Context()
        self._lock = threading.Lock()
        self._subscriptions: set[tuple[int, int]] = set()  # (client id, channel id)
        self._new_subscriber = False
        self._subscribed = threading.Event()
        self._server = foxglove.start_server(name=name, host=options.host, port=options.port,
                                             capabilities=[Capability.Time], server_listener=self,
                                             context=self.context)

    @property
    def port(self) -> int:
        """The port it listens on."""
        return int(self._server.port)

    @property
    def url(self) -> str:
        """``ws://host:port``, what Foxglove opens."""
        return f"ws://{self.host}:{self.port}"

    @property
    def watched(self) -> bool:
        """Some client subscribes to some channel."""
        return bool(self._subscriptions)

    def take_new_subscriber(self) -> bool:
        """Whether a subscription started since the last call (latched state is then re-sent)."""
        with self._lock:
            new, self._new_subscriber = self._new_subscriber, False
        return new

    def wait_watched(self, timeout_s: float | None = None) -> bool:
        """Block until a client subscribes (True), or ``timeout_s`` passed (False)."""
        return self._subscribed.wait(timeout_s)

    def broadcast_time(self, t_s: float) -> None:
        """Tell the clients the simulated time."""
        self._server.broadcast_time(max(0, round(t_s * 1e9)))

    # ServerListener (called from the server's threads)
    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        """A client subscribed to a channel."""
        with self._lock:
            self._subscriptions.add((client.id, channel.id))
            self._new_subscriber = True
        self._subscribed.set()

    def on_unsubscribe(self, client: Client, channel: ChannelView) -> None:
        """A client unsubscribed from a channel, or left."""
        with self._lock:
            self._subscriptions.discard((client.id, channel.id))
            if not self._subscriptions:
                self._subscribed.clear()

    def close(self) -> None:
        """Stop the server (its clients are disconnected)."""
        self._server.stop()

    def __enter__(self) -> LiveServer:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


class ViewSink(Protocol):
    """Where a :class:`~sitl_harness.live_view.LiveView` publishes: a :class:`LiveServer`, or a :class:`SceneFile`."""

    @property
    def context(self) -> foxglove.Context:
        """Channels created in it reach the sink."""

    def take_new_subscriber(self) -> bool:
        """Whether a subscription started since the last call (latched state is then re-sent)."""

    def broadcast_time(self, t_s: float) -> None:
        """The simulated time advanced to ``t_s``."""


class SceneFile:
    """The view's own topics (``/live/*``, ``/targets``) written to an MCAP file (a context manager: closed on exit).

    Parameters
    ----------
    path : Path
    """

    def __init__(self, path: Path) -> None:
        self.context = foxglove.Context()
        self._writer = foxglove.open_mcap(str(path), context=self.context, allow_overwrite=True)

    def take_new_subscriber(self) -> bool:
        """A file has no subscribers coming: False."""
        return False

    def broadcast_time(self, t_s: float) -> None:
        """Nothing: the file's time is its messages' log time."""

    def close(self) -> None:
        """Finish the file."""
        self._writer.close()

    def __enter__(self) -> SceneFile:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
