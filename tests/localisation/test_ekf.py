"""The EKF on synthetic cases: ranger updates, gating, max range, odometry prediction, yaw."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.localisation import (
    RANGER_GEOMETRY,
    RANGER_INDEX_BY_ORIENTATION,
    Localiser,
    beam_dirs_enu,
    ranger_index,
)
from companion.world import KnownMap
from tests.localisation.conftest import MAX_R, make_ekf, truth_ranges


def test_ranger_table_matches_mavlink_orientations() -> None:
    assert [g.orientation for g in RANGER_GEOMETRY] == [0, 4, 6, 2, 24, 25]
    assert RANGER_INDEX_BY_ORIENTATION[25] == ranger_index("down") == 5
    d = beam_dirs_enu(0.0, 0.0, math.pi / 2)[0]  # facing north (+y)
    np.testing.assert_allclose(d[ranger_index("forward")], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(d[ranger_index("right")], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(d[ranger_index("left")], [-1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(d[ranger_index("down")], [0, 0, -1], atol=1e-12)


def test_protocol(map_one: KnownMap) -> None:
    assert isinstance(make_ekf(map_one, (0.0, -1.0), math.pi / 2), Localiser)


def test_update_near_wall_pulls_towards_truth_and_shrinks_along_normal_only(map_one: KnownMap) -> None:
    # 1.0 m north of the south wall (y = -2.5), facing north: only the back beam sees anything
    tx, ty, tz, tyaw = 0.0, -1.5, 1.3, math.pi / 2
    ranges = truth_ranges(map_one, tx, ty, tz, tyaw)
    assert ranges[ranger_index("back")] == pytest.approx(1.0, abs=1e-6)
    assert ranges[ranger_index("forward")] == MAX_R
    ekf = make_ekf(map_one, (tx + 0.2, ty + 0.3), tyaw, initial_yaw_sigma_deg=0.5)
    ekf.altitude.initialised = True  # altitude known
    p0 = ekf.covariance
    rec = ekf.update_rangers(0.0, ranges, 0.0, 0.0)
    x, y, _, _ = ekf.pose
    p1 = ekf.covariance
    assert rec.innovations[ranger_index("back")].status == "used"
    assert abs(y - ty) < 0.05  # pulled onto the truth along the wall normal
    assert x == pytest.approx(tx + 0.2, abs=0.02)  # nothing known along the wall
    assert p1[1, 1] < 0.05 * p0[1, 1]
    assert p1[0, 0] == pytest.approx(p0[0, 0], rel=0.05)


def test_gating_rejects_a_peer_in_the_beam(map_one: KnownMap) -> None:
    tx, ty, tz, tyaw = 0.0, -1.5, 1.3, math.pi / 2
    ekf = make_ekf(map_one, (tx, ty), tyaw, initial_yaw_sigma_deg=0.5)
    ekf.altitude.initialised = True
    for k in range(5):  # converge first
        ekf.update_rangers(0.1 * k, truth_ranges(map_one, tx, ty, tz, tyaw), 0.0, 0.0)
    ranges = truth_ranges(map_one, tx, ty, tz, tyaw)
    ranges[ranger_index("back")] = 0.45  # a peer UAV 0.45 m behind, the wall is at 1.0 m
    before = ekf.state
    rec = ekf.update_rangers(1.0, ranges, 0.0, 0.0)
    inn = rec.innovations[ranger_index("back")]
    assert inn.gated and inn.mahalanobis2 > 9.0
    np.testing.assert_allclose(ekf.state, before, atol=1e-9)


def test_max_range_rules(map_one: KnownMap) -> None:
    # hall centre, facing north: forward beam sees nothing within 4 m in truth and in the map
    tx, ty, tz, tyaw = 0.0, -1.5, 1.3, math.pi / 2
    ekf = make_ekf(map_one, (tx, ty), tyaw, initial_yaw_sigma_deg=0.5)
    ekf.altitude.initialised = True
    rec = ekf.update_rangers(0.0, truth_ranges(map_one, tx, ty, tz, tyaw), 0.0, 0.0)
    assert rec.innovations[ranger_index("forward")].status == "max_no_info"
    # the map predicts the south wall 1.0 m behind, the ranger reads max range: a one-sided soft update
    # that the gate rejects when far off, so a max-range reading never drags the estimate through a wall
    ranges = truth_ranges(map_one, tx, ty, tz, tyaw)
    ranges[ranger_index("back")] = MAX_R
    before = ekf.state
    rec = ekf.update_rangers(0.1, ranges, 0.0, 0.0)
    assert rec.innovations[ranger_index("back")].status == "gated"
    np.testing.assert_allclose(ekf.state[:2], before[:2], atol=1e-9)
    # a prediction just short of max range and a max-range reading: soft update outwards
    ekf2 = make_ekf(map_one, (tx, -2.5 + 3.9), tyaw, initial_sigma_m=0.3, initial_yaw_sigma_deg=0.5)
    ekf2.altitude.initialised = True
    ranges = np.full(6, MAX_R)
    ranges[5] = 1.3
    rec = ekf2.update_rangers(0.0, ranges, 0.0, 0.0)
    inn = rec.innovations[ranger_index("back")]
    assert inn.status == "max_soft"
    assert ekf2.pose[1] > -2.5 + 3.9  # pushed away from the wall


def test_prediction_with_rotated_odometry_frame(map_one: KnownMap) -> None:
    # the odometry frame is rotated by 40 deg and offset against the world; the vehicle flies 2 m
    # north-east in the world while turning: the EKF must move the same way, whatever the odometry yaw.
    # (the white random-walk drift model, tau = 0, whose process noise is checked at the end)
    ekf = make_ekf(map_one, (0.0, 0.0), math.radians(45.0), initial_sigma_m=0.01, initial_yaw_sigma_deg=0.1,
                   drift_tau_s=0.0)
    e = math.radians(40.0)  # odometry yaw error (rotation of its frame)
    b = np.array([3.0, -7.0])  # odometry offset, NED
    ce, se = math.cos(e), math.sin(e)
    n_steps = 60
    for k in range(n_steps + 1):
        s = k / n_steps
        p_enu = np.array([2.0, 2.0]) * s / math.sqrt(2.0)  # world track (x, y)
        yaw_enu = math.radians(45.0) + math.radians(30.0) * s
        ned = np.array([p_enu[1], p_enu[0]])
        odom = np.array([ce * ned[0] - se * ned[1], se * ned[0] + ce * ned[1]]) + b
        odom_yaw = (math.pi / 2 - yaw_enu) + e
        ekf.predict_odometry(0.1 * k, odom[0], odom[1], odom_yaw, True)
    x, y, _, yaw = ekf.pose
    assert x == pytest.approx(math.sqrt(2.0), abs=0.01)
    assert y == pytest.approx(math.sqrt(2.0), abs=0.01)
    assert math.degrees(yaw) == pytest.approx(75.0, abs=0.1)
    # process noise grew with the time in the air: 0.2^2 * 6 s on x, y (plus the yaw uncertainty
    # carried into position by F over the 2 m flown); (5 deg)^2 * 6 s on yaw
    p = ekf.covariance
    assert 0.04 * 6.0 < p[0, 0] < 0.04 * 6.0 + math.radians(5.0) ** 2 * 6.0 * 2.0**2
    assert p[2, 2] == pytest.approx(math.radians(0.1) ** 2 + math.radians(5.0) ** 2 * 6.0, rel=0.05)


def test_no_process_noise_on_the_ground(map_one: KnownMap) -> None:
    ekf = make_ekf(map_one, (0.0, 0.0), 0.0)
    p0 = ekf.covariance
    ekf.predict_odometry(0.0, 0.0, 0.0, 0.0, False)
    ekf.predict_odometry(5.0, 0.0, 0.0, 0.0, False)
    np.testing.assert_allclose(ekf.covariance, p0)


def test_yaw_observable_with_two_walls(map_one: KnownMap) -> None:
    # near the south-west corner, heading 45 deg off the walls: four beams on two walls fix x, y and yaw
    tx, ty, tz, tyaw = -4.5, -1.2, 1.3, math.radians(135.0)
    ranges = truth_ranges(map_one, tx, ty, tz, tyaw)
    assert np.sum(ranges[:4] < MAX_R) >= 2
    ekf = make_ekf(map_one, (tx + 0.1, ty - 0.1), tyaw + math.radians(4.0), initial_sigma_m=0.2,
                   initial_yaw_sigma_deg=5.0)
    ekf.altitude.initialised = True
    for k in range(10):
        ekf.update_rangers(0.1 * k, ranges, 0.0, 0.0)
    x, y, _, yaw = ekf.pose
    assert math.degrees(abs(yaw - tyaw)) < 0.5
    assert math.hypot(x - tx, y - ty) < 0.03
    assert math.degrees(math.sqrt(ekf.covariance[2, 2])) < 1.0


def test_altitude_from_down_ranger_over_floor_and_table(map_one: KnownMap) -> None:
    ekf = make_ekf(map_one, (0.0, -1.5), math.pi / 2, z=0.2)
    r = truth_ranges(map_one, 0.0, -1.5, 1.25, math.pi / 2)
    rec = ekf.update_rangers(0.0, r, 0.0, 0.0)
    assert rec.innovations[5].status == "altitude"
    assert ekf.pose[2] == pytest.approx(1.25, abs=1e-6)
    # tilted: the slant range is longer, z is its vertical component
    r = truth_ranges(map_one, 0.0, -1.5, 1.25, math.pi / 2, roll=0.1, pitch=-0.05)
    ekf.update_rangers(0.1, r, 0.1, -0.05)
    assert ekf.pose[2] == pytest.approx(1.25, abs=1e-3)
    # a one-off jump (a surface the estimate does not place below) is held off
    r2 = r.copy()
    r2[5] = 0.4
    rec = ekf.update_rangers(0.2, r2, 0.1, -0.05)
    assert rec.innovations[5].gated and ekf.pose[2] == pytest.approx(1.25, abs=1e-3)


def test_altitude_does_not_run_away_from_a_prior_inside_furniture_or_above_the_ceiling(map_one: KnownMap) -> None:
    # a prior altitude inside the centre table (top 0.75 m), or above the 3 m ceiling: the down ray cast from there
    # measures nothing; z restarts from the floor instead of climbing by the reading every set
    for z0 in (0.5, 31.0):
        ekf = make_ekf(map_one, (-1.0, 4.5), 0.0, z=z0)
        r = truth_ranges(map_one, -3.0, 3.0, 1.5, 0.0)  # the UAV is really over the floor, 1.5 m up
        for k in range(20):
            ekf.update_rangers(0.1 * k, r, 0.0, 0.0)
            assert 0.0 < ekf.pose[2] <= 3.0, (z0, k, ekf.pose[2])
    # over the table with the prior inside it: z is the table top plus the reading at once
    ekf = make_ekf(map_one, (-1.0, 4.5), 0.0, z=0.5)
    ekf.update_rangers(0.0, truth_ranges(map_one, -1.0, 4.5, 1.5, 0.0), 0.0, 0.0)
    assert ekf.pose[2] == pytest.approx(1.5, abs=0.06)


def test_heading_score_prefers_oblique_headings(map_one: KnownMap) -> None:
    ekf = make_ekf(map_one, (-4.5, -1.2), math.radians(90.0), initial_sigma_m=0.2, initial_yaw_sigma_deg=5.0)
    score = ekf.heading_score(np.radians([90.0, 135.0]))
    assert score.shape == (2,)
    assert score[1] < score[0]


def test_markov_blocks_diffusion_and_short_term_correlation() -> None:
    from companion.localisation.ekf import _markov_blocks

    # one step of 0.1 s: the position variance grows ~ sigma_b^2 dt^2 (correlated), far below s^2 dt
    g, phi, qee, qeb, qbb = _markov_blocks(0.1, 0.04, 0.5)
    assert g == pytest.approx(0.1, rel=0.1) and phi == pytest.approx(math.exp(-0.2))
    assert qee < 0.1 * 0.04 * 0.1 and qeb < 0.0 < qbb
    # iterated over 60 s from the stationary prior: Var e -> s^2 (T - tau (1 - exp(-T / tau)))
    f = np.array([[1.0, -g], [0.0, phi]])
    q = np.array([[qee, qeb], [qeb, qbb]])
    p = np.diag([0.0, 0.04 / (2 * 0.5)])
    for _ in range(600):
        p = f @ p @ f.T + q
    assert p[0, 0] == pytest.approx(0.04 * (60.0 - 0.5), rel=1e-3)
    assert p[1, 1] == pytest.approx(0.04, rel=1e-3)


def test_drift_rate_state_observed_through_rangers(map_one: KnownMap) -> None:
    # hovering in the south-west corner, heading 45 deg off both walls, while the odometry creeps at a
    # constant 0.1 m/s north-east: the rate states converge on it and the position stays on the truth
    # (the pure Gauss-Markov model: the default white floor takes part of a constant drift as position noise)
    tx, ty, tz, tyaw = -4.5, -1.2, 1.3, math.radians(135.0)
    ekf = make_ekf(map_one, (tx, ty), tyaw, initial_sigma_m=0.05, initial_yaw_sigma_deg=1.0, drift_tau_s=0.5,
                   drift_white_frac=0.0)
    ekf.altitude.initialised = True
    ranges = truth_ranges(map_one, tx, ty, tz, tyaw)
    yaw_ned = math.pi / 2 - tyaw
    for k in range(31):
        t = k / 30.0 * 3.0  # 3 s, odometry at 10 Hz here
        ekf.predict_odometry(t, 0.1 * t, 0.1 * t, yaw_ned, True)  # drift in n and e: world (x, y) = (e, n)
        ekf.update_rangers(t, ranges, 0.0, 0.0)
    b = ekf.drift_rate
    assert b[0] == pytest.approx(0.1, abs=0.03) and b[1] == pytest.approx(0.1, abs=0.03)
    x, y, _, _ = ekf.pose
    assert math.hypot(x - tx, y - ty) < 0.02
    assert ekf.covariance.shape == (3, 3) and ekf.full_covariance.shape == (6, 6)


def test_filter_core_predict_and_joseph_update_are_the_kalman_equations() -> None:
    # predict: P' = F P F^T + Q. Update against the information form, an independent statement of the same
    # filter: P+^-1 = P^-1 + H^T R^-1 H and x+ = x + P+ H^T R^-1 (z - h(x)); the Joseph form must agree with it
    # and keep P symmetric
    from companion.localisation.ekf import _OdometryEKF

    rng = np.random.default_rng(4)
    ekf = _OdometryEKF()
    a = rng.normal(size=(6, 6))
    ekf.P = a @ a.T + np.eye(6)
    for _ in range(50):
        f = np.eye(6) + 0.05 * rng.normal(size=(6, 6))
        q = np.diag(rng.uniform(1e-4, 1e-2, 6))
        u = np.r_[rng.normal(0, 0.1, 3), rng.uniform(0, 1, 2), rng.uniform(0.5, 1.0, 2)]
        p0 = ekf.P.copy()
        ekf.F, ekf.Q = f, q
        ekf.predict(u)
        np.testing.assert_allclose(ekf.P, np.einsum("ij,jk,lk->il", f, p0, f) + q, rtol=1e-12, atol=1e-14)
        h = np.zeros((1, 6))
        h[0, :3] = rng.normal(size=3)
        z, hx, r = np.array([[rng.normal()]]), np.array([[rng.normal()]]), np.array([[rng.uniform(1e-3, 0.1)]])
        x_prior, p_prior = ekf.x.copy(), ekf.P.copy()
        ekf.update(z, h, hx, r)
        p_info = np.linalg.inv(np.linalg.inv(p_prior) + h.T @ np.linalg.inv(r) @ h)
        np.testing.assert_allclose(ekf.P, p_info, rtol=1e-8, atol=1e-10)
        np.testing.assert_allclose(ekf.x, x_prior + p_info @ h.T @ np.linalg.inv(r) @ (z - hx), rtol=1e-8, atol=1e-10)
        np.testing.assert_allclose(ekf.P, ekf.P.T, rtol=0.0, atol=1e-12)
