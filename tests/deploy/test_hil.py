"""The HIL scripts of deploy/hil/ run against the SITL harness (real processes, loopback, free ports)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from sitl_harness.truthlog import read_truth
from tests.conftest import ROOT, SCENARIO_ONE, free_tcp_base, free_udp_base, harness_process
from tests.deploy.conftest import HIL, run_hil

pytestmark = pytest.mark.integration


def write_config(path: Path, scenario: Path = SCENARIO_ONE, **sections: str) -> Path:
    """A companion configuration: the scenario plus raw TOML lines per section."""
    body = f'[scenario]\npath = "{scenario}"\n' + "".join(f"[{s}]\n{lines}\n" for s, lines in sections.items())
    path.write_text(body)
    return path


def last_line(r: subprocess.CompletedProcess[str]) -> str:
    return r.stdout.strip().splitlines()[-1] if r.stdout.strip() else ""


def test_check_link_against_the_harness(tmp_path: Path) -> None:
    with harness_process(tmp_path) as hp:
        config = write_config(tmp_path / "uav0.toml", autopilot=f'url = "udpin://127.0.0.1:{hp.base_port}"')
        r = run_hil("check_link.py", "--config", str(config))
        hp.stop()
    assert r.returncode == 0 and last_line(r) == "PASS", r.stdout + r.stderr
    out = r.stdout
    assert "mode POSCTL, armed False" in out and "LOCAL_POSITION_NED: n " in out
    for name in ("forward", "back", "left", "right", "up", "down"):
        assert f"({name}):" in out and "10.0 Hz" in out
    assert "offboard: accepted; heartbeat mode OFFBOARD, then HOLD; armed False" in out
    _, events = read_truth(hp.log_file())
    said = [e["event"] for e in events]
    assert "offboard" in said and "hold" in said and "armed" not in said  # the vehicle never armed


def test_check_link_fails_without_an_autopilot(tmp_path: Path) -> None:
    port = free_udp_base(1)
    config = write_config(tmp_path / "uav0.toml",
                          autopilot=f'url = "udpin://127.0.0.1:{port}"\nconnect_timeout_s = 1.0')
    r = run_hil("check_link.py", "--config", str(config))
    assert r.returncode == 1 and last_line(r).startswith("FAIL: no autopilot heartbeat"), r.stdout + r.stderr


def test_check_camera_detects_the_tag_under_the_uav(tmp_path: Path) -> None:
    # target P1 laid (smaller) right under UAV 0's start, which the harness keeps exact
    scenario = tmp_path / "tag_under_start.toml"
    text = SCENARIO_ONE.read_text()
    scenario.write_text(text.replace("position_m = [-4.0, 5.0]\ntag_id = 1\ntag_size_m = 0.3",
                                     "position_m = [-3.5, -1.0]\ntag_id = 1\ntag_size_m = 0.1"))
    assert scenario.read_text() != text
    cam = free_tcp_base(1)
    with harness_process(tmp_path, "--target", "P1", "--odom-init-sigma-m", "0", scenario=scenario,
                         camera_base_port=cam):
        config = write_config(tmp_path / "uav0.toml", scenario, camera=f'source = "sim"\nport = {cam}')
        seen = run_hil("check_camera.py", "--config", str(config), "--expect-tag")
        other = run_hil("check_camera.py", "--config", str(config), "--expect-tag", "--tag-id", "7")
    assert seen.returncode == 0 and last_line(seen) == "PASS", seen.stdout + seen.stderr
    assert "tag 1 detected at pixel" in seen.stdout and "frames/s" in seen.stdout
    # the tag check fails; on a loaded machine the frame-rate check may fail with it ("FAIL: 6.3 frames/s < ...; ")
    assert other.returncode == 1 and last_line(other).startswith("FAIL: "), other.stdout
    assert last_line(other).endswith("no target tag detected"), other.stdout
    assert "no target tag seen (" in other.stdout  # the tag of id 1 is there, of another id


def test_check_camera_fails_without_frames(tmp_path: Path) -> None:
    config = write_config(tmp_path / "uav0.toml", camera=f'source = "sim"\nport = {free_tcp_base(1)}')
    r = run_hil("check_camera.py", "--config", str(config))
    assert r.returncode == 1 and last_line(r).startswith("FAIL: no frame within 5 s"), r.stdout + r.stderr


def _mesh_configs(tmp_path: Path, keys: tuple[str, str]) -> list[Path]:
    base = free_udp_base(2)
    configs = []
    for i in (0, 1):
        key = tmp_path / f"mesh{i}.key"
        key.write_text(keys[i] + "\n")
        configs.append(write_config(
            tmp_path / f"uav{i}.toml", uav=f"index = {i}",
            mesh=f'enabled = true\nteam_size = 2\nport = {base + i}\npeers = ["127.0.0.1:{base + 1 - i}"]\n'
                 f'key_file = "{key.name}"'))
    return configs


def _run_pair(configs: list[Path], *args: str) -> list[tuple[int, str]]:
    procs = [subprocess.Popen([sys.executable, str(HIL / "check_mesh.py"), "--config", str(c), "--bind", "127.0.0.1",
                               *args], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT)
             for c in configs]
    return [(p.wait(timeout=60), p.communicate()[0]) for p in procs]


def test_check_mesh_between_two_uavs(tmp_path: Path) -> None:
    key = "00112233445566778899aabbccddeeff"
    for i, (code, out) in enumerate(_run_pair(_mesh_configs(tmp_path, (key, key)), "--seconds", "2")):
        assert code == 0 and out.strip().splitlines()[-1] == "PASS", out
        peer = 1 - i
        line = next(x for x in out.splitlines() if x.strip().startswith(f"uav {peer} ("))
        assert " received, 0 lost (0.0 %), one-way latency median " in line, line
        assert "0 forged" in out


def test_check_mesh_with_another_key_fails_and_says_why(tmp_path: Path) -> None:
    keys = ("00112233445566778899aabbccddeeff", "ffeeddccbbaa99887766554433221100")
    for code, out in _run_pair(_mesh_configs(tmp_path, keys), "--seconds", "1", "--wait-s", "2"):
        assert code == 1 and out.strip().splitlines()[-1] == "FAIL: heard 0 of 1 peer(s) in the window", out
        assert "a peer signs with another key" in out


def test_check_planner_times_the_abt_planner(tmp_path: Path) -> None:
    config = write_config(tmp_path / "uav0.toml", planner='policy = "abt"\ntime_budget_s = 0.1')
    r = run_hil("check_planner.py", "--config", str(config), "--decisions", "3")
    assert r.returncode == 0 and last_line(r) == "PASS", r.stdout + r.stderr
    assert "3 decisions in" in r.stdout and "episodes per decision" in r.stdout
    r = run_hil("check_planner.py", "--config", str(config), "--decisions", "1", "--min-episodes", str(10**9))
    assert r.returncode == 1 and "episodes < 1000000000" in last_line(r), r.stdout + r.stderr
