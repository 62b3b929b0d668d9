"""The companion's flight log: one MCAP file per mission, Foxglove well-known schemas plus named JSON.

Log time is the mission clock (simulated time in lockstep), in nanoseconds; every method takes it as
``t_s`` and stamps the message's own ``timestamp`` with the same value. With ``p = "/" + uav_name``
(e.g. ``/uav0``) and the body frame ``b = uav_name + "/base_link"``, the channels are:

==============================  =========================  ====================================================
topic                           schema                     content
==============================  =========================  ====================================================
``p/pose``                      foxglove.PoseInFrame       estimated pose in ``world`` (ENU)
``p/odometry``                  foxglove.Odometry          the same pose with its covariance (6x6 row-major:
                                                           x, y, z, roll, pitch, yaw; the EKF's x, y, yaw block)
``/tf``                         foxglove.FrameTransform    ``world`` -> ``b``
``p/ranger/<name>``             foxglove.LaserScan         one single-beam scan per ranger (forward, back, left,
                                                           right, up, down), posed along the beam in ``b``
``p/camera/jpeg``               foxglove.CompressedImage   downward camera, JPEG, throttled to ``camera_jpeg_hz``
``p/explored``                  foxglove.Grid              exploration grid, one uint8 per cell (1 = explored)
``p/detections``                foxglove.SceneUpdate       detected tags: a sphere (2-sigma in x, y) and a label
``p/log``                       foxglove.Log               log lines (and Python logging via :meth:`handler`)
``p/ekf``                       uav_search.EkfState        JSON: t_s, x_m, y_m, z_m, yaw_rad, covariance, innovations
``p/actions``                   uav_search.Action          JSON: t_s, step, action, source, reason
``p/faults``                    uav_search.Fault           JSON: t_s, kind, detail (flushed at once)
``p/planner``                   uav_search.PlannerStep     JSON: t_s and a free-form dict
``p/phase``                     uav_search.Phase           JSON: t_s, phase (one of :data:`PHASES`), at each change
``p/autopilot``                 uav_search.AutopilotOdom.  JSON: the autopilot's own odometry at each ranger set:
                                                           NED position, velocity and yaw in its drifting frame
==============================  =========================  ====================================================

Metadata records: ``config`` (the configuration flattened to ``"section.key": str``), ``mission`` (seed,
version, uav name, wall-clock start); the configuration is also attached as ``config.json``.

Crash safety: a background thread finishes the open chunk and flushes the file every ``flush_s`` of wall
time (default 1 s) when something was logged, so a killed process loses at most the last second. Such a
file has no summary and ends in an unfinished chunk: read it with :func:`read_flight_log` (tolerant stream
reader) or rewrite it into a complete file with :func:`recover_flight_log`.

Write errors (disk full, I/O error, a file that cannot be created) never raise into the mission loop:
they are counted in :attr:`FlightLog.faults` (keys ``open``, ``write``, ``encode``) and reported once
through :mod:`logging`; the log then drops what it is given (counted in :attr:`FlightLog.dropped`).

Modules: :mod:`~companion.flightlog.schema` (the JSON schemas, phases and fault kinds),
:mod:`~companion.flightlog.writer` (on :mod:`~companion.flightlog.mcap_file`, with the messages of
:mod:`~companion.flightlog.messages`), :mod:`~companion.flightlog.reader` (also crashed files) and
:mod:`~companion.flightlog.retention`.
"""

from __future__ import annotations

from companion.flightlog import schema
from companion.flightlog.messages import log_time_ns, quaternion, stamp
from companion.flightlog.reader import FlightLogContents, LoggedMessage, read_flight_log, recover_flight_log
from companion.flightlog.retention import prune_logs
from companion.flightlog.schema import *  # noqa: F403 (the schema's names: its __all__)
from companion.flightlog.writer import FlightLog, FlightLogHandler

__all__ = [
    *schema.__all__,
    "FlightLog",
    "FlightLogContents",
    "FlightLogHandler",
    "LoggedMessage",
    "log_time_ns",
    "prune_logs",
    "quaternion",
    "read_flight_log",
    "recover_flight_log",
    "stamp",
]
