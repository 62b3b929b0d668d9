"""Valid or marked (issue 13): real `sitl-harness` processes and companions on loopback.

A campaign started on an empty numba cache builds the compiled code once before any clock and has no invalid
run; a companion that really stalls (SIGSTOP for longer than the step time-out) is dropped from the lockstep,
comes back, and its mission is marked invalid with the reason.
"""

from __future__ import annotations

import csv
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from companion.flightlog import read_flight_log
from tests.conftest import ROOT, SCENARIO_ONE, pid_of_companion

MISSION_WALL_S = 600  # a hung mission fails the test instead of hanging CI


@pytest.mark.integration
def test_a_campaign_on_an_empty_numba_cache_has_no_invalid_run(tmp_path: Path) -> None:
    """A 1-UAV mission right after a fresh install's warm-up, t_max 8 s (one mission at a time: a shared machine)."""
    out = tmp_path / "campaign"
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "NUMBA_CACHE_DIR": str(tmp_path / "numba")}
    proc = subprocess.run(
        [sys.executable, "-m", "sitl_harness.cli", "campaign", "--scenario", str(SCENARIO_ONE), "--uavs", "1",
         "--strategy", "informed", "--reward", "B", "--target", "P1", "--runs", "1", "--workers", "1",
         "--t-max-s", "8", "--timeout-s", "600", "--out", str(out)],
        capture_output=True, text=True, cwd=ROOT, timeout=900, env=env)
    with (out / "results.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert proc.returncode == 0, proc.stdout + proc.stderr + json.dumps(rows, indent=1)
    built = re.search(r"compiling the planner \(.*\)\.\.\. done in \d+ s \((\d+) function\(s\) compiled\)",
                      proc.stderr)
    assert built and int(built[1]) > 0, proc.stderr  # the cache was empty: the warm-up compiled
    assert len(rows) == 1 and {r["status"] for r in rows} == {"ok"}, rows
    for r in rows:
        summary = json.loads((out / "runs" / r["run_id"] / "summary.json").read_text())
        assert summary["valid"] is True and summary["invalid_reasons"] == [], summary["invalid_reasons"]
        assert "compiling the planner" not in (out / "runs" / r["run_id"] / "mission.log").read_text()
    with (out / "summary.csv").open(newline="") as f:
        (record,) = csv.DictReader(f)
    assert (record["runs"], record["failed"], record["invalid"]) == ("1", "0", "0")


@pytest.mark.integration
def test_a_companion_that_stalls_is_dropped_and_the_mission_marked_invalid(tmp_path: Path) -> None:
    """SIGSTOP the companion for 6 s in its search (the step time-out is 2 s), then SIGCONT: it rejoins."""
    out = tmp_path / "stall"
    cmd = [sys.executable, "-m", "sitl_harness.cli", "run", "--scenario", str(SCENARIO_ONE), "--uavs", "1",
           "--target", "P1", "--seed", "1", "--t-max-s", "20", "--step-timeout-s", "2", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        deadline = time.monotonic() + MISSION_WALL_S
        while "search" not in _phases(out / "uav0"):
            assert proc.poll() is None and time.monotonic() < deadline, "the mission ended before its search"
            time.sleep(0.2)
        victim = pid_of_companion(out / "uav0.toml")
        os.kill(victim, signal.SIGSTOP)
        time.sleep(6.0)
        os.kill(victim, signal.SIGCONT)
        text, _ = proc.communicate(timeout=MISSION_WALL_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 3, text  # ran, but invalid
    summary = json.loads((out / "summary.json").read_text())
    assert summary["valid"] is False
    assert any(re.fullmatch(r"uav0 dropped from the lockstep at t=[\d.]+ s \(back at t=[\d.]+ s\)", r)
               for r in summary["invalid_reasons"]), summary["invalid_reasons"]
    assert "INVALID" in text  # (its UAV met the failsafe while it was away: its outcome is its own)


def _phases(log_dir: Path) -> list[str]:
    """The phases a companion's flight log holds so far (it is flushed every second)."""
    logs = sorted(log_dir.glob("*.mcap"))
    if not logs:
        return []
    try:
        return [m.message["phase"] for m in read_flight_log(logs[-1]).messages if m.topic.endswith("/phase")]
    except Exception:  # a chunk still being written
        return []

