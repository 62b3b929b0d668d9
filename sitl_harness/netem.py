"""The mesh network emulator: in simulation every mesh datagram of the team passes through the harness.

Topology
--------
The harness binds one UDP socket per UAV on loopback, ``relay_base_port + i``. Companion i names it as its
only peer (``mesh.peers = ["127.0.0.1:<relay_base_port + i>"]``) and listens on ``mesh_base_port + i``
(``mesh.port``). A datagram read from relay socket i is UAV i's, whatever it holds (the relay never decodes
it, it only counts bytes); it is offered to every directed link i -> j, j != i, and each copy that survives
the link is sent from relay socket i to ``127.0.0.1:<mesh_base_port + j>`` when it is due.

Link model (per directed link i -> j, one datagram of ``b`` bytes offered at simulated time t)
-------------------------------------------------------------------------------------------
In this order, the first that applies drops the datagram and is counted as its reason:

1. ``blackout``: t lies in a blackout window [t_start, t_end).
2. ``partition``: t lies in a partition window and i, j are not in one group.
3. ``queue`` (only with a rate cap C = ``bandwidth_kbps``): the link sends one datagram at a time, each for
   tau = 8 b / (1000 C) s. With ``busy`` the end of the previous datagram's transmission, this one is
   sent from max(t, busy) to finish = max(t, busy) + tau; when ``queue_limit`` datagrams already wait on
   the link (their transmission has not finished by t) it is dropped (tail drop) instead. Without a cap,
   finish = t.
4. ``loss``: with probability ``loss``.
5. ``distance``: with d = |p_i - p_j| between the true positions at t, delivered with probability
   exp(-max(0, d - d_ref) / L) (``distance_ref_m``, ``distance_scale_m``; L = 0: always).
6. ``walls``: with n the number of obstacles the segment p_i -> p_j passes through (:func:`obstacles_crossed`),
   delivered with probability (1 - ``wall_loss``)^n.

So a datagram that reaches the air (past 1-3) arrives with probability

    P = (1 - loss) * exp(-max(0, d - d_ref) / L) * (1 - wall_loss)^n,

and a lost one still used the link's airtime. A delivered datagram is due at

    t_due = finish + max(0, latency + jitter * (2 u - 1)) [+ reorder_delay with probability ``reorder``],

u ~ U(0, 1): uniform jitter in [-jitter, +jitter], drawn independently per datagram, so jitter alone
reorders datagrams sent less than 2 jitter apart; ``reorder`` holds a datagram back by a further
``reorder_delay_ms``, so the ones sent after it within that time overtake it. With probability
``duplicate`` a delivered datagram arrives twice, the copy with its own jitter (no reorder delay, no airtime).
Datagrams are delivered in order of t_due (ties: in the order they were scheduled).

Determinism
-----------
Every draw comes from one ``numpy`` Generator seeded from the harness seed, seven uniforms per offered
(datagram, link) whatever the outcome. Datagrams are stamped with the simulated time they are read at and
routed (drawn for) just before simulated time advances, sorted by (time, sender, arrival order from that
sender): the same seed and the same datagrams per sender at the same simulated times give the same
deliveries, however the senders' datagrams interleave on the wall clock.

Lockstep
--------
A companion sends its mesh datagram, then commits its step, both on loopback. The harness reads the relay
sockets just before every simulation tick (so a datagram sent before a commit is stamped with the instant
the commit starts from) and delivers what is due just after the tick, before that tick's step ACKs: a
companion holding its step's ACK already has every datagram due by then in its socket buffer. Due times
fall on the next physics tick (4 ms). In realtime mode the same happens at every tick of the wall-clock-paced
simulation.

Command line
------------
The ``--net-*`` options and how they apply over the scenario's ``[network]`` table are
:mod:`sitl_harness.net_options`.
"""

from __future__ import annotations

import dataclasses
import heapq
import math
import select
import socket
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from companion.world import KnownMap
from sitl_harness.netspec import NetworkSpec, Partition

__all__ = [
    "DROP_REASONS",
    "Delivery",
    "LinkCounters",
    "MeshRelay",
    "NetworkModel",
    "obstacles_crossed",
]

#: Why a datagram was dropped on a link, in the order the link model checks.
DROP_REASONS = ("blackout", "partition", "queue", "loss", "distance", "walls")
#: A datagram is due at simulated time t when t_due <= t + this, s (float round-off of tick times).
DUE_TOLERANCE_S = 1e-9
_NET_STREAM = 0x6E6574  # "net": keeps this generator apart from the simulation's streams of the same seed
_DRAWS = 7  # uniforms per offered (datagram, link): loss, distance, walls, jitter, reorder, duplicate, copy jitter
_RECV_BYTES = 65536


def obstacles_crossed(known_map: KnownMap, a_m: np.ndarray, b_m: np.ndarray) -> int:
    """How many solid obstacles the straight segment a -> b passes through.

    The segment is sampled every s = voxel_m / 2, n = ceil(|b - a| / s) + 1 points (both ends included),
    against the map's voxel occupancy; each change from a free sample to an occupied one is one obstacle
    entered. Walls, pillars, furniture, floor and outer walls count alike; a voxel corner clipped over less
    than s may be missed.

    Parameters
    ----------
    known_map : KnownMap
    a_m, b_m : array_like, shape (3,)
        End points (world ENU), m.

    Returns
    -------
    int
    """
    a = np.asarray(a_m, dtype=float).reshape(3)
    b = np.asarray(b_m, dtype=float).reshape(3)
    n = max(2, math.ceil(float(np.linalg.norm(b - a)) / (0.5 * known_map.voxel_m)) + 1)
    occupied = known_map.is_occupied(a + np.linspace(0.0, 1.0, n)[:, None] * (b - a))
    return int(np.count_nonzero(occupied[1:] & ~occupied[:-1]))


@dataclass
class LinkCounters:
    """Counters of one directed link, or of the whole network.

    Attributes
    ----------
    offered : int
        Datagrams of the sender offered to the link.
    delivered : int
        Datagrams sent to the receiver, duplicate copies included.
    duplicated : int
        Duplicate copies delivered.
    dropped : dict of str to int
        Dropped datagrams by reason (:data:`DROP_REASONS`).
    in_flight : int
        Offered, neither dropped nor delivered yet (``offered = delivered - duplicated + dropped + in_flight``).
    bytes_offered, bytes_delivered : int
        Payload bytes.
    """

    offered: int = 0
    delivered: int = 0
    duplicated: int = 0
    dropped: dict[str, int] = field(default_factory=lambda: dict.fromkeys(DROP_REASONS, 0))
    in_flight: int = 0
    bytes_offered: int = 0
    bytes_delivered: int = 0

    @property
    def dropped_total(self) -> int:
        """Datagrams dropped for any reason."""
        return sum(self.dropped.values())

    def add(self, other: LinkCounters) -> None:
        """Add another link's counts to these."""
        for f in dataclasses.fields(self):
            if f.name == "dropped":
                for k, v in other.dropped.items():
                    self.dropped[k] += v
            else:
                setattr(self, f.name, getattr(self, f.name) + getattr(other, f.name))

    def as_dict(self) -> dict[str, Any]:
        """A plain dict (for logs), with ``dropped_total``."""
        return {**dataclasses.asdict(self), "dropped_total": self.dropped_total}


@dataclass(frozen=True)
class Delivery:
    """A datagram due for a receiver.

    Attributes
    ----------
    t_s : float
        Simulated time it is due at, s.
    sender, receiver : int
        UAV indices.
    data : bytes
    copy : bool
        A duplicate copy.
    """

    t_s: float
    sender: int
    receiver: int
    data: bytes
    copy: bool = False


@dataclass
class _Link:
    counters: LinkCounters = field(default_factory=LinkCounters)
    busy_until_s: float = 0.0
    finishes_s: deque[float] = field(default_factory=deque)  # transmission ends of datagrams on the link


class NetworkModel:
    """The link model of every directed link of a team (no sockets: time is given with each call).

    Parameters
    ----------
    spec : NetworkSpec
    n_uavs : int
    seed : int
        The harness seed; the model's generator is seeded from (seed, a fixed stream id).
    positions : callable, optional
        ``positions() -> ndarray, shape (n_uavs, 3)``: true positions (world ENU, m) at the time of the
        call; required for distance or wall loss.
    known_map : KnownMap, optional
        Required for wall loss.

    Attributes
    ----------
    tap : callable or None
        ``tap(sender, data, t_s)`` sees every datagram offered, in the order it is routed (deterministic).
    delivery_tap : callable or None
        ``delivery_tap(delivery)`` sees every :class:`Delivery` as :meth:`pop_due` takes it, in due order.

    Raises
    ------
    ValueError
        When distance or wall loss is set without positions (or wall loss without a map).
    """

    def __init__(self, spec: NetworkSpec, n_uavs: int, seed: int = 0,
                 positions: Callable[[], np.ndarray] | None = None, known_map: KnownMap | None = None) -> None:
        if (spec.distance_scale_m > 0 or spec.wall_loss > 0) and positions is None:
            raise ValueError("distance and wall loss need the UAVs' positions")
        if spec.wall_loss > 0 and known_map is None:
            raise ValueError("wall loss needs the known map")
        self.spec = spec
        self.n_uavs = n_uavs
        self._positions = positions if spec.distance_scale_m > 0 or spec.wall_loss > 0 else None
        self._map = known_map
        self._rng = np.random.default_rng([seed, _NET_STREAM])
        self._links = {(i, j): _Link() for i in range(n_uavs) for j in range(n_uavs) if i != j}
        self._inbox: list[tuple[float, int, int, bytes]] = []  # (t_s, sender, arrival, data)
        self._arrivals = [0] * n_uavs
        self._heap: list[tuple[float, int, Delivery]] = []
        self._scheduled = 0
        self._received = [0] * n_uavs
        self._bytes_received = [0] * n_uavs
        self.tap: Callable[[int, bytes, float], None] | None = None
        self.delivery_tap: Callable[[Delivery], None] | None = None

    # ------------------------------------------------------------------ input
    def offer(self, sender: int, data: bytes, t_s: float) -> None:
        """A datagram of UAV ``sender`` read at simulated time ``t_s``; routed by :meth:`route`."""
        self._inbox.append((t_s, sender, self._arrivals[sender], data))
        self._arrivals[sender] += 1
        self._received[sender] += 1
        self._bytes_received[sender] += len(data)

    def route(self) -> None:
        """Draw the fate of every offered datagram on every link, sorted by (time, sender, arrival order)."""
        if not self._inbox:
            return
        inbox = sorted(self._inbox, key=lambda x: x[:3])
        self._inbox.clear()
        geometry: dict[float, tuple[np.ndarray | None, dict[tuple[int, int], int]]] = {}
        for t_s, sender, _, data in inbox:
            if t_s not in geometry:  # positions at the time the datagrams were read (route runs before a tick)
                geometry[t_s] = (self._positions() if self._positions is not None else None, {})
            pos, walls = geometry[t_s]
            if self.tap is not None:
                self.tap(sender, data, t_s)
            for receiver in range(self.n_uavs):
                if receiver != sender:
                    self._route_one(sender, receiver, data, t_s, pos, walls)

    def _route_one(self, i: int, j: int, data: bytes, t_s: float, pos: np.ndarray | None,
                   walls: dict[tuple[int, int], int]) -> None:
        spec, link = self.spec, self._links[(i, j)]
        c = link.counters
        u = self._rng.random(_DRAWS).tolist()
        c.offered += 1
        c.bytes_offered += len(data)
        reason = self._down(i, j, t_s)
        finish_s = t_s
        if reason is None and spec.bandwidth_kbps > 0:
            while link.finishes_s and link.finishes_s[0] <= t_s:
                link.finishes_s.popleft()
            if len(link.finishes_s) >= spec.queue_limit:
                reason = "queue"
            else:
                finish_s = max(t_s, link.busy_until_s) + 8.0 * len(data) / (1000.0 * spec.bandwidth_kbps)
                link.busy_until_s = finish_s
                link.finishes_s.append(finish_s)
        if reason is None:
            reason = self._lost(i, j, u, pos, walls)
        if reason is not None:
            c.dropped[reason] += 1
            return
        latency_s, jitter_s = spec.latency_ms / 1000.0, spec.jitter_ms / 1000.0
        delay_s = max(0.0, latency_s + jitter_s * (2.0 * u[3] - 1.0))
        if u[4] < spec.reorder:
            delay_s += spec.reorder_delay_ms / 1000.0
        self._schedule(Delivery(finish_s + delay_s, i, j, data))
        if u[5] < spec.duplicate:
            copy_delay_s = max(0.0, latency_s + jitter_s * (2.0 * u[6] - 1.0))
            self._schedule(Delivery(finish_s + copy_delay_s, i, j, data, copy=True))
        c.in_flight += 1

    def _down(self, i: int, j: int, t_s: float) -> str | None:
        """``blackout`` / ``partition`` when the link i - j is down at ``t_s``, else None."""
        if any(t0 <= t_s < t1 for t0, t1 in self.spec.blackouts):
            return "blackout"
        if any(p.t_start_s <= t_s < p.t_end_s and not _same_group(p, i, j) for p in self.spec.partitions):
            return "partition"
        return None

    def _lost(self, i: int, j: int, u: list[float], pos: np.ndarray | None,
              walls: dict[tuple[int, int], int]) -> str | None:
        spec = self.spec
        if u[0] < spec.loss:
            return "loss"
        if spec.distance_scale_m > 0:
            assert pos is not None
            excess_m = max(0.0, float(np.linalg.norm(pos[i] - pos[j])) - spec.distance_ref_m)
            if u[1] >= math.exp(-excess_m / spec.distance_scale_m):
                return "distance"
        if spec.wall_loss > 0:
            assert pos is not None and self._map is not None
            pair = (min(i, j), max(i, j))
            if pair not in walls:
                walls[pair] = obstacles_crossed(self._map, pos[i], pos[j])
            if u[2] >= (1.0 - spec.wall_loss) ** walls[pair]:
                return "walls"
        return None

    def _schedule(self, d: Delivery) -> None:
        heapq.heappush(self._heap, (d.t_s, self._scheduled, d))
        self._scheduled += 1

    # ------------------------------------------------------------------ output
    def pop_due(self, t_s: float) -> list[Delivery]:
        """Route what was offered, then take every delivery due at or before ``t_s``, in due order."""
        self.route()
        out: list[Delivery] = []
        while self._heap and self._heap[0][0] <= t_s + DUE_TOLERANCE_S:
            d = heapq.heappop(self._heap)[2]
            c = self._links[(d.sender, d.receiver)].counters
            c.delivered += 1
            c.bytes_delivered += len(d.data)
            if d.copy:
                c.duplicated += 1
            else:
                c.in_flight -= 1
            out.append(d)
            if self.delivery_tap is not None:
                self.delivery_tap(d)
        return out

    def stats(self) -> dict[str, Any]:
        """Counters: ``total`` and per ``links["i->j"]`` (:class:`LinkCounters`), and per ``senders["i"]``
        the datagrams and bytes read from UAV i (``total["received"]``: all of them)."""
        total = LinkCounters()
        for link in self._links.values():
            total.add(link.counters)
        return {
            "total": {"received": sum(self._received), "bytes_received": sum(self._bytes_received), **total.as_dict()},
            "links": {f"{i}->{j}": link.counters.as_dict() for (i, j), link in self._links.items()},
            "senders": {str(i): {"datagrams": self._received[i], "bytes": self._bytes_received[i]}
                        for i in range(self.n_uavs)},
        }


def _same_group(p: Partition, i: int, j: int) -> bool:
    return any(i in g and j in g for g in p.groups)


class MeshRelay:
    """The relay sockets around a :class:`NetworkModel` (a context manager; see the module docstring).

    Parameters
    ----------
    model : NetworkModel
    relay_base_port : int
        UAV i's datagrams are read on ``host:relay_base_port + i``.
    mesh_base_port : int
        UAV i's companion listens on ``host:mesh_base_port + i``.
    host : str
        Loopback address of the harness and the companions.

    Attributes
    ----------
    send_errors : int
        Deliveries the operating system refused.
    """

    def __init__(self, model: NetworkModel, relay_base_port: int, mesh_base_port: int,
                 host: str = "127.0.0.1") -> None:
        self.model = model
        self.host = host
        self.relay_base_port = relay_base_port
        self.mesh_base_port = mesh_base_port
        self.send_errors = 0
        self._socks: list[socket.socket] = []
        try:
            for i in range(model.n_uavs):
                sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                self._socks.append(sock)
                sock.bind((host, relay_base_port + i))
                sock.setblocking(False)
        except OSError:
            self.close()
            raise
        self._by_fd = {s.fileno(): i for i, s in enumerate(self._socks)}

    def endpoints(self) -> list[tuple[int, int]]:
        """(relay port, companion mesh port) of every UAV."""
        return [(self.relay_base_port + i, self.mesh_base_port + i) for i in range(self.model.n_uavs)]

    def fds(self) -> list[int]:
        """The relay sockets' file descriptors, for ``select``."""
        return list(self._by_fd)

    def owns(self, fd: int) -> bool:
        """Whether ``fd`` is one of the relay sockets."""
        return fd in self._by_fd

    def receive(self, t_s: float, fd: int | None = None) -> None:
        """Read every waiting datagram (of one socket, or all), stamped with simulated time ``t_s``."""
        fds = [fd] if fd is not None else select.select(list(self._by_fd), [], [], 0.0)[0]
        for i in sorted(self._by_fd[f] for f in fds):
            sock = self._socks[i]
            while True:
                try:
                    data = sock.recv(_RECV_BYTES)
                except (BlockingIOError, InterruptedError):
                    break
                except ConnectionError:  # an ICMP echo of an earlier send
                    continue
                self.model.offer(i, data, t_s)

    def intake(self, t_s: float) -> None:
        """Before simulated time advances from ``t_s``: read every socket, route what was read."""
        self.receive(t_s)
        self.model.route()

    def deliver(self, t_s: float) -> int:
        """Send every datagram due at or before simulated time ``t_s``; return how many."""
        due = self.model.pop_due(t_s)
        for d in due:
            try:
                self._socks[d.sender].sendto(d.data, (self.host, self.mesh_base_port + d.receiver))
            except OSError:
                self.send_errors += 1
        return len(due)

    def stats(self) -> dict[str, Any]:
        """:meth:`NetworkModel.stats` plus ``send_errors``."""
        return {**self.model.stats(), "send_errors": self.send_errors}

    def close(self) -> None:
        """Close the sockets."""
        for sock in self._socks:
            sock.close()

    def __enter__(self) -> MeshRelay:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
