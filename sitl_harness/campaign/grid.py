"""A campaign's grid: which missions it runs, with which seeds, under which run ids.

The grid is scenario x team size x strategy x reward option x target x run index (:class:`Grid`). Every cell
of the grid is one mission, a :class:`CampaignRun`; :func:`plan` expands a :class:`CampaignConfig` into them
and refuses a grid its missions would refuse, before any starts.

Seeds: run index *k* flies with seed ``base_seed + k`` in *every* configuration, so configurations are
compared on the same seeds (the same initial localisation errors, odometry drift and planner streams
wherever the configurations let them coincide), as the paper compares them on the same start poses.

Run ids are ``<scenario>-u<uavs>-<strategy>-<reward>-<target>-r<k>``, e.g. ``s1-u3-informed-B-P1-r07``,
with ``s1`` for ``scenario_one.toml`` (see :func:`scenario_label`). Each run gets ``DIR/runs/<run id>/``,
the mission's own ``--out`` folder, with the mission's console output in ``mission.log``.
"""

from __future__ import annotations

import itertools
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from companion.strategy import STRATEGIES

__all__ = [
    "CampaignConfig",
    "CampaignError",
    "CampaignRun",
    "Configuration",
    "Grid",
    "default_timeout_s",
    "plan",
    "scenario_label",
    "strategy_rank",
]

REWARDS = ("A", "B")
_NUMBER_WORDS = {"one": 1, "two": 2, "three": 3, "four": 4, "five": 5, "six": 6, "seven": 7, "eight": 8,
                 "nine": 9}


class CampaignError(Exception):
    """A campaign that cannot start: bad grid, unknown target, options that differ from a resumed campaign."""


def default_timeout_s(t_max_s: float) -> float:
    """Per-mission wall-time limit used when ``--timeout-s`` is not given: ``2 t_max + 120 s``.

    A lockstep mission of 3 UAVs runs at about real time on a 2-core laptop (40 s of wall time for a 32 s
    mission, start-up included), so twice the mission limit plus two minutes only catches a hang.

    Parameters
    ----------
    t_max_s : float
        The mission time limit, simulated seconds.

    Returns
    -------
    float
        Seconds of wall time after which a mission is killed and recorded as ``timeout``.
    """
    return 2.0 * t_max_s + 120.0


def scenario_label(path: Path) -> str:
    """The short name of a scenario in run ids and file names: ``scenario_one.toml`` -> ``s1``.

    Parameters
    ----------
    path : Path
        The scenario file.

    Returns
    -------
    str
        ``s<N>`` for ``scenario_<N>`` or ``scenario_<number word>``; otherwise the file's stem, with
        characters other than letters, digits and ``_`` replaced by ``_``.
    """
    stem = path.stem
    prefix, _, rest = stem.partition("_")
    if prefix == "scenario" and (rest.isdigit() or rest in _NUMBER_WORDS):
        return f"s{_NUMBER_WORDS.get(rest, rest)}"
    return "".join(c if c.isalnum() or c == "_" else "_" for c in stem)


@dataclass(frozen=True, order=True)
class Configuration:
    """One configuration of the grid: what the runs of a box in the box plots share."""

    scenario: str
    uavs: int
    strategy: str
    reward: str
    target: str

    def sort_key(self) -> tuple[str, int, int, str, str]:
        """Order of tables and plots: scenario, team size, strategy in the paper's order, reward, target."""
        return (self.scenario, self.uavs, strategy_rank(self.strategy), self.reward, self.target)


def strategy_rank(strategy: str) -> int:
    """A strategy's place in the paper's order (:data:`STRATEGIES`); an unknown one goes last."""
    return STRATEGIES.index(strategy) if strategy in STRATEGIES else len(STRATEGIES)


@dataclass(frozen=True)
class Grid:
    """The campaign's grid of configurations and runs.

    Attributes
    ----------
    scenarios : tuple of Path
        Scenario files; each is combined only with the ``targets`` it has.
    uavs, strategies, rewards, targets : tuple
        Team sizes, strategies (:data:`STRATEGIES`), reward options (A, B) and target names.
    runs : int
        Runs per configuration.
    base_seed : int
        Run index *k* flies with seed ``base_seed + k`` in every configuration.
    """

    scenarios: tuple[Path, ...]
    uavs: tuple[int, ...] = (3,)
    strategies: tuple[str, ...] = ("informed",)
    rewards: tuple[str, ...] = ("B",)
    targets: tuple[str, ...] = ("P1",)
    runs: int = 40
    base_seed: int = 0


@dataclass(frozen=True)
class CampaignConfig:
    """A campaign: its grid, where it writes, and how its missions run.

    Attributes
    ----------
    grid : Grid
        Configurations and runs.
    out : Path
        Campaign folder (results.csv, summaries, plots, ``runs/<run id>/``).
    workers : int
        Missions at once (thread pool size; ignored with ``dask_address``, where the cluster decides).
    clock : str
        ``lockstep`` or ``realtime``, passed to every mission.
    t_max_s : float
        Mission time limit, passed to every mission.
    timeout_s : float or None
        Wall-time limit per mission; None: :func:`default_timeout_s`.
    mission_args : tuple of str
        Further options for every mission (e.g. the network emulator's).
    dask_address : str or None
        Run on this Dask scheduler (``tcp://HOST:8786``) instead of a local thread pool.
    retry_failed : bool
        Redo runs recorded as failed or timeout.
    retry_invalid : bool
        Redo runs recorded as invalid.
    command : tuple of str or None
        Mission command before its options (see :attr:`CampaignRun.command`).
    plots : bool
        Draw the box plots at the end (an experiment draws its own).
    """

    grid: Grid
    out: Path
    workers: int = 2
    clock: str = "lockstep"
    t_max_s: float = 600.0
    timeout_s: float | None = None
    mission_args: tuple[str, ...] = ()
    dask_address: str | None = None
    retry_failed: bool = False
    command: tuple[str, ...] | None = None
    retry_invalid: bool = False
    plots: bool = True

    @property
    def warms_up_once(self) -> bool:
        """Whether the campaign builds the compiled code itself, once, for its local real missions."""
        return self.command is None and self.dask_address is None

    def mission_options(self) -> dict[str, Any]:
        """What must not change when a campaign is resumed (kept in ``campaign.json``)."""
        return {"clock": self.clock, "t_max_s": self.t_max_s, "base_seed": self.grid.base_seed,
                "mission_args": list(self.mission_args)}


@dataclass(frozen=True)
class CampaignRun:
    """Everything a worker needs to run one mission; picklable, with absolute paths, for a Dask worker too.

    Attributes
    ----------
    run_id : str
        Stable, readable id, e.g. ``s1-u3-informed-B-P1-r07``.
    config : Configuration
        The configuration this run belongs to.
    scenario_path : str
        Absolute path of the scenario file.
    run_index, seed : int
        Index of the run within its configuration and the mission's seed.
    out_dir : str
        Absolute path of ``DIR/runs/<run id>``: the mission's ``--out``.
    mission_options : tuple of str
        Options passed to every mission after the grid's (clock, ``--t-max-s``, extra options).
    timeout_s : float
        Wall-time limit of the mission process.
    command : tuple of str or None
        The mission command before its options; None: ``python -m sitl_harness.cli run`` with the
        worker's own interpreter. Tests inject a fake command here.
    """

    run_id: str
    config: Configuration
    scenario_path: str
    run_index: int
    seed: int
    out_dir: str
    mission_options: tuple[str, ...]
    timeout_s: float
    command: tuple[str, ...] | None = None

    def argv(self) -> list[str]:
        """The mission's command line."""
        command = list(self.command) if self.command else [sys.executable, "-m", "sitl_harness.cli", "run"]
        return [*command, *self.run_options()]

    def run_options(self) -> list[str]:
        """The mission's options (those of `sitl-harness run`)."""
        c = self.config
        return ["--scenario", self.scenario_path, "--uavs", str(c.uavs), "--strategy", c.strategy,
                "--reward", c.reward, "--target", c.target, "--seed", str(self.seed), "--out", self.out_dir,
                *self.mission_options]


def plan(config: CampaignConfig) -> list[CampaignRun]:
    """Expand the campaign's grid into one mission per run, in a stable order.

    Parameters
    ----------
    config : CampaignConfig
        The campaign.

    Returns
    -------
    list of CampaignRun
        Run index outermost, so an interrupted campaign has done about as many runs of every configuration.

    Raises
    ------
    CampaignError
        On an empty or invalid grid, a target that no scenario has, two scenarios with the same label, or
        options that a configuration's missions would refuse (:func:`sitl_harness.cli.check_run_options`).
    """
    from companion.world import ScenarioError, load_scenario
    from sitl_harness.cli import check_run_options
    from sitl_harness.netspec import scenario_network

    g = config.grid
    if g.runs < 1:
        raise CampaignError(f"--runs {g.runs}: at least one run is needed")
    for name, values in (("--scenario", g.scenarios), ("--uavs", g.uavs), ("--strategy", g.strategies),
                         ("--reward", g.rewards), ("--target", g.targets)):
        if not values:
            raise CampaignError(f"{name}: give at least one value")
        if len(set(values)) != len(values):
            raise CampaignError(f"{name}: a value is repeated in {', '.join(map(str, values))}")
    if bad := [u for u in g.uavs if u < 1]:
        raise CampaignError(f"--uavs {bad[0]}: a team has at least one UAV")
    if bad := [s for s in g.strategies if s not in STRATEGIES]:
        raise CampaignError(f"--strategy {bad[0]}: expected one of {', '.join(STRATEGIES)}")
    if bad := [r for r in g.rewards if r not in REWARDS]:
        raise CampaignError(f"--reward {bad[0]}: expected one of {', '.join(REWARDS)}")
    scenarios: list[tuple[str, Path, list[str]]] = []
    for path in g.scenarios:
        try:
            scenario = load_scenario(path)
            scenario_network(scenario)  # its [network] table, refused here as the rest of the file
        except ScenarioError as err:
            raise CampaignError(str(err)) from err
        scenarios.append((scenario_label(path), path.resolve(), [t for t in g.targets if t in scenario.targets]))
    labels = [s[0] for s in scenarios]
    if len(set(labels)) != len(labels):
        raise CampaignError(f"--scenario: two scenario files have the same short name ({', '.join(labels)})")
    used = {t for _, _, ts in scenarios for t in ts}
    if missing := [t for t in g.targets if t not in used]:
        raise CampaignError(f"--target {missing[0]}: no scenario of the campaign has it")
    out = config.out.resolve()
    timeout_s = config.timeout_s if config.timeout_s is not None else default_timeout_s(config.t_max_s)
    options = ("--clock", config.clock, "--t-max-s", f"{config.t_max_s:g}", *config.mission_args,
               *(("--skip-warm-up",) if config.warms_up_once else ()))
    specs = []
    for k in range(g.runs):
        for (label, path, targets), uavs, strategy, reward in itertools.product(scenarios, g.uavs, g.strategies,
                                                                                g.rewards):
            for target in targets:
                c = Configuration(label, uavs, strategy, reward, target)
                run_id = f"{label}-u{uavs}-{strategy}-{reward}-{target}-r{k:02d}"
                spec = CampaignRun(run_id, c, str(path), k, g.base_seed + k, str(out / "runs" / run_id), options,
                                   timeout_s, config.command)
                if k == 0:  # every configuration's options, as its missions will parse them, before any starts
                    try:
                        check_run_options(spec.run_options())
                    except ValueError as err:
                        raise CampaignError(f"mission {run_id}: {err}") from err
                specs.append(spec)
    return specs
