"""The camera stream's framed protocol (harness -> companion, one TCP connection per client).

The byte stream is a sequence of frames, each a fixed 32-byte header followed by its payload.
Header, little-endian (``struct`` format ``<4sBBHQIHHII``)::

    offset size field          meaning
    0      4    magic          b"UAVC"
    4      1    version        1
    5      1    encoding       0 = raw GRAY8 (row-major, width * height bytes), 1 = JPEG (grey or colour)
    6      2    flags          0 (reserved)
    8      8    timestamp_us   exposure time, simulated microseconds since the harness started
    16     4    sequence       per-stream frame counter (wraps at 2^32)
    20     2    width          pixels, 1 .. 8192
    22     2    height         pixels, 1 .. 8192
    24     4    payload_len    bytes that follow the header (<= 64 MiB; raw: exactly width * height)
    28     4    header_crc     CRC-32 (zlib) of bytes 0 .. 27

The server never interleaves frames on a connection. A receiver that meets a bad header (wrong
magic or CRC: the stream is out of step) drops bytes up to the next ``magic`` and counts one
malformed frame; a good header with an unsupported version or encoding, impossible sizes, or a
payload that does not decode to ``width x height`` is skipped whole and counted too. Nothing in
the stream can make the receiver raise.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass

import cv2
import numpy as np

__all__ = [
    "ENCODING_GRAY8",
    "ENCODING_JPEG",
    "HEADER",
    "HEADER_SIZE",
    "MAGIC",
    "MAX_PAYLOAD",
    "VERSION",
    "DecodedFrame",
    "FrameDecoder",
    "FrameHeader",
    "encode_frame",
]

MAGIC = b"UAVC"
VERSION = 1
ENCODING_GRAY8 = 0
ENCODING_JPEG = 1
HEADER = struct.Struct("<4sBBHQIHHII")
HEADER_SIZE = HEADER.size  # 32
MAX_PAYLOAD = 64 * 1024 * 1024
MAX_SIDE = 8192
_ENCODINGS = (ENCODING_GRAY8, ENCODING_JPEG)


@dataclass(frozen=True)
class FrameHeader:
    """A decoded header (see the module docstring)."""

    version: int
    encoding: int
    flags: int
    timestamp_us: int
    sequence: int
    width: int
    height: int
    payload_len: int


@dataclass(frozen=True)
class DecodedFrame:
    """A complete, valid frame: header fields and the grey image (height, width) uint8."""

    timestamp_us: int
    sequence: int
    encoding: int
    image: np.ndarray


def encode_frame(
    timestamp_us: int, sequence: int, image: np.ndarray, encoding: int = ENCODING_GRAY8, jpeg_quality: int = 90
) -> bytes:
    """Header + payload of one frame.

    Parameters
    ----------
    timestamp_us : int
        Simulated time, microseconds, >= 0.
    sequence : int
        Frame counter (taken modulo 2^32).
    image : ndarray of uint8, shape (H, W) (or (H, W, 3) for JPEG)
    encoding : int
        :data:`ENCODING_GRAY8` or :data:`ENCODING_JPEG`.
    jpeg_quality : int
        JPEG quality 0..100.

    Returns
    -------
    bytes
    """
    img = np.asarray(image)
    if img.dtype != np.uint8 or img.ndim not in (2, 3):
        raise ValueError(f"expected a uint8 (H, W) image, got {img.dtype} {img.shape}")
    h, w = img.shape[:2]
    if not (1 <= w <= MAX_SIDE and 1 <= h <= MAX_SIDE):
        raise ValueError(f"image size {w}x{h} out of range")
    if encoding == ENCODING_GRAY8:
        if img.ndim != 2:
            raise ValueError("GRAY8 needs a single-channel image")
        payload = np.ascontiguousarray(img).tobytes()
    elif encoding == ENCODING_JPEG:
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
        if not ok:
            raise ValueError("JPEG encoding failed")
        payload = buf.tobytes()
    else:
        raise ValueError(f"unknown encoding {encoding!r}")
    head = HEADER.pack(MAGIC, VERSION, encoding, 0, int(timestamp_us), int(sequence) & 0xFFFFFFFF, w, h,
                       len(payload), 0)
    crc = zlib.crc32(head[: HEADER_SIZE - 4])
    return head[: HEADER_SIZE - 4] + struct.pack("<I", crc) + payload


class FrameDecoder:
    """Incremental decoder of the frame stream: :meth:`feed` bytes, get complete valid frames.

    Attributes
    ----------
    frames : int
        Valid frames decoded.
    malformed : int
        Frames (or runs of garbage) dropped.
    last_error : str
        Why the last one was dropped ("" if none).
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self.frames = 0
        self.malformed = 0
        self.last_error = ""

    def _drop(self, why: str) -> None:
        self.malformed += 1
        self.last_error = why

    def _resync(self) -> None:
        """Discard up to the next magic after offset 0 (or all but the last 3 bytes)."""
        k = self._buf.find(MAGIC, 1)
        if k < 0:
            del self._buf[: max(0, len(self._buf) - (len(MAGIC) - 1))]
        else:
            del self._buf[:k]

    def feed(self, data: bytes) -> list[DecodedFrame]:
        """Append received bytes; return the frames they complete, in order."""
        self._buf.extend(data)
        out: list[DecodedFrame] = []
        while len(self._buf) >= HEADER_SIZE:
            if self._buf[:4] != MAGIC:
                self._drop(f"bad magic {bytes(self._buf[:4])!r}: stream out of step, resynchronising")
                self._resync()
                continue
            fields = HEADER.unpack_from(self._buf, 0)
            crc = zlib.crc32(bytes(self._buf[: HEADER_SIZE - 4]))
            if crc != fields[9]:
                self._drop(f"header CRC mismatch ({fields[9]:#010x} != {crc:#010x}), resynchronising")
                self._resync()
                continue
            hdr = FrameHeader(*fields[1:9])
            if hdr.payload_len > MAX_PAYLOAD:
                self._drop(f"payload_len {hdr.payload_len} > {MAX_PAYLOAD}, resynchronising")
                self._resync()
                continue
            total = HEADER_SIZE + hdr.payload_len
            if len(self._buf) < total:
                break
            payload = bytes(self._buf[HEADER_SIZE:total])
            del self._buf[:total]
            frame = self._decode(hdr, payload)
            if frame is not None:
                self.frames += 1
                out.append(frame)
        return out

    def _decode(self, hdr: FrameHeader, payload: bytes) -> DecodedFrame | None:
        if hdr.version != VERSION:
            self._drop(f"unsupported version {hdr.version} (expected {VERSION})")
            return None
        if hdr.encoding not in _ENCODINGS:
            self._drop(f"unknown encoding {hdr.encoding}")
            return None
        if not (1 <= hdr.width <= MAX_SIDE and 1 <= hdr.height <= MAX_SIDE):
            self._drop(f"impossible size {hdr.width}x{hdr.height}")
            return None
        if hdr.encoding == ENCODING_GRAY8:
            if len(payload) != hdr.width * hdr.height:
                self._drop(f"GRAY8 payload of {len(payload)} bytes for {hdr.width}x{hdr.height}")
                return None
            img = np.frombuffer(payload, dtype=np.uint8).reshape(hdr.height, hdr.width)
        else:
            img = cv2.imdecode(np.frombuffer(payload, dtype=np.uint8), cv2.IMREAD_GRAYSCALE)
            if img is None:
                self._drop("JPEG payload does not decode")
                return None
            if img.shape != (hdr.height, hdr.width):
                self._drop(f"JPEG decodes to {img.shape[1]}x{img.shape[0]}, header says {hdr.width}x{hdr.height}")
                return None
        return DecodedFrame(hdr.timestamp_us, hdr.sequence, hdr.encoding, img)
