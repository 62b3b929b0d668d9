"""The contract between a companion and its autopilot that MAVLink itself does not fix: what both sides import.

* :data:`LOCKSTEP_COMMIT_CMD`: the COMMAND_LONG with which a companion commits a step of simulated time
  (``param1`` the step's duration in seconds, ``param2`` its sequence number); the harness answers with one
  COMMAND_ACK of :attr:`MavResult.IN_PROGRESS` when it takes the step and one of :attr:`MavResult.ACCEPTED`
  when it has simulated it (a real PX4 answers :attr:`MavResult.UNSUPPORTED`: no lockstep).
* :class:`MavResult`: the MAV_RESULT values of COMMAND_ACK (MAVLink common.xml).
* The stream rates the harness sends by default, in Hz of simulated time: the companion's lockstep telemetry
  wait knows from them which sample ends a step (:meth:`companion.clock.MissionClock.telemetry_until`).
"""

from __future__ import annotations

from enum import IntEnum

__all__ = ["ATTITUDE_HZ", "LOCKSTEP_COMMIT_CMD", "ODOMETRY_HZ", "RANGER_HZ", "MavResult"]

#: MAV_CMD_USER_1: commit a step of simulated time (lockstep).
LOCKSTEP_COMMIT_CMD = 31010
#: LOCAL_POSITION_NED and ODOMETRY, Hz.
ODOMETRY_HZ = 30.0
#: ATTITUDE and ATTITUDE_QUATERNION, Hz.
ATTITUDE_HZ = 30.0
#: DISTANCE_SENSOR of every ranger (one set per period), Hz.
RANGER_HZ = 10.0


class MavResult(IntEnum):
    """MAV_RESULT values used in COMMAND_ACK."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4
    IN_PROGRESS = 5
