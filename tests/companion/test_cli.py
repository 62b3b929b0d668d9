"""`companion run`: a bad configuration is one line naming the file, the key and the value, exit 2, no mission."""

from __future__ import annotations

from pathlib import Path

import pytest

import companion.mission
from companion.cli import main


@pytest.fixture
def no_mission(monkeypatch: pytest.MonkeyPatch) -> None:
    """A mission that gets built fails the test at once (instead of flying, or waiting for an autopilot)."""

    def started(*_: object, **__: object) -> None:
        raise AssertionError("the mission was built: the configuration was accepted")

    monkeypatch.setattr(companion.mission, "Mission", started)


def _config(tmp_path: Path, case: str) -> Path:
    """The configuration file of a case (the file to pass to --config)."""
    path = tmp_path / "c.toml"
    if case == "folder":
        path.mkdir()
    elif case == "not UTF-8":
        path.write_bytes(b'[uav]\nname = "\xff"\n')
    elif case == "401 digits":
        path.write_text("[mission]\nt_max_s = " + "9" * 401 + "\n")
    elif case == "no such user":
        path.write_text('[scenario]\npath = "~no-such-user/x"\n')
    elif case == "log.dir a file":
        (tmp_path / "afile").write_text("")
        path.write_text(f'[log]\ndir = "{tmp_path / "afile"}"\n')
    elif case == "scenario.path a folder":
        path.write_text(f'[scenario]\npath = "{tmp_path}"\n')
    return path


@pytest.mark.parametrize(("case", "message"), [
    ("folder", "<file> = '{path}': a folder, not a configuration file"),
    ("not UTF-8", "<file> = '{path}': not valid TOML: not UTF-8 (invalid start byte at byte 14)"),
    ("401 digits", "mission.t_max_s = " + "9" * 401 + ": must be a finite float"),
    ("no such user", "scenario.path = '~no-such-user/x': ~no-such-user: no such user's home folder"),
    ("log.dir a file", "log.dir = '{tmp}/afile': a file, not a folder"),
])
def test_bad_configuration_is_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                  no_mission: None, case: str, message: str) -> None:
    path = _config(tmp_path, case)
    before = sorted(tmp_path.rglob("*"))
    assert main(["run", "--config", str(path)]) == 2
    err = capsys.readouterr().err
    assert err == f"companion: {path}: {message.format(path=path, tmp=tmp_path)}\n"
    assert sorted(tmp_path.rglob("*")) == before  # nothing written


def test_a_scenario_path_that_is_a_folder_is_named_once(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _config(tmp_path, "scenario.path a folder")
    assert main(["run", "--config", str(path)]) == 2
    err = capsys.readouterr().err
    assert err == f"companion: {path}: scenario.path = '{tmp_path}': a folder, not a scenario file\n"
