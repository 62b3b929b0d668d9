"""Backend-independent part of the quadrotor physics: parameters, state, interface, shared maths.

Frames and units (the whole ``sitl_harness.physics`` package):

* World frame: local NED, metres, origin at the hall's world origin. The harness maps world ENU
  ``(x_e, y_n, z_up)`` to NED as ``n = y_enu, e = x_enu, d = -z_enu``; physics only sees NED.
  The floor is the plane ``d = 0``; positive ``d`` is *below* the floor.
* Body frame: FRD (x forward, y right, z down), origin at the centre of gravity (CG).
* Attitude quaternion ``q = (w, x, y, z)`` rotates body-frame vectors into NED:
  ``v_ned = R(q) v_frd``. Euler angles are ZYX (yaw, then pitch, then roll), yaw in (-pi, pi].
* Rotor ``i`` (PX4 quad-X actuator order: 0 front-right, 1 rear-left, 2 front-left, 3 rear-right)
  receives a normalised command ``u_cmd in [0, 1]``. A first-order lag gives the rotor state ``u``
  and the thrust is ``T = thrust_max * u**2`` along body -z.

Both backends share :func:`motor_lag_thrust` so that they apply exactly the same rotor forces.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

G_M_S2 = 9.80665
"""Standard gravity [m/s^2] used by the flat-earth backend and the controller."""


@dataclass(frozen=True)
class QuadParams:
    """Physical parameters of an Iris-class quadrotor (SI units, body FRD).

    Attributes
    ----------
    mass_kg : float
        Total mass [kg].
    inertia_kg_m2 : tuple of float, shape (3,)
        Principal moments of inertia ``(Ixx, Iyy, Izz)`` about the CG [kg m^2]; products are zero.
    rotor_pos_frd_m : tuple of tuple of float, shape (4, 3)
        Rotor hub positions relative to the CG in body FRD [m], PX4 quad-X order.
    rotor_dir : tuple of int, shape (4,)
        Spin direction seen from above: +1 counter-clockwise, -1 clockwise. A CCW rotor's reaction
        torque on the airframe points along +z_FRD (yaws the nose right).
    thrust_max_n : float
        Thrust of one rotor at full command [N]; ``T = thrust_max_n * u**2``.
    km_m : float
        Yaw-moment coefficient [N m per N of thrust]: ``N_i = km_m * rotor_dir[i] * T_i``.
    motor_tau_s : float
        Time constant of the first-order rotor lag [s].
    drag_lin_n_s_m : float
        Linear airframe drag coefficient [N/(m/s)]: ``F = -c1 v - c2 |v| v`` in NED.
    drag_quad_n_s2_m2 : float
        Quadratic airframe drag coefficient [N/(m/s)^2].
    leg_height_m : float
        Height of the CG above the foot contact points [m].
    foot_xy_frd_m : tuple of tuple of float, shape (4, 2)
        Foot positions ``(x, y)`` in body FRD [m]; the feet lie ``leg_height_m`` below the CG.
    frame_size_m : float
        Overall frame size (rotor tip to rotor tip) [m], for collision checks in the harness.
    contact_k_n_m : float
        Vertical spring stiffness of one foot [N/m].
    contact_c_n_s_m : float
        Vertical damping of one foot [N/(m/s)].
    contact_mu : float
        Foot-floor friction coefficient (static and dynamic) [-].
    """

    mass_kg: float = 1.5
    inertia_kg_m2: tuple[float, float, float] = (0.029125, 0.029125, 0.055225)
    rotor_pos_frd_m: tuple[tuple[float, float, float], ...] = (
        (0.13, 0.22, 0.0),
        (-0.13, -0.22, 0.0),
        (0.13, -0.22, 0.0),
        (-0.13, 0.22, 0.0),
    )
    rotor_dir: tuple[int, int, int, int] = (1, 1, -1, -1)
    thrust_max_n: float = 7.07
    km_m: float = 0.06
    motor_tau_s: float = 0.02
    drag_lin_n_s_m: float = 0.20
    drag_quad_n_s2_m2: float = 0.05
    leg_height_m: float = 0.10
    foot_xy_frd_m: tuple[tuple[float, float], ...] = (
        (0.12, 0.12),
        (-0.12, -0.12),
        (0.12, -0.12),
        (-0.12, 0.12),
    )
    frame_size_m: float = 0.3
    contact_k_n_m: float = 1500.0
    contact_c_n_s_m: float = 40.0
    contact_mu: float = 0.8

    @property
    def foot_pos_frd_m(self) -> tuple[tuple[float, float, float], ...]:
        """Foot contact points in body FRD [m], shape (4, 3): ``(x, y, +leg_height_m)``."""
        return tuple((x, y, self.leg_height_m) for x, y in self.foot_xy_frd_m)

    @property
    def structure_pos_frd_m(self) -> tuple[tuple[float, float, float], ...]:
        """Extra airframe contact points in body FRD [m], shape (5, 3): the 4 rotor hubs and the top.

        They only touch the floor after a crash (vehicle on its side or back), so a flipped vehicle
        rests on its frame instead of sinking through the floor. Same spring-damper as the feet.
        """
        top = (0.0, 0.0, -0.5 * self.leg_height_m)
        return (*self.rotor_pos_frd_m, top)

    @property
    def hover_thrust_frac(self) -> float:
        """Collective thrust fraction that balances gravity: ``m g / (4 T_max)`` [-]."""
        return self.mass_kg * G_M_S2 / (len(self.rotor_dir) * self.thrust_max_n)

    @property
    def hover_cmd(self) -> float:
        """Rotor command for hover, ``sqrt(hover_thrust_frac)`` [-]."""
        return math.sqrt(self.hover_thrust_frac)

    @property
    def static_compression_m(self) -> float:
        """Static compression of each foot spring when standing: ``m g / (4 k)`` [m]."""
        return self.mass_kg * G_M_S2 / (len(self.foot_xy_frd_m) * self.contact_k_n_m)


@dataclass(frozen=True)
class QuadState:
    """Ground-truth state of one vehicle after a physics step.

    Attributes
    ----------
    t_s : float
        Simulated time since ``reset`` [s].
    pos_ned_m : tuple of float, shape (3,)
        CG position in the local NED world frame [m]; standing on the floor ``d`` is about
        ``-(leg_height_m - static_compression_m)``.
    vel_ned_m_s : tuple of float, shape (3,)
        CG velocity in NED [m/s].
    quat_wxyz : tuple of float, shape (4,)
        Attitude quaternion, body FRD -> NED, scalar first (both backends report ``w >= 0``
        except at exactly 180 deg of yaw, where the sign is arbitrary).
    euler_rad : tuple of float, shape (3,)
        ``(roll, pitch, yaw)`` ZYX Euler angles [rad], yaw wrapped to (-pi, pi].
    rates_frd_rad_s : tuple of float, shape (3,)
        Body angular rates ``(p, q, r)`` [rad/s].
    specific_force_frd_m_s2 : tuple of float, shape (3,)
        Specific force (non-gravitational acceleration) at the CG in body FRD [m/s^2], what an
        ideal accelerometer reads; hovering or standing it is about ``(0, 0, -9.81)``.
    rotor_thrust_n : tuple of float, shape (4,)
        Thrust of each rotor after the motor lag [N], PX4 actuator order.
    on_ground : bool
        True while at least one foot touches the floor.
    """

    t_s: float
    pos_ned_m: tuple[float, float, float]
    vel_ned_m_s: tuple[float, float, float]
    quat_wxyz: tuple[float, float, float, float]
    euler_rad: tuple[float, float, float]
    rates_frd_rad_s: tuple[float, float, float]
    specific_force_frd_m_s2: tuple[float, float, float]
    rotor_thrust_n: tuple[float, float, float, float]
    on_ground: bool


_new = object.__new__
_setattr = object.__setattr__


def make_state(
    t_s: float,
    pos_ned_m: tuple[float, float, float],
    vel_ned_m_s: tuple[float, float, float],
    quat_wxyz: tuple[float, float, float, float],
    euler_rad: tuple[float, float, float],
    rates_frd_rad_s: tuple[float, float, float],
    specific_force_frd_m_s2: tuple[float, float, float],
    rotor_thrust_n: tuple[float, float, float, float],
    on_ground: bool,
) -> QuadState:
    """Build a :class:`QuadState` without the frozen-dataclass ``__init__`` (about 0.6 us faster).

    The result is an ordinary, equal-comparing, immutable ``QuadState``; only the construction
    path differs (one ``__dict__`` assignment instead of nine guarded ``__setattr__`` calls).
    """
    s = _new(QuadState)
    _setattr(
        s,
        "__dict__",
        {
            "t_s": t_s,
            "pos_ned_m": pos_ned_m,
            "vel_ned_m_s": vel_ned_m_s,
            "quat_wxyz": quat_wxyz,
            "euler_rad": euler_rad,
            "rates_frd_rad_s": rates_frd_rad_s,
            "specific_force_frd_m_s2": specific_force_frd_m_s2,
            "rotor_thrust_n": rotor_thrust_n,
            "on_ground": on_ground,
        },
    )
    return s


@runtime_checkable
class QuadPhysics(Protocol):
    """Interface of a quadrotor physics backend (SI units, local NED, body FRD).

    Attributes
    ----------
    dt_s : float
        Fixed base step [s], 1/250 by default.
    """

    dt_s: float

    def reset(self, pos_ned_m: Sequence[float], yaw_rad: float) -> QuadState:
        """Stand the vehicle on its feet on the floor under ``pos_ned_m[:2]`` with heading ``yaw_rad``."""
        ...

    def step(self, motor_cmd: Sequence[float]) -> QuadState:
        """Advance one base step with normalised rotor commands, shape (4,), PX4 order, in [0, 1]."""
        ...

    @property
    def state(self) -> QuadState:
        """State after the last ``reset``/``step``."""
        ...

    def stop(self) -> None:
        """Cut the motors for good (crash or kill): the vehicle falls and comes to rest on the floor."""
        ...


def euler_to_quat(roll_rad: float, pitch_rad: float, yaw_rad: float) -> tuple[float, float, float, float]:
    """ZYX Euler angles -> quaternion (w, x, y, z), body FRD -> NED.

    ``q = q_z(yaw) * q_y(pitch) * q_x(roll)`` with half angles ``c_a = cos(a/2), s_a = sin(a/2)``::

        w = cr cp cy + sr sp sy      x = sr cp cy - cr sp sy
        y = cr sp cy + sr cp sy      z = cr cp sy - sr sp cy
    """
    cr = math.cos(0.5 * roll_rad)
    sr = math.sin(0.5 * roll_rad)
    cp = math.cos(0.5 * pitch_rad)
    sp = math.sin(0.5 * pitch_rad)
    cy = math.cos(0.5 * yaw_rad)
    sy = math.sin(0.5 * yaw_rad)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def quat_to_euler(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """Quaternion (w, x, y, z) -> ZYX Euler ``(roll, pitch, yaw)`` [rad], yaw in (-pi, pi].

    roll = atan2(2(wx + yz), 1 - 2(x^2 + y^2)); pitch = asin(2(wy - zx));
    yaw = atan2(2(wz + xy), 1 - 2(y^2 + z^2))
    """
    sp = 2.0 * (w * y - z * x)
    sp = 1.0 if sp > 1.0 else (-1.0 if sp < -1.0 else sp)
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    if yaw == -math.pi:
        yaw = math.pi
    return (
        math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y)),
        math.asin(sp),
        yaw,
    )


class MotorLag:
    """First-order rotor lag and thrust map shared by all backends.

    Exact discretisation of ``du/dt = (u_cmd - u) / tau`` over one step ``dt``::

        u[k+1] = u[k] + a (u_cmd - u[k]),   a = 1 - exp(-dt / tau)
        T[k+1] = thrust_max * u[k+1]^2

    The thrust ``T[k+1]`` is held constant over the step it was computed for.
    """

    __slots__ = ("_a", "_tmax", "u0", "u1", "u2", "u3")

    def __init__(self, params: QuadParams, dt_s: float) -> None:
        self._a = 1.0 - math.exp(-dt_s / params.motor_tau_s) if params.motor_tau_s > 0.0 else 1.0
        self._tmax = params.thrust_max_n
        self.u0 = self.u1 = self.u2 = self.u3 = 0.0

    def cut(self) -> None:
        """Set all rotor states to zero (motors stopped)."""
        self.u0 = self.u1 = self.u2 = self.u3 = 0.0

    def update(self, motor_cmd: Sequence[float]) -> tuple[float, float, float, float]:
        """Advance the lag one step.

        Parameters
        ----------
        motor_cmd : sequence of float, shape (4,)
            Normalised commands, clipped to [0, 1].

        Returns
        -------
        tuple of float, shape (4,)
            Rotor thrusts [N].
        """
        c0, c1, c2, c3 = motor_cmd
        a = self._a
        tm = self._tmax
        # clip to [0, 1]; the lower clip first so that NaN -> 0
        c0 = c0 if c0 > 0.0 else 0.0
        c1 = c1 if c1 > 0.0 else 0.0
        c2 = c2 if c2 > 0.0 else 0.0
        c3 = c3 if c3 > 0.0 else 0.0
        # (rotor states below 1e-12 are flushed to 0 so that a stopped motor does not decay into
        # denormal floats, which are slow)
        u0 = self.u0 + a * ((c0 if c0 < 1.0 else 1.0) - self.u0)
        u1 = self.u1 + a * ((c1 if c1 < 1.0 else 1.0) - self.u1)
        u2 = self.u2 + a * ((c2 if c2 < 1.0 else 1.0) - self.u2)
        u3 = self.u3 + a * ((c3 if c3 < 1.0 else 1.0) - self.u3)
        self.u0 = u0 if u0 > 1e-12 else 0.0
        self.u1 = u1 if u1 > 1e-12 else 0.0
        self.u2 = u2 if u2 > 1e-12 else 0.0
        self.u3 = u3 if u3 > 1e-12 else 0.0
        return (tm * u0 * u0, tm * u1 * u1, tm * u2 * u2, tm * u3 * u3)


class QuadBackend:
    """What both backends share: the last state and the motor cut. Subclasses set ``_state``, ``_lag``
    (a :class:`MotorLag`) and ``_stopped`` in ``reset``."""

    _state: QuadState
    _lag: MotorLag
    _stopped: bool

    @property
    def state(self) -> QuadState:
        """State after the last :meth:`reset` / :meth:`step`."""
        return self._state

    def stop(self) -> None:
        """Cut the motors for good: thrust drops to zero, the vehicle falls and rests on its feet."""
        self._stopped = True
        self._lag.cut()
