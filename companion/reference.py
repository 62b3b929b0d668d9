r"""The reference the companion streams to the autopilot, in the autopilot's own (smooth) odometry frame.

Why the odometry frame
----------------------
The EKF may correct its estimate by metres in one ranger update (a relocalisation). A reference computed
from the estimate at every setpoint carries that jump to the airframe: the autopilot then flies the
correction at its own top speed (seen: a 1.7 m jump during the initialisation hover, flown at 1.8 m/s
into a wall). The odometry the autopilot holds drifts, but smoothly (0.2 m per sqrt(s)), so the
companion flies everything in that frame:

* an action is a body-frame displacement (:func:`companion.actions.apply_action`); it is applied to the
  *odometry* pose when the action starts, so the estimate only decides *which* action (the plan), never
  where the airframe is now;
* a hover holds the odometry point where it began, moved only by the small corrections of a converged estimate
  (the odometry's drift flown out, at most v_x; :meth:`companion.tracking.PlanTracker.follow`): a
  correction larger than 0.3 m in a step, or one of an estimate still converging, moves the next plan only;
* a move to a world point (the landing spot) maps the point into the odometry frame through the estimate
  once per manoeuvre, and :class:`ReferenceLimiter` makes the reference travel there at the paper's speeds:
  a relocalisation moves where the move ends, not the aircraft.

The *odometry pose* is the autopilot's local NED pose written as ENU, so that every world-frame helper
applies unchanged: ``x = east, y = north, z = -down`` (altitude above the take-off floor) and the ENU yaw
of the odometry's heading.

The limiter
-----------
Every reference passes :meth:`ReferenceLimiter.limit`. With the previous reference ``r_-``, its rate
``u_- = (r_- - r_--) / dt`` and the requested reference ``r`` (all odometry frame), over ``dt``::

    |r_xy - r_-,xy| <= min(v_h, |u_-,xy| + a dt) dt        v_h = v_x    (the fastest horizontal action)
    |r_z - r_-,z|   <= v_z dt
    |wrap(psi - psi_-)| <= v_psi dt
    |v_ff,xy| <= v_h,  |v_ff,z| <= v_z,  |v_ff,xy - v_ff,-,xy| <= a dt     (the velocity feed-forward)

with ``a`` = ``mission.brake_m_s2``: the reference never moves faster than the paper's speeds nor speeds up
faster than the configured deceleration. Slowing down is not limited (stopping is always allowed). A
clipped position is moved along the request's direction, so the reference still heads where it was told.
A plan shift (:meth:`ReferenceLimiter.shift`: the estimate's small correction, or the odometry's drift, being
flown out) counts in the first bound: the shift and the motion together travel at most ``v_h``. Counted apart,
they flew at up to twice v_x (seen: a UAV moving to its landing spot at 1.6 m/s, its estimate converging).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.actions import ActionSpeeds, Pose
from companion.frames import wrap_pi

__all__ = ["LimitedReference", "ReferenceLimiter"]


@dataclass(frozen=True)
class LimitedReference:
    """A reference after :meth:`ReferenceLimiter.limit`: odometry-frame pose (ENU-style, see the module) and
    velocity feed-forward ``(v_x, v_y, v_z)`` in the same frame, m/s."""

    pose: Pose
    velocity_m_s: tuple[float, float, float]
    clipped: bool


class ReferenceLimiter:
    """Limits each reference to the paper's speeds and the configured acceleration (module docstring).

    Parameters
    ----------
    speeds : ActionSpeeds
        v_x (horizontal limit), v_z, v_psi.
    accel_m_s2 : float
        Largest increase of the reference's horizontal speed per second, m/s^2 (``mission.brake_m_s2``).
    """

    def __init__(self, speeds: ActionSpeeds, accel_m_s2: float) -> None:
        if accel_m_s2 <= 0.0:
            raise ValueError(f"accel_m_s2 must be > 0, got {accel_m_s2}")
        self.v_h_m_s = max(speeds.v_x_m_s, speeds.v_y_m_s)
        self.v_z_m_s = speeds.v_z_m_s
        self.v_psi_rad_s = speeds.v_psi_rad_s
        self.accel_m_s2 = accel_m_s2
        self._last: Pose | None = None
        self._shifted_xy = (0.0, 0.0)  # the plan shifts since the last reference, m
        self._rate_xy = (0.0, 0.0)  # the last reference's horizontal rate, m/s
        self._ff_xy = (0.0, 0.0)  # the last velocity feed-forward, m/s

    @property
    def last(self) -> Pose | None:
        """The last reference sent (odometry frame), or None before the first / after :meth:`reset`."""
        return self._last

    @property
    def velocity_m_s(self) -> tuple[float, float]:
        """The last reference's horizontal rate (odometry frame, m/s): what the UAV is told to fly now."""
        return self._rate_xy

    def reset(self, pose: Pose, velocity_xy_m_s: tuple[float, float] = (0.0, 0.0)) -> None:
        """Start from ``pose`` moving at ``velocity_xy_m_s`` (e.g. the odometry pose, at rest, when offboard starts;
        where the UAV is, at its speed, after it was pushed off its reference)."""
        self._last = pose
        self._shifted_xy = (0.0, 0.0)
        self._rate_xy = self._ff_xy = _clip_norm(*velocity_xy_m_s, self.v_h_m_s)

    def shift(self, dx_m: float, dy_m: float) -> None:
        """Move the last reference by (dx, dy): the plan itself moved (the mission follows a small correction of
        the estimate). The next :meth:`limit` counts it with the motion against ``v_h``."""
        if self._last is not None:
            p = self._last
            self._last = Pose(p.x_m + dx_m, p.y_m + dy_m, p.z_m, p.yaw_rad)
            self._shifted_xy = (self._shifted_xy[0] + dx_m, self._shifted_xy[1] + dy_m)

    def limit(self, pose: Pose, velocity_m_s: tuple[float, float, float] | None, dt_s: float) -> LimitedReference:
        """The reference ``pose`` (odometry frame) with its feed-forward, limited over ``dt_s`` (> 0) since the last.

        Returns
        -------
        LimitedReference
            What to send; ``clipped`` when a limit changed it.
        """
        vx, vy, vz = velocity_m_s if velocity_m_s is not None else (0.0, 0.0, 0.0)
        last = self._last
        if last is None or dt_s <= 0.0:
            self._last = pose
            return LimitedReference(pose, (vx, vy, vz), False)
        clipped = False
        sx, sy = self._shifted_xy
        self._shifted_xy = (0.0, 0.0)
        # the horizontal travel since the reference before the shifts: the motion asked for plus the shifts
        dx, dy, dz = pose.x_m - last.x_m + sx, pose.y_m - last.y_m + sy, pose.z_m - last.z_m
        step_h = min(self.v_h_m_s, math.hypot(*self._rate_xy) + self.accel_m_s2 * dt_s) * dt_s
        d_h = math.hypot(dx, dy)
        if d_h > step_h * (1.0 + 1e-9):
            dx, dy, clipped = dx * step_h / d_h, dy * step_h / d_h, True
        dx, dy = dx - sx, dy - sy  # from the shifted reference
        step_z = self.v_z_m_s * dt_s
        if abs(dz) > step_z * (1.0 + 1e-9):
            dz, clipped = math.copysign(step_z, dz), True
        dpsi = wrap_pi(pose.yaw_rad - last.yaw_rad)
        step_psi = self.v_psi_rad_s * dt_s
        if abs(dpsi) > step_psi * (1.0 + 1e-9):
            dpsi, clipped = math.copysign(step_psi, dpsi), True
        out = Pose(last.x_m + dx, last.y_m + dy, last.z_m + dz, wrap_pi(last.yaw_rad + dpsi))
        # feed-forward: within the speeds, and speeding up by at most a dt
        fx, fy = _clip_norm(vx, vy, self.v_h_m_s)
        gx, gy = fx - self._ff_xy[0], fy - self._ff_xy[1]
        if math.hypot(gx, gy) > self.accel_m_s2 * dt_s and math.hypot(fx, fy) > math.hypot(*self._ff_xy):
            gx, gy = _clip_norm(gx, gy, self.accel_m_s2 * dt_s)
            fx, fy = self._ff_xy[0] + gx, self._ff_xy[1] + gy
        fz = max(-self.v_z_m_s, min(self.v_z_m_s, vz))
        clipped = clipped or (fx, fy, fz) != (vx, vy, vz)
        self._rate_xy = ((dx + sx) / dt_s, (dy + sy) / dt_s)
        self._ff_xy = (fx, fy)
        self._last = out
        return LimitedReference(out, (fx, fy, fz), clipped)


def _clip_norm(x: float, y: float, limit: float) -> tuple[float, float]:
    n = math.hypot(x, y)
    return (x, y) if n <= limit else (x * limit / n, y * limit / n)
