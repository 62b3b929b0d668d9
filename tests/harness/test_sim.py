"""The simulated world in-process: rangers, odometry drift statistics, collisions, determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.world import KnownMap, load_scenario
from sitl_harness.flightstack import SetpointTarget
from sitl_harness.sensors import RANGERS, OdometryNoise, RangerArray
from sitl_harness.sim import SimConfig, Simulation
from tests.conftest import SCENARIO_ONE

SCENARIO = load_scenario(SCENARIO_ONE)
MAP = KnownMap(SCENARIO)


def _rot(yaw_ned_rad: float) -> np.ndarray:
    c, s = math.cos(yaw_ned_rad), math.sin(yaw_ned_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _box(name: str):
    return next(b for b in SCENARIO.boxes if b.name == name)


@pytest.mark.parametrize("noise_m", [0.0, 0.02])
def test_rangers_read_a_known_pillar_and_max_range_beyond(noise_m: float) -> None:
    pillar = _box("pillar_sw")
    x = (pillar.min_m[0] + pillar.max_m[0]) / 2
    y = pillar.min_m[1] - 1.3
    z = 1.0
    rangers = RangerArray(MAP, ranger_max_m=4.0, ranger_noise_m=noise_m)
    rng = np.random.default_rng(3)
    # facing north (NED yaw 0): forward sees the pillar's south face, down sees the floor, up the ceiling
    pos_ned = np.array([y, x, -z])
    reads = np.array([rangers.read(pos_ned, _rot(0.0), np.zeros((0, 3)), rng) for _ in range(50)])
    names = [r.name for r in RANGERS]
    fwd, up, down = reads[:, names.index("forward")], reads[:, names.index("up")], reads[:, names.index("down")]
    assert np.mean(fwd) == pytest.approx(pillar.min_m[1] - y, abs=0.03 + 4 * noise_m / math.sqrt(50))
    assert np.all(np.abs(fwd - (pillar.min_m[1] - y)) < 0.05 + 5 * noise_m)
    assert np.all(down == pytest.approx(z, abs=1e-9))  # the altitude ranger is exact
    assert np.mean(up) == pytest.approx(SCENARIO.hall.ceiling_m - z, abs=0.03 + 4 * noise_m)
    if noise_m:
        assert np.std(fwd) == pytest.approx(noise_m, rel=0.35)
    # turned to face east (NED yaw 90 deg) with nothing within 4 m east of the pillar row: max range
    far = RangerArray(MAP, ranger_max_m=1.0, ranger_noise_m=noise_m)
    r = far.read(pos_ned, _rot(math.pi / 2), np.zeros((0, 3)), rng)
    assert r[names.index("forward")] == 1.0  # beyond max range reads max range exactly


def test_rangers_see_another_uav() -> None:
    rangers = RangerArray(MAP, ranger_max_m=4.0, ranger_noise_m=0.0, uav_radius_m=0.15)
    own = np.array([0.0, 0.0, -1.0])
    peer = np.array([[1.0, 0.0, -1.0]])  # 1 m north
    r = rangers.read(own, _rot(0.0), peer, np.random.default_rng(0))
    assert r[0] == pytest.approx(0.85, abs=1e-6)


def _fly(sim: Simulation, seconds: float, in_air_s: list[float]) -> None:
    n = round(seconds / sim.dt_s)
    for _ in range(n):
        sim.step()
        for i, v in enumerate(sim.vehicles):
            if not v.state.on_ground:
                in_air_s[i] += sim.dt_s


def test_odometry_drift_has_the_configured_statistics_over_seeded_flights() -> None:
    noise = OdometryNoise(initial_sigma_m=0.5, drift_sigma_m=0.2, drift_yaw_sigma_deg=5.0)
    init, drift, yaw = [], [], []
    for seed in range(40):
        sim = Simulation(SCENARIO, 1, SimConfig(odometry=noise, physics="python"), seed=seed, known_map=MAP)
        v = sim.vehicles[0]
        n0, e0, _ = v.state.pos_ned_m
        nav = v.nav()
        err0 = np.array([nav.n_m - (n0 - v.start_ned_m[0]), nav.e_m - (e0 - v.start_ned_m[1])])
        init.extend(err0)
        v.fs.params.set("MIS_TAKEOFF_ALT", 1.0)
        v.fs.arm()
        v.fs.takeoff(v.nav())
        in_air = [0.0]
        _fly(sim, 12.0, in_air)
        n, e, _ = v.state.pos_ned_m
        nav = v.nav()
        err = np.array([nav.n_m - (n - v.start_ned_m[0]), nav.e_m - (e - v.start_ned_m[1])])
        drift.extend((err - err0) / math.sqrt(in_air[0]))
        yaw.append(math.degrees(math.remainder(nav.yaw_rad - v.state.euler_rad[2], 2 * math.pi)) / math.sqrt(in_air[0]))
    assert np.std(init) == pytest.approx(0.5, rel=0.25)
    assert abs(np.mean(init)) < 0.2
    assert np.std(drift) == pytest.approx(0.2, rel=0.3)  # m per sqrt(s) of flight
    assert np.std(yaw) == pytest.approx(5.0, rel=0.3)  # deg per sqrt(s) of flight


def test_no_drift_on_the_ground() -> None:
    sim = Simulation(SCENARIO, 1, SimConfig(physics="python"), seed=1, known_map=MAP)
    before = sim.vehicles[0].nav()
    _fly(sim, 5.0, [0.0])
    after = sim.vehicles[0].nav()
    assert (after.n_m, after.e_m, after.yaw_rad) == pytest.approx((before.n_m, before.e_m, before.yaw_rad), abs=1e-6)


def _offboard_to(sim: Simulation, uav: int, target_ned: tuple[float, float, float]) -> None:
    v = sim.vehicles[uav]
    sp = SetpointTarget(target_ned, None, 0.0, None)
    v.fs.on_setpoint(sp, sim.t_s, wall_s=0.0)
    assert v.fs.set_mode(6, 0, v.nav(), wall_s=0.0) == 0


def _airborne(n_uavs: int) -> Simulation:
    noise = OdometryNoise.off()
    sim = Simulation(SCENARIO, n_uavs, SimConfig(odometry=noise), seed=0, known_map=MAP)
    for v in sim.vehicles:
        v.fs.params.set("MIS_TAKEOFF_ALT", 1.0)
        v.fs.params.set("COM_OF_LOSS_T", 60.0)  # the test streams nothing; keep offboard alive
        v.fs.arm()
        v.fs.takeoff(v.nav())
    _fly(sim, 4.0, [0.0] * n_uavs)
    return sim


def test_flying_into_a_pillar_ends_that_flight_only() -> None:
    sim = _airborne(3)
    pillar = _box("pillar_sw")
    v = sim.vehicles[0]
    cx = (pillar.min_m[0] + pillar.max_m[0]) / 2
    cy = (pillar.min_m[1] + pillar.max_m[1]) / 2
    # local NED of the pillar's centre, relative to uav0's start (odometry noise is off)
    _offboard_to(sim, 0, (cy - v.start_ned_m[0], cx - v.start_ned_m[1], -1.0))
    _fly(sim, 15.0, [0.0] * 3)
    assert v.crashed_by == "collision with pillar_sw"
    assert v.fs.crashed and not v.fs.armed
    assert v.state.pos_ned_m[2] > -0.3  # it fell
    assert all(o.crashed_by is None and o.fs.armed for o in sim.vehicles[1:])


def test_two_uavs_meeting_both_crash() -> None:
    sim = _airborne(2)
    a, b = sim.vehicles
    mid_n = (a.start_ned_m[0] + b.start_ned_m[0]) / 2
    mid_e = (a.start_ned_m[1] + b.start_ned_m[1]) / 2
    for i, v in enumerate(sim.vehicles):
        _offboard_to(sim, i, (mid_n - v.start_ned_m[0], mid_e - v.start_ned_m[1], -1.0))
    _fly(sim, 10.0, [0.0, 0.0])
    assert a.crashed_by == "collision with uav1" and b.crashed_by == "collision with uav0"


def test_same_seed_same_trajectory_in_process() -> None:
    def run() -> list[tuple[float, ...]]:
        sim = _airborne(2)
        _offboard_to(sim, 0, (1.0, 0.5, -1.2))
        out = []
        for _ in range(500):
            sim.step()
            out.append(sim.vehicles[0].state.pos_ned_m + sim.vehicles[1].state.pos_ned_m)
        return out

    assert run() == run()
