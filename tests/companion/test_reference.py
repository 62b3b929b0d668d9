"""The reference limiter: every setpoint within the paper's speeds and the configured acceleration."""

from __future__ import annotations

import itertools
import math

import pytest

from companion.actions import ActionSpeeds, Pose
from companion.reference import ReferenceLimiter

SPEEDS = ActionSpeeds()  # v_x 0.8, v_y 0.4, v_z 0.5 m/s, v_psi 30 deg/s
DT = 0.1


def _run(limiter: ReferenceLimiter, goal: Pose, steps: int) -> list[Pose]:
    return [limiter.limit(goal, None, DT).pose for _ in range(steps)]


def test_a_jump_of_the_goal_is_flown_at_the_speeds_after_an_acceleration_ramp() -> None:
    lim = ReferenceLimiter(SPEEDS, accel_m_s2=1.5)
    lim.reset(Pose(0.0, 0.0, 1.5, 0.0))
    path = _run(lim, Pose(2.0, 0.0, 1.5, 0.0), 40)
    xs = [0.0] + [p.x_m for p in path]
    steps = [b - a for a, b in itertools.pairwise(xs)]
    assert all(s <= 0.8 * DT + 1e-9 for s in steps)  # never faster than v_x
    assert all(b - a <= 1.5 * DT * DT + 1e-9 for a, b in itertools.pairwise(steps))  # accel <= 1.5 m/s^2
    assert xs[10] <= 0.5 * 1.5 * 1.0**2 + 1e-9  # the first second: 0.5 a t^2 at most
    assert path[-1].x_m == pytest.approx(2.0)  # it gets there, and stops there (braking is not limited)
    assert path[-1].y_m == 0.0 and path[-1].z_m == 1.5


def test_vertical_and_yaw_steps_are_limited_and_a_request_within_them_passes() -> None:
    lim = ReferenceLimiter(SPEEDS, accel_m_s2=1.5)
    lim.reset(Pose(0.0, 0.0, 1.0, math.radians(170)))
    out = lim.limit(Pose(0.0, 0.0, 3.0, math.radians(-170)), (0.0, 0.0, 2.0), DT)
    assert out.clipped and out.pose.z_m == pytest.approx(1.05)  # v_z dt
    assert out.pose.yaw_rad == pytest.approx(math.radians(173))  # the short way round, v_psi dt
    assert out.velocity_m_s[2] == pytest.approx(0.5)
    calm = lim.limit(Pose(0.0, 0.0, 1.07, math.radians(174)), None, DT)
    assert not calm.clipped and calm.pose.z_m == 1.07 and calm.pose.yaw_rad == pytest.approx(math.radians(174))


def test_the_feed_forward_is_limited_in_speed_and_in_its_increase() -> None:
    lim = ReferenceLimiter(SPEEDS, accel_m_s2=2.0)
    lim.reset(Pose(0.0, 0.0, 1.5, 0.0))
    out = lim.limit(Pose(0.0, 0.0, 1.5, 0.0), (3.0, 0.0, 0.0), DT)
    assert out.velocity_m_s[0] == pytest.approx(0.2)  # a dt from rest
    lim.reset(Pose(0.0, 0.0, 1.5, 0.0), (0.8, 0.0))
    assert lim.limit(Pose(0.08, 0.0, 1.5, 0.0), (0.0, 0.0, 0.0), DT).velocity_m_s[0] == 0.0  # stopping at once
    with pytest.raises(ValueError):
        ReferenceLimiter(SPEEDS, accel_m_s2=0.0)


def test_a_plan_shift_and_the_motion_together_travel_at_most_v_x() -> None:
    """Issue 12: flying along x at v_x while the plan shifts 0.08 m per 0.1 s along y (a correction flown out at v_x),
    the reference travels at most v_x, not v_x on each axis (seen: a UAV moving to its landing spot at 1.6 m/s). Once
    the shifts stop it reaches the shifted goal."""
    lim = ReferenceLimiter(SPEEDS, accel_m_s2=1.5)
    lim.reset(Pose(0.0, 0.0, 1.5, 0.0), (0.8, 0.0))
    last, goal = Pose(0.0, 0.0, 1.5, 0.0), Pose(4.0, 0.0, 1.5, 0.0)
    for k in range(10):
        lim.shift(0.0, 0.08)
        goal = Pose(goal.x_m, goal.y_m + 0.08, goal.z_m, goal.yaw_rad)
        out = lim.limit(goal, None, DT).pose
        assert math.hypot(out.x_m - last.x_m, out.y_m - last.y_m) <= 0.8 * DT + 1e-9, k
        last = out
    path = _run(lim, goal, 80)
    assert (path[-1].x_m, path[-1].y_m) == pytest.approx((goal.x_m, goal.y_m))
