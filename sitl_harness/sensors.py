"""Simulated sensors, computed from ground truth with the paper's noise, every one seeded.

* :class:`OdometryDrift`: the autopilot's GPS-denied odometry as a drifting rigid transform of truth.
* :class:`RangerArray`: six laser rangers (forward, back, left, right, up, down), each the nearest return over
  its field of view (:class:`~companion.world.BeamFan`).

Truth is handed in as local-NED-of-the-world quantities (north = world +y, east = world +x).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.world import BeamFan

__all__ = ["RANGERS", "TRUTH_FAN", "OdometryDrift", "OdometryNoise", "RangerArray", "RangerSpec"]

#: The simulated rangers' field of view: the VL53L1X's 27 deg in 7 sub-rays (4.5 deg apart: a flat wall reads within
#: 0.1 % of the continuous cone's nearest return).
TRUTH_FAN = BeamFan(rays=7)


@dataclass(frozen=True)
class OdometryNoise:
    """Odometry error model (paper defaults).

    Attributes
    ----------
    initial_sigma_m : float
        Standard deviation of the initial x, y localisation error, m (paper: 0.5): the vehicle really
        stands this far (per axis) from the start the scenario names, while its autopilot boots at the
        local origin (0, 0, 0) as PX4 does, so a companion that takes the scenario's start as its origin
        starts with exactly this error.
    drift_sigma_m : float
        Random-walk intensity in x, y per second of flight, m/sqrt(s) (paper: 0.2 m per 1 s manoeuvre).
    drift_yaw_sigma_deg : float
        Random-walk intensity in yaw per second of flight, deg/sqrt(s) (paper: 5 deg per manoeuvre).
    """

    initial_sigma_m: float = 0.5
    drift_sigma_m: float = 0.2
    drift_yaw_sigma_deg: float = 5.0

    @classmethod
    def off(cls) -> OdometryNoise:
        """No error at all: odometry equals truth relative to the start (for control-accuracy tests)."""
        return cls(0.0, 0.0, 0.0)


class OdometryDrift:
    r"""Dead-reckoning drift: the estimate is a rigid 2-D transform of truth that random-walks in flight.

    The estimate in the vehicle's local NED frame (origin where it booted, :math:`p_0`) is

    .. math::

        \hat p = R(e_\psi)\,(p - p_0) + b, \qquad \hat v = R(e_\psi)\,v, \qquad \hat\psi = \psi + e_\psi

    with :math:`b(0) = 0` and :math:`e_\psi(0) = 0` (the initial error is where the vehicle was put, see
    :class:`OdometryNoise`). In flight, every second of flight time k draws a drift increment
    :math:`w_k = (w_n, w_e, w_\psi) \sim N(0, \mathrm{diag}(\sigma_p^2, \sigma_p^2, \sigma_\psi^2))` and
    spreads it evenly over that second (a constant drift rate for the manoeuvre), keeping :math:`\hat p`
    continuous when the yaw error turns the frame:

    .. math::

        e_\psi \leftarrow e_\psi + w_\psi\,\Delta t, \qquad
        b \leftarrow b + w_{ne}\,\Delta t + \big(R(e_\psi^-) - R(e_\psi^+)\big)(p - p_0)

    At whole seconds of flight T the error is exactly a random walk, :math:`N(0, \sigma_p^2 T)` per axis
    and :math:`N(0, \sigma_\psi^2 T)` in yaw, the paper's 0.2 m and 5 deg per one-second manoeuvre;
    within a second it moves smoothly, as a real estimator's drift does, and the estimated velocity
    includes the drift rate, so the estimate is self-consistent (holding position on it, the vehicle
    really creeps). z is not drifted: the altitude comes from the downward laser, which the paper takes
    as exact.

    Parameters
    ----------
    start_ne_m : tuple of float
        Where the vehicle booted (north, east), world NED, m: the local frame's origin.
    noise : OdometryNoise
    rng : numpy.random.Generator
    """

    def __init__(self, start_ne_m: tuple[float, float], noise: OdometryNoise, rng: np.random.Generator) -> None:
        self.noise = noise
        self._rng = rng
        self._p0n, self._p0e = start_ne_m
        self.bias_n_m = 0.0
        self.bias_e_m = 0.0
        self.yaw_err_rad = 0.0
        self._c = 1.0
        self._s = 0.0
        self._rate = (0.0, 0.0, 0.0)  # drift of the current second: (n m/s, e m/s, yaw rad/s)
        self._left_s = 0.0  # flight time left in the current second

    def advance(self, n_m: float, e_m: float, dt_s: float, in_air: bool) -> None:
        """Drift the error over ``dt_s`` of flight at truth position (n_m, e_m); nothing on the ground."""
        if not in_air:
            self._rate = (0.0, 0.0, 0.0)
            self._left_s = 0.0
            return
        rn, re = n_m - self._p0n, e_m - self._p0e
        while dt_s > 1e-12:
            if self._left_s <= 1e-12:
                wn, we, wy = self._rng.normal(0.0, 1.0, 3)
                self._rate = (float(wn) * self.noise.drift_sigma_m, float(we) * self.noise.drift_sigma_m,
                              float(wy) * math.radians(self.noise.drift_yaw_sigma_deg))
                self._left_s = 1.0
            step = min(dt_s, self._left_s)
            dt_s -= step
            self._left_s -= step
            c0, s0 = self._c, self._s
            self.yaw_err_rad += self._rate[2] * step
            c1, s1 = math.cos(self.yaw_err_rad), math.sin(self.yaw_err_rad)
            self._c, self._s = c1, s1
            self.bias_n_m += self._rate[0] * step + (c0 - c1) * rn - (s0 - s1) * re
            self.bias_e_m += self._rate[1] * step + (s0 - s1) * rn + (c0 - c1) * re

    def position(self, n_m: float, e_m: float) -> tuple[float, float]:
        """Estimated local (north, east), m, for the truth position (n_m, e_m)."""
        rn, re = n_m - self._p0n, e_m - self._p0e
        c, s = self._c, self._s
        return (c * rn - s * re + self.bias_n_m, s * rn + c * re + self.bias_e_m)

    def velocity(self, vn_m_s: float, ve_m_s: float) -> tuple[float, float]:
        r"""Estimated local (v_north, v_east), m/s: the time derivative of :meth:`position`,
        :math:`R(e_\psi) v + \dot b` (the drift rate's rotation share is left out: it is below 1 mm/s)."""
        c, s = self._c, self._s
        return (c * vn_m_s - s * ve_m_s + self._rate[0], s * vn_m_s + c * ve_m_s + self._rate[1])

    @property
    def yaw_rate_err_rad_s(self) -> float:
        """Drift rate of the yaw estimate now, rad/s."""
        return self._rate[2]

    def truth_position(self, n_hat_m: float, e_hat_m: float) -> tuple[float, float]:
        """Inverse of :meth:`position`: where a local estimate really is, world NED, m."""
        dn, de = n_hat_m - self.bias_n_m, e_hat_m - self.bias_e_m
        c, s = self._c, self._s
        return (c * dn + s * de + self._p0n, -s * dn + c * de + self._p0e)


@dataclass(frozen=True)
class RangerSpec:
    """One laser ranger: DISTANCE_SENSOR id, MAV_SENSOR_ORIENTATION and beam direction in body FRD."""

    name: str
    sensor_id: int
    orientation: int
    dir_frd: tuple[float, float, float]


RANGERS: tuple[RangerSpec, ...] = (
    RangerSpec("forward", 0, 0, (1.0, 0.0, 0.0)),
    RangerSpec("back", 1, 4, (-1.0, 0.0, 0.0)),
    RangerSpec("left", 2, 6, (0.0, -1.0, 0.0)),
    RangerSpec("right", 3, 2, (0.0, 1.0, 0.0)),
    RangerSpec("up", 4, 24, (0.0, 0.0, -1.0)),
    RangerSpec("down", 5, 25, (0.0, 0.0, 1.0)),
)


class RangerArray:
    """Six rangers per UAV, cast against the known map and the other UAVs (spheres).

    Each horizontal ranger reads the nearest return over its fan (:class:`~companion.world.BeamFan`: the
    VL53L1X's 27 deg, finely sampled by default); the up and down rangers are single rays.

    Parameters
    ----------
    known_map
        Object with ``raycast_batch(origins_m (N, 3), dirs (N, 3), max_range_m) -> (N,)`` in world ENU.
    ranger_max_m : float
        Beyond this a ranger reads exactly ``ranger_max_m``.
    ranger_noise_m : float
        Gaussian range noise (the down ranger is exact, as the paper assumes).
    min_range_m : float
        Readings are clipped below at this distance.
    uav_radius_m : float
        Radius of the sphere that stands for another UAV's frame.
    fan : BeamFan
        The rangers' field of view (``BeamFan(0.0, 1)``: single rays).
    """

    def __init__(
        self,
        known_map: object,
        ranger_max_m: float = 4.0,
        ranger_noise_m: float = 0.01,
        min_range_m: float = 0.02,
        uav_radius_m: float = 0.15,
        fan: BeamFan = TRUTH_FAN,
    ) -> None:
        self.known_map = known_map
        self.ranger_max_m = ranger_max_m
        self.ranger_noise_m = ranger_noise_m
        self.min_range_m = min_range_m
        self.uav_radius_m = uav_radius_m
        self.fan = fan
        self._dirs_frd = np.array([r.dir_frd for r in RANGERS])
        self._noisy = np.array([r.name != "down" for r in RANGERS])

    def read(
        self, pos_ned_m: np.ndarray, rot_frd_to_ned: np.ndarray, others_ned_m: np.ndarray,
        rng: np.random.Generator,
    ) -> np.ndarray:
        """One UAV's six range readings.

        Parameters
        ----------
        pos_ned_m : (3,) array
            Truth position of the sensor origin (the CG), world NED.
        rot_frd_to_ned : (3, 3) array
            Truth attitude, body FRD -> NED.
        others_ned_m : (K, 3) array
            Centres of the other UAVs, world NED (K may be 0).
        rng : numpy.random.Generator
            This UAV's ranger noise stream.

        Returns
        -------
        (6,) array
            Ranges in metres in the order of :data:`RANGERS`, in [min_range_m, ranger_max_m].
        """
        dirs_ned = self._dirs_frd @ rot_frd_to_ned.T  # (6, 3)
        origin_enu = np.array([pos_ned_m[1], pos_ned_m[0], -pos_ned_m[2]])
        dirs_enu = dirs_ned[:, [1, 0, 2]] * np.array([1.0, 1.0, -1.0])
        origins = np.repeat(origin_enu[None, :], 6, axis=0)
        ranges = np.array(self.fan.cast(self.known_map.raycast_batch, origins, dirs_enu, self.ranger_max_m),
                          dtype=float)
        if len(others_ned_m):
            subs_enu = self.fan.sub_rays(dirs_enu)  # (6, k, 3)
            subs_ned = subs_enu[..., [1, 0, 2]] * np.array([1.0, 1.0, -1.0])
            to_uavs = self._hit_uavs(np.asarray(pos_ned_m), subs_ned.reshape(-1, 3), others_ned_m)
            ranges = np.minimum(ranges, to_uavs.reshape(6, -1).min(axis=1))
        hit = ranges < self.ranger_max_m
        noise = rng.normal(0.0, self.ranger_noise_m, 6) * self._noisy
        ranges = np.where(hit, ranges + noise, self.ranger_max_m)
        return np.clip(ranges, self.min_range_m, self.ranger_max_m)

    def _hit_uavs(self, origin: np.ndarray, dirs: np.ndarray, others: np.ndarray) -> np.ndarray:
        r"""Ray-sphere distance to the nearest other UAV for unit rays ``dirs`` (M, 3), inf where a ray misses them
        all; shape (M,).

        For a ray :math:`o + t d` (unit d) and a sphere (c, r): with :math:`m = c - o`,
        :math:`t_{ca} = m\cdot d`, :math:`h^2 = |m|^2 - t_{ca}^2`; hit at
        :math:`t = t_{ca} - \sqrt{r^2 - h^2}` when :math:`h^2 \le r^2` and :math:`t > 0`.
        """
        m = np.asarray(others) - origin  # (K, 3)
        tca = dirs @ m.T  # (M, K)
        h2 = (m * m).sum(axis=1)[None, :] - tca * tca
        r2 = self.uav_radius_m**2
        t = tca - np.sqrt(np.maximum(r2 - h2, 0.0))
        t = np.where((h2 <= r2) & (t > 0.0), t, np.inf)
        return t.min(axis=1)
