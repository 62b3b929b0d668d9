"""The observation-sharing endpoint: the team's peer table, the paper's double-check and the detection's repeat.

A :class:`MeshLink` binds a UDP socket on ``(host, port)`` (a :class:`~companion.mesh_link.transport.MeshSocket`,
with the reader thread that keeps junk from crowding out a peer) and sends every published message to each
destination of its peer list: unicast addresses (``mode="unicast"``), broadcast addresses (``"broadcast"``)
or multicast groups (``"multicast"``). IPv4 only. :meth:`MeshLink.poll` passes every datagram waiting through
:func:`~companion.mesh_link.codec.decode` (with the mission's identity: a message of another mission under
the same key is ``other_mission``), the sender check and the :class:`~companion.mesh_link.guard.ReplayGuard`;
a rejected datagram is counted in :class:`~companion.mesh_link.peers.MeshCounters` and dropped, never raised.

Peer table
    Keyed by the authenticated sender id: last-heard time on the injected clock, live while heard
    within ``peer_timeout_s``, lost afterwards (:meth:`MeshLink.peer_status`).

Double-check (paper, Sec. V, uncertainty of the "Shared message")
    A peer's explored cells are *confirmed* once the two latest messages from that peer (by sequence)
    both carry them: :meth:`MeshLink.confirmed_cells` is the intersection of the two. Cells newly
    confirmed are handed out once each, through the ``on_confirmed(peer_id, cells)`` callback and
    :meth:`MeshLink.take_confirmed`.

Detection repeat and acknowledgement
    The team searches for one target. A peer *acknowledges* a detection by sending any message with
    ``target_detected`` set (its own status or the team's). To make that automatic, a link relays the
    team's detection: once it has heard of a detection, every message it publishes carries it (the
    first detection heard, or its own), and on first hearing of a detection it re-publishes its latest
    message at once as the acknowledgement. Every link that has published a detection re-publishes
    its latest message (fresh sequence and timestamp) every ``detection_repeat_s`` during
    :meth:`MeshLink.poll` while some live peer has not acknowledged, until :meth:`MeshLink.end_mission`
    or :meth:`MeshLink.close`.

A link is not thread-safe: use it from one thread (or one asyncio loop).

The counters and the peer table's records are in :mod:`companion.mesh_link.peers`.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from companion.mesh_link.codec import (
    NO_ID,
    DecodeReason,
    MeshDecodeError,
    ShareMessage,
    decode,
    encode,
    load_key,
    mission_tag,
)
from companion.mesh_link.guard import ReplayGuard
from companion.mesh_link.peers import MeshCounters, PeerInfo, PeerRecord, PeerStatus
from companion.mesh_link.transport import MeshSocket, parse_peer

if TYPE_CHECKING:  # pragma: no cover
    from companion.config import CompanionConfig

# MeshCounters, PeerInfo and parse_peer live in peers and transport; the package imports them from here
__all__ = ["MeshCounters", "MeshLink", "PeerInfo", "parse_peer"]

log = logging.getLogger(__name__)

Mode = Literal["unicast", "broadcast", "multicast"]
_U64_MASK = 2**64 - 1


def _default_first_sequence() -> int:
    # microseconds of wall time: a restarted sender starts above what it sent before (at < 10**6 msg/s), and 64
    # bits do not wrap for 584,000 years
    return (time.time_ns() // 1000) & _U64_MASK


class MeshLink:
    """One UAV's observation-sharing endpoint (a context manager owning a UDP socket).

    Parameters
    ----------
    node_id : int
        This UAV's index (the sender id of its messages), 0 .. 254.
    key : bytes
        Team key (see :func:`~companion.mesh_link.codec.load_key`).
    grid_cells : int
        Cells of the exploration grid; messages for another grid size are rejected.
    peers : sequence of str or (str, int)
        Destinations, ``"host:port"`` or ``(host, port)``: the peers (unicast), broadcast addresses or
        multicast groups (see ``mode``).
    host, port, mode
        The socket's bind address (port 0: any free port, see :attr:`address`) and how the destinations are
        addressed: ``"unicast"``, ``"broadcast"`` or ``"multicast"`` (:class:`~.transport.MeshSocket`).
    team_size : int
        UAV ids ``0 .. team_size - 1`` are accepted; others are rejected as ``unknown_sender``.
    clock : callable, optional
        Mission time in seconds, the same time base for the team (stamps, staleness, peer timeout);
        default: seconds since the link was created (``time.monotonic``).
    peer_timeout_s : float
        A peer not heard for longer than this is lost, s.
    max_age_s : float or None
        Messages older than this vs ``clock`` are stale, s (``None``: no age check).
    replay_window : int
        Width of each sender's replay window, sequences.
    detection_repeat_s : float
        Re-publish a detection this often until every live peer has acknowledged it, s.
    relay_detection : bool
        Carry the team's detection in every published message and acknowledge a heard one at once.
    on_confirmed : callable, optional
        ``on_confirmed(peer_id, cells)`` with cells newly confirmed by the double-check, during :meth:`poll`.
    first_sequence : int, optional
        Sequence number of the first message; default from the wall clock (microseconds), so that a
        restarted companion is not taken for a replayer.
    multicast_interface : str
        With ``mode="multicast"``: the local interface address joining the groups.
    mission_id : str
        The mission's identity, the same for the whole team and new for every mission (``mesh.mission_id``;
        the harness draws one per run): messages of any other mission are rejected. ``""``: none (a
        recording of an earlier mission under the same key is then told apart only by its timestamps).
    max_ahead_s : float or None
        Messages stamped more than this ahead of ``clock`` are rejected, s (the team's clock skew).
    reader : bool
        Empty the socket from a reader thread as datagrams arrive (see :mod:`companion.mesh_link.transport`);
        without it only :meth:`poll` reads the socket.
    source_queue, max_sources : int
        Datagrams queued per source address between two polls, and addresses tracked.

    Attributes
    ----------
    counters : MeshCounters
    """

    def __init__(
        self,
        node_id: int,
        key: bytes,
        *,
        grid_cells: int,
        peers: Iterable[str | tuple[str, int]] = (),
        host: str = "0.0.0.0",
        port: int = 0,
        mode: Mode = "unicast",
        team_size: int = NO_ID,
        clock: Callable[[], float] | None = None,
        peer_timeout_s: float = 3.0,
        max_age_s: float | None = 5.0,
        replay_window: int = 64,
        detection_repeat_s: float = 0.25,
        relay_detection: bool = True,
        on_confirmed: Callable[[int, frozenset[int]], None] | None = None,
        first_sequence: int | None = None,
        multicast_interface: str = "0.0.0.0",
        mission_id: str = "",
        max_ahead_s: float | None = 1.0,
        reader: bool = True,
        source_queue: int = 64,
        max_sources: int = 64,
    ) -> None:
        if isinstance(node_id, bool) or not 0 <= node_id < NO_ID:
            raise ValueError(f"node_id must be within 0 .. {NO_ID - 1}, got {node_id!r}")
        if not 1 <= team_size <= NO_ID or node_id >= team_size:
            raise ValueError(f"team_size must be within {node_id + 1} .. {NO_ID}, got {team_size}")
        if mode not in ("unicast", "broadcast", "multicast"):
            raise ValueError(f"mode must be unicast, broadcast or multicast, got {mode!r}")
        if not peer_timeout_s > 0 or not detection_repeat_s > 0:
            raise ValueError("peer_timeout_s and detection_repeat_s must be > 0")
        encode(ShareMessage(node_id, n_cells=grid_cells), key)  # checks the key and the grid size
        self.node_id = int(node_id)
        self.team_size = int(team_size)
        self.grid_cells = int(grid_cells)
        self.mode: Mode = mode
        self.peer_timeout_s = float(peer_timeout_s)
        self.detection_repeat_s = float(detection_repeat_s)
        self.relay_detection = bool(relay_detection)
        self.on_confirmed = on_confirmed
        self.counters = MeshCounters()
        self.destinations: list[tuple[str, int]] = [p if isinstance(p, tuple) else parse_peer(p) for p in peers]
        self._key = bytes(key)
        self._guard = ReplayGuard(window=replay_window, max_age_s=max_age_s, max_ahead_s=max_ahead_s)
        self.mission = mission_tag(mission_id)
        if clock is None:
            t0 = time.monotonic()
            clock = lambda: time.monotonic() - t0  # noqa: E731
        self._clock = clock
        self._sequence = _default_first_sequence() if first_sequence is None else int(first_sequence) & _U64_MASK
        self._peers: dict[int, PeerRecord] = {}
        self._status: dict[int, PeerStatus] = {}
        self._pending: dict[int, set[int]] = {}
        self._last_published: ShareMessage | None = None
        self._last_send_s: float | None = None
        self._team_detection: tuple[int, float, float] | None = None
        self._detection_published = False
        self._ended = False
        self._udp = MeshSocket(host, port, mode, self.destinations, multicast_interface, reader=reader,
                               source_queue=source_queue, max_sources=max_sources, name=f"mesh-reader-{node_id}")

    # -----------------------------------------------------------------------------------------------------
    # lifecycle

    @classmethod
    def from_config(
        cls, config: CompanionConfig, *, grid_cells: int, clock: Callable[[], float] | None = None,
        **kwargs: Any,
    ) -> MeshLink:
        """A link from the ``[uav]`` and ``[mesh]`` sections of a configuration.

        Parameters
        ----------
        config : CompanionConfig
            Its ``uav.index`` is the node id; ``mesh.host``, ``mesh.port``, ``mesh.mode``, ``mesh.peers``,
            ``mesh.team_size``, ``mesh.peer_timeout_s``, ``mesh.max_age_s``, ``mesh.detection_repeat_s``,
            ``mesh.mission_id`` and ``mesh.key_file`` (loaded with :func:`~companion.mesh_link.codec.load_key`)
            are used.
        grid_cells : int
            ``ExplorationGrid.n_cells``.
        clock : callable, optional
            Mission time, s.
        **kwargs
            Further :class:`MeshLink` parameters (they override the configuration's).

        Raises
        ------
        ValueError
            Without ``mesh.key_file``.
        companion.mesh_link.codec.MeshKeyError
            For a bad key file.
        """
        mesh = config.mesh
        if mesh.key_file is None:
            raise ValueError("mesh.key_file is required to share observations")
        params: dict[str, Any] = {
            "peers": mesh.peers, "host": mesh.host, "port": mesh.port, "mode": mesh.mode, "team_size": mesh.team_size,
            "peer_timeout_s": mesh.peer_timeout_s, "max_age_s": mesh.max_age_s,
            "detection_repeat_s": mesh.detection_repeat_s, "clock": clock, "mission_id": mesh.mission_id,
        }
        return cls(config.uav.index, load_key(Path(mesh.key_file)), grid_cells=grid_cells, **{**params, **kwargs})

    def __enter__(self) -> MeshLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Stop repeating, stop the reader and close the socket (idempotent)."""
        self._ended = True
        self._udp.close()

    @property
    def closed(self) -> bool:
        """The socket is closed."""
        return self._udp.closed

    @property
    def address(self) -> tuple[str, int]:
        """The bound ``(host, port)``."""
        return self._udp.address

    def fileno(self) -> int:
        """A file descriptor readable when :meth:`poll` has datagrams to check (for ``select`` /
        ``loop.add_reader``): the reader's wake-up, or the socket without a reader."""
        return self._udp.fileno()

    def end_mission(self) -> None:
        """Stop repeating the detection (the mission is over); the link keeps sending and receiving."""
        self._ended = True

    # -----------------------------------------------------------------------------------------------------
    # sending

    def make_message(self, **fields: Any) -> ShareMessage:
        """A message of this link (its sender id and grid size) with the given other fields."""
        return ShareMessage(sender_id=self.node_id, n_cells=self.grid_cells, **fields)

    def publish(self, message: ShareMessage) -> ShareMessage:
        """Stamp and send one message to every destination.

        The link sets ``sender_id`` (its node id), ``sequence`` (the next one) and ``timestamp_s`` (its
        clock), and, with ``relay_detection``, fills in the team's detection when ``message`` has none.

        Parameters
        ----------
        message : ShareMessage
            The observation; its ``n_cells`` must be the link's ``grid_cells``.

        Returns
        -------
        ShareMessage
            The message as sent.

        Raises
        ------
        ValueError
            For a message of another grid size.
        """
        if message.n_cells != self.grid_cells:
            raise ValueError(f"message for a grid of {message.n_cells} cells, the link's has {self.grid_cells}")
        if message.target_detected:
            assert message.detector_id is not None
            own = message.detector_id == self.node_id
            if self._team_detection is None or (own and self._team_detection[0] != self.node_id):
                self._team_detection = (message.detector_id, message.target_x_m, message.target_y_m)
        elif self.relay_detection and self._team_detection is not None:
            d, x, y = self._team_detection
            message = dataclasses.replace(message, target_detected=True, detector_id=d, target_x_m=x, target_y_m=y)
        return self._send(message)

    def _send(self, message: ShareMessage) -> ShareMessage:
        now = self._clock()
        message = dataclasses.replace(message, sender_id=self.node_id, sequence=self._sequence, timestamp_s=now,
                                      mission=self.mission)
        self._sequence = (self._sequence + 1) & _U64_MASK
        data = encode(message, self._key)
        for dest in self.destinations:
            try:
                self._udp.send(data, dest)
                self.counters.sent += 1
            except OSError as e:
                self.counters.send_errors += 1
                log.debug("mesh: cannot send to %s:%d: %s", dest[0], dest[1], e)
        self._last_published = message
        self._last_send_s = now
        if message.target_detected:
            self._detection_published = True
        return message

    def _repeat(self, now: float) -> None:
        if self._ended or not self._detection_published or self._last_published is None:
            return
        if self._last_send_s is not None and now - self._last_send_s < self.detection_repeat_s:
            return
        if self.unacked_peers():
            self._send(self._last_published)
            self.counters.resent += 1

    # -----------------------------------------------------------------------------------------------------
    # receiving

    def poll(self, *, repeat: bool = True) -> list[ShareMessage]:
        """Check every datagram waiting (the reader's queues, then the socket) without blocking; then repeat a
        pending detection when due.

        Parameters
        ----------
        repeat : bool
            Re-publish an unacknowledged detection when ``detection_repeat_s`` has passed.

        Returns
        -------
        list of ShareMessage
            The accepted messages, in arrival order (none once the link is closed).
        """
        accepted: list[ShareMessage] = []
        if self.closed:
            return accepted
        for data, addr in self._udp.take():
            m = self.receive_datagram(data, addr)
            if m is not None:
                accepted.append(m)
        self.counters.flooded = self._udp.flooded
        now = self._clock()
        self._update_status(now)
        if repeat:
            self._repeat(now)
        return accepted

    def receive_datagram(self, data: bytes, address: tuple[str, int] = ("", 0)) -> ShareMessage | None:
        """Check one datagram and apply it to the peer table (what :meth:`poll` does with each).

        Parameters
        ----------
        data : bytes
            The datagram.
        address : tuple of (str, int)
            Its source address.

        Returns
        -------
        ShareMessage or None
            The message, or ``None`` when rejected (counted in :attr:`counters`). Never raises for any ``data``.
        """
        c = self.counters
        c.received += 1
        now = self._clock()
        try:
            m = decode(data, self._key, grid_cells=self.grid_cells, mission=self.mission)
            if m.sender_id == self.node_id:
                c.dropped += 1
                c.own += 1
                c.by_reason["own"] = c.by_reason.get("own", 0) + 1
                return None
            if m.sender_id >= self.team_size:
                raise MeshDecodeError(DecodeReason.UNKNOWN_SENDER, f"sender {m.sender_id} >= team {self.team_size}")
            self._guard.accept(m, now)
        except MeshDecodeError as e:
            c.count_rejection(e.reason)
            log.debug("mesh: dropped a datagram from %s: %s", address, e)
            return None
        self._apply(m, (str(address[0]), int(address[1])), now)
        c.applied += 1
        return m

    def _apply(self, m: ShareMessage, address: tuple[str, int], now: float) -> None:
        p = self._peers.get(m.sender_id)
        if p is None:
            p = self._peers[m.sender_id] = PeerRecord(address, now, now, m)
        else:
            p.messages += 1
            p.last_heard_s = now
            p.address = address
            if m.sequence > p.latest.sequence:
                p.previous, p.latest = p.latest, m
            elif p.previous is None or m.sequence > p.previous.sequence:
                p.previous = m  # arrived out of order, still one of the two latest
        self._status[m.sender_id] = "live"
        if m.target_detected:
            p.acked_detection = True
            if self._team_detection is None:
                assert m.detector_id is not None
                self._team_detection = (m.detector_id, m.target_x_m, m.target_y_m)
                log.info("mesh: target detected by uav %d at (%.2f, %.2f) m, heard from uav %d",
                         m.detector_id, m.target_x_m, m.target_y_m, m.sender_id)
                if self.relay_detection and self._last_published is not None and not self._ended:
                    self._send(dataclasses.replace(self._last_published, target_detected=True,
                                                   detector_id=m.detector_id, target_x_m=m.target_x_m,
                                                   target_y_m=m.target_y_m))
                    self.counters.resent += 1
        if p.previous is not None:
            new = (p.latest.explored & p.previous.explored) - p.delivered
            if new:
                p.delivered |= new
                self._pending.setdefault(m.sender_id, set()).update(new)
                if self.on_confirmed is not None:
                    self.on_confirmed(m.sender_id, frozenset(new))

    def _update_status(self, now: float) -> None:
        for pid, p in self._peers.items():
            status: PeerStatus = "live" if now - p.last_heard_s <= self.peer_timeout_s else "lost"
            if self._status.get(pid) != status:
                log.info("mesh: uav %d is %s (last heard %.1f s ago)", pid, status, now - p.last_heard_s)
                self._status[pid] = status

    # -----------------------------------------------------------------------------------------------------
    # queries

    def peer_status(self, peer_id: int) -> PeerStatus:
        """``"live"`` (heard within the timeout), ``"lost"`` (heard before, not since) or ``"unknown"``."""
        p = self._peers.get(peer_id)
        if p is None:
            return "unknown"
        return "live" if self._clock() - p.last_heard_s <= self.peer_timeout_s else "lost"

    def live_peers(self) -> list[int]:
        """Ids of the live peers, ascending."""
        now = self._clock()
        return sorted(pid for pid, p in self._peers.items() if now - p.last_heard_s <= self.peer_timeout_s)

    def peers(self) -> dict[int, PeerInfo]:
        """A snapshot of the peer table, by peer id."""
        now = self._clock()
        return {
            pid: PeerInfo(pid, p.address, p.first_heard_s, p.last_heard_s, now - p.last_heard_s <= self.peer_timeout_s,
                          p.messages, p.latest, p.acked_detection)
            for pid, p in sorted(self._peers.items())
        }

    def confirmed_cells(self, peer_id: int) -> frozenset[int]:
        """Explored cells of a peer confirmed by the double-check: those in both of its two latest messages."""
        p = self._peers.get(peer_id)
        if p is None or p.previous is None:
            return frozenset()
        return p.latest.explored & p.previous.explored

    def take_confirmed(self) -> dict[int, frozenset[int]]:
        """Cells newly confirmed since the last call, by peer id (each cell handed out once per peer)."""
        out = {pid: frozenset(cells) for pid, cells in self._pending.items() if cells}
        self._pending.clear()
        return out

    def team_explored(self) -> frozenset[int]:
        """Union of every peer's confirmed cells."""
        out: set[int] = set()
        for pid in self._peers:
            out |= self.confirmed_cells(pid)
        return frozenset(out)

    @property
    def team_detection(self) -> tuple[int, float, float] | None:
        """The team's detection ``(detector_id, x_m, y_m)``: this link's own or the first heard; ``None``."""
        return self._team_detection

    def unacked_peers(self) -> list[int]:
        """Live peers that have not acknowledged the detection (empty without a published detection)."""
        if not self._detection_published:
            return []
        now = self._clock()
        return sorted(pid for pid, p in self._peers.items()
                      if now - p.last_heard_s <= self.peer_timeout_s and not p.acked_detection)

    @property
    def detection_acked(self) -> bool:
        """A detection was published and every live peer has acknowledged it."""
        return self._detection_published and not self.unacked_peers()

    @property
    def last_published(self) -> ShareMessage | None:
        """The latest message sent (as stamped)."""
        return self._last_published
