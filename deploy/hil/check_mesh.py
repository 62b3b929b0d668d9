#!/usr/bin/env python3
"""HIL check of the observation-sharing mesh, with the companion's own mesh link and team key.

Binds ``mesh.port``, sends an authenticated observation (as large as the scenario's grid makes it) to
every ``mesh.peers`` destination ``--rate-hz`` times a second, waits until every expected peer has been
heard, then measures for ``--seconds``: per peer, the messages received and lost (gaps in its sequence
numbers) and the one-way latency (receive time minus the sender's stamp, both on the wall clock: on
different boards it includes their clock offset, so synchronise them, e.g. with chrony). Run it on every
UAV of the team at the same time. Exit status 0 and a last line ``PASS`` when every expected peer was
heard with at most ``--max-loss`` lost, else 1 and ``FAIL: <what>``.

    check_mesh.py --config /etc/uav-search/uav0.toml         # and on uav1, uav2 ... at the same time
    check_mesh.py --config a.toml --bind 127.0.0.1 & check_mesh.py --config b.toml --bind 127.0.0.1
"""

from __future__ import annotations

import select
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from companion.assembly import load_scenario
from companion.config import load_config
from companion.mesh_link import MeshLink
from companion.mesh_link.codec import MeshKeyError, ShareMessage, encoded_size
from companion.world import ExplorationGrid

from _common import config_parser, exit_status, verdict


def wall_clock_s() -> float:
    """Wall time in s, modulo the 2**32 ms that a message's stamp holds (the same on synchronised boards)."""
    return (time.time_ns() // 1_000_000 % 2**32) / 1e3


@dataclass
class PeerStats:
    """What one peer's messages showed in the measuring window."""

    sequences: set[int] = field(default_factory=set)
    latencies_s: list[float] = field(default_factory=list)

    def lost(self) -> int:
        """Sequence numbers missing between the first and the last one received."""
        return max(self.sequences) - min(self.sequences) + 1 - len(self.sequences) if self.sequences else 0


def exchange(link: MeshLink, message: ShareMessage, period_s: float, until_s: float,
             stats: dict[int, PeerStats] | None, done: Callable[[], bool] | None = None) -> None:
    """Publish every ``period_s`` and receive until ``until_s`` (monotonic) or ``done()``; record into ``stats``."""
    next_send = time.monotonic()
    while (now := time.monotonic()) < until_s and not (done is not None and done()):
        if now >= next_send:
            link.publish(message)
            next_send += period_s
        select.select([link], [], [], max(0.0, min(next_send, until_s) - time.monotonic()))
        for m in link.poll(repeat=False):
            if stats is not None:
                s = stats.setdefault(m.sender_id, PeerStats())
                s.sequences.add(m.sequence)
                s.latencies_s.append(wall_clock_s() - m.timestamp_s)


def check(config_path: Path, bind: str, seconds: float, rate_hz: float, expect: int | None, wait_s: float,
          max_loss: float) -> bool:
    """The whole check; True when it passed."""
    cfg = load_config(config_path)
    mesh = cfg.mesh
    if mesh.key_file is None:
        print("FAIL: mesh.key_file is not set: the mesh needs the team key")
        return False
    expect = len(mesh.peers) if expect is None else expect
    grid = ExplorationGrid(load_scenario(cfg))
    try:
        link = MeshLink.from_config(cfg, grid_cells=grid.n_cells, clock=wall_clock_s, host=bind,
                                    relay_detection=False)
    except (MeshKeyError, OSError) as err:
        print(f"FAIL: {err}")
        return False
    with link:
        message = link.make_message(explored=frozenset(range(0, grid.n_cells, 2)))  # the longest datagram
        print(f"mesh: uav {cfg.uav.index} on udp {link.address[0]}:{link.address[1]} -> {', '.join(mesh.peers)}; "
              f"{encoded_size(message)}-byte datagrams at {rate_hz:g} Hz; waiting for {expect} peer(s)")
        period = 1.0 / rate_hz
        exchange(link, message, period, time.monotonic() + wait_s, None, lambda: len(link.live_peers()) >= expect)
        heard = link.live_peers()
        print(f"  heard {len(heard)} peer(s) {heard} after the wait; measuring for {seconds:g} s")
        stats: dict[int, PeerStats] = {}
        exchange(link, message, period, time.monotonic() + seconds, stats)
        counters, peers = link.counters, link.peers()
    problems = []
    for pid, s in sorted(stats.items()):
        lat_ms = 1e3 * np.asarray(s.latencies_s)
        n, lost = len(s.sequences), s.lost()
        loss = lost / (n + lost)
        print(f"  uav {pid} ({peers[pid].address[0]}:{peers[pid].address[1]}): {n} received, {lost} lost "
              f"({100 * loss:.1f} %), one-way latency median {np.median(lat_ms):.1f} ms, "
              f"95 % {np.percentile(lat_ms, 95):.1f} ms, max {lat_ms.max():.1f} ms")
        if loss > max_loss:
            problems.append(f"uav {pid}: {100 * loss:.0f} % lost > {100 * max_loss:g} %")
    print(f"  datagrams: {counters.sent} sent ({counters.send_errors} send errors), {counters.received} received, "
          f"{counters.applied} accepted, dropped: {counters.forged} forged, {counters.late} stale, "
          f"{counters.duplicate} duplicate, {counters.replayed} replayed, {counters.malformed} malformed")
    if counters.forged:
        print("  forged datagrams: a peer signs with another key (every UAV needs the same mesh.key_file)")
    if counters.late:
        print("  stale datagrams: a peer's clock is more than 5 s off this board's (synchronise the clocks)")
    if len(stats) < expect:
        problems.append(f"heard {len(stats)} of {expect} peer(s) in the window")
    return verdict(problems)


def main(argv: list[str] | None = None) -> int:
    """Command line; exit status 0 on PASS, 1 on FAIL, 2 for a bad configuration."""
    p = config_parser(__doc__)
    p.add_argument("--bind", default="0.0.0.0", help="address to bind mesh.port on (default: all interfaces)")
    p.add_argument("--seconds", type=float, default=10.0, help="measuring window, s (default 10)")
    p.add_argument("--rate-hz", type=float, default=10.0, help="messages per second (default 10)")
    p.add_argument("--expect-peers", type=int, help="peers that must answer (default: the mesh.peers count)")
    p.add_argument("--wait-s", type=float, default=30.0, help="wait this long for the peers to start (default 30)")
    p.add_argument("--max-loss", type=float, default=0.2, help="largest acceptable loss fraction (default 0.2)")
    args = p.parse_args(argv)
    return exit_status(lambda: check(args.config, args.bind, args.seconds, args.rate_hz, args.expect_peers,
                                     args.wait_s, args.max_loss))


if __name__ == "__main__":
    sys.exit(main())
