"""`sitl_harness.ports`: the port runs a mission binds never overlap."""

from __future__ import annotations

import socket

from sitl_harness.ports import free_udp_bases


def test_the_udp_runs_of_one_mission_never_overlap_and_are_free() -> None:
    """Fifty runs of three at once (a mission asks for three): pairwise disjoint, and every port bindable after."""
    bases = free_udp_bases([3] * 50)
    ports = [b + k for b in bases for k in range(3)]
    assert len(set(ports)) == len(ports)
    for port in ports:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", port))
