"""``sitl-harness run``: one whole mission: the harness plus one real `companion` process per UAV.

The harness runs in this process (lockstep by default, so the seed fixes the mission); each companion
is started as ``companion run --config <generated file>`` with its own loopback ports (autopilot,
camera, mesh), the scenario, the strategy, the seed and a log folder, exactly as on a board. Every
mesh datagram goes through the harness's network emulator, which hands a copy to the :class:`Referee`:
it holds the team key and judges the mission as the team sees it (success: a companion reports the
target over the mesh within :data:`SUCCESS_RADIUS_M` of the truth before t_max).

Before any clock starts, :func:`warm_up` builds the compiled code (numba) in a ``companion warm-up``
subprocess, so no companion compiles its planner for a minute while the others fly, and the harness builds
its own kernels.

Each companion writes how its mission ended to ``DIR/uav<i>.result.json`` (its ``log.result_file``, a
:class:`companion.outcome.MissionReport`), read into the summary's ``uavs`` entries once its process has ended; one
that ends without it (killed, interrupted, dead on an error) is :data:`NO_REPORT`. When every companion has exited
(or the simulated time has run out), the harness stops, and the
summary (:func:`summarise`) is printed and written to ``DIR/summary.json`` beside the truth MCAP and
every companion's flight log, with every collision explained from those logs
(:func:`sitl_harness.report.collision_details`) and the mission's validity (:func:`invalid_reasons`); then
``DIR/trajectories.png`` is drawn (:func:`sitl_harness.report.plot_trajectories`), whose failure is reported
and never fails the mission.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import secrets
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import IO, Any, NamedTuple

import numpy as np

from companion.config import dump_config
from companion.flightlog import FAULT_AUTOPILOT, FAULT_COMPILED_IN_FLIGHT, FAULT_LOCKSTEP_WAIT
from companion.mesh_link import MeshDecodeError, decode, mission_tag
from companion.outcome import MissionReport, ResultFileError
from companion.world import ExplorationGrid
from sitl_harness.live import LiveMission
from sitl_harness.live_sinks import LiveOptions
from sitl_harness.ports import free_tcp_base, free_udp_base
from sitl_harness.report import FlightTrack, MissionLogs, collision_details, is_collision, plot_trajectories
from sitl_harness.server import Harness, HarnessConfig
from sitl_harness.truthlog import TruthPose

__all__ = ["NO_REPORT", "SUCCESS_RADIUS_M", "MissionSpec", "Referee", "invalid_reasons", "print_summary", "result_file",
           "run_mission", "warm_up"]

#: A reported target position counts as found within this distance of the truth, m (issue 5).
SUCCESS_RADIUS_M = 0.5
#: Simulated time allowed after t_max for the companions to land and report, s.
LANDING_MARGIN_S = 60.0

#: The outcome of a companion that ended without a result file (killed, interrupted, dead on an error) or with a
#: garbled one.
NO_REPORT = "no report"


@dataclass(frozen=True)
class MissionSpec:
    """What the companions are told: the paper's experiment knobs.

    Attributes
    ----------
    strategy : {'independent', 'divided', 'informed'}
    reward : {'A', 'B'}
    policy : {'abt', 'lawnmower'}
    t_max_s : float
        Mission time limit, s of simulated time.
    localiser : {'mcl', 'ekf'}
        The companions' ``localisation.method``.
    """

    strategy: str = "informed"
    reward: str = "B"
    policy: str = "abt"
    t_max_s: float = 600.0
    localiser: str = "mcl"


@dataclass
class UavOutcome:
    """What one companion reported when it ended (its result file), and its exit status.

    Attributes
    ----------
    outcome : str
        A :class:`companion.outcome.Outcome`, or :data:`NO_REPORT`.
    t_s : float or None
        Simulated time at the end of its search, s, to 0.1 s (as its console line gives it).
    cells : int
        Cells it explored.
    """

    uav: int
    outcome: str = NO_REPORT
    t_s: float | None = None
    cells: int = 0
    exit_code: int | None = None

    def read(self, path: Path) -> MissionReport | None:
        """Take the outcome from the companion's result file and return it; without one (or with a garbled one),
        keep :data:`NO_REPORT` and return None."""
        try:
            report = MissionReport.read(path)
        except ResultFileError:
            return None
        r = report.result
        self.outcome, self.t_s, self.cells = str(r.outcome), round(r.t_s, 1), r.explored_cells
        return report


@dataclass
class Referee:
    """Reads every mesh datagram the relay passes (with the team key): the first detection, the coverage.

    Parameters
    ----------
    key : bytes
        The team key.
    grid : ExplorationGrid
        The team's exploration grid (message size check, coverage).
    mission : int
        The mission's identity (:func:`companion.mesh_link.mission_tag` of its ``mesh.mission_id``).
    """

    key: bytes
    grid: ExplorationGrid
    mission: int = 0
    detection: tuple[float, int, float, float] | None = None  # (t_s, detector, x_m, y_m): the first report
    explored: dict[int, frozenset[int]] = field(default_factory=dict)  # latest per sender
    messages: int = 0
    undecodable: int = 0

    def on_datagram(self, sender: int, data: bytes, t_s: float) -> None:
        """One datagram as it entered the relay from UAV ``sender`` at simulated time ``t_s``."""
        try:
            m = decode(data, self.key, grid_cells=self.grid.n_cells, mission=self.mission)
        except MeshDecodeError:
            self.undecodable += 1
            return
        self.messages += 1
        self.explored[m.sender_id] = m.explored | self.explored.get(m.sender_id, frozenset())
        if m.target_detected and self.detection is None and m.detector_id == m.sender_id:
            self.detection = (t_s, m.sender_id, m.target_x_m, m.target_y_m)

    def coverage_fraction(self) -> float:
        """Searchable cells any UAV reported explored, over all searchable cells."""
        team = frozenset().union(*self.explored.values())
        ids = np.fromiter(team, dtype=np.int64, count=len(team))
        return int(self.grid.searchable[ids].sum()) / max(1, self.grid.n_searchable)


def _companion_sections(cfg: HarnessConfig, spec: MissionSpec, uav: int, out: Path, key_file: Path,
                        mission_id: str = "") -> dict[str, dict[str, Any]]:
    """The keys the harness sets in UAV ``uav``'s configuration, as ``{section: {key: value}}`` of
    :mod:`companion.config` (every other key takes the companion's default)."""
    return {
        "uav": {"index": uav},
        "scenario": {"path": Path(cfg.scenario).resolve()},
        "autopilot": {"url": f"udpin://{cfg.host}:{cfg.base_port + uav}", "on_link_loss": "exit"},
        "clock": {"mode": cfg.clock},
        "mission": {"seed": cfg.seed * 100 + uav, "t_max_s": spec.t_max_s},
        "camera": {"source": "sim" if cfg.camera_base_port else "none", "host": cfg.host,
                   "port": cfg.camera_base_port + uav if cfg.camera_base_port else 5600 + uav},
        "planner": {"policy": spec.policy, "strategy": spec.strategy, "reward_option": spec.reward},
        "mesh": {"enabled": True, "team_size": cfg.n_uavs, "host": cfg.host, "port": cfg.mesh_base_port + uav,
                 "peers": [f"{cfg.host}:{cfg.relay_base_port + uav}"], "key_file": key_file.resolve(),
                 "mission_id": mission_id},
        "localisation": {"method": spec.localiser},
        "log": {"dir": out / f"uav{uav}", "result_file": result_file(out, uav)},
    }


def _companion_config(cfg: HarnessConfig, spec: MissionSpec, uav: int, out: Path, key_file: Path,
                      mission_id: str = "", name: str | None = None) -> Path:
    """Write UAV ``uav``'s configuration to ``out / name`` (default ``uav<uav>.toml``); return its path.

    Written by :func:`companion.config.dump_config`: a key or value the companion's configuration does not know
    raises :class:`~companion.config.ConfigError` here, before any companion starts.
    """
    text = dump_config(_companion_sections(cfg, spec, uav, out, key_file, mission_id))
    path = out / (name or f"uav{uav}.toml")
    path.write_text("# generated by sitl-harness run\n" + text)
    return path


def result_file(out: Path, uav: int) -> Path:
    """Where UAV ``uav``'s companion writes how its mission ended (``log.result_file``): ``out / uav<uav>.result.json``
    (:class:`companion.outcome.MissionReport`)."""
    return out / f"uav{uav}.result.json"


def warm_up(cfg: HarnessConfig, spec: MissionSpec, out: Path, stream: IO[str] | None = None) -> float:
    """Build a mission's compiled code (numba) before any clock starts: ``companion warm-up`` in a subprocess.

    A fresh install has an empty numba cache: each companion would compile its planner for a minute or more
    (longer with several at once on a busy machine). Done once here, every companion then loads it from the
    cache in seconds. Its configuration is UAV 0's (``out / "warm-up.toml"``; its ports are not used). Prints a
    progress line on ``stream`` (default stdout).

    Parameters
    ----------
    cfg : HarnessConfig
        The mission's harness configuration (its scenario and team size).
    spec : MissionSpec
        The mission's planner.
    out : Path
        An existing folder for the configuration.
    stream : IO[str], optional
        Where the progress line goes.

    Returns
    -------
    float
        Wall time of the warm-up, s.

    Raises
    ------
    RuntimeError
        When the warm-up fails (with its last line of output).
    """
    stream = stream if stream is not None else sys.stdout
    key_file = out / "mesh.key"
    if not key_file.exists():  # a campaign's warm-up folder: a throwaway key (the companion refuses a mesh without)
        key_file.write_text(secrets.token_bytes(32).hex())
        os.chmod(key_file, 0o600)
    config = _companion_config(with_free_ports(cfg), spec, 0, out, key_file, "warm-up", name="warm-up.toml")
    stream.write("compiling the planner (the first run after an install takes a minute or more)... ")
    stream.flush()
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "companion.cli", "warm-up", "--config", str(config)],
                          stdin=subprocess.DEVNULL, capture_output=True, text=True)
    elapsed_s = time.monotonic() - t0
    lines = [ln for ln in (proc.stdout + proc.stderr).splitlines() if ln.strip()]
    if proc.returncode != 0:
        stream.write("failed\n")
        raise RuntimeError(f"the warm-up failed (exit {proc.returncode}): {lines[-1] if lines else 'no output'}")
    ready = [ln for ln in lines if ln.startswith("warm-up:")]
    built = re.search(r"\((.+)\)\s*$", ready[-1]) if ready else None
    stream.write(f"done in {elapsed_s:.0f} s" + (f" ({built[1]})" if built else "") + "\n")
    stream.flush()
    return elapsed_s


def with_free_ports(cfg: HarnessConfig) -> HarnessConfig:
    """``cfg`` with every port that is 0 replaced by a free loopback port run (GCS stays as given)."""
    n = cfg.n_uavs
    return replace(cfg,
                   base_port=cfg.base_port or free_udp_base(n, cfg.host),
                   camera_base_port=cfg.camera_base_port or free_tcp_base(n, cfg.host),
                   relay_base_port=cfg.relay_base_port or free_udp_base(n, cfg.host),
                   mesh_base_port=cfg.mesh_base_port or free_udp_base(n, cfg.host))


#: Thread-pool sizes a companion's numba kernels and OpenCV take from the environment (the ones not set already).
THREAD_ENV = ("NUMBA_NUM_THREADS", "OPENCV_FOR_THREADS_NUM")


def companion_env(n_companions: int, cores: int | None = None) -> dict[str, str]:
    """The environment of a mission's companions: this one, with numba's and OpenCV's thread pools sized to a fair
    share of the machine's cores (``cores // n_companions``, at least 1) unless the variables are set already.

    Several companions compute at once (in lockstep all of them, between two harness steps): a pool as large as the
    machine in each of them only adds threads fighting for the same cores (measured on a busy 2-core machine: a
    batch of 20,000 rays costs 27-29 ms of CPU on 2 threads, 17-19 ms on 1). The results do not depend on it: the
    parallel kernels write disjoint outputs, OpenCV's parallel loops likewise (a 120 s mission's summary is the
    same either way).
    """
    share = max(1, (cores or os.cpu_count() or 1) // max(1, n_companions))
    env = dict(os.environ)
    for name in THREAD_ENV:
        env.setdefault(name, str(share))
    return env


@contextlib.contextmanager
def _companions(configs: list[Path], out: Path, outcomes: list[UavOutcome], echo: bool,
                on_exit: Callable[[int], None]) -> Iterator[list[threading.Thread]]:
    """Start one `companion run` per config; yield the threads that follow their output; never leave one behind.

    Companion ``i``'s output goes to ``out / uav<i>.out``; when its process has ended, its outcome is read from its
    result file (:func:`result_file`) into ``outcomes[i]`` and ``on_exit(i)`` is called (from its follower thread).
    """
    procs: list[subprocess.Popen[str]] = []

    def follow(i: int) -> None:
        p = procs[i]
        assert p.stdout is not None
        with (out / f"uav{i}.out").open("w") as log:
            for line in p.stdout:
                log.write(line)
        outcomes[i].exit_code = p.wait()
        report = outcomes[i].read(result_file(out, i))
        if echo and report is not None:
            print(report.line(), flush=True)  # the companion's own last line
        on_exit(i)

    env = companion_env(len(configs))
    threads: list[threading.Thread] = []
    try:
        for i, cfg in enumerate(configs):
            result_file(out, i).unlink(missing_ok=True)  # an earlier mission's in the same folder is not this one's
            procs.append(subprocess.Popen([sys.executable, "-m", "companion.cli", "run", "--config", str(cfg)],
                                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env))
        threads = [threading.Thread(target=follow, args=(i,), daemon=True) for i in range(len(procs))]
        for t in threads:
            t.start()
        yield threads
    finally:
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        deadline = time.monotonic() + 10.0
        for p in procs:
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        for t in threads:  # each reads its result file once its companion has gone: before the summary does
            t.join(timeout=5.0)


@contextlib.contextmanager
def _stop_on_signals(harness: Harness) -> Iterator[None]:
    """Ctrl-C (SIGINT) or SIGTERM stop the harness, and the mission winds down cleanly (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {sig: signal.signal(sig, lambda *_: harness.stop()) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def run_mission(cfg: HarnessConfig, spec: MissionSpec, out: Path, echo: bool = True,
                warm: bool = True, live: LiveOptions | None = None) -> dict[str, Any]:
    """Fly one mission with ``cfg.n_uavs`` companion processes; write and return the summary.

    Parameters
    ----------
    cfg : HarnessConfig
        Its ``target`` names the one tag on the floor; ports that are 0 are chosen free.
    spec : MissionSpec
    out : Path
        Folder for summary.json, the truth MCAP, the companions' configs, outputs and flight logs.
    echo : bool
        Print the companions' result lines as they come.
    warm : bool
        Build the compiled code first (:func:`warm_up`, with its progress line); a campaign does it once for all
        its missions.
    live : LiveOptions, optional
        Serve the live view (:class:`sitl_harness.live.LiveMission`, the companions' flight logs included) and
        print its address.

    Returns
    -------
    dict
        The summary (:func:`summarise`), also written to ``out / "summary.json"``.

    Raises
    ------
    RuntimeError
        When the warm-up fails.
    """
    if cfg.target is None:
        raise ValueError("a mission needs a target (e.g. 'P1')")
    wall0 = time.monotonic()
    out.mkdir(parents=True, exist_ok=True)
    key_file = out / "mesh.key"
    key = secrets.token_bytes(32)  # a fresh team key per mission; the seed does not need to fix it
    key_file.write_text(key.hex())
    os.chmod(key_file, 0o600)
    mission_id = secrets.token_hex(8)  # and a fresh mission identity (a board's key persists; see docs/DEPLOY.md)
    if warm:  # before the mission's free ports are picked, which are bound at once
        warm_up(cfg, spec, out)
    cfg = with_free_ports(replace(cfg, log_dir=out))
    outcomes = [UavOutcome(i) for i in range(cfg.n_uavs)]
    with Harness(cfg) as harness, _live_view(harness, live, out) as view:
        if view is not None:
            print(f"live view: {view.server.url} (Foxglove WebSocket; layout docs/foxglove_layout.json)", flush=True)
        referee = Referee(key, ExplorationGrid(harness.scenario), mission_tag(mission_id))
        harness.set_mesh_tap(referee.on_datagram)
        configs = [_companion_config(cfg, spec, i, out, key_file, mission_id) for i in range(cfg.n_uavs)]
        with _companions(configs, out, outcomes, echo, harness.companion_ended) as followers:
            watcher = threading.Thread(target=lambda: ([f.join() for f in followers], harness.stop()), daemon=True)
            watcher.start()
            with _stop_on_signals(harness):
                harness.run(until_sim_s=spec.t_max_s + LANDING_MARGIN_S)
        truth_log = harness.log.path if harness.log is not None else None
        net = harness.net_stats() or {}
    logs = MissionLogs.read(out, truth_log, cfg.n_uavs)
    summary = summarise(cfg, spec, harness, referee, outcomes, truth_log, net, out, logs)
    summary["wall_time_s"] = round(time.monotonic() - wall0, 2)
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    _write_trajectories(out / "trajectories.png", harness, referee, summary, logs)
    return summary


def _live_view(harness: Harness, live: LiveOptions | None, out: Path) -> contextlib.AbstractContextManager[
        LiveMission | None]:
    """The mission's live view, or nothing."""
    if live is None:
        return contextlib.nullcontext()
    return LiveMission(harness, live, [out / f"uav{i}" for i in range(harness.config.n_uavs)])


def _write_trajectories(path: Path, harness: Harness, referee: Referee, summary: dict[str, Any],
                        logs: MissionLogs) -> None:
    """``DIR/trajectories.png``; a failure is reported on stderr and does not fail the mission."""
    c = summary["config"]
    outcome = (f"found by uav{summary['found_by']} after {summary['time_to_find_s']:.1f} s" if summary["found"]
               else "not found")
    title = (f"{harness.scenario.name}: target {c['target']} {outcome}; {c['uavs']} UAVs, {c['strategy']}, "
             f"reward {c['reward']}, seed {summary['seed']}; collisions {summary['collisions']}")
    try:
        plot_trajectories(path, harness.scenario, logs.truth, logs.tracks, c["target"], referee.detection,
                          summary["collision_details"], title)
    except Exception as err:  # a figure is a report, never a reason to fail the mission
        print(f"sitl-harness run: {path.name} not written: {type(err).__name__}: {err}", file=sys.stderr)


def summarise(cfg: HarnessConfig, spec: MissionSpec, harness: Harness, referee: Referee, outcomes: list[UavOutcome],
              truth_log: Path | None, net: dict[str, Any], out: Path, logs: MissionLogs | None = None
              ) -> dict[str, Any]:
    """The figures of issue 5's summary.json (see the README for each key).

    ``logs`` are the truth log and the companions' flight logs, read here from ``truth_log`` and
    ``out / "uav<i>"`` when not given; each file is read once for the RMSE, the peak RSS and the collision
    details.
    """
    target = harness.scenario.targets[cfg.target]
    if logs is None:
        logs = MissionLogs.read(out, truth_log, cfg.n_uavs)
    truth, events, tracks = logs.truth, logs.events, logs.tracks
    det = referee.detection
    error = math.dist(det[2:], (target.x_m, target.y_m)) if det else None
    found = det is not None and error is not None and error <= SUCCESS_RADIUS_M and det[0] <= spec.t_max_s
    total = dict(net.get("total", {}))  # sent: datagrams the companions sent; lost: link copies dropped
    figures = [_flight_log_figures(t, truth.get(i, [])) for i, t in enumerate(tracks)]
    reasons = invalid_reasons(harness, tracks)
    return {
        "valid": not reasons,
        "invalid_reasons": reasons,
        "found": bool(found),
        "found_by": det[1] if found else None,
        "time_to_find_s": round(det[0], 2) if found else None,
        "target_error_m": round(error, 3) if error is not None else None,
        "reported_by": det[1] if det else None,
        "coverage_fraction": round(referee.coverage_fraction(), 4),
        "collisions": sum(1 for e in events if is_collision(e)),
        "collision_details": collision_details(events, truth, tracks),
        "messages_sent": int(total.get("received", 0)),
        "messages_lost": int(total.get("dropped_total", 0)),
        "network": total,
        "localisation_rmse_m": [f.rmse_m for f in figures],
        "companion_peak_rss_mb": [f.peak_rss_mb for f in figures],
        "uavs": [asdict(o) for o in outcomes],
        "seed": cfg.seed,
        "config": {"scenario": str(cfg.scenario), "uavs": cfg.n_uavs, "target": cfg.target, "clock": cfg.clock,
                   **asdict(spec), "net": asdict(harness.relay.model.spec) if harness.relay else None},
        "truth_log": str(truth_log) if truth_log else None,
    }


def invalid_reasons(harness: Harness, tracks: Sequence[FlightTrack | None]) -> list[str]:
    """Why a mission is not a valid measurement; empty when it is.

    Valid: every companion stayed in the lockstep from its first commit to its end (a companion dropped and
    back later was away while the clock ran; one dropped while its process still ran, its heartbeats unheard or
    its step overdue, never came back: seen at a load of 17 on 2 cores, every companion "link lost" at t = 1 s),
    no step ran past its telemetry or camera wait (the companion's
    :data:`~companion.flightlog.FAULT_LOCKSTEP_WAIT` faults) and nothing was compiled once the clock ran (the
    companions' :data:`~companion.flightlog.FAULT_COMPILED_IN_FLIGHT` faults, and the harness's own), and, in
    lockstep, no autopilot command failed unexpectedly (:data:`~companion.flightlog.FAULT_AUTOPILOT`: MAVSDK
    retries a command on wall time, so a harness starved of CPU for a few seconds fails it; seen at a load of 16
    on 2 cores: a take-off altitude set five times without an answer, and every UAV "failed" at t = 1 s). Each
    companion's faults of one kind are one reason: the first, with how many there were.

    Parameters
    ----------
    harness : Harness
        The harness after its run (its lockstep's drops and rejoins, its compilations).
    tracks : sequence of FlightTrack or None
        Every companion's flight log (None: none).

    Returns
    -------
    list of str
        E.g. ``uav1 dropped from the lockstep at t=3.2 s (back at t=41.0 s)``.
    """
    reasons = []
    lockstep, dt = harness.lockstep, harness.sim.dt_s
    if lockstep is not None:
        for uav, tick in lockstep.rejoins:
            dropped = max((t for u, t in lockstep.drops if u == uav and t <= tick), default=None)
            when = f"at t={dropped * dt:.1f} s" if dropped is not None else "before its first commit"
            reasons.append(f"uav{uav} dropped from the lockstep {when} (back at t={tick * dt:.1f} s)")
        back = {uav for uav, _ in lockstep.rejoins}
        for uav, t_s, why in harness.lockstep_drops:
            if why != "ended" and uav not in back:
                reasons.append(f"uav{uav} dropped from the lockstep at t={t_s:.1f} s while its process ran ({why})")
    for uav, track in enumerate(tracks):
        kinds = (FAULT_LOCKSTEP_WAIT, FAULT_COMPILED_IN_FLIGHT) + ((FAULT_AUTOPILOT,) if lockstep is not None else ())
        for kind in kinds:
            details = [d for _, k, d in track.faults if k == kind] if track is not None else []
            if details:
                more = f" ({len(details)} such steps)" if kind == FAULT_LOCKSTEP_WAIT else f" ({len(details)} times)"
                what = f"an autopilot command failed: {details[0]}" if kind == FAULT_AUTOPILOT else details[0]
                reasons.append(f"uav{uav}: {what}" + (more if len(details) > 1 else ""))
    for name, t_s, duration_s in harness.compiled_in_flight:
        reasons.append(f"harness: {name} compiled at t={t_s:.1f} s, after the clock started ({duration_s:.1f} s)")
    return reasons


class _LogFigures(NamedTuple):
    rmse_m: float | None  #: horizontal RMSE of the EKF against the truth at the same times
    peak_rss_mb: float | None  #: the companion's peak resident memory, from its planner statistics


def _flight_log_figures(track: FlightTrack | None, truth: list[TruthPose]) -> _LogFigures:
    """A companion's figures from its flight log (already read): EKF RMSE against ``truth``, peak RSS."""
    if track is None:
        return _LogFigures(None, None)
    peak_rss_mb = round(track.peak_rss_bytes / 2**20, 1) if track.peak_rss_bytes is not None else None
    if not len(track.ekf) or len(truth) < 2:
        return _LogFigures(None, peak_rss_mb)
    t, x, y = track.ekf[:, 0], track.ekf[:, 1], track.ekf[:, 2]
    tt = np.asarray([p[0] for p in truth])
    inside = (t >= tt[0]) & (t <= tt[-1]) & np.isfinite(x) & np.isfinite(y)  # null: a non-finite estimate
    if not inside.any():
        return _LogFigures(None, peak_rss_mb)
    ex = x[inside] - np.interp(t[inside], tt, [p[1] for p in truth])
    ey = y[inside] - np.interp(t[inside], tt, [p[2] for p in truth])
    return _LogFigures(round(float(np.sqrt(np.mean(ex * ex + ey * ey))), 3), peak_rss_mb)


def _per_uav(values: list[float | None], fmt: str) -> str:
    """``uav0 <value>, uav1 -, ...`` with ``fmt`` for each value present."""
    return ", ".join(f"uav{i} {fmt.format(v)}" if v is not None else f"uav{i} -" for i, v in enumerate(values))


def _explain(d: dict[str, Any]) -> str:
    """One collision detail in a line: who, when, what, in which phase, what it believed and did."""
    text = f"uav{d['uav']} hit {d['object']} at {d['t_s']:.1f} s in {d['phase']}"
    true, est = d.get("true_pose"), d.get("estimated_pose")
    if true and est and None not in (true["x_m"], true["y_m"], est["x_m"], est["y_m"]):
        off = math.dist((true["x_m"], true["y_m"]), (est["x_m"], est["y_m"]))
        sigma = f", sigma {d['sigma_m']:.2f} m" if d.get("sigma_m") is not None else ""
        text += f", estimate {off:.2f} m off{sigma}"
    if d.get("last_action") is not None:
        text += f", last action {d['last_action']} by the {d['chosen_by']}"
    return text


def print_summary(s: dict[str, Any]) -> None:
    """The outcome, as a person reads it."""
    c = s["config"]
    if s["found"]:
        print(f"outcome: target {c['target']} found by uav{s['found_by']} after {s['time_to_find_s']:.1f} s, "
              f"placed {s['target_error_m']:.2f} m from the truth")
    elif s["reported_by"] is not None:
        print(f"outcome: target {c['target']} not found: uav{s['reported_by']} reported it "
              f"{s['target_error_m']:.2f} m from the truth (> {SUCCESS_RADIUS_M} m)")
    else:
        print(f"outcome: target {c['target']} not found within {c['t_max_s']:g} s")
    print(f"  coverage {100 * s['coverage_fraction']:.1f} %, collisions {s['collisions']}, mesh messages sent "
          f"{s['messages_sent']}, lost {s['messages_lost']}")
    for d in s.get("collision_details", ()):
        print(f"  collision: {_explain(d)}")
    print(f"  localisation RMSE: {_per_uav(s['localisation_rmse_m'], '{:.2f} m')}")
    print(f"  companion peak RSS: {_per_uav(s['companion_peak_rss_mb'], '{:.0f} MB')}")
    for o in s["uavs"]:
        print(f"  uav{o['uav']}: {o['outcome']}, {o['cells']} cells explored, exit {o['exit_code']}")
    if s["valid"]:
        print("  valid: every companion in the lockstep throughout, no step past its wait, nothing compiled in flight")
    else:
        print("  INVALID, not a measurement (a campaign counts it apart):")
        for reason in s["invalid_reasons"]:
            print(f"    {reason}")
    print(f"  wall time {s['wall_time_s']:.1f} s, seed {s['seed']}")
