"""The companion's ENU <-> NED conversion (its one such module, as DESIGN.md asks)."""

import math

import pytest

from companion.frames import enu_to_ned, ned_to_enu, wrap_pi, yaw_enu_to_ned, yaw_ned_to_enu


def test_points_round_trip() -> None:
    assert enu_to_ned(1.0, 2.0, 3.0) == (2.0, 1.0, -3.0)
    assert ned_to_enu(*enu_to_ned(-4.0, 5.5, 1.2)) == (-4.0, 5.5, 1.2)


@pytest.mark.parametrize(("enu_deg", "ned_deg"), [(90, 0), (0, 90), (180, -90), (-45, 135)])
def test_headings(enu_deg: float, ned_deg: float) -> None:
    assert math.degrees(yaw_enu_to_ned(math.radians(enu_deg))) == pytest.approx(ned_deg)
    back = yaw_ned_to_enu(yaw_enu_to_ned(math.radians(enu_deg)))
    assert math.isclose(math.cos(back), math.cos(math.radians(enu_deg)), abs_tol=1e-12)
    assert -math.pi <= wrap_pi(7.0) < math.pi
