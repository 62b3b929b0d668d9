"""Read an MCAP file while it is still being written: the messages it gained since the last look.

The live view (:mod:`sitl_harness.live`) follows each companion's flight log with a :class:`McapTail` while the
companion writes it; a replay (:mod:`sitl_harness.replay`) reads finished files with the same reader. It is a
module of its own because it knows MCAP's record framing and nothing of Foxglove, the scene or the harness.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType

from mcap.exceptions import EndOfFile
from mcap.records import Channel, Footer, Message, Schema
from mcap.stream_reader import StreamReader

__all__ = ["LogRecord", "McapTail"]

_MAGIC_BYTES = 8
_HEADER_BYTES = 9  # opcode u8 + length u64


@dataclass(frozen=True)
class LogRecord:
    """One message of an MCAP file as written: topic, schema (None: schemaless), encoding, bytes, log time."""

    topic: str
    schema: Schema | None
    message_encoding: str
    data: bytes
    log_time_ns: int


class McapTail:
    """The messages an MCAP file gained since the last :meth:`poll`; the file may still be written (a context
    manager: the file is closed on exit).

    Only whole records are read (a record is an opcode byte, a little-endian u64 length and its content); a
    record cut by the writer waits for the next poll. Chunks are unpacked by the ``mcap`` stream reader.

    Parameters
    ----------
    path : Path

    Raises
    ------
    OSError
        When the file cannot be opened.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.finished = False  # the footer was read
        self._file = path.open("rb")
        self._offset = 0
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}

    def poll(self) -> list[LogRecord]:
        """The new messages, in file order."""
        if self.finished:
            return []
        self._file.seek(self._offset)
        data = self._file.read()
        start = _MAGIC_BYTES if self._offset == 0 else 0
        end = start
        while end + _HEADER_BYTES <= len(data):
            length = int.from_bytes(data[end + 1:end + _HEADER_BYTES], "little")
            if end + _HEADER_BYTES + length > len(data):
                break
            end += _HEADER_BYTES + length
        if end == start:
            return []
        self._offset += end
        out: list[LogRecord] = []
        try:
            for rec in StreamReader(io.BytesIO(data[start:end]), skip_magic=True, emit_chunks=False).records:
                if isinstance(rec, Schema):
                    self._schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    self._channels[rec.id] = rec
                elif isinstance(rec, Message):
                    ch = self._channels[rec.channel_id]
                    out.append(LogRecord(ch.topic, self._schemas.get(ch.schema_id), ch.message_encoding,
                                         bytes(rec.data), rec.log_time))
                elif isinstance(rec, Footer):
                    self.finished = True
        except EndOfFile:  # the end of the whole records read (after a footer: the closing magic)
            pass
        return out

    def close(self) -> None:
        """Close the file."""
        self._file.close()

    def __enter__(self) -> McapTail:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
