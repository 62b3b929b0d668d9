"""How the plan follows the estimate (PlanTracker.follow): a converged estimate's corrections are flown, a
relocalisation never, and a converging estimate's only through its drift-rate states."""

from __future__ import annotations

import math

import pytest

from companion.actions import ActionSpeeds, Pose
from companion.tracking import CORRECTION_SIGMA_M, PlanTracker

DT_S = 0.1


def _tracker() -> PlanTracker:
    t = PlanTracker(ActionSpeeds(), brake_m_s2=1.5)
    t.reset(Pose(0.0, 0.0, 1.5, 0.0))
    return t


def _step(t: PlanTracker, est_x_m: float, sigma_m: float, drift_m_s: tuple[float, float] = (0.0, 0.0)) -> None:
    """One step with the odometry still at the origin (yaw 0, aligned with the world) and the estimate at x."""
    t.follow(Pose(est_x_m, 0.0, 1.5, 0.0), Pose(0.0, 0.0, 1.5, 0.0), True, sigma_m, DT_S, drift_m_s)


def test_a_converged_estimate_that_sees_the_aircraft_creep_flies_it_back() -> None:
    """The estimate moves 3 cm east while the odometry reads still: the aircraft crept east, the plan goes 3 cm
    west (within v_x dt)."""
    t = _tracker()
    _step(t, 0.0, 0.1)
    _step(t, 0.03, 0.1)
    assert t.shift_m == pytest.approx((-0.03, 0.0))


def test_a_relocalisation_is_never_flown() -> None:
    t = _tracker()
    _step(t, 0.0, 0.1)
    _step(t, 0.5, 0.1)
    assert t.shift_m == (0.0, 0.0)


def test_a_converging_estimate_flies_only_its_drift_rate() -> None:
    """sigma above CORRECTION_SIGMA_M: the mean's 10 cm move is the estimate finding the truth, not the aircraft
    moving, and is not flown; the drift rate the localiser holds (the odometry reads 0.2 m/s east more than the
    motion: the aircraft creeps west) is, as 0.2 m/s east."""
    t = _tracker()
    _step(t, 0.0, CORRECTION_SIGMA_M + 0.2)
    _step(t, 0.1, CORRECTION_SIGMA_M + 0.2)
    assert t.shift_m == (0.0, 0.0)
    _step(t, 0.1, CORRECTION_SIGMA_M + 0.2, drift_m_s=(0.2, 0.0))
    assert t.shift_m == pytest.approx((0.2 * DT_S, 0.0))


def test_the_drift_rate_is_turned_into_the_odometry_frame() -> None:
    """The odometry's yaw reads 90 deg more than the estimate's: a world drift east is odometry north."""
    t = _tracker()
    for _ in range(2):
        t.follow(Pose(0.0, 0.0, 1.5, 0.0), Pose(0.0, 0.0, 1.5, math.pi / 2), True, 1.0, DT_S, (0.2, 0.0))
    assert t.shift_m == pytest.approx((0.0, 0.2 * DT_S), abs=1e-12)


def test_a_move_to_a_world_point_flies_no_correction_twice() -> None:
    """A 0.25 m correction is queued (flown at v_x dt a step); the move to a world point, mapped through the
    corrected estimate, already counts it: once mapped, nothing more of it is flown."""
    t = _tracker()
    _step(t, 0.0, 0.1)
    _step(t, 0.25, 0.1)
    assert t.shift_m[0] == pytest.approx(-0.08)  # v_x dt of the 0.25 m; 0.17 m still queued
    goal = t.to_odom(Pose(1.0, 0.0, 1.5, 0.0), Pose(0.25, 0.0, 1.5, 0.0), Pose(0.0, 0.0, 1.5, 0.0))
    assert (goal.x_m, goal.y_m) == pytest.approx((0.75, 0.0))
    _step(t, 0.25, 0.1)
    assert t.shift_m == (0.0, 0.0)


def test_the_commanded_velocity_counts_the_references_lead() -> None:
    """A reference 0.3 m ahead of the UAV, moving at 0.8 m/s: the autopilot commands 0.8 + 0.95 * 0.3 m/s."""
    t = _tracker()
    t.limiter.reset(Pose(0.08, 0.0, 1.5, 0.0), (0.8, 0.0))
    vx, vy = t.commanded_velocity_m_s(Pose(-0.22, 0.0, 1.5, 0.0), 0.95)
    assert vx == pytest.approx(0.8 + 0.95 * 0.3) and vy == pytest.approx(0.0)


def test_what_the_airframe_carries_into_the_next_action() -> None:
    """Flying east at 0.8 m/s with the reference 0.2 m ahead: the next action starts 0.2 m on, and a stop ends 0.2
    + 0.8^2 / (2 * 1.5) = 0.41 m on. Off the reference (more than PLAN_TRACK_M), the odometry's own velocity is
    braked from where the UAV is. Turned into a frame 90 deg on, east becomes north."""
    t = _tracker()
    t.limiter.reset(Pose(0.0, 0.0, 1.5, 0.0), (0.8, 0.0))
    t.setpoint(Pose(0.08, 0.0, 1.5, 0.0), (0.8, 0.0, 0.0), DT_S)
    carried = t.carried(Pose(-0.12, 0.0, 1.5, 0.0), (0.7, 0.0, 0.0))
    assert carried.start_xy_m == pytest.approx((0.2, 0.0))
    assert carried.stop_xy_m == pytest.approx((0.2 + 0.8**2 / 3.0, 0.0))
    far = t.carried(Pose(-1.0, 0.0, 1.5, 0.0), (0.6, 0.0, 0.0))
    assert far.start_xy_m == (0.0, 0.0) and far.stop_xy_m == pytest.approx((0.6**2 / 3.0, 0.0))
    north = carried.rotated(math.pi / 2)
    assert north.start_xy_m == pytest.approx((0.0, 0.2)) and north.stop_xy_m == pytest.approx((0.0, 0.41333), abs=1e-4)
