"""The scan-window relocaliser and the lock-out recovery, through the filter that runs them; the flat names of
their configuration."""

from __future__ import annotations

import math
from dataclasses import fields

import numpy as np

from companion.frames import wrap_pi
from companion.localisation import EkfConfig, RelocaliserConfig
from companion.localisation.relocaliser import FLAT_KEYS
from companion.world import KnownMap
from tests.localisation.conftest import MAX_R, hover, make_ekf

#: The relocaliser's fields as EkfConfig held them, flat, before the relocaliser got its own configuration.
FLAT_DEFAULTS = {
    "reloc": True, "reloc_window": 10, "reloc_sigma_m": 0.2, "reloc_yaw_sigma_deg": 6.0, "reloc_every": 2,
    "reloc_bad_readings": 2, "reloc_span_sigma": 3.0, "reloc_span_m": (0.1, 1.2), "reloc_span_yaw_deg": (3.0, 25.0),
    "reloc_robust_m": 0.1, "reloc_cap_m": 0.25, "reloc_margin": 9.0, "reloc_cov_scale": 1.0, "reloc_chain_frac": 0.0,
    "reloc_rate_steps": 1, "reloc_confirm_mahal": 2.0, "reloc_confirm_s": 0.5, "reloc_confirm_tol": (0.1, 2.0),
    "reloc_rate_sigmas": 1.0, "lockout_sets": 3, "lockout_inflate": 4.0, "lockout_max_sigma_m": 1.0,
}


def test_every_flat_name_of_before_the_split_sets_the_same_default_and_field() -> None:
    flat = EkfConfig().flat()
    assert {k: flat[k] for k in FLAT_DEFAULTS} == FLAT_DEFAULTS
    assert set(FLAT_KEYS) == set(FLAT_DEFAULTS) and len(FLAT_KEYS) == len(fields(RelocaliserConfig))
    cfg = EkfConfig.from_flat(reloc=False, reloc_window=4, reloc_span_m=(0.2, 0.8), lockout_sets=5, gate_sigma=2.0)
    assert cfg.reloc == RelocaliserConfig(enabled=False, window=4, span_m=(0.2, 0.8), lockout_sets=5)
    assert cfg.gate_sigma == 2.0 and EkfConfig.from_flat(**cfg.flat()) == cfg


def test_bench_ekf_overrides_the_relocaliser_by_its_flat_names() -> None:
    from benchmarks.bench_ekf import _ekf_config

    cfg = _ekf_config(0.02, ["reloc=false", "reloc_window=5", "reloc_span_m=0.2,0.9", "lockout_inflate=2",
                             "ranger_sigma_m=0.05", "drift_tau_s=0"])
    assert cfg.reloc == RelocaliserConfig(enabled=False, window=5, span_m=(0.2, 0.9), lockout_inflate=2.0)
    assert cfg.ranger_sigma_m == 0.05 and cfg.drift_tau_s == 0.0
    assert _ekf_config(0.02, []) == EkfConfig(ranger_sigma_m=0.02)


def test_lockout_recovery_from_a_wrong_confident_start(map_one: KnownMap) -> None:
    # near the south-west corner, oblique to both walls; the filter starts 0.78 m and 6 deg off with a
    # wrongly small covariance (sigma 5 cm, 1 deg): the gate rejects the true readings (lock-out) until
    # the covariance is widened and the scan-window search re-localises
    truth = (-4.6, -1.4, 1.3, math.radians(30.0))
    ekf = make_ekf(map_one, (truth[0] + 0.55, truth[1] + 0.55), truth[3] + math.radians(6.0),
                   initial_sigma_m=0.05, initial_yaw_sigma_deg=1.0)
    ekf.altitude.initialised = True
    hover(ekf, map_one, truth, 10.0, np.random.default_rng(3))
    x, y, _, yaw = ekf.pose
    assert math.hypot(x - truth[0], y - truth[1]) < 0.1
    assert abs(math.degrees(wrap_pi(yaw - truth[3] - math.radians(30.0) * (299 / 30.0)))) < 3.0
    e = np.array([x - truth[0], y - truth[1]])
    assert e @ np.linalg.solve(ekf.covariance[:2, :2], e) < 9.0  # and the covariance covers the error


def test_relocaliser_refuses_an_ambiguous_jump(map_one: KnownMap) -> None:
    # in the open (only max-range readings): nothing to match, the search must never move the estimate
    truth = (0.0, 3.8, 1.3, math.radians(90.0))
    ekf = make_ekf(map_one, (0.3, 3.8), truth[3], initial_sigma_m=0.5)
    ekf.altitude.initialised = True
    ekf.relocaliser._window = []
    for k in range(12):
        ranges = np.full(6, MAX_R)
        ranges[5] = 1.3
        ekf.update_rangers(0.1 * k, ranges, 0.0, 0.0)
    assert not ekf.relocalise(wide=True)


def test_relocaliser_window_profiles_the_odometry_yaw_drift_rate(map_one: KnownMap) -> None:
    # hovering and spinning near the south-west corner while the odometry yaw drifts at a constant 6 deg/s
    # (NED): the window chained by that odometry fits the truth only with the drift rate as a nuisance
    truth = (-4.6, -1.4, 1.3, math.radians(30.0))
    b = math.radians(6.0)
    ekf = make_ekf(map_one, truth[:2], truth[3], initial_sigma_m=0.05, initial_yaw_sigma_deg=1.0, reloc=True,
                   reloc_sigma_m=10.0, reloc_yaw_sigma_deg=90.0, reloc_bad_readings=99,  # no trigger: window only
                   reloc_rate_steps=3)
    ekf.altitude.initialised = True
    hover(ekf, map_one, truth, 31 / 30, None, yaw_drift_rad_s=b)  # 31 odometry samples, 11 ranger sets
    assert len(ekf.relocaliser._window) == ekf.config.reloc.window
    x_true = np.array([[truth[0], truth[1], wrap_pi(truth[3] + math.radians(30.0))]])
    p_inv = np.eye(3)
    reloc = ekf.relocaliser
    c_true, c_zero, c_wrong = (float(reloc._scan_cost(x_true, x_true[0], p_inv, ekf.pose[2], np.array([r]))[0])
                               for r in (b, 0.0, -b))
    assert c_true < c_zero < c_wrong
    assert c_true - float((b / math.radians(ekf.config.odom_drift_yaw_sigma_deg)) ** 2) < 1.0
    np.testing.assert_allclose(ekf.relocaliser._rate_grid(), np.radians([-5.0, 0.0, 5.0]))
    one = make_ekf(map_one, truth[:2], truth[3])  # default: no rate dimension
    np.testing.assert_array_equal(one.relocaliser._rate_grid(), [0.0])


def test_large_relocalisation_jump_needs_a_second_search(map_one: KnownMap) -> None:
    ekf = make_ekf(map_one, (0.0, 0.0), 0.0, initial_sigma_m=0.1, initial_yaw_sigma_deg=2.0)
    ekf.predict_odometry(0.0, 0.0, 0.0, math.pi / 2, True)
    p_inv = np.linalg.inv(ekf.covariance)
    step = np.array([0.05, 0.05, math.radians(1.0)])
    small = np.array([0.1, 0.0, 0.0])  # 1 sigma: taken at once
    assert ekf.relocaliser._confirmed(small, small, p_inv, step, ekf._odom)
    big = np.array([0.5, 0.0, math.radians(8.0)])  # 5 sigma: held as a candidate
    assert not ekf.relocaliser._confirmed(big, big, p_inv, step, ekf._odom)
    other = np.array([-0.5, 0.3, 0.0])  # the next search disagrees: the new one becomes the candidate
    assert not ekf.relocaliser._confirmed(other, other, p_inv, step, ekf._odom)
    # the vehicle flies 0.3 m north (odometry north = world +y here); the same place found again: taken
    ekf.predict_odometry(0.1, 0.3, 0.0, math.pi / 2, True)
    again = other + np.array([0.0, 0.3, 0.0])
    assert ekf.relocaliser._confirmed(again, again, p_inv, step, ekf._odom)
    assert ekf.relocaliser._candidate is None
    # a candidate too old expires
    assert not ekf.relocaliser._confirmed(big, big, p_inv, step, ekf._odom)
    ekf.predict_odometry(1.0, 0.3, 0.0, math.pi / 2, True)
    assert not ekf.relocaliser._confirmed(big, big, p_inv, step, ekf._odom)


def test_relocalisation_keeps_the_drift_rate_estimate(map_one: KnownMap) -> None:
    # the scan window is filled while hovering, spinning, near the south-west corner; the estimate is then put
    # 0.3 m off with a drift-rate estimate in the state: the search jumps back to the truth and replaces the
    # pose and its covariance, but the odometry's drift rate does not change because the pose estimate jumped
    truth = (-4.6, -1.4, 1.3, math.radians(30.0))
    ekf = make_ekf(map_one, truth[:2], truth[3], initial_sigma_m=0.05, initial_yaw_sigma_deg=1.0, drift_tau_s=0.5,
                   reloc_sigma_m=10.0, reloc_yaw_sigma_deg=90.0, reloc_bad_readings=99,  # no trigger: window only
                   reloc_confirm_mahal=10.0)
    ekf.altitude.initialised = True
    hover(ekf, map_one, truth, 31 / 30, None)
    rates = np.array([0.08, -0.05, math.radians(2.0)])
    ekf._ekf.x[:2, 0] += (0.3, -0.2)
    ekf._ekf.x[3:, 0] = rates
    ekf._ekf.P[:3, :3] = np.diag([0.15**2, 0.15**2, math.radians(2.0) ** 2])
    ekf._ekf.P[:3, 3:] = ekf._ekf.P[3:, :3] = 0.001
    p_rates = ekf.full_covariance[3:, 3:]
    assert ekf.relocalise()
    x, y, _, _ = ekf.pose
    assert math.hypot(x - truth[0], y - truth[1]) < 0.1
    np.testing.assert_allclose(ekf.drift_rate, rates)
    np.testing.assert_allclose(ekf.full_covariance[3:, 3:], p_rates)
    np.testing.assert_array_equal(ekf.full_covariance[:3, 3:], 0.0)
