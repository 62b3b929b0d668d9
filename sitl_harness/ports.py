"""Free loopback ports for a mission (so that several missions, or tests, run on one machine at once).

The ports are drawn outside the kernel's ephemeral range (``/proc/sys/net/ipv4/ip_local_port_range``): a port
is free when it is found but is bound only later, by a companion started afterwards, and in between the kernel
hands ephemeral ports to every socket that binds port 0 or connects (MAVSDK's, the camera clients', a live
view's). A port from that range could go to one of them (seen in CI: a companion's mesh port taken,
``[Errno 98] Address already in use``); one outside it can be taken only by a process that names it.
"""

from __future__ import annotations

import contextlib
import random
import socket
from collections.abc import Sequence
from pathlib import Path

__all__ = ["ephemeral_range", "free_tcp_base", "free_udp_base", "free_udp_bases"]

#: Lowest port drawn from (below it lie many services' registered ports).
LOWEST_PORT = 10000
#: Where Linux's ephemeral range is read, as "low high".
EPHEMERAL_RANGE_FILE = Path("/proc/sys/net/ipv4/ip_local_port_range")


def free_tcp_base(count: int, host: str = "127.0.0.1") -> int:
    """A base port such that base .. base+count-1 are all free TCP ports on ``host``."""
    return _free_bases([count], socket.SOCK_STREAM, host)[0]


def free_udp_base(count: int, host: str = "127.0.0.1") -> int:
    """A base port such that base .. base+count-1 are all free UDP ports on ``host``."""
    return _free_bases([count], socket.SOCK_DGRAM, host)[0]


def free_udp_bases(counts: Sequence[int], host: str = "127.0.0.1") -> list[int]:
    """One base per count, each starting a run of that many free UDP ports on ``host``, no two runs overlapping.

    Each run is found while the runs before it are still bound, so none can land on another (separate probes
    could: seen, a mission's mesh port on its own relay's, which cost that UAV its mesh link).
    """
    return _free_bases(counts, socket.SOCK_DGRAM, host)


def ephemeral_range(path: Path = EPHEMERAL_RANGE_FILE) -> tuple[int, int]:
    """The kernel's ephemeral port range ``(low, high)``, inclusive; IANA's 49152-65535 where it cannot be read."""
    try:
        low, high = (int(v) for v in path.read_text().split())
    except (OSError, ValueError):
        return 49152, 65535
    return low, high


def _free_bases(counts: Sequence[int], kind: int, host: str) -> list[int]:
    """Draw runs of free ports outside the ephemeral range; hold every run found until all are.

    The ports are released before returning, so another process may take one in between: callers
    that bind them later report the clash (``OSError``) rather than share a port.
    """
    rng = random.Random()  # which free port a mission gets changes nothing it computes: not seeded
    ephemeral = ephemeral_range()
    with contextlib.ExitStack() as held:
        return [_bind_run(count, kind, host, held, rng, ephemeral) for count in counts]


def _draw(rng: random.Random, count: int, low: int, high: int) -> int:
    """A base whose run of ``count`` ports lies in [LOWEST_PORT, 65535] and outside [low, high]."""
    spans = [(LOWEST_PORT, low - count), (high + 1, 65536 - count)]
    spans = [(a, b) for a, b in spans if b > a]
    if not spans:  # the ephemeral range covers everything: let the kernel choose, as before
        return 0
    weights = [b - a for a, b in spans]
    a, b = rng.choices(spans, weights=weights)[0]
    return rng.randrange(a, b)


def _bind_run(count: int, kind: int, host: str, held: contextlib.ExitStack, rng: random.Random,
              ephemeral: tuple[int, int]) -> int:
    """Bind a run of ``count`` free ports drawn outside ``ephemeral``, kept open on ``held``; its first port."""
    for _ in range(200):
        base = _draw(rng, count, *ephemeral)
        if base == 0:
            with socket.socket(socket.AF_INET, kind) as probe:
                probe.bind((host, 0))
                base = probe.getsockname()[1]
            if base + count > 65536:
                continue
        run: list[socket.socket] = []
        try:
            for k in range(count):
                s = socket.socket(socket.AF_INET, kind)
                run.append(s)
                s.bind((host, base + k))
        except OSError:
            for s in run:
                s.close()
            continue
        for s in run:
            held.enter_context(s)
        return base
    raise RuntimeError(f"no run of {count} free ports found on {host}")
