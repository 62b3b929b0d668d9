"""The observation-sharing message: one authenticated, versioned UDP datagram.

A :class:`ShareMessage` carries the paper's three parts of a shared observation (target status and
position with the detecting UAV's id, the latest explored cell with its explorer's id, all explored
cells) plus the sender's position and altitude for UAV-to-UAV avoidance. :func:`encode` turns it into
one datagram, :func:`decode` turns a datagram back into a message or raises :class:`MeshDecodeError`
(and nothing else) with a :class:`DecodeReason`.

Wire format, version 2 (little-endian, 39-byte header, then the explored-cell set, then the tag)::

    offset size  field
     0     u8    version (= 2)
     1     u8    flags: bit 0 target detected, bit 1 latest cell present, bit 2 cell set run-length coded;
                 other bits 0
     2     u8    sender id (0 .. 254)
     3     u8    detector id (0 .. 254; 255 = none, exactly when no target is detected)
     4     u8    explorer id of the latest cell (0 .. 254; 255 = none, exactly when no latest cell)
     5     u64   mission: the mission's identity (:func:`mission_tag` of ``mesh.mission_id``)
    13     u64   sequence number (per sender, increasing; 64 bits never wrap)
    21     u32   timestamp, mission time in ms
    25     i16   target x, cm (world ENU)  } 0 when no target is detected
    27     i16   target y, cm              }
    29     u16   latest explored cell id (0 when none)
    31     i16   sender x, cm
    33     i16   sender y, cm
    35     i16   sender altitude, cm
    37     u16   n_cells: cells of the sender's exploration grid (checked against the receiver's)
    39     ...   explored cells: raw bitset (ceil(n_cells / 8) bytes, cell i = bit i % 8 of byte i // 8,
                 padding bits 0) or, with flag bit 2, runs of alternately unexplored / explored cells
                 (first run unexplored, may be 0; the others > 0; they sum to n_cells) as LEB128 varints
    -16    16    tag: HMAC-SHA256 under the team key of every preceding byte, truncated to 16 bytes

Version 1 had no mission and 32-bit sequences: a recording of an earlier mission under the same key was
accepted (its timestamps fall inside the new mission's), and a sender's sequence wrapped into "replayed".

Positions are fixed-point centimetres (range +-327.67 m, resolution 1 cm); the timestamp is mission time
in milliseconds (up to ~49.7 days). The encoder picks whichever cell coding is shorter (raw on a tie),
so a datagram is at most ``39 + ceil(n_cells / 8) + 16`` bytes: 75 bytes on scenario one's 156 cells,
102 bytes on scenario two's 374 cells, and :data:`MAX_DATAGRAM_BYTES` (1200) allows grids up to 9160
cells. The encoding is canonical: one message has exactly one datagram (a bitset where the run lengths are
shorter, or run lengths that are not, is ``malformed``), and every byte of a datagram is checked on decoding.

Decoding checks, in order: the length (``truncated`` / ``oversized``), the version byte
(``bad_version``), the tag in constant time (``forged``), then the content (``malformed``,
``grid_mismatch``, ``other_mission``). Replayed, duplicate, stale and future messages are the business of
:class:`companion.mesh_link.guard.ReplayGuard`, which raises the same :class:`MeshDecodeError`; it is the one
error type of every rejection.

The team key is read from ``mesh.key_file`` by :func:`load_key`.
"""

from __future__ import annotations

import hashlib
import hmac
import math
import struct
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path

import numpy as np

__all__ = [
    "HEADER_BYTES",
    "MAX_CELLS",
    "MAX_DATAGRAM_BYTES",
    "MIN_DATAGRAM_BYTES",
    "MIN_KEY_BYTES",
    "NO_ID",
    "TAG_BYTES",
    "VERSION",
    "DecodeReason",
    "MeshDecodeError",
    "MeshKeyError",
    "ShareMessage",
    "decode",
    "encode",
    "encoded_size",
    "load_key",
    "mission_tag",
]

#: Wire-format version written in byte 0.
VERSION = 2
#: Largest datagram sent or accepted, bytes (the usual safe UDP payload over any path MTU).
MAX_DATAGRAM_BYTES = 1200
#: Bytes of the truncated HMAC-SHA256 tag.
TAG_BYTES = 16
#: Shortest team key accepted, bytes (128 bits).
MIN_KEY_BYTES = 16
#: Id meaning "none" in the detector / explorer id bytes; UAV ids are 0 .. 254.
NO_ID = 255

_HEADER = struct.Struct("<BBBBBQQIhhHhhhH")
#: Bytes of the fixed header.
HEADER_BYTES = _HEADER.size
#: Shortest well-formed datagram, bytes (one byte of cell set).
MIN_DATAGRAM_BYTES = HEADER_BYTES + 1 + TAG_BYTES
#: Largest grid whose raw bitset still fits in one datagram.
MAX_CELLS = min(0xFFFF, (MAX_DATAGRAM_BYTES - HEADER_BYTES - TAG_BYTES) * 8)

_F_DETECTED = 0x01
_F_LATEST = 0x02
_F_RLE = 0x04
_F_KNOWN = _F_DETECTED | _F_LATEST | _F_RLE

_I16_MIN, _I16_MAX = -(2**15), 2**15 - 1
_U32_MAX = 2**32 - 1
_U64_MAX = 2**64 - 1


class DecodeReason(StrEnum):
    """Why a datagram was rejected (the values compare equal to plain strings, e.g. ``"forged"``)."""

    #: Shorter than the shortest well-formed datagram.
    TRUNCATED = "truncated"
    #: Longer than :data:`MAX_DATAGRAM_BYTES`.
    OVERSIZED = "oversized"
    #: Unknown version byte.
    BAD_VERSION = "bad_version"
    #: The tag does not match: wrong key or altered bytes.
    FORGED = "forged"
    #: Authentic but not a well-formed message (bad flags, ids, cell set ...).
    MALFORMED = "malformed"
    #: The sender's grid has a different number of cells than the receiver's.
    GRID_MISMATCH = "grid_mismatch"
    #: Sequence number older than the replay window (raised by the replay guard).
    REPLAYED = "replayed"
    #: Sequence number already received within the replay window (raised by the replay guard).
    DUPLICATE = "duplicate"
    #: Timestamp older than the allowed age vs the receiver's clock (raised by the replay guard).
    STALE = "stale"
    #: Authentic message from an id outside the team (raised by the receiver).
    UNKNOWN_SENDER = "unknown_sender"
    #: Authentic message of another mission under the same team key (a recording replayed).
    OTHER_MISSION = "other_mission"
    #: Timestamp ahead of the receiver's clock by more than the allowed skew (raised by the replay guard).
    FUTURE = "future"


class MeshDecodeError(ValueError):
    """A datagram rejected by the codec, the replay guard or the receiver.

    Parameters
    ----------
    reason : DecodeReason or str
        Why (see :class:`DecodeReason`).
    detail : str
        Human-readable detail.

    Attributes
    ----------
    reason : DecodeReason
    detail : str
    """

    def __init__(self, reason: DecodeReason | str, detail: str = "") -> None:
        self.reason = DecodeReason(reason)
        self.detail = detail
        super().__init__(f"{self.reason.value}: {detail}" if detail else self.reason.value)


class MeshKeyError(ValueError):
    """A missing, unreadable, empty or too short team key file."""


@dataclass(frozen=True)
class ShareMessage:
    """One shared observation of a UAV.

    Parameters
    ----------
    sender_id : int
        UAV index of the sender, 0 .. 254.
    sequence : int
        Per-sender sequence number, 0 .. 2**64 - 1 (:class:`~companion.mesh_link.link.MeshLink` stamps it).
    timestamp_s : float
        Mission time of the message, s (>= 0, sent with 1 ms resolution).
    n_cells : int
        Cells of the sender's exploration grid (``ExplorationGrid.n_cells``), 1 .. :data:`MAX_CELLS`.
    explored : frozenset of int
        Ids of every cell explored so far (by the sender or learnt from the team), each < ``n_cells``.
    target_detected : bool
        Target status: ``False`` none, ``True`` detected.
    target_x_m, target_y_m : float
        World position of the detected target, m (0 when none; sent with 1 cm resolution).
    detector_id : int or None
        Id of the UAV that detected the target (``None`` exactly when not detected).
    latest_cell : int or None
        Id of the latest explored cell (``None``: none yet).
    explorer_id : int or None
        Id of the UAV that explored ``latest_cell`` (``None`` exactly when ``latest_cell`` is).
    x_m, y_m, altitude_m : float
        Sender's world position and altitude above the floor, m (1 cm resolution, +-327.67 m).
    mission : int
        The mission's identity, 0 .. 2**64 - 1 (:func:`mission_tag`; the link stamps it).

    Raises
    ------
    ValueError
        For an id, count, cell or value out of range, or an inconsistent detection / latest cell.
    """

    sender_id: int
    sequence: int = 0
    timestamp_s: float = 0.0
    n_cells: int = 1
    explored: frozenset[int] = field(default_factory=frozenset)
    target_detected: bool = False
    target_x_m: float = 0.0
    target_y_m: float = 0.0
    detector_id: int | None = None
    latest_cell: int | None = None
    explorer_id: int | None = None
    x_m: float = 0.0
    y_m: float = 0.0
    altitude_m: float = 0.0
    mission: int = 0

    def __post_init__(self) -> None:
        if not isinstance(self.explored, frozenset):
            object.__setattr__(self, "explored", frozenset(int(c) for c in self.explored))
        _check_id("sender_id", self.sender_id)
        if not 0 <= self.sequence <= _U64_MAX:
            raise ValueError(f"sequence must be within 0 .. 2**64 - 1, got {self.sequence}")
        if not 0 <= self.mission <= _U64_MAX:
            raise ValueError(f"mission must be within 0 .. 2**64 - 1, got {self.mission}")
        if not 0.0 <= self.timestamp_s <= _U32_MAX / 1000:
            raise ValueError(f"timestamp_s must be within 0 .. {_U32_MAX / 1000} s, got {self.timestamp_s}")
        if not 1 <= self.n_cells <= MAX_CELLS:
            raise ValueError(f"n_cells must be within 1 .. {MAX_CELLS}, got {self.n_cells}")
        if self.explored and not (min(self.explored) >= 0 and max(self.explored) < self.n_cells):
            raise ValueError(f"explored cell ids must be within 0 .. {self.n_cells - 1}")
        if self.target_detected:
            if self.detector_id is None:
                raise ValueError("a detected target needs its detector_id")
            _check_id("detector_id", self.detector_id)
        elif self.detector_id is not None or self.target_x_m != 0.0 or self.target_y_m != 0.0:
            raise ValueError("without a detected target, detector_id must be None and the target position 0")
        if self.latest_cell is None:
            if self.explorer_id is not None:
                raise ValueError("explorer_id must be None without a latest_cell")
        else:
            if not 0 <= self.latest_cell < self.n_cells:
                raise ValueError(f"latest_cell must be within 0 .. {self.n_cells - 1}, got {self.latest_cell}")
            if self.explorer_id is None:
                raise ValueError("a latest_cell needs its explorer_id")
            _check_id("explorer_id", self.explorer_id)
        for name in ("target_x_m", "target_y_m", "x_m", "y_m", "altitude_m"):
            _to_cm(name, getattr(self, name))

    def explored_mask(self) -> np.ndarray:
        """The explored set as a boolean array over the grid.

        Returns
        -------
        ndarray of bool, shape (n_cells,)
        """
        mask = np.zeros(self.n_cells, dtype=bool)
        if self.explored:
            mask[np.fromiter(self.explored, dtype=np.int64, count=len(self.explored))] = True
        return mask


def mission_tag(mission_id: str) -> int:
    """The 64-bit mission identity of a mission id (the first 8 bytes of its SHA-256, little-endian); 0 for ``""``
    (no mission given: then only the key, the sequence window and the timestamps tell missions apart)."""
    if not mission_id:
        return 0
    return int.from_bytes(hashlib.sha256(mission_id.encode("utf-8")).digest()[:8], "little")


def _check_id(name: str, value: int) -> None:
    if isinstance(value, bool) or not 0 <= value < NO_ID:
        raise ValueError(f"{name} must be within 0 .. {NO_ID - 1}, got {value!r}")


def _to_cm(name: str, value_m: float) -> int:
    if not math.isfinite(value_m):
        raise ValueError(f"{name} must be finite, got {value_m!r}")
    cm = round(value_m * 100.0)
    if not _I16_MIN <= cm <= _I16_MAX:
        raise ValueError(f"{name} = {value_m} m is out of the encodable range +-327.67 m")
    return cm


def _check_key(key: bytes) -> bytes:
    if not isinstance(key, bytes | bytearray | memoryview):
        raise TypeError(f"key must be bytes, got {type(key).__name__}")
    key = bytes(key)
    if len(key) < MIN_KEY_BYTES:
        raise ValueError(f"key must be at least {MIN_KEY_BYTES} bytes, got {len(key)}")
    return key


def _tag(key: bytes, body: bytes | memoryview) -> bytes:
    return hmac.new(key, body, hashlib.sha256).digest()[:TAG_BYTES]


# ---------------------------------------------------------------------------------------------------------
# cell set


def _runs(mask: np.ndarray) -> np.ndarray:
    """Run lengths alternately unexplored / explored, the first unexplored (possibly 0)."""
    change = np.flatnonzero(mask[1:] != mask[:-1]) + 1
    bounds = np.concatenate(([0], change, [mask.size]))
    runs = np.diff(bounds)
    if mask[0]:
        runs = np.concatenate(([0], runs))
    return runs


def _varint_bytes(runs: np.ndarray) -> int:
    return int(runs.size + np.count_nonzero(runs >= 0x80) + np.count_nonzero(runs >= 0x4000))


def _rle_encode(runs: np.ndarray) -> bytes:
    out = bytearray()
    for r in runs.tolist():
        while r >= 0x80:
            out.append((r & 0x7F) | 0x80)
            r >>= 7
        out.append(r)
    return bytes(out)


def _rle_decode(data: memoryview, n_cells: int) -> np.ndarray:
    mask = np.zeros(n_cells, dtype=bool)
    pos = 0
    value = False
    i = 0
    first = True
    while i < len(data):
        run = shift = 0
        while True:
            if i >= len(data) or shift > 14:
                raise MeshDecodeError(DecodeReason.MALFORMED, "bad run-length varint")
            b = data[i]
            i += 1
            run |= (b & 0x7F) << shift
            shift += 7
            if not b & 0x80:
                break
        if b == 0 and shift > 7:
            raise MeshDecodeError(DecodeReason.MALFORMED, "overlong run-length varint")
        if run == 0 and not first:
            raise MeshDecodeError(DecodeReason.MALFORMED, "empty run after the first")
        if pos + run > n_cells:
            raise MeshDecodeError(DecodeReason.MALFORMED, "runs exceed n_cells")
        if value:
            mask[pos:pos + run] = True
        pos += run
        value = not value
        first = False
    if pos != n_cells:
        raise MeshDecodeError(DecodeReason.MALFORMED, f"runs cover {pos} of {n_cells} cells")
    return mask


def _encode_cells(mask: np.ndarray) -> tuple[bool, bytes]:
    raw_bytes = (mask.size + 7) // 8
    runs = _runs(mask)
    if _varint_bytes(runs) < raw_bytes:
        return True, _rle_encode(runs)
    return False, np.packbits(mask, bitorder="little").tobytes()


# ---------------------------------------------------------------------------------------------------------
# codec


def encode(message: ShareMessage, key: bytes) -> bytes:
    """Encode a message as one authenticated datagram.

    Parameters
    ----------
    message : ShareMessage
        The message (validated when it was built).
    key : bytes
        Team key, at least :data:`MIN_KEY_BYTES` bytes.

    Returns
    -------
    bytes
        The datagram, at most ``39 + ceil(n_cells / 8) + 16`` <= :data:`MAX_DATAGRAM_BYTES` bytes.

    Raises
    ------
    ValueError
        For a too short key.
    TypeError
        For a key that is not bytes.
    """
    key = _check_key(key)
    m = message
    rle, cells = _encode_cells(m.explored_mask())
    flags = (_F_DETECTED if m.target_detected else 0) | (_F_LATEST if m.latest_cell is not None else 0) | (
        _F_RLE if rle else 0)
    header = _HEADER.pack(
        VERSION, flags, m.sender_id,
        NO_ID if m.detector_id is None else m.detector_id,
        NO_ID if m.explorer_id is None else m.explorer_id,
        m.mission, m.sequence, round(m.timestamp_s * 1000.0),
        _to_cm("target_x_m", m.target_x_m), _to_cm("target_y_m", m.target_y_m),
        0 if m.latest_cell is None else m.latest_cell,
        _to_cm("x_m", m.x_m), _to_cm("y_m", m.y_m), _to_cm("altitude_m", m.altitude_m),
        m.n_cells,
    )
    body = header + cells
    return body + _tag(key, body)


def encoded_size(message: ShareMessage) -> int:
    """Bytes of the datagram :func:`encode` makes of ``message`` (no key needed)."""
    return HEADER_BYTES + len(_encode_cells(message.explored_mask())[1]) + TAG_BYTES


def decode(data: bytes | bytearray | memoryview, key: bytes, *, grid_cells: int | None = None,
           mission: int | None = None) -> ShareMessage:
    """Decode and authenticate one datagram.

    Parameters
    ----------
    data : bytes-like
        The datagram.
    key : bytes
        Team key, at least :data:`MIN_KEY_BYTES` bytes.
    grid_cells : int, optional
        Cells of the receiver's exploration grid; the message's ``n_cells`` must equal it.
    mission : int, optional
        The receiver's mission (:func:`mission_tag`); the message's must equal it.

    Returns
    -------
    ShareMessage

    Raises
    ------
    MeshDecodeError
        For any datagram that is not an authentic, well-formed message, with ``reason`` one of
        ``truncated``, ``oversized``, ``bad_version``, ``forged``, ``malformed``, ``grid_mismatch``,
        ``other_mission``.
        No other exception escapes for any ``data`` (a bad ``key`` raises ``ValueError`` / ``TypeError``).
    """
    key = _check_key(key)
    try:
        view = memoryview(data).cast("B")
    except (TypeError, ValueError) as e:  # not bytes-like; a released memoryview
        raise MeshDecodeError(DecodeReason.MALFORMED, f"not a datagram: {type(data).__name__}: {e}") from None
    n = len(view)
    if n < MIN_DATAGRAM_BYTES:
        raise MeshDecodeError(DecodeReason.TRUNCATED, f"{n} bytes < {MIN_DATAGRAM_BYTES}")
    if n > MAX_DATAGRAM_BYTES:
        raise MeshDecodeError(DecodeReason.OVERSIZED, f"{n} bytes > {MAX_DATAGRAM_BYTES}")
    if view[0] != VERSION:
        raise MeshDecodeError(DecodeReason.BAD_VERSION, f"version {view[0]}, expected {VERSION}")
    body = view[:-TAG_BYTES]
    if not hmac.compare_digest(_tag(key, body), view[-TAG_BYTES:]):
        raise MeshDecodeError(DecodeReason.FORGED, "tag mismatch")
    try:
        return _parse(body, grid_cells, mission)
    except MeshDecodeError:
        raise
    except (ValueError, OverflowError, struct.error) as e:  # field checks of ShareMessage
        raise MeshDecodeError(DecodeReason.MALFORMED, str(e)) from None


def _parse(body: memoryview, grid_cells: int | None, mission: int | None) -> ShareMessage:
    (_, flags, sender, detector, explorer, m_id, seq, t_ms, tx, ty, latest, x, y, alt,
     n_cells) = _HEADER.unpack_from(body)
    if flags & ~_F_KNOWN:
        raise MeshDecodeError(DecodeReason.MALFORMED, f"unknown flags 0x{flags:02x}")
    if not 1 <= n_cells <= MAX_CELLS:
        raise MeshDecodeError(DecodeReason.MALFORMED, f"n_cells = {n_cells}")
    if grid_cells is not None and n_cells != grid_cells:
        raise MeshDecodeError(DecodeReason.GRID_MISMATCH, f"sender grid {n_cells} cells, receiver {grid_cells}")
    if mission is not None and m_id != mission:
        raise MeshDecodeError(DecodeReason.OTHER_MISSION, f"mission {m_id:016x}, receiver {mission:016x}")
    detected = bool(flags & _F_DETECTED)
    if not detected and (detector != NO_ID or tx or ty):
        raise MeshDecodeError(DecodeReason.MALFORMED, "target fields set without a detection")
    has_latest = bool(flags & _F_LATEST)
    if not has_latest and (explorer != NO_ID or latest):
        raise MeshDecodeError(DecodeReason.MALFORMED, "latest-cell fields set without a latest cell")
    cells = body[HEADER_BYTES:]
    if flags & _F_RLE:
        mask = _rle_decode(cells, n_cells)
        if len(cells) >= (n_cells + 7) // 8:
            raise MeshDecodeError(DecodeReason.MALFORMED, "run-length coding not shorter than the bitset")
    else:
        if len(cells) != (n_cells + 7) // 8:
            raise MeshDecodeError(DecodeReason.MALFORMED, f"bitset of {len(cells)} bytes for {n_cells} cells")
        bits = np.unpackbits(np.frombuffer(cells, dtype=np.uint8), bitorder="little")
        if bits[n_cells:].any():
            raise MeshDecodeError(DecodeReason.MALFORMED, "bitset padding bits set")
        mask = bits[:n_cells].astype(bool)
        if _varint_bytes(_runs(mask)) < len(cells):
            raise MeshDecodeError(DecodeReason.MALFORMED, "bitset where the run-length coding is shorter")
    return ShareMessage(
        sender_id=sender, sequence=seq, timestamp_s=t_ms / 1000.0, n_cells=n_cells,
        explored=frozenset(np.flatnonzero(mask).tolist()),
        target_detected=detected,
        target_x_m=tx / 100.0, target_y_m=ty / 100.0,
        detector_id=detector if detected else None,
        latest_cell=latest if has_latest else None,
        explorer_id=explorer if has_latest else None,
        x_m=x / 100.0, y_m=y / 100.0, altitude_m=alt / 100.0, mission=m_id,
    )


# ---------------------------------------------------------------------------------------------------------
# key


def load_key(path: str | Path) -> bytes:
    """Load the team key from a key file.

    The file holds either the key as hexadecimal text (surrounding whitespace ignored), e.g. made with
    ``openssl rand -hex 32 > mesh.key``, or the raw key bytes as they are, e.g. made with
    ``head -c 32 /dev/urandom > mesh.key``. Keep it readable by its owner only (``chmod 600``).

    Parameters
    ----------
    path : str or Path
        The key file (``mesh.key_file`` of the configuration).

    Returns
    -------
    bytes
        The key, at least :data:`MIN_KEY_BYTES` bytes.

    Raises
    ------
    MeshKeyError
        For a missing or unreadable file, an empty file or a key shorter than :data:`MIN_KEY_BYTES` bytes.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise MeshKeyError(f"mesh key file {path}: no such file") from None
    except OSError as e:
        raise MeshKeyError(f"mesh key file {path}: cannot read it: {e.strerror or e}") from None
    text = raw.strip()
    if not text:
        raise MeshKeyError(f"mesh key file {path}: empty")
    key = raw
    if len(text) % 2 == 0 and all(c in b"0123456789abcdefABCDEF" for c in text):
        key = bytes.fromhex(text.decode("ascii"))
    if len(key) < MIN_KEY_BYTES:
        raise MeshKeyError(
            f"mesh key file {path}: key of {len(key)} bytes is too short, need at least {MIN_KEY_BYTES} bytes "
            f"(e.g. openssl rand -hex 32 > {path.name})"
        )
    return key
