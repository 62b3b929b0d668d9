"""``sitl-harness campaign``: a grid of seeded missions, run concurrently, summarised as in the paper.

The grid is scenario x team size x strategy x reward option x target x run index. Every cell of the grid
is one mission, run as its own ``sitl-harness run`` process (which picks free loopback ports of its own,
so several run on one machine at once) from a worker of a :class:`concurrent.futures.Executor`: a
thread pool on this machine, or a Dask cluster's executor with ``--dask ADDRESS``.

Why threads and not a process pool: the work is already a subprocess in a process group of its own, so a
worker only waits on it, and a crash or hang cannot reach past that group. Threads in this process can be
told to stop (Ctrl-C, SIGTERM) and then kill their missions' groups, which a process pool's workers cannot
be told cleanly; and nothing is pickled or re-imported. The worker function :func:`run_mission` and its
:class:`MissionSpec` stay picklable, with absolute paths, for Dask: there every worker needs the project
installed and the scenario files and ``--out`` at the same paths (one machine, or a shared file system),
and missions still running on the cluster when the campaign is interrupted run on to their end or
timeout, unrecorded, so a resumed campaign does them again.

Seeds: run index *k* flies with seed ``base_seed + k`` in *every* configuration, so configurations are
compared on the same seeds (the same initial localisation errors, odometry drift and planner streams
wherever the configurations let them coincide), as the paper compares them on the same start poses.

Run ids are ``<scenario>-u<uavs>-<strategy>-<reward>-<target>-r<k>``, e.g. ``s1-u3-informed-B-P1-r07``,
with ``s1`` for ``scenario_one.toml`` (see :func:`scenario_label`). Each run gets ``DIR/runs/<run id>/``,
the mission's own ``--out`` folder, with the mission's console output in ``mission.log``.

A mission that exits non-zero, ends without a readable ``summary.json``, or outlives its timeout (its
whole process group is then killed) is recorded as ``failed`` or ``timeout`` with its reason; the other
missions go on. A mission whose summary says it is not valid (``valid`` false: a companion dropped from the
lockstep and back, a step past its telemetry wait, code compiled once the clock ran; see
:func:`sitl_harness.run.invalid_reasons`) is recorded as ``invalid`` with those reasons: not a measurement,
it is counted apart from the failures and never in a success rate or a time. ``DIR/results.csv`` gets one
row per run as it finishes (flushed), so an interrupted campaign restarted with the same ``--out`` skips
every run id already recorded; a failed or timed-out run is done again only with ``--retry-failed``, an
invalid one only with ``--retry-invalid``.

The compiled code (numba) is built once before the first mission (:func:`sitl_harness.run.warm_up`, with
its progress line), and the missions skip their own warm-up; on a Dask cluster each mission builds it on its
machine. The mission options (clock, ``t_max``, base seed, extra mission
arguments) are kept in ``DIR/campaign.json`` and a restart with different ones is refused, so one
``results.csv`` never mixes incomparable runs.

At the end (and after an interruption) the campaign writes ``DIR/summary.csv`` and ``DIR/summary.md`` (per
configuration: runs, failures, invalid runs, success rate, median and IQR of the time to find among the runs that found
the target, missions with a collision, UAVs lost / UAV flights) and
``DIR/boxplot_<scenario>-<target>-u<uavs>.png`` (:attr:`CampaignConfig.plots`), and prints the table. Each run's
own folder also holds the mission's ``trajectories.png``. The command line is :mod:`sitl_harness.campaign_cli`.
"""

from __future__ import annotations

import contextlib
import csv
import itertools
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterable, Iterator, Sequence
from concurrent.futures import Executor, Future, ThreadPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import IO, Any

import numpy as np

from companion.strategy import STRATEGIES

__all__ = [
    "STRATEGIES",
    "STRATEGY_COLOURS",
    "CampaignConfig",
    "CampaignError",
    "CampaignResult",
    "Configuration",
    "Grid",
    "MissionInterrupted",
    "MissionSpec",
    "ResultRow",
    "ResultsFile",
    "SummaryRow",
    "default_timeout_s",
    "format_summary",
    "plan",
    "plot_boxplots",
    "run_campaign",
    "run_mission",
    "scenario_label",
    "summarise",
    "write_summary",
]

#: The strategies' colours in every box plot.
STRATEGY_COLOURS = dict(zip(STRATEGIES, ("tab:orange", "tab:blue", "tab:green"), strict=True))
REWARDS = ("A", "B")
_NUMBER_WORDS = {"one": 1, "two": 2, "three": 3, "four": 4, "five": 5, "six": 6, "seven": 7, "eight": 8,
                 "nine": 9}
_SUMMARY_KEYS = ("found", "found_by", "time_to_find_s", "target_error_m", "coverage_fraction", "collisions",
                 "messages_sent", "messages_lost", "localisation_rmse_m")
_KILL_GRACE_S = 5.0
#: ``sitl-harness run``'s exit status for a mission that ran but is not valid (its summary says why).
_INVALID_EXIT = 3
_POLL_S = 0.2


class CampaignError(Exception):
    """A campaign that cannot start: bad grid, unknown target, options that differ from a resumed campaign."""


class MissionInterrupted(Exception):
    """The campaign was stopped while this mission ran; its process group was killed and it is not recorded."""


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
        return (self.scenario, self.uavs, _strategy_rank(self.strategy), self.reward, self.target)


def _strategy_rank(strategy: str) -> int:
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
class MissionSpec:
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


@dataclass
class ResultRow:
    """One row of ``results.csv``: one run, whatever its outcome.

    ``status`` is ``ok`` (the mission ran; found or not), ``invalid`` (it ran, but its summary says it is not
    a valid measurement), ``failed`` (non-zero exit, no readable summary, or a worker error) or ``timeout``;
    ``reason`` says why for the last three (an invalid run's reasons joined by ``; ``). The mission's figures
    are None unless ``status`` is ``ok`` or ``invalid`` (an invalid run's are kept to look at, never counted);
    ``localisation_rmse_m`` is the mean over the UAVs of each one's RMSE. ``wall_time_s`` is the wall time
    of the mission process, start-up included. ``uavs_lost`` is the number of distinct UAVs with a collision
    (from the summary's ``collision_details``; None when the summary has none, as a mission of an older
    version). New columns go last, so an older results.csv's
    columns are a prefix of these (see :class:`ResultsFile`).
    """

    run_id: str
    scenario: str
    uavs: int
    strategy: str
    reward: str
    target: str
    seed: int
    status: str
    reason: str = ""
    found: bool | None = None
    found_by: int | None = None
    time_to_find_s: float | None = None
    target_error_m: float | None = None
    coverage_fraction: float | None = None
    collisions: int | None = None
    messages_sent: int | None = None
    messages_lost: int | None = None
    localisation_rmse_m: float | None = None
    wall_time_s: float | None = None
    uavs_lost: int | None = None

    @property
    def configuration(self) -> Configuration:
        """The configuration of this run."""
        return Configuration(self.scenario, self.uavs, self.strategy, self.reward, self.target)

    def to_csv(self) -> dict[str, str]:
        """The row as CSV fields (None -> empty, booleans -> true/false)."""
        out = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if value is None:
                out[f.name] = ""
            elif isinstance(value, bool):
                out[f.name] = "true" if value else "false"
            else:
                out[f.name] = str(value)
        return out

    @classmethod
    def from_csv(cls, record: dict[str, str]) -> ResultRow:
        """Parse a row written by :meth:`to_csv`.

        Raises
        ------
        ValueError
            When a field is missing or does not parse.
        """
        kwargs: dict[str, Any] = {}
        for f in fields(cls):
            text = record.get(f.name)
            if text is None:
                raise ValueError(f"results.csv: no column {f.name!r}")
            kind = str(f.type)
            if text == "" and "None" in kind:
                kwargs[f.name] = None
            elif kind.startswith("bool"):
                if text not in ("true", "false"):
                    raise ValueError(f"results.csv: {f.name} = {text!r} is not true/false")
                kwargs[f.name] = text == "true"
            elif kind.startswith("int"):
                kwargs[f.name] = int(text)
            elif kind.startswith("float"):
                kwargs[f.name] = float(text)
            else:
                kwargs[f.name] = text
        return cls(**kwargs)


_COLUMNS = [f.name for f in fields(ResultRow)]


def plan(config: CampaignConfig) -> list[MissionSpec]:
    """Expand the campaign's grid into one mission per run, in a stable order.

    Parameters
    ----------
    config : CampaignConfig
        The campaign.

    Returns
    -------
    list of MissionSpec
        Run index outermost, so an interrupted campaign has done about as many runs of every configuration.

    Raises
    ------
    CampaignError
        On an empty or invalid grid, a target that no scenario has, two scenarios with the same label, or
        options that a configuration's missions would refuse (:func:`sitl_harness.cli.check_run_options`).
    """
    from companion.world import ScenarioError, load_scenario
    from sitl_harness.cli import check_run_options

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
            available = load_scenario(path).targets
        except ScenarioError as err:
            raise CampaignError(str(err)) from err
        scenarios.append((scenario_label(path), path.resolve(), [t for t in g.targets if t in available]))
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
                spec = MissionSpec(run_id, c, str(path), k, g.base_seed + k, str(out / "runs" / run_id), options,
                                   timeout_s, config.command)
                if k == 0:  # every configuration's options, as its missions will parse them, before any starts
                    try:
                        check_run_options(spec.run_options())
                    except ValueError as err:
                        raise CampaignError(f"mission {run_id}: {err}") from err
                specs.append(spec)
    return specs


class _MissionProcess:
    """The mission as a subprocess in its own process group, which leaving the context always kills."""

    def __init__(self, argv: list[str], log: IO[str]) -> None:
        self.proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                                     start_new_session=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})

    def __enter__(self) -> _MissionProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.kill_group()

    def wait(self, timeout_s: float, stop: threading.Event | None) -> int | None:
        """The exit code, or None after ``timeout_s`` (the group is then killed).

        Raises
        ------
        MissionInterrupted
            When ``stop`` is set before the mission ends (the group is then killed).
        """
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            if stop is not None and stop.is_set():
                self.kill_group()
                raise MissionInterrupted
            with contextlib.suppress(subprocess.TimeoutExpired):
                return self.proc.wait(timeout=min(_POLL_S, left))
        self.kill_group()
        return None

    def kill_group(self) -> None:
        """SIGTERM the mission's process group, SIGKILL it after a grace period; reap the leader."""
        pgid = self.proc.pid
        with contextlib.suppress(ProcessLookupError):
            os.killpg(pgid, signal.SIGTERM)
            deadline = time.monotonic() + _KILL_GRACE_S
            while time.monotonic() < deadline:  # the leader may be gone while its children still clean up
                try:
                    self.proc.wait(timeout=_POLL_S)
                except subprocess.TimeoutExpired:
                    continue
                os.killpg(pgid, 0)  # raises ProcessLookupError once the whole group is gone
                time.sleep(_POLL_S)
            os.killpg(pgid, signal.SIGKILL)
        self.proc.wait()


def _last_line(path: Path, limit: int = 200) -> str:
    """The last non-empty line of a log, shortened to ``limit`` characters."""
    with contextlib.suppress(OSError):
        lines = [ln.strip() for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
        if lines:
            return lines[-1][:limit]
    return "no output"


def _exit_reason(code: int, log: Path) -> str:
    if code < 0:
        with contextlib.suppress(ValueError):
            return f"killed by {signal.Signals(-code).name}: {_last_line(log)}"
    return f"exit {code}: {_last_line(log)}"


def _read_summary(path: Path) -> dict[str, Any]:
    """The mission's summary.json, checked for the keys of the contract with ``sitl-harness run``."""
    try:
        summary = json.loads(path.read_text())
    except FileNotFoundError as err:
        raise ValueError("exit 0 but no summary.json") from err
    except (OSError, json.JSONDecodeError) as err:
        raise ValueError(f"summary.json unreadable: {err}") from err
    if not isinstance(summary, dict):
        raise ValueError("summary.json is not an object")
    if missing := [k for k in _SUMMARY_KEYS if k not in summary]:
        raise ValueError(f"summary.json lacks {', '.join(missing)}")
    return summary


def _mean_rmse(values: Any) -> float | None:
    finite = [float(v) for v in values or () if v is not None and math.isfinite(float(v))]
    return sum(finite) / len(finite) if finite else None


def _opt(kind: type, value: Any) -> Any:
    return None if value is None else kind(value)


def run_mission(spec: MissionSpec, stop: threading.Event | None = None) -> ResultRow:
    """Run one mission to its end, failure or timeout; the worker function of the executor.

    The mission runs in its own process group with its output in ``<out_dir>/mission.log``; whatever
    happens, that group is killed before this returns, so a crashed or hung mission leaves nothing behind.
    A previous attempt's folder is removed first.

    Parameters
    ----------
    spec : MissionSpec
        The mission.
    stop : threading.Event, optional
        Set by the campaign to stop: the mission is killed and :class:`MissionInterrupted` raised.

    Returns
    -------
    ResultRow
        The run's row (``ok``, ``failed`` or ``timeout``).

    Raises
    ------
    MissionInterrupted
        When ``stop`` was set before the mission ended.
    """
    c = spec.config
    row = ResultRow(spec.run_id, c.scenario, c.uavs, c.strategy, c.reward, c.target, spec.seed, status="failed")
    out = Path(spec.out_dir)
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    log_path = out / "mission.log"
    start = time.monotonic()
    try:
        with log_path.open("w") as log, _MissionProcess(spec.argv(), log) as mission:
            code = mission.wait(spec.timeout_s, stop)
    except OSError as err:
        row.reason = f"cannot start the mission: {err}"
        return row
    finally:
        row.wall_time_s = round(time.monotonic() - start, 3)
    if code is None:
        row.status, row.reason = "timeout", f"no end after {spec.timeout_s:g} s; process group killed"
        return row
    if code not in (0, 1, _INVALID_EXIT):
        row.reason = _exit_reason(code, log_path)
        return row
    try:
        s = _read_summary(out / "summary.json")
        if code == 1 and s.get("valid", True):  # a companion ended without a report in a valid mission
            row.reason = _exit_reason(code, log_path)
            return row
        row.found = bool(s["found"])
        row.found_by = _opt(int, s["found_by"])
        row.time_to_find_s = _opt(float, s["time_to_find_s"])
        row.target_error_m = _opt(float, s["target_error_m"])
        row.coverage_fraction = _opt(float, s["coverage_fraction"])
        row.collisions = _opt(int, s["collisions"])
        row.messages_sent = _opt(int, s["messages_sent"])
        row.messages_lost = _opt(int, s["messages_lost"])
        row.localisation_rmse_m = _mean_rmse(s["localisation_rmse_m"])
        if isinstance(details := s.get("collision_details"), list):
            row.uavs_lost = len({int(d["uav"]) for d in details})
    except (ValueError, TypeError) as err:
        row.found = row.found_by = row.time_to_find_s = None
        row.reason = _exit_reason(code, log_path) if code else str(err)
        return row
    if s.get("valid", True):  # a summary of an older version, without the key, was valid by its rules
        row.status = "ok"
    else:
        row.status, row.reason = "invalid", "; ".join(map(str, s.get("invalid_reasons") or ["invalid"]))
    return row


class ResultsFile:
    """``results.csv``: read the rows recorded so far, append rows one at a time (flushed).

    A last line cut short by a crash of the campaign itself is dropped (and cut from the file) before
    anything is appended, so a resumed campaign redoes that run.

    A results.csv of an older version, whose columns are a prefix of today's (columns are only ever added
    at the end, e.g. ``uavs_lost``), is upgraded in place when opened: rewritten with today's header and
    the missing columns empty, so its runs are kept (read as unknown there, not redone) and new rows line
    up with the header. Any other set of columns is refused with :class:`CampaignError` by :meth:`rows`.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self._lock = threading.Lock()
        self._repair()

    def _repair(self) -> None:
        if not self.path.exists():
            return
        data = self.path.read_bytes()
        if data and not data.endswith(b"\n"):
            with self.path.open("r+b") as f:
                f.truncate(data.rfind(b"\n") + 1)
        self._upgrade()

    def _upgrade(self) -> None:
        """Rewrite an older version's file (its columns a proper prefix of today's) with today's columns."""
        with self.path.open(newline="") as f:
            reader = csv.DictReader(f)
            old = reader.fieldnames
            if not old or len(old) >= len(_COLUMNS) or list(old) != _COLUMNS[:len(old)]:
                return  # today's file, empty, or not a results.csv at all (rows() refuses the last)
            records = list(reader)
        tmp = self.path.with_name(self.path.name + ".upgrade")
        with tmp.open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=_COLUMNS, restval="")
            writer.writeheader()
            writer.writerows(records)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.path)

    def rows(self) -> dict[str, ResultRow]:
        """The recorded rows by run id; for a run recorded twice (``--retry-failed``), the later row.

        Raises
        ------
        CampaignError
            When the file is not a results.csv of this version.
        """
        if not self.path.exists() or self.path.stat().st_size == 0:
            return {}
        with self.path.open(newline="") as f:
            reader = csv.DictReader(f)
            if reader.fieldnames != _COLUMNS:
                raise CampaignError(f"{self.path}: its columns are not those of a campaign's results.csv")
            try:
                return {row.run_id: row for row in map(ResultRow.from_csv, reader)}
            except ValueError as err:
                raise CampaignError(f"{self.path}: {err}") from err

    def append(self, row: ResultRow) -> None:
        """Append one row and flush it to disk."""
        with self._lock:
            new = not self.path.exists() or self.path.stat().st_size == 0
            with self.path.open("a", newline="") as f:
                writer = csv.DictWriter(f, fieldnames=_COLUMNS)
                if new:
                    writer.writeheader()
                writer.writerow(row.to_csv())
                f.flush()
                os.fsync(f.fileno())


@dataclass(frozen=True)
class SummaryRow:
    """Per configuration: runs, failures, success rate and the time to find among the runs that found.

    ``success_rate`` is ``found / completed``: a run that failed or timed out is a fault of the software,
    not a failed search, and is counted in ``failed`` instead; an ``invalid`` run is not a measurement and is
    counted in ``invalid``, in neither the rate nor the times nor the safety figures. Quartiles are numpy's
    linear interpolation; they are None when no run found the target. Safety, over the completed runs:
    ``collided`` missions had a collision; ``uavs_lost`` UAVs of ``uav_flights`` (team size x completed runs
    that know their ``uavs_lost``; runs of an older results.csv do not) had one.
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

    @property
    def iqr_s(self) -> float | None:
        """Interquartile range of the time to find, s."""
        return None if self.q1_s is None or self.q3_s is None else self.q3_s - self.q1_s


def summarise(rows: Iterable[ResultRow]) -> list[SummaryRow]:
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
        invalid = sum(1 for r in runs if r.status == "invalid")
        out.append(SummaryRow(config, len(runs), len(runs) - len(completed) - invalid, found,
                              found / len(completed) if completed else None, median, q1, q3,
                              collided=sum(1 for r in completed if r.collisions),
                              uavs_lost=sum(r.uavs_lost or 0 for r in known),
                              uav_flights=sum(r.uavs for r in known), invalid=invalid))
    return out


def _fmt(value: float | None, spec: str = ".1f") -> str:
    return "-" if value is None else format(value, spec)


def format_summary(summary: Sequence[SummaryRow]) -> str:
    """The summary as a Markdown table (also readable in a terminal).

    Parameters
    ----------
    summary : sequence of SummaryRow
        From :func:`summarise`.

    Returns
    -------
    str
        The table, one line per configuration.
    """
    head = ["scenario", "UAVs", "strategy", "reward", "target", "runs", "failed", "invalid", "found", "success",
            "median time to find (s)", "IQR (s)", "Q1-Q3 (s)", "with a collision", "UAVs lost"]
    lines = [head]
    for s in summary:
        c = s.config
        rate = "-" if s.success_rate is None else f"{100 * s.success_rate:.1f} %"
        quartiles = "-" if s.q1_s is None else f"{s.q1_s:.1f}-{s.q3_s:.1f}"
        lines.append([c.scenario, str(c.uavs), c.strategy, c.reward, c.target, str(s.runs), str(s.failed),
                      str(s.invalid), str(s.found), rate, _fmt(s.median_s), _fmt(s.iqr_s), quartiles, str(s.collided),
                      f"{s.uavs_lost} / {s.uav_flights}"])
    widths = [max(len(line[i]) for line in lines) for i in range(len(head))]
    rows = ["| " + " | ".join(cell.ljust(w) for cell, w in zip(line, widths, strict=True)) + " |" for line in lines]
    rows.insert(1, "|" + "|".join("-" * (w + 2) for w in widths) + "|")
    return "\n".join(rows)


def write_summary(summary: Sequence[SummaryRow], out: Path) -> tuple[Path, Path]:
    """Write ``out/summary.csv`` and ``out/summary.md``.

    Parameters
    ----------
    summary : sequence of SummaryRow
        From :func:`summarise`.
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
               "missions_with_collision", "uavs_lost", "uav_flights"]
    with csv_path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(columns)
        for s in summary:
            values = [s.success_rate, s.median_s, s.q1_s, s.q3_s, s.iqr_s]
            writer.writerow([*asdict(s.config).values(), s.runs, s.failed, s.invalid, s.found,
                             *("" if v is None else f"{v:.6g}" for v in values), s.collided, s.uavs_lost,
                             s.uav_flights])
    md_path.write_text("# Campaign summary\n\nSuccess rate: runs that found the target among the runs that "
                       "completed (`failed` counts crashed and timed-out missions, `invalid` the missions that ran "
                       "but are not valid measurements, counted nowhere else). Time to find: among the "
                       "runs that found the target. With a collision: completed missions in which something was "
                       "touched; UAVs lost: UAVs with a collision / UAV flights (team size x completed runs)."
                       "\n\n" + format_summary(summary) + "\n")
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
        strategies = sorted({c.strategy for c in configs}, key=_strategy_rank)
        boxes = tuple(Box.from_rows(f"reward option {reward}", strategy,
                                    (r for r in panel if r.reward == reward and r.strategy == strategy))
                      for reward in rewards for strategy in strategies)
        path = out / f"boxplot_{scenario}-{target}-u{uavs}.png"
        written.append(draw_panels([Panel(f"{scenario}, target {target}, {uavs} UAVs", boxes)], path, t_max_s,
                                   STRATEGY_COLOURS))
    return written


class _Progress:
    """A progress bar on a stream: redrawn in place on a terminal, one line per finished run otherwise."""

    def __init__(self, total: int, done: int, stream: IO[str]) -> None:
        self.total, self.done, self.stream = total, done, stream
        self.tty = stream.isatty()
        self.found = 0
        self.faults = {"failed": 0, "timeout": 0, "invalid": 0}
        self.start, self.started = time.monotonic(), done

    def update(self, row: ResultRow) -> None:
        self.done += 1
        self.found += bool(row.found) and row.status == "ok"
        if row.status in self.faults:
            self.faults[row.status] += 1
            self._write(f"{row.run_id}: {row.status}: {row.reason}\n")
        self.draw()

    def draw(self) -> None:
        n = 24
        filled = n * self.done // max(1, self.total)
        elapsed = time.monotonic() - self.start
        finished = self.done - self.started
        eta = _clock(elapsed / finished * (self.total - self.done)) if finished else "--:--"
        f = self.faults
        line = (f"campaign [{'#' * filled}{'.' * (n - filled)}] {self.done}/{self.total}  found {self.found}  "
                f"failed {f['failed']}  timeout {f['timeout']}  invalid {f['invalid']}  elapsed {_clock(elapsed)}  "
                f"eta {eta}")
        self._write(line if self.tty else line + "\n")

    def _write(self, text: str) -> None:
        self.stream.write(("\r\033[K" + text) if self.tty else text)
        self.stream.flush()

    def close(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()


def _clock(seconds: float) -> str:
    minutes, s = divmod(int(seconds), 60)
    h, m = divmod(minutes, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m:02d}:{s:02d}"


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
        Mission command before its options (see :attr:`MissionSpec.command`).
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


@dataclass
class CampaignResult:
    """What a campaign left: every recorded row, those recorded this time, the summary and the files."""

    rows: list[ResultRow]
    new: list[ResultRow]
    summary: list[SummaryRow]
    skipped: int
    interrupted: bool
    files: list[Path] = field(default_factory=list)

    @property
    def ran(self) -> int:
        """Runs recorded by this invocation."""
        return len(self.new)


def _check_resume(config: CampaignConfig) -> None:
    path = config.out / "campaign.json"
    options = config.mission_options()
    if path.exists():
        try:
            recorded = json.loads(path.read_text())
        except (OSError, ValueError) as err:  # ValueError: not JSON, or not UTF-8
            raise CampaignError(f"{path}: not a campaign's record ({err}): use another --out") from err
        if not isinstance(recorded, dict):
            raise CampaignError(f"{path}: not a campaign's record (a JSON {type(recorded).__name__}, not an "
                                f"object): use another --out")
        if diff := [k for k in options if recorded.get(k) != options[k]]:
            k = diff[0]
            raise CampaignError(f"{config.out} holds a campaign run with {k} = {recorded.get(k)!r}, not "
                                f"{options[k]!r}: use another --out, or the same mission options")
    else:
        path.write_text(json.dumps(options, indent=2) + "\n")


@contextlib.contextmanager
def _executor(config: CampaignConfig) -> Iterator[tuple[Executor, bool]]:
    """The executor, and whether its workers share this process (and so take the stop event)."""
    if config.dask_address is None:
        with ThreadPoolExecutor(max_workers=config.workers, thread_name_prefix="mission") as pool:
            yield pool, True
        return
    try:
        from distributed import Client
    except ImportError as err:
        raise CampaignError("--dask needs Dask's distributed scheduler: pip install -e '.[dask]'") from err
    try:
        client = Client(config.dask_address, timeout=30)
    except OSError as err:
        raise CampaignError(f"--dask {config.dask_address}: {err}") from err
    with client, client.get_executor(pure=False) as pool:
        yield pool, False


def run_campaign(config: CampaignConfig, progress: IO[str] | None = None) -> CampaignResult:
    """Run every mission of the grid not yet in ``results.csv``, then write the summary and the plots.

    Parameters
    ----------
    config : CampaignConfig
        The campaign.
    progress : IO[str], optional
        Where the progress bar goes; default ``sys.stderr``.

    Returns
    -------
    CampaignResult
        The rows of ``results.csv`` (also those of earlier invocations), the summary and the files.

    Raises
    ------
    CampaignError
        When the campaign cannot start (see :func:`plan`; an ``out`` that is not a folder; a resumed folder
        with other mission options, or whose ``campaign.json`` is not a campaign's record).
    """
    stream = progress if progress is not None else sys.stderr
    if config.workers < 1:
        raise CampaignError(f"--workers {config.workers}: at least one is needed")
    specs = plan(config)
    if config.out.exists() and not config.out.is_dir():
        raise CampaignError(f"--out {config.out}: a file, not a folder")
    try:
        config.out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise CampaignError(f"--out {config.out}: {err.strerror or err}") from err
    _check_resume(config)
    results = ResultsFile(config.out / "results.csv")
    recorded = results.rows()
    todo = [s for s in specs if s.run_id not in recorded
            or (config.retry_failed and recorded[s.run_id].status in ("failed", "timeout"))
            or (config.retry_invalid and recorded[s.run_id].status == "invalid")]
    where = f"Dask at {config.dask_address}" if config.dask_address else f"{config.workers} workers"
    stream.write(f"campaign: {len(specs)} runs, {len(specs) - len(todo)} already in {results.path}, "
                 f"{len(todo)} to run on {where}\n")
    if todo and config.warms_up_once:
        _warm_up(todo[0], config, stream)
    bar = _Progress(len(specs), len(specs) - len(todo), stream)
    bar.draw()
    stop = threading.Event()
    interrupted = False
    new: list[ResultRow] = []
    try:
        with _executor(config) as (pool, local):
            futures: dict[Future[ResultRow], MissionSpec] = {
                pool.submit(run_mission, s, stop) if local else pool.submit(run_mission, s): s for s in todo}
            try:
                for future in as_completed(futures):
                    spec = futures[future]
                    try:
                        row = future.result()
                    except MissionInterrupted:
                        continue
                    except Exception as err:  # a worker lost (Dask) is that run's failure, not the campaign's
                        c = spec.config
                        row = ResultRow(spec.run_id, c.scenario, c.uavs, c.strategy, c.reward, c.target, spec.seed,
                                        "failed", f"worker error: {type(err).__name__}: {err}")
                    results.append(row)
                    new.append(row)
                    bar.update(row)
            except KeyboardInterrupt:  # local missions see `stop` and are killed; Dask's are cancelled
                interrupted = True
                stop.set()
                for future in futures:
                    future.cancel()
                if not local:
                    pool.shutdown(wait=False)
    finally:
        bar.close()
    rows = sorted(results.rows().values(), key=lambda r: (r.configuration.sort_key(), r.run_id))
    summary = summarise(rows)
    files = [*write_summary(summary, config.out),
             *(plot_boxplots(rows, config.out, config.t_max_s) if config.plots else ())]
    return CampaignResult(rows, new, summary, len(specs) - len(todo), interrupted, files)


def _warm_up(spec: MissionSpec, config: CampaignConfig, stream: IO[str]) -> None:
    """Build the compiled code of the missions once (:func:`sitl_harness.run.warm_up`): their code does not
    depend on the configuration, so the first mission's stands for all.

    Raises
    ------
    CampaignError
        When the warm-up fails.
    """
    from sitl_harness import run
    from sitl_harness.server import HarnessConfig

    c = spec.config
    folder = config.out / "warm-up"
    folder.mkdir(exist_ok=True)
    try:
        run.warm_up(HarnessConfig(Path(spec.scenario_path), c.uavs, clock=config.clock),
                    run.MissionSpec(c.strategy, c.reward, t_max_s=config.t_max_s), folder, stream)
    except RuntimeError as err:
        raise CampaignError(str(err)) from err

