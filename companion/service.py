"""systemd service notifications (the ``sd_notify`` protocol), spoken directly, with no dependency.

Under a ``Type=notify`` unit systemd passes ``$NOTIFY_SOCKET``, an ``AF_UNIX`` datagram socket (a path,
or an abstract name written with a leading ``@``), and, with ``WatchdogSec=``, ``$WATCHDOG_USEC`` (and
``$WATCHDOG_PID``, the process the watchdog is meant for). Each notification is one datagram of
newline-separated ``KEY=VALUE`` assignments: ``READY=1`` when start-up is complete, ``WATCHDOG=1`` to
keep the watchdog from firing, ``STATUS=...`` shown by ``systemctl status``, ``STOPPING=1`` on the way out.

Outside systemd (no ``$NOTIFY_SOCKET``) every call is a no-op, so the companion runs the same from a
shell. A notification never blocks or raises: a failed send (no listener, a full queue) is dropped and
logged once, and the mission goes on::

    with ServiceNotifier() as notifier:
        ...                                  # connect to the autopilot
        notifier.ready("connected to autopilot sysid 1")
        while flying:
            notifier.watchdog()              # every mission step, also while waiting
        notifier.stopping()
"""

from __future__ import annotations

import logging
import os
import socket
import time
from collections.abc import Callable, Mapping
from types import TracebackType

__all__ = ["ServiceNotifier"]

log = logging.getLogger(__name__)


class ServiceNotifier:
    """Notifications to the service manager over ``$NOTIFY_SOCKET``; a context manager owning the socket.

    Parameters
    ----------
    environ : Mapping of str to str, optional
        Where ``NOTIFY_SOCKET``, ``WATCHDOG_USEC`` and ``WATCHDOG_PID`` are read (default ``os.environ``).
    clock : callable, optional
        Monotonic seconds, for the watchdog's rate limit (default ``time.monotonic``).

    Attributes
    ----------
    address : str or bytes or None
        The socket address (bytes for an abstract name), ``None`` when not run by systemd.
    watchdog_interval_s : float or None
        The unit's watchdog timeout (``WatchdogSec``), ``None`` when the watchdog is off or meant for
        another process (``WATCHDOG_PID``).
    sent : int
        Datagrams sent.
    """

    def __init__(self, environ: Mapping[str, str] | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        env = os.environ if environ is None else environ
        self.address = _address(env.get("NOTIFY_SOCKET", ""))
        self.watchdog_interval_s = _watchdog_interval_s(env) if self.address is not None else None
        self.sent = 0
        self._clock = clock
        self._last_watchdog_s = -float("inf")
        self._failed = False
        self._sock: socket.socket | None = None

    @property
    def enabled(self) -> bool:
        """True when run by systemd with a notification socket."""
        return self.address is not None

    def ready(self, status: str | None = None) -> None:
        """``READY=1``: start-up is complete (for the companion: the autopilot link is up)."""
        self._send("READY=1" + (f"\nSTATUS={_one_line(status)}" if status else ""))

    def watchdog(self) -> None:
        """``WATCHDOG=1``, at most four times per watchdog interval; a no-op when the watchdog is off.

        Call it on every step of the loop whose hang must restart the service.
        """
        if self.watchdog_interval_s is None:
            return
        now = self._clock()
        if now - self._last_watchdog_s < self.watchdog_interval_s / 4:
            return
        self._last_watchdog_s = now
        self._send("WATCHDOG=1")

    def status(self, text: str) -> None:
        """``STATUS=<text>``: one line shown by ``systemctl status``."""
        self._send(f"STATUS={_one_line(text)}")

    def stopping(self, status: str | None = None) -> None:
        """``STOPPING=1``: the service is shutting down."""
        self._send("STOPPING=1" + (f"\nSTATUS={_one_line(status)}" if status else ""))

    def _send(self, message: str) -> None:
        if self.address is None:
            return
        try:
            if self._sock is None:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
                self._sock.setblocking(False)  # a stalled service manager never stalls the mission loop
            self._sock.sendto(message.encode(), self.address)
            self.sent += 1
        except OSError as err:
            if not self._failed:
                self._failed = True
                log.warning("service notification %r to %r failed: %s (further failures are not logged)",
                            message.split("\n")[0], self.address, err)

    def close(self) -> None:
        """Close the socket (idempotent); a later notification opens it again."""
        if self._sock is not None:
            sock, self._sock = self._sock, None
            sock.close()

    def __enter__(self) -> ServiceNotifier:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


def _address(value: str) -> str | bytes | None:
    """``$NOTIFY_SOCKET`` -> a socket address: a path, or ``@name`` -> the abstract name ``b"\\0name"``."""
    if value.startswith("@") and len(value) > 1:
        return b"\0" + value[1:].encode()
    if value.startswith("/"):
        return value
    if value:
        log.warning("NOTIFY_SOCKET=%r is neither a path nor an abstract name: notifications are off", value)
    return None


def _watchdog_interval_s(env: Mapping[str, str]) -> float | None:
    usec, pid = env.get("WATCHDOG_USEC", ""), env.get("WATCHDOG_PID", "")
    if not usec.isdigit() or int(usec) == 0:
        return None
    if pid and (not pid.isdigit() or int(pid) != os.getpid()):
        return None
    return int(usec) / 1e6


def _one_line(text: str) -> str:
    return " ".join(str(text).split())
