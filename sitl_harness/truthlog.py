"""The harness's ground-truth flight log: one MCAP file per run, Foxglove well-known schemas.

Channels (log time = simulated time):

* ``/map`` (foxglove.SceneUpdate, once): the scenario's obstacles as cubes (:func:`sitl_harness.scene.map_update`).
* ``/truth/uav{i}/pose`` (foxglove.PoseInFrame, frame ``world`` ENU): true pose at the pose rate.
* ``/truth/uav{i}/setpoint`` (JSON): each new offboard setpoint, local NED as received, with the autopilot's own
  drifting odometry at that instant (``odom_pos_ned_m``, ``odom_vel_ned_m_s``, ``odom_yaw_rad``: what its position
  loop compares the setpoint with).
* ``/events`` (JSON): collisions, mode changes, failsafes, lockstep drops, with the UAV index.
* ``/mesh/deliveries`` (JSON, with a mesh relay): each datagram the relay delivered (time, sender, receiver, bytes),
  so that a replay draws the mesh as the live view did (``sitl_harness.live``).
* ``/network`` (JSON, with a mesh relay): the relay's counters (``sitl_harness.netem``), once at the end.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from types import TracebackType

import foxglove
from foxglove.channels import PoseInFrameChannel, SceneUpdateChannel
from foxglove.messages import Pose, PoseInFrame, Quaternion, Vector3
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from companion.flightlog import stamp
from companion.world.scenario import Box
from sitl_harness.physics.model import euler_to_quat
from sitl_harness.scene import map_update

__all__ = ["DELIVERY_SCHEMA", "EVENT_SCHEMA", "TruthLog", "pose_message", "read_network_stats", "read_truth"]

EVENT_SCHEMA = {
    "type": "object",
    "properties": {"t_s": {"type": "number"}, "uav": {"type": "integer"}, "event": {"type": "string"}},
}
_SETPOINT_SCHEMA = {"type": "object"}
_NETWORK_SCHEMA = {"type": "object"}
#: JSON schema of ``/mesh/deliveries``.
DELIVERY_SCHEMA = {
    "title": "uav_search.MeshDelivery",
    "description": "A mesh datagram the relay delivered: simulated time, sender, receiver, size, duplicate copy",
    "type": "object",
    "properties": {"t_s": {"type": "number"}, "sender": {"type": "integer"}, "receiver": {"type": "integer"},
                   "bytes": {"type": "integer"}, "copy": {"type": "boolean"}},
    "required": ["t_s", "sender", "receiver"],
}


def pose_message(t_s: float, pos_enu_m: tuple[float, float, float], yaw_enu_rad: float, roll_rad: float = 0.0,
                 pitch_rad: float = 0.0) -> PoseInFrame:
    """A true pose as ``/truth/uav{i}/pose`` carries it: ENU position, ZYX attitude with ENU yaw (the pitch of the
    ENU body frame, FLU: the NED pitch negated), in ``world``."""
    w, x, y, z = euler_to_quat(roll_rad, pitch_rad, yaw_enu_rad)
    return PoseInFrame(timestamp=stamp(t_s), frame_id="world",
                       pose=Pose(position=Vector3(x=pos_enu_m[0], y=pos_enu_m[1], z=pos_enu_m[2]),
                                 orientation=Quaternion(w=w, x=x, y=y, z=z)))


class TruthLog:
    """Context manager writing one run's ground truth; flushed at least once per wall second.

    Parameters
    ----------
    path : Path
        The MCAP file to create (its folder is created too).
    n_uavs : int
    """

    def __init__(self, path: Path, n_uavs: int) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._ctx = foxglove.Context()
        self._writer = foxglove.open_mcap(str(path), context=self._ctx, allow_overwrite=True)
        self._pose = [PoseInFrameChannel(f"/truth/uav{i}/pose", context=self._ctx) for i in range(n_uavs)]
        self._setpoint = [
            foxglove.Channel(f"/truth/uav{i}/setpoint", schema=_SETPOINT_SCHEMA, context=self._ctx)
            for i in range(n_uavs)
        ]
        self._events = foxglove.Channel("/events", schema=EVENT_SCHEMA, context=self._ctx)
        self._map = SceneUpdateChannel("/map", context=self._ctx)
        self._network: foxglove.Channel | None = None
        self._deliveries: foxglove.Channel | None = None
        self._last_flush_wall = time.monotonic()
        self.closed = False

    def map(self, boxes: list[Box]) -> None:
        """Log the static map once (the scenario's boxes, ENU)."""
        self._map.log(map_update(boxes), log_time=0)

    def pose(self, uav: int, t_s: float, pos_enu_m: tuple[float, float, float], yaw_enu_rad: float,
             roll_rad: float = 0.0, pitch_rad: float = 0.0) -> None:
        """Log one true pose (:func:`pose_message`)."""
        self._pose[uav].log(pose_message(t_s, pos_enu_m, yaw_enu_rad, roll_rad, pitch_rad), log_time=int(t_s * 1e9))
        self._maybe_flush()

    def setpoint(self, uav: int, t_s: float, fields: dict[str, object]) -> None:
        """Log an offboard setpoint as received (local NED)."""
        self._setpoint[uav].log({"t_s": t_s, **fields}, log_time=int(t_s * 1e9))

    def event(self, uav: int, t_s: float, text: str) -> None:
        """Log an event and flush, so it survives a crash."""
        self._events.log({"t_s": t_s, "uav": uav, "event": text}, log_time=int(t_s * 1e9))
        self._writer.flush()

    def delivery(self, t_s: float, sender: int, receiver: int, n_bytes: int, copy: bool) -> None:
        """Log one mesh datagram the relay delivered at ``t_s``."""
        if self._deliveries is None:
            self._deliveries = foxglove.Channel("/mesh/deliveries", schema=DELIVERY_SCHEMA, context=self._ctx)
        self._deliveries.log({"t_s": t_s, "sender": sender, "receiver": receiver, "bytes": n_bytes, "copy": copy},
                             log_time=int(t_s * 1e9))

    def network(self, t_s: float, stats: dict[str, object]) -> None:
        """Log the mesh relay's counters (``{"t_s": t_s, **stats}``) and flush."""
        if self._network is None:
            self._network = foxglove.Channel("/network", schema=_NETWORK_SCHEMA, context=self._ctx)
        self._network.log({"t_s": t_s, **stats}, log_time=int(t_s * 1e9))
        self._writer.flush()

    def _maybe_flush(self) -> None:
        now = time.monotonic()
        if now - self._last_flush_wall >= 1.0:
            self._last_flush_wall = now
            self._writer.flush()

    def close(self) -> None:
        """Finish the file (summary and index)."""
        if not self.closed:
            self.closed = True
            self._writer.close()

    def __enter__(self) -> TruthLog:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


TruthPose = tuple[float, float, float, float, float]  # (t_s, x_m, y_m, z_m, yaw_enu_rad)


def read_truth(path: Path) -> tuple[dict[int, list[TruthPose]], list[dict]]:
    """Poses per UAV as (t_s, x, y, z, yaw_enu_rad) in world ENU, and the /events entries."""
    poses: dict[int, list[TruthPose]] = {}
    events: list[dict] = []
    factory = DecoderFactory()
    decoders = {}
    with path.open("rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if channel.message_encoding == "json":
                if channel.topic == "/events":
                    events.append(json.loads(message.data))
                continue
            if not channel.topic.endswith("/pose"):
                continue
            if schema.id not in decoders:
                decoders[schema.id] = factory.decoder_for(channel.message_encoding, schema)
            decoded = decoders[schema.id](message.data)
            uav = int(channel.topic.split("/")[2][3:])
            p, q = decoded.pose.position, decoded.pose.orientation
            yaw = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))
            poses.setdefault(uav, []).append((message.log_time * 1e-9, p.x, p.y, p.z, yaw))
    return poses, events


def read_network_stats(path: Path) -> dict | None:
    """The last ``/network`` record of a truth log (the relay's final counters), None without one."""
    last = None
    with path.open("rb") as f:
        for _, _, message in make_reader(f).iter_messages(topics=["/network"]):
            last = json.loads(message.data)
    return last
