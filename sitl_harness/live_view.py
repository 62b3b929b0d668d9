"""The team's view: flight-log messages forwarded to Foxglove, the scene drawn from them and published.

A :class:`LiveView` takes logged messages (:class:`sitl_harness.mcap_tail.LogRecord`: the harness's truth and
events, the companions' flight logs), forwards each unchanged on its topic, applies it to the scene
(:class:`sitl_harness.scene.TeamScene`) and publishes the scene's topics (``/live/*``, ``/targets``) on a
:class:`sitl_harness.live_sinks.ViewSink`. The live mission (:mod:`sitl_harness.live`) and the replay
(:mod:`sitl_harness.replay`) feed the same view, so both show one picture; this module is that shared part and
knows neither where the messages come from nor where the sink sends them.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from typing import Any

import foxglove
import numpy as np
from foxglove.channels import SceneUpdateChannel
from mcap_protobuf.decoder import DecoderFactory

from companion.flightlog import log_time_ns
from companion.vision.geometry import CameraIntrinsics
from companion.world import Scenario
from sitl_harness.live_sinks import ViewSink
from sitl_harness.mcap_tail import LogRecord
from sitl_harness.physics.model import quat_to_euler
from sitl_harness.report import is_collision
from sitl_harness.scene import Estimate, TeamScene, TruePose, targets_update

__all__ = ["SCENE_HZ", "LiveView"]

#: Scene updates (and time broadcasts) per second of simulated time.
SCENE_HZ = 10.0

_ERROR_SCHEMA = {
    "title": "uav_search.EstimateError",
    "description": "A companion's latest estimate against the truth of its instant, and its sigmas",
    "type": "object",
    "properties": {k: {"type": "number"} for k in ("t_s", "error_m", "error_yaw_deg", "sigma_x_m", "sigma_y_m",
                                                   "sigma_yaw_deg")},
}
_UAV_TOPIC = re.compile(r"^/(?:truth/)?uav(\d+)/")
_LATCHED_SCHEMAS = {"foxglove.SceneUpdate", "foxglove.Grid"}  # state, not a stream: re-sent to a new subscriber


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
