"""ENU <-> NED conversion and the angle wrap: one module for the companion and the harness (DESIGN.md)."""

import math

import numpy as np
import pytest

from companion.frames import enu_to_ned, ned_to_enu, wrap_pi, yaw_enu_to_ned, yaw_ned_to_enu


def test_points_round_trip() -> None:
    # 1 m east, 2 m north, 3 m up is north 2, east 1, down -3
    assert enu_to_ned(1.0, 2.0, 3.0) == (2.0, 1.0, -3.0)
    assert ned_to_enu(*enu_to_ned(-4.0, 5.5, 1.2)) == (-4.0, 5.5, 1.2)


@pytest.mark.parametrize(("enu_deg", "ned_deg"), [(90, 0), (0, 90), (180, -90), (-45, 135), (-90, -180)])
def test_headings(enu_deg: float, ned_deg: float) -> None:
    # facing north is ENU 90 deg and NED 0 deg; facing east is ENU 0 and NED 90
    assert math.degrees(yaw_enu_to_ned(math.radians(enu_deg))) == pytest.approx(ned_deg)
    back = yaw_ned_to_enu(yaw_enu_to_ned(math.radians(enu_deg)))
    assert math.isclose(math.cos(back), math.cos(math.radians(enu_deg)), abs_tol=1e-12)


def test_wrap_pi_range_and_arrays() -> None:
    """[-pi, pi), the same angle, and elementwise on arrays with the scalar's values."""
    angles = np.array([k * 0.7 for k in range(-20, 21)] + [math.pi, -math.pi, 3 * math.pi, 0.25])
    for a, w in zip(angles, wrap_pi(angles), strict=True):
        assert -math.pi <= w < math.pi
        assert math.isclose(math.cos(w), math.cos(a), abs_tol=1e-12)
        assert w == wrap_pi(float(a))
    assert wrap_pi(math.pi) == -math.pi
    assert wrap_pi(0.25) == pytest.approx(0.25, abs=1e-15)
