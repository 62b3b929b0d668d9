"""What `sitl-harness run` and its companions exchange through files: the configuration it writes each of them
(companion.config.dump_config) and the result file each writes back (companion.outcome)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

import companion.config.sections
from companion.config import CompanionConfig, ConfigError, MeshConfig, load_config
from companion.outcome import MissionReport, MissionResult, Outcome
from sitl_harness.companions import (
    NO_REPORT,
    MissionSpec,
    UavOutcome,
    companion_config,
    result_file,
    running_companions,
)
from sitl_harness.server import HarnessConfig
from tests.conftest import SCENARIO_ONE


def _write(tmp_path: Path, uav: int = 1, companion_set: tuple[str, ...] = ()) -> Path:
    cfg = HarnessConfig(SCENARIO_ONE, n_uavs=2, clock="lockstep", seed=7, base_port=20000, camera_base_port=21000,
                        relay_base_port=22000, mesh_base_port=23000)
    spec = MissionSpec(strategy="divided", reward="B", policy="abt", t_max_s=120, companion_set=companion_set)
    key = tmp_path / "mesh.key"
    key.write_text("00" * 32)
    return companion_config(cfg, spec, uav, tmp_path, key, "m1")


def _flat(config: CompanionConfig) -> dict[str, object]:
    return {f"{s}.{k}": v for s, table in config.to_dict().items() for k, v in table.items()}


def test_the_configuration_the_harness_writes_loads_as_the_intended_values(tmp_path: Path) -> None:
    got, default = _flat(load_config(_write(tmp_path))), _flat(CompanionConfig())
    assert {k: v for k, v in got.items() if v != default[k]} == {
        "uav.index": 1, "uav.sysid": 2, "uav.name": "uav1",
        "scenario.path": str(SCENARIO_ONE.resolve()), "scenario.start_index": 1,
        "autopilot.url": "udpin://127.0.0.1:20001", "autopilot.on_link_loss": "exit",
        "clock.mode": "lockstep",
        "mission.seed": 701, "mission.t_max_s": 120.0,
        "camera.port": 21001,  # source "sim" and host 127.0.0.1: the defaults
        "planner.policy": "abt", "planner.strategy": "divided", "planner.reward_option": "B",
        "mesh.enabled": True, "mesh.team_size": 2, "mesh.host": "127.0.0.1", "mesh.port": 23001,
        "mesh.peers": ["127.0.0.1:22001"], "mesh.key_file": str((tmp_path / "mesh.key").resolve()),
        "mesh.mission_id": "m1",
        "log.dir": str(tmp_path / "uav1"), "log.result_file": str(result_file(tmp_path, 1)),
    }  # and every other key its default


def test_companion_set_tunes_every_companion_as_its_board_would_be(tmp_path: Path) -> None:
    """``--companion-set`` keys reach the configuration beside the harness's own, in their TOML types; the rest
    keeps its default."""
    settings = ("mission.reflex_latency_s=0.5", "mission.d_c_m=[0.3, 0.3, 0.4]", "log.level = DEBUG")
    got, plain = _flat(load_config(_write(tmp_path, companion_set=settings))), _flat(load_config(_write(tmp_path)))
    assert {k: v for k, v in got.items() if v != plain[k]} == {
        "mission.reflex_latency_s": 0.5, "mission.d_c_m": [0.3, 0.3, 0.4], "log.level": "DEBUG"}


def test_a_key_the_companion_no_longer_knows_fails_at_the_harness(tmp_path: Path,
                                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    """The companion renames ``mesh.key_file``: the harness's next configuration fails, naming the key, before any
    companion starts (an f-string of TOML wrote it, and the companion ran unauthenticated... or not at all)."""
    fields = [(f.name if f.name != "key_file" else "key_path", f.type,  # new Field objects: a dataclass renames its own
               dataclasses.field(default=f.default, metadata=f.metadata)) for f in dataclasses.fields(MeshConfig)]
    renamed = dataclasses.make_dataclass("MeshConfig", fields, frozen=True)
    monkeypatch.setitem(companion.config.sections.SECTIONS, "mesh", renamed)
    with pytest.raises(ConfigError, match=r"^<dump>: mesh\.key_file = .*: unknown key \(known: .*key_path"):
        _write(tmp_path)
    assert not (tmp_path / "uav1.toml").exists()
    assert [f.name for f in dataclasses.fields(MeshConfig)].count("key_file") == 1  # the real one untouched


def test_the_outcome_comes_from_the_result_file(tmp_path: Path) -> None:
    path = result_file(tmp_path, 2)
    MissionReport("uav2", MissionResult(Outcome.FOUND_BY_PEER, t_s=17.049999, found_by=0, explored_cells=31,
                                        steps=18)).write(path)
    o = UavOutcome(2)
    report = o.read(path)
    assert report is not None and report.uav == "uav2"
    assert (o.outcome, o.t_s, o.cells) == ("found by peer", 17.0, 31)  # the time as the console line gives it


@pytest.mark.parametrize("text", [None, "", '{"format": 1, "uav": "uav0", "outcome": "fou'])
def test_a_companion_without_a_whole_result_file_has_no_report(tmp_path: Path, text: str | None) -> None:
    """Killed, interrupted or dead on an error before it wrote one (or a file torn some other way)."""
    path = result_file(tmp_path, 0)
    if text is not None:
        path.write_text(text)
    o = UavOutcome(0)
    assert o.read(path) is None
    assert (o.outcome, o.t_s, o.cells) == (NO_REPORT, None, 0)


def test_a_companion_that_dies_without_a_result_file_has_no_report_not_an_earlier_missions(tmp_path: Path) -> None:
    """A real `companion run` that exits on a bad configuration (no such scenario) writes no result file; the one an
    earlier mission left in the folder is not taken for its."""
    config = tmp_path / "uav0.toml"
    config.write_text(f'[scenario]\npath = "no-such.toml"\n[log]\ndir = "{tmp_path / "uav0"}"\n'
                      f'result_file = "{result_file(tmp_path, 0)}"\n')
    MissionReport("uav0", MissionResult(Outcome.FOUND, t_s=3.0)).write(result_file(tmp_path, 0))
    outcomes, ended = [UavOutcome(0)], []
    with running_companions([config], tmp_path, outcomes, echo=False, on_exit=ended.append) as followers:
        for f in followers:
            f.join(timeout=120.0)
    assert ended == [0]
    assert (outcomes[0].outcome, outcomes[0].t_s, outcomes[0].exit_code) == (NO_REPORT, None, 2)
    assert "no-such.toml" in (tmp_path / "uav0.out").read_text()
