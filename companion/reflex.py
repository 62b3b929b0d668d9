"""The avoidance reflex: the avoidance action the raw rangers, then the peers' shared positions, call for.

It never reads the estimate for the rangers, and the mission checks it at ``setpoint_hz`` in every phase from
take-off to touchdown; an avoidance takes priority over the planner (docs/DESIGN.md, Actions).

Rangers: the closing speed along each beam is the larger of the range rate and the known motion's speed towards it:
the velocity the autopilot commands (the reference's rate plus its position gain times the reference's lead) and
the autopilot's odometry velocity (a range rate misses a fast approach it takes for a beam's jump, or a turn's sweep
for no approach); :func:`~companion.planner.avoidance.avoidance_action` says which avoidance that calls for. The
down ranger fires only on something above the floor (:data:`~companion.sensing.FLOOR_TOLERANCE_M`):
the floor is meant to be near at take-off and landing, furniture under a descent is not.

Peers: two UAVs closer than ``mesh.peer_safety_m`` resolve it by one rule both apply
(:func:`~companion.planner.avoidance.peer_avoidance_action`): they part vertically, the higher one up and the
lower one down (at one altitude the higher index up); a parting held by the band's edge or a third peer's
altitude becomes a move apart on the body axis away from the peer, and a move that would meet the map a hover.
The policy's climb or descent onto a peer's altitude becomes the same move apart (:meth:`Reflex.make_room`): the
UAV makes room for it instead of waiting.
A shared position is up to a t_f old: each live peer's zone and altitude band grow by how far it may have flown since
(its age times v_x and v_z), for the parting and for the policy's climbs and descents; the zone also grows with the
UAV's own estimate's uncertainty (twice its sigma). A lost peer is avoided at its last position (its autopilot's
failsafe holds it there, then lands), horizontally.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from companion.actions import Action, ActionSpeeds, Pose, apply_action, braked_end_m
from companion.config import CompanionConfig
from companion.mesh_link import PeerInfo
from companion.planner.avoidance import (
    AVOIDANCE_ACTIONS,
    avoidance_action,
    peer_avoidance_action,
    vertical_move_meets_peer,
)
from companion.sensing import DOWN, FLOOR_TOLERANCE_M, Telemetry
from companion.world import LevelClearance

__all__ = ["PEER_AGE_MAX_S", "PEER_MOVE_MAX_M", "PEER_MOVE_RADIUS_M", "PEER_SIGMAS", "PEER_SIGMA_GROWTH_MAX_M",
           "PUSH_MAX_M_S", "Avoidance", "Reflex", "push_m_s",
           "shared_positions"]
#: A peer's avoidance move is flown only when its straight path, with the braking after it, keeps this clearance
#: from the map plus twice the estimate's largest position sigma (at most PEER_MOVE_MAX_M); otherwise the UAV
#: hovers and leaves the way out to the peer, which avoids it too (seen: two Forward away from a peer under a door's
#: lintel, at 1.2 m/s when the ranger reflex fired), m.
PEER_MOVE_RADIUS_M = 0.2
PEER_MOVE_MAX_M = 0.6
#: A ranger reflex backs off faster by at most this (the paper's v_y): a false closing speed must not become a dash,
#: m/s.
PUSH_MAX_M_S = 0.4
#: A peer's zone grows by this many of the UAV's own estimate's largest position sigma, by at most
#: PEER_SIGMA_GROWTH_MAX_M (m): two UAVs whose estimates are uncertain part vertically before their estimates meet.
PEER_SIGMAS = 2.0
PEER_SIGMA_GROWTH_MAX_M = 1.5
#: A peer's shared position counts as at most this old when its zone and band grow by how far it may have flown since
#: (a lost peer's failsafe holds, then lands it), s.
PEER_AGE_MAX_S = 2.0


class Avoidance(NamedTuple):
    """An avoidance action the reflex calls for, why, whether a peer (not a ranger) called for it, and the speed at
    which the ranger that fired saw its obstacle close (m/s; 0 for a peer)."""

    action: Action
    reason: str
    from_peer: bool
    closing_m_s: float = 0.0


class Reflex:
    """The reflex of one UAV.

    Parameters
    ----------
    cfg : CompanionConfig
        ``[mission]`` (safety zone, latency, braking, altitude band), ``[mesh]`` (peer safety) and ``uav.index``.
    speeds : ActionSpeeds
    clearance : LevelClearance
        The map's horizontal clearance (a peer's avoidance move must keep clear of it; the altitude band keeps its
        climbs and descents off the floor and the ceiling): 0.4 m below scenario one's 3 m ceiling the 3-D clearance
        never allowed one, and the UAV hovered beside its peer.
    """

    def __init__(self, cfg: CompanionConfig, speeds: ActionSpeeds, clearance: LevelClearance) -> None:
        self._mission, self._mesh, self._own_id = cfg.mission, cfg.mesh, cfg.uav.index
        self._speeds = speeds
        if not clearance.horizontal:
            raise ValueError("the reflex tests its moves on the map's horizontal clearance (slab_m)")
        self._clearance = clearance

    def from_rangers(self, telemetry: Telemetry, commanded_xy_m_s: tuple[float, float]) -> Avoidance | None:
        """The avoidance the latest ranger set calls for (:func:`~companion.planner.avoidance.avoidance_action`).

        Each beam's closing speed is at least the known motion's along it: the commanded reference's velocity
        ``commanded_xy_m_s`` and the autopilot's odometry velocity (both odometry frame). The second is what the
        airframe really does, within the odometry's drift rate: it keeps moving after its reference has stopped
        (seen: 1.0 m/s towards a wall, 0.3 s after a reference that had braked at 0.8 m/s, while a beam sweeping
        onto the wall closed too fast for a range rate).
        """
        m, t = self._mission, telemetry
        ranges = t.ranges.copy()
        if not ranges[DOWN] < t.odom_alt_m() - FLOOR_TOLERANCE_M:
            ranges[DOWN] = np.nan  # the floor itself (take-off, landing): only something standing on it fires
        yaw = t.odom_pose().yaw_rad
        motion = np.maximum(_along_beams_m_s(commanded_xy_m_s, yaw), _along_beams_m_s(t.odom_velocity_m_s()[:2], yaw))
        action = avoidance_action(ranges, m.d_c_m, t.closing.speeds_m_s, m.reflex_latency_s, m.brake_m_s2, motion)
        if action is None:
            return None
        names = [a for a, _ in AVOIDANCE_ACTIONS]
        closing = float(t.closing.speeds_m_s[names.index(action)]) if action in names else 0.0
        return Avoidance(Action(action.lower()), f"ranges {np.round(t.ranges, 2).tolist()}", False, closing)

    def from_peers(self, pose: Pose, peer_table: dict[int, PeerInfo], sigma_max_m: float,
                   now_s: float | None = None) -> Avoidance | None:
        """The avoidance the peers' shared positions call for, from the estimate ``pose`` (its largest position
        sigma ``sigma_max_m``) at mission time ``now_s`` (each peer's zone grown by how far it may have flown since
        its shared position, :func:`_ages`, and by :data:`PEER_SIGMAS` times ``sigma_max_m``, at most
        :data:`PEER_SIGMA_GROWTH_MAX_M`: the UAV's own position is that uncertain, and a peer's estimate, converging
        alike after take-off, often more; seen: two UAVs 13 s into the search, their estimates 0.6 and 2.3 m off,
        met at the same altitude, 2.1 m apart by their shared positions). A vertical parting that would meet another
        peer's altitude (:meth:`vertical_onto_peer`; seen: two UAVs parting downwards from a third met each other),
        within the same grown zone (seen: a UAV 2.5 m off, sigma 0.8 m, between a peer above and one below, each
        2.4-2.7 m away by its estimate: it parted down from one and up from the other on alternate steps, and met
        the lower one, 0.3 m away in truth), or that the altitude band's edge holds, becomes :meth:`_apart`."""
        m = self._mission
        peers = shared_positions(peer_table)
        safety_m = self._mesh.peer_safety_m + min(PEER_SIGMAS * sigma_max_m, PEER_SIGMA_GROWTH_MAX_M)
        hit = peer_avoidance_action(pose.x_m, pose.y_m, pose.z_m, pose.yaw_rad, peers, safety_m,
                                    self._mesh.peer_altitude_band_m, own_id=self._own_id,
                                    live_ids={pid for pid, p in peer_table.items() if p.live},
                                    altitude_band_m=(m.min_altitude_m, m.max_altitude_m),
                                    climb_m=self._speeds.climb_m, ages_s=_ages(peer_table, now_s),
                                    v_h_m_s=self._speeds.v_x_m_s)
        if hit is None:
            return None
        px, py, _ = peers[hit[1]]
        why = f"peer uav {hit[1]} at {math.hypot(px - pose.x_m, py - pose.y_m):.2f} m"
        action = Action(hit[0].lower())
        others = {pid: p for pid, p in peer_table.items() if pid != hit[1]}
        meets = self.vertical_onto_peer(pose, action, others, now_s, safety_m)
        if meets is not None or action is Action.HOVER:
            why = f"{why}; {_onto(action, meets) if meets is not None else 'no room to part vertically'}"
            return self._apart(pose, (px, py), sigma_max_m, why)
        if self._move_clear(pose, action, sigma_max_m):
            return Avoidance(action, why, True)
        return Avoidance(Action.HOVER, f"{why}; its avoidance move would meet the map", True)

    def _apart(self, pose: Pose, peer_xy_m: tuple[float, float], sigma_max_m: float, why: str) -> Avoidance:
        """When the vertical parting is held (the band's edge, a third peer's altitude) and the peer is inside the
        mesh's safety zone itself: :meth:`_away` from it, else a hover. Both UAVs of a held parting move apart so
        (seen: two UAVs, the higher at the band's top and the lower above a third, both hovered 0.3 m apart and
        met)."""
        px, py = peer_xy_m
        if math.hypot(px - pose.x_m, py - pose.y_m) < self._mesh.peer_safety_m:
            return self._away(pose, peer_xy_m, sigma_max_m, f"{why}: moving apart")
        return Avoidance(Action.HOVER, why, True)

    def _away(self, pose: Pose, peer_xy_m: tuple[float, float], sigma_max_m: float, why: str) -> Avoidance:
        """The move along the body axis that points most nearly away from the peer at ``peer_xy_m``, when its path
        keeps clear of the map (:meth:`_move_clear`), else a hover."""
        px, py = peer_xy_m
        # without own_id the rule is the body-axis one, away from the one peer given (any id, at this altitude)
        away = peer_avoidance_action(pose.x_m, pose.y_m, pose.z_m, pose.yaw_rad, {-1: (px, py, pose.z_m)},
                                     math.inf, math.inf)
        action = None if away is None else Action(away[0].lower())
        if action is not None and self._move_clear(pose, action, sigma_max_m):
            return Avoidance(action, why, True)
        return Avoidance(Action.HOVER, why, True)

    def vertical_onto_peer(self, pose: Pose, action: Action, peer_table: dict[int, PeerInfo],
                           now_s: float | None = None, safety_m: float | None = None) -> int | None:
        """The peer within ``safety_m`` (default ``mesh.peer_safety_m``) that ``action`` would climb or descend onto
        (:func:`~companion.planner.avoidance.vertical_move_meets_peer`, each peer's band and zone grown by how far
        it may have flown since its shared position, :func:`_ages`); None when it may be flown."""
        climb_m = apply_action(pose, action, self._speeds).z_m - pose.z_m
        zone_m = self._mesh.peer_safety_m if safety_m is None else safety_m
        return vertical_move_meets_peer(pose.x_m, pose.y_m, pose.z_m, climb_m, shared_positions(peer_table),
                                        zone_m, self._mesh.peer_altitude_band_m,
                                        _ages(peer_table, now_s), self._speeds.v_z_m_s, self._speeds.v_x_m_s)

    def make_room(self, pose: Pose, action: Action, peer_table: dict[int, PeerInfo], sigma_max_m: float,
                  now_s: float | None = None) -> Avoidance | None:
        """What the UAV flies instead of the policy's ``action`` when it would climb or descend onto a peer nearby
        (:meth:`vertical_onto_peer`): :meth:`_away` from that peer, which makes room for the move; None when
        ``action`` may be flown. A hover instead left two UAVs stacked 1 m apart for 400 s, the lower refused its
        Go-up and the upper its Go-down on every step (scenario two, seed 9017)."""
        pid = self.vertical_onto_peer(pose, action, peer_table, now_s)
        if pid is None:
            return None
        peer = peer_table[pid].latest
        return self._away(pose, (peer.x_m, peer.y_m), sigma_max_m, f"{_onto(action, pid)}: making room")

    def _move_clear(self, pose: Pose, action: Action, sigma_max_m: float) -> bool:
        """Whether ``action``'s straight path from ``pose``, and on by its braking distance ``v^2 / (2 a)``, keeps
        ``min(PEER_MOVE_RADIUS_M + 2 sigma_max, PEER_MOVE_MAX_M)`` from the map."""
        end = braked_end_m(pose, apply_action(pose, action, self._speeds), self._speeds.t_f_s, self._mission.brake_m_s2)
        if end is None:
            return True
        a = np.array([pose.x_m, pose.y_m, pose.z_m])
        return self._clearance.segment_free(a, end, min(PEER_MOVE_RADIUS_M + 2.0 * sigma_max_m, PEER_MOVE_MAX_M))


def _onto(action: Action, peer_id: int) -> str:
    """Why ``action`` is not flown: it would climb or descend onto peer ``peer_id``'s altitude."""
    return f"{action.value} would meet uav {peer_id}'s altitude"


def shared_positions(peer_table: dict[int, PeerInfo]) -> dict[int, tuple[float, float, float]]:
    """Each heard peer's latest shared (x_m, y_m, altitude_m)."""
    return {pid: (p.latest.x_m, p.latest.y_m, p.latest.altitude_m)
            for pid, p in peer_table.items() if p.latest is not None}


def _ages(peer_table: dict[int, PeerInfo], now_s: float | None) -> dict[int, float]:
    """How old each live peer's shared position is at mission time ``now_s`` (its message's mission time), s, within
    [0, :data:`PEER_AGE_MAX_S`]; empty when ``now_s`` is None. A lost peer is left out (0): its failsafe holds it
    where it was, or it has crashed there."""
    if now_s is None:
        return {}
    return {pid: min(max(now_s - p.latest.timestamp_s, 0.0), PEER_AGE_MAX_S)
            for pid, p in peer_table.items() if p.latest is not None and p.live}


def _along_beams_m_s(velocity_xy_m_s: tuple[float, float], yaw_rad: float) -> np.ndarray:
    """A horizontal velocity's speed towards each ranger's beam (forward, back, left, right; up and down 0),
    shape (6,), m/s, from the odometry frame's velocity and heading (the body axes do not drift)."""
    vx, vy = velocity_xy_m_s
    f = math.cos(yaw_rad) * vx + math.sin(yaw_rad) * vy
    left = -math.sin(yaw_rad) * vx + math.cos(yaw_rad) * vy
    return np.maximum(np.array([f, -f, left, -left, 0.0, 0.0]), 0.0)


def push_m_s(start: Pose, target: Pose, reflex: Avoidance | None) -> tuple[float, float]:
    """A ranger reflex's extra velocity away from its obstacle (odometry frame, m/s): the speed the ranger saw it
    close with, along the avoidance move. The odometry does not see a creep (its own drift), so the move alone
    (0.4 m/s) only slowed a UAV creeping at 0.5 m/s towards a wall; with it the reference backs off faster
    than the creep, within the limiter's v_x."""
    if reflex is None or reflex.from_peer or reflex.closing_m_s <= 0.0:
        return 0.0, 0.0
    dx, dy = target.x_m - start.x_m, target.y_m - start.y_m
    n, v = math.hypot(dx, dy), min(reflex.closing_m_s, PUSH_MAX_M_S)
    return (0.0, 0.0) if n < 1e-6 else (v * dx / n, v * dy / n)
