"""Localisation: an EKF fusing the autopilot's drifting odometry with six rangers against the known map.

:class:`RangerEkf` (:mod:`~companion.localisation.ekf`) implements the :class:`Localiser` protocol the mission
loop uses (:mod:`~companion.localisation.types`); its scan-window relocaliser and lock-out recovery are
:mod:`~companion.localisation.relocaliser`; the ranger geometry (DISTANCE_SENSOR ids and orientations, body
directions, world beams) is :mod:`~companion.localisation.rangers`. How it works and what it measures:
docs/LOCALISATION.md.
"""

from companion.localisation.ekf import EkfConfig, RangerEkf
from companion.localisation.rangers import (
    HORIZONTAL_RANGERS,
    RANGER_DIRS_FRD,
    RANGER_GEOMETRY,
    RANGER_INDEX_BY_ORIENTATION,
    RangerGeometry,
    beam_dirs_enu,
    beams_on_peers,
    ranger_index,
)
from companion.localisation.relocaliser import Relocaliser, RelocaliserConfig
from companion.localisation.types import Localiser, RangerInnovation, RangerStatus, RangerUpdate

__all__ = [
    "HORIZONTAL_RANGERS",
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
    "Relocaliser",
    "RelocaliserConfig",
    "beam_dirs_enu",
    "beams_on_peers",
    "ranger_index",
]
