"""Writing a flight log: :class:`FlightLog` (one MCAP file per mission, crash-safe, never raising into the
mission loop) and :class:`FlightLogHandler` (Python logging into it)."""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as _dt
import json
import logging
import math
import threading
import time
import weakref
from collections import Counter
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from types import TracebackType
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
from foxglove.messages import (
    Color,
    CompressedImage,
    FrameTransform,
    Grid,
    LaserScan,
    Log,
    LogLevel,
    Odometry,
    PackedElementField,
    PackedElementFieldNumericType,
    Pose,
    PoseInFrame,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    TextPrimitive,
    Timestamp,
    Vector2,
    Vector3,
)

from companion.flightlog.schema import (
    ACTION_SCHEMA,
    ACTION_SOURCES,
    EKF_SCHEMA,
    FAULT_SCHEMA,
    MESH_SCHEMA,
    PHASE_SCHEMA,
    PHASES,
    PLANNER_SCHEMA,
    RANGER_ORDER,
    RANGER_ORIENTATIONS,
)

__all__ = ["FlightLog", "FlightLogHandler", "log_time_ns", "quaternion", "stamp"]

_log = logging.getLogger("companion.flightlog")

_LEVELS = {logging.DEBUG: LogLevel.Debug, logging.INFO: LogLevel.Info, logging.WARNING: LogLevel.Warning,
           logging.ERROR: LogLevel.Error, logging.CRITICAL: LogLevel.Fatal}

# ---------------------------------------------------------------------------------------------------------
# foxglove's sink errors: it reports a failed write through Python logging ("foxglove.log_sink_set"), then
# repeats "AttemptedWriteAfterFailure" for every later message. The filter below keeps the first report,
# drops the repeats, and asks every open FlightLog to check its writer at its next call.

_LIVE: weakref.WeakSet[FlightLog] = weakref.WeakSet()


class _SinkErrorFilter(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        text = record.getMessage()
        if "error logging message" not in text:
            return True
        for flog in list(_LIVE):
            flog._check_pending = True
        return "AttemptedWriteAfterFailure" not in text


_FILTER = _SinkErrorFilter()


def _install_filter() -> None:
    lg = logging.getLogger("foxglove.log_sink_set")
    if _FILTER not in lg.filters:
        lg.addFilter(_FILTER)


# ---------------------------------------------------------------------------------------------------------
# helpers


def log_time_ns(t_s: float) -> int:
    """Log time of ``t_s`` seconds (the mission clock): nanoseconds, never negative."""
    return max(0, round(float(t_s) * 1e9))


def stamp(t_s: float) -> Timestamp:
    """A Foxglove timestamp of ``t_s`` seconds, the same instant as :func:`log_time_ns`."""
    ns = log_time_ns(t_s)
    return Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)


def quaternion(yaw_rad: float, pitch_rad: float = 0.0, roll_rad: float = 0.0) -> Quaternion:
    """The rotation of ZYX Euler angles (yaw about z, then pitch, then roll), radians, as a Foxglove quaternion."""
    cr, sr = math.cos(roll_rad / 2), math.sin(roll_rad / 2)
    cp, sp = math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
    cy, sy = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
    return Quaternion(
        w=cr * cp * cy + sr * sp * sy,
        x=sr * cp * cy - cr * sp * sy,
        y=cr * sp * cy + sr * cp * sy,
        z=cr * cp * sy - sr * sp * cy,
    )


def _jsonable(v: Any) -> Any:
    """Convert numpy values, dataclasses, tuples and paths to JSON values (non-finite floats -> None)."""
    t = type(v)
    if t is float:  # the common leaves first, by exact type (the abstract Mapping test below is slow)
        return v if math.isfinite(v) else None
    if v is None or t is int or t is str or t is bool:
        return v
    if isinstance(v, Mapping):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return {f.name: _jsonable(getattr(v, f.name)) for f in dataclasses.fields(v)}
    if isinstance(v, np.ndarray):
        return _jsonable(v.tolist())
    if isinstance(v, list | tuple | set | frozenset):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.generic):
        return _jsonable(v.item())
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if v is None or isinstance(v, bool | int | str):
        return v
    return str(v)


def _cov3(cov: Any) -> np.ndarray:
    a = np.zeros((3, 3)) if cov is None else np.asarray(cov, dtype=float)
    if a.shape != (3, 3):
        raise ValueError(f"covariance must be 3x3 (x, y, yaw), got shape {a.shape}")
    return a


def _flatten(d: Mapping[str, Any], prefix: str = "") -> dict[str, str]:
    out: dict[str, str] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(_flatten(v, key + "."))
        elif isinstance(v, str):
            out[key] = v
        else:
            out[key] = "" if v is None else json.dumps(_jsonable(v))
    return out


def _mission_file(directory: Path, uav_name: str, seed: int) -> Path:
    stamp = _dt.datetime.now(_dt.UTC).strftime("%Y%m%dT%H%M%SZ")
    base = f"{uav_name}-{stamp}-seed{seed}"
    path = directory / f"{base}.mcap"
    k = 1
    while path.exists():
        path = directory / f"{base}-{k}.mcap"
        k += 1
    return path


# ---------------------------------------------------------------------------------------------------------


class FlightLog:
    """Context manager writing one mission's flight log (see the module docstring for the channels).

    Parameters
    ----------
    path_or_dir : str or Path
        The ``.mcap`` file to create, or a folder in which ``<uav_name>-<UTC time>-seed<seed>.mcap`` is
        created (a path without the ``.mcap`` suffix is a folder). Folders are created.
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
    path : Path or None
        The file (``None`` until resolved when the folder could not be created).
    faults : collections.Counter
        Write faults by kind: ``open``, ``write``, ``encode``.
    dropped : int
        Messages dropped because the writer had failed.
    counts : collections.Counter
        Messages logged per topic.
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
        self.faults: Counter[str] = Counter()
        self.dropped = 0
        self.counts: Counter[str] = Counter()
        self.uav_name = uav_name
        self.camera_jpeg_hz = float(camera_jpeg_hz)
        self.flush_s = float(flush_s)
        self.jpeg_quality = int(jpeg_quality)
        self.last_t_s = 0.0
        self.closed = False
        self._check_pending = False
        self._dirty = False
        self._last_jpeg_t_s: float | None = None
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._reported: set[tuple[str, type]] = set()
        self._writer: Any = None
        self.path: Path | None = None

        p = f"/{uav_name}"
        self.topics = {
            "pose": f"{p}/pose", "odometry": f"{p}/odometry", "tf": "/tf", "camera": f"{p}/camera/jpeg",
            "explored": f"{p}/explored", "detections": f"{p}/detections", "log": f"{p}/log", "ekf": f"{p}/ekf",
            "actions": f"{p}/actions", "faults": f"{p}/faults", "planner": f"{p}/planner",
            "mesh": f"{p}/mesh", "phase": f"{p}/phase",
            **{f"ranger/{n}": f"{p}/ranger/{n}" for n in RANGER_ORIENTATIONS},
        }
        self.body_frame = f"{uav_name}/base_link"
        self.camera_frame = f"{uav_name}/camera"

        _install_filter()
        _LIVE.add(self)
        target = Path(path_or_dir)
        self.path = target
        try:
            if target.suffix == ".mcap":
                target.parent.mkdir(parents=True, exist_ok=True)
                self.path = target
            else:
                target.mkdir(parents=True, exist_ok=True)
                self.path = _mission_file(target, uav_name, seed)
            self._ctx = foxglove.Context()
            self._writer = foxglove.open_mcap(str(self.path), context=self._ctx, allow_overwrite=True)
        except Exception as e:  # never raise into the mission: fly without a log
            self._fault("open", e)
            self._writer = None
            self._ctx = foxglove.Context()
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

        if self._writer is not None:
            flat = _flatten(config_dict)
            mission = {"seed": str(seed), "version": str(version), "uav_name": uav_name,
                       "start_wall_utc": _dt.datetime.now(_dt.UTC).isoformat()}
            try:
                self._writer.write_metadata("config", flat)
                self._writer.write_metadata("mission", mission)
                now_ns = time.time_ns()
                self._writer.attach(log_time=now_ns, create_time=now_ns, name="config.json",
                                    media_type="application/json",
                                    data=json.dumps(_jsonable(config_dict), indent=1).encode())
                self._writer.flush()
            except Exception as e:
                self._fail("write", e)
        self._flusher = threading.Thread(target=self._flush_loop, name="flightlog-flush", daemon=True)
        self._flusher.start()

    # -- state --------------------------------------------------------------------------------------------

    @property
    def ok(self) -> bool:
        """True while the file is being written."""
        return self._writer is not None and not self.closed

    def _fault(self, kind: str, exc: BaseException) -> None:
        self.faults[kind] += 1
        if (kind, type(exc)) not in self._reported:
            self._reported.add((kind, type(exc)))
            _log.error("flight log %s: %s error: %s (the mission goes on without it)", self.path, kind, exc)

    def _fail(self, kind: str, exc: BaseException) -> None:
        """Count the fault and retire the writer (it cannot write after a failed write)."""
        self._fault(kind, exc)
        with self._lock:
            w, self._writer = self._writer, None
            if w is not None:
                # an explicit close (its error is already counted): a failed writer dropped at exit panics
                with contextlib.suppress(Exception):
                    w.close()

    def _begin(self, t_s: float) -> bool:
        """Common entry of the log methods: False when the message must be dropped."""
        if self._writer is None or self.closed:
            self.dropped += 1
            return False
        if self._check_pending:
            self._check_pending = False
            self.flush()
            if self._writer is None:
                self.dropped += 1
                return False
        self.last_t_s = max(self.last_t_s, float(t_s))
        return True

    def _done(self, key: str, n: int = 1) -> None:
        self.counts[self.topics[key]] += n
        self._dirty = True

    def flush(self) -> None:
        """Finish the current chunk and flush the file now (errors are counted, not raised)."""
        with self._lock:
            if self._writer is None:
                return
            try:
                self._writer.flush()
                self._dirty = False
            except Exception as e:
                self._fail("write", e)

    def _flush_loop(self) -> None:
        while not self._stop.wait(self.flush_s):
            if self._dirty or self._check_pending:
                self._check_pending = False
                self.flush()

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
        """Log the estimated pose: PoseInFrame, Odometry (with covariance) and the world -> body transform.

        Parameters
        ----------
        t_s : float
            Mission time, s.
        x_m, y_m, z_m : float
            Position in world ENU, m.
        yaw_rad : float
            ENU yaw (0 = +x, counter-clockwise), rad.
        cov : array_like, shape (3, 3), optional
            Covariance of (x, y, yaw) in m^2, m rad, rad^2 (zeros if unknown).
        """
        if not self._begin(t_s):
            return

        def log() -> int:
            c = _cov3(cov)
            def position() -> Vector3:
                return Vector3(x=float(x_m), y=float(y_m), z=float(z_m))

            def pose() -> Pose:
                return Pose(position=position(), orientation=quaternion(float(yaw_rad)))

            ns, st = log_time_ns(t_s), stamp(t_s)
            pc = np.zeros((6, 6))
            idx = (0, 1, 5)
            for a in range(3):
                for b in range(3):
                    pc[idx[a], idx[b]] = c[a, b]
            self._pose.log(PoseInFrame(timestamp=st, frame_id="world", pose=pose()), log_time=ns)
            self._odom.log(Odometry(timestamp=st, frame_id="world", body_frame_id=self.body_frame, pose=pose(),
                                    pose_covariance=pc.ravel().tolist(), velocity_covariance=[0.0] * 36),
                           log_time=ns)
            self._tf.log(FrameTransform(timestamp=st, parent_frame_id="world", child_frame_id=self.body_frame,
                                        translation=position(), rotation=quaternion(float(yaw_rad))), log_time=ns)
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
                yaw, pitch = RANGER_ORIENTATIONS[name]
                pose = Pose(position=Vector3(x=0.0, y=0.0, z=0.0), orientation=quaternion(yaw, pitch))
                msg = LaserScan(timestamp=st, frame_id=self.body_frame, pose=pose, start_angle=0.0, end_angle=0.0,
                                ranges=[float(r)], intensities=[])
                self._rangers[name].log(msg, log_time=ns)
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
            if isinstance(image, bytes | bytearray | memoryview):
                data = bytes(image)
            else:
                import cv2

                ok, buf = cv2.imencode(".jpg", np.asarray(image), [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
                if not ok:
                    raise ValueError("cv2.imencode failed")
                data = buf.tobytes()
            self._camera.log(CompressedImage(timestamp=stamp(t_s), frame_id=self.camera_frame, data=data,
                                             format="jpeg"), log_time=log_time_ns(t_s))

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
        """Log the exploration grid as a foxglove Grid (uint8 field ``explored``: 1 explored, 0 not).

        Parameters
        ----------
        t_s : float
            Mission time, s.
        grid_shape : (int, int)
            (n_rows, n_cols) of the exploration grid; cell id = row * n_cols + col, rows along +y.
        cell_size_m : float
            Cell edge, m.
        origin_xy : (float, float)
            World (x, y) of the grid's south-west corner, m.
        explored_ids : iterable of int
            Explored cell ids.
        """
        if not self._begin(t_s):
            return

        def log() -> None:
            n_rows, n_cols = int(grid_shape[0]), int(grid_shape[1])
            cells = np.zeros(n_rows * n_cols, dtype=np.uint8)
            ids = np.fromiter((int(i) for i in explored_ids), dtype=np.int64)
            ids = ids[(ids >= 0) & (ids < cells.size)]
            cells[ids] = 1
            origin = Vector3(x=float(origin_xy[0]), y=float(origin_xy[1]), z=0.0)
            pose = Pose(position=origin, orientation=quaternion(0.0))
            field = PackedElementField(name="explored", offset=0, type=PackedElementFieldNumericType.Uint8)
            msg = Grid(timestamp=stamp(t_s), frame_id="world", pose=pose, column_count=n_cols,
                       cell_size=Vector2(x=float(cell_size_m), y=float(cell_size_m)), row_stride=n_cols, cell_stride=1,
                       fields=[field], data=cells.tobytes())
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
            c = np.zeros((2, 2)) if cov is None else np.asarray(cov, dtype=float)
            sx = max(0.2, 4.0 * math.sqrt(max(float(c[0, 0]), 0.0)))
            sy = max(0.2, 4.0 * math.sqrt(max(float(c[1, 1]), 0.0)))
            x, y, z = float(x_m), float(y_m), float(z_m)
            text = label if label is not None else f"tag {int(tag_id)} ({self.uav_name})"
            entity = SceneEntity(
                timestamp=stamp(t_s), frame_id="world", id=f"tag{int(tag_id)}",
                spheres=[SpherePrimitive(pose=Pose(position=Vector3(x=x, y=y, z=z), orientation=quaternion(0.0)),
                                         size=Vector3(x=sx, y=sy, z=0.05),
                                         color=Color(r=1.0, g=0.2, b=0.1, a=0.7))],
                texts=[TextPrimitive(pose=Pose(position=Vector3(x=x, y=y, z=z + 0.4), orientation=quaternion(0.0)),
                                     billboard=True, font_size=14.0, scale_invariant=True,
                                     color=Color(r=1.0, g=1.0, b=1.0, a=1.0), text=text)],
            )
            self._detections.log(SceneUpdate(entities=[entity]), log_time=log_time_ns(t_s))

        self._guard("detections", log)

    def _json(self, key: str, channel: foxglove.Channel, t_s: float, payload: Mapping[str, Any]) -> bool:
        if not self._begin(t_s):
            return False

        def log() -> None:
            data = json.dumps(_jsonable({**payload, "t_s": float(t_s)}), allow_nan=False)
            channel.log(data.encode(), log_time=log_time_ns(t_s))

        return self._guard(key, log)

    def ekf(self, t_s: float, state: Mapping[str, Any]) -> None:
        """Log the EKF state (:data:`EKF_SCHEMA`): keys x_m, y_m, z_m, yaw_rad, covariance (3x3), innovations.

        Numpy values and dataclasses (e.g. ``RangerInnovation``) are converted; non-finite floats become null.
        """
        self._json("ekf", self._ekf, t_s, state)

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
            lv = logging.getLevelName(level) if isinstance(level, str) else int(level)
            lv = lv if isinstance(lv, int) else logging.INFO
            fl = _LEVELS.get(lv) or next((v for k, v in sorted(_LEVELS.items(), reverse=True) if lv >= k),
                                         LogLevel.Unknown)
            self._logch.log(Log(timestamp=stamp(t_s), level=fl, message=str(message), name=name or self.uav_name,
                                file=file, line=int(line)), log_time=log_time_ns(t_s))

        self._guard("log", log)

    def handler(self, clock: Callable[[], float] | None = None, level: int = logging.INFO) -> FlightLogHandler:
        """A :class:`logging.Handler` forwarding records to this log (see :class:`FlightLogHandler`)."""
        return FlightLogHandler(self, clock, level)

    # -- lifecycle ----------------------------------------------------------------------------------------

    def close(self) -> None:
        """Stop the flusher and finish the file (summary and indexes); errors are counted."""
        if self.closed:
            return
        self._stop.set()
        if self._flusher.is_alive() and self._flusher is not threading.current_thread():
            self._flusher.join(timeout=5.0)
        with self._lock:
            self.closed = True
            w, self._writer = self._writer, None
            if w is not None:
                try:
                    w.close()
                except Exception as e:
                    self._fault("write", e)
        _LIVE.discard(self)

    def __enter__(self) -> FlightLog:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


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

