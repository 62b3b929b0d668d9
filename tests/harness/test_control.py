"""PX4-like cascade on the physics backends: take-off, position/yaw/velocity steps, landing, limits."""

from __future__ import annotations

import dataclasses
import math

import pytest

from companion.frames import wrap_pi
from sitl_harness import control
from sitl_harness.control import Controller, ControllerParams, NavState, Setpoint
from sitl_harness.physics import QuadParams, QuadState, make_physics
from sitl_harness.physics.model import euler_to_quat

P = QuadParams()
REST_D_M = -(P.leg_height_m - P.static_compression_m)
ALT_D_M = -1.5 + REST_D_M  # CG setpoint for "1.5 m up"
BACKENDS = ("jsbsim", "python")


def tilt_rad(s: QuadState) -> float:
    """Angle between body z and the vertical, from the quaternion: cos(tilt) = 1 - 2 (x^2 + y^2)."""
    _, x, y, _ = s.quat_wxyz
    return math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (x * x + y * y))))


class Flight:
    """A vehicle plus controller on truth, stepping at the physics base rate."""

    def __init__(self, backend: str = "python", cp: ControllerParams | None = None, yaw: float = 0.0):
        self.phys = make_physics(backend)
        self.ctl = Controller(cp)
        self.s = self.phys.reset((0.0, 0.0, 0.0), yaw)
        self.max_tilt = 0.0

    def fly(self, sp: Setpoint, seconds: float) -> list[QuadState]:
        out = []
        for _ in range(round(seconds / self.phys.dt_s)):
            self.s = self.phys.step(self.ctl.update(self.s, sp))
            self.max_tilt = max(self.max_tilt, tilt_rad(self.s))
            out.append(self.s)
        return out


@pytest.mark.parametrize("backend", BACKENDS)
def test_takeoff_to_1p5m_and_hold(backend: str) -> None:
    f = Flight(backend)
    sp = Setpoint(pos_ned_m=(0.0, 0.0, ALT_D_M), yaw_rad=0.0)
    log = f.fly(sp, 10.0)
    alt = [REST_D_M - s.pos_ned_m[2] for s in log]
    assert max(alt) < 1.5 + 0.3  # no overshoot beyond 0.3 m
    assert max(alt) > 1.45
    settled = alt[round(5.0 / f.phys.dt_s) :]
    assert all(abs(a - 1.5) < 0.05 for a in settled)
    assert all(abs(a - 1.5) < 0.01 for a in alt[-250:])
    # it stayed over its start point and kept its heading
    assert all(math.hypot(s.pos_ned_m[0], s.pos_ned_m[1]) < 0.02 for s in log)
    assert abs(log[-1].euler_rad[2]) < math.radians(0.5)


def test_position_step_2m_reaches_and_holds() -> None:
    f = Flight()
    f.fly(Setpoint(pos_ned_m=(0.0, 0.0, ALT_D_M), yaw_rad=0.0), 6.0)
    target = (2.0, 0.0, ALT_D_M)
    log = f.fly(Setpoint(pos_ned_m=target, yaw_rad=0.0), 12.0)
    err = [math.dist(s.pos_ned_m, target) for s in log]
    first = next(i for i, e in enumerate(err) if e < 0.1) * f.phys.dt_s
    assert first < 6.0
    k6 = round(6.0 / f.phys.dt_s)
    assert all(e < 0.1 for e in err[k6:])  # holds it
    assert err[-1] < 0.01
    assert max(s.pos_ned_m[0] for s in log) < 2.0 + 0.15  # small overshoot
    assert f.max_tilt < f.ctl.params.mpc_tiltmax_air_rad


@pytest.mark.parametrize("yaw_target", [math.pi / 2, -math.pi / 2, 3.0])
def test_yaw_step_settles_within_3deg(yaw_target: float) -> None:
    f = Flight(yaw=0.2)
    pos = (0.0, 0.0, ALT_D_M)
    f.fly(Setpoint(pos_ned_m=pos), 5.0)  # yaw None -> holds the heading it had on the ground
    assert f.s.euler_rad[2] == pytest.approx(0.2, abs=math.radians(0.5))
    start = f.s.euler_rad[2]
    log = f.fly(Setpoint(pos_ned_m=pos, yaw_rad=start + yaw_target), 6.0)
    yerr = [abs(wrap_pi(s.euler_rad[2] - (start + yaw_target))) for s in log]
    assert all(e < math.radians(3.0) for e in yerr[round(3.0 / f.phys.dt_s) :])
    assert max(math.dist(s.pos_ned_m, pos) for s in log) < 0.1  # turning does not upset the hover


def test_yaw_rate_setpoint_turns_at_that_rate() -> None:
    f = Flight()
    f.fly(Setpoint(pos_ned_m=(0.0, 0.0, ALT_D_M), yaw_rad=0.0), 5.0)
    log = f.fly(Setpoint(pos_ned_m=(0.0, 0.0, ALT_D_M), yaw_rate_rad_s=math.radians(30.0)), 4.0)
    rates = [s.rates_frd_rad_s[2] for s in log[250:]]
    assert all(abs(r - math.radians(30.0)) < math.radians(2.0) for r in rates)
    hold = f.fly(Setpoint(pos_ned_m=(0.0, 0.0, ALT_D_M)), 3.0)  # yaw and rate unset: hold
    assert abs(hold[-1].rates_frd_rad_s[2]) < math.radians(0.5)
    assert abs(wrap_pi(hold[-1].euler_rad[2] - hold[250].euler_rad[2])) < math.radians(2.0)


@pytest.mark.parametrize("backend", BACKENDS)
def test_velocity_setpoint_tracking_ned(backend: str) -> None:
    f = Flight(backend)
    f.fly(Setpoint(pos_ned_m=(0.0, 0.0, ALT_D_M), yaw_rad=0.0), 5.0)
    v_sp = (0.6, -0.4, -0.2)
    log = f.fly(Setpoint(vel_ned_m_s=v_sp, yaw_rad=0.5), 6.0)
    for s in log[round(2.5 / f.phys.dt_s) :]:
        assert math.dist(s.vel_ned_m_s, v_sp) < 0.1
    # mixed: horizontal velocity with altitude hold on the vertical axis
    sp = Setpoint(pos_ned_m=(None, None, ALT_D_M), vel_ned_m_s=(-0.5, 0.0, None), yaw_rad=0.5)
    log = f.fly(sp, 6.0)
    for s in log[round(3.0 / f.phys.dt_s) :]:
        assert math.hypot(s.vel_ned_m_s[0] + 0.5, s.vel_ned_m_s[1]) < 0.1
    assert log[-1].pos_ned_m[2] == pytest.approx(ALT_D_M, abs=0.05)


@pytest.mark.parametrize("backend", BACKENDS)
def test_landing_descends_and_rests_on_the_floor(backend: str) -> None:
    f = Flight(backend)
    f.fly(Setpoint(pos_ned_m=(0.0, 0.0, ALT_D_M), yaw_rad=0.0), 6.0)
    land = Setpoint(pos_ned_m=(0.0, 0.0, None), vel_ned_m_s=(0.0, 0.0, 0.7))
    log = f.fly(land, 6.0)
    touch = next(i for i, s in enumerate(log) if s.on_ground)
    assert touch * f.phys.dt_s < 3.5
    vd_touch = log[touch].vel_ned_m_s[2]
    assert 0.3 < vd_touch < 1.0  # a controlled descent, not a drop
    assert all(s.pos_ned_m[2] < 0.0 for s in log)
    # resting on its feet, the velocity loop winds the thrust down towards MPC_THR_MIN;
    # then disarm and it stays put
    assert f.ctl.thrust_setpoint < 0.2 * P.hover_thrust_frac
    assert log[-1].on_ground
    for _ in range(500):
        f.s = f.phys.step(f.ctl.idle())
    assert f.s.on_ground
    assert f.s.pos_ned_m[2] == pytest.approx(REST_D_M, abs=2e-3)
    assert math.hypot(*f.s.vel_ned_m_s) < 1e-3
    assert math.hypot(f.s.pos_ned_m[0], f.s.pos_ned_m[1]) < 0.05
    assert f.max_tilt < math.radians(3.0)


def test_tilt_never_exceeds_the_limit_on_an_aggressive_move() -> None:
    cp = ControllerParams(mpc_tiltmax_air_rad=math.radians(25.0), mpc_acc_hor_m_s2=20.0, mpc_xy_vel_max_m_s=5.0)
    f = Flight(cp=cp)
    f.fly(Setpoint(pos_ned_m=(0.0, 0.0, ALT_D_M), yaw_rad=0.0), 5.0)
    log = f.fly(Setpoint(pos_ned_m=(15.0, -8.0, ALT_D_M), yaw_rad=1.0), 12.0)
    assert f.max_tilt > math.radians(20.0)  # the limit was really exercised
    assert f.max_tilt < math.radians(25.0) + math.radians(1.0)
    assert max(-s.vel_ned_m_s[2] for s in log) < 0.5  # vertical priority: no big altitude loss/gain
    assert math.dist(log[-1].pos_ned_m, (15.0, -8.0, ALT_D_M)) < 0.1


def test_horizontal_speed_and_climb_rate_limits() -> None:
    cp = ControllerParams()
    f = Flight(cp=cp)
    log = f.fly(Setpoint(pos_ned_m=(0.0, 0.0, -6.0), yaw_rad=0.0), 6.0)
    assert max(-s.vel_ned_m_s[2] for s in log) < cp.mpc_z_vel_max_up_m_s + 0.1
    log = f.fly(Setpoint(pos_ned_m=(30.0, 0.0, -6.0), yaw_rad=0.0), 10.0)
    assert max(math.hypot(s.vel_ned_m_s[0], s.vel_ned_m_s[1]) for s in log) < cp.mpc_xy_vel_max_m_s + 0.1
    log = f.fly(Setpoint(pos_ned_m=(30.0, 0.0, -1.0), yaw_rad=0.0), 6.0)
    assert max(s.vel_ned_m_s[2] for s in log) < cp.mpc_z_vel_max_dn_m_s + 0.1


def test_drifting_estimate_is_what_the_controller_tracks() -> None:
    """Fed a position estimate that is 0.5 m off in north, the vehicle ends up 0.5 m off in truth."""
    phys = make_physics("python")
    ctl = Controller()
    s = phys.reset((0.0, 0.0, 0.0), 0.0)
    sp = Setpoint(pos_ned_m=(1.0, 0.0, ALT_D_M), yaw_rad=0.0)
    for _ in range(round(12.0 / phys.dt_s)):
        n, e, d = s.pos_ned_m
        nav = NavState((n + 0.5, e, d), s.vel_ned_m_s, s.rates_frd_rad_s, euler_rad=s.euler_rad)
        s = phys.step(ctl.update(nav, sp))
    assert s.pos_ned_m[0] == pytest.approx(0.5, abs=0.02)


def test_navstate_attitude_forms_and_idle() -> None:
    q = euler_to_quat(0.1, -0.2, 0.3)
    a = NavState((0.0, 0.0, -1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), euler_rad=(0.1, -0.2, 0.3))
    b = NavState((0.0, 0.0, -1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), quat_wxyz=q)
    assert a.quat_wxyz == pytest.approx(q)
    assert b.euler_rad == pytest.approx((0.1, -0.2, 0.3))
    with pytest.raises(ValueError):
        NavState((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    c1, c2 = Controller(), Controller()
    sp = Setpoint(pos_ned_m=(1.0, 2.0, -2.0), yaw_rad=1.0)
    for _ in range(50):
        c1.update(a, sp)
    assert any(abs(v) > 0 for v in c1.velocity_integrator_m_s2)
    assert c1.idle() == (0.0, 0.0, 0.0, 0.0)
    assert c1.velocity_integrator_m_s2 == (0.0, 0.0, 0.0)
    # after idle() the controller behaves exactly like a fresh one
    assert [c1.update(b, sp) for _ in range(20)] == [c2.update(b, sp) for _ in range(20)]


def test_mixer_keeps_roll_pitch_priority_over_yaw() -> None:
    """A large yaw demand together with a roll demand saturates the rotors: roll wins."""
    f = Flight()
    f.fly(Setpoint(pos_ned_m=(0.0, 0.0, ALT_D_M), yaw_rad=0.0), 5.0)
    log = f.fly(Setpoint(pos_ned_m=(0.0, 3.0, ALT_D_M), yaw_rad=math.pi), 8.0)
    assert max(abs(s.pos_ned_m[2] - ALT_D_M) for s in log) < 0.15
    assert math.dist(log[-1].pos_ned_m, (0.0, 3.0, ALT_D_M)) < 0.05
    assert abs(wrap_pi(log[-1].euler_rad[2] - math.pi)) < math.radians(3.0)
    assert all(0.0 <= u <= 1.0 for u in f.ctl.update(f.s, Setpoint(yaw_rad=0.0)))


@pytest.mark.skipif(not control.HAVE_NUMBA, reason="numba not installed")
def test_numba_and_interpreted_kernels_agree() -> None:
    phys_a, phys_b = make_physics("python"), make_physics("python")
    ca, cb = Controller(use_numba=True), Controller(use_numba=False)
    sa = phys_a.reset((0.0, 0.0, 0.0), 0.0)
    sb = phys_b.reset((0.0, 0.0, 0.0), 0.0)
    sp = Setpoint(pos_ned_m=(1.0, -1.0, ALT_D_M), yaw_rad=2.0)
    for _ in range(1500):
        ua, ub = ca.update(sa, sp), cb.update(sb, sp)
        assert ua == pytest.approx(ub, abs=1e-12)
        sa, sb = phys_a.step(ua), phys_b.step(ub)
    assert math.dist(sa.pos_ned_m, sb.pos_ned_m) < 1e-9


def test_params_names_follow_px4() -> None:
    names = {f.name for f in dataclasses.fields(ControllerParams)}
    for px4 in ("MPC_XY_P", "MPC_Z_P", "MC_ROLL_P", "MC_ROLLRATE_P", "MC_YAW_WEIGHT", "MPC_THR_HOVER"):
        assert px4.lower() in names
    c = Controller()
    assert c.params.mpc_thr_hover is None  # -> derived from the model
    # hovering at the model's hover thrust fraction m g / (4 T_max)
    f = Flight()
    f.fly(Setpoint(pos_ned_m=(0.0, 0.0, ALT_D_M), yaw_rad=0.0), 8.0)
    assert f.ctl.thrust_setpoint == pytest.approx(P.hover_thrust_frac, rel=0.02)
