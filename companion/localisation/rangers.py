"""Geometry of the six single-beam laser rangers, as data.

The table matches what the autopilot reports in DISTANCE_SENSOR: one message per ranger with its
own ``id`` and its ``orientation`` (MAV_SENSOR_ORIENTATION: 0 forward, 4 back (yaw 180), 6 left
(yaw 270), 2 right (yaw 90), 24 up (pitch 90), 25 down (pitch 270)). The beam direction is a unit
vector in the body FRD frame (x forward, y right, z down). The companion keeps its own table (it
never imports the simulator); the order of :data:`RANGER_GEOMETRY` is the order of the ``(6,)``
range arrays handed to :meth:`companion.localisation.RangerEkf.update_rangers`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "RANGER_DIRS_FRD",
    "RANGER_GEOMETRY",
    "RANGER_INDEX_BY_ORIENTATION",
    "RangerGeometry",
    "ranger_index",
]


@dataclass(frozen=True)
class RangerGeometry:
    """One ranger: name, DISTANCE_SENSOR id, MAV_SENSOR_ORIENTATION and beam direction.

    Attributes
    ----------
    name : str
        'forward', 'back', 'left', 'right', 'up' or 'down'.
    sensor_id : int
        DISTANCE_SENSOR.id.
    orientation : int
        MAV_SENSOR_ORIENTATION value.
    dir_frd : tuple of float, shape (3,)
        Unit beam direction in body FRD.
    horizontal : bool
        True for the four beams in the body x-y plane (they observe x, y, yaw).
    """

    name: str
    sensor_id: int
    orientation: int
    dir_frd: tuple[float, float, float]
    horizontal: bool


RANGER_GEOMETRY: tuple[RangerGeometry, ...] = (
    RangerGeometry("forward", 0, 0, (1.0, 0.0, 0.0), True),
    RangerGeometry("back", 1, 4, (-1.0, 0.0, 0.0), True),
    RangerGeometry("left", 2, 6, (0.0, -1.0, 0.0), True),
    RangerGeometry("right", 3, 2, (0.0, 1.0, 0.0), True),
    RangerGeometry("up", 4, 24, (0.0, 0.0, -1.0), False),
    RangerGeometry("down", 5, 25, (0.0, 0.0, 1.0), False),
)

#: Beam directions, body FRD, shape (6, 3), in the order of :data:`RANGER_GEOMETRY`.
RANGER_DIRS_FRD: np.ndarray = np.array([g.dir_frd for g in RANGER_GEOMETRY], dtype=float)
RANGER_DIRS_FRD.setflags(write=False)

#: MAV_SENSOR_ORIENTATION -> index into the (6,) range array.
RANGER_INDEX_BY_ORIENTATION: dict[int, int] = {g.orientation: i for i, g in enumerate(RANGER_GEOMETRY)}


def ranger_index(name: str) -> int:
    """Index of the ranger called ``name`` in :data:`RANGER_GEOMETRY`."""
    for i, g in enumerate(RANGER_GEOMETRY):
        if g.name == name:
            return i
    raise KeyError(f"no ranger named {name!r}")
