"""``sitl-harness run``: one whole mission: the harness plus one real `companion` process per UAV.

The harness runs in this process (lockstep by default, so the seed fixes the mission); each companion
is started as ``companion run --config <generated file>`` with its own loopback ports (autopilot,
camera, mesh), the scenario, the strategy, the seed and a log folder, exactly as on a board
(:mod:`sitl_harness.companions`). Every mesh datagram goes through the harness's network emulator, which hands
a copy to the :class:`~sitl_harness.summary.Referee`: it holds the team key and judges the mission as the team
sees it (success: a companion reports the target over the mesh within
:data:`~sitl_harness.summary.SUCCESS_RADIUS_M` of the truth before t_max).

Before any clock starts, :func:`~sitl_harness.companions.warm_up` builds the compiled code (numba) in a
``companion warm-up`` subprocess, so no companion compiles its planner for a minute while the others fly, and the
harness builds its own kernels.

Each companion writes how its mission ended to ``DIR/uav<i>.result.json`` (its ``log.result_file``, a
:class:`companion.outcome.MissionReport`), read into the summary's ``uavs`` entries once its process has ended; one
that ends without it (killed, interrupted, dead on an error) is :data:`~sitl_harness.companions.NO_REPORT`. When
every companion has exited (or the simulated time has run out), the harness stops, and the
summary (:func:`~sitl_harness.summary.summarise`) is printed and written to ``DIR/summary.json`` beside the truth
MCAP and every companion's flight log, with every collision explained from those logs
(:func:`sitl_harness.report.collision_details`) and the mission's validity
(:func:`~sitl_harness.summary.invalid_reasons`); then ``DIR/trajectories.png`` is drawn
(:func:`sitl_harness.report.plot_trajectories`), whose failure is reported and never fails the mission.

This module is the mission's loop alone: the team key, the harness, the live view, the signals and the files it
writes at the end; the companion processes (:mod:`sitl_harness.companions`) and the judging
(:mod:`sitl_harness.summary`) are modules of their own.
"""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import signal
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

from companion.mesh_link import mission_tag
from companion.world import ExplorationGrid
from sitl_harness.companions import (
    MissionSpec,
    UavOutcome,
    companion_config,
    running_companions,
    warm_up,
    with_free_ports,
)
from sitl_harness.live import LiveMission
from sitl_harness.live_sinks import LiveOptions
from sitl_harness.report import MissionLogs, plot_trajectories
from sitl_harness.server import Harness, HarnessConfig
from sitl_harness.summary import Referee, summarise

__all__ = ["run_mission"]

#: Simulated time allowed after t_max for the companions to land and report, s.
LANDING_MARGIN_S = 60.0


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
        Build the compiled code first (:func:`~sitl_harness.companions.warm_up`, with its progress line); a
        campaign does it once for all its missions.
    live : LiveOptions, optional
        Serve the live view (:class:`sitl_harness.live.LiveMission`, the companions' flight logs included) and
        print its address.

    Returns
    -------
    dict
        The summary (:func:`~sitl_harness.summary.summarise`), also written to ``out / "summary.json"``.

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
        configs = [companion_config(cfg, spec, i, out, key_file, mission_id) for i in range(cfg.n_uavs)]
        with running_companions(configs, out, outcomes, echo, harness.companion_ended) as followers:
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
