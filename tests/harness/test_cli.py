"""`sitl-harness` command line: bad input gets a clear error and exit code 2, maps render."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import cv2
import pytest

from companion.config import MissionConfig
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


def test_the_rangers_field_of_view_reaches_the_simulator() -> None:
    """``--ranger-fov-deg`` / ``--ranger-fan-rays`` set the simulated rangers' fan (default: the VL53L1X's 27 deg in
    7 sub-rays); 0 deg is the single ray."""
    from companion.world import BeamFan
    from sitl_harness.cli import _harness_config, build_parser
    from sitl_harness.sensors import TRUTH_FAN

    def fan(*extra: str) -> BeamFan:
        args = build_parser().parse_args(["serve", "--scenario", str(SCENARIO_ONE), *extra])
        return _harness_config(args).sim.ranger_fan

    assert fan() == TRUTH_FAN == BeamFan(27.0, 7)
    assert fan("--ranger-fov-deg", "0").single
    assert fan("--ranger-fov-deg", "20", "--ranger-fan-rays", "5") == BeamFan(20.0, 5)


def test_map_renders_a_png(tmp_path: Path) -> None:
    out = tmp_path / "one.png"
    r = run_cli("map", str(SCENARIO_ONE), "--png", str(out))
    assert r.returncode == 0, r.stderr
    img = cv2.imread(str(out))
    assert img is not None and img.shape[0] > 300 and img.shape[1] > 300


# ---------------------------------------------------------------------------------------------------------
# bad input (issue 14): one line naming the option (or the file and key) and the value, exit 2, nothing
# started, nothing written, no traceback

S1 = str(SCENARIO_ONE)
SERVE = ("serve", "--scenario", S1, "--gcs-port", "0", "--camera-base-port", "0")


def refused(option: str, value: str, rule: str) -> tuple[str, tuple[str, ...], str]:
    """The row of BAD_INPUTS for a `serve` option whose value argparse refuses by ``rule``."""
    return (f"serve {option.removeprefix('--')} {value}", (*SERVE, option, value),
            f"sitl-harness serve: error: argument {option}: '{value}': {rule}")


BAD_INPUTS = [
    # (id, command line ({tmp}: the test's folder), what the last line of stderr says)
    ("serve scenario folder", ("serve", "--scenario", "{tmp}/folder"),
     "sitl-harness: {tmp}/folder: <file> = '{tmp}/folder': a folder, not a scenario file"),
    ("run scenario folder", ("run", "--scenario", "{tmp}/folder", "--out", "{tmp}/out"),
     "sitl-harness: {tmp}/folder: <file> = '{tmp}/folder': a folder, not a scenario file"),
    ("campaign scenario folder", ("campaign", "--scenario", "{tmp}/folder", "--out", "{tmp}/out"),
     "sitl-harness campaign: {tmp}/folder: <file> = '{tmp}/folder': a folder, not a scenario file"),
    ("map voxel 0.0001", ("map", "{tmp}/tiny.toml", "--png", "{tmp}/out.png"),
     "sitl-harness: {tmp}/tiny.toml: grid.voxel_m = 0.0001: the known map would have 120000 x 130000 x 30000 = "
     "4.68e+14 voxels, more than 100,000,000: this hall needs grid.voxel_m >= 0.017"),
    ("run even ranger fan", ("run", "--scenario", S1, "--out", "{tmp}/out", "--ranger-fan-rays", "4"),
     "sitl-harness run: error: argument --ranger-fan-rays: '4': must be odd (one sub-ray on the axis)"),
    ("serve ranger fov 180", ("serve", "--scenario", S1, "--ranger-fov-deg", "180"),
     "sitl-harness serve: error: argument --ranger-fov-deg: '180': must be < 180"),
    ("map png folder", ("map", S1, "--png", "{tmp}/folder"),
     "sitl-harness map: error: argument --png: '{tmp}/folder': a folder, not an image file"),
    ("map png no extension", ("map", S1, "--png", "{tmp}/out"),
     "sitl-harness map: error: argument --png: '{tmp}/out': not an image file name (give an extension such as .png)"),
    ("map png under a file", ("map", S1, "--png", "{tmp}/afile/out.png"),
     "sitl-harness map: error: argument --png: '{tmp}/afile/out.png': {tmp}/afile is a file, not a folder"),
    refused("--seed", "-1", "must be >= 0"),
    refused("--speed", "0", "must be > 0"),
    refused("--speed", "-1", "must be > 0"),
    refused("--speed", "nan", "must be a finite number"),
    refused("--camera-hz", "0", "must be > 0"),
    refused("--ranger-max-m", "-1", "must be > 0"),
    refused("--duration-s", "-1", "must be >= 0"),
    refused("--odom-init-sigma-m", "-1", "must be >= 0"),
    refused("--uavs", "0", "must be >= 1"),
    refused("--base-port", "0", "must be >= 1"),
    refused("--mesh-base-port", "0", "must be >= 1"),
    ("serve camera-frames some", (*SERVE, "--camera-frames", "some"),
     "sitl-harness serve: error: argument --camera-frames: invalid choice: 'some' (choose from 'tags', 'full')"),
    ("serve base-port 65535", (*SERVE, "--base-port", "65535"),
     "sitl-harness: --base-port 65535: UAV 2 would need port 65537 (ports end at 65535)"),
    ("serve partition beyond the team", (*SERVE, "--net-partition", "0:10:0,1/7"),
     "sitl-harness: --net-partition 0:10:0,1/7: the team has no UAV 7 (--uavs 3: UAVs 0 .. 2)"),
    ("run t-max-s -5", ("run", "--scenario", S1, "--t-max-s", "-5", "--out", "{tmp}/out"),
     "sitl-harness run: error: argument --t-max-s: '-5': must be >= 1"),
    ("campaign t-max-s -5", ("campaign", "--scenario", S1, "--t-max-s", "-5", "--out", "{tmp}/out"),
     "sitl-harness campaign: error: argument --t-max-s: '-5': must be >= 1"),
    ("campaign runs 0", ("campaign", "--scenario", S1, "--runs", "0", "--out", "{tmp}/out"),
     "sitl-harness campaign: error: argument --runs: '0': must be >= 1"),
    ("campaign -- net-loss 2", ("campaign", "--scenario", S1, "--out", "{tmp}/out", "--", "--net-loss", "2"),
     "sitl-harness campaign: mission s1-u3-informed-B-P1-r00: --net-loss 2.0: must be a probability within 0 .. 1"),
    ("campaign -- speed 0", ("campaign", "--scenario", S1, "--out", "{tmp}/out", "--", "--speed", "0"),
     "sitl-harness campaign: mission s1-u3-informed-B-P1-r00: argument --speed: '0': must be > 0"),
    ("run companion-set unknown key", ("run", "--scenario", S1, "--out", "{tmp}/out", "--companion-set",
                                        "mission.reflex_lag_s=0.5"),
     "sitl-harness: <dump>: mission.reflex_lag_s = 0.5: unknown key (known: "
     + ", ".join(f.name for f in dataclasses.fields(MissionConfig)) + ")"),
    ("run companion-set harness key", ("run", "--scenario", S1, "--out", "{tmp}/out", "--companion-set",
                                        "mission.seed=3"),
     "sitl-harness: --companion-set mission.seed: the harness sets it (ports, files, identity, clock, seed and the "
     "experiment's knobs come from `run`'s own options)"),
    ("run companion-set no value", ("run", "--scenario", S1, "--out", "{tmp}/out", "--companion-set",
                                     "mission.reflex_latency_s"),
     "sitl-harness: --companion-set 'mission.reflex_latency_s': not SECTION.KEY=VALUE (e.g. "
     "mission.reflex_latency_s=0.5)"),
    ("campaign -- companion-set out of range", ("campaign", "--scenario", S1, "--out", "{tmp}/out", "--",
                                                 "--companion-set", "mission.reflex_latency_s=9"),
     "sitl-harness campaign: mission s1-u3-informed-B-P1-r00: <dump>: mission.reflex_latency_s = 9: must be <= 2.0"),
    # the companion keeps a scenario's [network] table as it is; every harness command reads it, and refuses it first
    ("serve bad network table", ("serve", "--scenario", "{tmp}/badnet.toml", "--uavs", "9"),
     "sitl-harness: {tmp}/badnet.toml: network.loss = 1.5: must be a probability within 0 .. 1"),
    ("run bad network table", ("run", "--scenario", "{tmp}/badnet.toml", "--out", "{tmp}/out"),
     "sitl-harness: {tmp}/badnet.toml: network.loss = 1.5: must be a probability within 0 .. 1"),
    ("campaign bad network table", ("campaign", "--scenario", "{tmp}/badnet.toml", "--out", "{tmp}/out"),
     "sitl-harness campaign: {tmp}/badnet.toml: network.loss = 1.5: must be a probability within 0 .. 1"),
    ("map bad network table", ("map", "{tmp}/badnet.toml", "--png", "{tmp}/out.png"),
     "sitl-harness: {tmp}/badnet.toml: network.loss = 1.5: must be a probability within 0 .. 1"),
    ("campaign out a file", ("campaign", "--scenario", S1, "--out", "{tmp}/afile"),
     "sitl-harness campaign: --out {tmp}/afile: a file, not a folder"),
    ("campaign out with an empty campaign.json", ("campaign", "--scenario", S1, "--out", "{tmp}/empty"),
     "sitl-harness campaign: {tmp}/empty/campaign.json: not a campaign's record (Expecting value: line 1 column 1 "
     "(char 0)): use another --out"),
]


@pytest.fixture
def nothing_starts(monkeypatch: pytest.MonkeyPatch) -> None:
    """A harness, a mission or a campaign's mission that starts fails the test at once (instead of running)."""
    import sitl_harness.campaign.execution
    import sitl_harness.run
    import sitl_harness.server

    def started(*_: object, **__: object) -> None:
        raise AssertionError("it started: the bad input was accepted")

    monkeypatch.setattr(sitl_harness.server, "Harness", started)
    monkeypatch.setattr(sitl_harness.run, "run_mission", started)
    monkeypatch.setattr(sitl_harness.campaign.execution, "execute_run", started)


@pytest.mark.parametrize(("argv", "message"), [c[1:] for c in BAD_INPUTS], ids=[c[0] for c in BAD_INPUTS])
def test_bad_input_is_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str], nothing_starts: None,
                                          argv: tuple[str, ...], message: str) -> None:
    from sitl_harness.cli import main

    (tmp_path / "folder").mkdir()
    (tmp_path / "afile").write_text("")
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "campaign.json").write_text("")
    (tmp_path / "tiny.toml").write_text(SCENARIO_ONE.read_text().replace("voxel_m = 0.05", "voxel_m = 0.0001"))
    (tmp_path / "badnet.toml").write_text(SCENARIO_ONE.read_text() + "\n[network]\nloss = 1.5\n")
    before = sorted(tmp_path.rglob("*"))
    try:
        code = main([a.format(tmp=tmp_path) for a in argv])
    except SystemExit as exit_:  # argparse's refusal: its usage, then the error line
        code = exit_.code
    err = capsys.readouterr().err
    assert code == 2
    lines = err.splitlines()
    assert lines[-1] == message.format(tmp=tmp_path)
    assert lines[:-1] == [] or lines[0].startswith("usage: "), err
    assert "Traceback" not in err
    assert sorted(tmp_path.rglob("*")) == before  # nothing written
