import math

import pytest

from sitl_harness.frames import enu_to_ned, ned_to_enu, wrap_pi, yaw_enu_to_ned, yaw_ned_to_enu


def test_enu_ned_axes() -> None:
    # 1 m east, 2 m north, 3 m up is north 2, east 1, down -3
    assert enu_to_ned(1.0, 2.0, 3.0) == (2.0, 1.0, -3.0)
    assert ned_to_enu(*enu_to_ned(1.0, 2.0, 3.0)) == (1.0, 2.0, 3.0)


@pytest.mark.parametrize(("enu_deg", "ned_deg"), [(90, 0), (0, 90), (180, -90), (-90, 180)])
def test_yaw_conventions(enu_deg: float, ned_deg: float) -> None:
    # facing north is ENU 90 deg and NED 0 deg; facing east is ENU 0 and NED 90
    assert math.degrees(yaw_enu_to_ned(math.radians(enu_deg))) == pytest.approx(ned_deg)
    back = math.degrees(yaw_ned_to_enu(math.radians(ned_deg)))
    assert back == pytest.approx(math.degrees(wrap_pi(math.radians(enu_deg))))


def test_wrap_pi_range() -> None:
    for k in range(-20, 21):
        a = wrap_pi(k * 0.7)
        assert -math.pi < a <= math.pi
        assert math.isclose(math.cos(a), math.cos(k * 0.7), abs_tol=1e-12)
    assert wrap_pi(math.pi) == pytest.approx(math.pi)
    assert wrap_pi(-math.pi) == pytest.approx(math.pi)
