"""Policies: what the UAV does each step when the reflex does not override it.

A :class:`Policy` maps the estimated pose (and what the mission knows) to one of the paper's search
actions. :class:`LawnmowerPolicy` is the coverage baseline (a boustrophedon path over the known map,
flown with Forward and Turn actions); the ABT planner (companion.planner) implements the same
interface.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from companion.actions import Action, ActionSpeeds, Pose
from companion.frames import wrap_pi

__all__ = ["LawnmowerPolicy", "Policy"]


class Policy(Protocol):
    """Chooses the next search action."""

    def decide(self, pose: Pose) -> Action:
        """The action for the step that starts at ``pose`` (world ENU estimate)."""
        ...

    @property
    def done(self) -> bool:
        """True when the policy has nothing left to do (the mission then lands)."""
        ...


class LawnmowerPolicy:
    """Follow waypoints with the paper's actions: turn towards the next one, then fly Forward.

    Parameters
    ----------
    waypoints_m : (N, 2) array
        World ENU waypoints (e.g. :func:`companion.planner.lawnmower.lawnmower_path`).
    speeds : ActionSpeeds
    reach_m : float
        A waypoint counts as reached within this distance (default: one Forward step).
    """

    def __init__(self, waypoints_m: np.ndarray, speeds: ActionSpeeds, reach_m: float | None = None) -> None:
        self.waypoints_m = np.asarray(waypoints_m, dtype=float).reshape(-1, 2)
        self.speeds = speeds
        self.reach_m = reach_m if reach_m is not None else 0.6 * speeds.v_x_m_s * speeds.t_f_s
        self.index = 0

    @property
    def done(self) -> bool:
        """All waypoints reached."""
        return self.index >= len(self.waypoints_m)

    def decide(self, pose: Pose) -> Action:
        """Turn when the bearing error exceeds half a turn step, else Forward; Hover when done."""
        while not self.done:
            wx, wy = self.waypoints_m[self.index]
            if math.hypot(wx - pose.x_m, wy - pose.y_m) > self.reach_m:
                break
            self.index += 1
        if self.done:
            return Action.HOVER
        wx, wy = self.waypoints_m[self.index]
        bearing_err = wrap_pi(math.atan2(wy - pose.y_m, wx - pose.x_m) - pose.yaw_rad)
        half_turn = 0.5 * self.speeds.v_psi_rad_s * self.speeds.t_f_s
        if bearing_err > half_turn:
            return Action.TURN_LEFT
        if bearing_err < -half_turn:
            return Action.TURN_RIGHT
        return Action.FORWARD
