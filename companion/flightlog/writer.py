"""Writing a flight log: :class:`FlightLog` (one MCAP file per mission, crash-safe, never raising into the
mission loop) and :class:`FlightLogHandler` (Python logging into it).

A :class:`FlightLog` owns the topics and channels, the throttling of camera frames and the counts per topic;
the file under it (opening, metadata, the background flush, write faults) is
:class:`~companion.flightlog.mcap_file.McapFile`, what each message holds :mod:`companion.flightlog.messages`.
"""

from __future__ import annotations

import logging
import math
import threading
from collections import Counter
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import foxglove
import numpy as np
from foxglove.channels import (
    CompressedImageChannel,
    FrameTransformChannel,
    GridChannel,
    LaserScanChannel,
    LogChannel,
    OdometryChannel,
    PoseInFrameChannel,
    SceneUpdateChannel,
)

from companion.flightlog.mcap_file import McapFile
from companion.flightlog.messages import (
    camera_image,
    detection_update,
    explored_grid,
    json_payload,
    log_message,
    log_time_ns,
    pose_messages,
    ranger_scan,
    stamp,
)
from companion.flightlog.schema import (
    ACTION_SCHEMA,
    ACTION_SOURCES,
    AUTOPILOT_SCHEMA,
    EKF_SCHEMA,
    FAULT_SCHEMA,
    MESH_SCHEMA,
    PHASE_SCHEMA,
    PHASES,
    PLANNER_SCHEMA,
    RANGER_ORDER,
    RANGER_ORIENTATIONS,
)

__all__ = ["FlightLog", "FlightLogHandler"]

class FlightLog(McapFile):
    """Context manager writing one mission's flight log (see the package docstring for the channels).

    Parameters
    ----------
    path_or_dir : str or Path
        The file or the folder, as :class:`~companion.flightlog.mcap_file.McapFile` takes it.
    config_dict : Mapping
        The configuration (e.g. ``CompanionConfig.to_dict()``), nested or flat; written as metadata.
    seed : int
        The mission's seed (metadata).
    version : str
        Software version (metadata).
    uav_name : str
        Prefix of the topics and of the body frame.
    camera_jpeg_hz : float
        Camera frames logged per second of mission time (0: none).
    flush_s : float
        Wall-time period of the background flush, s.
    jpeg_quality : int
        JPEG quality of :meth:`camera_jpeg`, 0..100.

    Attributes
    ----------
    counts : collections.Counter
        Messages logged per topic (and those of :class:`~companion.flightlog.mcap_file.McapFile`: ``path``,
        ``faults``, ``dropped``).
    """

    def __init__(
        self,
        path_or_dir: str | Path,
        config_dict: Mapping[str, Any],
        seed: int,
        version: str,
        *,
        uav_name: str = "uav0",
        camera_jpeg_hz: float = 1.0,
        flush_s: float = 1.0,
        jpeg_quality: int = 80,
    ) -> None:
        self.counts: Counter[str] = Counter()
        self.uav_name = uav_name
        self.camera_jpeg_hz = float(camera_jpeg_hz)
        self.jpeg_quality = int(jpeg_quality)
        self._last_jpeg_t_s: float | None = None

        p = f"/{uav_name}"
        self.topics = {
            "pose": f"{p}/pose", "odometry": f"{p}/odometry", "tf": "/tf", "camera": f"{p}/camera/jpeg",
            "explored": f"{p}/explored", "detections": f"{p}/detections", "log": f"{p}/log", "ekf": f"{p}/ekf",
            "actions": f"{p}/actions", "faults": f"{p}/faults", "planner": f"{p}/planner",
            "mesh": f"{p}/mesh", "phase": f"{p}/phase", "autopilot": f"{p}/autopilot",
            **{f"ranger/{n}": f"{p}/ranger/{n}" for n in RANGER_ORIENTATIONS},
        }
        self.body_frame = f"{uav_name}/base_link"
        self.camera_frame = f"{uav_name}/camera"

        super().__init__(path_or_dir, uav_name, seed, flush_s)
        ctx = self._ctx
        self._pose = PoseInFrameChannel(self.topics["pose"], context=ctx)
        self._odom = OdometryChannel(self.topics["odometry"], context=ctx)
        self._tf = FrameTransformChannel(self.topics["tf"], context=ctx)
        self._rangers = {n: LaserScanChannel(self.topics[f"ranger/{n}"], context=ctx) for n in RANGER_ORIENTATIONS}
        self._camera = CompressedImageChannel(self.topics["camera"], context=ctx)
        self._explored = GridChannel(self.topics["explored"], context=ctx)
        self._detections = SceneUpdateChannel(self.topics["detections"], context=ctx)
        self._logch = LogChannel(self.topics["log"], context=ctx)
        self._ekf = foxglove.Channel(self.topics["ekf"], schema=EKF_SCHEMA, context=ctx)
        self._actions = foxglove.Channel(self.topics["actions"], schema=ACTION_SCHEMA, context=ctx)
        self._faults_ch = foxglove.Channel(self.topics["faults"], schema=FAULT_SCHEMA, context=ctx)
        self._planner = foxglove.Channel(self.topics["planner"], schema=PLANNER_SCHEMA, context=ctx)
        self._mesh = foxglove.Channel(self.topics["mesh"], schema=MESH_SCHEMA, context=ctx)
        self._phase = foxglove.Channel(self.topics["phase"], schema=PHASE_SCHEMA, context=ctx)
        self._autopilot = foxglove.Channel(self.topics["autopilot"], schema=AUTOPILOT_SCHEMA, context=ctx)

        self._start(config_dict, seed, version, uav_name)

    # -- state --------------------------------------------------------------------------------------------

    def _done(self, key: str, n: int = 1) -> None:
        self.counts[self.topics[key]] += n
        self._dirty = True

    def _guard(self, key: str, fn: Callable[[], int | None]) -> bool:
        try:
            n = fn()
        except Exception as e:  # a bad value must not stop the mission
            self._fault("encode", e)
            return False
        self._done(key, 1 if n is None else n)
        return True

    # -- messages -----------------------------------------------------------------------------------------

    def pose(self, t_s: float, x_m: float, y_m: float, z_m: float, yaw_rad: float, cov: Any = None) -> None:
        """Log the estimated pose (:func:`~companion.flightlog.messages.pose_messages`: PoseInFrame, Odometry with
        the covariance ``cov`` of (x, y, yaw) or zeros, the world -> body transform)."""
        if not self._begin(t_s):
            return

        def log() -> int:
            pose, odometry, transform = pose_messages(t_s, x_m, y_m, z_m, yaw_rad, cov, self.body_frame)
            ns = log_time_ns(t_s)
            self._pose.log(pose, log_time=ns)
            self._odom.log(odometry, log_time=ns)
            self._tf.log(transform, log_time=ns)
            self.counts[self.topics["odometry"]] += 1
            self.counts[self.topics["tf"]] += 1
            return 1

        self._guard("pose", log)

    def rangers(
        self,
        t_s: float,
        ranges_m: Sequence[float] | Mapping[str, float],
        orientations: Sequence[str] = RANGER_ORDER,
    ) -> None:
        """Log ranger readings, one single-beam LaserScan per ranger in the body frame.

        Parameters
        ----------
        t_s : float
            Mission time, s.
        ranges_m : sequence of float or mapping name -> float
            Ranges, m (NaN or None: no reading, not logged).
        orientations : sequence of str
            Ranger names (keys of :data:`RANGER_ORIENTATIONS`) matching ``ranges_m`` when it is a sequence;
            default forward, back, left, right, up, down.
        """
        if not self._begin(t_s):
            return

        def log() -> int:
            items = ranges_m.items() if isinstance(ranges_m, Mapping) else zip(orientations, ranges_m, strict=True)
            ns, st = log_time_ns(t_s), stamp(t_s)
            for name, r in items:
                if r is None or not math.isfinite(float(r)):
                    continue
                self._rangers[name].log(ranger_scan(st, name, r, self.body_frame), log_time=ns)
                self.counts[self.topics[f"ranger/{name}"]] += 1
            return 0

        self._guard("ranger/forward", log)

    def camera_jpeg(self, t_s: float, image: np.ndarray | bytes) -> bool:
        """Log a camera frame as JPEG, at most ``camera_jpeg_hz`` per second of mission time.

        Parameters
        ----------
        t_s : float
            Frame time (mission clock), s.
        image : ndarray or bytes
            BGR or grey image (encoded with ``cv2.imencode``), or an already encoded JPEG.

        Returns
        -------
        bool
            True when the frame was written (False: throttled, dropped or failed).
        """
        if self.camera_jpeg_hz <= 0:
            return False
        period = 1.0 / self.camera_jpeg_hz
        if self._last_jpeg_t_s is not None and t_s - self._last_jpeg_t_s < period - 1e-9:
            return False
        if not self._begin(t_s):
            return False

        def log() -> None:
            self._camera.log(camera_image(t_s, image, self.camera_frame, self.jpeg_quality), log_time=log_time_ns(t_s))

        if self._guard("camera", log):
            self._last_jpeg_t_s = float(t_s)
            return True
        return False

    def explored(
        self,
        t_s: float,
        grid_shape: tuple[int, int],
        cell_size_m: float,
        origin_xy: tuple[float, float],
        explored_ids: Iterable[int],
    ) -> None:
        """Log the exploration grid (:func:`~companion.flightlog.messages.explored_grid` of these arguments)."""
        if not self._begin(t_s):
            return

        def log() -> None:
            msg = explored_grid(t_s, grid_shape, cell_size_m, origin_xy, explored_ids)
            self._explored.log(msg, log_time=log_time_ns(t_s))

        self._guard("explored", log)

    def detection(
        self,
        t_s: float,
        tag_id: int,
        x_m: float,
        y_m: float,
        cov: Any = None,
        z_m: float = 0.0,
        label: str | None = None,
    ) -> None:
        """Log a detected tag as a scene entity (sphere sized 2 sigma in x, y, at least 0.2 m; text label).

        Parameters
        ----------
        t_s : float
            Mission time, s.
        tag_id : int
            AprilTag id; the entity id is ``tag<id>`` (a later detection replaces it).
        x_m, y_m, z_m : float
            Tag position in world ENU, m.
        cov : array_like, shape (2, 2), optional
            Covariance of (x, y), m^2.
        label : str, optional
            Text shown next to it (default ``"tag <id> (<uav>)"``).
        """
        if not self._begin(t_s):
            return

        def log() -> None:
            text = label if label is not None else f"tag {int(tag_id)} ({self.uav_name})"
            update = detection_update(t_s, tag_id, x_m, y_m, cov, z_m, text)
            self._detections.log(update, log_time=log_time_ns(t_s))

        self._guard("detections", log)

    def _json(self, key: str, channel: foxglove.Channel, t_s: float, payload: Mapping[str, Any]) -> bool:
        if not self._begin(t_s):
            return False

        def log() -> None:
            channel.log(json_payload(t_s, payload), log_time=log_time_ns(t_s))

        return self._guard(key, log)

    def ekf(self, t_s: float, state: Mapping[str, Any]) -> None:
        """Log the EKF state (:data:`EKF_SCHEMA`): keys x_m, y_m, z_m, yaw_rad, covariance (3x3), innovations.

        Numpy values and dataclasses (e.g. ``RangerInnovation``) are converted; non-finite floats become null.
        """
        self._json("ekf", self._ekf, t_s, state)

    def autopilot(self, t_s: float, odometry: Mapping[str, Any]) -> None:
        """Log the autopilot's own odometry as it stood at the ranger set of ``t_s`` (:data:`AUTOPILOT_SCHEMA`):
        keys odom_t_s, n_m, e_m, d_m, vn_m_s, ve_m_s, vd_m_s, yaw_ned_rad. Beside the truth it shows the drift the
        autopilot does not see (a velocity it believes held while the airframe moves on)."""
        self._json("autopilot", self._autopilot, t_s, odometry)

    def action(self, t_s: float, step: int, action: str, source: str, reason: str = "") -> None:
        """Log the action executed at a step; ``source`` is ``"planner"``, ``"reflex"`` or ``"policy"``."""
        if source not in ACTION_SOURCES:
            self._fault("encode", ValueError(f"action source {source!r} not in {ACTION_SOURCES}"))
        self._json("actions", self._actions, t_s,
                   {"step": int(step), "action": str(action), "source": str(source), "reason": str(reason)})

    def fault(self, t_s: float, kind: str, detail: str = "") -> None:
        """Log a mission fault (link loss, offboard rejected, ...) and flush at once so that it survives a crash."""
        if self._json("faults", self._faults_ch, t_s, {"kind": str(kind), "detail": str(detail)}):
            self.flush()

    def planner(self, t_s: float, info: Mapping[str, Any]) -> None:
        """Log one planner step (free-form dict)."""
        self._json("planner", self._planner, t_s, info)

    def phase(self, t_s: float, phase: str) -> None:
        """Log the flight phase entered (one of :data:`PHASES`)."""
        if phase not in PHASES:
            self._fault("encode", ValueError(f"phase {phase!r} not in {PHASES}"))
        self._json("phase", self._phase, t_s, {"phase": str(phase)})

    def mesh(self, t_s: float, status: Mapping[str, Any]) -> None:
        """Log the observation-sharing status (:data:`MESH_SCHEMA`)."""
        self._json("mesh", self._mesh, t_s, status)

    def log_line(self, t_s: float, level: int | str, message: str, name: str = "", file: str = "",
                 line: int = 0) -> None:
        """Log a text line as a foxglove Log message.

        Parameters
        ----------
        t_s : float
            Mission time, s.
        level : int or str
            Python logging level (``logging.INFO`` or ``"INFO"``).
        message : str
        name, file : str
            Logger name and source file.
        line : int
            Source line.
        """
        if not self._begin(t_s):
            return

        def log() -> None:
            msg = log_message(t_s, level, message, name or self.uav_name, file, line)
            self._logch.log(msg, log_time=log_time_ns(t_s))

        self._guard("log", log)

    def handler(self, clock: Callable[[], float] | None = None, level: int = logging.INFO) -> FlightLogHandler:
        """A :class:`logging.Handler` forwarding records to this log (see :class:`FlightLogHandler`)."""
        return FlightLogHandler(self, clock, level)



class FlightLogHandler(logging.Handler):
    """Forward Python logging records to a :class:`FlightLog` as foxglove Log messages.

    Records of ``foxglove.*`` loggers and of this module are not forwarded (their own errors would loop).

    Parameters
    ----------
    flight_log : FlightLog
    clock : callable, optional
        Returns the mission time in s; default: the latest ``t_s`` the flight log has seen.
    level : int
        Lowest level forwarded.
    """

    def __init__(self, flight_log: FlightLog, clock: Callable[[], float] | None = None,
                 level: int = logging.INFO) -> None:
        super().__init__(level)
        self.flight_log = flight_log
        self.clock = clock
        self._busy = threading.local()

    def emit(self, record: logging.LogRecord) -> None:
        if record.name.startswith("foxglove") or record.name == __name__ or getattr(self._busy, "on", False):
            return
        self._busy.on = True
        try:
            t_s = self.clock() if self.clock is not None else self.flight_log.last_t_s
            self.flight_log.log_line(t_s, record.levelno, record.getMessage(), name=record.name,
                                     file=record.pathname, line=record.lineno or 0)
        except Exception:
            self.handleError(record)
        finally:
            self._busy.on = False

