"""Geometry of the six single-beam laser rangers: the table, as data, and the beams in the world frame.

The table matches what the autopilot reports in DISTANCE_SENSOR: one message per ranger with its
own ``id`` and its ``orientation`` (MAV_SENSOR_ORIENTATION: 0 forward, 4 back (yaw 180), 6 left
(yaw 270), 2 right (yaw 90), 24 up (pitch 90), 25 down (pitch 270)). The beam direction is a unit
vector in the body FRD frame (x forward, y right, z down). The companion keeps its own table (it
never imports the simulator); the order of :data:`RANGER_GEOMETRY` is the order of the ``(6,)``
range arrays handed to :meth:`companion.localisation.RangerEkf.update_rangers`. :func:`beam_dirs_enu`
turns the body directions into world (ENU) beams for an attitude and a yaw.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "HORIZONTAL_RANGERS",
    "RANGER_DIRS_FRD",
    "RANGER_GEOMETRY",
    "RANGER_INDEX_BY_ORIENTATION",
    "RangerGeometry",
    "beam_dirs_enu",
    "beams_on_peers",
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

#: Indices of the four horizontal rangers in :data:`RANGER_GEOMETRY`, shape (4,).
HORIZONTAL_RANGERS: np.ndarray = np.flatnonzero([g.horizontal for g in RANGER_GEOMETRY])
HORIZONTAL_RANGERS.setflags(write=False)


def ranger_index(name: str) -> int:
    """Index of the ranger called ``name`` in :data:`RANGER_GEOMETRY`."""
    for i, g in enumerate(RANGER_GEOMETRY):
        if g.name == name:
            return i
    raise KeyError(f"no ranger named {name!r}")


def beam_dirs_enu(roll_rad: float, pitch_rad: float, yaw_enu_rad: np.ndarray | float) -> np.ndarray:
    r"""World (ENU) beam directions of the six rangers for one attitude and one or more yaws.

    The body FRD direction d is rotated by :math:`R_y(\theta) R_x(\phi)` (ZYX Euler, as PX4) into
    a yaw-free NED frame, then by the NED yaw :math:`\psi_{ned} = \pi/2 - \psi` and converted to
    ENU, which with :math:`c = \cos\psi, s = \sin\psi` (ENU yaw) reads::

        x_enu = c d1_x + s d1_y,   y_enu = s d1_x - c d1_y,   z_enu = -d1_z

    Parameters
    ----------
    roll_rad, pitch_rad : float
        Body attitude (ATTITUDE.roll, ATTITUDE.pitch), radians.
    yaw_enu_rad : float or array_like, shape (K,)
        World yaw(s), ENU, radians.

    Returns
    -------
    ndarray, shape (K, 6, 3)
        Unit directions, ENU, in the order of the ranger table.
    """
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    m = np.array([[cp, sp * sr, sp * cr], [0.0, cr, -sr], [-sp, cp * sr, cp * cr]])
    d1 = RANGER_DIRS_FRD @ m.T  # (6, 3), yaw-free NED
    yaw = np.atleast_1d(np.asarray(yaw_enu_rad, dtype=float))
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    out = np.empty((yaw.size, 6, 3))
    out[:, :, 0] = c * d1[None, :, 0] + s * d1[None, :, 1]
    out[:, :, 1] = s * d1[None, :, 0] - c * d1[None, :, 1]
    out[:, :, 2] = -d1[None, :, 2]
    return out


def beams_on_peers(ranges_m: np.ndarray, x_m: float, y_m: float, yaw_rad: float, altitude_m: float,
                   peers_m: np.ndarray, half_fov_rad: float, margin_m: float, band_m: float) -> np.ndarray:
    r"""Which horizontal rangers may be reading a peer rather than the map: shape (6,) bool (the up and down rangers
    never are).

    Ranger i (beam axis :math:`a_i`, world yaw) sees peer j (horizontal distance :math:`d_j`, bearing
    :math:`b_j`, altitude within ``band_m`` of the UAV's) when the peer lies in its field of view widened by the
    position uncertainty, and the reading is no farther than the peer::

        |wrap(b_j - a_i)| <= half_fov + atan2(margin, d_j)   and   r_i <= d_j + margin

    The map has no peers in it: a localiser that scores such a reading against the map takes the peer for a wall
    (seen: on the ground before take-off, two peers 2.8 and 3.9 m away in the left and right fans; the particles
    settled 0.85 m off with sigma 0.02 m, and the UAV flew 4-7 m off its estimate until it met a bookshelf).

    Parameters
    ----------
    ranges_m : array_like, shape (6,)
        The readings, in the order of :data:`RANGER_GEOMETRY`, m.
    x_m, y_m, yaw_rad, altitude_m : float
        The UAV's estimated pose (world ENU) and altitude, m / rad.
    peers_m : array_like, shape (K, 3)
        The peers' shared positions (x, y, altitude), m (K may be 0).
    half_fov_rad : float
        Half the rangers' field of view, rad.
    margin_m : float
        How far off the peers' and the UAV's positions may be, m.
    band_m : float
        A peer this close in altitude stands in the horizontal beams, m.
    """
    out = np.zeros(6, dtype=bool)
    peers = np.asarray(peers_m, dtype=float).reshape(-1, 3)
    if peers.shape[0] == 0:
        return out
    r = np.asarray(ranges_m, dtype=float).reshape(6)
    dx, dy = peers[:, 0] - x_m, peers[:, 1] - y_m
    d = np.hypot(dx, dy)
    level = np.abs(peers[:, 2] - altitude_m) <= band_m
    bearing = np.arctan2(dy, dx)
    dirs = beam_dirs_enu(0.0, 0.0, yaw_rad)[0]
    for i in HORIZONTAL_RANGERS:
        axis = math.atan2(dirs[i, 1], dirs[i, 0])
        off = np.abs((bearing - axis + math.pi) % (2.0 * math.pi) - math.pi)
        inside = level & (off <= half_fov_rad + np.arctan2(margin_m, np.maximum(d, 1e-9)))
        out[i] = bool(np.any(inside & (r[i] <= d + margin_m)))
    return out
