"""SET_POSITION_TARGET_LOCAL_NED decoding, as PX4's MAVLink receiver reads the frames and type masks."""

from __future__ import annotations

import math

import pytest

from sitl_harness.autopilot import decode_setpoint
from sitl_harness.flightstack import NavEstimate
from sitl_harness.mavlink_io import mav

EAST = NavEstimate(1.0, 2.0, -1.5, 0.0, 0.0, 0.0, math.pi / 2)  # at (1, 2), 1.5 m up, facing east


def _msg(frame: int, mask: int, pos=(0.0, 0.0, 0.0), vel=(0.0, 0.0, 0.0), yaw=0.0, yaw_rate=0.0):
    return mav.MAVLink_set_position_target_local_ned_message(0, 1, 1, frame, mask, *pos, *vel, 0, 0, 0, yaw, yaw_rate)


def test_local_ned_position_and_yaw() -> None:
    sp = decode_setpoint(_msg(1, 2552, pos=(3.0, 4.0, -2.0), yaw=0.5), EAST)  # MAVSDK set_position_ned
    assert sp.pos_ned_m == (3.0, 4.0, -2.0) and sp.vel_ned_m_s is None
    assert sp.yaw_rad == 0.5 and sp.yaw_rate_rad_s is None


def test_body_velocity_is_rotated_by_yaw_only() -> None:
    sp = decode_setpoint(_msg(8, 1479, vel=(1.0, 0.5, -0.2), yaw_rate=0.3), EAST)  # set_velocity_body
    assert sp.pos_ned_m is None
    vn, ve, vd = sp.vel_ned_m_s
    assert (vn, ve, vd) == pytest.approx((-0.5, 1.0, -0.2))  # forward = east, right = south
    assert sp.yaw_rad is None and sp.yaw_rate_rad_s == pytest.approx(0.3)


def test_body_offset_position_is_relative_to_the_current_pose() -> None:
    sp = decode_setpoint(_msg(9, 2552, pos=(2.0, 0.0, 0.0), yaw=0.0), EAST)  # 2 m ahead
    assert sp.pos_ned_m == pytest.approx((1.0, 4.0, -1.5))
    assert sp.yaw_rad == pytest.approx(math.pi / 2)


def test_unsupported_frame_and_empty_mask_are_dropped() -> None:
    assert decode_setpoint(_msg(6, 2552), EAST) is None  # GLOBAL_RELATIVE_ALT_INT: not in a GPS-denied hall
    assert decode_setpoint(_msg(1, 0b110111111111), EAST) is None  # nothing but yaw: no position, no velocity
