"""World ENU <-> MAVLink local NED: the harness's one place for frame conversion.

World frame (scenario files, map, ground truth): ENU, x east, y north, z up, metres; yaw measured
counter-clockwise from +x. MAVLink local frame: NED, x north, y east, z down; yaw clockwise from north.

.. math::

    (n, e, d) = (y_{enu}, x_{enu}, -z_{enu}), \\qquad \\psi_{ned} = \\pi/2 - \\psi_{enu}

Both maps are involutions, so the same formulas convert back.
"""

from __future__ import annotations

import math

from sitl_harness.physics.model import wrap_pi

__all__ = ["enu_to_ned", "ned_to_enu", "wrap_pi", "yaw_enu_to_ned", "yaw_ned_to_enu"]


def enu_to_ned(x_m: float, y_m: float, z_m: float) -> tuple[float, float, float]:
    """World ENU point (x east, y north, z up) to NED (north, east, down), metres."""
    return (y_m, x_m, -z_m)


def ned_to_enu(n_m: float, e_m: float, d_m: float) -> tuple[float, float, float]:
    """NED point (north, east, down) to world ENU (x east, y north, z up), metres."""
    return (e_m, n_m, -d_m)


def yaw_enu_to_ned(yaw_enu_rad: float) -> float:
    """ENU yaw (CCW from east) to NED yaw (CW from north), wrapped to (-pi, pi]."""
    return wrap_pi(math.pi / 2.0 - yaw_enu_rad)


def yaw_ned_to_enu(yaw_ned_rad: float) -> float:
    """NED yaw (CW from north) to ENU yaw (CCW from east), wrapped to (-pi, pi]."""
    return wrap_pi(math.pi / 2.0 - yaw_ned_rad)
