"""`sitl-harness` command line: bad input gets a clear error and exit code 2, maps render."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2

from tests.conftest import ROOT, SCENARIO_ONE


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "sitl_harness.cli", *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=60)


def test_bad_scenario_is_rejected_naming_file_key_and_value(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(SCENARIO_ONE.read_text().replace("cell_size_m", "cell_sise_m", 1))
    r = run_cli("serve", "--scenario", str(bad), "--gcs-port", "0")
    assert r.returncode == 2
    assert str(bad) in r.stderr and "cell_sise_m" in r.stderr
    assert "Traceback" not in r.stderr


def test_too_many_uavs_for_the_start_line_is_an_error() -> None:
    r = run_cli("serve", "--scenario", str(SCENARIO_ONE), "--uavs", "40", "--gcs-port", "0")
    assert r.returncode == 2 and "40" in r.stderr and "Traceback" not in r.stderr


def test_bad_parameter_override_is_an_error() -> None:
    r = run_cli("serve", "--scenario", str(SCENARIO_ONE), "--param", "NOT_A_PARAM=1", "--gcs-port", "0")
    assert r.returncode == 2 and "NOT_A_PARAM" in r.stderr
    r = run_cli("serve", "--scenario", str(SCENARIO_ONE), "--param", "COM_OF_LOSS_T=fast", "--gcs-port", "0")
    assert r.returncode == 2 and "COM_OF_LOSS_T=fast" in r.stderr


def test_map_renders_a_png(tmp_path: Path) -> None:
    out = tmp_path / "one.png"
    r = run_cli("map", str(SCENARIO_ONE), "--png", str(out))
    assert r.returncode == 0, r.stderr
    img = cv2.imread(str(out))
    assert img is not None and img.shape[0] > 300 and img.shape[1] > 300
