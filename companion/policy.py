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

from companion.actions import Action, ActionSpeeds, CarriedMotion, Pose
from companion.frames import wrap_pi

__all__ = ["LawnmowerPolicy", "Policy"]


class Policy(Protocol):
    """Chooses the next search action."""

    def decide(self, pose: Pose, pose_sigma_m: float = 0.0, carried: CarriedMotion | None = None) -> Action:
        """The action for the step that starts at ``pose`` (world ENU estimate, whose largest position standard
        deviation is ``pose_sigma_m``, metres), the airframe carrying the motion ``carried`` (world offsets)."""
        ...

    @property
    def done(self) -> bool:
        """True when the policy has nothing left to do (the mission then lands)."""
        ...

    def observe(self, explored_cells_now: set[int], detected: bool) -> None:
        """What the step showed: every cell explored so far, and whether the target was seen."""
        ...

    def apply_peer_cells(self, cells: set[int] | frozenset[int]) -> int:
        """Cells a peer explored (confirmed by the mesh); returns how much of the belief they removed."""
        ...

    def statistics(self) -> dict[str, object]:
        """Figures of the last decision, for the flight log's planner channel."""
        ...


class LawnmowerPolicy:
    """Follow a waypoint path with the paper's actions: turn towards a point ahead on the path, else Forward.

    Steering is pure pursuit: the UAV aims at the point ``lookahead_m`` further along the current path
    segment than its own projection on it, so a sideways offset from the lane (drift, a reflex) is turned
    out instead of flown along; a turn is chosen when the bearing error exceeds half a turn step.

    Parameters
    ----------
    waypoints_m : (N, 2) array
        World ENU waypoints (e.g. :func:`companion.planner.lawnmower.lawnmower_path`).
    speeds : ActionSpeeds
    reach_m : float
        A waypoint counts as reached within this distance (default: 0.6 of a Forward step).
    lookahead_m : float
        Pure-pursuit look-ahead (default: 1.5 Forward steps).
    """

    def __init__(self, waypoints_m: np.ndarray, speeds: ActionSpeeds, reach_m: float | None = None,
                 lookahead_m: float | None = None) -> None:
        self.waypoints_m = np.asarray(waypoints_m, dtype=float).reshape(-1, 2)
        self.speeds = speeds
        step = speeds.forward_m
        self.reach_m = reach_m if reach_m is not None else 0.6 * step
        self.lookahead_m = lookahead_m if lookahead_m is not None else 1.5 * step
        self.index = 0

    @property
    def done(self) -> bool:
        """All waypoints reached."""
        return self.index >= len(self.waypoints_m)

    def observe(self, explored_cells_now: set[int], detected: bool) -> None:
        """Coverage flies its path whatever it sees: nothing to update."""

    def apply_peer_cells(self, cells: set[int] | frozenset[int]) -> int:
        """Coverage ignores the team: nothing removed."""
        return 0

    def statistics(self) -> dict[str, object]:
        """Progress along the path."""
        return {"waypoint": self.index, "waypoints": len(self.waypoints_m)}

    def _aim(self, x: float, y: float) -> np.ndarray:
        r"""The pursuit point on the segment a -> b.

        With :math:`t = \mathrm{clip}((p - a)\cdot(b - a) / |b - a|^2, 0, 1)` it is
        :math:`a + t (b - a) + L \hat{(b - a)}`, or b itself when less than L remains.
        """
        b = self.waypoints_m[self.index]
        if self.index == 0:
            return b
        a = self.waypoints_m[self.index - 1]
        ab = b - a
        length = float(np.hypot(*ab))
        if length < 1e-9:
            return b
        t = min(max(float(np.dot((x, y) - a, ab)) / (length * length), 0.0), 1.0)
        if (1.0 - t) * length <= self.lookahead_m:
            return b
        return a + (t + self.lookahead_m / length) * ab

    def decide(self, pose: Pose, pose_sigma_m: float = 0.0, carried: CarriedMotion | None = None) -> Action:
        """Turn when the bearing error to the pursuit point exceeds half a turn step, else Forward; Hover when done.

        ``pose_sigma_m`` and ``carried`` are not used: the lanes keep their own margin from the map (the mission's
        ``LAWNMOWER_CLEARANCE_M``), and the reflex guards the rest."""
        while not self.done:
            wx, wy = self.waypoints_m[self.index]
            if math.hypot(wx - pose.x_m, wy - pose.y_m) > self.reach_m:
                break
            self.index += 1
        if self.done:
            return Action.HOVER
        ax, ay = self._aim(pose.x_m, pose.y_m)
        bearing_err = wrap_pi(math.atan2(ay - pose.y_m, ax - pose.x_m) - pose.yaw_rad)
        half_turn = 0.5 * self.speeds.turn_rad  # exact: (0.5 v_psi) t_f = 0.5 (v_psi t_f)
        if bearing_err > half_turn:
            return Action.TURN_LEFT
        if bearing_err < -half_turn:
            return Action.TURN_RIGHT
        return Action.FORWARD
