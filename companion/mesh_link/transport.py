"""The mesh link's UDP transport: one socket, its reader thread and the per-source queues.

A :class:`MeshSocket` binds a UDP socket on ``(host, port)``: for ``mode="broadcast"`` with ``SO_BROADCAST``
set, for ``"multicast"`` joined to every group of the destinations and sending with TTL 1. IPv4 only. It
sends a datagram to one destination (host names resolved once) and hands out the datagrams received; what
they mean is :class:`~companion.mesh_link.link.MeshLink`'s business.

Junk cannot crowd out a peer
    The kernel's receive buffer holds about 256 small datagrams, and the mission polls once per step: 300
    junk datagrams between two polls used to push a genuine one out. A reader thread (``reader=True``)
    empties the socket as datagrams arrive into one bounded queue per source address (``source_queue``
    datagrams, the oldest dropped first, counted as ``flooded``; at most ``max_sources`` addresses, the least
    recently heard forgotten first); :meth:`MeshSocket.take` takes the queues in turn, so a flood from one
    address costs the others nothing but CPU: at most ``source_queue`` authentications per address and poll.
"""

from __future__ import annotations

import contextlib
import ipaddress
import select
import socket
import struct
import threading
from collections import OrderedDict, deque
from collections.abc import Sequence

__all__ = ["MeshSocket", "parse_peer"]

#: Receive buffer per datagram, bytes (larger than any datagram, so oversized ones are seen whole).
_RECV_BYTES = 65536
#: Socket receive buffer asked for, bytes (the kernel caps it at net.core.rmem_max).
_SOCKET_BUFFER_BYTES = 1 << 20


def parse_peer(peer: str) -> tuple[str, int]:
    """Split ``"host:port"`` (``"[v6]:port"`` tolerated for the host syntax) into ``(host, port)``.

    Raises
    ------
    ValueError
        Without a port in 1 .. 65535.
    """
    host, sep, port = peer.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f'peer must read "host:port", got {peer!r}')
    return host.strip("[]"), int(port)


class _Inbox:
    """Datagrams read off the socket, queued per source address (thread-safe): see the module docstring."""

    def __init__(self, source_queue: int, max_sources: int) -> None:
        self.source_queue = source_queue
        self.max_sources = max_sources
        self.flooded = 0
        self._queues: OrderedDict[tuple[str, int], deque[bytes]] = OrderedDict()
        self._lock = threading.Lock()

    def put(self, data: bytes, address: tuple[str, int]) -> None:
        with self._lock:
            q = self._queues.get(address)
            if q is None:
                if len(self._queues) >= self.max_sources:
                    _, old = self._queues.popitem(last=False)
                    self.flooded += len(old)
                q = self._queues[address] = deque()
            else:
                self._queues.move_to_end(address)
            if len(q) >= self.source_queue:
                q.popleft()
                self.flooded += 1
            q.append(data)

    def take(self) -> list[tuple[bytes, tuple[str, int]]]:
        """Every queued datagram, the sources taken in turn (one from each, then the next from each ...)."""
        with self._lock:
            queues = [(a, list(q)) for a, q in self._queues.items() if q]
            for q in self._queues.values():
                q.clear()
        out: list[tuple[bytes, tuple[str, int]]] = []
        for k in range(max((len(q) for _, q in queues), default=0)):
            out.extend((q[k], a) for a, q in queues if k < len(q))
        return out


def _open(host: str, port: int, mode: str, destinations: Sequence[tuple[str, int]],
          multicast_interface: str) -> socket.socket:
    """The bound, non-blocking UDP socket of a :class:`MeshSocket` (see its parameters)."""
    with contextlib.ExitStack() as stack:
        sock = stack.enter_context(socket.socket(socket.AF_INET, socket.SOCK_DGRAM))
        if mode == "broadcast":
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)
        if mode == "multicast":
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        with contextlib.suppress(OSError):
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, _SOCKET_BUFFER_BYTES)
        sock.bind((host, port))
        if mode == "multicast":
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1)
            iface = socket.inet_aton(multicast_interface)
            for group in sorted({h for h, _ in destinations}):
                if not ipaddress.ip_address(group).is_multicast:
                    raise ValueError(f"multicast mode: {group} is not a multicast group")
                mreq = struct.pack("4s4s", socket.inet_aton(group), iface)
                sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, mreq)
        sock.setblocking(False)
        stack.pop_all()  # keep it open: the MeshSocket owns it from here
        return sock


class MeshSocket:
    """The UDP socket of a mesh link, with its reader thread (see the module docstring).

    Parameters
    ----------
    host : str
        Address to bind, e.g. ``"0.0.0.0"`` (all interfaces) or ``"127.0.0.1"``.
    port : int
        UDP port to bind (0: any free port, see :attr:`address`).
    mode : {"unicast", "broadcast", "multicast"}
        How the destinations are addressed.
    destinations : sequence of (str, int)
        The destinations; with ``mode="multicast"`` their hosts are the groups joined.
    multicast_interface : str
        With ``mode="multicast"``: the local interface address joining the groups.
    reader : bool
        Empty the socket from a reader thread as datagrams arrive; without it only :meth:`take` reads it.
    source_queue, max_sources : int
        Datagrams queued per source address between two takes, and addresses tracked.
    name : str
        Name of the reader thread.

    Attributes
    ----------
    sock : socket.socket
        The bound, non-blocking UDP socket.

    Raises
    ------
    ValueError
        With ``mode="multicast"``, for a destination that is not a multicast group.
    OSError
        When the socket cannot be bound.
    """

    def __init__(self, host: str, port: int, mode: str, destinations: Sequence[tuple[str, int]],
                 multicast_interface: str, *, reader: bool, source_queue: int, max_sources: int, name: str) -> None:
        self._resolved: dict[tuple[str, int], tuple[str, int]] = {}
        self._inbox = _Inbox(source_queue, max_sources)
        self.sock = _open(host, port, mode, destinations, multicast_interface)
        self._stop = threading.Event()
        self._draining = threading.Lock()  # one reader of the socket at a time: the arrival order is kept
        self._reader: threading.Thread | None = None
        # readable while the inbox holds datagrams: what fileno() serves to select (the reader empties the socket)
        self._wake_r, self._wake_w = socket.socketpair()
        for end in (self._wake_r, self._wake_w):
            end.setblocking(False)
        if reader:
            self._reader = threading.Thread(target=self._read_forever, name=name, daemon=True)
            self._reader.start()

    def _read_forever(self) -> None:
        """The reader thread: wait for the socket, then empty it into the inbox, until :meth:`close`."""
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self.sock], [], [], 0.05)
            except (OSError, ValueError):  # closed under us
                return
            if ready:
                self._drain()

    def _drain(self) -> None:
        """Read every datagram waiting on the socket into the inbox (never blocks); one wake-up for the lot."""
        with self._draining:
            if self._drain_locked():
                with contextlib.suppress(OSError):  # full (a wake-up is pending anyway) or closed
                    self._wake_w.send(b"\0")

    def _drain_locked(self) -> bool:
        """Move every waiting datagram into the inbox; True when there was any."""
        got = False
        while True:
            try:
                data, addr = self.sock.recvfrom(_RECV_BYTES)
            except (BlockingIOError, InterruptedError):
                return got
            except (ConnectionResetError, ConnectionRefusedError):  # ICMP echo of an earlier send
                continue
            except OSError:  # closed
                return got
            self._inbox.put(data, (str(addr[0]), int(addr[1])))
            got = True

    @property
    def closed(self) -> bool:
        """The socket is closed."""
        return self.sock.fileno() < 0

    @property
    def address(self) -> tuple[str, int]:
        """The bound ``(host, port)``."""
        host, port = self.sock.getsockname()[:2]
        return str(host), int(port)

    def fileno(self) -> int:
        """A file descriptor readable when :meth:`take` has datagrams to check (for ``select`` /
        ``loop.add_reader``): the reader's wake-up, or the socket without a reader."""
        return self._wake_r.fileno() if self._reader is not None else self.sock.fileno()

    @property
    def flooded(self) -> int:
        """Datagrams dropped unread: the oldest of a source address's full queue."""
        return self._inbox.flooded

    def take(self) -> list[tuple[bytes, tuple[str, int]]]:
        """Every datagram waiting (the reader's queues, then the socket) without blocking, the sources taken in
        turn (the socket open)."""
        with contextlib.suppress(OSError):
            while self._wake_r.recv(4096):
                pass
        self._drain()
        return self._inbox.take()

    def send(self, data: bytes, dest: tuple[str, int]) -> None:
        """Send one datagram to ``dest`` (its host resolved once).

        Raises
        ------
        OSError
            When it cannot be sent (unresolvable host, unreachable network ...).
        """
        self.sock.sendto(data, self._resolve(dest))

    def close(self) -> None:
        """Stop the reader and close the socket (idempotent)."""
        self._stop.set()
        if self._reader is not None and self._reader is not threading.current_thread():
            self._reader.join()
        self.sock.close()
        self._wake_r.close()
        self._wake_w.close()

    def _resolve(self, dest: tuple[str, int]) -> tuple[str, int]:
        addr = self._resolved.get(dest)
        if addr is None:
            info = socket.getaddrinfo(dest[0], dest[1], socket.AF_INET, socket.SOCK_DGRAM)
            addr = self._resolved[dest] = info[0][4][:2]
        return addr
