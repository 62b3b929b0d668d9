"""Camera sources behind one interface: the simulator's TCP stream, or a real camera via OpenCV.

Both sources return the *newest* frame: frames that arrived while the caller was busy are
superseded (counted in ``skipped``), which keeps the detection latency at one frame. Each frame
carries its exposure time ``t_s`` (simulated seconds for the stream, ``time.monotonic()`` at
grab for a real camera) so that the caller can interpolate the pose to it.
"""

from __future__ import annotations

import contextlib
import logging
import select
import socket
import threading
import time
from dataclasses import dataclass
from types import TracebackType
from typing import Protocol, runtime_checkable

import cv2
import numpy as np

from companion.vision.geometry import CameraIntrinsics
from companion.vision.stream_protocol import FrameDecoder

__all__ = ["Camera", "Frame", "SimCameraSource", "VideoCaptureSource"]

log = logging.getLogger(__name__)
_RECV = 1 << 20


@dataclass(frozen=True)
class Frame:
    """One grey frame.

    Attributes
    ----------
    t_s : float
        Exposure time, seconds (simulated time for the sim stream, monotonic for a real camera).
    seq : int
        Sequence number.
    image : ndarray of uint8, shape (H, W)
    intrinsics : CameraIntrinsics
    """

    t_s: float
    seq: int
    image: np.ndarray
    intrinsics: CameraIntrinsics


@runtime_checkable
class Camera(Protocol):
    """A source of frames."""

    def read(self, timeout_s: float) -> Frame | None:
        """The newest frame not returned before, waiting up to ``timeout_s``; None if none came."""
        ...

    def close(self) -> None:
        """Release the source."""
        ...

    def __enter__(self) -> Camera: ...

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None: ...


class SimCameraSource:
    """TCP client of the harness's camera stream (:mod:`companion.vision.stream_protocol`).

    Connects lazily and reconnects after the server goes away (a partial frame is then lost).
    Malformed frames are dropped, counted in :attr:`malformed` and logged (first one and every
    100th) with the reason; they never raise.

    Parameters
    ----------
    host : str
    port : int
        The UAV's camera port (5600 + i in the harness).
    intrinsics : CameraIntrinsics
        The camera's calibration; frames of another size are dropped as malformed.

    Attributes
    ----------
    received : int
        Valid frames received.
    skipped : int
        Valid frames superseded by a newer one before :meth:`read` returned.
    connects : int
        Successful connections.
    """

    def __init__(self, host: str, port: int, intrinsics: CameraIntrinsics) -> None:
        self.host = host
        self.port = int(port)
        self.intrinsics = intrinsics
        self._sock: socket.socket | None = None
        self._decoder = FrameDecoder()
        self._size_errors = 0
        self._logged = 0
        self.received = 0
        self.skipped = 0
        self.connects = 0
        self.last_error = ""
        self._last_seq: int | None = None

    @property
    def malformed(self) -> int:
        """Frames dropped: bad stream data plus frames of the wrong size."""
        return self._decoder.malformed + self._size_errors

    @property
    def connected(self) -> bool:
        """True while connected to the server."""
        return self._sock is not None

    def _connect(self, timeout_s: float) -> bool:
        try:
            sock = socket.create_connection((self.host, self.port), timeout=max(timeout_s, 1e-3))
        except OSError as exc:
            self.last_error = f"connect {self.host}:{self.port}: {exc}"
            return False
        sock.setblocking(False)
        with contextlib.suppress(OSError):
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, _RECV)
        self._sock = sock
        self._decoder = _carry_counts(self._decoder)
        self.connects += 1
        return True

    def _disconnect(self, why: str) -> None:
        if self._sock is not None:
            with contextlib.suppress(OSError):
                self._sock.close()
        self._sock = None
        self.last_error = why

    def _note_malformed(self, before: int) -> None:
        if self.malformed > before:
            self.last_error = self._decoder.last_error or self.last_error
            if self._logged == 0 or self.malformed // 100 > self._logged // 100:
                log.warning("camera %s:%d: dropped malformed frame (%d so far): %s", self.host, self.port,
                            self.malformed, self.last_error)
            self._logged = self.malformed

    def _receive(self) -> list[tuple[int, int, np.ndarray]]:
        """Read what is available now; return the valid frames (timestamp_us, seq, image)."""
        assert self._sock is not None
        out = []
        before = self.malformed
        while True:
            try:
                data = self._sock.recv(_RECV)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:
                self._disconnect(f"receive: {exc}")
                break
            if not data:
                self._disconnect("server closed the stream")
                break
            for f in self._decoder.feed(data):
                if f.image.shape != (self.intrinsics.height_px, self.intrinsics.width_px):
                    self._size_errors += 1
                    self._decoder.last_error = (
                        f"frame {f.image.shape[1]}x{f.image.shape[0]} does not match the intrinsics "
                        f"{self.intrinsics.width_px}x{self.intrinsics.height_px}"
                    )
                    continue
                out.append((f.timestamp_us, f.sequence, f.image))
        self._note_malformed(before)
        return out

    def read(self, timeout_s: float) -> Frame | None:
        """The newest frame received, waiting up to ``timeout_s`` seconds for one; None if none came."""
        deadline = time.monotonic() + max(0.0, timeout_s)
        while True:
            remaining = deadline - time.monotonic()
            if self._sock is None and not self._connect(min(max(remaining, 0.0), 0.5)):
                if remaining <= 0:
                    return None
                time.sleep(min(0.02, max(remaining, 0.0)))
                continue
            assert self._sock is not None
            frames = self._receive()
            if frames:
                self.received += len(frames)
                self.skipped += len(frames) - 1
                ts, seq, img = frames[-1]
                self._last_seq = seq
                return Frame(ts / 1e6, seq, img, self.intrinsics)
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            if self._sock is not None:
                with contextlib.suppress(OSError, ValueError):
                    select.select([self._sock], [], [], remaining)

    def close(self) -> None:
        """Close the connection."""
        self._disconnect("closed")

    def __enter__(self) -> SimCameraSource:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


def _carry_counts(old: FrameDecoder) -> FrameDecoder:
    """A fresh decoder (no partial frame) keeping the counters of ``old``."""
    new = FrameDecoder()
    new.frames, new.malformed, new.last_error = old.frames, old.malformed, old.last_error
    return new


class VideoCaptureSource:
    """A real camera (V4L2 device index, device path, file or stream URL) via ``cv2.VideoCapture``.

    A background thread grabs continuously (so the driver's queue never holds stale frames) and
    keeps the newest; :meth:`read` returns it once. Colour frames are converted to grey; frames
    of another size than the intrinsics are dropped and counted in :attr:`malformed`.

    Parameters
    ----------
    device_or_url : int or str
    intrinsics : CameraIntrinsics
    api_preference : int
        ``cv2.CAP_*`` back-end (default: any).

    Attributes
    ----------
    ended : bool
        The source ran out (end of a file, device unplugged); :meth:`read` then returns None.
    """

    def __init__(self, device_or_url: int | str, intrinsics: CameraIntrinsics,
                 api_preference: int = cv2.CAP_ANY) -> None:
        self.intrinsics = intrinsics
        self._cap = cv2.VideoCapture(device_or_url, api_preference)
        if not self._cap.isOpened():
            raise OSError(f"cannot open video source {device_or_url!r}")
        self._cond = threading.Condition()
        self._latest: Frame | None = None
        self._returned_seq = -1
        self._seq = 0
        self.malformed = 0
        self.skipped = 0
        self.ended = False
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="camera-grab", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            ok, img = self._cap.read()
            t = time.monotonic()
            if not ok or img is None:
                with self._cond:
                    self.ended = True
                    self._cond.notify_all()
                return
            if img.ndim == 3:
                img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
            if img.shape != (self.intrinsics.height_px, self.intrinsics.width_px):
                self.malformed += 1
                continue
            with self._cond:
                if self._latest is not None and self._latest.seq > self._returned_seq:
                    self.skipped += 1
                self._latest = Frame(t, self._seq, np.ascontiguousarray(img), self.intrinsics)
                self._seq += 1
                self._cond.notify_all()

    def read(self, timeout_s: float) -> Frame | None:
        """The newest frame not returned before, waiting up to ``timeout_s``; None if none came."""
        deadline = time.monotonic() + max(0.0, timeout_s)
        with self._cond:
            while self._latest is None or self._latest.seq <= self._returned_seq:
                remaining = deadline - time.monotonic()
                if remaining <= 0 or self.ended:
                    return None
                self._cond.wait(remaining)
            self._returned_seq = self._latest.seq
            return self._latest

    def close(self) -> None:
        """Stop grabbing and release the device."""
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._cap.release()

    def __enter__(self) -> VideoCaptureSource:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
