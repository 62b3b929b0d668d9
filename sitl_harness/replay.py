"""``sitl-harness replay DIR``: a finished run's logs streamed into the live view, or its scene written to a file.

:func:`replay` serves the run's MCAP files (the truth log and the companions' flight logs) to Foxglove through the
same :class:`sitl_harness.live_view.LiveView` as a live mission, at a chosen speed; :func:`render_scene` writes the
view's own topics to ``DIR / SCENE_FILE`` as fast as it goes (``replay DIR --mcap``), so the run's files opened in
Foxglove show what the live view showed. Kept apart from :mod:`sitl_harness.live`, which follows a running harness:
this reads finished files and needs no harness.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable
from pathlib import Path

from companion.flightlog import log_time_ns
from companion.world import Scenario, load_scenario
from sitl_harness.live_sinks import LiveOptions, LiveServer, SceneFile
from sitl_harness.live_view import SCENE_HZ, LiveView
from sitl_harness.mcap_tail import LogRecord, McapTail

__all__ = ["SCENE_FILE", "render_scene", "replay", "run_files"]

#: ``replay DIR --mcap`` writes the view's own topics here, in ``DIR`` (:func:`render_scene`).
SCENE_FILE = "scene.mcap"


def run_files(directory: Path) -> list[Path]:
    """A run's MCAP files: the truth log in ``directory`` and the flight logs one folder down (not the scene)."""
    return [f for f in sorted(directory.glob("*.mcap")) + sorted(directory.glob("*/*.mcap")) if f.name != SCENE_FILE]


def _read_run(directory: Path) -> tuple[Scenario, int, list[LogRecord]]:
    """A run's scenario, team size (from its ``uav0.toml``) and every logged message in log-time order."""
    from companion.config import load_config

    config = load_config(directory / "uav0.toml")
    files = run_files(directory)
    if not files:
        raise FileNotFoundError(f"{directory}: no MCAP file")
    records: list[LogRecord] = []
    for f in files:
        with McapTail(f) as tail:
            records += tail.poll()
    records.sort(key=lambda r: r.log_time_ns)
    return load_scenario(config.scenario.path), config.mesh.team_size, records


def render_scene(directory: Path) -> Path:
    """Write the view's own topics of a finished run to ``directory / SCENE_FILE`` (as fast as it goes).

    Opened with the run's other MCAP files, Foxglove then shows what the live view showed.

    Raises
    ------
    FileNotFoundError
        Without ``uav0.toml`` or any MCAP file in ``directory``.
    """
    from sitl_harness.camera import CameraModel

    scenario, n_uavs, records = _read_run(directory)
    path = directory / SCENE_FILE
    with SceneFile(path) as sink:
        _play(LiveView(sink, scenario, n_uavs, CameraModel().intrinsics), records, speed=math.inf, forward=False)
    return path


def replay(directory: Path, options: LiveOptions, speed: float = 1.0, wait_s: float | None = None,
           on_ready: Callable[[LiveServer], None] | None = None) -> bool:
    """Stream a finished run's logs into the live view at ``speed`` simulated seconds per wall second.

    The scenario and team size come from the run's ``uav0.toml`` (what ``run`` wrote for UAV 0), the camera is
    the harness's default (its footprint). Playing starts when a client subscribes and ends with the last message.

    Parameters
    ----------
    directory : Path
        A ``run`` folder (``--out``).
    options : LiveOptions
    speed : float
    wait_s : float, optional
        Give up when no client subscribed this long (None: wait forever).
    on_ready : callable, optional
        Called with the server once it listens (e.g. to print its address).

    Returns
    -------
    bool
        Whether it played (False: nobody came within ``wait_s``).

    Raises
    ------
    FileNotFoundError
        Without ``uav0.toml`` or any MCAP file in ``directory``.
    """
    from sitl_harness.camera import CameraModel

    scenario, n_uavs, records = _read_run(directory)
    with LiveServer(options, name=f"uav-search replay {directory.name}") as server:
        view = LiveView(server, scenario, n_uavs, CameraModel().intrinsics)
        if on_ready is not None:
            on_ready(server)
        if not server.wait_watched(wait_s):
            return False
        _play(view, records, speed)
    return True


def _play(view: LiveView, records: Iterable[LogRecord], speed: float, forward: bool = True) -> None:
    """Feed ``records`` (in log-time order) to ``view`` (forwarding them: ``forward``), publishing the scene every
    1 / SCENE_HZ simulated s, at ``speed`` simulated s per wall s (``math.inf``: at once)."""
    it = iter(records)
    pending = next(it, None)
    if pending is None:
        return
    t0 = t_s = pending.log_time_ns * 1e-9
    wall0 = time.monotonic()
    while pending is not None:
        t_s += 1.0 / SCENE_HZ
        limit = log_time_ns(t_s)
        while pending is not None and pending.log_time_ns <= limit:
            view.ingest(pending, forward)
            pending = next(it, None)
        view.publish(t_s)
        delay = wall0 + (t_s - t0) / speed - time.monotonic()
        if delay > 0:
            time.sleep(delay)
