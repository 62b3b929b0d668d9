"""The rangers' field of view (BeamFan): the nearest return over a fan, as the sensor and the range models read it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.config import LocalisationConfig
from companion.world import MODEL_FAN, VL53L1X_FOV_DEG, BeamFan, KnownMap
from sitl_harness.sensors import RANGERS, TRUTH_FAN, RangerArray

WALL_X_M = 2.0


def wall_raycast(origins_m: np.ndarray, directions: np.ndarray, max_range_m: float) -> np.ndarray:
    """A flat wall x = WALL_X_M, exactly: t = (x_w - o_x) / d_x for unit d heading for it."""
    d = directions / np.linalg.norm(directions, axis=1, keepdims=True)
    with np.errstate(divide="ignore"):
        t = np.where(d[:, 0] > 0.0, (WALL_X_M - origins_m[:, 0]) / d[:, 0], np.inf)
    return np.minimum(t, max_range_m)


@pytest.mark.parametrize("incidence_deg", [0.0, 10.0, 30.0, 45.0])
def test_a_flat_wall_reads_its_nearest_return_over_the_fan(incidence_deg: float) -> None:
    a = math.radians(incidence_deg)
    o, d = np.zeros((1, 3)), np.array([[math.cos(a), math.sin(a), 0.0]])
    nearest_offset = min(abs(a - off) for off in BeamFan(27.0, 7).offsets_rad())
    assert BeamFan(27.0, 7).cast(wall_raycast, o, d, 4.0)[0] == pytest.approx(WALL_X_M / math.cos(nearest_offset))
    assert BeamFan(0.0, 1).cast(wall_raycast, o, d, 4.0)[0] == pytest.approx(WALL_X_M / math.cos(a))
    if incidence_deg == 45.0:  # 17 % shorter than the axis: the edge ray is 31.5 deg off the normal
        assert BeamFan(27.0, 7).cast(wall_raycast, o, d, 4.0)[0] / (WALL_X_M / math.cos(a)) == pytest.approx(
            math.cos(a) / math.cos(math.radians(31.5)))


def test_the_fan_spans_the_field_of_view_about_the_vertical() -> None:
    fan = BeamFan(VL53L1X_FOV_DEG, 5)
    subs = fan.sub_rays(np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]))
    assert subs.shape == (2, 5, 3)
    yaw = np.degrees(np.arctan2(subs[0, :, 1], subs[0, :, 0]))
    assert yaw == pytest.approx([-13.5, -6.75, 0.0, 6.75, 13.5])
    assert np.linalg.norm(subs[0], axis=1) == pytest.approx(1.0)
    assert subs[1] == pytest.approx(np.repeat([[0.0, 0.0, 1.0]], 5, axis=0))  # an up or down beam stays one ray


def test_single_fans_and_bad_fans() -> None:
    assert BeamFan(0.0, 7).single and BeamFan(27.0, 1).single and not MODEL_FAN.single
    assert BeamFan(0.0, 1).bind(wall_raycast) is wall_raycast
    with pytest.raises(ValueError, match="odd"):
        BeamFan(27.0, 4)
    with pytest.raises(ValueError, match="fov_deg"):
        BeamFan(-1.0, 3)


def test_the_companions_default_range_model_is_the_fan() -> None:
    loc = LocalisationConfig()
    assert BeamFan(loc.ranger_fov_deg, loc.ranger_fan_rays) == MODEL_FAN
    assert MODEL_FAN.fov_deg == TRUTH_FAN.fov_deg == VL53L1X_FOV_DEG


def _facing_north(rangers: RangerArray, x_m: float, y_m: float, others_ned_m: np.ndarray | None = None) -> float:
    """The forward reading of a UAV at (x, y, 1 m) facing north (NED yaw 0)."""
    others = np.zeros((0, 3)) if others_ned_m is None else others_ned_m
    r = rangers.read(np.array([y_m, x_m, -1.0]), np.eye(3), others, np.random.default_rng(0))
    return float(r[[s.name for s in RANGERS].index("forward")])


def test_a_pillar_edge_beside_the_axis_is_seen_by_the_fan_not_by_a_single_ray(map_one: KnownMap,
                                                                             scenario_one) -> None:
    pillar = next(b for b in scenario_one.boxes if b.name == "pillar_sw")
    x = pillar.max_m[0] + 0.15  # the pillar's east face 0.15 m west of the forward axis
    y = pillar.min_m[1] - 1.0
    single = RangerArray(map_one, ranger_noise_m=0.0, fan=BeamFan(0.0, 1))
    fan = RangerArray(map_one, ranger_noise_m=0.0)
    assert _facing_north(single, x, y) > 2.0
    assert _facing_north(fan, x, y) == pytest.approx(1.0, abs=0.07)  # its south face, 1 m ahead


def test_a_peer_beside_the_axis_is_seen_by_the_fan(map_one: KnownMap) -> None:
    peer = np.array([[1.0, 0.2, -1.0]])  # 1 m north, 0.2 m east: outside a single ray's 0.15 m
    assert _facing_north(RangerArray(map_one, ranger_noise_m=0.0, fan=BeamFan(0.0, 1)), 0.0, 0.0, peer) > 1.5
    assert _facing_north(RangerArray(map_one, ranger_noise_m=0.0), 0.0, 0.0, peer) < 1.0


def test_the_companions_model_matches_the_sensor(map_two: KnownMap) -> None:
    """MODEL_FAN's 3 rays against the simulator's 7, from 400 free poses of scenario two: the prediction error
    the updates see, against the 0.03 m they allow."""
    rng = np.random.default_rng(1)
    o = rng.uniform([-9.0, -2.0, 1.0], [9.0, 12.0, 2.0], size=(1200, 3))
    o = o[map_two.clearance_at(o) > 0.3][:400]
    a = rng.uniform(-math.pi, math.pi, len(o))
    d = np.column_stack([np.cos(a), np.sin(a), np.zeros(len(o))])
    model = MODEL_FAN.cast(map_two.raycast_batch, o, d, 4.0)
    truth = TRUTH_FAN.cast(map_two.raycast_batch, o, d, 4.0)
    err = np.abs(model - truth)[truth < 4.0]
    assert np.all(model >= truth - 1e-9)  # fewer rays never see nearer
    assert np.median(err) < 0.01 and np.mean(err < 0.05) > 0.9
