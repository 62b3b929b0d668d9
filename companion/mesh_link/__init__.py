"""Observation sharing between the UAVs of the team: the message codec and the UDP transport.

:class:`ShareMessage` is one UAV's shared observation (target status, latest explored cell, all explored
cells, its position); :func:`encode` / :func:`decode` make it one authenticated datagram (HMAC-SHA256
under the team key of :func:`load_key`); :class:`ReplayGuard` rejects replayed and stale messages;
:class:`MeshLink` sends and receives them over UDP with the peer table, the paper's double-check of
explored cells and the repeat of a detection until acknowledged. Every rejection is a
:class:`MeshDecodeError` with a :class:`DecodeReason`.
"""

from companion.mesh_link.codec import (
    MAX_DATAGRAM_BYTES,
    MIN_KEY_BYTES,
    VERSION,
    DecodeReason,
    MeshDecodeError,
    MeshKeyError,
    ShareMessage,
    decode,
    encode,
    encoded_size,
    load_key,
    mission_tag,
)
from companion.mesh_link.guard import ReplayGuard
from companion.mesh_link.link import MeshCounters, MeshLink, PeerInfo, parse_peer

__all__ = [
    "MAX_DATAGRAM_BYTES",
    "MIN_KEY_BYTES",
    "VERSION",
    "DecodeReason",
    "MeshCounters",
    "MeshDecodeError",
    "MeshKeyError",
    "MeshLink",
    "PeerInfo",
    "ReplayGuard",
    "ShareMessage",
    "decode",
    "encode",
    "encoded_size",
    "load_key",
    "mission_tag",
    "parse_peer",
]
