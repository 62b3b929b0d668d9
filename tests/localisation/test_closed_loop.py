"""A short closed-loop flight in the simulator: the EKF keeps the error bounded, dead reckoning drifts."""

from __future__ import annotations

import numpy as np

from benchmarks.bench_ekf import FlightConfig, fly


def test_short_closed_loop_flight_beats_dead_reckoning() -> None:
    r = fly(FlightConfig(scenario="one", seed=3, duration_s=40.0))
    assert r.crashed_by is None
    err = np.linalg.norm(r.ekf[:, :2] - r.truth[:, :2], axis=1)
    dr = np.linalg.norm(r.dr[:, :2] - r.truth[:, :2], axis=1)
    assert len(err) > 300
    # the bound is loose on purpose: see the benchmark for the figures (the EKF is not yet at its goals)
    assert np.median(err) < 0.3
    assert np.sqrt(np.mean(dr**2)) > 2.0 * np.sqrt(np.mean(err**2))
