"""What a mesh link knows of its team: the datagram counters and the peer table's records.

:class:`MeshCounters` counts every datagram a :class:`~companion.mesh_link.link.MeshLink` reads, sends or
rejects (by :class:`~companion.mesh_link.codec.DecodeReason`); :class:`PeerInfo` is the snapshot of one peer
that :meth:`~companion.mesh_link.link.MeshLink.peers` hands out, :class:`PeerRecord` the table's entry it is
taken from (its two latest messages for the double-check, the cells already handed out).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Literal

from companion.mesh_link.codec import DecodeReason, ShareMessage

__all__ = ["MeshCounters", "PeerInfo", "PeerRecord", "PeerStatus"]

PeerStatus = Literal["live", "lost", "unknown"]

_MALFORMED_REASONS = {
    DecodeReason.TRUNCATED, DecodeReason.OVERSIZED, DecodeReason.BAD_VERSION, DecodeReason.MALFORMED,
    DecodeReason.GRID_MISMATCH, DecodeReason.UNKNOWN_SENDER,
}


@dataclass
class MeshCounters:
    """Datagram counters of a :class:`~companion.mesh_link.link.MeshLink`.

    Attributes
    ----------
    received : int
        Datagrams read from the socket (or given to :meth:`~companion.mesh_link.link.MeshLink.receive_datagram`).
    applied : int
        Messages accepted and applied to the peer table.
    dropped : int
        Datagrams rejected, whatever the reason (``received = applied + dropped``; ``flooded`` ones were never read).
    forged : int
        Rejected: the tag does not match (wrong key or altered bytes).
    duplicate : int
        Rejected: sequence already received within the replay window.
    late : int
        Rejected: stale timestamp, or one too far ahead of the receiver's clock.
    replayed : int
        Rejected: sequence below the replay window.
    malformed : int
        Rejected: truncated, oversized, bad version, malformed content, grid mismatch or unknown sender.
    own : int
        Rejected: this link's own messages heard back (broadcast / multicast loop).
    other_mission : int
        Rejected: authentic, of another mission under the same key (a recording replayed).
    flooded : int
        Dropped unread: the oldest of a source address's full queue (a flood from that address).
    sent : int
        Datagrams sent (one per destination and message).
    resent : int
        Detection repeats and acknowledgements published (each also counted in ``sent``).
    send_errors : int
        Datagrams that could not be sent (unresolvable host, unreachable network ...).
    by_reason : dict of str to int
        Rejections by :class:`~companion.mesh_link.codec.DecodeReason` value (and ``"own"``).
    """

    received: int = 0
    applied: int = 0
    dropped: int = 0
    forged: int = 0
    duplicate: int = 0
    late: int = 0
    replayed: int = 0
    malformed: int = 0
    own: int = 0
    other_mission: int = 0
    flooded: int = 0
    sent: int = 0
    resent: int = 0
    send_errors: int = 0
    by_reason: dict[str, int] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """The counters as a plain dict (for logs)."""
        return dataclasses.asdict(self)

    def count_rejection(self, reason: DecodeReason) -> None:
        """Count one datagram rejected for ``reason`` (in ``dropped``, ``by_reason`` and its own counter)."""
        self.dropped += 1
        self.by_reason[reason.value] = self.by_reason.get(reason.value, 0) + 1
        if reason == DecodeReason.FORGED:
            self.forged += 1
        elif reason == DecodeReason.DUPLICATE:
            self.duplicate += 1
        elif reason == DecodeReason.REPLAYED:
            self.replayed += 1
        elif reason in (DecodeReason.STALE, DecodeReason.FUTURE):
            self.late += 1
        elif reason == DecodeReason.OTHER_MISSION:
            self.other_mission += 1
        elif reason in _MALFORMED_REASONS:
            self.malformed += 1



@dataclass(frozen=True)
class PeerInfo:
    """A snapshot of one peer of the table.

    Attributes
    ----------
    peer_id : int
        The peer's UAV index.
    address : tuple of (str, int)
        Source address of its latest message.
    first_heard_s, last_heard_s : float
        Receiver clock at its first and latest accepted message, s.
    live : bool
        Heard within the peer timeout.
    messages : int
        Messages accepted from it.
    latest : ShareMessage
        Its latest message (highest sequence).
    acked_detection : bool
        It has sent a message with ``target_detected`` set.
    """

    peer_id: int
    address: tuple[str, int]
    first_heard_s: float
    last_heard_s: float
    live: bool
    messages: int
    latest: ShareMessage
    acked_detection: bool


@dataclass
class PeerRecord:
    """One peer of the table: where it was heard, when, its two latest messages and the cells handed out."""

    address: tuple[str, int]
    first_heard_s: float
    last_heard_s: float
    latest: ShareMessage
    previous: ShareMessage | None = None
    messages: int = 1
    acked_detection: bool = False
    delivered: set[int] = field(default_factory=set)
