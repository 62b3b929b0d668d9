"""Reading a flight log back, also one a crashed process left: :func:`read_flight_log` and
:func:`recover_flight_log`."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["FlightLogContents", "LoggedMessage", "read_flight_log", "recover_flight_log"]


@dataclasses.dataclass(frozen=True)
class LoggedMessage:
    """One message read back: topic, schema name, log time (ns) and the decoded message.

    ``message`` is a dict for JSON channels and a protobuf message for Foxglove schemas.
    """

    topic: str
    schema: str
    log_time_ns: int
    message: Any


@dataclasses.dataclass
class FlightLogContents:
    """What :func:`read_flight_log` found: messages in file order, metadata by name, and whether the file ended
    early (a crash: no summary, an unfinished last chunk)."""

    messages: list[LoggedMessage]
    metadata: dict[str, dict[str, str]]
    attachments: dict[str, bytes]
    truncated: bool

    def topic(self, topic: str) -> list[LoggedMessage]:
        """The messages on one topic."""
        return [m for m in self.messages if m.topic == topic]


def read_flight_log(path: str | Path) -> FlightLogContents:
    """Read a flight log, also one left by a crashed process (stream reading up to the first broken record).

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    FlightLogContents
    """
    from mcap.records import Attachment, Channel, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader
    from mcap_protobuf.decoder import DecoderFactory

    schemas: dict[int, Any] = {}
    channels: dict[int, Any] = {}
    decoders: dict[int, Callable[[bytes], Any]] = {}
    factory = DecoderFactory()
    out = FlightLogContents([], {}, {}, truncated=False)
    with Path(path).open("rb") as f:
        try:
            for rec in StreamReader(f, skip_magic=False, emit_chunks=False).records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                elif isinstance(rec, Metadata):
                    out.metadata[rec.name] = dict(rec.metadata)
                elif isinstance(rec, Attachment):
                    out.attachments[rec.name] = bytes(rec.data)
                elif isinstance(rec, Message):
                    ch = channels[rec.channel_id]
                    sc = schemas.get(ch.schema_id)
                    if ch.message_encoding == "json":
                        msg = json.loads(rec.data)
                    else:
                        if ch.schema_id not in decoders:
                            decoders[ch.schema_id] = factory.decoder_for(ch.message_encoding, sc)
                        msg = decoders[ch.schema_id](rec.data)
                    out.messages.append(LoggedMessage(ch.topic, sc.name if sc else "", rec.log_time, msg))
        except Exception:  # a crashed file ends in an unfinished chunk or a cut record
            out.truncated = True
    return out


def recover_flight_log(src: str | Path, dst: str | Path) -> int:
    """Rewrite a (possibly crashed) flight log into a complete, indexed MCAP file.

    Parameters
    ----------
    src, dst : str or Path
        The damaged file and the file to write.

    Returns
    -------
    int
        Number of messages recovered.
    """
    from mcap.records import Channel, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader
    from mcap.writer import Writer

    n = 0
    with Path(src).open("rb") as f, Path(dst).open("wb") as g:
        w = Writer(g)
        w.start(profile="", library="uav_search.flightlog.recover")
        schema_map: dict[int, int] = {}
        channel_map: dict[int, int] = {}
        pending: dict[int, Any] = {}
        try:
            for rec in StreamReader(f, emit_chunks=False).records:
                if isinstance(rec, Schema):
                    schema_map[rec.id] = w.register_schema(rec.name, rec.encoding, rec.data)
                elif isinstance(rec, Channel):
                    pending[rec.id] = rec
                    channel_map[rec.id] = w.register_channel(rec.topic, rec.message_encoding,
                                                             schema_map.get(rec.schema_id, 0), dict(rec.metadata))
                elif isinstance(rec, Metadata):
                    w.add_metadata(rec.name, dict(rec.metadata))
                elif isinstance(rec, Message):
                    w.add_message(channel_map[rec.channel_id], rec.log_time, rec.data, rec.publish_time, rec.sequence)
                    n += 1
        except Exception:  # stop at the damage
            pass
        w.finish()
    return n

