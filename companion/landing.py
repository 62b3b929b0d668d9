"""The approach to a landing: over clear floor, then down to where the autopilot's own landing takes over.

The map gives spots clear of obstacles under the descent (:meth:`companion.world.KnownMap.landing_spots`); the
UAV moves through the estimate to the nearest one a straight level path reaches clear of the map, and chooses
again when a relocalisation puts the map in the way of that path. It lowers to :data:`LANDING_CHECK_ALTITUDE_M`
and checks with the down ranger that the floor, not furniture, is under it, probing rings of points around when it
is not (the estimate was off, or the map lacks the furniture). It then descends through the estimate to
:data:`LANDING_HANDOVER_ALTITUDE_M`, where the mission commands the autopilot's landing. Every move is a guarded
hold of the mission (:class:`Flight`).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import Protocol

import numpy as np

from companion.actions import Pose
from companion.sensing import DOWN, Telemetry
from companion.world import KnownMap, LevelClearance

__all__ = [
    "FLOOR_EDGE_MARGIN_M",
    "FLOOR_PROBE_POINTS",
    "FLOOR_PROBE_RINGS_M",
    "LANDING_CHECK_ALTITUDE_M",
    "LANDING_CHOICES",
    "LANDING_CLEARANCE_M",
    "LANDING_HANDOVER_ALTITUDE_M",
    "LANDING_LATTICE_M",
    "LANDING_SPOTS_TRIED",
    "Flight",
    "Landing",
    "path_clear",
    "reachable_spot",
]
#: Land only where nothing is closer than this plus twice the estimate's sigma to the descent column (UAV
#: half-size 0.25 m and some), m.
LANDING_CLEARANCE_M = 0.7
#: Probe rings (radius m) and points per ring searched for clear floor when the down ranger sees something.
FLOOR_PROBE_RINGS_M = (0.8, 1.6)
FLOOR_PROBE_POINTS = 8
#: Once a probe sees the floor, the UAV lands this much farther out: the edge it crossed is behind it, m.
FLOOR_EDGE_MARGIN_M = 0.35
#: The floor is checked (and probed for) at this altitude, above the tallest low furniture (1.1 m): the
#: autopilot's own descent holds its drifting odometry, so the shorter it is the less it drifts, m.
LANDING_CHECK_ALTITUDE_M = 1.3
#: From the floor check down to this altitude the descent is flown through the estimate too; the autopilot's
#: own landing takes over only for the last of it (its drifting descent from 1.3 m met a wall or a shelf in 2 of
#: 9 team missions), m.
LANDING_HANDOVER_ALTITUDE_M = 0.2
#: The spots tried for a straight path are the map's landing columns thinned to one per square of this side, m, the
#: nearest :data:`LANDING_SPOTS_TRIED` of them; when none is reachable the UAV lands where it is (the floor check
#: then probes around it).
LANDING_LATTICE_M = 0.25
LANDING_SPOTS_TRIED = 400
#: The spot is chosen at most this many times: again each time the path from the estimate to it meets the map (a
#: relocalisation; seen: a UAV 1.2 m off chose a spot across a partition from its true position, relocalised on the
#: way, and flew on to the spot, diagonally into the partition, where no beam saw it).
LANDING_CHOICES = 4
log = logging.getLogger(__name__)


def path_clear(horizontal: LevelClearance, pose: Pose, spot: Pose, sigma_m: float) -> bool:
    """Whether the level segment from ``pose`` to ``spot`` keeps half of :data:`LANDING_CLEARANCE_M` plus the
    estimate's largest position sigma ``sigma_m`` (m) from the map (at most the clearance's cap), or, from a start
    closer than that, comes no closer than the start less a voxel: a UAV beside a wall may move away from it or
    along it.

    ``horizontal`` is the map's horizontal clearance (the path is flown at the search's altitude).
    """
    a, b = (pose.x_m, pose.y_m, pose.z_m), (spot.x_m, spot.y_m, pose.z_m)
    radius_m = min(LANDING_CLEARANCE_M / 2.0 + sigma_m, horizontal.cap_m)
    start_m = float(horizontal.at(np.array([a]))[0])
    return horizontal.segment_min(a, b) >= min(radius_m, start_m - horizontal.map.voxel_m)


def reachable_spot(known_map: KnownMap, horizontal: LevelClearance, pose: Pose, sigma_m: float) -> Pose:
    """The nearest landing spot clear of obstacles under the descent (:meth:`KnownMap.landing_spots`, a margin of
    :data:`LANDING_CLEARANCE_M` plus twice the estimate's sigma ``sigma_m``, at most 1.5 m) that a straight level
    path from ``pose`` reaches (:func:`path_clear`), among the nearest :data:`LANDING_SPOTS_TRIED` on a
    :data:`LANDING_LATTICE_M` lattice; ``pose`` itself when its own column qualifies or no spot is reachable."""
    margin_m = min(LANDING_CLEARANCE_M + 2.0 * sigma_m, 1.5)
    spots = known_map.landing_spots(pose.x_m, pose.y_m, pose.z_m + 0.1, margin_m)
    if len(spots) == 0 or (spots[0, 0] == pose.x_m and spots[0, 1] == pose.y_m):
        return pose
    _, first = np.unique(np.floor(spots / LANDING_LATTICE_M), axis=0, return_index=True)
    for x, y in spots[np.sort(first)[:LANDING_SPOTS_TRIED]]:
        spot = Pose(float(x), float(y), pose.z_m, pose.yaw_rad)
        if path_clear(horizontal, pose, spot, sigma_m):
            return spot
    log.info("landing spot: none within reach of a straight path clear of the map: landing here")
    return pose


class Flight(Protocol):
    """What the landing needs of the mission (:class:`companion.mission.Mission`)."""

    def pose(self) -> Pose:
        """The pose flown on (the estimate, at the autopilot's altitude)."""
        ...

    def sigma_max_m(self) -> float:
        """The estimate's largest position standard deviation, m."""
        ...

    async def hold(self, done: Callable[[], bool], limit_s: float, at: Pose | None = None,
                   altitude_m: float | None = None) -> None:
        """Hover, or move to the world point ``at``, until ``done()`` or ``limit_s``; the reflex guards it."""
        ...

    def fault(self, kind: str, detail: str) -> str:
        """Log a fault; returns its text."""
        ...


class Landing:
    """The approach of one UAV.

    Parameters
    ----------
    flight : Flight
    telemetry : Telemetry
        The autopilot's altitude and the down ranger.
    known_map : KnownMap
    clearance : LevelClearance
        The map's clearance in 3-D, up to at least ``LANDING_CLEARANCE_M / 2`` (the probes for clear floor).
    horizontal : LevelClearance
        The map's horizontal clearance (the path to the landing spot, at the altitude of the search).
    """

    def __init__(self, flight: Flight, telemetry: Telemetry, known_map: KnownMap, clearance: LevelClearance,
                 horizontal: LevelClearance) -> None:
        self._flight = flight
        self._telemetry = telemetry
        self._known_map = known_map
        self._clearance = clearance
        self._horizontal = horizontal

    async def approach(self) -> None:
        """Move over clear floor and descend to :data:`LANDING_HANDOVER_ALTITUDE_M` over it."""
        spot = await self._to_clear_floor(await self._to_landing_spot())
        await self._lower_to(LANDING_HANDOVER_ALTITUDE_M, spot)

    async def _to_landing_spot(self) -> Pose:
        """Move to the spot :func:`reachable_spot` gives, choosing again (at most :data:`LANDING_CHOICES` times in
        all) when the path from the estimate to it meets the map on the way; returns the spot (where the UAV is
        when the last choice's path met the map too)."""
        for _ in range(LANDING_CHOICES):
            pose = self._flight.pose()
            spot = reachable_spot(self._known_map, self._horizontal, pose, self._flight.sigma_max_m())
            if math.hypot(spot.x_m - pose.x_m, spot.y_m - pose.y_m) < 0.05:
                return spot
            log.info("landing spot: moving %.2f m to (%.2f, %.2f) m, clear of obstacles",
                     math.hypot(spot.x_m - pose.x_m, spot.y_m - pose.y_m), spot.x_m, spot.y_m)
            await self._fly_to(spot, 20.0, until_blocked=True)
            if path_clear(self._horizontal, self._flight.pose(), spot, self._flight.sigma_max_m()):
                return spot
            log.info("landing spot: the map is in the way from the estimate now: choosing again")
        log.info("landing spot: chosen %d times, the map still in the way: landing here", LANDING_CHOICES)
        return self._flight.pose()

    async def _fly_to(self, point: Pose, limit_s: float, until_blocked: bool = False) -> None:
        """Hold ``point`` until the estimate is within 0.15 m of it, for ``limit_s``, or (``until_blocked``) until
        the path from the estimate to it meets the map (:func:`path_clear`)."""
        pose = self._flight.pose

        def done() -> bool:
            p = pose()
            return (math.hypot(p.x_m - point.x_m, p.y_m - point.y_m) < 0.15
                    or (until_blocked and not path_clear(self._horizontal, p, point, self._flight.sigma_max_m())))

        await self._flight.hold(done, limit_s, at=point)

    async def _to_clear_floor(self, spot: Pose) -> Pose:
        """Before landing, lower to :data:`LANDING_CHECK_ALTITUDE_M` over the spot and make sure the floor is under
        the UAV; if not (the estimate was off and the spot the
        map gave is over furniture, or the map lacks the furniture), try rings of points around, reachable in
        a straight line on the map, until the down ranger sees the floor, and land a little farther out (the
        edge crossed lies behind). Lands where it is, with a fault, when no point shows the floor. Returns the
        point to land at."""
        here = await self._lower_to(LANDING_CHECK_ALTITUDE_M, spot)  # first: the autopilot's descent drifts
        if self._telemetry.floor_below():
            return here
        log.info("landing: something %.2f m under the UAV, probing for clear floor",
                 self._telemetry.odom_alt_m() - float(self._telemetry.ranges[DOWN]))
        for radius_m in FLOOR_PROBE_RINGS_M:
            for k in range(FLOOR_PROBE_POINTS):
                a = here.yaw_rad + 2.0 * math.pi * k / FLOOR_PROBE_POINTS
                probe, beyond = (Pose(here.x_m + r * math.cos(a), here.y_m + r * math.sin(a), here.z_m, here.yaw_rad)
                                 for r in (radius_m, radius_m + FLOOR_EDGE_MARGIN_M))
                if not self._clearance.segment_free((here.x_m, here.y_m, here.z_m),
                                                    (beyond.x_m, beyond.y_m, beyond.z_m), LANDING_CLEARANCE_M / 2.0):
                    continue
                if await self._floor_at(probe) and await self._floor_at(beyond):
                    log.info("landing: clear floor at (%.2f, %.2f) m", beyond.x_m, beyond.y_m)
                    return beyond
        self._flight.fault("landing", "no clear floor found around the landing spot: landing where the UAV is")
        return self._flight.pose()

    async def _lower_to(self, altitude_m: float, over: Pose) -> Pose:
        """Descend to ``altitude_m`` (by the autopilot's altitude, 10 s at most) over the point ``over``, held
        through the estimate; returns the point held."""
        here = Pose(over.x_m, over.y_m, min(self._flight.pose().z_m, altitude_m), over.yaw_rad)
        await self._flight.hold(lambda: self._telemetry.odom_alt_m() < altitude_m + 0.1, 10.0, at=here)
        return here

    async def _floor_at(self, point: Pose) -> bool:
        """Fly to ``point`` (within 0.15 m by the estimate, 8 s at most), dwell for fresh ranger sets, and
        tell whether the floor is below (:meth:`Telemetry.floor_below`)."""
        await self._fly_to(point, 8.0)
        await self._flight.hold(lambda: False, 0.3, at=point)
        return self._telemetry.floor_below()
