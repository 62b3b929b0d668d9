"""Physics backends: frames and signs, ground contact, determinism, JSBSim vs pure-Python agreement."""

from __future__ import annotations

import math

import pytest

from companion.frames import wrap_pi
from sitl_harness.control import Controller, Setpoint
from sitl_harness.physics import (
    JSBSimQuad,
    PurePythonQuad,
    QuadParams,
    QuadPhysics,
    QuadState,
    make_physics,
)
from sitl_harness.physics.jsbsim_quad import generate_model_xml
from sitl_harness.physics.model import euler_to_quat, quat_to_euler

BACKENDS = ("jsbsim", "python")
P = QuadParams()
REST_D_M = -(P.leg_height_m - P.static_compression_m)


def mission(backend: str, seconds: float = 40.0) -> list[QuadState]:
    """Scripted flight: take off to 1.5 m, three position legs with turns, land, disarm."""
    phys = make_physics(backend)
    ctl = Controller()
    s = phys.reset((1.0, -2.0, 0.0), 0.3)
    legs = [
        (0.0, Setpoint(pos_ned_m=(1.0, -2.0, -1.5 + REST_D_M), yaw_rad=0.3)),
        (8.0, Setpoint(pos_ned_m=(3.0, -2.0, -1.5 + REST_D_M), yaw_rad=0.3)),
        (14.0, Setpoint(pos_ned_m=(3.0, 0.0, -1.2), yaw_rad=0.3 + math.pi / 2)),
        (22.0, Setpoint(pos_ned_m=(1.0, -2.0, -1.6), yaw_rad=-2.5)),
        (30.0, Setpoint(pos_ned_m=(1.0, -2.0, None), vel_ned_m_s=(0.0, 0.0, 0.5))),
    ]
    out = []
    leg = 0
    landed_at = None
    for k in range(round(seconds / phys.dt_s)):
        t = k * phys.dt_s
        while leg + 1 < len(legs) and t >= legs[leg + 1][0]:
            leg += 1
        if t > 31.0 and s.on_ground and landed_at is None:
            landed_at = t
        disarmed = landed_at is not None and t > landed_at + 0.5
        s = phys.step(ctl.idle() if disarmed else ctl.update(s, legs[leg][1]))
        out.append(s)
    return out


def test_backends_agree_within_2cm_over_40s_mission() -> None:
    a = mission("jsbsim")
    b = mission("python")
    worst = max(math.dist(x.pos_ned_m, y.pos_ned_m) for x, y in zip(a, b, strict=True))
    assert worst < 0.02
    # the flight really happened: it climbed, travelled and turned, then landed and rests
    assert min(s.pos_ned_m[2] for s in a) < -1.5
    assert max(s.pos_ned_m[0] for s in a) > 2.9
    assert max(s.euler_rad[2] for s in a) > 1.8
    for s in (a[-1], b[-1]):
        assert s.on_ground
        assert s.pos_ned_m[2] == pytest.approx(REST_D_M, abs=2e-3)
        assert math.hypot(*s.vel_ned_m_s) < 1e-3
    yaw_err = max(abs(wrap_pi(x.euler_rad[2] - y.euler_rad[2])) for x, y in zip(a, b, strict=True))
    assert yaw_err < math.radians(0.5)


@pytest.mark.parametrize("backend", BACKENDS)
def test_reset_stands_on_feet(backend: str) -> None:
    phys = make_physics(backend)
    assert isinstance(phys, QuadPhysics)
    assert phys.dt_s == pytest.approx(1.0 / 250.0)
    s = phys.reset((4.0, -3.0, -7.0), 3.5)  # down component ignored, yaw wrapped
    assert s.t_s == 0.0
    assert s.on_ground
    assert s.pos_ned_m[0] == pytest.approx(4.0, abs=1e-6)
    assert s.pos_ned_m[1] == pytest.approx(-3.0, abs=1e-6)
    assert s.pos_ned_m[2] == pytest.approx(REST_D_M, abs=1e-6)
    assert s.euler_rad[2] == pytest.approx(3.5 - 2 * math.pi, abs=1e-9)
    assert -math.pi < s.euler_rad[2] <= math.pi
    assert s.specific_force_frd_m_s2[2] == pytest.approx(-9.81, abs=0.01)
    assert phys.state is s


@pytest.mark.parametrize("backend", BACKENDS)
def test_standing_still_for_10s_does_not_drift(backend: str) -> None:
    phys = make_physics(backend)
    s0 = phys.reset((2.0, 1.0, 0.0), -1.0)
    worst = 0.0
    for _ in range(round(10.0 / phys.dt_s)):
        s = phys.step((0.0, 0.0, 0.0, 0.0))
        worst = max(worst, math.dist(s.pos_ned_m, s0.pos_ned_m))
        assert s.on_ground
    assert worst < 1e-3
    assert abs(wrap_pi(s.euler_rad[2] - s0.euler_rad[2])) < 1e-6
    assert s.t_s == pytest.approx(10.0)


@pytest.mark.parametrize("backend", BACKENDS)
def test_fresh_instances_are_bitwise_identical(backend: str) -> None:
    def run(phys: QuadPhysics) -> list[QuadState]:
        phys.reset((0.5, 0.5, 0.0), 0.2)
        out = []
        for k in range(1500):
            c = 0.8 if k < 300 else P.hover_cmd
            out.append(phys.step((c + 0.01 * math.sin(k / 40), c, c, c + 0.01 * math.cos(k / 30))))
        return out

    a = run(make_physics(backend))
    b = run(make_physics(backend))
    assert a == b  # dataclass equality: every float compared exactly
    # interleaving two instances step by step changes nothing either
    p1, p2 = make_physics(backend), make_physics(backend)
    p1.reset((0.5, 0.5, 0.0), 0.2)
    p2.reset((0.5, 0.5, 0.0), 0.2)
    for k in range(1500):
        c = 0.8 if k < 300 else P.hover_cmd
        cmd = (c + 0.01 * math.sin(k / 40), c, c, c + 0.01 * math.cos(k / 30))
        s1 = p1.step(cmd)
        s2 = p2.step(cmd)
        assert s1 == s2 == a[k]


@pytest.mark.parametrize("backend", BACKENDS)
def test_hover_command_balances_weight_and_thrust_is_lagged(backend: str) -> None:
    phys = make_physics(backend)
    phys.reset((0.0, 0.0, 0.0), 0.0)
    s = phys.step((1.0, 1.0, 1.0, 1.0))
    # first-order lag: one step of tau = 20 ms moves u by 1 - exp(-4/20) = 0.181
    a = 1.0 - math.exp(-phys.dt_s / P.motor_tau_s)
    assert s.rotor_thrust_n[0] == pytest.approx(P.thrust_max_n * a * a, rel=1e-9)
    for _ in range(150):  # climb off the floor
        s = phys.step((0.85,) * 4)
    assert not s.on_ground
    hc = P.hover_cmd
    for _ in range(500):  # drag settles the climb rate
        s = phys.step((hc,) * 4)
    assert sum(s.rotor_thrust_n) == pytest.approx(P.mass_kg * 9.80665, rel=1e-6)
    vd0 = s.vel_ned_m_s[2]
    for _ in range(250):
        s = phys.step((hc,) * 4)
    # at hover thrust only drag decelerates the vertical motion; the accelerometer reads thrust
    # plus drag: f_z = (-sum T - (c1 + c2 |v|) v_d) / m
    assert abs(s.vel_ned_m_s[2]) < abs(vd0)
    vd = s.vel_ned_m_s[2]
    drag_d = -(P.drag_lin_n_s_m + P.drag_quad_n_s2_m2 * abs(vd)) * vd
    expected = (-sum(s.rotor_thrust_n) + drag_d) / P.mass_kg
    assert s.specific_force_frd_m_s2[2] == pytest.approx(expected, abs=0.01)
    assert abs(s.specific_force_frd_m_s2[0]) < 1e-3 and abs(s.specific_force_frd_m_s2[1]) < 1e-3


@pytest.mark.parametrize("backend", BACKENDS)
def test_torque_signs_match_frd_and_px4_rotor_order(backend: str) -> None:
    hc = P.hover_cmd
    d = 0.02

    def rates_after(cmd: tuple[float, float, float, float]) -> tuple[float, float, float]:
        phys = make_physics(backend)
        phys.reset((0.0, 0.0, 0.0), 0.0)
        for _ in range(100):
            phys.step((0.8,) * 4)  # lift off
        for _ in range(10):
            s = phys.step(cmd)
        return s.rates_frd_rad_s

    # left rotors (2 front-left, 1 rear-left) faster -> roll right (p > 0)
    p, q, r = rates_after((hc, hc + d, hc + d, hc))
    assert p > 0.05 and abs(q) < 0.1 * p
    # front rotors (0, 2) faster -> nose up (q > 0)
    p, q, r = rates_after((hc + d, hc, hc + d, hc))
    assert q > 0.02 and abs(p) < 0.1 * q
    # counter-clockwise rotors (0, 1) faster -> reaction torque yaws the nose right (r > 0)
    p, q, r = rates_after((hc + d, hc + d, hc, hc))
    assert r > 0.005 and abs(p) < 0.01 and abs(q) < 0.01


@pytest.mark.parametrize("backend", BACKENDS)
def test_stop_drops_the_vehicle_to_rest_on_the_floor(backend: str) -> None:
    phys = make_physics(backend)
    phys.reset((0.0, 0.0, 0.0), 0.0)
    for _ in range(250):
        s = phys.step((0.8,) * 4)
    assert s.pos_ned_m[2] < -0.8
    phys.stop()
    for _ in range(round(4.0 / phys.dt_s)):
        s = phys.step((1.0,) * 4)  # commands are ignored after stop()
        assert s.rotor_thrust_n == (0.0, 0.0, 0.0, 0.0)
        assert s.pos_ned_m[2] < 0.03  # never sinks through the floor
    assert s.on_ground
    assert s.pos_ned_m[2] == pytest.approx(REST_D_M, abs=2e-3)
    assert math.hypot(*s.vel_ned_m_s) < 1e-3
    assert abs(s.euler_rad[0]) < 0.01 and abs(s.euler_rad[1]) < 0.01


def test_factory_and_types() -> None:
    assert isinstance(make_physics("jsbsim"), JSBSimQuad)
    assert isinstance(make_physics("python", P), PurePythonQuad)
    with pytest.raises(ValueError):
        make_physics("gazebo")


def test_generated_model_is_the_single_source_of_truth() -> None:
    heavy = QuadParams(mass_kg=2.0, leg_height_m=0.15)
    xml = generate_model_xml(heavy)
    assert '<emptywt unit="KG">2.0</emptywt>' in xml
    assert xml.count('type="STRUCTURE"') == 4 + 5
    phys = JSBSimQuad(heavy)
    s = phys.reset((0.0, 0.0, 0.0), 0.0)
    assert s.pos_ned_m[2] == pytest.approx(-(0.15 - heavy.static_compression_m), abs=1e-6)
    hc = heavy.hover_cmd
    for _ in range(100):
        phys.step((0.9,) * 4)
    for _ in range(500):
        s = phys.step((hc,) * 4)
    assert sum(s.rotor_thrust_n) == pytest.approx(2.0 * 9.80665, rel=1e-6)


def test_euler_quaternion_round_trip() -> None:
    for roll, pitch, yaw in ((0.1, -0.2, 3.0), (-1.0, 0.5, -3.1), (0.0, 0.0, math.pi)):
        q = euler_to_quat(roll, pitch, yaw)
        assert math.fsum(c * c for c in q) == pytest.approx(1.0)
        r = quat_to_euler(*q)
        assert r == pytest.approx((roll, pitch, yaw), abs=1e-12)
    assert wrap_pi(math.pi) == -math.pi
    assert wrap_pi(3 * math.pi) == pytest.approx(-math.pi)
