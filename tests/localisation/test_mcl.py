"""Monte Carlo localisation on synthetic cases: convergence, honest spread, an unmodelled return, determinism."""

from __future__ import annotations

import math

import numpy as np

from companion.localisation import Localiser, ranger_index
from companion.localisation.mcl import MclConfig, ParticleLocaliser
from companion.world import KnownMap
from tests.localisation.conftest import MAX_R, truth_ranges


def hover(mcl: ParticleLocaliser, km: KnownMap, truth: tuple[float, float, float, float], seconds: float) -> None:
    """Hover in the air at the true pose: odometry still (30 Hz), rangers at 10 Hz."""
    x, y, z, yaw = truth
    for k in range(round(seconds * 30)):
        t = k / 30.0
        mcl.predict_odometry(t, 0.0, 0.0, math.pi / 2 - yaw, in_air=True)
        if k % 3 == 0:
            mcl.update_rangers(t, truth_ranges(km, x, y, z, yaw), 0.0, 0.0)


def test_protocol(map_one: KnownMap) -> None:
    assert isinstance(ParticleLocaliser(map_one, (0.0, -1.0), math.pi / 2), Localiser)


def test_converges_in_a_corner_from_the_papers_initial_error(map_one: KnownMap) -> None:
    """Near the south-west corner, 45 deg off the walls (four beams on two walls fix x, y and yaw): from a start
    0.4 m and 3 deg off with sigma 0.5 m, two seconds of hover put the mean within 0.1 m and 2 deg, and the spread
    says so."""
    truth = (-4.5, -1.2, 1.3, math.radians(135.0))
    mcl = ParticleLocaliser(map_one, (truth[0] + 0.3, truth[1] - 0.25), truth[3] + math.radians(3.0), 1.3,
                            MclConfig(seed=1))
    hover(mcl, map_one, truth, 2.0)
    x, y, _, yaw = mcl.pose
    assert math.hypot(x - truth[0], y - truth[1]) < 0.1
    assert math.degrees(abs(yaw - truth[3])) < 2.0
    assert math.sqrt(float(np.linalg.eigvalsh(mcl.covariance[:2, :2])[-1])) < 0.15


def test_the_spread_stays_wide_where_the_rangers_see_nothing(map_one: KnownMap) -> None:
    """Where no beam has a return, nothing fixes the pose: the particles keep (and grow) their spread, so that the
    planner's margins under the estimate's uncertainty stay honest."""
    km = map_one
    truth = (-2.5, 5.0, 1.3, math.radians(45.0))  # every horizontal ranger reads max range here, its fan too
    assert np.all(truth_ranges(km, *truth)[:4] >= MAX_R - 1e-6)
    mcl = ParticleLocaliser(km, truth[:2], truth[3], 1.3, MclConfig(seed=2))
    hover(mcl, km, truth, 3.0)
    assert math.sqrt(float(np.linalg.eigvalsh(mcl.covariance[:2, :2])[-1])) > 0.4


def test_an_unmodelled_short_return_does_not_move_a_converged_estimate(map_one: KnownMap) -> None:
    """A peer 0.45 m behind where the map has the wall at 1 m: the estimate moves by less than 3 cm."""
    truth = (-4.5, -1.2, 1.3, math.radians(135.0))
    mcl = ParticleLocaliser(map_one, truth[:2], truth[3], 1.3, MclConfig(seed=3, initial_sigma_m=0.1))
    hover(mcl, map_one, truth, 1.0)
    before = np.array(mcl.pose[:2])
    ranges = truth_ranges(map_one, *truth)
    ranges[ranger_index("back")] = 0.45
    for k in range(5):
        mcl.update_rangers(1.0 + 0.1 * k, ranges, 0.0, 0.0)
    assert np.linalg.norm(np.array(mcl.pose[:2]) - before) < 0.03


def test_the_same_seed_gives_the_same_estimate(map_one: KnownMap) -> None:
    truth = (-4.5, -1.2, 1.3, math.radians(135.0))
    poses = []
    for seed in (7, 7, 8):
        mcl = ParticleLocaliser(map_one, (truth[0] + 0.3, truth[1]), truth[3], 1.3, MclConfig(seed=seed))
        hover(mcl, map_one, truth, 0.5)
        poses.append(mcl.pose)
    assert poses[0] == poses[1] != poses[2]


def test_a_cloud_that_misses_the_true_pose_recovers(map_one: KnownMap) -> None:
    """A tight cloud 0.58 m and 35 deg off the truth (the true pose outside it: a wrong face taken for the right
    one) finds the truth within 3 s of hover on every seed, by the particles drawn afresh; without them
    (``inject_max_frac = 0``) some seeds stay on the wrong heading."""
    truth = (-4.5, -1.2, 1.3, math.radians(135.0))

    def final_error(seed: int, inject_max_frac: float) -> tuple[float, float]:
        cfg = MclConfig(seed=seed, initial_sigma_m=0.05, initial_yaw_sigma_deg=1.0, inject_max_frac=inject_max_frac)
        mcl = ParticleLocaliser(map_one, (truth[0] + 0.5, truth[1] - 0.3), truth[3] - math.radians(35.0), 1.3, cfg)
        hover(mcl, map_one, truth, 3.0)
        x, y, _, yaw = mcl.pose
        return math.hypot(x - truth[0], y - truth[1]), abs(math.degrees(yaw - truth[3]))

    recovered = [final_error(seed, MclConfig.inject_max_frac) for seed in range(1, 7)]
    assert all(e < 0.15 and yaw < 5.0 for e, yaw in recovered), recovered
    stuck = [final_error(seed, 0.0) for seed in range(1, 7)]
    assert any(yaw > 15.0 for _, yaw in stuck), stuck
