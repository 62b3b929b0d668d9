"""Running a campaign's missions: each as its own process, from the workers of an executor.

Every run of the grid is one mission, run as its own ``sitl-harness run`` process (which picks free loopback
ports of its own, so several run on one machine at once) from a worker of a
:class:`concurrent.futures.Executor`: a thread pool on this machine, or a Dask cluster's executor with
``--dask ADDRESS``.

Why threads and not a process pool: the work is already a subprocess in a process group of its own, so a
worker only waits on it, and a crash or hang cannot reach past that group. Threads in this process can be
told to stop (Ctrl-C, SIGTERM) and then kill their missions' groups, which a process pool's workers cannot
be told cleanly; and nothing is pickled or re-imported. The worker function :func:`execute_run` and its
:class:`~sitl_harness.campaign.grid.CampaignRun` stay picklable (module-level, with absolute paths) for Dask:
there every worker needs the project installed and the scenario files and ``--out`` at the same paths (one
machine, or a shared file system), and missions still running on the cluster when the campaign is interrupted
run on to their end or timeout, unrecorded, so a resumed campaign does them again.

A mission that exits non-zero, ends without a readable ``summary.json``, or outlives its timeout (its
whole process group is then killed) is recorded as ``failed`` or ``timeout`` with its reason; the other
missions go on. A mission whose summary says it is not valid (``valid`` false: a companion dropped from the
lockstep and back, a step past its telemetry wait, code compiled once the clock ran; see
:func:`sitl_harness.summary.invalid_reasons`) is recorded as ``invalid`` with those reasons: not a measurement,
it is counted apart from the failures and never in a success rate or a time.

The compiled code (numba) is built once before the first mission (:func:`sitl_harness.companions.warm_up`, with
its progress line), and the missions skip their own warm-up; on a Dask cluster each mission builds it on its
machine.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from collections.abc import Iterable, Iterator
from concurrent.futures import Executor, Future, ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from sitl_harness.campaign.grid import CampaignConfig, CampaignError, CampaignRun, plan
from sitl_harness.campaign.report import SummaryRow, plot_boxplots, summarise_rows, write_summary
from sitl_harness.campaign.results import (
    MISLOCALISED_M,
    CollisionsFile,
    ResultRow,
    ResultsFile,
    check_resume,
    commits_flown,
)
from sitl_harness.provenance import code_commit

__all__ = ["CampaignResult", "MissionInterrupted", "execute_run", "other_code_warning", "run_campaign"]

_SUMMARY_KEYS = ("found", "found_by", "time_to_find_s", "target_error_m", "coverage_fraction", "collisions",
                 "messages_sent", "messages_lost", "localisation_rmse_m")
_KILL_GRACE_S = 5.0
#: ``sitl-harness run``'s exit status for a mission that ran but is not valid (its summary says why).
_INVALID_EXIT = 3
_POLL_S = 0.2


class MissionInterrupted(Exception):
    """The campaign was stopped while this mission ran; its process group was killed and it is not recorded."""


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


def execute_run(spec: CampaignRun, stop: threading.Event | None = None) -> ResultRow:
    """Run one mission to its end, failure or timeout; the worker function of the executor.

    The mission runs in its own process group with its output in ``<out_dir>/mission.log``; whatever
    happens, that group is killed before this returns, so a crashed or hung mission leaves nothing behind.
    A previous attempt's folder is removed first.

    Parameters
    ----------
    spec : CampaignRun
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
        row.commit = str(s.get("commit") or "")
        if isinstance(errors := s.get("localisation_max_error_m"), list):
            row.uavs_mislocalised = sum(1 for e in errors if e is not None and float(e) > MISLOCALISED_M)
    except (ValueError, TypeError) as err:
        row.found = row.found_by = row.time_to_find_s = None
        row.reason = _exit_reason(code, log_path) if code else str(err)
        return row
    if s.get("valid", True):  # a summary of an older version, without the key, was valid by its rules
        row.status = "ok"
    else:
        row.status, row.reason = "invalid", "; ".join(map(str, s.get("invalid_reasons") or ["invalid"]))
    return row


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
    check_resume(config)
    results = ResultsFile(config.out / "results.csv")
    collisions = CollisionsFile(config.out / "collisions.csv")
    recorded = results.rows()
    todo = [s for s in specs if s.run_id not in recorded
            or (config.retry_failed and recorded[s.run_id].status in ("failed", "timeout"))
            or (config.retry_invalid and recorded[s.run_id].status == "invalid")]
    if config.warms_up_once and (warning := other_code_warning(recorded.values(), code_commit())):
        stream.write(warning)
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
            futures: dict[Future[ResultRow], CampaignRun] = {
                pool.submit(execute_run, s, stop) if local else pool.submit(execute_run, s): s for s in todo}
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
                    if row.status == "ok" and row.collisions:
                        collisions.append(row, _collision_details(Path(spec.out_dir)))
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
    summary = summarise_rows(rows)
    files = [*write_summary(summary, config.out),
             *(plot_boxplots(rows, config.out, config.t_max_s) if config.plots else ())]
    return CampaignResult(rows, new, summary, len(specs) - len(todo), interrupted, files)


def other_code_warning(recorded: Iterable[ResultRow], commit: str) -> str | None:
    """The warning a campaign resumed by other code prints: how many recorded runs (with a summary) another commit,
    or a version that did not record its commit, flew; None when this commit flew them all. The summary and the
    experiment's report then mix the versions (the report names them), so the user may choose another ``--out``."""
    other = Counter({c or "not recorded": n for c, n in commits_flown(recorded).items() if c != commit})
    if not other:
        return None
    flown = ", ".join(f"{c} ({n})" for c, n in other.most_common())
    return (f"campaign: warning: {sum(other.values())} recorded runs were flown by other code ({flown}); this code "
            f"is {commit}: the summary mixes them (use another --out to keep them apart)\n")


def _collision_details(out: Path) -> list[dict[str, Any]]:
    """The ``collision_details`` of a recorded run's summary (none when it cannot be read any more)."""
    try:
        details = _read_summary(out / "summary.json").get("collision_details")
    except ValueError:
        return []
    return [d for d in details if isinstance(d, dict)] if isinstance(details, list) else []


def _warm_up(spec: CampaignRun, config: CampaignConfig, stream: IO[str]) -> None:
    """Build the compiled code of the missions once (:func:`sitl_harness.companions.warm_up`): their code does not
    depend on the configuration, so the first mission's stands for all.

    Raises
    ------
    CampaignError
        When the warm-up fails.
    """
    from sitl_harness.companions import MissionSpec, warm_up
    from sitl_harness.server import HarnessConfig

    c = spec.config
    folder = config.out / "warm-up"
    folder.mkdir(exist_ok=True)
    try:
        warm_up(HarnessConfig(Path(spec.scenario_path), c.uavs, clock=config.clock),
                MissionSpec(c.strategy, c.reward, t_max_s=config.t_max_s), folder, stream)
    except RuntimeError as err:
        raise CampaignError(str(err)) from err
