"""What the simulated autopilot's controller is given: its gains and limits, the setpoint, the navigation state.

:class:`ControllerParams` names every gain and limit after the PX4 parameter it plays (defaults and units from
:data:`sitl_harness.params.PARAMS`, live values from the emulator's parameter table), :class:`Setpoint` is PX4's
``trajectory_setpoint`` and :class:`NavState` the estimate the controller acts on. They are the interface of
:class:`sitl_harness.control.Controller` (which re-exports them), kept apart from the cascade that uses them.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from typing import Any

from sitl_harness.params import ParamTable, param_spec
from sitl_harness.physics.model import euler_to_quat, quat_to_euler

__all__ = ["ControllerParams", "NavState", "Setpoint"]


def _px4(name: str, to_si: Callable[[float], float] | None = None) -> Any:
    """A field playing PX4 parameter ``name``: its default from :data:`sitl_harness.params.PARAMS`, in SI units
    (``to_si`` converts from the table's unit, e.g. :func:`math.radians` for degrees)."""
    default = param_spec(name).default
    return field(default=to_si(default) if to_si is not None else default, metadata={"px4": name, "to_si": to_si})


@dataclass(frozen=True)
class ControllerParams:
    """Gains and limits, named after the PX4 parameters they play the role of (SI units).

    Every field but three is a PX4 parameter of :data:`sitl_harness.params.PARAMS` (its name, default, unit, range
    and meaning are there; the field's name is the parameter's in lower case with its SI unit, e.g.
    ``mpc_tiltmax_air_rad`` for MPC_TILTMAX_AIR in degrees; ``mpc_vel_d_lp_hz`` is MPC_VELD_LP and
    ``mc_dterm_cutoff_hz`` IMU_DGYRO_CUTOFF). :meth:`from_params` takes the ones the emulator serves over MAVLink
    from its live :class:`~sitl_harness.params.ParamTable`. The three of the emulator's own:

    Attributes
    ----------
    dt_s : float
        Base step (attitude/rate/mixer period) [s].
    pos_divisor : int
        Position/velocity loop runs every ``pos_divisor`` base steps (5 -> 50 Hz).
    mpc_thr_hover : float or None
        MPC_THR_HOVER: hover collective thrust fraction; ``None`` = from the vehicle model
        (``m g / (4 T_max)`` = 0.52 for the Iris-class default).
    """

    dt_s: float = 1.0 / 250.0
    pos_divisor: int = 5
    mpc_xy_p: float = _px4("MPC_XY_P")
    mpc_z_p: float = _px4("MPC_Z_P")
    mpc_xy_vel_p_acc: float = _px4("MPC_XY_VEL_P_ACC")
    mpc_xy_vel_i_acc: float = _px4("MPC_XY_VEL_I_ACC")
    mpc_xy_vel_d_acc: float = _px4("MPC_XY_VEL_D_ACC")
    mpc_z_vel_p_acc: float = _px4("MPC_Z_VEL_P_ACC")
    mpc_z_vel_i_acc: float = _px4("MPC_Z_VEL_I_ACC")
    mpc_z_vel_d_acc: float = _px4("MPC_Z_VEL_D_ACC")
    mpc_xy_vel_max_m_s: float = _px4("MPC_XY_VEL_MAX")
    mpc_z_vel_max_up_m_s: float = _px4("MPC_Z_VEL_MAX_UP")
    mpc_z_vel_max_dn_m_s: float = _px4("MPC_Z_VEL_MAX_DN")
    mpc_acc_hor_m_s2: float = _px4("MPC_ACC_HOR")
    mpc_tiltmax_air_rad: float = _px4("MPC_TILTMAX_AIR", math.radians)
    mpc_thr_hover: float | None = None
    mpc_thr_min: float = _px4("MPC_THR_MIN")
    mpc_thr_max: float = _px4("MPC_THR_MAX")
    mpc_thr_xy_marg: float = _px4("MPC_THR_XY_MARG")
    mpc_vel_d_lp_hz: float = _px4("MPC_VELD_LP")
    mc_roll_p: float = _px4("MC_ROLL_P")
    mc_pitch_p: float = _px4("MC_PITCH_P")
    mc_yaw_p: float = _px4("MC_YAW_P")
    mc_yaw_weight: float = _px4("MC_YAW_WEIGHT")
    mc_rollrate_max_rad_s: float = _px4("MC_ROLLRATE_MAX", math.radians)
    mc_pitchrate_max_rad_s: float = _px4("MC_PITCHRATE_MAX", math.radians)
    mc_yawrate_max_rad_s: float = _px4("MC_YAWRATE_MAX", math.radians)
    mc_rollrate_p: float = _px4("MC_ROLLRATE_P")
    mc_rollrate_i: float = _px4("MC_ROLLRATE_I")
    mc_rollrate_d: float = _px4("MC_ROLLRATE_D")
    mc_rr_int_lim: float = _px4("MC_RR_INT_LIM")
    mc_pitchrate_p: float = _px4("MC_PITCHRATE_P")
    mc_pitchrate_i: float = _px4("MC_PITCHRATE_I")
    mc_pitchrate_d: float = _px4("MC_PITCHRATE_D")
    mc_pr_int_lim: float = _px4("MC_PR_INT_LIM")
    mc_yawrate_p: float = _px4("MC_YAWRATE_P")
    mc_yawrate_i: float = _px4("MC_YAWRATE_I")
    mc_yawrate_d: float = _px4("MC_YAWRATE_D")
    mc_yr_int_lim: float = _px4("MC_YR_INT_LIM")
    mc_dterm_cutoff_hz: float = _px4("IMU_DGYRO_CUTOFF")

    @classmethod
    def from_params(cls, params: ParamTable) -> ControllerParams:
        """The defaults, with every parameter that ``params`` holds (the served ones) taken from it."""
        live = {}
        for f in fields(cls):
            name = f.metadata.get("px4")
            if name is not None and name in params:
                to_si = f.metadata["to_si"]
                live[f.name] = to_si(params[name]) if to_si is not None else params[name]
        return cls(**live)


@dataclass(frozen=True)
class Setpoint:
    """Trajectory setpoint (PX4 ``trajectory_setpoint`` semantics), NED.

    ``None`` (or NaN in a component) means "not controlled". Per horizontal/vertical axis:
    position set -> position control with the velocity as feed-forward; position unset and
    velocity set -> pure velocity control; both unset -> velocity 0 (brake and hold).

    Attributes
    ----------
    pos_ned_m : tuple of float, shape (3,), optional
        Position setpoint [m].
    vel_ned_m_s : tuple of float, shape (3,), optional
        Velocity setpoint or feed-forward [m/s].
    yaw_rad : float, optional
        Heading setpoint [rad]; ``yaw_rate_rad_s`` is then a feed-forward.
    yaw_rate_rad_s : float, optional
        Yaw rate [rad/s] when ``yaw_rad`` is unset; both unset -> hold the current heading.
    """

    pos_ned_m: tuple[float, float, float] | None = None
    vel_ned_m_s: tuple[float, float, float] | None = None
    yaw_rad: float | None = None
    yaw_rate_rad_s: float | None = None


@dataclass(slots=True)
class NavState:
    """Navigation state the controller acts on (the autopilot's estimate), NED/FRD, SI.

    Give the attitude either as ``quat_wxyz`` or as ``euler_rad``; the other is filled in.
    Any object with ``pos_ned_m``, ``vel_ned_m_s``, ``quat_wxyz``, ``rates_frd_rad_s`` and
    ``on_ground`` attributes (e.g. a ``QuadState`` for ground truth) may be passed instead.

    Attributes
    ----------
    pos_ned_m : tuple of float, shape (3,)
        Estimated position [m].
    vel_ned_m_s : tuple of float, shape (3,)
        Estimated velocity [m/s].
    rates_frd_rad_s : tuple of float, shape (3,)
        Body rates [rad/s].
    quat_wxyz : tuple of float, shape (4,), optional
        Attitude quaternion, body FRD -> NED.
    euler_rad : tuple of float, shape (3,), optional
        ``(roll, pitch, yaw)`` ZYX Euler angles [rad].
    on_ground : bool
        Land-detector hint: velocity-xy and rate integrators are held at zero, and the yaw
        setpoint follows the vehicle, while on the ground.
    """

    pos_ned_m: tuple[float, float, float]
    vel_ned_m_s: tuple[float, float, float]
    rates_frd_rad_s: tuple[float, float, float]
    quat_wxyz: tuple[float, float, float, float] | None = None
    euler_rad: tuple[float, float, float] | None = None
    on_ground: bool = False

    def __post_init__(self) -> None:
        if self.quat_wxyz is None:
            if self.euler_rad is None:
                raise ValueError("NavState needs quat_wxyz or euler_rad")
            self.quat_wxyz = euler_to_quat(*self.euler_rad)
        elif self.euler_rad is None:
            self.euler_rad = quat_to_euler(*self.quat_wxyz)
