"""Shared test helpers: the shipped scenarios and their maps, free loopback ports and a real `sitl-harness serve`
process."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from companion.world import KnownMap, Scenario, load_scenario
from sitl_harness.ports import free_tcp_base, free_udp_base  # noqa: F401  (re-exported for the tests)

ROOT = Path(__file__).resolve().parents[1]
SCENARIO_ONE = ROOT / "scenarios" / "scenario_one.toml"
SCENARIO_TWO = ROOT / "scenarios" / "scenario_two.toml"


@pytest.fixture(scope="session")
def scenario_one() -> Scenario:
    return load_scenario(SCENARIO_ONE)


@pytest.fixture(scope="session")
def scenario_two() -> Scenario:
    return load_scenario(SCENARIO_TWO)


@pytest.fixture(scope="session")
def map_one(scenario_one: Scenario) -> KnownMap:
    return KnownMap(scenario_one)


@pytest.fixture(scope="session")
def map_two(scenario_two: Scenario) -> KnownMap:
    return KnownMap(scenario_two)


class HarnessProcess:
    """A running `sitl-harness serve` subprocess."""

    def __init__(self, proc: subprocess.Popen[str], base_port: int, log_dir: Path, banner: list[str]) -> None:
        self.proc = proc
        self.base_port = base_port
        self.log_dir = log_dir
        self.banner = banner

    def stop(self, sig: int = signal.SIGINT, timeout_s: float = 20.0) -> str:
        """Signal the harness and wait for it; return the rest of its output."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        out, _ = self.proc.communicate(timeout=timeout_s)
        return out

    def log_file(self) -> Path:
        """The truth MCAP written by this run."""
        files = sorted(self.log_dir.glob("harness-*.mcap"))
        assert len(files) == 1, files
        return files[0]


@contextmanager
def harness_process(tmp_path: Path, *args: str, uavs: int = 1, scenario: Path = SCENARIO_ONE,
                    gcs_port: int = 0, camera_base_port: int = 0) -> Iterator[HarnessProcess]:
    """Start `sitl-harness serve` on free ports, wait for its banner, stop it afterwards."""
    base = free_udp_base(uavs)
    log_dir = tmp_path / "logs"
    cmd = [sys.executable, "-m", "sitl_harness.cli", "serve", "--scenario", str(scenario), "--uavs", str(uavs),
           "--base-port", str(base), "--gcs-port", str(gcs_port), "--camera-base-port", str(camera_base_port),
           "--log-dir", str(log_dir), *args]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    banner: list[str] = []
    deadline = time.monotonic() + 60.0
    assert proc.stdout is not None
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            raise RuntimeError("harness exited early:\n" + "".join(banner))
        banner.append(line)
        if line.strip() == "ready":
            break
    try:
        yield HarnessProcess(proc, base, log_dir, banner)
    finally:
        interrupt(proc, timeout_s=20.0)


def interrupt(proc: subprocess.Popen[str], timeout_s: float) -> None:
    """SIGINT ``proc`` if it still runs and wait ``timeout_s`` for it to end; kill it if it does not."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()


@pytest.fixture
def scenario_one_path() -> Path:
    return SCENARIO_ONE


def pid_of_companion(config: Path) -> int:
    """The pid of the `companion run --config <config>` process (from /proc)."""
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            argv = (proc / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if str(config).encode() in argv and b"companion.cli" in argv:
            return int(proc.name)
    raise AssertionError(f"no companion process runs {config}")
