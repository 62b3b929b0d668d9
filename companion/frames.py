"""World ENU <-> the autopilot's local NED: the companion's one place for frame conversion.

World (scenario, map, EKF): ENU, x east, y north, z up, metres, yaw counter-clockwise from +x.
Autopilot (MAVLink LOCAL_POSITION_NED, setpoints): NED, x north, y east, z down, yaw clockwise from north.

.. math::

    (n, e, d) = (y, x, -z), \\qquad \\psi_{ned} = \\pi/2 - \\psi_{enu}
"""

from __future__ import annotations

import math

__all__ = ["enu_to_ned", "ned_to_enu", "wrap_pi", "yaw_enu_to_ned", "yaw_ned_to_enu"]


def wrap_pi(angle_rad: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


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
