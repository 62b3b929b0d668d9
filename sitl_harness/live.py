"""Watch the team fly: a Foxglove WebSocket server streaming a mission live, or replaying its logs.

``sitl-harness run ... --live [PORT]`` (and ``serve --live``) start a :class:`LiveMission` beside the harness;
``sitl-harness replay DIR`` streams a finished run's MCAP files through the same
:class:`~sitl_harness.live_view.LiveView` (:func:`sitl_harness.replay.replay`). Open ``ws://127.0.0.1:8765`` in
Foxglove (Open connection -> Foxglove WebSocket) with the layout ``docs/foxglove_layout.json``. The server speaks
Foxglove's WebSocket protocol (subprotocol ``foxglove.sdk.v1``, the current name of ``foxglove.websocket.v1``),
protobuf for Foxglove's schemas and JSON for the project's, on simulated time (the ``time`` capability: each scene
update broadcasts the clock).

Where the data comes from (one connection for the whole team)
--------------------------------------------------------------
* The harness (this process), at once: the map, the tags, every UAV's true pose (``/truth/uav{i}/pose``, as in
  the truth log), collisions and other events (``/events``), and each mesh datagram the relay delivers.
* Each companion's flight log, read as it is written (:class:`~sitl_harness.mcap_tail.McapTail`, complete records
  only): its estimate and covariance (``/uav{i}/pose``, ``/uav{i}/odometry``, ``/uav{i}/ekf``), the ranger beams
  (``/uav{i}/ranger/*`` in ``uav{i}/base_link``, placed by ``/tf`` at the estimate), the explored grid,
  detections, actions (the reflex), mesh counters, log lines and camera frames, forwarded unchanged. The
  companions are not touched and know nothing of the view; the price is latency: a companion flushes its log
  every ``log.flush_s`` of wall time (1 s) and the view reads every :data:`TAIL_PERIOD_S`, so its data arrives
  up to about 1.25 s of wall time late (in lockstep, that wall time times the mission's speed in simulated
  seconds). The scene draws an estimate at its own time: its error line joins the truth of that instant.
* Drawn here (:mod:`sitl_harness.scene`): ``/live/team`` (bodies, estimates with their 2-sigma ellipses,
  camera footprints, reflex, collisions), ``/live/mesh`` (fading delivery lines), ``/live/explored`` (the team's
  explored cells in their first explorer's colour), ``/targets`` and ``/live/uav{i}/error`` (JSON: the
  estimate's error against the truth and its sigmas, for the plots).

A replay reads the same topics from the files (the truth log has the poses, events and ``/mesh/deliveries``)
and draws the same scene, so a live view, a replay, and ``DIR/*.mcap`` opened in Foxglove show one picture
(opened as files, the ``/live/*`` topics, drawn here, are absent).

Cost
----
Nothing is read, built or encoded while no client subscribes (:attr:`~sitl_harness.live_sinks.LiveServer.watched`);
a message is built only for a channel someone subscribed to. With a client, the work runs in the harness loop after
the step ACKs went out: truth at :data:`POSE_HZ`, the scene at :data:`~sitl_harness.live_view.SCENE_HZ` (simulated
time), and the logs every :data:`TAIL_PERIOD_S` of wall time, in lockstep only while the harness waits for the
companions' next step (the heaviest part, off the path of the simulation).

Parts
-----
This module is the live mission alone: :class:`LiveMission`, the harness's observer, which samples the truth,
follows the flight logs and paces the scene. The rest is shared with the replay and lives apart: reading a
growing MCAP file (:mod:`sitl_harness.mcap_tail`), the WebSocket server and the scene file
(:mod:`sitl_harness.live_sinks`), the view itself (:mod:`sitl_harness.live_view`) and the replay
(:mod:`sitl_harness.replay`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType

import foxglove
from foxglove.channels import PoseInFrameChannel, SceneUpdateChannel

from companion.flightlog import log_time_ns
from sitl_harness.live_sinks import LiveOptions, LiveServer
from sitl_harness.live_view import SCENE_HZ, LiveView
from sitl_harness.mcap_tail import McapTail
from sitl_harness.netem import Delivery
from sitl_harness.report import is_collision
from sitl_harness.scene import TruePose, map_update
from sitl_harness.server import Harness
from sitl_harness.truthlog import EVENT_SCHEMA, pose_message

__all__ = ["POSE_HZ", "TAIL_PERIOD_S", "LiveMission"]

#: True poses streamed per second of simulated time (at most; lockstep samples after each batch of ticks).
POSE_HZ = 30.0
#: The companions' flight logs are read this often, wall s.
TAIL_PERIOD_S = 0.25
#: A client connecting late is sent the logs' messages of only the last this many simulated seconds (the scene
#: still learns from all of them).
BACKLOG_S = 2.0


class LiveMission:
    """The live view of a running harness: its observer (:meth:`Harness.set_observer`) and a context manager.

    Parameters
    ----------
    harness : Harness
    options : LiveOptions
    log_dirs : sequence of Path
        Folders whose flight logs (``*.mcap`` written after the view started) are read and forwarded, e.g.
        ``DIR/uav{i}`` of ``run``; empty: the harness's data only.

    Raises
    ------
    OSError
        When the port cannot be bound (the harness is left without an observer).
    """

    def __init__(self, harness: Harness, options: LiveOptions, log_dirs: Sequence[Path] = ()) -> None:
        self.harness = harness
        self.server = LiveServer(options, name=f"uav-search {harness.scenario.name}")
        try:
            self.view = LiveView(self.server, harness.scenario, harness.config.n_uavs,
                                 harness.config.camera.intrinsics)
            ctx = self.server.context
            self.view.latch("/map", SceneUpdateChannel("/map", context=ctx),
                            lambda: map_update(harness.scenario.boxes))
            self._poses = [PoseInFrameChannel(f"/truth/uav{i}/pose", context=ctx)
                           for i in range(harness.config.n_uavs)]
            self._events = foxglove.Channel("/events", schema=EVENT_SCHEMA, context=ctx)
        except Exception:
            self.server.close()
            raise
        self._log_dirs = list(log_dirs)
        self._tails: list[McapTail] = []
        self._since_wall = time.time() - 1.0
        self._next_pose_s = self._next_scene_s = -math.inf
        self._next_tail_wall = 0.0
        harness.set_observer(self)

    def tick(self, harness: Harness) -> None:
        """Stream what is due (nothing while no client subscribes)."""
        if not self.server.watched:
            return
        sim = harness.sim
        t_s = sim.t_s
        if t_s >= self._next_pose_s:
            self._next_pose_s = t_s + 1.0 / POSE_HZ
            for v in sim.vehicles:
                pos, yaw = sim.truth_enu(v.index)
                roll, pitch = v.state.euler_rad[0], v.state.euler_rad[1]
                self.view.scene.truth(v.index, TruePose(t_s, *pos, yaw, roll, pitch))
                channel = self._poses[v.index]
                if channel.has_sinks():
                    channel.log(pose_message(t_s, pos, yaw, roll, -pitch), log_time=log_time_ns(t_s))
        wall = time.monotonic()
        if wall >= self._next_tail_wall and not (harness.lockstep is not None
                                                 and sim.ticks < harness.lockstep.limit() < math.inf):
            self._next_tail_wall = wall + TAIL_PERIOD_S  # lockstep: read while the companions compute their step
            self._read_logs(t_s)
        if t_s >= self._next_scene_s:
            self._next_scene_s = t_s + 1.0 / SCENE_HZ
            self.view.publish(t_s)

    def _read_logs(self, t_s: float) -> None:
        for folder in list(self._log_dirs):  # a companion writes one flight log per mission
            for path in folder.glob("*.mcap"):
                try:
                    if path.stat().st_mtime < self._since_wall:
                        continue  # an earlier mission's
                except OSError:
                    continue
                try:
                    self._tails.append(McapTail(path))
                except OSError:
                    continue
                self._log_dirs.remove(folder)
                break
        backlog_ns = log_time_ns(t_s - BACKLOG_S)
        for tail in self._tails:
            for rec in tail.poll():
                self.view.ingest(rec, forward=rec.log_time_ns >= backlog_ns)

    def event(self, uav: int, t_s: float, text: str) -> None:
        """A harness event: a collision is kept for the scene (where the UAV was); streamed on ``/events``."""
        if is_collision({"event": text}):
            (x, y, z), yaw = self.harness.sim.truth_enu(uav)
            self.view.scene.collision(uav, t_s, text, TruePose(t_s, x, y, z, yaw))
        if self._events.has_sinks():
            self._events.log({"t_s": t_s, "uav": uav, "event": text}, log_time=log_time_ns(t_s))

    def delivered(self, delivery: Delivery) -> None:
        """A mesh delivery: a line of the scene (only while watched)."""
        if self.server.watched:
            self.view.scene.delivery(delivery.t_s, delivery.sender, delivery.receiver)

    def close(self) -> None:
        """Detach from the harness, close the logs and stop the server."""
        self.harness.set_observer(None)
        for tail in self._tails:
            tail.close()
        self.server.close()

    def __enter__(self) -> LiveMission:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
