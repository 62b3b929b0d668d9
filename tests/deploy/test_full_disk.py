"""A full disk never stops the companion flying: the flight log reports the fault once and the mission goes on."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import ROOT, SCENARIO_ONE, free_tcp_base, harness_process

pytestmark = pytest.mark.integration


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full (every write fails with ENOSPC)")
def test_a_full_disk_is_logged_and_the_mission_flies_on(tmp_path: Path) -> None:
    log_file = tmp_path / "full.mcap"  # log.dir naming an .mcap file: the flight log writes to it
    log_file.symlink_to("/dev/full")
    cam = free_tcp_base(1)
    with harness_process(tmp_path, "--clock", "lockstep", camera_base_port=cam) as hp:
        config = tmp_path / "uav0.toml"
        config.write_text(f'[scenario]\npath = "{SCENARIO_ONE}"\n[autopilot]\nurl = "udpin://127.0.0.1:{hp.base_port}"\n'
                          f'[clock]\nmode = "lockstep"\n[mission]\nt_max_s = 8.0\nhover_init_s = 1.0\n'
                          f'[camera]\nport = {cam}\n[log]\ndir = "{log_file}"\nflush_s = 0.2\n')
        proc = subprocess.run([sys.executable, "-m", "companion.cli", "run", "--config", str(config)], cwd=ROOT,
                              capture_output=True, text=True, timeout=120)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out
    assert "Traceback" not in out
    assert re.search(r"^uav0: (not found after [89]\.\d s|found at)", proc.stdout, re.M), out
    reports = re.findall(r"ERROR: flight log .*full\.mcap: write error: .*\(the mission goes on without it\)", out)
    assert len(reports) == 1, out  # reported once, not on every message
