"""The companion processes of one mission: what each is told, how each is started, followed and stopped.

:func:`sitl_harness.run.run_mission` starts one ``companion run --config <generated file>`` per UAV, exactly as
on a board: :func:`companion_config` writes each configuration (its own loopback ports for the autopilot, the
camera and the mesh, the scenario, the :class:`MissionSpec`, the seed and a log folder), :func:`warm_up` builds the
compiled code (numba) in a ``companion warm-up`` subprocess before any clock starts, :func:`companion_env` sizes
their thread pools to a share of the cores, and :func:`running_companions` starts them, copies their output to
``DIR/uav<i>.out`` and, as each ends, reads how its mission ended from ``DIR/uav<i>.result.json``
(:func:`result_file`) into a :class:`UavOutcome`. Kept apart from the mission's loop and its judging: this is the
processes' side of the boundary, nothing here knows the harness beyond its configuration.
"""

from __future__ import annotations

import contextlib
import os
import re
import secrets
import signal
import subprocess
import sys
import threading
import time
import tomllib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import IO, Any

from companion.config import dump_config
from companion.outcome import MissionReport, ResultFileError
from sitl_harness.ports import free_tcp_base, free_udp_bases
from sitl_harness.server import HarnessConfig

__all__ = [
    "NO_REPORT",
    "THREAD_ENV",
    "MissionSpec",
    "UavOutcome",
    "check_companion_set",
    "companion_config",
    "companion_env",
    "companion_settings",
    "result_file",
    "running_companions",
    "warm_up",
    "with_free_ports",
]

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
    companion_set : tuple of str
        Other keys of every companion's configuration, ``SECTION.KEY=VALUE`` (:func:`companion_settings`): a
        companion tuned in simulation as it would be on its board, e.g. ``mission.reflex_latency_s=0.5``.
    """

    strategy: str = "informed"
    reward: str = "B"
    policy: str = "abt"
    t_max_s: float = 600.0
    localiser: str = "mcl"
    companion_set: tuple[str, ...] = ()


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


def companion_settings(entries: tuple[str, ...]) -> dict[str, dict[str, Any]]:
    """``SECTION.KEY=VALUE`` entries as ``{section: {key: value}}``; VALUE is a TOML value (``0.5``, ``true``,
    ``[0.3, 0.3, 0.4]``, ``"ekf"``), a bare word a string. Whether the key exists and the value is allowed is
    :func:`companion.config.dump_config`'s check, when the configuration is written.

    Raises
    ------
    ValueError
        For an entry that is not ``SECTION.KEY=VALUE``, naming it.
    """
    out: dict[str, dict[str, Any]] = {}
    for entry in entries:
        name, eq, text = entry.partition("=")
        section, dot, key = name.strip().partition(".")
        if not (eq and dot and section and key and text.strip()):
            raise ValueError(f"--companion-set {entry!r}: not SECTION.KEY=VALUE (e.g. mission.reflex_latency_s=0.5)")
        try:
            value = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            value = text.strip()
        out.setdefault(section, {})[key] = value
    return out


def _companion_sections(cfg: HarnessConfig, spec: MissionSpec, uav: int, out: Path, key_file: Path,
                        mission_id: str = "") -> dict[str, dict[str, Any]]:
    """The keys the harness sets in UAV ``uav``'s configuration, as ``{section: {key: value}}`` of
    :mod:`companion.config`, and the mission's ``companion_set`` (every other key takes the companion's default).

    Raises
    ------
    ValueError
        For a ``companion_set`` key the harness sets itself (its identity, ports, files, clock, the seed and the
        experiment's knobs, which `run`'s own options set).
    """
    sections = _harness_sections(cfg, spec, uav, out, key_file, mission_id)
    for section, table in companion_settings(spec.companion_set).items():
        for key, value in table.items():
            if key in sections.get(section, {}):
                raise ValueError(f"--companion-set {section}.{key}: the harness sets it (ports, files, identity, "
                                 "clock, seed and the experiment's knobs come from `run`'s own options)")
            sections.setdefault(section, {})[key] = value
    return sections


def _harness_sections(cfg: HarnessConfig, spec: MissionSpec, uav: int, out: Path, key_file: Path,
                      mission_id: str) -> dict[str, dict[str, Any]]:
    """The keys the harness itself sets in UAV ``uav``'s configuration."""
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


def companion_config(cfg: HarnessConfig, spec: MissionSpec, uav: int, out: Path, key_file: Path,
                      mission_id: str = "", name: str | None = None) -> Path:
    """Write UAV ``uav``'s configuration to ``out / name`` (default ``uav<uav>.toml``); return its path.

    Written by :func:`companion.config.dump_config`: a key or value the companion's configuration does not know
    raises :class:`~companion.config.ConfigError` here, before any companion starts.
    """
    text = dump_config(_companion_sections(cfg, spec, uav, out, key_file, mission_id))
    path = out / (name or f"uav{uav}.toml")
    path.write_text("# generated by sitl-harness run\n" + text)
    return path


def check_companion_set(cfg: HarnessConfig, spec: MissionSpec) -> None:
    """Check ``spec.companion_set`` as :func:`companion_config` would write it, without writing anything.

    Raises
    ------
    ValueError
        Naming the entry: not ``SECTION.KEY=VALUE``, a key the harness sets, or
        (:class:`~companion.config.ConfigError`) a key or value the companion's configuration refuses.
    """
    ports = replace(cfg, base_port=cfg.base_port or 20000, relay_base_port=cfg.relay_base_port or 22000,
                    mesh_base_port=cfg.mesh_base_port or 23000)  # free ports are picked when the mission starts
    dump_config(_companion_sections(ports, spec, 0, Path("check"), Path("mesh.key")))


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
    config = companion_config(with_free_ports(cfg), spec, 0, out, key_file, "warm-up", name="warm-up.toml")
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
    """``cfg`` with every port that is 0 replaced by a free loopback port run (GCS stays as given); the UDP runs
    found (MAVLink, the mesh relay, the companions' mesh) never overlap each other."""
    n = cfg.n_uavs
    missing = [name for name in ("base_port", "relay_base_port", "mesh_base_port") if not getattr(cfg, name)]
    found = dict(zip(missing, free_udp_bases([n] * len(missing), cfg.host), strict=True))
    return replace(cfg, camera_base_port=cfg.camera_base_port or free_tcp_base(n, cfg.host), **found)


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
def running_companions(configs: list[Path], out: Path, outcomes: list[UavOutcome], echo: bool,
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
