"""Observation sharing between the UAVs of the team: the message codec and the UDP transport.

:class:`ShareMessage` is one UAV's shared observation (target status, latest explored cell, all explored
cells, its position); :func:`encode` / :func:`decode` make it one authenticated datagram (HMAC-SHA256
under the team key of :func:`load_key`); :class:`ReplayGuard` rejects replayed and stale messages;
:class:`MeshLink` sends and receives them over UDP with the peer table, the paper's double-check of
explored cells and the repeat of a detection until acknowledged. Every rejection is a
:class:`MeshDecodeError` with a :class:`DecodeReason`.
"""

from companion.mesh_link import codec
from companion.mesh_link.codec import *  # noqa: F403 (the codec's names: its __all__)
from companion.mesh_link.guard import ReplayGuard
from companion.mesh_link.link import MeshCounters, MeshLink, PeerInfo, parse_peer

__all__ = [
    *codec.__all__,
    "MeshCounters",
    "MeshLink",
    "PeerInfo",
    "ReplayGuard",
    "parse_peer",
]
