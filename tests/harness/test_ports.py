"""`sitl_harness.ports`: the port runs a mission binds never overlap and are none the kernel hands out."""

from __future__ import annotations

import socket
from pathlib import Path

import pytest

from sitl_harness.ports import LOWEST_PORT, ephemeral_range, free_tcp_base, free_udp_bases


def test_the_udp_runs_of_one_mission_never_overlap_and_are_free() -> None:
    """Fifty runs of three at once (a mission asks for three): pairwise disjoint, and every port bindable after."""
    bases = free_udp_bases([3] * 50)
    ports = [b + k for b in bases for k in range(3)]
    assert len(set(ports)) == len(ports)
    for port in ports:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", port))


def test_the_runs_lie_outside_the_kernels_ephemeral_range() -> None:
    """A port the kernel may hand to any socket between the probe and the companion's bind is never chosen."""
    low, high = ephemeral_range()
    for base in free_udp_bases([3] * 50) + [free_tcp_base(3) for _ in range(20)]:
        assert base >= LOWEST_PORT and not any(low <= base + k <= high for k in range(3))


def test_an_unreadable_range_falls_back_to_ianas(tmp_path: Path) -> None:
    assert ephemeral_range(tmp_path / "absent") == (49152, 65535)
    (tmp_path / "range").write_text("1024\t65535\n")
    assert ephemeral_range(tmp_path / "range") == (1024, 65535)


def test_a_range_that_covers_every_port_lets_the_kernel_choose(monkeypatch: pytest.MonkeyPatch) -> None:
    """Where the ephemeral range leaves no port outside it, the runs come from the kernel's probe, still free."""
    monkeypatch.setattr("sitl_harness.ports.ephemeral_range", lambda: (1024, 65535))
    for base in free_udp_bases([3] * 5):
        for k in range(3):
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                s.bind(("127.0.0.1", base + k))
