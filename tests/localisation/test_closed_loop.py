"""Short closed-loop flights in the simulator: the EKF keeps the error small and consistent, dead reckoning drifts."""

from __future__ import annotations

import numpy as np

from benchmarks.ekf_flight import CHI2_2D_2SIGMA, FlightConfig, fly


def test_short_closed_loop_flights_track_truth() -> None:
    # six 40 s lawnmower flights in scenario one with the benchmark's default policy (spin at v_psi,
    # 0.8 m/s cruise, reflex on), the paper's noise; measured: pooled RMSE 0.20 m, median 0.03 m
    results = [fly(FlightConfig(scenario="one", seed=s, duration_s=40.0)) for s in range(6)]
    assert all(r.crashed_by is None for r in results)
    err = np.concatenate([r.ekf[:, :2] - r.truth[:, :2] for r in results])
    dr = np.concatenate([r.dr[:, :2] - r.truth[:, :2] for r in results])
    cov = np.concatenate([r.cov[:, :2, :2] for r in results])
    assert len(err) >= 6 * 390
    norm = np.linalg.norm(err, axis=1)
    rmse = float(np.sqrt(np.mean(norm**2)))
    assert np.median(norm) < 0.06
    assert rmse < 0.30
    m2 = np.einsum("ni,nij,nj->n", err, np.linalg.inv(cov), err)
    assert np.mean(m2 <= CHI2_2D_2SIGMA) > 0.90
    assert np.sqrt(np.mean(np.sum(dr**2, axis=1))) > 5.0 * rmse
