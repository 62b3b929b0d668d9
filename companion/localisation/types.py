"""The localiser's contract with the mission loop: the :class:`Localiser` protocol and what an update reports.

:class:`~companion.localisation.RangerEkf` implements the protocol; the mission loop and the flight log see only
these types (world frame ENU, metres, radians).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Protocol, runtime_checkable

import numpy as np

__all__ = ["Localiser", "RangerInnovation", "RangerStatus", "RangerUpdate"]

RangerStatus = Literal[
    "used", "gated", "edge", "grazing", "max_no_info", "max_soft", "unmodelled", "altitude", "not_used"
]


@dataclass(frozen=True, slots=True)
class RangerInnovation:
    """One ranger reading in one update, for the flight log.

    Attributes
    ----------
    name : str
        Ranger name (see :data:`~companion.localisation.rangers.RANGER_GEOMETRY`).
    measured_m, predicted_m : float
        Reading and map prediction at the prior estimate, m.
    innovation_m : float
        measured - predicted (for ``max_soft``: max_range - predicted), m.
    s_m2 : float
        Innovation variance H P H^T + R, m^2 (nan where no Jacobian was formed).
    mahalanobis2 : float
        innovation^2 / S (nan where not formed).
    status : RangerStatus
        What the filter did with the reading (the rules in :mod:`companion.localisation.ekf`).
    """

    name: str
    measured_m: float
    predicted_m: float
    innovation_m: float
    s_m2: float
    mahalanobis2: float
    status: RangerStatus

    @property
    def gated(self) -> bool:
        """True when the Mahalanobis gate rejected the reading."""
        return self.status == "gated"

    @property
    def used(self) -> bool:
        """True when the reading changed the x, y, yaw estimate."""
        return self.status in ("used", "max_soft")


@dataclass(frozen=True, slots=True)
class RangerUpdate:
    """The outcome of one :meth:`~companion.localisation.RangerEkf.update_rangers` call, for the flight log.

    Attributes
    ----------
    t_s : float
        Time of the readings, s.
    innovations : tuple of RangerInnovation, length 6
        In the order of the ranger table.
    state : ndarray, shape (3,)
        Posterior (x_m, y_m, yaw_rad), ENU.
    z_m : float
        Altitude after the update, m.
    covariance : ndarray, shape (3, 3)
        Posterior covariance of (x, y, yaw), m^2 / m rad / rad^2.
    relocalised : bool
        True when the scan-window relocaliser replaced the estimate in this update.
    """

    t_s: float
    innovations: tuple[RangerInnovation, ...]
    state: np.ndarray
    z_m: float
    covariance: np.ndarray
    relocalised: bool = False

    @property
    def pose(self) -> tuple[float, float, float, float]:
        """Posterior (x_m, y_m, z_m, yaw_rad), world ENU."""
        return float(self.state[0]), float(self.state[1]), self.z_m, float(self.state[2])


@runtime_checkable
class Localiser(Protocol):
    """What the mission loop needs from a localiser (world frame ENU, metres, radians)."""

    def predict_odometry(self, t_s: float, odom_n_m: float, odom_e_m: float, odom_yaw_rad: float,
                         in_air: bool, odom_d_m: float | None = None) -> None:
        """Feed one odometry sample (LOCAL_POSITION_NED x, y[, z] and ATTITUDE yaw, local NED)."""
        ...

    def update_rangers(self, t_s: float, ranges_m: np.ndarray, roll_rad: float, pitch_rad: float) -> RangerUpdate:
        """Fuse the six ranger readings (shape (6,), order of the ranger table) taken at ``t_s``."""
        ...

    @property
    def pose(self) -> tuple[float, float, float, float]:
        """(x_m, y_m, z_m, yaw_rad) in the world frame."""
        ...

    @property
    def covariance(self) -> np.ndarray:
        """Covariance of (x, y, yaw), shape (3, 3)."""
        ...

    @property
    def drift_rate(self) -> np.ndarray:
        """The odometry's estimated drift rate (b_x m/s, b_y m/s, b_yaw rad/s), world ENU, shape (3,): the odometry
        reads this much more than the motion."""
        ...

