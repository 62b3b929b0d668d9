"""The experiment's report on a made-up results set: the paper's table beside ours, invalid runs left out."""

from __future__ import annotations

from pathlib import Path

from sitl_harness.campaign import CampaignConfig, Configuration, Grid, ResultRow, plan
from sitl_harness.experiment import ExperimentConfig, PartResults, campaign_config, sections
from sitl_harness.experiment_report import PAPER, ReportContext, render_report, section_panels, write_report

CONTEXT = ReportContext("sitl-harness experiment paper --out X", "abc123", "test machine", "today")


def runs(config: Configuration, times: list[float | None], invalid: int = 0, failed: int = 0) -> list[ResultRow]:
    """Completed runs with these times to find (None: not found), then invalid runs (found after 1 s: a time that
    would pull every median down if it counted) and failed ones."""
    c = config
    name = f"{c.scenario}-u{c.uavs}-{c.strategy}-{c.reward}-{c.target}-r"
    out = [ResultRow(f"{name}{k:02d}", c.scenario, c.uavs, c.strategy, c.reward, c.target, k, "ok", found=t is not None,
                     time_to_find_s=t, collisions=0, uavs_lost=0, commit="abc123") for k, t in enumerate(times)]
    out += [ResultRow(f"{name}{40 + k}", c.scenario, c.uavs, c.strategy, c.reward, c.target, 100 + k, "invalid",
                      reason="uav1 dropped from the lockstep", found=True, time_to_find_s=1.0, commit="abc123")
            for k in range(invalid)]
    out += [ResultRow(f"{name}{50 + k}", c.scenario, c.uavs, c.strategy, c.reward, c.target, 200 + k, "failed",
                      reason="exit 3") for k in range(failed)]
    return out


def made_up(tmp_path: Path) -> tuple[ExperimentConfig, list[tuple[object, list[PartResults]]]]:
    """Experiments One and Two with some configurations' runs made up, the rest not run."""
    execution = CampaignConfig(grid=Grid(scenarios=(), runs=40), out=tmp_path / "exp")
    config = ExperimentConfig(sections=("one", "two"), out=tmp_path / "exp", execution=execution)
    made = {
        # Experiment One, informed: 2 UAVs 100 s, 3 UAVs 77 s (23 % shorter), option A 110 s with 3 UAVs
        ("s1", 2, "informed", "B", "P1"): runs(Configuration("s1", 2, "informed", "B", "P1"), [100.0] * 40),
        ("s1", 3, "informed", "B", "P1"): runs(Configuration("s1", 3, "informed", "B", "P1"), [77.0] * 38,
                                               invalid=2),
        ("s1", 3, "informed", "A", "P1"): runs(Configuration("s1", 3, "informed", "A", "P1"), [110.0] * 40),
        # Experiment Two: independent P1 36 / 40; informed P3 30 / 40, 3 failed
        ("s1", 3, "independent", "B", "P1"): runs(Configuration("s1", 3, "independent", "B", "P1"),
                                                  [50.0] * 36 + [None] * 4),
        ("s2", 3, "informed", "B", "P3"): runs(Configuration("s2", 3, "informed", "B", "P3"),
                                               [150.0] * 30 + [None] * 10, failed=3),
    }
    results = []
    for section in sections(config):
        parts = []
        for part in section.parts:
            configs = tuple(dict.fromkeys(s.config for s in plan(campaign_config(config, part))))
            rows = tuple(r for c in configs for r in made.get((c.scenario, c.uavs, c.strategy, c.reward, c.target), []))
            parts.append(PartResults(part, configs, rows))
        results.append((section, parts))
    return config, results


def line_of(text: str, start: str) -> str:
    (line,) = [ln for ln in text.splitlines() if ln.startswith(start)]
    return line


def test_the_papers_success_table_beside_ours_without_invalid_runs(tmp_path: Path) -> None:
    config, results = made_up(tmp_path)
    text = render_report(results, config, CONTEXT)
    assert "- commit: abc123\n" in text and "- machine: test machine" in text
    assert "flown by" not in text  # every measured run is of the report's commit (failed runs record none)
    # 5 configurations of 40 completed runs but one with 38 (+ 2 invalid), which both experiments share
    assert "- runs recorded: 198 completed, 2 invalid, 3 failed, 0 timed out" in text
    head = line_of(text, "| target | independent: ours")
    assert head.split(" | ")[1:7] == ["independent: ours", "independent: paper", "divided: ours", "divided: paper",
                                      "informed: ours", "informed: paper"]
    p1 = line_of(text, "| P1 |").split(" | ")
    # informed P1: the 38 completed runs found it; the 2 invalid ones are in no rate (38 / 38, not 40 / 40)
    assert p1[5] == "100.0 % [90.8, 100.0] (38 / 38)" and p1[6] == "100 % [91.2, 100.0]"
    assert p1[1] == "90.0 % [76.9, 96.0] (36 / 40)" and p1[2] == "90 % [76.9, 96.0]"  # the same 36 / 40 as the paper
    assert p1[3] == "-" and p1[4] == "97.5 % [87.1, 99.6]" and p1[7] == "yes |"
    p3 = line_of(text, "| P3 |").split(" | ")
    assert p3[5] == "75.0 % [59.8, 85.8] (30 / 40)" and p3[6] == "82.5 % [68.1, 91.3]" and p3[7] == "no |"
    # the per-configuration table counts the failed and invalid runs apart
    row = line_of(text, "| s2 | P3 | informed |").split(" | ")
    assert row[3:7] == ["43", "3", "0", "30 / 40"] and row[8] == "150.0 [150.0, 150.0]"
    row = line_of(text, "| s1 | P1 | informed |").split(" | ")
    assert row[3:7] == ["40", "0", "2", "38 / 38"] and row[8] == "77.0 [77.0, 77.0]"  # not pulled down by 1 s


def test_experiment_one_against_the_papers_relative_figures(tmp_path: Path) -> None:
    config, results = made_up(tmp_path)
    text = render_report(results, config, CONTEXT)
    assert PAPER.team_median_reduction == 0.23 and PAPER.reward_b_reduction == (0.139, 0.374)
    team = line_of(text, "| B | P1 | 100.0").split(" | ")
    assert team[3:6] == ["77.0", "23.0 % [23.0, 23.0]", "about 23.0 % |"]
    assert line_of(text, "| A | P1 |").split(" | ")[2:5] == ["-", "110.0", "-"]  # no 2-UAV runs of option A
    reward = line_of(text, "| 3 | P1 | 110.0").split(" | ")
    assert reward[3:5] == ["77.0", "30.0 % [30.0, 30.0]"] and reward[5] == "13.9 % to 37.4 % (over the four) |"
    assert "Ours: 23.0 % to 23.0 %." in text and "Ours: 30.0 % to 30.0 %." in text
    assert render_report(results, config, CONTEXT) == text  # the bootstrap is seeded: the same report


def test_box_plots_in_the_shape_of_the_papers_figures(tmp_path: Path) -> None:
    config, results = made_up(tmp_path)
    (one, one_parts), (two, two_parts) = results
    (fig3,) = section_panels(one, one_parts, config)
    assert [b.group for b in fig3.boxes][::2] == ["P1, reward A", "P1, reward B", "P2, reward A", "P2, reward B"]
    assert {b.series for b in fig3.boxes} == {"2 UAVs", "3 UAVs"}
    box = next(b for b in fig3.boxes if b.group == "P1, reward B" and b.series == "3 UAVs")
    assert (len(box.times), box.completed, set(box.times)) == (38, 38, {77.0})  # no invalid run
    scenario_one, scenario_two = section_panels(two, two_parts, config)
    assert "scenario one" in scenario_one.title and "scenario two" in scenario_two.title
    assert list(dict.fromkeys(b.group for b in scenario_two.boxes)) == ["P3", "P4"]
    assert list(dict.fromkeys(b.series for b in scenario_two.boxes)) == ["independent", "divided", "informed"]
    files = write_report(results, config, CONTEXT)
    assert [f.name for f in files] == ["report.md", "fig3_experiment_one.png", "fig4_experiment_two.png"]
    assert all(f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for f in files[1:])
    assert "![Experiment One: team size and reward option (scenario one)](fig3_experiment_one.png)" in \
        files[0].read_text()


def test_runs_flown_by_other_code_are_named_with_their_counts(tmp_path: Path) -> None:
    """A campaign resumed after a change, or partly flown by a version that did not record its commit: the report
    says which code flew how many runs instead of claiming its own commit for all."""
    config, results = made_up(tmp_path)
    for _, parts in results:
        for part in parts:
            for k, row in enumerate(part.rows):
                if row.status == "ok" and row.seed < 4:
                    row.commit = "" if k % 2 else "def456"
    text = render_report(results, config, CONTEXT)
    assert "- commit: abc123 (this report's code)" in text
    flown = line_of(text, "- **the runs were flown by**")
    assert flown.startswith("- **the runs were flown by**: abc123 (")
    assert "def456 (10 runs)" in flown and "not recorded (10 runs)" in flown
