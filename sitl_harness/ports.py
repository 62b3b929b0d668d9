"""Free loopback ports for a mission (so that several missions, or tests, run on one machine at once)."""

from __future__ import annotations

import socket

__all__ = ["free_tcp_base", "free_udp_base"]


def free_tcp_base(count: int, host: str = "127.0.0.1") -> int:
    """A base port such that base .. base+count-1 are all free TCP ports on ``host``."""
    return _free_base(count, socket.SOCK_STREAM, host)


def free_udp_base(count: int, host: str = "127.0.0.1") -> int:
    """A base port such that base .. base+count-1 are all free UDP ports on ``host``."""
    return _free_base(count, socket.SOCK_DGRAM, host)


def _free_base(count: int, kind: int, host: str) -> int:
    """Probe: a port the kernel hands out, then bind the run above it; retry when one is taken.

    The ports are released before returning, so another process may take one in between: callers
    that bind them later report the clash (``OSError``) rather than share a port.
    """
    for _ in range(200):
        with socket.socket(socket.AF_INET, kind) as probe:
            probe.bind((host, 0))
            base = probe.getsockname()[1]
        if base + count >= 65535:
            continue
        socks = []
        try:
            for k in range(count):
                s = socket.socket(socket.AF_INET, kind)
                socks.append(s)
                s.bind((host, base + k))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError(f"no run of {count} free ports found on {host}")
