"""`sitl-harness experiment`: the grids of its sections, its campaigns, resume, and its command line's errors.

The missions are the fake `sitl-harness run` of tests/harness/fake_mission.py.
"""

from __future__ import annotations

import io
from pathlib import Path

import pytest

from sitl_harness.campaign import CampaignConfig, CampaignError, Configuration, Grid, execution, plan
from sitl_harness.campaign_cli import command_line
from sitl_harness.cli import main
from sitl_harness.experiment import (
    NOMINAL,
    SECTIONS,
    ExperimentConfig,
    campaign_config,
    collect,
    expand_sections,
    run_experiment,
    sections,
)
from sitl_harness.experiment_report import ReportContext, write_report
from tests.conftest import ROOT
from tests.harness.fake_mission import fake
from tests.harness.test_campaign import CtrlCAfterFirstRun, journal

CONTEXT = ReportContext("sitl-harness experiment ...", "abc123", "test machine", "today")


def experiment(tmp_path: Path, names: tuple[str, ...], runs: int = 1, command: tuple[str, ...] | None = None,
               **options: object) -> ExperimentConfig:
    out = tmp_path / "exp"
    execution = CampaignConfig(grid=Grid(scenarios=(), runs=runs, base_seed=0), out=out, workers=2,
                               command=command or fake())
    return ExperimentConfig(sections=expand_sections(names), out=out, execution=execution, **options)


def configurations(config: ExperimentConfig, part_index: int, section: str) -> list[Configuration]:
    part = next(s for s in sections(config) if s.name == section).parts[part_index]
    return list(dict.fromkeys(s.config for s in plan(campaign_config(config, part))))


def test_section_names_and_groups() -> None:
    assert expand_sections(["all"]) == SECTIONS
    assert expand_sections(["two", "one", "one"]) == ("one", "two")
    assert expand_sections(["paper"]) == ("one", "two")
    assert expand_sections(["blackout", "beyond"]) == ("teams", "loss", "blackout")
    with pytest.raises(CampaignError, match="section 'three'"):
        expand_sections(["three"])


def test_each_section_expands_to_its_grid(tmp_path: Path) -> None:
    cfg = experiment(tmp_path, ("all",), runs=40)
    one = configurations(cfg, 0, "one")
    assert one == [Configuration("s1", u, "informed", r, t) for u in (2, 3) for r in ("A", "B") for t in ("P1", "P2")]
    two = configurations(cfg, 0, "two")
    assert two == [Configuration(s, 3, strategy, "B", t) for s, targets in (("s1", ("P1", "P2")), ("s2", ("P3", "P4")))
                   for strategy in ("independent", "divided", "informed") for t in targets]
    assert configurations(cfg, 0, "teams") == [Configuration("s1", u, "informed", "B", t) for u in range(1, 7)
                                               for t in ("P1", "P2")]
    informed = [Configuration(s, 3, "informed", "B", t) for s, t in (("s1", "P1"), ("s1", "P2"), ("s2", "P3"),
                                                                     ("s2", "P4"))]
    by_name = {s.name: s for s in sections(cfg)}
    assert by_name["loss"].parts[0].condition == NOMINAL  # 0 % loss is the nominal campaign
    assert [(p.condition.name, p.condition.mission_args) for p in by_name["loss"].parts[1:]] == [
        ("loss10", ("--net-loss", "0.1")), ("loss30", ("--net-loss", "0.3")), ("loss50", ("--net-loss", "0.5"))]
    assert [(p.condition.name, p.condition.mission_args) for p in by_name["blackout"].parts] == [
        ("nominal", ()), ("blackout10-190", ("--net-blackout", "10:190"))]
    for section, count in (("loss", 4), ("blackout", 2)):
        assert all(configurations(cfg, i, section) == informed for i in range(count))
    # a configuration that sections share is one run id in one campaign: 1680 missions, not 2240
    specs = {(p.condition.name, s.run_id): s for sec in sections(cfg) for p in sec.parts
             for s in plan(campaign_config(cfg, p))}
    assert len(specs) == 320 + (480 - 80) + (480 - 160) + 3 * 160 + 160 == 1680
    spec = specs["blackout10-190", "s2-u3-informed-B-P4-r39"]
    assert spec.seed == 39 and Path(spec.out_dir).is_relative_to((cfg.out / "campaigns" / "blackout10-190").resolve())
    argv = spec.argv()
    assert argv[argv.index("--net-blackout") + 1] == "10:190" and argv[argv.index("--t-max-s") + 1] == "600"
    assert command_line(cfg) == (f"sitl-harness experiment one two teams loss blackout --runs 40 --seed 0 "
                                 f"--t-max-s 600 --clock lockstep --uavs 1,2,3,4,5,6 --loss 0,10,30,50 "
                                 f"--blackout 10:190 --bootstrap-seed 0 --out {cfg.out}")


@pytest.mark.parametrize(("options", "message"), [
    ({"losses": (0.1, 1.2)}, "--loss 120: a loss is a percentage"),
    ({"losses": (0.1, 0.1)}, "--loss: a value is repeated"),
    ({"blackout_s": (50.0, 10.0)}, "--blackout 50:10: expected 0 <= START < END"),
    ({"blackout_s": (-1.0, 10.0)}, "--blackout -1:10"),
    ({"team_sizes": (2, 2)}, "--uavs: a value is repeated"),
    ({"scenarios": Path("/nonexistent")}, "scenario_one.toml"),
])
def test_bad_sections_are_refused_before_any_mission(tmp_path: Path, options: dict[str, object], message: str) -> None:
    cfg = experiment(tmp_path, ("all",), **options)
    with pytest.raises(CampaignError, match=message):
        run_experiment(cfg, progress=io.StringIO())
    assert not cfg.out.exists()


def test_shared_runs_are_flown_once_and_the_same_command_resumes(tmp_path: Path) -> None:
    log = tmp_path / "journal.txt"
    cfg = experiment(tmp_path, ("one",), command=fake("--journal", str(log)))
    assert run_experiment(cfg, progress=io.StringIO()).ran == 8
    # teams 2 and 4: its 2-UAV runs are Experiment One's, only the 4-UAV ones are new
    more = experiment(tmp_path, ("one", "teams"), command=fake("--journal", str(log)), team_sizes=(2, 4))
    assert run_experiment(more, progress=io.StringIO()).ran == 2
    assert run_experiment(more, progress=io.StringIO()).ran == 0  # nothing left: the same command does nothing
    assert len(journal(log)) == 10
    assert [p.name for p in (cfg.out / "campaigns").iterdir()] == ["nominal"]
    (one, teams) = collect(more)
    assert [len(p.rows) for p in one[1]] == [8] and [len(p.rows) for p in teams[1]] == [4]
    assert {r.uavs for r in teams[1][0].rows} == {2, 4}


def test_each_network_condition_is_a_campaign_with_its_options(tmp_path: Path) -> None:
    cfg = experiment(tmp_path, ("blackout",), blackout_s=(5.0, 50.0))
    assert run_experiment(cfg, progress=io.StringIO()).ran == 8
    folders = sorted(p.name for p in (cfg.out / "campaigns").iterdir())
    assert folders == ["blackout5-50", "nominal"]
    logs = {f: (cfg.out / "campaigns" / f / "runs" / "s2-u3-informed-B-P3-r00" / "mission.log").read_text()
            for f in folders}
    assert "extra --net-blackout 5:50" in logs["blackout5-50"] and "--net-blackout" not in logs["nominal"]
    assert (cfg.out / "campaigns" / "nominal" / "summary.md").exists()
    assert not list((cfg.out / "campaigns").rglob("boxplot_*.png"))  # the report draws the experiment's figures
    files = write_report(collect(cfg), cfg, CONTEXT)
    assert [f.name for f in files] == ["report.md", "fig_blackout.png"]
    text = files[0].read_text()
    assert "| no blackout | P1 | 1 | 0 | 0 | 1 / 1 |" in text and "| blackout 5-50 s | P4 | 1 | 0 | 0 | 1 / 1 |" in text
    # another window is another campaign; the one recorded is kept
    assert run_experiment(experiment(tmp_path, ("blackout",), blackout_s=(5.0, 60.0)), progress=io.StringIO()).ran == 4
    assert sorted(p.name for p in (cfg.out / "campaigns").iterdir()) == ["blackout5-50", "blackout5-60", "nominal"]


def test_an_interrupted_experiment_stops_and_resumes(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(execution, "_KILL_GRACE_S", 0.5)
    cfg = experiment(tmp_path, ("one", "loss"), losses=(0.0, 0.5))
    result = run_experiment(cfg, progress=CtrlCAfterFirstRun())
    assert result.interrupted and result.ran == 1
    assert not (cfg.out / "campaigns" / "loss50").exists()  # the parts after the interrupted one did not start
    resumed = run_experiment(cfg, progress=io.StringIO())
    assert not resumed.interrupted and resumed.ran == 7 + 2 + 4  # one's other 7; loss 0's s2 targets; loss 50
    results = collect(cfg)
    assert sum(len(p.rows) for _, parts in results for p in parts) == 8 + 4 + 4
    text = write_report(results, cfg, CONTEXT)[0].read_text()
    assert "| 0 % loss | P3 | 1 |" in text and "| 50 % loss | P2 | 1 |" in text
    assert "- runs recorded: 14 completed" in text  # 8 + 2 + 4 distinct runs


@pytest.mark.parametrize(("argv", "message"), [
    (["three"], "invalid choice: 'three'"),
    (["loss", "--loss", "120"], "--loss 120: a loss is a percentage from 0 to 100"),
    (["loss", "--loss", "10,,30"], "argument --loss: '10,,30': expected comma-separated values"),
    (["teams", "--uavs", "0,3"], "argument --uavs: '0': must be >= 1"),
    (["blackout", "--blackout", "50:10"], "--blackout 50:10: expected 0 <= START < END"),
    (["blackout", "--blackout", "50"], "argument --blackout: '50': expected START:END"),
    (["one", "--runs", "0"], "argument --runs: '0': must be >= 1"),
    (["one", "--report-only"], "--report-only: "),
])
def test_cli_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], message: str) -> None:
    out = tmp_path / "exp"
    try:
        code = main(["experiment", *argv, "--out", str(out)])
    except SystemExit as exit_:  # argparse's own refusal
        code = exit_.code
    assert code == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not out.exists()


def test_cli_refuses_an_out_that_is_a_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "exp"
    out.write_text("")
    assert main(["experiment", "one", "--out", str(out)]) == 2
    assert "a file, not a folder" in capsys.readouterr().err


def test_cli_report_only_writes_the_report_of_what_is_recorded(tmp_path: Path,
                                                               capsys: pytest.CaptureFixture[str]) -> None:
    cfg = experiment(tmp_path, ("one",), command=fake("--invalid-seed", "0"))
    run_experiment(cfg, progress=io.StringIO())
    code = main(["experiment", "one", "two", "teams", "--uavs", "5", "--runs", "1", "--report-only", "--out",
                 str(cfg.out), "--scenarios", str(ROOT / "scenarios")])
    assert code == 1  # every run recorded is invalid
    assert "8 invalid run(s)" in capsys.readouterr().err
    report = (cfg.out / "report.md").read_text()
    assert f"command: `sitl-harness experiment one two teams --runs 1 --seed 0 --t-max-s 600 --clock lockstep " \
           f"--uavs 5 --bootstrap-seed 0 --out {cfg.out}`" in report
    # Experiment Two's informed scenario-one runs are Experiment One's: counted once
    assert "0 completed, 8 invalid, 0 failed" in report
    assert "## Beyond the paper: team sizes (scenario one)\n\nNo run recorded yet." in report
    assert (cfg.out / "fig3_experiment_one.png").exists() and (cfg.out / "fig4_experiment_two.png").exists()
    assert not (cfg.out / "fig_teams.png").exists()
