"""The ranger avoidance reflex: which avoidance action fires when a ranger enters the safety zone.

The paper's reflex (DESIGN, *Actions*): when an obstacle comes closer than the safety distance
``d_c = (d_x, d_y, d_z)`` on a body axis, the UAV backs off on that axis, and the avoidance action takes
priority over the planner. With the six rangers in the order of
:data:`companion.localisation.rangers.RANGER_GEOMETRY` (forward, back, left, right, up, down)::

    forward < d_x  -> 'Backward'        back  < d_x -> 'Forward'
    left    < d_y  -> 'Go-right'        right < d_y -> 'Go-left'
    up      < d_z  -> 'Go-down'         down  < d_z -> 'Go-up'

When several rangers are inside their zone, the one deepest inside it (smallest r_i / d_c,axis(i))
wins; a reading that is nan (no fresh reading) never fires. The caller decides when the reflex is
armed (in flight, not during take-off or landing, when the down ranger reads the floor).

Closing speed: a UAV that approaches at v_i along ranger i's beam still covers its stopping distance
after the reading, so the zone is entered when the range *at standstill* would be inside it::

    r_stop,i = r_i - v_i t_l - v_i^2 / (2 a)     (t_l latency, a braking)

With the paper's d_c = 0.3 m measured from the centre and a 0.3 m frame, the term decides whether the UAV
stops in the zone or in the wall: without it the reflex fired 0.29 m from a partition and the UAV touched it
0.1 s later. t_l (``mission.reflex_latency_s``, 0.3 s) covers the step, the setpoint and the attitude's reversal:
measured on the simulated quadrotor closing at 0.8 m/s, the reading at 0.58 m was followed by 0.46 m of travel
(t_l = 0.31 s at a = 1.5 m/s^2); with 0.15 s the UAV met the wall, with 0.3 s it stopped 0.30 m from it (tests:
the estimate-jump flights of tests/companion/test_mission_integration.py). v_i is the range rate of the last few
readings (:class:`ClosingSpeeds`), and at least the known motion's speed along the beam: the commanded reference's
and the autopilot's odometry velocity's (:meth:`companion.reflex.Reflex.from_rangers`), which a range rate misses
when it takes a fast approach for a beam's jump, or a turn's sweep for no approach. Neither velocity replaces the
range rate: GPS-denied, the odometry carries its drift rate, and the UAV that touched the partition crept at
0.46 m/s while its autopilot reported 0.03 m/s towards it (holding its drifting position is exactly what made it
creep). Two neighbouring beams that both see a wall place it at its own distance, not at the beams' oblique
ranges (:func:`avoidance_action`).

Peers (mesh): two live UAVs whose shared positions are within ``safety_m`` horizontally and ``band_m`` in
altitude part vertically, the higher id up and the lower down (:func:`peer_avoidance_action`); a lost peer is
avoided like an obstacle on the body axis that points most nearly at it. The rangers see a peer as well,
whatever the mesh delivers.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

__all__ = ["AVOIDANCE_ACTIONS", "MAX_CLOSING_M_S", "PARTING_TIE_M", "ClosingSpeeds", "avoidance_action",
           "peer_avoidance_action", "vertical_move_meets_peer"]

#: The avoidance action for each ranger (order of RANGER_GEOMETRY), and its axis into d_c (0 x, 1 y, 2 z).
AVOIDANCE_ACTIONS: tuple[tuple[str, int], ...] = (
    ("Backward", 0),  # forward ranger
    ("Forward", 0),  # back ranger
    ("Go-right", 1),  # left ranger
    ("Go-left", 1),  # right ranger
    ("Go-down", 2),  # up ranger
    ("Go-up", 2),  # down ranger
)
#: The neighbouring horizontal beams (90 deg apart) whose two readings place an oblique wall.
_NEIGHBOUR_BEAMS: tuple[tuple[int, int], ...] = ((0, 2), (0, 3), (1, 2), (1, 3))

#: Faster range changes are not motion but a beam meeting another surface (an edge, a max-range reading ending) or
#: sweeping along an oblique wall in a turn (2 m/s there fired false reflexes; two peers part vertically instead).
MAX_CLOSING_M_S = 1.5
#: Readings a slope needs since a beam's last jump: two steady steps (one let a turn's sweep along a wall count).
MIN_STEADY_READINGS = 3
#: Two peers within this of each other's altitude part by id (the higher id climbs); farther apart, the higher one
#: climbs, m.
PARTING_TIE_M = 0.1


class ClosingSpeeds:
    r"""Speed towards what each horizontal ranger sees, from its last few readings.

    The least-squares slope of range over the last ``window`` sets (about 0.3 s at 10 Hz; the 1 cm range noise
    gives about 0.05 m/s of slope noise there, against 0.14 m/s from two readings)::

        v_i = max(0, -sum_k (t_k - t_bar)(r_ik - r_bar) / sum_k (t_k - t_bar)^2)

    The slope is taken over the readings since the last nan, max-range reading or step faster than
    :data:`MAX_CLOSING_M_S` (at least :data:`MIN_STEADY_READINGS`): a beam that has just swept onto a near surface
    (a turn bringing a pillar into view) measures its closing speed from its third reading on, not after a whole
    window (seen: a pillar met at 0.4 m/s while the window still held the sweep's jump). Up and down are always 0
    (the altitude is held on the exact down laser, and the altitude band keeps clear of floor and ceiling).

    Parameters
    ----------
    ranger_max_m : float
        The rangers' maximum range, metres.
    window : int
        Ranger sets in the slope (>= 2).

    Attributes
    ----------
    speeds_m_s : numpy.ndarray, shape (6,)
        The closing speeds after the latest :meth:`update`, m/s (zeros before two sets).
    """

    def __init__(self, ranger_max_m: float, window: int = 4) -> None:
        self.ranger_max_m = ranger_max_m
        self.window = max(2, window)
        self.speeds_m_s = np.zeros(6)
        self._t: deque[float] = deque(maxlen=self.window)
        self._r: deque[np.ndarray] = deque(maxlen=self.window)

    def update(self, t_s: float, ranges_m: np.ndarray) -> np.ndarray:
        """Add the set read at ``t_s`` (shape (6,), metres) and return the closing speeds, shape (6,), m/s."""
        self._t.append(float(t_s))
        self._r.append(np.asarray(ranges_m, dtype=float).reshape(6))
        self.speeds_m_s = v = np.zeros(6)
        t = np.asarray(self._t)
        dt = np.diff(t)
        if len(t) < 2 or not np.all(dt > 0.0):
            return v
        r = np.stack(self._r)[:, :4]  # (n, 4) horizontal beams
        good = np.isfinite(r) & (r < self.ranger_max_m)  # (n, 4)
        with np.errstate(invalid="ignore"):
            steady = np.abs(np.diff(r, axis=0)) <= MAX_CLOSING_M_S * dt[:, None]  # (n - 1, 4)
        for i in range(4):
            k = len(t) - 1  # the suffix of readings since the last jump or invalid one
            while k > 0 and good[k - 1, i] and good[k, i] and steady[k - 1, i]:
                k -= 1
            if len(t) - k < MIN_STEADY_READINGS:
                continue
            tc = t[k:] - t[k:].mean()
            v[i] = max(0.0, -float(tc @ r[k:, i]) / float(tc @ tc))
        return v


def avoidance_action(ranges_m: np.ndarray, d_c_m: np.ndarray | tuple[float, float, float],
                     closing_m_s: np.ndarray | None = None, latency_s: float = 0.0,
                     brake_m_s2: float = math.inf, motion_m_s: np.ndarray | None = None) -> str | None:
    r"""The avoidance action the rangers call for, or None when every ranger is outside its safety zone.

    Each ranger i fires when its range at standstill ``r_stop,i`` (module docstring) is inside d_c of its axis.
    Two neighbouring horizontal beams (forward or back with left or right, 90 deg apart) that both see a wall see
    it obliquely: the wall's line through the two hit points lies at

    .. math::  d_{ij} = r_i r_j / \sqrt{r_i^2 + r_j^2}

    from the centre, less than either range (0.71 r at 45 deg: the UAV met a wall 0.15 m away while both beams
    read 0.22 m, and a single beam's d_c of 0.3 m was 0.21 m from the wall). ``d_ij`` stands for the pair, at the
    closing speed along the wall's normal ``n = d_ij (1 / r_i, 1 / r_j)`` (beam axes): the larger of each beam's
    closing speed times its ``d_ij / r``, and the known motion's ``d_ij (u_i / r_i + u_j / r_j)``. Where the two
    beams see two walls (a corner), ``d_ij`` is less than the distance to either: the pair fires a little early.
    A pair's avoidance is the one of its nearer beam.

    The avoidance move goes towards the opposite beam; when that beam reads less than the one that fires (the
    move would head for the nearer obstacle: seen, a turn's sweep on the left beam sent a UAV right, into a wall
    0.84 m away), the action is 'Hover': stop where the UAV is.

    Parameters
    ----------
    ranges_m : array_like, shape (6,)
        Ranges (forward, back, left, right, up, down), metres; nan for no reading.
    d_c_m : array_like, shape (3,)
        Safety distances on the body x, y, z axes, metres (paper: 0.3 m each).
    closing_m_s : array_like, shape (6,), optional
        Speed towards what each ranger sees (:class:`ClosingSpeeds`), m/s; None: at rest.
    latency_s : float
        Time from the reading until the autopilot brakes, s.
    brake_m_s2 : float
        Braking deceleration, m/s^2 (inf: stops at once).
    motion_m_s : array_like, shape (6,), optional
        The known motion's speed along each beam (the commanded reference's, the autopilot's odometry's; >= 0),
        m/s; each beam's closing speed is at least this. None: none known.

    Returns
    -------
    str or None
        One of 'Backward', 'Forward', 'Go-right', 'Go-left', 'Go-down', 'Go-up', 'Hover'; the ranger (or
        pair) with the smallest r_stop / d_c of its axis wins.
    """
    r = np.asarray(ranges_m, dtype=float).reshape(6)
    d = np.asarray(d_c_m, dtype=float).reshape(3)
    u = np.zeros(6) if motion_m_s is None else np.maximum(np.asarray(motion_m_s, dtype=float).reshape(6), 0.0)
    v = u if closing_m_s is None else np.maximum(np.asarray(closing_m_s, dtype=float).reshape(6), u)
    candidates = [(i, float(r[i]), float(v[i]), float(d[axis])) for i, (_, axis) in enumerate(AVOIDANCE_ACTIONS)]
    for i, j in _NEIGHBOUR_BEAMS:
        if math.isfinite(r[i]) and math.isfinite(r[j]) and r[i] > 0.0 and r[j] > 0.0:
            d_ij = float(r[i] * r[j] / math.hypot(r[i], r[j]))
            v_ij = max(v[i] * d_ij / r[i], v[j] * d_ij / r[j], d_ij * (u[i] / r[i] + u[j] / r[j]))
            candidates.append((i if r[i] <= r[j] else j, d_ij, float(v_ij), float(min(d[0], d[1]))))
    best, best_ratio = None, 1.0
    for beam, dist_m, speed, zone_m in candidates:
        stop_m = dist_m - speed * latency_s - speed * speed / (2.0 * brake_m_s2)  # r_stop = r - v t_l - v^2/(2a)
        if not (math.isfinite(stop_m) and zone_m > 0.0):
            continue
        if stop_m / zone_m < best_ratio:
            best, best_ratio = beam, stop_m / zone_m
    if best is None:
        return None
    opposite = best ^ 1  # forward/back, left/right, up/down
    if math.isfinite(r[opposite]) and r[opposite] < r[best]:
        return "Hover"
    return AVOIDANCE_ACTIONS[best][0]


def peer_avoidance_action(x_m: float, y_m: float, altitude_m: float, yaw_rad: float,
                          peers_m: dict[int, tuple[float, float, float]], safety_m: float, band_m: float,
                          own_id: int | None = None, live_ids: frozenset[int] | set[int] = frozenset(),
                          altitude_band_m: tuple[float, float] = (-math.inf, math.inf), climb_m: float = 0.0,
                          ages_s: dict[int, float] | None = None, v_h_m_s: float = 0.0) -> tuple[str, int] | None:
    r"""The avoidance action for the nearest peer inside the safety zone, or None.

    A peer that does not move (lost: its autopilot's failsafe holds it, then lands), or any peer when ``own_id``
    is None, is avoided like an obstacle on the body axis that points most nearly at it, with the peer's offset
    in the body frame (x forward, y left)::

        b_x =  cos(psi) dx + sin(psi) dy,    b_y = -sin(psi) dx + cos(psi) dy

    ``|b_x| >= |b_y|`` -> Backward (ahead) or Forward (behind), else Go-right (on the left) or Go-left (on the
    right), as the rangers would for an obstacle there.

    Two live UAVs that see each other resolve it by one rule both apply, whatever each believes of the other's
    motion, and away from the walls (a horizontal escape between two UAVs and a wall met the wall or the peer):
    they part vertically. The higher one climbs ('Go-up'), the lower one descends ('Go-down'); within
    :data:`PARTING_TIE_M` of each other's altitude (the down lasers' altitudes, which both share) the higher id
    climbs. Each moves by ``climb_m`` while that stays inside ``altitude_band_m``, else it holds ('Hover'); one
    that holds at the band's edge leaves the parting to the other, which has the room. By id alone, a higher id
    0.16 m below its peer climbed into it when only it saw the other (its estimate 0.55 m off; seen 18 s into a
    scenario-two mission, where the staggered take-off leaves the higher ids lower).

    A shared position is ``a_j`` old (up to t_f, the sharing period, plus the mesh's delay), and the peer may have
    flown towards the UAV at ``v_h`` since (seen: a peer's Forward met a UAV whose parting began 0.9 m from its
    second-old position), so each peer's zone is ``safety + v_h a_j``.

    Parameters
    ----------
    x_m, y_m, altitude_m, yaw_rad : float
        Own estimated pose (world ENU, yaw from +x counter-clockwise).
    peers_m : dict of int -> (x_m, y_m, altitude_m)
        Peers' latest shared positions.
    safety_m : float
        Horizontal safety distance, m.
    band_m : float
        A peer is at the same altitude within this, m.
    own_id : int, optional
        This UAV's id; None: always avoid on the body axis (no rule).
    live_ids : set of int
        The peers heard within the mesh's timeout.
    altitude_band_m : (float, float)
        Lowest and highest altitude the UAV may take, m.
    climb_m : float
        Height of a Go-up / Go-down (v_z t_f), m.
    ages_s : dict of int -> float, optional
        How old each peer's shared position is, s (missing: 0).
    v_h_m_s : float
        The peers' horizontal speed, m/s.

    Returns
    -------
    (str, int) or None
        The action and the peer's id.
    """
    ages = ages_s or {}
    best: tuple[float, int, float, float] | None = None
    for pid, (px, py, pz) in peers_m.items():
        dx, dy = px - x_m, py - y_m
        d = math.hypot(dx, dy)
        zone_m = safety_m + v_h_m_s * ages.get(pid, 0.0)
        if d < zone_m and abs(pz - altitude_m) < band_m and (best is None or d < best[0]):
            best = (d, pid, dx, dy)
    if best is None:
        return None
    _, pid, dx, dy = best
    if own_id is not None and pid in live_ids:
        lo, hi = altitude_band_m
        dz = peers_m[pid][2] - altitude_m
        if dz < -PARTING_TIE_M or (abs(dz) <= PARTING_TIE_M and pid < own_id):
            return ("Go-up" if altitude_m + climb_m <= hi + 1e-6 else "Hover"), pid
        return ("Go-down" if altitude_m - climb_m >= lo - 1e-6 else "Hover"), pid
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    bx, by = c * dx + s * dy, -s * dx + c * dy
    if abs(bx) >= abs(by):
        return ("Backward" if bx > 0 else "Forward"), pid
    return ("Go-right" if by > 0 else "Go-left"), pid


def vertical_move_meets_peer(x_m: float, y_m: float, altitude_m: float, climb_m: float,
                             peers_m: dict[int, tuple[float, float, float]], safety_m: float, band_m: float,
                             ages_s: dict[int, float] | None = None, v_z_m_s: float = 0.0,
                             v_h_m_s: float = 0.0) -> int | None:
    r"""The peer (the nearest horizontally) that a climb (``climb_m`` > 0) or descent (< 0) would bring the UAV within
    ``band_m`` of in altitude, towards it, while it is within ``safety_m`` horizontally; None when there is none.

    Two UAVs parted vertically (:func:`peer_avoidance_action`) or passing at different altitudes are outside each
    other's band; a planner's Go-down onto a peer below (or Go-up under one above) closes the altitude gap the
    parting opened, and neither the band rule nor a ranger's range rate sees it in time (the up and down beams have
    no closing speed; seen: two UAVs stacked 0.28 m apart met). A shared position is ``a_j`` old (up to t_f, the
    sharing period, and the mesh's delay), and the peer may have climbed or descended at ``v_z``, and flown at
    ``v_h``, since (seen: a UAV climbed back into a peer whose message, 0.6 m higher, was a second old), so its band
    and zone grow by that much. With the peer at :math:`(p_x, p_y, p_z)`::

        |p_xy - x_xy| < s_j   and   |p_z - (z + climb)| < b_j   and   |p_z - (z + climb)| < |p_z - z|,
        s_j = safety + v_h a_j,   b_j = band + v_z a_j

    Parameters
    ----------
    x_m, y_m, altitude_m : float
        Own estimated position and altitude, m.
    climb_m : float
        The move's altitude change, m (0: not a vertical move, never meets).
    peers_m : dict of int -> (x_m, y_m, altitude_m)
        Peers' latest shared positions.
    safety_m, band_m : float
        As in :func:`peer_avoidance_action`, m.
    ages_s : dict of int -> float, optional
        How old each peer's shared position is, s (missing: 0).
    v_z_m_s, v_h_m_s : float
        The peers' vertical and horizontal speeds, m/s.
    """
    if climb_m == 0.0:
        return None
    end = altitude_m + climb_m
    ages = ages_s or {}
    met = [(d, pid) for pid, (px, py, pz) in peers_m.items()
           if (d := math.hypot(px - x_m, py - y_m)) < safety_m + v_h_m_s * ages.get(pid, 0.0)
           and abs(pz - end) < min(band_m + v_z_m_s * ages.get(pid, 0.0), abs(pz - altitude_m))]
    return min(met)[1] if met else None
