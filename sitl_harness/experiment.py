"""``sitl-harness experiment``: the paper's Experiments One and Two, and sections beyond the paper, as campaigns.

Sections (one or more on the command line; ``paper`` is one and two, ``beyond`` teams, loss and blackout,
``all`` every section):

``one``
    Scenario one, 2 and 3 UAVs x reward options A and B x targets P1 and P2, informed: the time to find
    (the paper's Experiment One, its Fig. 3 and the figures its text gives).
``two``
    Scenario one (P1, P2) and scenario two (P3, P4), independent / divided / informed, reward option B, 3 UAVs:
    the success rate (the paper's Table II) and the time to find (its Fig. 4).
``teams``
    Scenario one, P1 and P2, informed, reward option B, the team sizes of ``--uavs`` (default 1 to 6): the paper
    conjectures diminishing returns and more collisions past 3 UAVs.
``loss``
    Experiment Two's informed configurations (P1-P4, reward B, 3 UAVs) with each ``--loss`` (default 0, 10, 30
    and 50 %): the probability that the network emulator drops a mesh datagram on a link (``--net-loss``).
``blackout``
    The same configurations with every link down during ``--blackout`` (default 10 to 190 s of simulated time,
    from about the start of the search: scenario one's targets are found within it, scenario two's near its end
    or after), beside the same without (``--net-blackout``).

Layout: a campaign's mission options are its own (:func:`sitl_harness.campaign.run_campaign` refuses to mix
them), so each network condition is one campaign, ``DIR/campaigns/<condition>/`` (``nominal``: the scenario's
network; ``loss10``, ``blackout10-190``, ...), and a section is one or more :class:`Part`: a grid flown in a
condition's campaign. A configuration that two sections share (Experiment One's informed 3-UAV runs are
Experiment Two's informed scenario-one runs, and the teams section's 2- and 3-UAV ones; the loss section's 0 %
is Experiment Two's informed column) has the same run ids and seeds in both, so it is flown once.

Every part's grid is checked (:func:`sitl_harness.campaign.plan`) before any mission starts; then the parts run
one after the other. Resume: each campaign skips the runs its ``results.csv`` holds, so the same command
continues an interrupted experiment. The report (:mod:`sitl_harness.experiment_report`) reads the runs of the
sections asked for from the campaigns (:func:`collect`), whatever invocation flew them.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from sitl_harness.campaign import (
    STRATEGIES,
    CampaignConfig,
    CampaignError,
    Configuration,
    Grid,
    ResultRow,
    plan,
    read_results,
    run_campaign,
)

__all__ = [
    "DEFAULT_BLACKOUT_S",
    "DEFAULT_LOSSES",
    "DEFAULT_SCENARIOS",
    "DEFAULT_TEAM_SIZES",
    "NOMINAL",
    "SECTIONS",
    "SECTION_GROUPS",
    "Condition",
    "ExperimentConfig",
    "ExperimentResult",
    "Part",
    "PartResults",
    "Section",
    "blackout_condition",
    "campaign_config",
    "collect",
    "distinct_rows",
    "expand_sections",
    "loss_condition",
    "run_experiment",
    "sections",
]

#: The sections, in the report's order.
SECTIONS = ("one", "two", "teams", "loss", "blackout")
#: Names for several sections at once.
SECTION_GROUPS = {"paper": ("one", "two"), "beyond": ("teams", "loss", "blackout"), "all": SECTIONS}
#: The teams section's team sizes.
DEFAULT_TEAM_SIZES = (1, 2, 3, 4, 5, 6)
#: The loss section's probabilities of losing a datagram on a link.
DEFAULT_LOSSES = (0.0, 0.1, 0.3, 0.5)
#: The blackout section's window of simulated time, s: every link down in [start, end).
DEFAULT_BLACKOUT_S = (10.0, 190.0)
#: The project's scenario files (scenario_one.toml, scenario_two.toml).
DEFAULT_SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
_TARGETS = ("P1", "P2", "P3", "P4")


@dataclass(frozen=True)
class Condition:
    """A network condition: one campaign folder, with the mission options every one of its missions gets.

    Attributes
    ----------
    name : str
        The folder under ``DIR/campaigns/``.
    label : str
        How the report names it.
    mission_args : tuple of str
        Options of every mission (``sitl-harness run``'s network emulator options).
    """

    name: str
    label: str
    mission_args: tuple[str, ...] = ()


#: The scenario's own network (the project's scenarios have no ``[network]`` table: a perfect one).
NOMINAL = Condition("nominal", "no loss")


def loss_condition(loss: float) -> Condition:
    """The condition of a probability of loss per datagram and link (0: :data:`NOMINAL`)."""
    if loss == 0.0:
        return NOMINAL
    return Condition(f"loss{100 * loss:g}", f"{100 * loss:g} % loss", ("--net-loss", f"{loss:g}"))


def blackout_condition(window_s: tuple[float, float]) -> Condition:
    """The condition of every link down during ``window_s`` (start, end), s of simulated time."""
    start, end = window_s
    return Condition(f"blackout{start:g}-{end:g}", f"blackout {start:g}-{end:g} s",
                     ("--net-blackout", f"{start:g}:{end:g}"))


@dataclass(frozen=True)
class Part:
    """A grid flown in a condition's campaign."""

    condition: Condition
    grid: Grid


@dataclass(frozen=True)
class Section:
    """A section of the experiment (and of its report): its name (:data:`SECTIONS`), title and parts."""

    name: str
    title: str
    parts: tuple[Part, ...]


@dataclass(frozen=True)
class ExperimentConfig:
    """An experiment: its sections, where it writes, and how its missions run.

    Attributes
    ----------
    sections : tuple of str
        Of :data:`SECTIONS`, each once.
    out : Path
        The experiment's folder: ``report.md``, the figures, ``campaigns/<condition>/``.
    execution : CampaignConfig
        How the missions run (workers, clock, ``t_max_s``, ``timeout_s``, ``dask_address``, the retry flags,
        ``command``) and, in its grid, the runs per configuration and the base seed; its grid's configurations,
        its ``out`` and its ``mission_args`` are replaced by each part's (:func:`campaign_config`).
    team_sizes : tuple of int
        The teams section's team sizes.
    losses : tuple of float
        The loss section's probabilities, each in [0, 1].
    blackout_s : tuple of float
        The blackout section's window (start, end), s of simulated time.
    scenarios : Path
        The folder of ``scenario_one.toml`` and ``scenario_two.toml``.
    bootstrap_seed : int
        Seeds every bootstrap interval of the report.
    """

    sections: tuple[str, ...]
    out: Path
    execution: CampaignConfig
    team_sizes: tuple[int, ...] = DEFAULT_TEAM_SIZES
    losses: tuple[float, ...] = DEFAULT_LOSSES
    blackout_s: tuple[float, float] = DEFAULT_BLACKOUT_S
    scenarios: Path = DEFAULT_SCENARIOS
    bootstrap_seed: int = 0


def expand_sections(names: Sequence[str]) -> tuple[str, ...]:
    """Section names and group names (:data:`SECTION_GROUPS`) -> the sections, each once, in the report's order.

    Raises
    ------
    CampaignError
        For a name that is neither.
    """
    chosen: set[str] = set()
    for name in names:
        if name in SECTION_GROUPS:
            chosen.update(SECTION_GROUPS[name])
        elif name in SECTIONS:
            chosen.add(name)
        else:
            raise CampaignError(f"section {name!r}: expected one of {', '.join((*SECTIONS, *SECTION_GROUPS))}")
    return tuple(s for s in SECTIONS if s in chosen)


def sections(config: ExperimentConfig) -> list[Section]:
    """The sections of the experiment, with their grids.

    Parameters
    ----------
    config : ExperimentConfig
        The experiment.

    Returns
    -------
    list of Section
        In the order of :data:`SECTIONS`.

    Raises
    ------
    CampaignError
        For a loss outside [0, 1] or repeated, a blackout window that does not end after it starts or starts
        before 0, or no section.
    """
    if not config.sections:
        raise CampaignError("give at least one section")
    if bad := [p for p in config.losses if not 0.0 <= p <= 1.0]:
        raise CampaignError(f"--loss {100 * bad[0]:g}: a loss is a percentage from 0 to 100")
    if len(set(config.losses)) != len(config.losses):
        raise CampaignError("--loss: a value is repeated")
    start, end = config.blackout_s
    if not 0.0 <= start < end:
        raise CampaignError(f"--blackout {start:g}:{end:g}: expected 0 <= START < END, s of simulated time")
    g = config.execution.grid
    one, two = config.scenarios / "scenario_one.toml", config.scenarios / "scenario_two.toml"

    def grid(scenarios: tuple[Path, ...], **values: tuple) -> Grid:
        return Grid(scenarios=scenarios, runs=g.runs, base_seed=g.base_seed, **values)

    informed = grid((one, two), uavs=(3,), strategies=("informed",), rewards=("B",), targets=_TARGETS)
    build = {
        "one": lambda: Section("one", "Experiment One: team size and reward option (scenario one)", (
            Part(NOMINAL, grid((one,), uavs=(2, 3), strategies=("informed",), rewards=("A", "B"),
                               targets=("P1", "P2"))),)),
        "two": lambda: Section("two", "Experiment Two: strategies (scenarios one and two)", (
            Part(NOMINAL, grid((one, two), uavs=(3,), strategies=STRATEGIES, rewards=("B",), targets=_TARGETS)),)),
        "teams": lambda: Section("teams", "Beyond the paper: team sizes (scenario one)", (
            Part(NOMINAL, grid((one,), uavs=config.team_sizes, strategies=("informed",), rewards=("B",),
                               targets=("P1", "P2"))),)),
        "loss": lambda: Section("loss", "Beyond the paper: packet loss (informed)", tuple(
            Part(loss_condition(p), informed) for p in config.losses)),
        "blackout": lambda: Section("blackout", "Beyond the paper: a blackout (informed)", (
            Part(NOMINAL, informed), Part(blackout_condition(config.blackout_s), informed))),
    }
    return [build[name]() for name in SECTIONS if name in config.sections]


def campaign_config(config: ExperimentConfig, part: Part) -> CampaignConfig:
    """The campaign that flies a part: the experiment's execution, the part's grid, its condition's folder, and
    no box plots of its own (the report draws the experiment's)."""
    return dataclasses.replace(config.execution, grid=part.grid, out=config.out / "campaigns" / part.condition.name,
                               mission_args=part.condition.mission_args, plots=False)


def _parts(config: ExperimentConfig) -> list[Part]:
    """Every part of the experiment, each once (sections may share one), checked before any mission starts."""
    parts = list(dict.fromkeys(p for s in sections(config) for p in s.parts))
    for part in parts:
        plan(campaign_config(config, part))
    return parts


@dataclass
class ExperimentResult:
    """What an invocation did: the parts it ran (all, unless interrupted) and whether it was interrupted."""

    ran: int
    interrupted: bool


def run_experiment(config: ExperimentConfig, progress: IO[str] | None = None) -> ExperimentResult:
    """Run every part's missions not yet recorded, part after part.

    Parameters
    ----------
    config : ExperimentConfig
        The experiment.
    progress : IO[str], optional
        Where the campaigns' progress goes; default ``sys.stderr``.

    Returns
    -------
    ExperimentResult
        Stops after the part that was interrupted (Ctrl-C, SIGTERM), if one was.

    Raises
    ------
    CampaignError
        When a section or a part's grid is refused (before any mission starts), or ``out`` is a file.
    """
    parts = _parts(config)
    if config.out.exists() and not config.out.is_dir():
        raise CampaignError(f"--out {config.out}: a file, not a folder")
    ran = 0
    for part in parts:
        result = run_campaign(campaign_config(config, part), progress)
        ran += result.ran
        if result.interrupted:
            return ExperimentResult(ran, True)
    return ExperimentResult(ran, False)


@dataclass(frozen=True)
class PartResults:
    """A part, its configurations in the grid's order, and the runs of them recorded so far."""

    part: Part
    configurations: tuple[Configuration, ...]
    rows: tuple[ResultRow, ...]

    def runs(self, config: Configuration) -> list[ResultRow]:
        """The recorded runs of one configuration."""
        return [r for r in self.rows if r.configuration == config]


def collect(config: ExperimentConfig) -> list[tuple[Section, list[PartResults]]]:
    """The runs recorded for each section's parts: those of the part's grid (its run ids) in its campaign.

    Parameters
    ----------
    config : ExperimentConfig
        The experiment.

    Returns
    -------
    list of (Section, list of PartResults)
        In the order of :func:`sections`; a part not yet started has no rows.

    Raises
    ------
    CampaignError
        When a grid is refused, or a campaign's results.csv is not one.
    """
    out = []
    for section in sections(config):
        results = []
        for part in section.parts:
            campaign = campaign_config(config, part)
            specs = plan(campaign)
            path = campaign.out / "results.csv"
            recorded = read_results(path)
            rows = tuple(recorded[s.run_id] for s in specs if s.run_id in recorded)
            results.append(PartResults(part, tuple(dict.fromkeys(s.config for s in specs)), rows))
        out.append((section, results))
    return out


def distinct_rows(results: Sequence[tuple[Section, Sequence[PartResults]]]) -> list[ResultRow]:
    """Every recorded run of :func:`collect`'s results once, though sections share it (by campaign and run id)."""
    rows: dict[tuple[str, str], ResultRow] = {}
    for _, parts in results:
        for p in parts:
            rows.update(((p.part.condition.name, r.run_id), r) for r in p.rows)
    return list(rows.values())
