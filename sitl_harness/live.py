"""Watch the team fly: a Foxglove WebSocket server streaming a mission live, or replaying its logs.

``sitl-harness run ... --live [PORT]`` (and ``serve --live``) start a :class:`LiveMission` beside the harness;
``sitl-harness replay DIR`` streams a finished run's MCAP files through the same :class:`LiveView`
(:func:`replay`). Open ``ws://127.0.0.1:8765`` in Foxglove (Open connection -> Foxglove WebSocket) with the
layout ``docs/foxglove_layout.json``. The server speaks Foxglove's WebSocket protocol (subprotocol
``foxglove.sdk.v1``, the current name of ``foxglove.websocket.v1``), protobuf for Foxglove's schemas and JSON
for the project's, on simulated time (the ``time`` capability: each scene update broadcasts the clock).

Where the data comes from (one connection for the whole team)
--------------------------------------------------------------
* The harness (this process), at once: the map, the tags, every UAV's true pose (``/truth/uav{i}/pose``, as in
  the truth log), collisions and other events (``/events``), and each mesh datagram the relay delivers.
* Each companion's flight log, read as it is written (:class:`McapTail`, complete records only): its estimate
  and covariance (``/uav{i}/pose``, ``/uav{i}/odometry``, ``/uav{i}/ekf``), the ranger beams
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
Nothing is read, built or encoded while no client subscribes (:attr:`LiveServer.watched`); a message is built
only for a channel someone subscribed to. With a client, the work runs in the harness loop after the step
ACKs went out: truth at :data:`POSE_HZ`, the scene at :data:`SCENE_HZ` (simulated time), and the logs every
:data:`TAIL_PERIOD_S` of wall time, in lockstep only while the harness waits for the companions' next step
(the heaviest part, off the path of the simulation).
"""

from __future__ import annotations

import io
import ipaddress
import json
import logging
import math
import re
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, Protocol

import foxglove
import numpy as np
from foxglove.channels import PoseInFrameChannel, SceneUpdateChannel
from foxglove.websocket import Capability, ChannelView, Client
from mcap.exceptions import EndOfFile
from mcap.records import Channel, Footer, Message, Schema
from mcap.stream_reader import StreamReader
from mcap_protobuf.decoder import DecoderFactory

from companion.flightlog import log_time_ns
from companion.vision.geometry import CameraIntrinsics
from companion.world import Scenario, load_scenario
from sitl_harness.netem import Delivery
from sitl_harness.options import LIVE_PORT
from sitl_harness.physics.model import quat_to_euler
from sitl_harness.report import is_collision
from sitl_harness.scene import Estimate, TeamScene, TruePose, map_update, targets_update
from sitl_harness.server import Harness
from sitl_harness.truthlog import EVENT_SCHEMA, pose_message

__all__ = [
    "LIVE_PORT",
    "POSE_HZ",
    "SCENE_FILE",
    "SCENE_HZ",
    "TAIL_PERIOD_S",
    "LiveMission",
    "LiveOptions",
    "LiveServer",
    "LiveView",
    "LogRecord",
    "McapTail",
    "SceneFile",
    "ViewSink",
    "is_loopback",
    "render_scene",
    "replay",
    "run_files",
]

_log = logging.getLogger(__name__)

#: True poses streamed per second of simulated time (at most; lockstep samples after each batch of ticks).
POSE_HZ = 30.0
#: Scene updates (and time broadcasts) per second of simulated time.
SCENE_HZ = 10.0
#: The companions' flight logs are read this often, wall s.
TAIL_PERIOD_S = 0.25
#: A client connecting late is sent the logs' messages of only the last this many simulated seconds (the scene
#: still learns from all of them).
BACKLOG_S = 2.0
#: ``replay DIR --mcap`` writes the view's own topics here, in ``DIR`` (:func:`render_scene`).
SCENE_FILE = "scene.mcap"

_MAGIC_BYTES = 8
_HEADER_BYTES = 9  # opcode u8 + length u64
_ERROR_SCHEMA = {
    "title": "uav_search.EstimateError",
    "description": "A companion's latest estimate against the truth of its instant, and its sigmas",
    "type": "object",
    "properties": {k: {"type": "number"} for k in ("t_s", "error_m", "error_yaw_deg", "sigma_x_m", "sigma_y_m",
                                                   "sigma_yaw_deg")},
}
_UAV_TOPIC = re.compile(r"^/(?:truth/)?uav(\d+)/")
_LATCHED_SCHEMAS = {"foxglove.SceneUpdate", "foxglove.Grid"}  # state, not a stream: re-sent to a new subscriber


def is_loopback(host: str) -> bool:
    """Whether ``host`` names a loopback address (``localhost`` included)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


@dataclass(frozen=True)
class LiveOptions:
    """Where the live view listens.

    Attributes
    ----------
    host : str
        Loopback by default; another address is served with a warning (anyone who reaches it sees the mission).
    port : int
        TCP port; 0 picks a free one (:attr:`LiveServer.port` tells which).
    """

    host: str = "127.0.0.1"
    port: int = LIVE_PORT


@dataclass(frozen=True)
class LogRecord:
    """One message of an MCAP file as written: topic, schema (None: schemaless), encoding, bytes, log time."""

    topic: str
    schema: Schema | None
    message_encoding: str
    data: bytes
    log_time_ns: int


class McapTail:
    """The messages an MCAP file gained since the last :meth:`poll`; the file may still be written (a context
    manager: the file is closed on exit).

    Only whole records are read (a record is an opcode byte, a little-endian u64 length and its content); a
    record cut by the writer waits for the next poll. Chunks are unpacked by the ``mcap`` stream reader.

    Parameters
    ----------
    path : Path

    Raises
    ------
    OSError
        When the file cannot be opened.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.finished = False  # the footer was read
        self._file = path.open("rb")
        self._offset = 0
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}

    def poll(self) -> list[LogRecord]:
        """The new messages, in file order."""
        if self.finished:
            return []
        self._file.seek(self._offset)
        data = self._file.read()
        start = _MAGIC_BYTES if self._offset == 0 else 0
        end = start
        while end + _HEADER_BYTES <= len(data):
            length = int.from_bytes(data[end + 1:end + _HEADER_BYTES], "little")
            if end + _HEADER_BYTES + length > len(data):
                break
            end += _HEADER_BYTES + length
        if end == start:
            return []
        self._offset += end
        out: list[LogRecord] = []
        try:
            for rec in StreamReader(io.BytesIO(data[start:end]), skip_magic=True, emit_chunks=False).records:
                if isinstance(rec, Schema):
                    self._schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    self._channels[rec.id] = rec
                elif isinstance(rec, Message):
                    ch = self._channels[rec.channel_id]
                    out.append(LogRecord(ch.topic, self._schemas.get(ch.schema_id), ch.message_encoding,
                                         bytes(rec.data), rec.log_time))
                elif isinstance(rec, Footer):
                    self.finished = True
        except EndOfFile:  # the end of the whole records read (after a footer: the closing magic)
            pass
        return out

    def close(self) -> None:
        """Close the file."""
        self._file.close()

    def __enter__(self) -> McapTail:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


class LiveServer:
    """A Foxglove WebSocket server with its own logging context (a context manager: stopped on exit).

    Parameters
    ----------
    options : LiveOptions
    name : str
        Shown by Foxglove.

    Attributes
    ----------
    context : foxglove.Context
        Channels created in it are served (and only by this server).
    """

    def __init__(self, options: LiveOptions, name: str = "uav-search") -> None:
        if not is_loopback(options.host):
            _log.warning("warning: the live view listens on %s, not a loopback address: anyone who reaches it sees "
                         "the mission", options.host)
        self.host = options.host
        self.context = foxglove.Context()
        self._lock = threading.Lock()
        self._subscriptions: set[tuple[int, int]] = set()  # (client id, channel id)
        self._new_subscriber = False
        self._subscribed = threading.Event()
        self._server = foxglove.start_server(name=name, host=options.host, port=options.port,
                                             capabilities=[Capability.Time], server_listener=self,
                                             context=self.context)

    @property
    def port(self) -> int:
        """The port it listens on."""
        return int(self._server.port)

    @property
    def url(self) -> str:
        """``ws://host:port``, what Foxglove opens."""
        return f"ws://{self.host}:{self.port}"

    @property
    def watched(self) -> bool:
        """Some client subscribes to some channel."""
        return bool(self._subscriptions)

    def take_new_subscriber(self) -> bool:
        """Whether a subscription started since the last call (latched state is then re-sent)."""
        with self._lock:
            new, self._new_subscriber = self._new_subscriber, False
        return new

    def wait_watched(self, timeout_s: float | None = None) -> bool:
        """Block until a client subscribes (True), or ``timeout_s`` passed (False)."""
        return self._subscribed.wait(timeout_s)

    def broadcast_time(self, t_s: float) -> None:
        """Tell the clients the simulated time."""
        self._server.broadcast_time(max(0, round(t_s * 1e9)))

    # ServerListener (called from the server's threads)
    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        """A client subscribed to a channel."""
        with self._lock:
            self._subscriptions.add((client.id, channel.id))
            self._new_subscriber = True
        self._subscribed.set()

    def on_unsubscribe(self, client: Client, channel: ChannelView) -> None:
        """A client unsubscribed from a channel, or left."""
        with self._lock:
            self._subscriptions.discard((client.id, channel.id))
            if not self._subscriptions:
                self._subscribed.clear()

    def close(self) -> None:
        """Stop the server (its clients are disconnected)."""
        self._server.stop()

    def __enter__(self) -> LiveServer:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


class ViewSink(Protocol):
    """Where a :class:`LiveView` publishes: a :class:`LiveServer`, or a :class:`SceneFile`."""

    @property
    def context(self) -> foxglove.Context:
        """Channels created in it reach the sink."""

    def take_new_subscriber(self) -> bool:
        """Whether a subscription started since the last call (latched state is then re-sent)."""

    def broadcast_time(self, t_s: float) -> None:
        """The simulated time advanced to ``t_s``."""


class SceneFile:
    """The view's own topics (``/live/*``, ``/targets``) written to an MCAP file (a context manager: closed on exit).

    Parameters
    ----------
    path : Path
    """

    def __init__(self, path: Path) -> None:
        self.context = foxglove.Context()
        self._writer = foxglove.open_mcap(str(path), context=self.context, allow_overwrite=True)

    def take_new_subscriber(self) -> bool:
        """A file has no subscribers coming: False."""
        return False

    def broadcast_time(self, t_s: float) -> None:
        """Nothing: the file's time is its messages' log time."""

    def close(self) -> None:
        """Finish the file."""
        self._writer.close()

    def __enter__(self) -> SceneFile:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


class LiveView:
    """The team's view on a :class:`ViewSink`: flight-log messages forwarded, the scene drawn and published.

    Parameters
    ----------
    sink : ViewSink
    scenario : Scenario
    n_uavs : int
    intrinsics : CameraIntrinsics
        The downward camera's (the footprint).
    """

    def __init__(self, sink: ViewSink, scenario: Scenario, n_uavs: int, intrinsics: CameraIntrinsics) -> None:
        self.sink = sink
        self.scene = TeamScene(scenario, n_uavs, intrinsics)
        ctx = sink.context
        self._team = SceneUpdateChannel("/live/team", context=ctx)
        self._mesh = SceneUpdateChannel("/live/mesh", context=ctx)
        self._explored = SceneUpdateChannel("/live/explored", context=ctx)
        self._errors = [foxglove.Channel(f"/live/uav{i}/error", schema=_ERROR_SCHEMA, context=ctx)
                        for i in range(n_uavs)]
        self._raw: dict[str, foxglove.Channel] = {}
        self._latched: dict[str, tuple[Any, Callable[[], Any]]] = {}  # topic -> (channel, message maker)
        self._decoders: dict[int, Callable[[bytes], Any]] = {}
        self._factory = DecoderFactory()
        self.latch("/targets", SceneUpdateChannel("/targets", context=ctx), lambda: targets_update(scenario.targets))

    def latch(self, topic: str, channel: Any, message: Callable[[], Any]) -> None:
        """Publish ``message()`` on ``channel`` now and again to every new subscriber (state, not a stream)."""
        self._latched[topic] = (channel, message)
        channel.log(message(), log_time=0)

    # ------------------------------------------------------------------ input
    def ingest(self, rec: LogRecord, forward: bool = True) -> None:
        """A logged message: forwarded unchanged on its topic (``forward``) and applied to the scene."""
        if forward:
            channel = self._raw_channel(rec)
            if channel.has_sinks():
                channel.log(rec.data, log_time=rec.log_time_ns)
            if rec.schema is not None and rec.schema.name in _LATCHED_SCHEMAS:
                self._latched[rec.topic] = (channel, lambda data=rec.data: data)
        m = _UAV_TOPIC.match(rec.topic)
        if m is None:
            if rec.topic == "/events":
                event = _json(rec.data)
                if is_collision(event):
                    self.scene.collision(int(event["uav"]), float(event["t_s"]), str(event["event"]))
            elif rec.topic == "/mesh/deliveries":
                d = _json(rec.data)
                self.scene.delivery(float(d["t_s"]), int(d["sender"]), int(d["receiver"]))
            return
        uav, kind = int(m[1]), rec.topic[m.end():]
        if uav >= self.scene.n_uavs:
            return
        if rec.topic.startswith("/truth/") and kind == "pose":
            p = self._decode(rec).pose
            q = p.orientation
            roll, pitch_flu, yaw = quat_to_euler(q.w, q.x, q.y, q.z)
            self.scene.truth(uav, TruePose(rec.log_time_ns * 1e-9, p.position.x, p.position.y, p.position.z, yaw,
                                           roll, -pitch_flu))
        elif kind == "ekf":
            est = Estimate.from_ekf(_json(rec.data))
            if est is not None:
                self.scene.estimate(uav, est)
                err = self.scene.estimate_error(uav)
                if err is not None and self._errors[uav].has_sinks():
                    self._errors[uav].log(err, log_time=rec.log_time_ns)
        elif kind == "actions":
            a = _json(rec.data)
            self.scene.action(uav, float(a["t_s"]), str(a["action"]), str(a["source"]))
        elif kind == "explored":
            grid = self._decode(rec)
            self.scene.explored(uav, np.flatnonzero(np.frombuffer(grid.data, dtype=np.uint8)).tolist())

    def _raw_channel(self, rec: LogRecord) -> foxglove.Channel:
        channel = self._raw.get(rec.topic)
        if channel is None:
            s = rec.schema
            schema = foxglove.Schema(name=s.name, encoding=s.encoding, data=bytes(s.data)) if s is not None else None
            channel = foxglove.Channel(rec.topic, schema=schema, message_encoding=rec.message_encoding,
                                       context=self.sink.context)
            self._raw[rec.topic] = channel
        return channel

    def _decode(self, rec: LogRecord) -> Any:
        assert rec.schema is not None
        decoder = self._decoders.get(rec.schema.id)
        if decoder is None:
            decoder = self._factory.decoder_for(rec.message_encoding, rec.schema)
            assert decoder is not None, rec.schema.name
            self._decoders[rec.schema.id] = decoder
        return decoder(rec.data)

    # ------------------------------------------------------------------ output
    def publish(self, t_s: float) -> None:
        """The scene at simulated time ``t_s``, the clock, and the latched state if someone new subscribed."""
        ns = log_time_ns(t_s)
        if self.sink.take_new_subscriber():
            for channel, message in self._latched.values():
                channel.log(message(), log_time=ns)
            if self._explored.has_sinks():
                self._explored.log(self.scene.explored_update(t_s), log_time=ns)
        if self._team.has_sinks():
            self._team.log(self.scene.team_update(t_s), log_time=ns)
        if self._mesh.has_sinks():
            self._mesh.log(self.scene.mesh_update(t_s), log_time=ns)
        if self.scene.explored_changed and self._explored.has_sinks():
            self._explored.log(self.scene.explored_update(t_s), log_time=ns)
        self.sink.broadcast_time(t_s)


def _json(data: bytes) -> dict[str, Any]:
    value = json.loads(data)
    assert isinstance(value, dict)
    return value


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
