"""Localisation: an EKF fusing the autopilot's drifting odometry with six rangers against the known map.

:class:`RangerEkf` implements the :class:`Localiser` protocol the mission loop uses; the ranger
geometry (DISTANCE_SENSOR ids and orientations, body directions) is data in
:mod:`companion.localisation.rangers`.
"""

from companion.localisation.ekf import (
    EkfConfig,
    Localiser,
    RangerEkf,
    RangerInnovation,
    RangerStatus,
    RangerUpdate,
    beam_dirs_enu,
    wrap_pi,
)
from companion.localisation.rangers import (
    RANGER_DIRS_FRD,
    RANGER_GEOMETRY,
    RANGER_INDEX_BY_ORIENTATION,
    RangerGeometry,
    ranger_index,
)

__all__ = [
    "RANGER_DIRS_FRD",
    "RANGER_GEOMETRY",
    "RANGER_INDEX_BY_ORIENTATION",
    "EkfConfig",
    "Localiser",
    "RangerEkf",
    "RangerGeometry",
    "RangerInnovation",
    "RangerStatus",
    "RangerUpdate",
    "beam_dirs_enu",
    "ranger_index",
    "wrap_pi",
]
