"""A campaign's summary as in the paper: per configuration a table row, per panel a box plot.

At the end (and after an interruption) the campaign writes ``DIR/summary.csv`` and ``DIR/summary.md`` (per
configuration: runs, failures, invalid runs, success rate, median and IQR of the time to find among the runs that
found the target, missions with a collision, UAVs lost / UAV flights; :func:`write_summary`) and
``DIR/boxplot_<scenario>-<target>-u<uavs>.png`` (:func:`plot_boxplots`, unless
:attr:`~sitl_harness.campaign.grid.CampaignConfig.plots` is off), and prints the table (:func:`format_summary`).
Each run's own folder also holds the mission's ``trajectories.png``.
"""

from __future__ import annotations

import csv
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from companion.strategy import STRATEGIES
from sitl_harness.campaign.grid import Configuration, strategy_rank
from sitl_harness.campaign.results import MISLOCALISED_M, ResultRow

__all__ = ["STRATEGY_COLOURS", "SummaryRow", "format_summary", "plot_boxplots", "summarise_rows", "write_summary"]

#: The strategies' colours in every box plot.
STRATEGY_COLOURS = dict(zip(STRATEGIES, ("tab:orange", "tab:blue", "tab:green"), strict=True))


@dataclass(frozen=True)
class SummaryRow:
    """Per configuration: runs, failures, success rate and the time to find among the runs that found.

    ``success_rate`` is ``found / completed``: a run that failed or timed out is a fault of the software,
    not a failed search, and is counted in ``failed`` instead; an ``invalid`` run is not a measurement and is
    counted in ``invalid``, in neither the rate nor the times nor the safety figures. Quartiles are numpy's
    linear interpolation; they are None when no run found the target. Safety, over the completed runs:
    ``collided`` missions had a collision; ``uavs_lost`` UAVs of ``uav_flights`` (team size x completed runs
    that know their ``uavs_lost``; runs of an older results.csv do not) had one. Localisation:
    ``uavs_mislocalised`` UAVs of ``localised_flights`` (the same, over the runs that know it) had an estimate more
    than :data:`~sitl_harness.campaign.results.MISLOCALISED_M` off at some time.
    """

    config: Configuration
    runs: int
    failed: int
    found: int
    success_rate: float | None
    median_s: float | None
    q1_s: float | None
    q3_s: float | None
    collided: int = 0
    uavs_lost: int = 0
    uav_flights: int = 0
    invalid: int = 0
    uavs_mislocalised: int = 0
    localised_flights: int = 0

    @property
    def iqr_s(self) -> float | None:
        """Interquartile range of the time to find, s."""
        return None if self.q1_s is None or self.q3_s is None else self.q3_s - self.q1_s


def summarise_rows(rows: Iterable[ResultRow]) -> list[SummaryRow]:
    """One :class:`SummaryRow` per configuration present in ``rows``.

    Parameters
    ----------
    rows : iterable of ResultRow
        One row per run.

    Returns
    -------
    list of SummaryRow
        Ordered by :meth:`Configuration.sort_key`.
    """
    groups: dict[Configuration, list[ResultRow]] = {}
    for row in rows:
        groups.setdefault(row.configuration, []).append(row)
    out = []
    for config in sorted(groups, key=Configuration.sort_key):
        runs = groups[config]
        completed = [r for r in runs if r.status == "ok"]
        times = [r.time_to_find_s for r in completed if r.found and r.time_to_find_s is not None]
        q1 = median = q3 = None
        if times:
            q1, median, q3 = (float(q) for q in np.percentile(times, [25, 50, 75]))
        found = sum(1 for r in completed if r.found)
        known = [r for r in completed if r.uavs_lost is not None]
        located = [r for r in completed if r.uavs_mislocalised is not None]
        invalid = sum(1 for r in runs if r.status == "invalid")
        out.append(SummaryRow(config, len(runs), len(runs) - len(completed) - invalid, found,
                              found / len(completed) if completed else None, median, q1, q3,
                              collided=sum(1 for r in completed if r.collisions),
                              uavs_lost=sum(r.uavs_lost or 0 for r in known),
                              uav_flights=sum(r.uavs for r in known), invalid=invalid,
                              uavs_mislocalised=sum(r.uavs_mislocalised or 0 for r in located),
                              localised_flights=sum(r.uavs for r in located)))
    return out


def _fmt(value: float | None, spec: str = ".1f") -> str:
    return "-" if value is None else format(value, spec)


def format_summary(summary: Sequence[SummaryRow]) -> str:
    """The summary as a Markdown table (also readable in a terminal).

    Parameters
    ----------
    summary : sequence of SummaryRow
        From :func:`summarise_rows`.

    Returns
    -------
    str
        The table, one line per configuration.
    """
    head = ["scenario", "UAVs", "strategy", "reward", "target", "runs", "failed", "invalid", "found", "success",
            "median time to find (s)", "IQR (s)", "Q1-Q3 (s)", "with a collision", "UAVs lost",
            f"UAVs > {MISLOCALISED_M:g} m off"]
    lines = [head]
    for s in summary:
        c = s.config
        rate = "-" if s.success_rate is None else f"{100 * s.success_rate:.1f} %"
        quartiles = "-" if s.q1_s is None else f"{s.q1_s:.1f}-{s.q3_s:.1f}"
        lines.append([c.scenario, str(c.uavs), c.strategy, c.reward, c.target, str(s.runs), str(s.failed),
                      str(s.invalid), str(s.found), rate, _fmt(s.median_s), _fmt(s.iqr_s), quartiles, str(s.collided),
                      f"{s.uavs_lost} / {s.uav_flights}", f"{s.uavs_mislocalised} / {s.localised_flights}"])
    widths = [max(len(line[i]) for line in lines) for i in range(len(head))]
    rows = ["| " + " | ".join(cell.ljust(w) for cell, w in zip(line, widths, strict=True)) + " |" for line in lines]
    rows.insert(1, "|" + "|".join("-" * (w + 2) for w in widths) + "|")
    return "\n".join(rows)


def write_summary(summary: Sequence[SummaryRow], out: Path) -> tuple[Path, Path]:
    """Write ``out/summary.csv`` and ``out/summary.md``.

    Parameters
    ----------
    summary : sequence of SummaryRow
        From :func:`summarise_rows`.
    out : Path
        The campaign folder.

    Returns
    -------
    tuple of Path
        The CSV and the Markdown file.
    """
    csv_path, md_path = out / "summary.csv", out / "summary.md"
    columns = ["scenario", "uavs", "strategy", "reward", "target", "runs", "failed", "invalid", "found",
               "success_rate",
               "median_time_to_find_s", "q1_time_to_find_s", "q3_time_to_find_s", "iqr_time_to_find_s",
               "missions_with_collision", "uavs_lost", "uav_flights", "uavs_mislocalised", "localised_flights"]
    with csv_path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(columns)
        for s in summary:
            values = [s.success_rate, s.median_s, s.q1_s, s.q3_s, s.iqr_s]
            writer.writerow([*asdict(s.config).values(), s.runs, s.failed, s.invalid, s.found,
                             *("" if v is None else f"{v:.6g}" for v in values), s.collided, s.uavs_lost,
                             s.uav_flights, s.uavs_mislocalised, s.localised_flights])
    md_path.write_text("# Campaign summary\n\nSuccess rate: runs that found the target among the runs that "
                       "completed (`failed` counts crashed and timed-out missions, `invalid` the missions that ran "
                       "but are not valid measurements, counted nowhere else). Time to find: among the "
                       "runs that found the target. With a collision: completed missions in which something was "
                       "touched; UAVs lost: UAVs with a collision / UAV flights (team size x completed runs); "
                       f"UAVs > {MISLOCALISED_M:g} m off: UAVs whose estimate was at some time more than "
                       f"{MISLOCALISED_M:g} m from the truth / the same UAV flights.\n\n"
                       + format_summary(summary) + "\n")
    return csv_path, md_path


def plot_boxplots(rows: Iterable[ResultRow], out: Path, t_max_s: float | None = None) -> list[Path]:
    """Box plots of the time to find, in the shape of the paper's figures.

    One figure per scenario, target and team size (``out/boxplot_<scenario>-<target>-u<uavs>.png``): the
    reward options along the x axis, one box per strategy within each, over the runs that found the target;
    above each box, how many of its completed runs found it.

    Parameters
    ----------
    rows : iterable of ResultRow
        One row per run.
    out : Path
        The campaign folder.
    t_max_s : float, optional
        The mission time limit, drawn as a dashed line.

    Returns
    -------
    list of Path
        The PNG files written.
    """
    from sitl_harness.boxplot import Box, Panel, draw_panels

    panels: dict[tuple[str, str, int], list[ResultRow]] = {}
    for row in rows:
        panels.setdefault((row.scenario, row.target, row.uavs), []).append(row)
    written = []
    for (scenario, target, uavs), panel in sorted(panels.items()):
        configs = {r.configuration for r in panel}
        rewards = sorted({c.reward for c in configs})
        strategies = sorted({c.strategy for c in configs}, key=strategy_rank)
        boxes = tuple(Box.from_rows(f"reward option {reward}", strategy,
                                    (r for r in panel if r.reward == reward and r.strategy == strategy))
                      for reward in rewards for strategy in strategies)
        path = out / f"boxplot_{scenario}-{target}-u{uavs}.png"
        written.append(draw_panels([Panel(f"{scenario}, target {target}, {uavs} UAVs", boxes)], path, t_max_s,
                                   STRATEGY_COLOURS))
    return written
