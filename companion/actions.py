"""The paper's action set and its kinematics: each action is a pose change over one manoeuvre t_f.

Search actions: Forward, Turn-left, Turn-right, Hover, Go-up, Go-down. Avoidance actions (fired by the
reflex only): Backward, Go-left, Go-right, Go-up, Go-down. With speeds (v_x, v_y, v_z, v_psi):

=========== ======================== ====================
action      body displacement        yaw change
=========== ======================== ====================
Forward     (+v_x t_f, 0, 0)         0
Backward    (-v_x t_f / 2, 0, 0)     0
Go-left     (0, +v_y t_f, 0)         0
Go-right    (0, -v_y t_f, 0)         0
Go-up       (0, 0, +v_z t_f)         0
Go-down     (0, 0, -v_z t_f)         0
Turn-left   0                        +v_psi t_f (CCW)
Turn-right  0                        -v_psi t_f
Hover       0                        0
=========== ======================== ====================

Body axes here are forward / left / up (ENU-style), so a body displacement (f, l, u) from a pose
(x, y, z, psi) lands at x + f cos psi - l sin psi, y + f sin psi + l cos psi, z + u.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import TYPE_CHECKING

import numpy as np

from companion.frames import wrap_pi

if TYPE_CHECKING:
    from companion.config import CompanionConfig

__all__ = ["AVOIDANCE_ACTIONS", "SEARCH_ACTIONS", "Action", "ActionSpeeds", "CarriedMotion", "Pose", "action_reference",
           "apply_action", "braked_end_m"]


class Action(Enum):
    """The manoeuvres of the Ob-Dec-POMDP."""

    FORWARD = "forward"
    BACKWARD = "backward"
    GO_LEFT = "go-left"
    GO_RIGHT = "go-right"
    GO_UP = "go-up"
    GO_DOWN = "go-down"
    TURN_LEFT = "turn-left"
    TURN_RIGHT = "turn-right"
    HOVER = "hover"


SEARCH_ACTIONS = (Action.FORWARD, Action.TURN_LEFT, Action.TURN_RIGHT, Action.HOVER, Action.GO_UP, Action.GO_DOWN)
AVOIDANCE_ACTIONS = (Action.BACKWARD, Action.GO_LEFT, Action.GO_RIGHT, Action.GO_UP, Action.GO_DOWN)


@dataclass(frozen=True)
class ActionSpeeds:
    """Manoeuvre speeds and duration (paper defaults), and the steps they make in one ``t_f``."""

    v_x_m_s: float = 0.8
    v_y_m_s: float = 0.4
    v_z_m_s: float = 0.5
    v_psi_rad_s: float = math.radians(30.0)
    t_f_s: float = 1.0

    @classmethod
    def from_config(cls, cfg: CompanionConfig) -> ActionSpeeds:
        """The manoeuvre speeds and duration of ``[mission]``."""
        m = cfg.mission
        return cls(m.v_x_m_s, m.v_y_m_s, m.v_z_m_s, math.radians(m.v_psi_deg_s), m.t_f_s)

    @property
    def forward_m(self) -> float:
        """Forward's step ``v_x t_f``, m."""
        return self.v_x_m_s * self.t_f_s

    @property
    def side_m(self) -> float:
        """Go-left's and Go-right's step ``v_y t_f``, m."""
        return self.v_y_m_s * self.t_f_s

    @property
    def climb_m(self) -> float:
        """Go-up's and Go-down's step ``v_z t_f``, m."""
        return self.v_z_m_s * self.t_f_s

    @property
    def turn_rad(self) -> float:
        """Turn-left's and Turn-right's yaw step ``v_psi t_f``, rad."""
        return self.v_psi_rad_s * self.t_f_s


@dataclass(frozen=True)
class Pose:
    """World ENU pose: metres and radians."""

    x_m: float
    y_m: float
    z_m: float
    yaw_rad: float


@dataclass(frozen=True)
class CarriedMotion:
    """What the airframe carries into its next action, as offsets from where it is (x, y, m; in the frame of the
    caller: the odometry's in the tracker, the world's for a policy).

    Attributes
    ----------
    start_xy_m : tuple of float
        Where the next action starts: the reference's lead over the airframe (a string of actions flies as one
        reference, :meth:`companion.tracking.PlanTracker.plan_start`).
    stop_xy_m : tuple of float
        Where the airframe stops if the next action stops it (a turn, a hover, a climb): the start plus the
        reference's braking from its rate ``u``, ``u |u| / (2 a)``.
    """

    start_xy_m: tuple[float, float] = (0.0, 0.0)
    stop_xy_m: tuple[float, float] = (0.0, 0.0)

    def rotated(self, angle_rad: float) -> CarriedMotion:
        """The same offsets in a frame turned by ``angle_rad`` (counter-clockwise)."""
        c, s = math.cos(angle_rad), math.sin(angle_rad)
        return CarriedMotion(*((c * x - s * y, s * x + c * y) for x, y in (self.start_xy_m, self.stop_xy_m)))


def apply_action(pose: Pose, action: Action, speeds: ActionSpeeds) -> Pose:
    """The pose an action aims at from ``pose`` (see the module table)."""
    f = left = u = dpsi = 0.0
    if action is Action.FORWARD:
        f = speeds.forward_m
    elif action is Action.BACKWARD:
        f = -speeds.forward_m / 2
    elif action is Action.GO_LEFT:
        left = speeds.side_m
    elif action is Action.GO_RIGHT:
        left = -speeds.side_m
    elif action is Action.GO_UP:
        u = speeds.climb_m
    elif action is Action.GO_DOWN:
        u = -speeds.climb_m
    elif action is Action.TURN_LEFT:
        dpsi = speeds.turn_rad
    elif action is Action.TURN_RIGHT:
        dpsi = -speeds.turn_rad
    c, s = math.cos(pose.yaw_rad), math.sin(pose.yaw_rad)
    yaw = wrap_pi(pose.yaw_rad + dpsi)
    return Pose(pose.x_m + f * c - left * s, pose.y_m + f * s + left * c, pose.z_m + u, yaw)


def action_reference(start: Pose, target: Pose, velocity_m_s: tuple[float, float, float], t_f_s: float,
                     tau_s: float, brake_m_s2: float) -> tuple[Pose, tuple[float, float, float]]:
    r"""Where the setpoint of an action is ``tau_s`` into it, and its velocity feed-forward (world ENU).

    Flying an action as a position step makes the position loop lag behind while moving and overshoot
    when told to stop (about 0.5 m from the paper's 0.8 m/s with PX4-like gains); a reference with a
    feed-forward is tracked closely, so the UAV ends an action near where the model says it does.

    Horizontally, an action that moves (``target`` more than 1 cm from ``start``) runs at constant
    velocity along the segment and reaches ``target`` at ``t_f``:

    .. math::  r(\tau) = s + (t - s) \min(\tau / t_f, 1), \qquad \dot r = (t - s) / t_f \ (\tau < t_f)

    An action that does not (a turn, a hover, a climb) brakes from the current velocity :math:`v_0` at
    ``brake_m_s2`` (a) and holds where that ends:

    .. math::  r(\tau) = s + v_0 \tau_b - \tfrac{1}{2} a \hat v_0 \tau_b^2, \quad
               \dot r = v_0 - a \hat v_0 \tau_b, \qquad \tau_b = \min(\tau, |v_0| / a)

    Vertically the same constant-velocity rule applies to ``target.z_m``; the yaw is ``target``'s.

    Parameters
    ----------
    start, target : Pose
        The estimate when the action was chosen, and the action's target (:func:`apply_action`).
    velocity_m_s : tuple of float, shape (3,)
        World ENU velocity when the action was chosen, m/s.
    t_f_s, tau_s : float
        Action duration and time into it, s.
    brake_m_s2 : float
        Horizontal deceleration of a stop, m/s^2 (> 0).

    Returns
    -------
    (Pose, tuple of float)
        Reference pose and velocity feed-forward (m/s, ENU).
    """
    frac = min(max(tau_s / t_f_s, 0.0), 1.0)
    moving = tau_s < t_f_s
    dx, dy, dz = target.x_m - start.x_m, target.y_m - start.y_m, target.z_m - start.z_m
    if math.hypot(dx, dy) > 0.01:
        x, y = start.x_m + dx * frac, start.y_m + dy * frac
        vx, vy = (dx / t_f_s, dy / t_f_s) if moving else (0.0, 0.0)
    else:
        speed = math.hypot(velocity_m_s[0], velocity_m_s[1])
        ux, uy = (velocity_m_s[0] / speed, velocity_m_s[1] / speed) if speed > 1e-6 else (0.0, 0.0)
        tb = min(max(tau_s, 0.0), speed / brake_m_s2)
        along, v = speed * tb - 0.5 * brake_m_s2 * tb * tb, speed - brake_m_s2 * tb
        x, y, vx, vy = start.x_m + ux * along, start.y_m + uy * along, ux * v, uy * v
    z = start.z_m + dz * frac
    vz = dz / t_f_s if moving and abs(dz) > 0.01 else 0.0
    return Pose(x, y, z, target.yaw_rad), (vx, vy, vz)


def braked_end_m(start: Pose, target: Pose, t_f_s: float, brake_m_s2: float) -> np.ndarray | None:
    """Where a move from ``start`` to ``target`` over ``t_f_s`` ends once the reference has braked from its speed
    ``u = |d| / t_f`` at ``brake_m_s2`` (a): the straight path on by ``u^2 / (2 a)``, world point, shape (3,), m.
    None when the move does not move (under 1 micrometre)."""
    a = np.array([start.x_m, start.y_m, start.z_m])
    d = np.array([target.x_m, target.y_m, target.z_m]) - a
    length_m = float(np.linalg.norm(d))
    if length_m < 1e-6:
        return None
    u = length_m / t_f_s
    return a + d * (1.0 + u * u / (2.0 * brake_m_s2) / length_m)
