"""Free loopback ports for a mission (so that several missions, or tests, run on one machine at once)."""

from __future__ import annotations

import contextlib
import socket
from collections.abc import Sequence

__all__ = ["free_tcp_base", "free_udp_base", "free_udp_bases"]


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


def _free_bases(counts: Sequence[int], kind: int, host: str) -> list[int]:
    """Probe: a port the kernel hands out, then bind the run above it; retry when one is taken; hold every run
    found until all are.

    The ports are released before returning, so another process may take one in between: callers
    that bind them later report the clash (``OSError``) rather than share a port.
    """
    with contextlib.ExitStack() as held:
        return [_bind_run(count, kind, host, held) for count in counts]


def _bind_run(count: int, kind: int, host: str, held: contextlib.ExitStack) -> int:
    """Bind a run of ``count`` free ports, kept open on ``held``; its first port."""
    for _ in range(200):
        with socket.socket(socket.AF_INET, kind) as probe:
            probe.bind((host, 0))
            base = probe.getsockname()[1]
        if base + count >= 65535:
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
