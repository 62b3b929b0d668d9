"""The UDP transport on loopback: exchange, rejections, peer table, double-check, detection repeat."""

from __future__ import annotations

import random
import select
import socket
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path

import pytest

from companion.config import load_config
from companion.mesh_link import VERSION, MeshLink, ShareMessage, encode
from tests.conftest import free_udp_base
from tests.mesh.conftest import KEY, FakeClock

N_CELLS = 374
HOST = "127.0.0.1"


@contextmanager
def team(n: int, clock: FakeClock, **kwargs: object) -> Iterator[list[MeshLink]]:
    """``n`` links on free loopback ports, each sending unicast to all the others."""
    base = free_udp_base(n)
    with ExitStack() as stack:
        links = [
            stack.enter_context(MeshLink(
                i, KEY, grid_cells=N_CELLS, host=HOST, port=base + i, team_size=n, clock=clock,
                peers=[f"{HOST}:{base + j}" for j in range(n) if j != i], **kwargs))  # type: ignore[arg-type]
            for i in range(n)
        ]
        yield links


def poll_until(link: MeshLink, count: int, timeout_s: float = 2.0) -> list[ShareMessage]:
    """Poll until ``count`` messages were accepted (loopback delivery is immediate but asynchronous)."""
    got: list[ShareMessage] = []
    while len(got) < count:
        ready, _, _ = select.select([link], [], [], timeout_s)
        if not ready:
            break
        got += link.poll()
    return got


def drain(link: MeshLink) -> None:
    """Poll until nothing more arrives for 50 ms."""
    while select.select([link], [], [], 0.05)[0]:
        link.poll()


def test_two_links_exchange_messages(clock: FakeClock) -> None:
    with team(2, clock) as (a, b):
        assert a.address[0] == HOST and b.address[1] == a.address[1] + 1
        sent = a.publish(a.make_message(explored={1, 2, 3}, latest_cell=3, explorer_id=0, x_m=1.5, y_m=-2.0,
                                        altitude_m=1.2))
        assert sent.sender_id == 0 and sent.timestamp_s == clock()
        (got,) = poll_until(b, 1)
        assert got == sent
        clock.advance(0.5)
        sent_b = b.publish(b.make_message(explored={7}))
        (got_a,) = poll_until(a, 1)
        assert got_a == sent_b and got_a.sender_id == 1
        assert a.counters.sent == 1 and b.counters.received == 1 and b.counters.applied == 1
        assert b.counters.dropped == 0
        info = b.peers()[0]
        assert info.live and info.messages == 1 and info.latest == sent and info.address == a.address


def test_sequence_increases_and_publish_checks_grid(clock: FakeClock) -> None:
    with team(2, clock) as (a, b):
        s1 = a.publish(a.make_message()).sequence
        s2 = a.publish(a.make_message()).sequence
        assert s2 == s1 + 1
        assert len(poll_until(b, 2)) == 2
        with pytest.raises(ValueError, match="grid"):
            a.publish(ShareMessage(0, n_cells=156))


def test_rejections_are_counted_never_raised(clock: FakeClock) -> None:
    with team(2, clock) as (a, b), socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as raw:
        m = a.publish(a.make_message(explored={5}))
        poll_until(b, 1)
        captured = encode(m, KEY)
        stranger = encode(ShareMessage(0, sequence=m.sequence + 1, timestamp_s=clock(), n_cells=N_CELLS,
                                       explored=range(N_CELLS)), b"not the team key!!")
        small_grid = encode(ShareMessage(0, sequence=m.sequence + 2, timestamp_s=clock(), n_cells=156), KEY)
        for data in (captured, stranger, small_grid, b"", bytes([VERSION]) + b"\x01" * 59, bytes(2000)):
            raw.sendto(data, b.address)
        drain(b)
        c = b.counters
        assert (c.received, c.applied, c.dropped) == (7, 1, 6)
        assert (c.duplicate, c.forged, c.malformed) == (1, 2, 3)
        assert c.by_reason == {"duplicate": 1, "forged": 2, "grid_mismatch": 1, "truncated": 1, "oversized": 1}
        assert b.confirmed_cells(0) == frozenset()


def test_replayed_stale_own_and_unknown_sender(clock: FakeClock) -> None:
    with team(2, clock, replay_window=8, max_age_s=2.0) as (a, b):
        old = encode(a.publish(a.make_message()), KEY)
        for _ in range(10):
            a.publish(a.make_message())
        drain(b)
        assert b.counters.applied == 11
        assert b.receive_datagram(old) is None and b.counters.replayed == 1
        late = encode(ShareMessage(0, sequence=2**32 - 1, timestamp_s=clock() - 2.5, n_cells=N_CELLS), KEY)
        assert b.receive_datagram(late) is None and b.counters.late == 1
        own = encode(ShareMessage(1, sequence=1, timestamp_s=clock(), n_cells=N_CELLS), KEY)
        assert b.receive_datagram(own) is None and b.counters.own == 1
        outsider = encode(ShareMessage(7, sequence=1, timestamp_s=clock(), n_cells=N_CELLS), KEY)
        assert b.receive_datagram(outsider) is None and b.counters.by_reason["unknown_sender"] == 1
        assert b.counters.dropped == 4 and b.counters.received == 15


def test_receiver_survives_random_datagrams(clock: FakeClock) -> None:
    rng = random.Random(7)
    with team(2, clock) as (a, b):
        valid = encode(a.publish(a.make_message(explored=range(0, N_CELLS, 5))), KEY)
        for _ in range(3000):
            data = bytearray(valid if rng.random() < 0.5 else rng.randbytes(rng.randrange(0, 1300)))
            if data:
                data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
            assert b.receive_datagram(bytes(data)) is None
        drain(b)
        c = b.counters
        assert c.received == c.applied + c.dropped == 3001 and c.applied == 1


def test_double_check_applies_cells_after_two_agreeing_messages(clock: FakeClock) -> None:
    seen: list[tuple[int, frozenset[int]]] = []
    with team(2, clock) as (a, b):
        b.on_confirmed = lambda peer, cells: seen.append((peer, cells))
        a.publish(a.make_message(explored={1, 2, 3}))
        poll_until(b, 1)
        assert b.confirmed_cells(0) == frozenset() and b.take_confirmed() == {} and seen == []
        a.publish(a.make_message(explored={1, 2, 3, 4}))
        poll_until(b, 1)
        assert b.confirmed_cells(0) == {1, 2, 3}
        assert b.take_confirmed() == {0: frozenset({1, 2, 3})} and seen == [(0, frozenset({1, 2, 3}))]
        assert b.take_confirmed() == {}
        a.publish(a.make_message(explored={1, 2, 3, 4, 9}))
        poll_until(b, 1)
        assert b.confirmed_cells(0) == {1, 2, 3, 4}
        assert b.take_confirmed() == {0: frozenset({4})} and seen[-1] == (0, frozenset({4}))
        a.publish(a.make_message(explored={1, 2, 3, 4, 20}))  # 9 contradicted by the latest: not applied
        poll_until(b, 1)
        assert b.take_confirmed() == {} and b.team_explored() == {1, 2, 3, 4}


def test_double_check_orders_by_sequence(clock: FakeClock) -> None:
    with team(2, clock) as (a, b):
        m1 = a.publish(a.make_message(explored={1}))
        m2 = a.publish(a.make_message(explored={1, 2}))
        m3 = a.publish(a.make_message(explored={1, 2, 3}))
        drain(b)
        b2 = [encode(m, KEY) for m in (m1, m2, m3)]
        with MeshLink(1, KEY, grid_cells=N_CELLS, host=HOST, team_size=2, clock=clock) as c:
            for data in (b2[2], b2[0], b2[1]):  # m3 first, then the older ones
                c.receive_datagram(data)
            assert c.confirmed_cells(0) == {1, 2}  # m3 and m2, the two latest by sequence
            assert c.peers()[0].latest == m3


def test_peer_goes_lost_after_timeout(clock: FakeClock) -> None:
    with team(2, clock, peer_timeout_s=3.0) as (a, b):
        assert b.peer_status(0) == "unknown"
        a.publish(a.make_message())
        poll_until(b, 1)
        assert b.peer_status(0) == "live" and b.live_peers() == [0]
        clock.advance(3.0)
        assert b.peer_status(0) == "live"
        clock.advance(0.01)
        b.poll()
        assert b.peer_status(0) == "lost" and b.live_peers() == [] and not b.peers()[0].live
        a.publish(a.make_message())
        poll_until(b, 1)
        assert b.peer_status(0) == "live"


def test_detection_repeated_until_acked(clock: FakeClock) -> None:
    with team(3, clock, detection_repeat_s=0.25, relay_detection=False) as (a, b, c):
        for link in (a, b, c):
            link.publish(link.make_message())
        for link in (a, b, c):
            poll_until(link, 2)
        assert a.live_peers() == [1, 2] and a.unacked_peers() == [] and not a.detection_acked
        a.publish(a.make_message(target_detected=True, target_x_m=4.2, target_y_m=-1.0, detector_id=0))
        assert a.unacked_peers() == [1, 2] and a.team_detection == (0, 4.2, -1.0)
        for _ in range(3):  # not acknowledged: re-sent every 0.25 s, never more often
            clock.advance(0.125)
            a.poll()
            clock.advance(0.125)
            a.poll()
        assert a.counters.resent == 3
        got = poll_until(b, 4)
        assert len(got) == 4 and all(m.target_detected and m.detector_id == 0 for m in got)
        assert len({m.sequence for m in got}) == 4  # fresh sequence numbers, not replays
        b.publish(b.make_message(target_detected=True, target_x_m=4.2, target_y_m=-1.0, detector_id=0))  # ack
        poll_until(a, 1)
        assert a.unacked_peers() == [2] and not a.detection_acked
        clock.advance(0.3)
        a.poll()
        assert a.counters.resent == 4
        c.publish(c.make_message(target_detected=True, target_x_m=4.2, target_y_m=-1.0, detector_id=0))  # ack
        poll_until(a, 1)
        assert a.detection_acked and a.peers()[2].acked_detection
        clock.advance(1.0)
        a.poll()
        assert a.counters.resent == 4  # every live peer acknowledged: no more repeats


def test_relay_acknowledges_at_once(clock: FakeClock) -> None:
    with team(3, clock) as (a, b, c):
        for link in (a, b, c):
            link.publish(link.make_message(explored={link.node_id}))
        for link in (a, b, c):
            poll_until(link, 2)
        a.publish(a.make_message(target_detected=True, target_x_m=1.0, target_y_m=2.0, detector_id=0))
        for link in (b, c):  # each hears it and acknowledges with its latest message carrying the detection
            assert poll_until(link, 1)
            assert link.team_detection == (0, 1.0, 2.0) and link.counters.resent == 1
        poll_until(a, 2)
        assert a.detection_acked and a.counters.resent == 0
        relayed = b.publish(b.make_message(explored={1, 5}))  # b's own status has no detection: relayed
        assert relayed.target_detected and relayed.detector_id == 0 and relayed.target_x_m == 1.0


def test_lost_peer_and_end_of_mission_stop_repeats(clock: FakeClock) -> None:
    with team(2, clock, relay_detection=False, peer_timeout_s=1.0) as (a, b):
        b.publish(b.make_message())
        poll_until(a, 1)
        a.publish(a.make_message(target_detected=True, detector_id=0))
        clock.advance(0.5)
        a.poll()
        assert a.counters.resent == 1
        a.end_mission()
        clock.advance(0.3)
        a.poll()
        assert a.counters.resent == 1
    with team(2, clock, relay_detection=False, peer_timeout_s=1.0) as (a, b):
        b.publish(b.make_message())
        poll_until(a, 1)
        a.publish(a.make_message(target_detected=True, detector_id=0))
        clock.advance(1.5)  # b is lost: nobody left to acknowledge
        a.poll()
        assert a.counters.resent == 0 and a.detection_acked


def test_closed_link(clock: FakeClock) -> None:
    with team(1, clock) as (a,):
        assert not a.closed
    assert a.closed and a.poll() == []
    a.close()


def test_broadcast_mode_sets_the_socket_option() -> None:
    with MeshLink(0, KEY, grid_cells=N_CELLS, host=HOST, mode="broadcast", peers=["127.255.255.255:9"]) as link:
        sock = socket.socket(fileno=socket.dup(link._udp.sock.fileno()))
        with sock:
            assert sock.getsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST) == 1
    with pytest.raises(ValueError, match="not a multicast group"):
        MeshLink(0, KEY, grid_cells=N_CELLS, host=HOST, mode="multicast", peers=["127.0.0.1:9"])


def test_from_config(tmp_path: Path, clock: FakeClock) -> None:
    (tmp_path / "mesh.key").write_text(KEY.hex())
    port = free_udp_base(1)
    cfg_file = tmp_path / "uav1.toml"
    cfg_file.write_text(f'[uav]\nindex = 1\n[mesh]\nenabled = true\nport = {port}\nkey_file = "mesh.key"\n'
                        f'peers = ["127.0.0.1:{port + 1}"]\n')
    cfg = load_config(cfg_file)
    with MeshLink.from_config(cfg, grid_cells=N_CELLS, clock=clock, host=HOST) as link:
        assert link.node_id == 1 and link.address == (HOST, port) and link.team_size == 3
        assert link.destinations == [(HOST, port + 1)]


def test_bad_parameters() -> None:
    with pytest.raises(ValueError):
        MeshLink(3, KEY, grid_cells=N_CELLS, team_size=3, host=HOST)
    with pytest.raises(ValueError):
        MeshLink(0, b"short", grid_cells=N_CELLS, host=HOST)
    with pytest.raises(ValueError):
        MeshLink(0, KEY, grid_cells=N_CELLS, host=HOST, peers=["nohostport"])
