"""sd_notify: the companion's ServiceNotifier against a real AF_UNIX datagram socket, and a real `companion run`."""

from __future__ import annotations

import logging
import os
import socket
import subprocess
import sys
import threading
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from companion.service import ServiceNotifier
from tests.conftest import ROOT, SCENARIO_ONE, free_tcp_base, harness_process


class FakeClock:
    def __init__(self) -> None:
        self.t_s = 100.0

    def __call__(self) -> float:
        return self.t_s


@contextmanager
def listener(address: str | bytes) -> Iterator[socket.socket]:
    """A bound AF_UNIX datagram socket, as systemd's notification socket."""
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock:
        sock.bind(address)
        sock.settimeout(2.0)
        yield sock


def pending(sock: socket.socket) -> list[str]:
    """Every datagram waiting on ``sock``."""
    out = []
    sock.setblocking(False)
    try:
        while True:
            out.append(sock.recv(4096).decode())
    except BlockingIOError:
        return out
    finally:
        sock.settimeout(2.0)


def test_notifications_arrive_and_the_watchdog_is_rate_limited(tmp_path: Path) -> None:
    path = str(tmp_path / "notify")
    clock = FakeClock()
    with listener(path) as sock, ServiceNotifier({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "2000000"}, clock) as n:
        assert n.enabled and n.watchdog_interval_s == 2.0
        n.ready("connected to\nautopilot 1")
        n.watchdog()
        n.watchdog()  # within a quarter interval: not sent
        clock.t_s += 0.5
        n.watchdog()
        n.status("step 7")
        n.stopping()
        assert pending(sock) == ["READY=1\nSTATUS=connected to autopilot 1", "WATCHDOG=1", "WATCHDOG=1",
                                 "STATUS=step 7", "STOPPING=1"]
        assert n.sent == 5


def test_abstract_socket_name() -> None:
    name = f"uav-search-test-{uuid.uuid4().hex}"
    with listener(b"\0" + name.encode()) as sock, ServiceNotifier({"NOTIFY_SOCKET": "@" + name}) as n:
        n.ready()
        assert sock.recv(4096) == b"READY=1"


def test_outside_systemd_every_call_is_a_no_op() -> None:
    with ServiceNotifier({}) as n:
        n.ready()
        n.watchdog()
        n.status("x")
        n.stopping()
        assert not n.enabled and n.watchdog_interval_s is None and n.sent == 0


@pytest.mark.parametrize(("env", "interval"), [
    ({"WATCHDOG_USEC": "500000"}, 0.5),
    ({"WATCHDOG_USEC": "500000", "WATCHDOG_PID": str(os.getpid())}, 0.5),
    ({"WATCHDOG_USEC": "500000", "WATCHDOG_PID": str(os.getpid() + 1)}, None),  # meant for another process
    ({"WATCHDOG_USEC": "0"}, None),
    ({}, None),
])
def test_watchdog_interval(tmp_path: Path, env: dict[str, str], interval: float | None) -> None:
    path = str(tmp_path / "notify")
    with listener(path) as sock, ServiceNotifier({"NOTIFY_SOCKET": path, **env}) as n:
        assert n.watchdog_interval_s == interval
        n.watchdog()
        assert pending(sock) == (["WATCHDOG=1"] if interval else [])


def test_a_failed_send_is_logged_once_and_never_raises(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.WARNING, logger="companion.service"), \
            ServiceNotifier({"NOTIFY_SOCKET": str(tmp_path / "nobody-listens")}) as n:
        n.ready()
        n.stopping()
        assert n.sent == 0
    assert len([r for r in caplog.records if "failed" in r.getMessage()]) == 1


def test_a_full_queue_does_not_block(tmp_path: Path) -> None:
    path = str(tmp_path / "notify")
    with listener(path) as sock, ServiceNotifier({"NOTIFY_SOCKET": path}) as n:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1)
        for k in range(5000):  # nobody reads: the queue fills up, the sends are dropped
            n.status(f"step {k}")
        assert 0 < n.sent < 5000


@pytest.mark.integration
def test_companion_run_notifies_systemd(tmp_path: Path) -> None:
    path = str(tmp_path / "notify")
    received: list[str] = []
    cam = free_tcp_base(1)
    with listener(path) as sock, harness_process(tmp_path, "--clock", "lockstep", camera_base_port=cam) as hp:
        config = tmp_path / "uav0.toml"
        config.write_text(f'[scenario]\npath = "{SCENARIO_ONE}"\n[autopilot]\nurl = "udpin://127.0.0.1:{hp.base_port}"\n'
                          f'[clock]\nmode = "lockstep"\n[mission]\nt_max_s = 8.0\nhover_init_s = 1.0\n'
                          f'[camera]\nport = {cam}\n[log]\ndir = "{tmp_path / "flight-logs"}"\n')
        env = {**os.environ, "NOTIFY_SOCKET": path, "WATCHDOG_USEC": "2000000"}
        proc = subprocess.Popen([sys.executable, "-m", "companion.cli", "run", "--config", str(config)], cwd=ROOT,
                                env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)

        def read() -> None:
            sock.settimeout(0.2)
            while True:
                try:
                    received.append(sock.recv(4096).decode())
                except TimeoutError:
                    if proc.poll() is not None:
                        return

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        out, _ = proc.communicate(timeout=120)
        reader.join(timeout=5)
    assert proc.returncode == 0, out
    kinds = [m.split("\n")[0] for m in received]
    assert kinds[0] == "READY=1", kinds
    assert kinds.count("WATCHDOG=1") >= 3 and kinds[-1] == "STOPPING=1", kinds
