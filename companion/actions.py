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

__all__ = ["AVOIDANCE_ACTIONS", "SEARCH_ACTIONS", "Action", "ActionSpeeds", "Pose", "apply_action"]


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
    """Manoeuvre speeds and duration (paper defaults)."""

    v_x_m_s: float = 0.8
    v_y_m_s: float = 0.4
    v_z_m_s: float = 0.5
    v_psi_rad_s: float = math.radians(30.0)
    t_f_s: float = 1.0


@dataclass(frozen=True)
class Pose:
    """World ENU pose: metres and radians."""

    x_m: float
    y_m: float
    z_m: float
    yaw_rad: float


def apply_action(pose: Pose, action: Action, speeds: ActionSpeeds) -> Pose:
    """The pose an action aims at from ``pose`` (see the module table)."""
    t = speeds.t_f_s
    f = left = u = dpsi = 0.0
    if action is Action.FORWARD:
        f = speeds.v_x_m_s * t
    elif action is Action.BACKWARD:
        f = -speeds.v_x_m_s * t / 2
    elif action is Action.GO_LEFT:
        left = speeds.v_y_m_s * t
    elif action is Action.GO_RIGHT:
        left = -speeds.v_y_m_s * t
    elif action is Action.GO_UP:
        u = speeds.v_z_m_s * t
    elif action is Action.GO_DOWN:
        u = -speeds.v_z_m_s * t
    elif action is Action.TURN_LEFT:
        dpsi = speeds.v_psi_rad_s * t
    elif action is Action.TURN_RIGHT:
        dpsi = -speeds.v_psi_rad_s * t
    c, s = math.cos(pose.yaw_rad), math.sin(pose.yaw_rad)
    yaw = (pose.yaw_rad + dpsi + math.pi) % (2 * math.pi) - math.pi
    return Pose(pose.x_m + f * c - left * s, pose.y_m + f * s + left * c, pose.z_m + u, yaw)
