"""Issue 14's mesh attacks: junk that crowds out peers, another mission's messages, sequence wrap, non-canonical
encodings, and a configuration that asks for the mesh without a key."""

from __future__ import annotations

import select
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from companion.mesh_link import DecodeReason, MeshDecodeError, MeshLink, ShareMessage, decode, encode, mission_tag
from companion.mesh_link.codec import HEADER_BYTES, TAG_BYTES
from tests.mesh.conftest import KEY, FakeClock

HOST = "127.0.0.1"
N_CELLS = 156  # scenario one


def _wait(link: MeshLink, count: int, timeout_s: float = 10.0) -> list[ShareMessage]:
    """Poll until ``count`` messages were accepted or nothing arrives for ``timeout_s``."""
    got: list[ShareMessage] = []
    while len(got) < count and select.select([link], [], [], timeout_s)[0]:
        got += link.poll()
    return got


def _reader_settled(link: MeshLink, quiet_s: float = 0.3, timeout_s: float = 10.0) -> None:
    """Wait until the link's reader thread has read nothing more for ``quiet_s`` (no poll: the mission polls once
    per step, and the reader alone must keep the junk from pushing a genuine datagram out)."""
    deadline = time.monotonic() + timeout_s
    seen, since = -1, time.monotonic()
    while time.monotonic() < deadline:
        n = link._udp.flooded  # grows with every junk datagram read once its queue is full
        if n != seen:
            seen, since = n, time.monotonic()
        elif time.monotonic() - since >= quiet_s:
            return
        time.sleep(0.02)


def test_a_burst_of_junk_does_not_push_a_genuine_message_out(clock: FakeClock) -> None:
    """The socket's default buffer held about 256 small datagrams, and the mission polls once per step: 300 junk
    datagrams of 63 bytes then a genuine one used to lose the genuine one."""
    with MeshLink(0, KEY, grid_cells=N_CELLS, host=HOST, team_size=2, clock=clock) as rx, \
            MeshLink(1, KEY, grid_cells=N_CELLS, host=HOST, team_size=2, clock=clock, peers=[rx.address]) as tx:
        flood = ("import socket\ns = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)\n"
                 f"for k in range(3000):\n    s.sendto(bytes([k % 256]) * 63, {rx.address!r})\n")
        subprocess.run([sys.executable, "-c", flood], check=True, timeout=60)  # an attacker's process
        _reader_settled(rx)  # on a loaded machine the reader thread may still be draining the socket
        sent = tx.publish(tx.make_message(explored={4}))
        got = _wait(rx, 1)
        assert got == [sent]
        c = rx.counters
        assert c.applied == 1 and c.flooded > 0 and c.received == c.applied + c.dropped


def test_a_message_of_another_mission_is_rejected(clock: FakeClock) -> None:
    """A recording of yesterday's mission under the same (persistent) team key must not end today's search."""
    yesterday = ShareMessage(1, sequence=123456, timestamp_s=clock(), n_cells=N_CELLS, target_detected=True,
                             detector_id=1, target_x_m=3.0, target_y_m=-2.0, mission=mission_tag("yesterday"))
    with MeshLink(0, KEY, grid_cells=N_CELLS, host=HOST, port=0, team_size=3, clock=clock, reader=False,
                  mission_id="today") as link:
        assert link.receive_datagram(encode(yesterday, KEY)) is None
        assert link.counters.other_mission == 1 and link.team_detection is None
        today = ShareMessage(**{**yesterday.__dict__, "mission": mission_tag("today")})
        assert link.receive_datagram(encode(today, KEY)) == today


def test_a_detection_stamped_ahead_of_the_clock_is_rejected() -> None:
    """The issue's example: mission time 10 s, a message stamped 300 s (an earlier, longer mission) was accepted."""
    link = MeshLink(0, KEY, grid_cells=N_CELLS, host=HOST, port=0, team_size=3, clock=lambda: 10.0, reader=False)
    with link:
        m = ShareMessage(1, sequence=123456, timestamp_s=300.0, n_cells=N_CELLS, target_detected=True, detector_id=1,
                         target_x_m=3.0, target_y_m=-2.0)
        assert link.receive_datagram(encode(m, KEY)) is None
        assert link.counters.by_reason == {"future": 1} and link.team_detection is None


@pytest.mark.parametrize("first", [2**32 - 3, None], ids=["across 2**32", "the default, from the wall clock"])
def test_sequence_numbers_do_not_wrap_into_silence(clock: FakeClock, first: int | None) -> None:
    with MeshLink(0, KEY, grid_cells=N_CELLS, host=HOST, team_size=2, clock=clock) as rx, \
            MeshLink(1, KEY, grid_cells=N_CELLS, host=HOST, team_size=2, clock=clock, peers=[rx.address],
                     first_sequence=first) as tx:
        sent = [tx.publish(tx.make_message()) for _ in range(8)]
        assert _wait(rx, len(sent)) == sent
        assert rx.counters.replayed == 0 and sent[-1].sequence > 2**32 - 1


def test_a_bitset_where_run_lengths_are_shorter_is_not_canonical() -> None:
    import hashlib
    import hmac

    m = ShareMessage(0, n_cells=374)  # nothing explored: one run of 374 (2 bytes) against a 47-byte bitset
    body = encode(m, KEY)[:-TAG_BYTES]
    raw = bytearray(body[:HEADER_BYTES]) + np.packbits(np.zeros(374, bool), bitorder="little").tobytes()
    raw[1] &= ~0x04  # the run-length flag off
    forged = bytes(raw) + hmac.new(KEY, bytes(raw), hashlib.sha256).digest()[:TAG_BYTES]
    with pytest.raises(MeshDecodeError) as err:
        decode(forged, KEY)
    assert err.value.reason == DecodeReason.MALFORMED and "run-length coding is shorter" in str(err.value)


def test_a_released_memoryview_is_a_decode_error() -> None:
    view = memoryview(encode(ShareMessage(0, n_cells=N_CELLS), KEY))
    view.release()
    with pytest.raises(MeshDecodeError) as err:
        decode(view, KEY)
    assert err.value.reason == DecodeReason.MALFORMED


def test_a_companion_that_asks_for_the_mesh_without_its_key_exits_2(tmp_path: Path) -> None:
    root = Path(__file__).resolve().parents[2]
    config = tmp_path / "uav0.toml"
    config.write_text(f'[scenario]\npath = "{root / "scenarios" / "scenario_one.toml"}"\n[camera]\nsource = "none"\n'
                      f'[mesh]\nenabled = true\nkey_file = "no-such.key"\n[log]\ndir = "{tmp_path / "logs"}"\n')
    proc = subprocess.run([sys.executable, "-m", "companion.cli", "run", "--config", str(config)], cwd=root,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc
    assert "no-such.key" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "logs").exists()  # nothing flown, nothing written
