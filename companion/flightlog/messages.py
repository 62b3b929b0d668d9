"""The flight log's messages: the Foxglove message of each thing logged, and the JSON form of any value.

:class:`~companion.flightlog.writer.FlightLog` decides when and on which channel a message is written;
this module decides what it holds: the mission clock as log time (:func:`log_time_ns`, :func:`stamp`),
rotations (:func:`quaternion`), the pose as PoseInFrame, Odometry and FrameTransform, a ranger reading as a
single-beam LaserScan, the exploration grid as a Grid, a detected tag as a SceneUpdate, a log line as a Log,
and the payloads of the JSON channels. The simulator harness stamps its own messages with the same
:func:`stamp` and :func:`quaternion`.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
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

from companion.flightlog.schema import RANGER_ORIENTATIONS

__all__ = [
    "camera_image",
    "detection_update",
    "explored_grid",
    "flatten",
    "json_payload",
    "jsonable",
    "log_message",
    "log_time_ns",
    "pose_messages",
    "quaternion",
    "ranger_scan",
    "stamp",
]

_LEVELS = {logging.DEBUG: LogLevel.Debug, logging.INFO: LogLevel.Info, logging.WARNING: LogLevel.Warning,
           logging.ERROR: LogLevel.Error, logging.CRITICAL: LogLevel.Fatal}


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


def jsonable(v: Any) -> Any:
    """Convert numpy values, dataclasses, tuples and paths to JSON values (non-finite floats -> None)."""
    t = type(v)
    if t is float:  # the common leaves first, by exact type (the abstract Mapping test below is slow)
        return v if math.isfinite(v) else None
    if v is None or t is int or t is str or t is bool:
        return v
    if isinstance(v, Mapping):
        return {str(k): jsonable(x) for k, x in v.items()}
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return {f.name: jsonable(getattr(v, f.name)) for f in dataclasses.fields(v)}
    if isinstance(v, np.ndarray):
        return jsonable(v.tolist())
    if isinstance(v, list | tuple | set | frozenset):
        return [jsonable(x) for x in v]
    if isinstance(v, np.generic):
        return jsonable(v.item())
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


def flatten(d: Mapping[str, Any], prefix: str = "") -> dict[str, str]:
    """A nested mapping as ``{"a.b": str}``: strings as they are, other values as JSON (``None`` as ``""``)."""
    out: dict[str, str] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(flatten(v, key + "."))
        elif isinstance(v, str):
            out[key] = v
        else:
            out[key] = "" if v is None else json.dumps(jsonable(v))
    return out



def pose_messages(t_s: float, x_m: float, y_m: float, z_m: float, yaw_rad: float, cov: Any,
                  body_frame: str) -> tuple[PoseInFrame, Odometry, FrameTransform]:
    """The estimated pose as a PoseInFrame and an Odometry in ``world`` and the ``world`` -> body transform.

    Parameters
    ----------
    t_s : float
        Mission time, s.
    x_m, y_m, z_m : float
        Position in world ENU, m.
    yaw_rad : float
        ENU yaw (0 = +x, counter-clockwise), rad.
    cov : array_like, shape (3, 3), or None
        Covariance of (x, y, yaw) in m^2, m rad, rad^2 (``None``: zeros); the Odometry's 6x6 covariance
        (x, y, z, roll, pitch, yaw) holds it in its x, y, yaw block.
    body_frame : str
        The UAV's body frame.
    """
    c = _cov3(cov)

    def position() -> Vector3:
        return Vector3(x=float(x_m), y=float(y_m), z=float(z_m))

    def pose() -> Pose:
        return Pose(position=position(), orientation=quaternion(float(yaw_rad)))

    st = stamp(t_s)
    pc = np.zeros((6, 6))
    idx = (0, 1, 5)
    for a in range(3):
        for b in range(3):
            pc[idx[a], idx[b]] = c[a, b]
    return (PoseInFrame(timestamp=st, frame_id="world", pose=pose()),
            Odometry(timestamp=st, frame_id="world", body_frame_id=body_frame, pose=pose(),
                     pose_covariance=pc.ravel().tolist(), velocity_covariance=[0.0] * 36),
            FrameTransform(timestamp=st, parent_frame_id="world", child_frame_id=body_frame,
                           translation=position(), rotation=quaternion(float(yaw_rad))))


def ranger_scan(st: Timestamp, name: str, range_m: float, body_frame: str) -> LaserScan:
    """One ranger's reading as a single-beam LaserScan posed along the beam in the body frame.

    Parameters
    ----------
    st : Timestamp
        The reading's time.
    name : str
        The ranger (a key of :data:`~companion.flightlog.schema.RANGER_ORIENTATIONS`).
    range_m : float
        The finite range, m.
    body_frame : str
        The UAV's body frame.
    """
    yaw, pitch = RANGER_ORIENTATIONS[name]
    pose = Pose(position=Vector3(x=0.0, y=0.0, z=0.0), orientation=quaternion(yaw, pitch))
    return LaserScan(timestamp=st, frame_id=body_frame, pose=pose, start_angle=0.0, end_angle=0.0,
                     ranges=[float(range_m)], intensities=[])


def camera_image(t_s: float, image: np.ndarray | bytes, frame_id: str, jpeg_quality: int) -> CompressedImage:
    """A camera frame as a JPEG CompressedImage.

    Parameters
    ----------
    t_s : float
        Frame time (mission clock), s.
    image : ndarray or bytes
        BGR or grey image (encoded with ``cv2.imencode`` at ``jpeg_quality``, 0..100), or an already encoded
        JPEG.
    frame_id : str
        The camera's frame.
    jpeg_quality : int
        JPEG quality, 0..100.

    Raises
    ------
    ValueError
        When the image cannot be encoded.
    """
    if isinstance(image, bytes | bytearray | memoryview):
        data = bytes(image)
    else:
        import cv2

        ok, buf = cv2.imencode(".jpg", np.asarray(image), [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality])
        if not ok:
            raise ValueError("cv2.imencode failed")
        data = buf.tobytes()
    return CompressedImage(timestamp=stamp(t_s), frame_id=frame_id, data=data, format="jpeg")


def explored_grid(t_s: float, grid_shape: tuple[int, int], cell_size_m: float, origin_xy: tuple[float, float],
                  explored_ids: Iterable[int]) -> Grid:
    """The exploration grid as a foxglove Grid (uint8 field ``explored``: 1 explored, 0 not).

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
        Explored cell ids (ids outside the grid are left out).
    """
    n_rows, n_cols = int(grid_shape[0]), int(grid_shape[1])
    cells = np.zeros(n_rows * n_cols, dtype=np.uint8)
    ids = np.fromiter((int(i) for i in explored_ids), dtype=np.int64)
    ids = ids[(ids >= 0) & (ids < cells.size)]
    cells[ids] = 1
    origin = Vector3(x=float(origin_xy[0]), y=float(origin_xy[1]), z=0.0)
    pose = Pose(position=origin, orientation=quaternion(0.0))
    field = PackedElementField(name="explored", offset=0, type=PackedElementFieldNumericType.Uint8)
    return Grid(timestamp=stamp(t_s), frame_id="world", pose=pose, column_count=n_cols,
                cell_size=Vector2(x=float(cell_size_m), y=float(cell_size_m)), row_stride=n_cols, cell_stride=1,
                fields=[field], data=cells.tobytes())


def detection_update(t_s: float, tag_id: int, x_m: float, y_m: float, cov: Any, z_m: float, text: str
                     ) -> SceneUpdate:
    """A detected tag as a scene entity ``tag<id>``: a sphere sized 2 sigma in x, y (at least 0.2 m) and a label.

    Parameters
    ----------
    t_s : float
        Mission time, s.
    tag_id : int
        AprilTag id.
    x_m, y_m, z_m : float
        Tag position in world ENU, m.
    cov : array_like, shape (2, 2), or None
        Covariance of (x, y), m^2 (``None``: zeros).
    text : str
        The label shown next to it.
    """
    c = np.zeros((2, 2)) if cov is None else np.asarray(cov, dtype=float)
    sx = max(0.2, 4.0 * math.sqrt(max(float(c[0, 0]), 0.0)))
    sy = max(0.2, 4.0 * math.sqrt(max(float(c[1, 1]), 0.0)))
    x, y, z = float(x_m), float(y_m), float(z_m)
    entity = SceneEntity(
        timestamp=stamp(t_s), frame_id="world", id=f"tag{int(tag_id)}",
        spheres=[SpherePrimitive(pose=Pose(position=Vector3(x=x, y=y, z=z), orientation=quaternion(0.0)),
                                 size=Vector3(x=sx, y=sy, z=0.05),
                                 color=Color(r=1.0, g=0.2, b=0.1, a=0.7))],
        texts=[TextPrimitive(pose=Pose(position=Vector3(x=x, y=y, z=z + 0.4), orientation=quaternion(0.0)),
                             billboard=True, font_size=14.0, scale_invariant=True,
                             color=Color(r=1.0, g=1.0, b=1.0, a=1.0), text=text)],
    )
    return SceneUpdate(entities=[entity])


def log_message(t_s: float, level: int | str, message: str, name: str, file: str, line: int) -> Log:
    """A text line as a foxglove Log, its Python logging ``level`` (``logging.INFO`` or ``"INFO"``) mapped to the
    nearest Foxglove level at or below it."""
    lv = logging.getLevelName(level) if isinstance(level, str) else int(level)
    lv = lv if isinstance(lv, int) else logging.INFO
    fl = _LEVELS.get(lv) or next((v for k, v in sorted(_LEVELS.items(), reverse=True) if lv >= k), LogLevel.Unknown)
    return Log(timestamp=stamp(t_s), level=fl, message=str(message), name=name, file=file, line=int(line))


def json_payload(t_s: float, payload: Mapping[str, Any]) -> bytes:
    """A JSON channel's message: ``payload`` with ``t_s``, as JSON (:func:`jsonable` values; NaN refused)."""
    return json.dumps(jsonable({**payload, "t_s": float(t_s)}), allow_nan=False).encode()
