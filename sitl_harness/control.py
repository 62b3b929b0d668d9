"""PX4-like multicopter flight controller: position -> velocity -> attitude -> rate -> mixer.

The cascade follows PX4's ``mc_pos_control`` (``PositionControl``), ``mc_att_control``
(``AttitudeControl``) and ``mc_rate_control`` (``RateControl``) plus a quad-X mixer with
saturation handling, re-derived in scalar float maths for this project's model:

* position P loop and velocity PID (integral and derivative in acceleration units, feed-forward
  velocity), acceleration -> thrust vector with tilt limit, vertical-first thrust saturation and
  tracking anti-windup - every ``pos_divisor``-th base step (50 Hz by default);
* thrust vector + yaw -> attitude setpoint quaternion;
* attitude P on the quaternion error with reduced (tilt-first) attitude and yaw weight;
* body-rate PID with derivative on the measurement and integrator anti-windup from mixer
  saturation;
* mixer: collective thrust fraction + roll/pitch/yaw torques -> per-rotor thrust fraction, with
  roll/pitch priority over yaw and collective (airmode-like) and ``u = sqrt(f)`` to invert the
  rotor model ``T = T_max u^2``

- the last four every base step (250 Hz).

Speed: both loops are plain functions of floats operating on one flat state vector (parameters,
setpoints, integrators). When numba is importable they are compiled with ``@njit(cache=True)``
(about 0.3-0.5 us per call instead of about 6 us interpreted); set ``UAV_CONTROL_NO_NUMBA=1`` to
run the identical source interpreted.

Frames: NED world, FRD body, quaternion ``(w, x, y, z)`` body -> NED, like ``sitl_harness.physics``.
The controller never sees ground truth by itself: it is fed a :class:`NavState` (the autopilot's
estimate; any object with the same attribute names, e.g. ``QuadState``, works).

The parts: what the controller is given (:class:`ControllerParams`, :class:`Setpoint`, :class:`NavState`) is
:mod:`sitl_harness.control_inputs`; the cascade's two kernels and their state vector are
:mod:`sitl_harness.control_kernels`; this module is the :class:`Controller`, which fills the vector from the
parameters and the vehicle, steps the kernels at their rates and reads the setpoints back.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from sitl_harness.control_inputs import ControllerParams, NavState, Setpoint
from sitl_harness.control_kernels import (
    HAVE_NUMBA,
    P_ACC_HOR,
    P_DT,
    P_DT_POS,
    P_MIX,
    P_PITCH_P,
    P_PR_D,
    P_PR_I,
    P_PR_ILIM,
    P_PR_MAX,
    P_PR_P,
    P_RD_ALPHA,
    P_ROLL_P,
    P_RR_D,
    P_RR_I,
    P_RR_ILIM,
    P_RR_MAX,
    P_RR_P,
    P_THR_HOVER,
    P_THR_MAX,
    P_THR_MIN,
    P_THR_XY_MARG,
    P_TILT_COS,
    P_TILT_SIN,
    P_VD_ALPHA,
    P_XY_P,
    P_XY_VD,
    P_XY_VI,
    P_XY_VMAX,
    P_XY_VP,
    P_YAW_P,
    P_YAW_W,
    P_YR_D,
    P_YR_I,
    P_YR_ILIM,
    P_YR_MAX,
    P_YR_P,
    P_Z_P,
    P_Z_VD,
    P_Z_VI,
    P_Z_VMAX_DN,
    P_Z_VMAX_UP,
    P_Z_VP,
    S_QD_W,
    S_QD_X,
    S_QD_Y,
    S_QD_Z,
    S_RINT_P,
    S_RINT_Q,
    S_RINT_R,
    S_THRUST,
    S_TILT_SP,
    S_VINT_D,
    S_VINT_E,
    S_VINT_N,
    STATE_LEN,
    att_rate_mix_kernel,
    att_rate_mix_kernel_c,
    pos_vel_kernel,
    pos_vel_kernel_c,
)
from sitl_harness.physics.model import QuadParams

NAN = math.nan


def _f(x: float | None) -> float:
    return NAN if x is None else float(x)


def _vec3(v: Sequence[float] | None) -> tuple[float, float, float]:
    if v is None:
        return (NAN, NAN, NAN)
    return (_f(v[0]), _f(v[1]), _f(v[2]))


class Controller:
    """PX4-like cascaded multicopter controller for a quad-X (see the module docstring).

    Parameters
    ----------
    params : ControllerParams, optional
        Gains and limits.
    quad : QuadParams, optional
        Vehicle model: rotor geometry and spin directions (mixer), hover thrust fraction.
    use_numba : bool, optional
        Compile the kernels with numba (default: when available).

    Notes
    -----
    Call :meth:`update` once per physics base step; the position/velocity loop runs on every
    ``pos_divisor``-th call (the first call included).
    """

    def __init__(
        self,
        params: ControllerParams | None = None,
        quad: QuadParams | None = None,
        use_numba: bool | None = None,
    ) -> None:
        self.params = cp = params if params is not None else ControllerParams()
        self.quad = qp = quad if quad is not None else QuadParams()
        if use_numba is None:
            use_numba = HAVE_NUMBA
        if use_numba and not HAVE_NUMBA:
            raise RuntimeError("numba is not available")
        self.use_numba = bool(use_numba)
        if self.use_numba:
            self._pos_k = pos_vel_kernel_c
            self._att_k = att_rate_mix_kernel_c
            self._st = np.zeros(STATE_LEN)
        else:
            self._pos_k = pos_vel_kernel
            self._att_k = att_rate_mix_kernel
            self._st = [0.0] * STATE_LEN
        st = self._st
        hover = cp.mpc_thr_hover if cp.mpc_thr_hover is not None else qp.hover_thrust_frac
        dt_pos = cp.dt_s * cp.pos_divisor
        vals = {
            P_DT: cp.dt_s,
            P_DT_POS: dt_pos,
            P_XY_P: cp.mpc_xy_p,
            P_Z_P: cp.mpc_z_p,
            P_XY_VP: cp.mpc_xy_vel_p_acc,
            P_XY_VI: cp.mpc_xy_vel_i_acc,
            P_XY_VD: cp.mpc_xy_vel_d_acc,
            P_Z_VP: cp.mpc_z_vel_p_acc,
            P_Z_VI: cp.mpc_z_vel_i_acc,
            P_Z_VD: cp.mpc_z_vel_d_acc,
            P_XY_VMAX: cp.mpc_xy_vel_max_m_s,
            P_Z_VMAX_UP: cp.mpc_z_vel_max_up_m_s,
            P_Z_VMAX_DN: cp.mpc_z_vel_max_dn_m_s,
            P_ACC_HOR: cp.mpc_acc_hor_m_s2,
            P_TILT_COS: math.cos(cp.mpc_tiltmax_air_rad),
            P_TILT_SIN: math.sin(cp.mpc_tiltmax_air_rad),
            P_THR_HOVER: hover,
            P_THR_MIN: cp.mpc_thr_min,
            P_THR_MAX: cp.mpc_thr_max,
            P_THR_XY_MARG: cp.mpc_thr_xy_marg,
            # first-order low-pass, discrete: a = 1 - exp(-2 pi f_c dt)
            P_VD_ALPHA: 1.0 - math.exp(-2.0 * math.pi * cp.mpc_vel_d_lp_hz * dt_pos),
            P_ROLL_P: cp.mc_roll_p,
            P_PITCH_P: cp.mc_pitch_p,
            # PX4 divides the yaw gain by the yaw weight to compensate the weighting
            P_YAW_P: cp.mc_yaw_p / cp.mc_yaw_weight if cp.mc_yaw_weight > 1e-4 else cp.mc_yaw_p,
            P_YAW_W: min(max(cp.mc_yaw_weight, 0.0), 1.0),
            P_RR_MAX: cp.mc_rollrate_max_rad_s,
            P_PR_MAX: cp.mc_pitchrate_max_rad_s,
            P_YR_MAX: cp.mc_yawrate_max_rad_s,
            P_RR_P: cp.mc_rollrate_p,
            P_RR_I: cp.mc_rollrate_i,
            P_RR_D: cp.mc_rollrate_d,
            P_RR_ILIM: cp.mc_rr_int_lim,
            P_PR_P: cp.mc_pitchrate_p,
            P_PR_I: cp.mc_pitchrate_i,
            P_PR_D: cp.mc_pitchrate_d,
            P_PR_ILIM: cp.mc_pr_int_lim,
            P_YR_P: cp.mc_yawrate_p,
            P_YR_I: cp.mc_yawrate_i,
            P_YR_D: cp.mc_yawrate_d,
            P_YR_ILIM: cp.mc_yr_int_lim,
            P_RD_ALPHA: 1.0 - math.exp(-2.0 * math.pi * cp.mc_dterm_cutoff_hz * cp.dt_s),
        }
        for k, v in vals.items():
            st[k] = float(v)
        # mixer columns: roll R_i = -y_i / (2 max|y|), pitch P_i = x_i / (2 max|x|), yaw Y_i = dir_i / 2
        xs = [r[0] for r in qp.rotor_pos_frd_m]
        ys = [r[1] for r in qp.rotor_pos_frd_m]
        if len(xs) != 4:
            raise ValueError("the mixer supports quad-X vehicles (4 rotors) only")
        mx = max(abs(v) for v in xs)
        my = max(abs(v) for v in ys)
        for i in range(4):
            st[P_MIX + 3 * i + 0] = -ys[i] / (2.0 * my)
            st[P_MIX + 3 * i + 1] = xs[i] / (2.0 * mx)
            st[P_MIX + 3 * i + 2] = 0.5 * float(qp.rotor_dir[i])
        self._div = int(cp.pos_divisor)
        self.reset()

    # -------------------------------------------------------------------------------- state
    def reset(self) -> None:
        """Reset all integrators, filters, the held yaw and the attitude setpoint (level, idle)."""
        if getattr(self, "_pristine", False):
            return  # nothing to do (cheap when called every step while disarmed)
        st = self._st
        st[P_MIX + 12 : STATE_LEN] = [0.0] * (STATE_LEN - P_MIX - 12)
        st[S_QD_W] = 1.0
        self._k = 0
        self._sp_obj: Setpoint | None = None
        self._sp_f = (NAN,) * 8
        self._pristine = True

    def reset_integrators(self) -> None:
        """Zero the velocity and rate integrators (PX4 does so while landed)."""
        self._pristine = False
        st = self._st
        for i in (S_VINT_N, S_VINT_E, S_VINT_D, S_RINT_P, S_RINT_Q, S_RINT_R):
            st[i] = 0.0

    def idle(self) -> tuple[float, float, float, float]:
        """Disarmed/idle output: all rotors off; also resets the controller state.

        Returns
        -------
        tuple of float, shape (4,)
            ``(0, 0, 0, 0)``.
        """
        self.reset()
        return (0.0, 0.0, 0.0, 0.0)

    disarmed = idle

    # -------------------------------------------------------------------------------- stepping
    def update(self, nav: NavState, sp: Setpoint) -> tuple[float, float, float, float]:
        """One base step of the cascade.

        Parameters
        ----------
        nav : NavState
            Estimated navigation state (any object with ``pos_ned_m``, ``vel_ned_m_s``,
            ``quat_wxyz``, ``rates_frd_rad_s`` and optionally ``on_ground``).
        sp : Setpoint
            Trajectory setpoint.

        Returns
        -------
        tuple of float, shape (4,)
            Normalised rotor commands in [0, 1], PX4 quad-X actuator order.
        """
        qw, qx, qy, qz = nav.quat_wxyz
        landed = nav.on_ground
        self._pristine = False
        if self._k % self._div == 0:
            if sp is not self._sp_obj:
                pp = _vec3(sp.pos_ned_m)
                vv = _vec3(sp.vel_ned_m_s)
                self._sp_f = (*pp, *vv, _f(sp.yaw_rad), _f(sp.yaw_rate_rad_s))
                self._sp_obj = sp
            pn, pe, pd = nav.pos_ned_m
            vn, ve, vd = nav.vel_ned_m_s
            self._pos_k(self._st, pn, pe, pd, vn, ve, vd, qw, qx, qy, qz, *self._sp_f, landed)
        self._k += 1
        p, q, r = nav.rates_frd_rad_s
        return self._att_k(self._st, qw, qx, qy, qz, p, q, r, landed)

    # -------------------------------------------------------------------------------- introspection
    @property
    def thrust_setpoint(self) -> float:
        """Collective thrust fraction demanded by the velocity loop [-]."""
        return float(self._st[S_THRUST])

    @property
    def attitude_setpoint_wxyz(self) -> tuple[float, float, float, float]:
        """Attitude setpoint quaternion (w, x, y, z), body FRD -> NED."""
        st = self._st
        return (float(st[S_QD_W]), float(st[S_QD_X]), float(st[S_QD_Y]), float(st[S_QD_Z]))

    @property
    def tilt_setpoint_rad(self) -> float:
        """Tilt of the thrust-vector setpoint from vertical [rad]."""
        return float(self._st[S_TILT_SP])

    @property
    def velocity_integrator_m_s2(self) -> tuple[float, float, float]:
        """Velocity-loop integrator (acceleration units) [m/s^2]."""
        st = self._st
        return (float(st[S_VINT_N]), float(st[S_VINT_E]), float(st[S_VINT_D]))


__all__ = ["HAVE_NUMBA", "Controller", "ControllerParams", "NavState", "Setpoint"]
