"""`sitl-harness campaign`: grid, seeds, workers, failures, resume, summary and plots.

Most tests inject a fake mission command (tests/harness/fake_mission.py: a small Python script that writes a
summary.json, crashes or hangs as told); the Dask test runs them on a real local cluster (a scheduler and two
worker processes), and the last one runs a real tiny campaign of `sitl-harness run` missions.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import os
import pickle
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import distributed
import pytest

from sitl_harness.campaign import (
    MISLOCALISED_M,
    CampaignConfig,
    CampaignError,
    CollisionsFile,
    Configuration,
    Grid,
    MissionInterrupted,
    ResultRow,
    ResultsFile,
    execute_run,
    execution,
    format_summary,
    plan,
    run_campaign,
    scenario_label,
    summarise_rows,
)
from sitl_harness.campaign import results as campaign_results
from sitl_harness.provenance import code_commit
from tests.conftest import ROOT, SCENARIO_ONE, SCENARIO_TWO
from tests.harness.fake_mission import fake


def config(tmp_path: Path, command: tuple[str, ...], **grid: object) -> CampaignConfig:
    """A small campaign of scenario one with the fake command."""
    g = Grid(scenarios=(SCENARIO_ONE,), **{"uavs": (3,), "strategies": ("informed",), "rewards": ("B",),
                                            "targets": ("P1",), "runs": 2, **grid})
    return CampaignConfig(grid=g, out=tmp_path / "campaign", workers=2, t_max_s=600.0, command=command)


def alive(pid: int) -> bool:
    """Whether a process exists and is not a zombie."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return False
    return state != "Z"


def read_results(out: Path) -> list[dict[str, str]]:
    with (out / "results.csv").open(newline="") as f:
        return list(csv.DictReader(f))


def journal(path: Path) -> list[tuple[int, str, str, float, float]]:
    rows = []
    for line in path.read_text().splitlines():
        seed, strategy, reward, start, end = line.split()
        rows.append((int(seed), strategy, reward, float(start), float(end)))
    return rows


def test_scenario_labels() -> None:
    assert scenario_label(Path("scenarios/scenario_one.toml")) == "s1"
    assert scenario_label(Path("scenario_two.toml")) == "s2"
    assert scenario_label(Path("scenario_12.toml")) == "s12"
    assert scenario_label(Path("my hall.toml")) == "my_hall"


def test_grid_expansion_ids_and_seeds(tmp_path: Path) -> None:
    cfg = config(tmp_path, fake(), uavs=(2, 3), strategies=("independent", "informed"), rewards=("A", "B"),
                 targets=("P1", "P2", "P3"), runs=12, base_seed=100)
    cfg = CampaignConfig(**{**cfg.__dict__, "grid": Grid(**{**cfg.grid.__dict__,
                                                            "scenarios": (SCENARIO_ONE, SCENARIO_TWO)})})
    specs = plan(cfg)
    # scenario one has P1, P2 and scenario two P3: 3 scenario-targets x 2 team sizes x 2 strategies x 2 rewards
    assert len(specs) == 3 * 2 * 2 * 2 * 12
    ids = [s.run_id for s in specs]
    assert len(set(ids)) == len(ids)
    assert "s1-u3-informed-B-P1-r07" in ids and "s2-u2-independent-A-P3-r11" in ids
    assert not any("s1" in i and "P3" in i for i in ids) and not any("s2" in i and "P1" in i for i in ids)
    assert [s.run_index for s in specs] == sorted(s.run_index for s in specs)  # run index outermost
    for s in specs:
        assert s.seed == 100 + s.run_index
        assert s.run_id.endswith(f"-r{s.run_index:02d}")
        assert Path(s.out_dir) == (tmp_path / "campaign" / "runs" / s.run_id).resolve()
    by_config: dict[Configuration, list[int]] = {}
    for s in specs:
        by_config.setdefault(s.config, []).append(s.seed)
    assert len(by_config) == 24 and all(seeds == list(range(100, 112)) for seeds in by_config.values())
    argv = specs[0].argv()
    assert argv[:3] == list(fake())[:3]
    assert argv[argv.index("--seed") + 1] == "100" and argv[argv.index("--t-max-s") + 1] == "600"
    assert argv[argv.index("--clock") + 1] == "lockstep"
    assert plan(cfg) == specs  # stable


@pytest.mark.parametrize(("grid", "message"), [
    ({"targets": ("P9",)}, "--target P9"),
    ({"strategies": ("greedy",)}, "--strategy greedy"),
    ({"rewards": ("C",)}, "--reward C"),
    ({"uavs": (0,)}, "--uavs 0"),
    ({"runs": 0}, "--runs 0"),
    ({"uavs": (3, 3)}, "repeated"),
])
def test_invalid_grids_are_refused(tmp_path: Path, grid: dict[str, object], message: str) -> None:
    with pytest.raises(CampaignError, match=message):
        plan(config(tmp_path, fake(), **grid))


@pytest.mark.parametrize(("change", "message"), [
    ({"mission_args": ("--net-loss", "2")}, "mission s1-u3-informed-B-P1-r00: --net-loss 2.0: must be a probability"),
    ({"mission_args": ("--camera-hz", "0")}, r"argument --camera-hz: '0': must be > 0"),
    ({"mission_args": ("--net-partition", "0:1:0/3")}, "the team has no UAV 3"),
    ({"mission_args": ("--frobnicate",)}, "unrecognized arguments: --frobnicate"),
    ({"t_max_s": -5.0}, r"argument --t-max-s: '-5': must be >= 1"),
    ({"grid": Grid(scenarios=(SCENARIO_ONE,), uavs=(3, 40), strategies=("informed",), rewards=("B",),
                   targets=("P1",), runs=2)}, "mission s1-u40-informed-B-P1-r00: .*starts_for"),
])
def test_mission_options_are_checked_before_any_mission_starts(tmp_path: Path, change: dict[str, object],
                                                               message: str) -> None:
    cfg = CampaignConfig(**{**config(tmp_path, fake()).__dict__, **change})
    with pytest.raises(CampaignError, match=message):
        run_campaign(cfg, progress=io.StringIO())
    assert not cfg.out.exists()  # no mission started, nothing written


def test_an_out_that_is_not_a_campaign_folder_is_refused(tmp_path: Path) -> None:
    cfg = config(tmp_path, fake(), runs=1)
    cfg.out.write_text("")
    with pytest.raises(CampaignError, match="a file, not a folder"):
        run_campaign(cfg, progress=io.StringIO())
    cfg.out.unlink()
    cfg.out.mkdir()
    for record in ("", "[]", "\xff"):
        (cfg.out / "campaign.json").write_text(record, encoding="latin-1")
        with pytest.raises(CampaignError, match=r"campaign\.json: not a campaign's record"):
            run_campaign(cfg, progress=io.StringIO())
    assert [p.name for p in cfg.out.iterdir()] == ["campaign.json"]


def test_worker_call_is_picklable_for_dask(tmp_path: Path) -> None:
    spec = plan(config(tmp_path, fake()))[0]
    fn, back = pickle.loads(pickle.dumps((execute_run, spec)))
    assert fn is execute_run and back == spec


def test_two_workers_write_results_summary_and_plots(tmp_path: Path) -> None:
    log = tmp_path / "journal.txt"
    cfg = config(tmp_path, fake("--sleep-s", "0.4", "--journal", str(log)), strategies=("independent", "informed"),
                 rewards=("A", "B"), runs=3)
    progress = io.StringIO()
    result = run_campaign(cfg, progress=progress)
    out = cfg.out
    rows = read_results(out)
    assert len(rows) == 12 and {r["status"] for r in rows} == {"ok"}
    assert result.ran == 12 and result.skipped == 0 and not result.interrupted
    first = next(r for r in rows if r["run_id"] == "s1-u3-informed-A-P1-r00")
    assert first["found"] == "true" and float(first["time_to_find_s"]) == 15.0
    assert float(first["localisation_rmse_m"]) == pytest.approx(0.2)  # mean of the UAVs that have one
    assert first["messages_lost"] == "7" and first["seed"] == "0" and float(first["wall_time_s"]) >= 0.4
    assert (out / "runs" / "s1-u3-informed-A-P1-r00" / "mission.log").read_text().startswith("fake mission")
    # two workers: two missions at once, never three
    spans = [(start, end) for *_, start, end in journal(log)]
    overlap = max(sum(1 for s, e in spans if s <= t < e) for t, _ in spans)
    assert overlap == 2
    summary = list(csv.DictReader((out / "summary.csv").open()))
    assert len(summary) == 4
    informed_a = next(s for s in summary if s["strategy"] == "informed" and s["reward"] == "A")
    assert informed_a["runs"] == "3" and informed_a["found"] == "3" and float(informed_a["success_rate"]) == 1.0
    assert float(informed_a["median_time_to_find_s"]) == 25.0  # 15, 25, 35
    assert float(informed_a["iqr_time_to_find_s"]) == 10.0
    md = (out / "summary.md").read_text()
    assert "| s1 " in md and "independent" in md and "100.0 %" in md
    png = out / "boxplot_s1-P1-u3.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000
    assert [p.name for p in result.files] == ["summary.csv", "summary.md", "boxplot_s1-P1-u3.png"]
    text = progress.getvalue()
    assert "12 to run on 2 workers" in text and "12/12  found 12  failed 0  timeout 0" in text


def test_crash_hang_and_silent_missions_are_recorded_while_the_others_complete(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(execution, "_KILL_GRACE_S", 0.5)
    cfg = config(tmp_path, fake("--crash-seed", "1", "--hang-seed", "2", "--silent-seed", "3"), runs=5)
    cfg = CampaignConfig(**{**cfg.__dict__, "timeout_s": 2.0})
    progress = io.StringIO()
    t0 = time.monotonic()
    result = run_campaign(cfg, progress=progress)
    assert time.monotonic() - t0 < 15
    by_seed = {int(r["seed"]): r for r in read_results(cfg.out)}
    assert sorted(by_seed) == [0, 1, 2, 3, 4]
    assert by_seed[0]["status"] == by_seed[4]["status"] == "ok"
    assert by_seed[1]["status"] == "failed" and by_seed[1]["reason"] == "exit 3: boom: the harness fell over"
    assert by_seed[2]["status"] == "timeout" and "no end after 2 s" in by_seed[2]["reason"]
    assert by_seed[3]["status"] == "failed" and by_seed[3]["reason"] == "exit 0 but no summary.json"
    assert by_seed[1]["found"] == "" and by_seed[2]["time_to_find_s"] == ""
    for k in (1, 2):  # the crashed and the hung missions' whole process groups were killed, SIGTERM-proof children too
        assert not alive(int((cfg.out / "runs" / f"s1-u3-informed-B-P1-r0{k}" / "child.pid").read_text()))
    s = result.summary[0]
    assert (s.runs, s.failed, s.found) == (5, 3, 2) and s.success_rate == 1.0
    assert "s1-u3-informed-B-P1-r02: timeout:" in progress.getvalue()


def test_stop_kills_a_running_mission(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(execution, "_KILL_GRACE_S", 0.5)
    spec = plan(config(tmp_path, fake("--hang-seed", "0")))[0]
    stop = threading.Event()
    threading.Timer(1.0, stop.set).start()
    t0 = time.monotonic()
    with pytest.raises(MissionInterrupted):
        execute_run(spec, stop)
    assert time.monotonic() - t0 < 5
    assert not alive(int((Path(spec.out_dir) / "child.pid").read_text()))


def test_resume_skips_recorded_runs_and_retries_failed_only_when_asked(tmp_path: Path,
                                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(execution, "_KILL_GRACE_S", 0.5)
    log = tmp_path / "journal.txt"
    cfg = config(tmp_path, fake("--crash-seed", "1", "--journal", str(log)), strategies=("divided", "informed"),
                 runs=2)
    first = run_campaign(cfg, progress=io.StringIO())
    assert first.ran == 4 and len(journal(log)) == 2  # the crashed runs write no journal line
    # extend to 4 runs, and leave a row cut short by a crash of the campaign itself
    results = cfg.out / "results.csv"
    results.write_text(results.read_text() + "s1-u3-divided-B-P1-r02,s1,3,div")
    more = CampaignConfig(**{**cfg.__dict__, "grid": Grid(**{**cfg.grid.__dict__, "runs": 4})})
    second = run_campaign(more, progress=io.StringIO())
    assert (second.ran, second.skipped) == (4, 4)
    assert sorted(s for s, *_ in journal(log)) == [0, 0, 2, 2, 3, 3]
    rows = read_results(cfg.out)
    assert len(rows) == 8 and len({r["run_id"] for r in rows}) == 8
    assert [r["status"] for r in rows if r["seed"] == "1"] == ["failed", "failed"]
    # the crash is fixed: --retry-failed redoes exactly the failed runs
    fixed = CampaignConfig(**{**more.__dict__, "command": fake("--journal", str(log)), "retry_failed": True})
    third = run_campaign(fixed, progress=io.StringIO())
    assert (third.ran, third.skipped) == (2, 6)
    assert sorted(s for s, *_ in journal(log)) == [0, 0, 1, 1, 2, 2, 3, 3]
    assert {r.run_id: r.status for r in third.rows}["s1-u3-divided-B-P1-r01"] == "ok"
    assert all(r.status == "ok" for r in third.rows) and len(third.rows) == 8
    again = run_campaign(fixed, progress=io.StringIO())
    assert (again.ran, again.skipped) == (0, 8)


def test_invalid_runs_are_counted_apart_and_redone_only_with_retry_invalid(tmp_path: Path) -> None:
    log = tmp_path / "journal.txt"
    # seed 1 is invalid (exit 3, found after 25 s), seed 2 crashes; seed 0 finds after 15 s, seed 3 does not find
    cfg = config(tmp_path, fake("--invalid-seed", "1", "--crash-seed", "2", "--journal", str(log)), runs=4)
    first = run_campaign(cfg, progress=(progress := io.StringIO()))
    rows = {r.run_id: r for r in first.rows}
    invalid = rows["s1-u3-informed-B-P1-r01"]
    assert invalid.status == "invalid" and invalid.found  # its figures are kept, to look at
    assert invalid.reason == ("uav1 dropped from the lockstep at t=3.2 s (back at t=41.0 s); "
                              "uav0: step ending at t=12.00 s ran past its telemetry wait (5 s)")
    assert rows["s1-u3-informed-B-P1-r02"].status == "failed"
    (summary,) = first.summary
    # neither a success nor a failure: of 4 runs 1 failed, 1 invalid, 2 completed, of which 1 found, after 15 s
    assert (summary.runs, summary.failed, summary.invalid, summary.found) == (4, 1, 1, 1)
    assert summary.success_rate == 0.5
    assert (summary.q1_s, summary.median_s, summary.q3_s) == (15.0, 15.0, 15.0)
    lines = format_summary(first.summary).splitlines()
    assert [c.strip() for c in lines[0].split("|")[7:11]] == ["failed", "invalid", "found", "success"]
    assert [c.strip() for c in lines[2].split("|")[7:11]] == ["1", "1", "1", "50.0 %"]
    assert "s1-u3-informed-B-P1-r01: invalid: uav1 dropped from the lockstep" in progress.getvalue()
    assert "invalid 1" in progress.getvalue()
    with (cfg.out / "summary.csv").open(newline="") as f:
        (record,) = csv.DictReader(f)
    assert (record["failed"], record["invalid"], record["found"], record["success_rate"]) == ("1", "1", "1", "0.5")
    # resumed: nothing to do; --retry-failed redoes the failed run only, --retry-invalid the invalid one only
    assert run_campaign(cfg, progress=io.StringIO()).ran == 0
    fixed = fake("--journal", str(log))
    retried = run_campaign(CampaignConfig(**{**cfg.__dict__, "command": fixed, "retry_failed": True}),
                           progress=io.StringIO())
    assert [r.run_id for r in retried.new] == ["s1-u3-informed-B-P1-r02"]
    assert {r.run_id: r.status for r in retried.rows}["s1-u3-informed-B-P1-r01"] == "invalid"
    redone = run_campaign(CampaignConfig(**{**cfg.__dict__, "command": fixed, "retry_invalid": True}),
                          progress=io.StringIO())
    assert [(r.run_id, r.status) for r in redone.new] == [("s1-u3-informed-B-P1-r01", "ok")]
    (summary,) = redone.summary
    assert (summary.runs, summary.failed, summary.invalid, summary.found, summary.median_s) == (4, 0, 0, 3, 25.0)
    assert sorted(s for s, *_ in journal(log)) == [0, 1, 1, 2, 3]


def test_an_invalid_mission_without_a_report_is_invalid_not_failed(tmp_path: Path) -> None:
    """`run` exits 1 when a companion ended without a report: in an invalid mission that is no failure either."""
    cfg = config(tmp_path, fake("--invalid-seed", "0", "--invalid-no-report"), runs=1)
    (row,) = run_campaign(cfg, progress=io.StringIO()).rows
    assert row.status == "invalid" and row.reason.startswith("uav1 dropped from the lockstep")


class CtrlCAfterFirstRun(io.StringIO):
    """A progress stream that raises KeyboardInterrupt (as Ctrl-C would) when the first run is reported."""

    def write(self, text: str) -> int:
        if " 1/" in text:
            raise KeyboardInterrupt
        return super().write(text)


def test_an_interrupted_campaign_kills_its_missions_and_resumes(tmp_path: Path,
                                                                monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(execution, "_KILL_GRACE_S", 0.5)
    cfg = config(tmp_path, fake("--hang-seed", "1"), runs=3)
    t0 = time.monotonic()
    result = run_campaign(cfg, progress=CtrlCAfterFirstRun())
    assert time.monotonic() - t0 < 10
    assert result.interrupted and [r.run_id for r in result.rows] == ["s1-u3-informed-B-P1-r00"]
    assert not alive(int((cfg.out / "runs" / "s1-u3-informed-B-P1-r01" / "child.pid").read_text()))
    assert (cfg.out / "summary.md").exists()  # the summary of what was done
    resumed = run_campaign(CampaignConfig(**{**cfg.__dict__, "command": fake()}), progress=io.StringIO())
    assert (resumed.ran, resumed.skipped, resumed.interrupted) == (2, 1, False)
    assert [r.status for r in resumed.rows] == ["ok", "ok", "ok"]


def test_resume_with_other_mission_options_is_refused(tmp_path: Path) -> None:
    cfg = config(tmp_path, fake(), runs=1)
    run_campaign(cfg, progress=io.StringIO())
    for change in ({"t_max_s": 300.0}, {"clock": "realtime"}, {"mission_args": ("--net-loss", "0.2")}):
        other = CampaignConfig(**{**cfg.__dict__, **change})
        with pytest.raises(CampaignError, match=next(iter(change))):
            run_campaign(other, progress=io.StringIO())
    reseeded = CampaignConfig(**{**cfg.__dict__, "grid": Grid(**{**cfg.grid.__dict__, "base_seed": 5})})
    with pytest.raises(CampaignError, match="base_seed"):
        run_campaign(reseeded, progress=io.StringIO())


def _row(run_id: str, status: str = "ok", found: bool | None = True, t: float | None = None,
         strategy: str = "informed") -> ResultRow:
    return ResultRow(run_id, "s1", 3, strategy, "B", "P1", 0, status, found=found, time_to_find_s=t)


def test_summary_statistics_on_known_values() -> None:
    rows = [_row(f"r{t}", t=t) for t in (50.0, 10.0, 40.0, 20.0, 30.0)]
    rows += [_row("miss", found=False), _row("crash", status="failed", found=None),
             _row("hang", status="timeout", found=None), _row("stalled", status="invalid", t=1.0)]
    rows += [_row("i0", found=False, strategy="independent"), _row("i1", status="failed", found=None,
                                                                   strategy="independent")]
    summary = summarise_rows(rows)
    assert [s.config.strategy for s in summary] == ["independent", "informed"]  # the paper's order
    independent, informed = summary
    assert (informed.runs, informed.failed, informed.invalid, informed.found) == (9, 2, 1, 5)
    assert informed.success_rate == pytest.approx(5 / 6)
    assert (informed.q1_s, informed.median_s, informed.q3_s, informed.iqr_s) == (20.0, 30.0, 40.0, 20.0)
    assert (independent.found, independent.success_rate, independent.median_s, independent.iqr_s) == (0, 0.0, None,
                                                                                                       None)
    even = summarise_rows([_row(f"e{t}", t=t) for t in (1.0, 2.0, 3.0, 4.0)])[0]
    assert (even.q1_s, even.median_s, even.q3_s) == (1.75, 2.5, 3.25)  # linear interpolation
    assert summarise_rows([_row("x", status="failed", found=None)])[0].success_rate is None
    table = format_summary(summary)
    lines = table.splitlines()
    assert len(lines) == 4 and lines[1].startswith("|--")
    assert "| 83.3 %" in lines[3] and "| 30.0 " in lines[3] and "20.0-40.0" in lines[3]
    assert len({len(line) for line in lines}) == 1


def test_results_rows_round_trip(tmp_path: Path) -> None:
    f = ResultsFile(tmp_path / "results.csv")
    ok = ResultRow("a", "s1", 2, "divided", "A", "P2", 4, "ok", "", True, 1, 12.5, 0.3, 0.42, 0, 10, 2, 0.2, 33.0)
    bad = ResultRow("b", "s1", 2, "divided", "A", "P2", 5, "timeout", "no end, after 9 s", wall_time_s=9.0)
    f.append(ok)
    f.append(bad)
    assert ResultsFile(f.path).rows() == {"a": ok, "b": bad}
    (tmp_path / "other.csv").write_text("x,y\n1,2\n")
    with pytest.raises(CampaignError, match="columns"):
        ResultsFile(tmp_path / "other.csv").rows()


def test_uavs_lost_and_missions_with_a_collision_per_configuration(tmp_path: Path) -> None:
    cfg = config(tmp_path, fake("--collide-seed", "2", "--crash-seed", "3"), strategies=("divided", "informed"),
                 runs=5)
    result = run_campaign(cfg, progress=io.StringIO())
    rows = {(r["strategy"], int(r["seed"])): r for r in read_results(cfg.out)}
    assert rows["informed", 2]["uavs_lost"] == "3" and rows["informed", 2]["collisions"] == "3"
    assert rows["informed", 0]["uavs_lost"] == "0" and rows["informed", 3]["uavs_lost"] == ""  # crashed
    divided, informed = result.summary
    # 4 completed runs of 3 UAVs each; one mission with three UAVs lost (uav1 and uav2 with each other)
    assert (informed.collided, informed.uavs_lost, informed.uav_flights) == (1, 3, 12)
    assert (divided.collided, divided.uavs_lost, divided.uav_flights) == (1, 3, 12)
    summary = list(csv.DictReader((cfg.out / "summary.csv").open()))
    assert [(s["missions_with_collision"], s["uavs_lost"], s["uav_flights"]) for s in summary] == [("1", "3", "12")] * 2
    table = format_summary(result.summary)
    assert "with a collision" in table.splitlines()[0] and "| 3 / 12 " in table.splitlines()[2]
    assert "| 3 / 12 " in (cfg.out / "summary.md").read_text()


def test_every_collision_of_the_completed_runs_is_listed_with_its_explanation(tmp_path: Path) -> None:
    cfg = config(tmp_path, fake("--collide-seed", "1", "--invalid-seed", "2"), runs=3)
    run_campaign(cfg, progress=io.StringIO())
    # the invalid run is not a measurement: its collisions (none in the fake) would not be listed either
    records = CollisionsFile(cfg.out / "collisions.csv").records()
    assert [(r["run_id"], r["seed"], r["uav"], r["object"], r["phase"]) for r in records] == [
        ("s1-u3-informed-B-P1-r01", "1", "0", "hall wall", "search"),
        ("s1-u3-informed-B-P1-r01", "1", "1", "uav2", "search"),
        ("s1-u3-informed-B-P1-r01", "1", "2", "uav1", "search")]
    # resumed with nothing to do: nothing listed twice
    run_campaign(cfg, progress=io.StringIO())
    assert len(CollisionsFile(cfg.out / "collisions.csv").records()) == 3


def test_each_row_records_the_commit_that_flew_it_and_other_code_is_warned_of(tmp_path: Path) -> None:
    cfg = config(tmp_path, fake("--commit", "c0ffee", "--crash-seed", "1"))
    result = run_campaign(cfg, progress=io.StringIO())
    assert {(r.seed, r.commit) for r in result.rows} == {(0, "c0ffee"), (1, "")}  # a crash has no summary
    assert {r["commit"] for r in read_results(cfg.out)} == {"c0ffee", ""}
    recorded = ResultsFile(cfg.out / "results.csv").rows().values()
    assert execution.other_code_warning(recorded, "c0ffee") is None  # the failed run is not a measurement
    warning = execution.other_code_warning(recorded, "beef42")
    assert warning is not None and "1 recorded runs were flown by other code (c0ffee (1))" in warning
    old = ResultRow("r", "s1", 3, "informed", "B", "P1", 0, "ok")  # a row of a version without the column
    assert "(not recorded (1))" in execution.other_code_warning([old], "beef42")


def test_a_collision_record_carries_the_poses_the_error_and_the_rangers() -> None:
    row = ResultRow("s2-u3-informed-B-P3-r04", "s2", 3, "informed", "B", "P3", 4, "ok")
    detail = {"uav": 2, "t_s": 61.5, "phase": "search", "object": "pillar_c",
              "true_pose": {"x_m": 1.0, "y_m": 2.0, "z_m": 1.5, "yaw_deg": 90.0},
              "estimated_pose": {"x_m": 1.3, "y_m": 2.4, "z_m": 1.5, "yaw_deg": 92.0}, "sigma_m": 0.2,
              "yaw_sigma_deg": 3.0, "rangers_m": [0.25, 4.0, None, 1.5, 2.0, 1.5], "last_action": "forward",
              "chosen_by": "policy", "last_action_reason": ""}
    (rec,) = campaign_results.collision_records(row, [detail])
    assert rec["run_id"] == "s2-u3-informed-B-P3-r04" and rec["target"] == "P3" and rec["uav"] == "2"
    assert (rec["true_x_m"], rec["est_y_m"], rec["error_m"]) == ("1.0", "2.4", "0.500")
    assert rec["rangers_m"] == "0.25 4 - 1.5 2 1.5" and rec["chosen_by"] == "policy"
    # an older summary's entry, without poses: the columns it lacks are empty, not an error
    (old,) = campaign_results.collision_records(row, [{"uav": 0, "t_s": 5.0, "phase": "search", "object": "x"}])
    assert old["error_m"] == "" and old["true_x_m"] == "" and old["object"] == "x"


def test_uavs_whose_estimate_was_metres_off_per_configuration(tmp_path: Path) -> None:
    """A UAV is counted when its estimate's largest error is above MISLOCALISED_M (2.6 m; 1.9 m is not)."""
    cfg = config(tmp_path, fake("--collide-seed", "2", "--crash-seed", "3"), runs=5)
    result = run_campaign(cfg, progress=io.StringIO())
    rows = {int(r["seed"]): r for r in read_results(cfg.out)}
    assert [rows[k]["uavs_mislocalised"] for k in range(5)] == ["0", "0", "1", "", "0"]  # seed 3 crashed
    s = result.summary[0]
    assert (s.uavs_mislocalised, s.localised_flights) == (1, 12)
    summary = list(csv.DictReader((cfg.out / "summary.csv").open()))
    assert (summary[0]["uavs_mislocalised"], summary[0]["localised_flights"]) == ("1", "12")
    head, _, line = (row.split("|")[-2].strip() for row in format_summary(result.summary).splitlines())
    assert (head, line) == (f"UAVs > {MISLOCALISED_M:g} m off", "1 / 12")


def test_uavs_lost_counts_distinct_uavs() -> None:
    rows = [_row("a", t=1.0), _row("b", t=2.0), _row("c", status="failed", found=None)]
    rows[0].collisions, rows[0].uavs_lost = 4, 1  # one UAV, several events: one UAV lost
    rows[1].collisions, rows[1].uavs_lost = 0, 0
    s = summarise_rows(rows)[0]
    assert (s.collided, s.uavs_lost, s.uav_flights) == (1, 1, 6)


def test_an_older_results_csv_is_upgraded_and_resumed(tmp_path: Path) -> None:
    """A results.csv without the uavs_lost column (nor the later ones): its runs are kept (uavs_lost unknown), new
    rows line up."""
    cfg = config(tmp_path, fake("--collide-seed", "1"), runs=2)
    cfg.out.mkdir(parents=True)
    old_columns = campaign_results._COLUMNS[:campaign_results._COLUMNS.index("uavs_lost")]
    old = ResultRow("s1-u3-informed-B-P1-r00", "s1", 3, "informed", "B", "P1", 0, "ok", found=True,
                    time_to_find_s=12.0, collisions=2).to_csv()
    with (cfg.out / "results.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=old_columns, extrasaction="ignore")
        writer.writeheader()
        writer.writerow(old)
    result = run_campaign(cfg, progress=io.StringIO())
    assert (result.ran, result.skipped) == (1, 1)
    with (cfg.out / "results.csv").open(newline="") as f:
        reader = csv.DictReader(f)
        records = list(reader)
    assert reader.fieldnames == campaign_results._COLUMNS and None not in records[0] and None not in records[1]
    assert [(r["seed"], r["uavs_lost"]) for r in records] == [("0", ""), ("1", "3")]
    s = result.summary[0]
    assert (s.collided, s.uavs_lost, s.uav_flights) == (2, 3, 3)  # the old run collided; its losses unknown


def test_an_older_results_csv_is_read_without_changing_it(tmp_path: Path) -> None:
    """A report reads another code's record (a campaign still flying, a snapshot's) as that code would, and leaves
    its bytes alone: no upgrade of the columns, no cut of a line being written."""
    old_columns = campaign_results._COLUMNS[:campaign_results._COLUMNS.index("uavs_lost")]
    old = ResultRow("s1-u3-informed-B-P1-r00", "s1", 3, "informed", "B", "P1", 0, "ok", found=True,
                    time_to_find_s=12.0, collisions=2)
    path = tmp_path / "results.csv"
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=old_columns, extrasaction="ignore")
        writer.writeheader()
        writer.writerow(old.to_csv())
        f.write("s1-u3-informed-B-P1-r01,s1,3,inf")  # the next row, half written
    before = path.read_bytes()
    rows = campaign_results.read_results(path)
    assert path.read_bytes() == before
    assert list(rows) == [old.run_id] and rows[old.run_id].time_to_find_s == 12.0
    assert rows[old.run_id].uavs_lost is None and rows[old.run_id].commit == ""  # unknown, as when upgraded
    assert ResultsFile(path).rows() == rows  # what the campaign itself reads once it has upgraded the file
    path.write_text("x,y\n1,2\n")
    with pytest.raises(CampaignError, match="columns"):
        campaign_results.read_results(path)
    path.write_text(",".join(campaign_results._COLUMNS) + "\ns1-u3-informed-B-P1-r00,s1,3\n")  # a row cut short
    with pytest.raises(CampaignError, match="no column"):
        campaign_results.read_results(path)


def test_missing_dask_is_a_clear_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "distributed", None)
    cfg = CampaignConfig(**{**config(tmp_path, fake()).__dict__, "dask_address": "tcp://127.0.0.1:8786"})
    with pytest.raises(CampaignError, match=r"pip install -e '\.\[dask\]'"):
        run_campaign(cfg, progress=io.StringIO())


@contextlib.contextmanager
def dask_cluster(folder: Path, workers: int = 2) -> Iterator[tuple[str, list[int]]]:
    """A real Dask cluster on loopback: a `dask scheduler` and `workers` `dask worker` processes of one thread each.

    The scheduler takes a free port (``--port 0``) and writes its address to a scheduler file; the context waits
    until every worker has joined, yields the address and the workers' pids, and kills every process it started
    (each in its own process group) on leaving, whatever happened.
    """
    folder.mkdir(parents=True)
    scheduler_file = folder / "scheduler.json"
    procs: list[subprocess.Popen[bytes]] = []

    def start(name: str, *args: str) -> None:
        with (folder / f"{name}.log").open("w") as log:
            procs.append(subprocess.Popen([sys.executable, "-m", "dask", *args], stdin=subprocess.DEVNULL, stdout=log,
                                          stderr=subprocess.STDOUT, cwd=ROOT, start_new_session=True))

    def logs() -> str:
        return "\n".join(p.read_text(errors="replace")[-2000:] for p in sorted(folder.glob("*.log")))

    try:
        start("scheduler", "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
              "--scheduler-file", str(scheduler_file))
        deadline = time.monotonic() + 60.0
        while not scheduler_file.exists():
            assert time.monotonic() < deadline and procs[0].poll() is None, f"no scheduler:\n{logs()}"
            time.sleep(0.1)
        time.sleep(0.1)  # the file is written in one go, but let its writer close it
        address = json.loads(scheduler_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:"), address
        for i in range(workers):
            start(f"worker{i}", "worker", address, "--host", "127.0.0.1", "--nthreads", "1", "--no-nanny",
                  "--no-dashboard", "--name", f"worker{i}", "--local-directory", str(folder / f"worker{i}"))
        with distributed.Client(address, timeout=30) as client:
            client.wait_for_workers(workers, timeout=60)
        yield address, [p.pid for p in procs[1:]]
    finally:
        for proc in reversed(procs):
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGTERM)
        for proc in procs:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()


@pytest.mark.integration
def test_campaign_on_a_dask_cluster_of_a_scheduler_and_two_workers(tmp_path: Path) -> None:
    with dask_cluster(tmp_path / "dask") as (address, workers):
        cfg = CampaignConfig(**{**config(tmp_path, fake("--silent-seed", "1", "--sleep-s", "1"), runs=4).__dict__,
                                "dask_address": address})
        result = run_campaign(cfg, progress=io.StringIO())
    assert [r.status for r in sorted(result.rows, key=lambda r: r.seed)] == ["ok", "failed", "ok", "ok"]
    assert (cfg.out / "boxplot_s1-P1-u3.png").exists()
    # each mission is a child of the worker that ran it: both workers ran some
    parents = {int((Path(s.out_dir) / "mission.log").read_text().split(" parent ")[1].split()[0]) for s in plan(cfg)}
    assert parents == set(workers)
    assert not any(alive(pid) for pid in workers)  # the cluster is gone with its context


@pytest.mark.parametrize(("extra", "message"), [
    (["--net-loss", "0.1"], "unrecognized arguments: --net-loss"),
    (["stray"], "put mission options after --, not 'stray'"),
    (["--", "--seed", "3"], "--seed is set by the campaign"),
    (["--", "--t-max-s=30"], "--t-max-s is set by the campaign"),
])
def test_cli_refuses_misplaced_mission_options(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                               extra: list[str], message: str) -> None:
    from sitl_harness.cli import main

    out = tmp_path / "c"
    try:
        code = main(["campaign", "--scenario", str(SCENARIO_ONE), "--out", str(out), *extra])
    except SystemExit as exit_:  # argparse's own refusal
        code = exit_.code
    assert code == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.integration
def test_real_campaign_two_missions_on_two_workers(tmp_path: Path) -> None:
    """Two real `sitl-harness run` missions at once (their own free ports), 2 UAVs, t_max 20 s."""
    out = tmp_path / "campaign"
    proc = subprocess.run(
        [sys.executable, "-m", "sitl_harness.cli", "campaign", "--scenario", str(SCENARIO_ONE), "--uavs", "2",
         "--strategy", "informed", "--reward", "B", "--target", "P1", "--runs", "2", "--workers", "2",
         "--t-max-s", "20", "--timeout-s", "600", "--out", str(out)],
        capture_output=True, text=True, cwd=ROOT, timeout=900, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    rows = read_results(out) if (out / "results.csv").exists() else []
    logs = {r["run_id"]: (out / "runs" / r["run_id"] / "mission.log").read_text()[-2000:] for r in rows}
    assert proc.returncode == 0, proc.stdout + proc.stderr + json.dumps(logs, indent=1)
    assert [r["run_id"] for r in rows] in (["s1-u2-informed-B-P1-r00", "s1-u2-informed-B-P1-r01"],
                                           ["s1-u2-informed-B-P1-r01", "s1-u2-informed-B-P1-r00"])
    assert {r["status"] for r in rows} == {"ok"} and {r["seed"] for r in rows} == {"0", "1"}
    for r in rows:
        assert r["found"] in ("true", "false") and r["coverage_fraction"] != ""
        run_dir = out / "runs" / r["run_id"]
        summary = json.loads((run_dir / "summary.json").read_text())
        assert summary["seed"] == int(r["seed"])
        assert summary["commit"] == r["commit"] == code_commit()  # the code that flew it, in its row too
        # the two missions ran at once: neither may have lost a port (its mesh, say) to the other
        clashes = [p.name for p in run_dir.rglob("*") if p.suffix in (".out", ".log")
                   and "Address already in use" in p.read_text(errors="replace")]
        assert not clashes, f"{r['run_id']}: a port was taken by the other mission ({clashes})"
        assert int(r["messages_sent"]) > 0  # informed: the UAVs shared observations over their own mesh
    assert "| s1 " in proc.stdout and (out / "summary.md").exists() and (out / "summary.csv").exists()
    assert (out / "boxplot_s1-P1-u2.png").read_bytes()[:4] == b"\x89PNG"
