"""deploy/install.sh staged into a folder (--root), and the unit checked by systemd-analyze."""

from __future__ import annotations

import hashlib
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from companion.config import load_config
from tests.conftest import ROOT

INSTALL = ROOT / "deploy" / "install.sh"
UNIT = "uav-companion@.service"
OFFLINE = ("--pip-args", "--no-index --no-deps")  # the test wheel, nothing from the network

pytestmark = pytest.mark.skipif(shutil.which("systemctl") is None,
                                reason="install.sh enables the unit with systemctl; this machine has no systemd")


def install(root: Path, *args: str) -> subprocess.CompletedProcess[str]:
    """Run install.sh --root ROOT ARGS; its output (the check is the caller's)."""
    return subprocess.run(["bash", str(INSTALL), "--root", str(root), *args], capture_output=True, text=True,
                          timeout=180)


def tree(root: Path) -> dict[str, str]:
    """Every path under ``root`` (venv contents: names only), files with their sha256, links with their target."""
    out = {}
    for p in sorted(root.rglob("*")):
        rel = p.relative_to(root).as_posix()
        if p.is_symlink():
            out[rel] = "-> " + str(p.readlink())
        elif p.is_file():
            out[rel] = "" if "/venv/" in rel else hashlib.sha256(p.read_bytes()).hexdigest()
        else:
            out[rel] = "dir"
    return out


@pytest.fixture(scope="module")
def staged(tmp_path_factory: pytest.TempPathFactory, wheel: Path) -> Path:
    root = tmp_path_factory.mktemp("board")
    r = install(root, "--wheel", str(wheel), *OFFLINE, "--uav", "0")
    assert r.returncode == 0, r.stdout + r.stderr
    return root


def test_install_lays_out_the_board(staged: Path) -> None:
    venv = staged / "opt/uav-search/venv"
    # the venv is real: its console script runs the installed package
    ref = subprocess.run([str(venv / "bin/companion"), "config-reference"], capture_output=True, text=True, timeout=60)
    assert ref.returncode == 0 and "`autopilot.url`" in ref.stdout, ref.stderr
    config = load_config(staged / "etc/uav-search/uav0.toml")
    assert config.uav.index == 0 and config.autopilot.url.startswith("serial:///dev/")
    assert config.log.dir == Path("/var/lib/uav-search/logs") and config.clock.mode == "realtime"
    assert config.scenario.path == staged / "etc/uav-search/scenario.toml" and config.scenario.path.is_file()
    assert (staged / "var/lib/uav-search/logs").is_dir() and (staged / "var/cache/uav-search").is_dir()
    unit = staged / "etc/systemd/system" / UNIT
    assert unit.read_text() == (ROOT / "deploy/systemd" / UNIT).read_text()
    wants = staged / "etc/systemd/system/multi-user.target.wants/uav-companion@0.service"
    assert wants.is_symlink() and str(wants.readlink()) == f"/etc/systemd/system/{UNIT}"
    for name in ("check_link.py", "check_camera.py", "check_mesh.py", "check_planner.py"):
        script = staged / "opt/uav-search/hil" / name
        assert script.read_text().startswith("#!/opt/uav-search/venv/bin/python\n") and script.stat().st_mode & 0o111
        # it finds what the checks share (deploy/hil/_common.py) beside it: run by this interpreter, it parses
        r = subprocess.run([sys.executable, str(script), "--help"], capture_output=True, text=True, timeout=60)
        assert r.returncode == 0 and "--config" in r.stdout, r.stderr
    assert (staged / "opt/uav-search/docs/DEPLOY.md").is_file()


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze is not installed")
def test_the_installed_unit_passes_systemd_analyze_verify(staged: Path) -> None:
    # verify resolves the unit's dependencies (sysinit.target ...) inside --root: give it the host's units
    shutil.copytree("/usr/lib/systemd/system", staged / "usr/lib/systemd/system", symlinks=True, dirs_exist_ok=True)

    def verify() -> subprocess.CompletedProcess[str]:
        return subprocess.run(["systemd-analyze", "verify", f"--root={staged}", "uav-companion@0.service"],
                              capture_output=True, text=True, timeout=60, cwd=staged)

    r = verify()
    assert r.returncode == 0 and r.stdout + r.stderr == "", r.stdout + r.stderr  # no error, no warning either
    entry = staged / "opt/uav-search/venv/bin/companion"
    entry.rename(entry.with_suffix(".moved"))
    try:
        r = verify()  # verify does check ExecStart: without the program it fails
    finally:
        entry.with_suffix(".moved").rename(entry)
    assert r.returncode != 0 and "companion" in r.stderr


def test_a_second_run_keeps_the_configuration_and_gives_the_same_tree(tmp_path: Path, wheel: Path) -> None:
    args = ("--wheel", str(wheel), *OFFLINE, "--uav", "1")
    assert install(tmp_path, *args).returncode == 0
    config = tmp_path / "etc/uav-search/uav1.toml"
    assert load_config(config).uav.index == 1
    config.write_text(config.read_text().replace('url = "serial:///dev/ttyAMA0:921600"',
                                                 'url = "serial:///dev/ttyTHS1:921600"'))
    before = tree(tmp_path)
    r = install(tmp_path, *args)
    assert r.returncode == 0, r.stdout + r.stderr
    assert f"kept {config}" in r.stdout and "kept venv" in r.stdout
    assert tree(tmp_path) == before
    assert load_config(config).autopilot.url == "serial:///dev/ttyTHS1:921600"


def test_uninstall_keeps_configuration_and_flight_logs_and_purge_removes_everything(tmp_path: Path,
                                                                                     wheel: Path) -> None:
    assert install(tmp_path, "--wheel", str(wheel), *OFFLINE, "--uav", "0").returncode == 0
    flight_log = tmp_path / "var/lib/uav-search/logs/uav0-20260101T000000Z-seed0.mcap"
    flight_log.write_bytes(b"\x89MCAP0\r\n")
    r = install(tmp_path, "--uninstall")
    assert r.returncode == 0, r.stdout + r.stderr
    assert not (tmp_path / "opt/uav-search").exists()
    assert not (tmp_path / "etc/systemd/system" / UNIT).exists()
    assert not list((tmp_path / "etc/systemd/system").rglob("uav-companion@*"))
    assert (tmp_path / "etc/uav-search/uav0.toml").is_file() and flight_log.is_file()
    r = install(tmp_path, "--uninstall", "--purge")
    assert r.returncode == 0, r.stdout + r.stderr
    assert [p for p in tmp_path.rglob("*") if not p.is_dir()] == []


def test_dry_run_prints_the_plan_and_changes_nothing(tmp_path: Path, wheel: Path, staged: Path) -> None:
    target = tmp_path / "never"
    r = install(target, "--wheel", str(wheel), *OFFLINE, "--uav", "2", "--dry-run")
    assert r.returncode == 0, r.stdout + r.stderr
    assert not target.exists()
    plan = r.stdout
    for step in ("skipped (--root): useradd", " -m venv ", "pip install", f"uav-companion@.service {target}",
                 "uav2.toml (uav.index = 2)", f"systemctl --root={target} enable uav-companion@2.service"):
        assert step in plan, plan
    before = tree(staged)
    r = install(staged, "--uninstall", "--purge", "--dry-run")
    assert r.returncode == 0 and f"rm -rf {staged}/opt/uav-search" in r.stdout, r.stdout + r.stderr
    assert tree(staged) == before


@pytest.mark.parametrize(("args", "code", "message"), [
    (("--uav", "255"), 2, "--uav must be 0 .. 254"),
    (("--uav", "010"), 2, "--uav must be 0 .. 254 in decimal without leading zeros, got 010"),  # not octal 8
    (("--uav", "010", "--dry-run"), 2, "got 010"),
    (("--purge",), 2, "--purge goes with --uninstall"),
    (("--wheel", "/nonexistent.whl"), 2, "no such file"),
    (("--source", "/nonexistent"), 2, "--source /nonexistent: no pyproject.toml"),
    (("--python", "python2.7-not-here"), 2, "no python2.7-not-here"),
    (("--frobnicate",), 2, "unknown option"),
])
def test_bad_arguments_are_refused(tmp_path: Path, args: tuple[str, ...], code: int, message: str) -> None:
    r = install(tmp_path, *args)
    assert r.returncode == code and message in r.stderr, r.stderr
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("dry_run", [(), ("--dry-run",)], ids=["install", "dry run"])
def test_a_root_that_is_or_lies_under_a_file_is_refused(tmp_path: Path, dry_run: tuple[str, ...]) -> None:
    afile = tmp_path / "afile"
    afile.write_text("")
    for root in (afile, afile / "tree"):
        r = install(root, "--uav", "0", *dry_run)
        assert (r.returncode, r.stderr) == (2, f"install.sh: --root {root}: {afile} is not a folder\n")
    assert [p.name for p in tmp_path.iterdir()] == ["afile"] and afile.read_text() == ""
