"""World ENU <-> the autopilot's local NED: the one place for frame conversion (the companion's and the harness's).

World (scenario, map, EKF): ENU, x east, y north, z up, metres, yaw counter-clockwise from +x.
Autopilot (MAVLink LOCAL_POSITION_NED, setpoints): NED, x north, y east, z down, yaw clockwise from north.

.. math::

    (n, e, d) = (y, x, -z), \\qquad \\psi_{ned} = \\pi/2 - \\psi_{enu}
"""

from __future__ import annotations

import math
from typing import TypeVar

import numpy as np

__all__ = ["enu_to_ned", "ned_to_enu", "wrap_pi", "yaw_enu_to_ned", "yaw_ned_to_enu"]

TWO_PI = 2.0 * math.pi
_Angle = TypeVar("_Angle", float, np.ndarray)


def wrap_pi(angle_rad: _Angle) -> _Angle:
    """Wrap an angle (a float, or an array elementwise) to [-pi, pi): ``(a + pi) mod 2 pi - pi``. The companion,
    the harness and its physics use this one. (An exact ``fmod`` to (-pi, pi] was tried: the lawnmower acceptance
    flights placed the tag 0.27-0.47 m off instead of 0.04-0.12 m on three seeds, so some decision depends on the
    convention at +-pi; not yet found.)"""
    return (angle_rad + math.pi) % TWO_PI - math.pi


def enu_to_ned(x_m: float, y_m: float, z_m: float) -> tuple[float, float, float]:
    """ENU (east, north, up) -> NED (north, east, down), metres."""
    return (y_m, x_m, -z_m)


def ned_to_enu(n_m: float, e_m: float, d_m: float) -> tuple[float, float, float]:
    """NED (north, east, down) -> ENU (east, north, up), metres."""
    return (e_m, n_m, -d_m)


def yaw_enu_to_ned(yaw_enu_rad: float) -> float:
    """ENU yaw -> NED yaw, wrapped."""
    return wrap_pi(math.pi / 2.0 - yaw_enu_rad)


def yaw_ned_to_enu(yaw_ned_rad: float) -> float:
    """NED yaw -> ENU yaw, wrapped."""
    return wrap_pi(math.pi / 2.0 - yaw_ned_rad)


def odometry_body_increment(n0_m: float, e0_m: float, yaw0_ned_rad: float, n1_m: float, e1_m: float,
                            yaw1_ned_rad: float) -> tuple[float, float, float]:
    r"""The odometry's move between two samples in its own body-yaw frame: forward f and right r (m) and the yaw
    change (NED, clockwise, rad), with the mid-interval yaw :math:`\bar\psi_o = \psi_{o,0} + \Delta\psi_o / 2`::

        f =  cos(psi_o) dn + sin(psi_o) de,   r = -sin(psi_o) dn + cos(psi_o) de,   dpsi_o = wrap(psi_1 - psi_0)

    A rigid rotation of the odometry frame turns the increment and the odometry yaw alike, so (f, r) is the true
    body increment whatever the odometry's yaw drift (the localisers apply it with their own yaw)."""
    dn, de = n1_m - n0_m, e1_m - e0_m
    dpsi = wrap_pi(yaw1_ned_rad - yaw0_ned_rad)
    ym = yaw0_ned_rad + 0.5 * dpsi
    c, s = math.cos(ym), math.sin(ym)
    return c * dn + s * de, -s * dn + c * de, dpsi
