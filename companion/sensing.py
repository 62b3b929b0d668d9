"""What the mission senses: the autopilot's telemetry, fused into the localiser, and the downward camera's view.

:class:`Telemetry`: every step the link's queued samples (:meth:`companion.link.MavsdkLink.drain`) are fed to the
localiser in time order: each odometry sample predicts, each complete ranger set (the six DISTANCE_SENSOR
orientations of one instant) updates, both at the attitude of their instant. The latest odometry, attitude and
ranger set are kept for the reflex, the reference and the landing; the *odometry pose* is the autopilot's local
NED pose written as ENU, the frame every reference is flown in (:mod:`companion.reference`).

:class:`Lookout`: each camera frame marks the searchable cells of its footprint explored and is searched for the
target's tag, placed on the floor through the estimate; a tag placed off the free floor betrays a lost
estimate and is not reported.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterable
from typing import NamedTuple

import numpy as np

from companion.actions import Pose
from companion.flightlog import FlightLog
from companion.frames import yaw_ned_to_enu
from companion.link import AttitudeSample, OdometrySample, RangerSample
from companion.localisation import RANGER_INDEX_BY_ORIENTATION, Localiser, beams_on_peers, ranger_index
from companion.planner.avoidance import ClosingSpeeds
from companion.vision import Frame, TagDetector, footprint_cells, tag_world_position
from companion.vision import Pose as CameraPose
from companion.world import ExplorationGrid, Hall, KnownMap

__all__ = [
    "DOWN",
    "FLOOR_TOLERANCE_M",
    "PEER_BEAM_BAND_M",
    "PEER_BEAM_MARGIN_M",
    "PEER_BEAM_MARGIN_MAX_M",
    "Lookout",
    "Sighting",
    "Telemetry",
]
#: The floor is under the UAV when the down ranger reads at least the autopilot's altitude less this, m.
FLOOR_TOLERANCE_M = 0.15
#: Index of the down ranger in a ranger set.
DOWN = ranger_index("down")
#: A ranger within this (plus twice the estimate's largest sigma, at most PEER_BEAM_MARGIN_MAX_M) of a peer's shared
#: position may be reading the peer, m: the localiser does not use it (:func:`beams_on_peers`).
PEER_BEAM_MARGIN_M = 0.3
PEER_BEAM_MARGIN_MAX_M = 1.0
#: A peer this close in altitude stands in the horizontal beams (its frame's radius and the altitudes' error), m.
PEER_BEAM_BAND_M = 0.3
log = logging.getLogger(__name__)


class Telemetry:
    """The latest odometry, attitude and ranger set, and the localiser they feed.

    Parameters
    ----------
    localiser : Localiser
    ranger_max_m : float
        The rangers' maximum range (the closing speeds ignore max-range readings), m.
    half_fov_rad : float
        Half the rangers' field of view, rad.
    peers : callable, optional
        ``peers() -> (K, 3)``: the peers' latest shared positions (x, y, altitude), m. A ranger that may be reading
        a peer is not fed to the localiser (the map has no peers in it); the reflex reads it.

    Attributes
    ----------
    odometry : OdometrySample or None
        The latest odometry sample (None before the first).
    attitude : tuple of float
        Roll, pitch and the odometry's NED yaw of the latest attitude sample, rad.
    ranges : numpy.ndarray, shape (6,)
        The latest complete ranger set (forward, back, left, right, up, down), m (nan before the first).
    closing : ClosingSpeeds
        The speed towards what each ranger sees (the reflex).
    """

    def __init__(self, localiser: Localiser, ranger_max_m: float, half_fov_rad: float = 0.0,
                 peers: Callable[[], np.ndarray] | None = None) -> None:
        self.localiser = localiser
        self._half_fov_rad = half_fov_rad
        self._peers = peers
        self.odometry: OdometrySample | None = None
        self.attitude = (0.0, 0.0, 0.0)
        self.ranges = np.full(6, np.nan)
        self.closing = ClosingSpeeds(ranger_max_m)
        self._pending_rangers: dict[float, dict[int, float]] = {}

    def ingest(self, drained: tuple[list[OdometrySample], list[AttitudeSample], list[RangerSample], list[str]],
               flog: FlightLog, on_sample: Callable[[float], None]) -> None:
        """Feed a link's drained samples to the localiser in time order; log pose, rangers and the localiser state.

        ``on_sample(t_s)`` is called with each fused sample's time, in order, before it is fused (the mission
        clock follows it in lockstep).
        """
        odometry, attitude, rangers, texts = drained
        for text in texts:
            log.info("autopilot: %s", text)
        att = iter(attitude)
        next_att = next(att, None)
        ranger_sets = self._group_rangers(rangers)
        events: list[tuple[float, int, object]] = [(o.t_s, 0, o) for o in odometry]
        events += [(t, 1, r) for t, r in ranger_sets]
        ekf = self.localiser
        for t, kind, item in sorted(events, key=lambda e: (e[0], e[1])):
            while next_att is not None and next_att.t_s <= t:
                self.attitude = (next_att.roll_rad, next_att.pitch_rad, next_att.yaw_ned_rad)
                next_att = next(att, None)
            on_sample(t)
            if kind == 0:
                o = item
                self.odometry = o
                in_air = self.odom_alt_m() > 0.05  # from the sample itself: heartbeats (armed) run on wall time
                ekf.predict_odometry(o.t_s, o.n_m, o.e_m, self.attitude[2], in_air, odom_d_m=o.d_m)
            else:
                self.closing.update(t, item)
                self.ranges = item
                upd = ekf.update_rangers(t, self._off_peers(item), self.attitude[0], self.attitude[1])
                x, y, z, yaw = ekf.pose
                flog.rangers(t, item)
                flog.pose(t, x, y, z, yaw, ekf.covariance)
                flog.ekf(t, {"x_m": x, "y_m": y, "z_m": z, "yaw_rad": yaw,
                             "covariance": ekf.covariance.tolist(),
                             "innovations": [_innovation(i) for i in getattr(upd, "innovations", ())]})
                if self.odometry is not None:
                    o = self.odometry
                    flog.autopilot(t, {"odom_t_s": o.t_s, "n_m": o.n_m, "e_m": o.e_m, "d_m": o.d_m,
                                       "vn_m_s": o.vn_m_s, "ve_m_s": o.ve_m_s, "vd_m_s": o.vd_m_s,
                                       "yaw_ned_rad": self.attitude[2]})
        while next_att is not None:
            self.attitude = (next_att.roll_rad, next_att.pitch_rad, next_att.yaw_ned_rad)
            next_att = next(att, None)

    def sigma_max_m(self) -> float:
        """The localiser's largest position standard deviation (its x, y covariance's largest eigenvalue), m."""
        return math.sqrt(max(float(np.linalg.eigvalsh(self.localiser.covariance[:2, :2])[-1]), 0.0))

    def _off_peers(self, ranges_m: np.ndarray) -> np.ndarray:
        """The readings for the localiser: a horizontal ranger that may be reading a peer (:func:`beams_on_peers`,
        the peers' shared positions ``PEER_BEAM_MARGIN_M`` plus twice the estimate's largest sigma off) is nan, not
        used; the reflex keeps every raw reading."""
        peers = self._peers() if self._peers is not None else None
        if peers is None or len(peers) == 0:
            return ranges_m
        x, y, z, yaw = self.localiser.pose
        sigma_m = self.sigma_max_m()
        on_peer = beams_on_peers(ranges_m, x, y, yaw, z, peers, self._half_fov_rad,
                                 PEER_BEAM_MARGIN_M + min(2.0 * sigma_m, PEER_BEAM_MARGIN_MAX_M), PEER_BEAM_BAND_M)
        return np.where(on_peer, np.nan, ranges_m)

    def _group_rangers(self, samples: list[RangerSample]) -> list[tuple[float, np.ndarray]]:
        """DISTANCE_SENSOR messages -> complete six-ranger sets (forward, back, left, right, up, down)."""
        for s in samples:
            idx = RANGER_INDEX_BY_ORIENTATION.get(s.orientation)
            if idx is not None:
                self._pending_rangers.setdefault(round(s.t_s, 3), {})[idx] = s.distance_m
        out = []
        for t in sorted(self._pending_rangers):
            readings = self._pending_rangers[t]
            if len(readings) == 6:
                out.append((t, np.array([readings[i] for i in range(6)])))
                del self._pending_rangers[t]
        for t in [t for t in self._pending_rangers if out and t < out[-1][0]]:
            del self._pending_rangers[t]  # a set that never completed (a lost message)
        return out

    def odom_alt_m(self) -> float:
        """The autopilot's altitude above the take-off floor (its downward laser: it does not drift), m."""
        return -self.odometry.d_m if self.odometry is not None else 0.0

    def odom_pose(self) -> Pose:
        """The autopilot's odometry pose written as ENU (x east, y north, z altitude, the ENU yaw of its heading):
        the frame every reference is flown in (:mod:`companion.reference`)."""
        o = self.odometry
        if o is None:
            return Pose(0.0, 0.0, 0.0, 0.0)
        return Pose(o.e_m, o.n_m, -o.d_m, yaw_ned_to_enu(self.attitude[2]))

    def odom_velocity_m_s(self) -> tuple[float, float, float]:
        """The odometry's velocity as ENU (east, north, up), m/s (0 before the first sample)."""
        o = self.odometry
        return (o.ve_m_s, o.vn_m_s, -o.vd_m_s) if o is not None else (0.0, 0.0, 0.0)

    def floor_below(self) -> bool:
        """The down ranger sees the floor, not furniture: it reads at least the autopilot's altitude above the
        take-off floor (less :data:`FLOOR_TOLERANCE_M`; a tilt only lengthens the reading). An autopilot whose
        height follows the terrain under it makes this always true, so the landing is then as without it."""
        down_m = self.ranges[DOWN]
        return not math.isfinite(down_m) or down_m >= self.odom_alt_m() - FLOOR_TOLERANCE_M


class Sighting(NamedTuple):
    """The target's tag seen: its id and where it lies on the floor (world ENU), m."""

    tag_id: int
    xy_m: tuple[float, float]


class Lookout:
    """The downward camera's view: the cells it has seen, and the target's tag.

    Parameters
    ----------
    grid : ExplorationGrid
    known_map : KnownMap
    hall : Hall
        The scenario's hall (the grid's origin in the flight log).
    tag_ids : iterable of int
        The target tags.
    fault : callable(kind, detail)
        Reports a tag placed off the free floor.

    Attributes
    ----------
    explored : set of int
        The cells the camera has seen.
    latest_cell : int or None
        The highest of the cells the latest frame saw first (None before any).
    """

    def __init__(self, grid: ExplorationGrid, known_map: KnownMap, hall: Hall, tag_ids: Iterable[int],
                 fault: Callable[[str, str], object]) -> None:
        self._grid, self._known_map, self._hall = grid, known_map, hall
        self._detector = TagDetector(tag_ids)
        self._fault = fault
        self.explored: set[int] = set()
        self.latest_cell: int | None = None

    def look(self, frame: Frame, pose: tuple[float, float, float, float], attitude: tuple[float, float, float],
             covariance: np.ndarray, flog: FlightLog, t_s: float) -> Sighting | None:
        """Mark the cells ``frame`` really saw and look for the target's tag in it, the camera at the estimate
        ``pose`` (x, y, z over the floor, yaw) of ``covariance`` (x, y, yaw) and the ``attitude``'s roll and pitch;
        the first tag placed on the free floor, or None."""
        grid = self._grid
        x, y, z, yaw = pose
        cam_pose = CameraPose(x, y, z, attitude[0], attitude[1], yaw)
        cells = footprint_cells(cam_pose, frame.intrinsics, grid, self._known_map)
        new = set(int(c) for c in cells) - self.explored
        self.explored |= new
        if new:
            self.latest_cell = max(new)
            flog.explored(t_s, (grid.n_rows, grid.n_cols), grid.cell_size_m, (self._hall.x_min_m, self._hall.y_min_m),
                          sorted(self.explored))
        flog.camera_jpeg(t_s, frame.image)
        for det in self._detector.detect(frame.image):
            fix = tag_world_position(det, cam_pose, frame.intrinsics, covariance)
            if fix is None:
                continue
            tx, ty = float(fix.xy_m[0]), float(fix.xy_m[1])
            if not self._on_free_floor(tx, ty):  # a tag under a wall or a box, or outside: a lost estimate
                self._fault("detection", f"tag {det.tag_id} placed at ({tx:.2f}, {ty:.2f}) m, off the free "
                            "floor: the pose estimate is off, not reported")
                continue
            flog.detection(t_s, det.tag_id, tx, ty, fix.cov_xy_m2)
            return Sighting(det.tag_id, (tx, ty))
        return None

    def _on_free_floor(self, x_m: float, y_m: float) -> bool:
        """Whether the floor point is in the hall and not under a wall, a pillar or a box."""
        if self._grid.cell_id(x_m, y_m) < 0:
            return False
        return not bool(self._known_map.is_occupied(np.array([[x_m, y_m, 0.5 * self._known_map.voxel_m]]))[0])


def _innovation(i: object) -> dict[str, object]:
    keys = ("measured_m", "predicted_m", "innovation_m", "s_m2", "status")
    return {k: (getattr(i, k) if not isinstance(getattr(i, k, None), float) or math.isfinite(getattr(i, k))
                else None) for k in keys if hasattr(i, k)}
