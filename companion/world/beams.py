r"""A ranger's field of view: a fan of sub-rays, the reading being the nearest return over them.

The paper's rangers are a multi-ranger deck of VL53L1X time-of-flight sensors: each sees a cone of
27 deg (full angle) and reports the nearest target in it, up to 4 m. A single ray along the axis misses
what stands beside it (a pillar's edge, a door's jamb) until the UAV is almost on it; the fan is the
cone's horizontal cross-section, where those obstacles are. The simulator's rangers and the
companion's measurement models (particles, EKF, relocaliser) cast the same fan, so the prediction
matches the reading.

A beam d (unit, world frame) becomes ``rays`` sub-rays turned about the world vertical by the offsets

.. math::  \alpha_k = \frac{\mathrm{fov}}{2} \left( \frac{2k}{n - 1} - 1 \right),
           \qquad k = 0 \ldots n - 1,\qquad d_k = R_z(\alpha_k)\, d

and the reading is :math:`r = \min_k \mathrm{raycast}(o, d_k)`. A flat wall at incidence
:math:`\theta` from its normal then reads :math:`d / \cos(\theta - \alpha^*)` with :math:`\alpha^*`
the offset nearest :math:`\theta`: 17 % shorter than the axis at 45 deg. Only near-horizontal beams
fan out (a horizontal component of at least :data:`FAN_MIN_HORIZONTAL`): the up and down rangers stay
single rays (the down ranger is the paper's exact altitude), and at the search altitude (1-2.5 m) the
cone's vertical extent meets the floor beyond the 4 m range (at 13.5 deg below, from 1 m: 4.2 m).
``fov_deg = 0`` or ``rays = 1`` is the single ray.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = ["FAN_MIN_HORIZONTAL", "MODEL_FAN", "VL53L1X_FOV_DEG", "BeamFan", "Raycast"]

#: The VL53L1X's field of view (full angle), deg.
VL53L1X_FOV_DEG = 27.0
#: A beam fans out when the norm of its horizontal component is at least this (45 deg from the vertical).
FAN_MIN_HORIZONTAL = math.sqrt(0.5)

#: ``raycast_batch(origins_m (N, 3), directions (N, 3), max_range_m) -> (N,)``, as :meth:`KnownMap.raycast_batch`.
Raycast = Callable[[np.ndarray, np.ndarray, float], np.ndarray]


@dataclass(frozen=True)
class BeamFan:
    """The fan of one ranger model.

    Attributes
    ----------
    fov_deg : float
        Full angle of the field of view, deg (0: a single ray).
    rays : int
        Sub-rays across it, odd so that one lies on the axis (1: a single ray).
    """

    fov_deg: float = VL53L1X_FOV_DEG
    rays: int = 3

    def __post_init__(self) -> None:
        if not (0.0 <= self.fov_deg < 180.0):
            raise ValueError(f"fov_deg must be in [0, 180), got {self.fov_deg}")
        if self.rays < 1 or self.rays % 2 == 0:
            raise ValueError(f"rays must be odd and >= 1 (one on the axis), got {self.rays}")

    @property
    def single(self) -> bool:
        """True when the fan is the beam's axis alone."""
        return self.rays == 1 or self.fov_deg == 0.0

    def offsets_rad(self) -> np.ndarray:
        """The sub-rays' turns about the vertical, shape (rays,), radians (0 on the axis)."""
        if self.single:
            return np.zeros(1)
        return np.radians(np.linspace(-self.fov_deg / 2.0, self.fov_deg / 2.0, self.rays))

    def fans_out(self, directions: np.ndarray) -> np.ndarray:
        """Which beams fan out: shape (N,) bool for directions (N, 3) of any non-zero length."""
        d = np.asarray(directions, dtype=float).reshape(-1, 3)
        horizontal = np.hypot(d[:, 0], d[:, 1])
        return horizontal >= FAN_MIN_HORIZONTAL * np.linalg.norm(d, axis=1)

    def sub_rays(self, directions: np.ndarray) -> np.ndarray:
        r"""Every beam's sub-rays, :math:`d_k = R_z(\alpha_k) d`: shape (N, rays, 3) for directions (N, 3).

        Beams that do not fan out (:meth:`fans_out`) repeat their axis.
        """
        d = np.asarray(directions, dtype=float).reshape(-1, 3)
        a = self.offsets_rad()
        c, s = np.cos(a)[None, :], np.sin(a)[None, :]
        out = np.empty((d.shape[0], a.size, 3))
        out[:, :, 0] = c * d[:, None, 0] - s * d[:, None, 1]
        out[:, :, 1] = s * d[:, None, 0] + c * d[:, None, 1]
        out[:, :, 2] = d[:, None, 2]
        axial = ~self.fans_out(d)
        out[axial] = d[axial, None, :]
        return out

    def cast(self, raycast: Raycast, origins_m: np.ndarray, directions: np.ndarray, max_range_m: float) -> np.ndarray:
        """The nearest return over each beam's fan, in one ``raycast`` batch.

        Parameters
        ----------
        raycast : callable
            :data:`Raycast` of the map.
        origins_m, directions : array_like, shape (N, 3)
            Beam origins (metres) and axes (any non-zero length), world ENU.
        max_range_m : float
            Maximum range, metres.

        Returns
        -------
        ndarray, shape (N,)
            Ranges, metres, as ``raycast`` would return for the single rays when :attr:`single`.
        """
        o = np.asarray(origins_m, dtype=float).reshape(-1, 3)
        d = np.asarray(directions, dtype=float).reshape(-1, 3)
        if self.single:
            return raycast(o, d, max_range_m)
        wide = self.fans_out(d)
        n_wide = int(wide.sum())
        if n_wide == 0:
            return raycast(o, d, max_range_m)
        k = self.rays
        subs = self.sub_rays(d[wide]).reshape(-1, 3)
        origins = np.concatenate([np.repeat(o[wide], k, axis=0), o[~wide]])
        rays = raycast(origins, np.concatenate([subs, d[~wide]]), max_range_m)
        out = np.empty(o.shape[0])
        out[wide] = rays[: n_wide * k].reshape(n_wide, k).min(axis=1)
        out[~wide] = rays[n_wide * k:]
        return out

    def bind(self, raycast: Raycast) -> Raycast:
        """``raycast`` with this fan: a :data:`Raycast` whose every beam reads its fan's nearest return."""
        if self.single:
            return raycast

        def fan_raycast(origins_m: np.ndarray, directions: np.ndarray, max_range_m: float) -> np.ndarray:
            return self.cast(raycast, origins_m, directions, max_range_m)

        return fan_raycast


#: The companion's range model (``localisation.ranger_fov_deg``, ``ranger_fan_rays``): 27 deg in 3 sub-rays, the axis
#: and the edges. A flat wall reads within 0.7 % of the cone's nearest return (at worst, its normal 6.75 deg off the
#: axis), well inside the update's 0.03 m at the ranges that matter.
MODEL_FAN = BeamFan()
