r"""The reference path: where each reference lies in the autopilot's odometry frame, and how the plan follows the
estimate.

The estimate chooses the action, the airframe flies the action's body displacement from the odometry pose
(:mod:`companion.reference` says why): an action starts from the last reference while the UAV tracks it, so that
a string of actions flies as one smooth reference; a world point (the landing spot) is mapped into the odometry
frame through the estimate; and after each step the plan moves by the estimate's small corrections (the
odometry's drift flown out), never by a relocalisation. Every reference passes :class:`ReferenceLimiter`.
"""

from __future__ import annotations

import math

from companion.actions import ActionSpeeds, CarriedMotion, Pose
from companion.frames import wrap_pi, yaw_enu_to_ned
from companion.reference import ReferenceLimiter

__all__ = ["CORRECTION_JUMP_M", "CORRECTION_SIGMA_M", "PLAN_TRACK_M", "PlanTracker", "shifted", "world_to_odom"]
#: An action starts from the last reference while the odometry is within this of it (the UAV tracks its plan),
#: else from the odometry pose, m.
PLAN_TRACK_M = 0.3
#: A correction larger than this within one step is a relocalisation: it moves the plan, never the aircraft, m.
CORRECTION_JUMP_M = 0.3
#: Corrections are followed only while the estimate's largest position sigma is at most this: those of a converged
#: estimate are the odometry's drift; those of one still converging (after take-off, after open space) fix the
#: estimate, and move the plan only, m.
CORRECTION_SIGMA_M = 0.3

#: A position setpoint in local NED: north, east, down (m), NED yaw (rad), and the NED velocity feed-forward (m/s).
NedSetpoint = tuple[float, float, float, float, tuple[float, float, float] | None]


def world_to_odom(point: Pose, est: Pose, odo: Pose) -> Pose:
    r"""A world point in the odometry frame, through the estimate ``est`` and the odometry pose ``odo`` of the
    same instant (for a move to a world point only).

    With the estimate (x, y, psi) and the odometry pose (x_o, y_o, psi_o), the odometry frame is the world
    turned by :math:`\delta = \psi_o - \psi`::

        p_o = (x_o, y_o) + R(delta) (p - (x, y)),   psi_p,o = psi_p + delta,   z unchanged (not drifted)
    """
    delta = wrap_pi(odo.yaw_rad - est.yaw_rad)
    c, s = math.cos(delta), math.sin(delta)
    dx, dy = point.x_m - est.x_m, point.y_m - est.y_m
    return Pose(odo.x_m + c * dx - s * dy, odo.y_m + s * dx + c * dy, point.z_m, wrap_pi(point.yaw_rad + delta))


def shifted(p: Pose, d_m: tuple[float, float]) -> Pose:
    """``p`` moved horizontally by ``d_m``."""
    return Pose(p.x_m + d_m[0], p.y_m + d_m[1], p.z_m, p.yaw_rad)


class PlanTracker:
    """The references the mission streams (odometry frame), and the estimate's corrections flown out.

    Parameters
    ----------
    speeds : ActionSpeeds
    brake_m_s2 : float
        The limiter's deceleration (``mission.brake_m_s2``), m/s^2.

    Attributes
    ----------
    limiter : ReferenceLimiter
        Every reference sent.
    shift_m : tuple of float
        How far the last step's correction moved the plan (odometry frame), m.
    """

    def __init__(self, speeds: ActionSpeeds, brake_m_s2: float) -> None:
        self.limiter = ReferenceLimiter(speeds, brake_m_s2)
        self._v_x_m_s = speeds.v_x_m_s
        self._mapping: tuple[Pose, Pose] | None = None  # (estimate, odometry) at the last step
        self._pending_m = (0.0, 0.0)  # estimate corrections not yet flown (odometry frame)
        self.shift_m = (0.0, 0.0)

    def reset(self, here: Pose) -> None:
        """The reference starts at ``here`` at rest, with no correction queued (e.g. before OFFBOARD)."""
        self.limiter.reset(here)
        self._pending_m = (0.0, 0.0)

    def plan_start(self, odo: Pose, odo_velocity_m_s: tuple[float, float, float],
                   from_odometry: bool = False) -> tuple[Pose, tuple[float, float, float]]:
        """Where the next action starts (odometry frame) and with what velocity: the last reference while the UAV
        (at the odometry pose ``odo``) tracks it (within :data:`PLAN_TRACK_M`), so that a string of actions flies
        as one smooth reference; else, and always for an avoidance (``from_odometry``: the reference may lie
        towards what is avoided), where the odometry is, at its velocity."""
        ref = self.limiter.last
        if self._tracks(odo) and not from_odometry:
            return ref, (*self.limiter.velocity_m_s, 0.0)
        self.limiter.reset(odo, odo_velocity_m_s[:2])
        return odo, odo_velocity_m_s

    def carried(self, odo: Pose, odo_velocity_m_s: tuple[float, float, float]) -> CarriedMotion:
        """What the airframe at the odometry pose ``odo`` carries into the next policy action (odometry frame):
        where :meth:`plan_start` starts it, and where the airframe stops if it stops (the reference's braking,
        as :func:`companion.actions.action_reference` flies it). A Forward decided at 0.8 m/s with the reference
        0.3 m ahead stops 0.5 m on; a Go-up chosen at 1.06 m/s towards a door met its lintel 0.5 m on."""
        ref = self.limiter.last
        if ref is not None and self._tracks(odo):
            (sx, sy), (ux, uy) = (ref.x_m - odo.x_m, ref.y_m - odo.y_m), self.limiter.velocity_m_s
        else:
            (sx, sy), (ux, uy) = (0.0, 0.0), odo_velocity_m_s[:2]
        k = math.hypot(ux, uy) / (2.0 * self.limiter.accel_m_s2)
        return CarriedMotion((sx, sy), (sx + k * ux, sy + k * uy))

    def _tracks(self, odo: Pose) -> bool:
        """Whether the UAV at the odometry pose ``odo`` tracks the last reference (within :data:`PLAN_TRACK_M`)."""
        ref = self.limiter.last
        return ref is not None and math.dist((ref.x_m, ref.y_m, ref.z_m), (odo.x_m, odo.y_m, odo.z_m)) <= PLAN_TRACK_M

    def commanded_velocity_m_s(self, odo: Pose, position_gain_1_s: float) -> tuple[float, float]:
        """The horizontal velocity the autopilot commands now (odometry frame, m/s): the last reference's rate plus
        the gain times its lead over the odometry pose ``odo``, ``v_cmd = u + K_p (r - p_o)``. A reference up to
        :data:`PLAN_TRACK_M` ahead of a lagging UAV made it fly 1.2 m/s on a 0.8 m/s reference, towards a corner."""
        (ux, uy), ref = self.limiter.velocity_m_s, self.limiter.last
        if ref is None:
            return ux, uy
        return ux + position_gain_1_s * (ref.x_m - odo.x_m), uy + position_gain_1_s * (ref.y_m - odo.y_m)

    def to_odom(self, point: Pose, est: Pose, odo: Pose) -> Pose:
        """A world point in the odometry frame (:func:`world_to_odom`) for a move to it, which already counts
        every correction of the estimate so far: those still queued are dropped, or they would be flown twice
        (seen: a landing approach carried 0.45 m of queued correction past its spot and into a wall)."""
        self._pending_m = (0.0, 0.0)
        return world_to_odom(point, est, odo)

    def setpoint(self, ref: Pose, velocity_m_s: tuple[float, float, float] | None, dt_s: float) -> NedSetpoint:
        """An odometry-frame reference (and feed-forward) through the limiter, as local NED."""
        out = self.limiter.limit(ref, velocity_m_s, dt_s)
        p, v = out.pose, out.velocity_m_s
        vel_ned = (v[1], v[0], -v[2]) if velocity_m_s is not None else None
        return p.y_m, p.x_m, -p.z_m, yaw_enu_to_ned(p.yaw_rad), vel_ned

    def follow(self, est: Pose, odo: Pose, have_odometry: bool, sigma_max_m: float, dt_s: float,
               drift_rate_m_s: tuple[float, float] = (0.0, 0.0)) -> None:
        r"""After a step: how far the plan moves (odometry frame) to follow the estimate's latest correction.

        The estimate moved by :math:`\Delta\hat p` and the odometry by :math:`\Delta p_o` over the step; what the
        odometry did not see is the estimate's correction, which in the odometry frame (turned by delta) is::

            c = (p_o' - p_o) - R(delta') (p' - p)

        A small one of a converged estimate (``|c| <= CORRECTION_JUMP_M``, ``sigma_max_m`` <=
        :data:`CORRECTION_SIGMA_M`: the rangers pulling the estimate back as the odometry drifts) is queued and
        flown at most v_x (the reference's own limit; 0.4 m/s lagged behind the paper's drift), with its rate as a
        feed-forward, so the airframe stays where the estimate says without a dash. An estimate still converging
        (after take-off, after open space) moves its mean towards the truth while the aircraft stays, so its
        corrections are not flown; only the part its drift-rate states predict is, the localiser's odometry
        drift rate ``b`` (``drift_rate_m_s``, world, m/s: the odometry reads ``b`` more than the motion, so an
        aircraft holding the odometry creeps by ``-b dt``)::

            c_b = R(delta') b dt

        (unobserved, ``b`` falls back to 0 with its Gauss-Markov prior, and nothing is flown). A larger
        correction (a relocalisation) is dropped with what was queued, and moves only the next plan (the next
        decision, the next world target). Sets :attr:`shift_m` for the step.
        """
        prev, self._mapping = self._mapping, (est, odo)
        self.shift_m = (0.0, 0.0)
        if prev is None or not have_odometry:
            return
        delta = wrap_pi(odo.yaw_rad - est.yaw_rad)
        c, s = math.cos(delta), math.sin(delta)
        ex, ey = est.x_m - prev[0].x_m, est.y_m - prev[0].y_m
        cx = (odo.x_m - prev[1].x_m) - (c * ex - s * ey)
        cy = (odo.y_m - prev[1].y_m) - (s * ex + c * ey)
        if math.hypot(cx, cy) > CORRECTION_JUMP_M:
            self._pending_m = (0.0, 0.0)
            return
        if sigma_max_m > CORRECTION_SIGMA_M:
            self._pending_m = (0.0, 0.0)
            bx, by = drift_rate_m_s
            cx, cy = (c * bx - s * by) * dt_s, (s * bx + c * by) * dt_s
        px, py = self._pending_m[0] + cx, self._pending_m[1] + cy
        n, step = math.hypot(px, py), self._v_x_m_s * dt_s
        k = 1.0 if n <= step else step / n
        self.shift_m = (px * k, py * k)
        self._pending_m = (px - self.shift_m[0], py - self.shift_m[1])
        self.limiter.shift(*self.shift_m)

    def with_shift_rate(self, velocity_m_s: tuple[float, float, float], dt_s: float) -> tuple[float, float, float]:
        """A feed-forward plus the rate at which the last step's correction moved the plan (so that the position
        loop does not lag behind a drift being flown out)."""
        return velocity_m_s[0] + self.shift_m[0] / dt_s, velocity_m_s[1] + self.shift_m[1] / dt_s, velocity_m_s[2]
