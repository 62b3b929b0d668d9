"""An experiment's report: ``DIR/report.md``, the paper's published figures beside ours, and the box plots.

What is counted: a run is *completed* when its mission ran to its end as a valid measurement (status ``ok``);
a failed or timed-out run is a fault of the software and an invalid one not a measurement
(:mod:`sitl_harness.campaign`): both are counted in their own columns and in no rate, time or safety figure.
The success rate is found / completed, with its Wilson interval; the time to find is taken over the completed
runs that found the target, its median with a percentile bootstrap interval; the paper's relative figures
(3 UAVs against 2, option B against A) are ``1 - median(other) / median(baseline)`` with the bootstrap
interval of :func:`sitl_harness.stats.bootstrap_reduction_interval`. Every bootstrap is seeded with the
experiment's ``bootstrap_seed``, so the same runs give the same report.

The paper's numbers live in one place, :data:`PAPER`. Its figures 3 and 4 are lost (the published PDF's images
are empty), so only the numbers its text and Table II state can be set beside ours; our figures have the
shape those captions describe (:func:`section_panels`).
"""

from __future__ import annotations

import itertools
import os
import platform
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sitl_harness.boxplot import Box, Panel, draw_panels
from sitl_harness.campaign import (
    MISLOCALISED_M,
    STRATEGIES,
    STRATEGY_COLOURS,
    Configuration,
    ResultRow,
    SummaryRow,
    commits_flown,
    summarise_rows,
)
from sitl_harness.experiment import ExperimentConfig, PartResults, Section, distinct_rows
from sitl_harness.provenance import code_commit
from sitl_harness.stats import (
    BOOTSTRAP_RESAMPLES,
    CONFIDENCE,
    Interval,
    bootstrap_median_interval,
    bootstrap_reduction_interval,
    wilson_interval,
)

__all__ = [
    "FIGURE_FILES",
    "PAPER",
    "Figures",
    "PaperFigures",
    "ReportContext",
    "figures",
    "render_report",
    "section_panels",
    "write_report",
]


@dataclass(frozen=True)
class PaperFigures:
    """The figures the paper publishes (Zhu, Vanegas, Gonzalez, Sanderson, ICUAS 2021).

    Attributes
    ----------
    runs : int
        Runs per configuration.
    success_rate : dict of (str, str) to float
        Experiment Two's success rate per (target, strategy): 3 UAVs, reward option B.
    team_median_reduction : float
        Experiment One: how much shorter the median time to find of 3 UAVs is than that of 2.
    reward_b_reduction : tuple of float
        Experiment One: the range of how much shorter option B's times are than option A's.
    """

    runs: int
    success_rate: dict[tuple[str, str], float]
    team_median_reduction: float
    reward_b_reduction: tuple[float, float]


PAPER = PaperFigures(
    # Sec. IV-A and IV-B: "For each multi-UAV system, 40 simulations were performed"; "evaluated on 40 runs"
    runs=40,
    # Table II, "Target detection rate of the three strategies in the second experiment"
    success_rate={
        ("P1", "independent"): 0.90, ("P1", "divided"): 0.975, ("P1", "informed"): 1.0,
        ("P2", "independent"): 0.675, ("P2", "divided"): 0.875, ("P2", "informed"): 0.95,
        ("P3", "independent"): 0.375, ("P3", "divided"): 0.675, ("P3", "informed"): 0.825,
        ("P4", "independent"): 0.425, ("P4", "divided"): 0.725, ("P4", "informed"): 0.875,
    },
    # Sec. V on Fig. 3: "The reduction in median target finding time was about 23% when one UAV is added"
    team_median_reduction=0.23,
    # Sec. V on Fig. 3: "reward option B provided a range of performance increase from 13.9% to 37.4% when
    # compared to option A" (we read it as the medians' reduction, over the four team size x target pairs)
    reward_b_reduction=(0.139, 0.374),
)

#: The image of each section's box plots, in ``DIR``.
FIGURE_FILES = {"one": "fig3_experiment_one.png", "two": "fig4_experiment_two.png", "teams": "fig_teams.png",
                "loss": "fig_loss.png", "blackout": "fig_blackout.png"}
_CI = f"{100 * CONFIDENCE:g} % CI"
_SCENARIO_NAMES = {"s1": "scenario one", "s2": "scenario two"}


@dataclass(frozen=True)
class ReportContext:
    """Where a report comes from: the command, the commit and the machine that made it, and when."""

    command: str
    commit: str
    machine: str
    written: str

    @classmethod
    def here(cls, command: str) -> ReportContext:
        """The context of this process: the project's git commit (``+ changes`` when its tree differs), this
        machine (host, OS, CPUs, Python) and the local time."""
        machine = (f"{platform.node()}: {platform.platform()}, {os.cpu_count()} CPUs, "
                   f"Python {platform.python_version()}")
        return cls(command, code_commit(), machine, time.strftime("%Y-%m-%d %H:%M %Z"))


@dataclass(frozen=True)
class Figures:
    """A group of runs (one configuration in one condition) summarised, with its intervals.

    ``summary`` is None for a group without runs; ``times`` are the completed runs' times to find;
    ``rate`` is the Wilson interval of the success rate (None without completed runs) and ``median`` the
    bootstrap interval of the median time (None without a time).
    """

    summary: SummaryRow | None
    times: tuple[float, ...]
    rate: Interval | None
    median: Interval | None

    @property
    def completed(self) -> int:
        """Runs that completed: neither failed nor invalid."""
        s = self.summary
        return 0 if s is None else s.runs - s.failed - s.invalid


def figures(rows: Sequence[ResultRow], seed: int) -> Figures:
    """The figures of the runs of one configuration.

    Parameters
    ----------
    rows : sequence of ResultRow
        Runs of one configuration, any status.
    seed : int
        Seeds the bootstrap.

    Returns
    -------
    Figures
    """
    if not rows:
        return Figures(None, (), None, None)
    (summary,) = summarise_rows(rows)
    times = Box.from_rows("", "", rows).times
    completed = summary.runs - summary.failed - summary.invalid
    return Figures(summary, times, wilson_interval(summary.found, completed) if completed else None,
                   bootstrap_median_interval(times, seed) if times else None)


def _pct(value: float) -> str:
    return f"{100 * value:.1f} %"


def _rate(f: Figures) -> str:
    if f.rate is None or f.summary is None or f.summary.success_rate is None:
        return "-"
    return f"{_pct(f.summary.success_rate)} [{100 * f.rate.low:.1f}, {100 * f.rate.high:.1f}]"


def _median(f: Figures) -> str:
    if f.median is None or f.summary is None or f.summary.median_s is None:
        return "-"
    return f"{f.summary.median_s:.1f} [{f.median.low:.1f}, {f.median.high:.1f}]"


def _table(head: Sequence[str], lines: Sequence[Sequence[str]]) -> str:
    rows = [head, ["---"] * len(head), *lines]
    return "\n".join("| " + " | ".join(row) + " |" for row in rows)


def _configurations(entries: Sequence[tuple[Sequence[str], Sequence[ResultRow]]], head: Sequence[str],
                    seed: int) -> str:
    """The table of every group of runs: the key columns, then counts, rate, time and safety."""
    lines = []
    for key, rows in entries:
        f = figures(rows, seed)
        s = f.summary
        counts = ["0", "0", "0", "0 / 0"] if s is None else [str(s.runs), str(s.failed), str(s.invalid),
                                                             f"{s.found} / {f.completed}"]
        iqr = "-" if s is None or s.iqr_s is None else f"{s.iqr_s:.1f}"
        safety = ["-", "-", "-"] if s is None else [
            str(s.collided), f"{s.uavs_lost} / {s.uav_flights}",
            f"{s.uavs_mislocalised} / {s.localised_flights}" if s.localised_flights else "-"]
        lines.append([*key, *counts, _rate(f), _median(f), iqr, *safety])
    return _table([*head, "runs", "failed", "invalid", "found / completed", f"success [{_CI}]",
                   f"median time to find, s [{_CI}]", "IQR, s", "with a collision", "UAVs lost / flights",
                   f"UAVs > {MISLOCALISED_M:g} m off / flights"], lines)


def _reduction(baseline: Sequence[ResultRow], other: Sequence[ResultRow], seed: int) -> tuple[float, Interval] | None:
    """``1 - median(other) / median(baseline)`` of the times to find, with its bootstrap interval."""
    base, times = Box.from_rows("", "", baseline).times, Box.from_rows("", "", other).times
    if not base or not times:
        return None
    return 1.0 - float(np.median(times)) / float(np.median(base)), bootstrap_reduction_interval(base, times, seed)


def _reduction_cell(value: tuple[float, Interval] | None) -> str:
    if value is None:
        return "-"
    r, ci = value
    return f"{_pct(r)} [{100 * ci.low:.1f}, {100 * ci.high:.1f}]"


def _median_of(rows: Sequence[ResultRow]) -> str:
    times = Box.from_rows("", "", rows).times
    return f"{float(np.median(times)):.1f}" if times else "-"


def _range(values: Sequence[tuple[float, Interval] | None]) -> str:
    known = [v[0] for v in values if v is not None]
    return f"{_pct(min(known))} to {_pct(max(known))}" if known else "-"


def _find(part: PartResults, **match: object) -> Configuration | None:
    """The part's configuration with these fields (``uavs=3, target="P1"``, ...), if it has one."""
    return next((c for c in part.configurations if all(getattr(c, k) == v for k, v in match.items())), None)


def _runs(part: PartResults, **match: object) -> list[ResultRow]:
    config = _find(part, **match)
    return [] if config is None else part.runs(config)


def _section_one(section: Section, parts: Sequence[PartResults], config: ExperimentConfig, seed: int) -> str:
    (part,) = parts
    table = _configurations([([str(c.uavs), c.reward, c.target], part.runs(c)) for c in part.configurations],
                            ["UAVs", "reward", "target"], seed)
    teams = [(reward, target, _runs(part, uavs=2, reward=reward, target=target),
              _runs(part, uavs=3, reward=reward, target=target)) for reward in ("A", "B") for target in ("P1", "P2")]
    team_values = [_reduction(two, three, seed) for *_, two, three in teams]
    team_lines = [[reward, target, _median_of(two), _median_of(three), _reduction_cell(v),
                   f"about {_pct(PAPER.team_median_reduction)}"]
                  for (reward, target, two, three), v in zip(teams, team_values, strict=True)]
    rewards = [(uavs, target, _runs(part, uavs=uavs, reward="A", target=target),
                _runs(part, uavs=uavs, reward="B", target=target)) for uavs in (2, 3) for target in ("P1", "P2")]
    reward_values = [_reduction(a, b, seed) for *_, a, b in rewards]
    low, high = PAPER.reward_b_reduction
    reward_lines = [[str(uavs), target, _median_of(a), _median_of(b), _reduction_cell(v),
                     f"{_pct(low)} to {_pct(high)} (over the four)"]
                    for (uavs, target, a, b), v in zip(rewards, reward_values, strict=True)]
    return "\n\n".join([
        table,
        "**3 UAVs against 2** (how much shorter the median time to find of 3 UAVs is; the paper: about "
        f"{_pct(PAPER.team_median_reduction)}, Sec. V on its Fig. 3):",
        _table(["reward", "target", "median 2 UAVs, s", "median 3 UAVs, s", f"shorter [{_CI}]", "paper"], team_lines),
        f"Ours: {_range(team_values)}.",
        f"**Reward option B against A** (how much shorter option B's median is; the paper: {_pct(low)} to "
        f"{_pct(high)}, Sec. V on its Fig. 3):",
        _table(["UAVs", "target", "median A, s", "median B, s", f"shorter [{_CI}]", "paper"], reward_lines),
        f"Ours: {_range(reward_values)}.",
    ])


def _paper_rate(target: str, strategy: str) -> str:
    rate = PAPER.success_rate[target, strategy]
    ci = wilson_interval(round(rate * PAPER.runs), PAPER.runs)
    return f"{100 * rate:g} % [{100 * ci.low:.1f}, {100 * ci.high:.1f}]"


def _section_two(section: Section, parts: Sequence[PartResults], config: ExperimentConfig, seed: int) -> str:
    (part,) = parts
    targets = [t for t in ("P1", "P2", "P3", "P4") if _find(part, target=t)]
    lines = []
    for target in targets:
        cells = []
        for strategy in STRATEGIES:
            f = figures(_runs(part, target=target, strategy=strategy), seed)
            found = "" if f.summary is None else f" ({f.summary.found} / {f.completed})"
            cells += [_rate(f) + found, _paper_rate(target, strategy)]
        informed = figures(_runs(part, target=target, strategy="informed"), seed).summary
        rate = None if informed is None else informed.success_rate
        cells.append("-" if rate is None else ("yes" if rate >= PAPER.success_rate[target, "informed"] else "no"))
        lines.append([target, *cells])
    head = ["target", *(f"{s}: {who}" for s in STRATEGIES for who in ("ours", "paper")),
            "informed at least the paper's"]
    ordered = sorted(part.configurations, key=lambda c: (c.scenario, c.target, STRATEGIES.index(c.strategy)))
    times = _configurations([([c.scenario, c.target, c.strategy], part.runs(c)) for c in ordered],
                            ["scenario", "target", "strategy"], seed)
    return "\n\n".join([
        f"**Success rate** (the paper's Table II beside ours; {_CI}: Wilson, the paper's from its {PAPER.runs} runs):",
        _table(head, lines),
        "**Every configuration** (the time to find: the paper's Fig. 4):",
        times,
    ])


def _section_teams(section: Section, parts: Sequence[PartResults], config: ExperimentConfig, seed: int) -> str:
    (part,) = parts
    table = _configurations([([str(c.uavs), c.target], part.runs(c)) for c in part.configurations],
                            ["UAVs", "target"], seed)
    sizes = sorted(config.team_sizes)
    lines = [[target, f"{small} -> {large}", _median_of(_runs(part, uavs=small, target=target)),
              _median_of(_runs(part, uavs=large, target=target)),
              _reduction_cell(_reduction(_runs(part, uavs=small, target=target),
                                         _runs(part, uavs=large, target=target), seed))]
             for target in ("P1", "P2") for small, large in itertools.pairwise(sizes)]
    gains = ["**Each UAV added** (how much shorter the median time to find is than that of one team size less):",
             _table(["target", "UAVs", "median before, s", "median after, s", f"shorter [{_CI}]"], lines)]
    return "\n\n".join([
        "The paper conjectures that more than 3 UAVs gain little time and risk more collisions (Sec. V); here are "
        "the times, the collisions and the UAVs lost per team size.",
        table,
        *(gains if lines else []),
    ])


def _condition_labels(section: Section, config: ExperimentConfig) -> list[str]:
    if section.name == "loss":
        return [f"{100 * p:g} % loss" for p in config.losses]
    return ["no blackout", *(p.condition.label for p in section.parts[1:])]


def _section_network(section: Section, parts: Sequence[PartResults], config: ExperimentConfig, seed: int) -> str:
    """Loss and blackout: every configuration in every network condition."""
    labels = _condition_labels(section, config)
    entries = [([label, c.target], part.runs(c))
               for label, part in zip(labels, parts, strict=True) for c in part.configurations]
    what = ("every mesh datagram is dropped on each link with this probability (`--net-loss`)"
            if section.name == "loss" else "every link is down during the window, s of simulated time "
                                           "(`--net-blackout`)")
    return "\n\n".join([f"Informed, reward option B, 3 UAVs; {what}.",
                        _configurations(entries, ["network", "target"], seed)])


def section_panels(section: Section, parts: Sequence[PartResults], config: ExperimentConfig) -> list[Panel]:
    """The box plots of a section, in the shape of the paper's figure of it.

    Experiment One (Fig. 3): one panel, a group per target and reward option, a box per team size. Experiment
    Two (Fig. 4): a panel per scenario, a group per target, a box per strategy. Teams: a group per team size, a
    box per target. Loss and blackout: a panel per scenario, a group per network condition, a box per target.

    Parameters
    ----------
    section : Section
    parts : sequence of PartResults
        The section's parts, as :func:`sitl_harness.experiment.collect` gives them.
    config : ExperimentConfig

    Returns
    -------
    list of Panel
    """
    if section.name == "one":
        (part,) = parts
        return [Panel("Experiment One: scenario one, informed", tuple(
            Box.from_rows(f"{c.target}, reward {c.reward}", f"{c.uavs} UAVs", part.runs(c))
            for c in sorted(part.configurations, key=lambda c: (c.target, c.reward, c.uavs))))]
    if section.name == "two":
        (part,) = parts
        return [Panel(f"Experiment Two: {_SCENARIO_NAMES.get(scenario, scenario)}, reward B, 3 UAVs", tuple(
            Box.from_rows(c.target, c.strategy, part.runs(c)) for c in part.configurations if c.scenario == scenario))
            for scenario in dict.fromkeys(c.scenario for c in part.configurations)]
    if section.name == "teams":
        (part,) = parts
        return [Panel("Team sizes: scenario one, informed, reward B", tuple(
            Box.from_rows(f"{c.uavs} UAV{'s' if c.uavs > 1 else ''}", c.target, part.runs(c))
            for c in sorted(part.configurations, key=lambda c: (c.uavs, c.target))))]
    labels = _condition_labels(section, config)
    scenarios = dict.fromkeys(c.scenario for p in parts for c in p.configurations)
    return [Panel(f"{labels[-1] if section.name == 'blackout' else 'packet loss'}: {_SCENARIO_NAMES.get(s, s)}, "
                  "informed, reward B, 3 UAVs", tuple(
        Box.from_rows(label, c.target, part.runs(c))
        for label, part in zip(labels, parts, strict=True) for c in part.configurations if c.scenario == s))
        for s in scenarios]


_RENDERERS: dict[str, Callable[[Section, Sequence[PartResults], ExperimentConfig, int], str]] = {
    "one": _section_one, "two": _section_two, "teams": _section_teams, "loss": _section_network,
    "blackout": _section_network,
}


def _commit_lines(rows: Sequence[ResultRow], commit: str) -> list[str]:
    """The report's commit line: the code that wrote it, and, when its measured runs (completed or invalid: those
    with a summary) were flown by other code (a campaign resumed after a change, or runs of a version that did not
    record theirs), the commits of those runs with their counts."""
    flown = commits_flown(rows)
    if set(flown) <= {commit}:
        return [f"- commit: {commit}"]
    parts = [f"{c or 'not recorded'} ({n} run{'s' if n != 1 else ''})" for c, n in flown.most_common()]
    return [f"- commit: {commit} (this report's code)", f"- **the runs were flown by**: {', '.join(parts)}"]


def render_report(results: Sequence[tuple[Section, Sequence[PartResults]]], config: ExperimentConfig,
                  context: ReportContext) -> str:
    """``report.md``'s text.

    Parameters
    ----------
    results : sequence of (Section, sequence of PartResults)
        From :func:`sitl_harness.experiment.collect`.
    config : ExperimentConfig
        The experiment.
    context : ReportContext
        The command, commit and machine.

    Returns
    -------
    str
        Markdown.
    """
    g, e = config.execution.grid, config.execution
    rows = distinct_rows(results)
    status = {s: sum(1 for r in rows if r.status == s) for s in ("ok", "invalid", "failed", "timeout")}
    out = [
        "# The paper's experiments, regenerated",
        "",
        f"- command: `{context.command}`",
        *_commit_lines(rows, context.commit),
        f"- machine: {context.machine}",
        f"- written: {context.written}",
        f"- runs per configuration: {g.runs}, run k with seed {g.base_seed} + k in every configuration; "
        f"t_max = {e.t_max_s:g} s, clock {e.clock}",
        f"- runs recorded: {status['ok']} completed, {status['invalid']} invalid, {status['failed']} failed, "
        f"{status['timeout']} timed out",
        "",
        "A *completed* run ran to its end as a valid measurement. Failed and timed-out runs (faults of the software) "
        "and invalid runs (not measurements: a companion out of the lockstep, a step past its wait, code compiled "
        "once the clock ran) are counted in their own columns and in no rate, time or safety figure. Success: "
        f"found / completed, with a {100 * CONFIDENCE:g} % Wilson interval. Time to find: over the completed runs "
        f"that found the target; its median with a {100 * CONFIDENCE:g} % percentile bootstrap interval "
        f"({BOOTSTRAP_RESAMPLES} resamples, seed {config.bootstrap_seed}); \"shorter\" is 1 - median / baseline "
        "median, the two samples resampled apart. "
        "With a collision: completed missions in which something was touched; UAVs lost: UAVs with a collision / "
        "UAV flights. The paper's figures are those of its text and Table II (its Fig. 3 and 4 are lost).",
    ]
    for section, parts in results:
        out += ["", f"## {section.title}", ""]
        if not any(p.rows for p in parts):
            out.append("No run recorded yet.")
            continue
        out.append(_RENDERERS[section.name](section, parts, config, config.bootstrap_seed))
        out += ["", f"![{section.title}]({FIGURE_FILES[section.name]})"]
    return "\n".join(out) + "\n"


def write_report(results: Sequence[tuple[Section, Sequence[PartResults]]], config: ExperimentConfig,
                 context: ReportContext) -> list[Path]:
    """Write ``DIR/report.md`` and the box plots of every section with recorded runs.

    Parameters
    ----------
    results : sequence of (Section, sequence of PartResults)
        From :func:`sitl_harness.experiment.collect`.
    config : ExperimentConfig
        The experiment (``out`` is ``DIR``).
    context : ReportContext
        The command, commit and machine.

    Returns
    -------
    list of Path
        The report, then the figures.
    """
    config.out.mkdir(parents=True, exist_ok=True)
    report = config.out / "report.md"
    report.write_text(render_report(results, config, context))
    written = [report]
    for section, parts in results:
        if any(p.rows for p in parts):
            colours = STRATEGY_COLOURS if section.name == "two" else None
            written.append(draw_panels(section_panels(section, parts, config), config.out / FIGURE_FILES[section.name],
                                       config.execution.t_max_s, colours))
    return written
