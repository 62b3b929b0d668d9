"""Serve a UAV's rendered camera frames over loopback TCP (one server per UAV, port 5600 + i).

The wire format is the companion's (:mod:`companion.vision.stream_protocol`): a 32-byte header
(magic ``b"UAVC"``, version, encoding 0 = raw GRAY8 / 1 = JPEG, flags, ``timestamp_us`` in simulated
microseconds, sequence, width, height, payload length, header CRC-32) followed by the payload. This
module only adds the server side.

Single-threaded and never blocking, for the harness's select loop:

* the listening socket is non-blocking; :meth:`CameraStreamServer.poll` accepts every pending
  client, flushes what is left of each client's current frame, and reaps clients that closed;
* :meth:`CameraStreamServer.publish` encodes a frame once and hands it to every client with a
  non-blocking ``send``. A client still busy with an earlier frame (a slow reader: the kernel
  buffer is full) gets nothing new: the frame is dropped for that client and counted in
  ``drops``, so a stalled companion costs the harness at most one frame of memory per client;
* :meth:`CameraStreamServer.fileno` is the listening socket (readable = a client is waiting);
  :meth:`CameraStreamServer.fds` adds the client sockets (readable = closed or sent bytes, which
  are read and ignored). Calling :meth:`poll` every loop pass is enough; select is optional.

Usage::

    with CameraStreamServer("127.0.0.1", 5600 + i) as srv:
        ...
        srv.poll()                                   # every loop pass
        if srv.has_clients and due:
            srv.publish(t_s, seq, renderer.render(pos, roll, pitch, yaw), ENCODING_GRAY8)
"""

from __future__ import annotations

import contextlib
import errno
import socket
from collections.abc import Collection
from dataclasses import dataclass
from types import TracebackType

import numpy as np

from companion.vision.stream_protocol import ENCODING_GRAY8, ENCODING_JPEG, encode_frame

__all__ = ["DEFAULT_BASE_PORT", "ENCODING_GRAY8", "ENCODING_JPEG", "CameraStreamServer"]

#: UAV i's camera server listens on DEFAULT_BASE_PORT + i.
DEFAULT_BASE_PORT = 5600
_SNDBUF = 1 << 20


@dataclass
class _Client:
    sock: socket.socket
    addr: tuple[str, int]
    pending: memoryview | None = None
    sent_frames: int = 0
    drops: int = 0


class CameraStreamServer:
    """Non-blocking TCP server of one camera stream.

    Parameters
    ----------
    host : str
        Address to listen on (loopback).
    port : int
        TCP port; 0 picks a free one (see :attr:`port`).
    max_clients : int
        Further connections are accepted and closed at once.
    jpeg_quality : int
        Quality of :data:`ENCODING_JPEG` frames.

    Attributes
    ----------
    published : int
        Frames handed to :meth:`publish`.
    sent : int
        Frames fully written to some client.
    drops : int
        Frames dropped for a slow client (summed over clients).
    """

    def __init__(self, host: str = "127.0.0.1", port: int = DEFAULT_BASE_PORT, max_clients: int = 4,
                 jpeg_quality: int = 90) -> None:
        self._listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self._listener.bind((host, port))
            self._listener.listen(8)
        except OSError:
            self._listener.close()
            raise
        self._listener.setblocking(False)
        self.host = host
        self.port: int = self._listener.getsockname()[1]
        self.max_clients = int(max_clients)
        self.jpeg_quality = int(jpeg_quality)
        self._clients: list[_Client] = []
        self.published = 0
        self.sent = 0
        self.drops = 0
        self._closed = False

    # ------------------------------------------------------------------ select-loop API
    def fileno(self) -> int:
        """The listening socket's descriptor (readable when a client is waiting)."""
        return self._listener.fileno()

    def fds(self) -> list[int]:
        """The listening socket and every client socket, for ``select`` readability."""
        return [self._listener.fileno(), *(c.sock.fileno() for c in self._clients)]

    @property
    def has_clients(self) -> bool:
        """True when at least one client is connected (render only then)."""
        return bool(self._clients)

    @property
    def n_clients(self) -> int:
        """Connected clients."""
        return len(self._clients)

    def poll(self, ready: Collection[int] | None = None) -> None:
        """Accept pending clients, flush pending frames, reap closed clients. Never blocks.

        ``ready``: the descriptors a ``select`` on :meth:`fds` just found readable. Then only those are read (the
        listener accepted from, a client's input drained): the others have nothing to read, and trying costs a
        failing system call each. Pending frames are flushed either way. None: try every socket.
        """
        if self._closed:
            return
        listening = ready is None or self._listener.fileno() in ready
        while listening:
            try:
                sock, addr = self._listener.accept()
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            if len(self._clients) >= self.max_clients:
                sock.close()
                continue
            sock.setblocking(False)
            with contextlib.suppress(OSError):
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, _SNDBUF)
            self._clients.append(_Client(sock, addr))
        for c in list(self._clients):
            if (ready is None or c.sock.fileno() in ready) and not self._drain_input(c):
                self._remove(c)
                continue
            if c.pending is not None and not self._flush(c):
                self._remove(c)

    def publish(self, t_s: float, seq: int, frame: np.ndarray, encoding: int = ENCODING_GRAY8) -> int:
        """Send one frame to every client without blocking.

        Parameters
        ----------
        t_s : float
            Simulated exposure time, seconds (sent as microseconds).
        seq : int
            Frame sequence number.
        frame : ndarray of uint8, shape (H, W)
        encoding : int
            :data:`ENCODING_GRAY8` or :data:`ENCODING_JPEG`.

        Returns
        -------
        int
            Clients the frame was handed to (fully or partly written); the rest dropped it.
        """
        self.published += 1
        if not self._clients:
            return 0
        data = memoryview(encode_frame(round(t_s * 1e6), seq, frame, encoding, self.jpeg_quality))
        taken = 0
        for c in list(self._clients):
            if c.pending is not None and not self._flush(c):
                self._remove(c)
                continue
            if c.pending is not None:
                c.drops += 1
                self.drops += 1
                continue
            c.pending = data
            taken += 1
            if not self._flush(c):
                self._remove(c)
        return taken

    # ------------------------------------------------------------------ internals
    def _flush(self, c: _Client) -> bool:
        """Write as much of the pending frame as the socket takes; False if the client is gone."""
        assert c.pending is not None
        try:
            n = c.sock.send(c.pending)
        except (BlockingIOError, InterruptedError):
            return True
        except OSError as exc:
            return exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK)
        c.pending = c.pending[n:]
        if len(c.pending) == 0:
            c.pending = None
            c.sent_frames += 1
            self.sent += 1
        return True

    @staticmethod
    def _drain_input(c: _Client) -> bool:
        """Read and ignore anything the client sent; False when it closed."""
        while True:
            try:
                data = c.sock.recv(4096)
            except (BlockingIOError, InterruptedError):
                return True
            except OSError:
                return False
            if not data:
                return False
            if len(data) < 4096:
                return True

    def _remove(self, c: _Client) -> None:
        with contextlib.suppress(OSError):
            c.sock.close()
        if c in self._clients:
            self._clients.remove(c)

    # ------------------------------------------------------------------ lifetime
    def close(self) -> None:
        """Close every client and the listener."""
        if self._closed:
            return
        self._closed = True
        for c in list(self._clients):
            self._remove(c)
        with contextlib.suppress(OSError):
            self._listener.close()

    def __enter__(self) -> CameraStreamServer:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
