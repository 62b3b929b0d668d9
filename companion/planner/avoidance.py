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

Peers (mesh): a peer whose shared position is within ``safety_m`` horizontally and ``band_m`` in altitude
is avoided like an obstacle on the body axis that points most nearly at it (:func:`peer_avoidance_action`).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["AVOIDANCE_ACTIONS", "avoidance_action", "peer_avoidance_action"]

#: The avoidance action for each ranger (order of RANGER_GEOMETRY), and its axis into d_c (0 x, 1 y, 2 z).
AVOIDANCE_ACTIONS: tuple[tuple[str, int], ...] = (
    ("Backward", 0),  # forward ranger
    ("Forward", 0),  # back ranger
    ("Go-right", 1),  # left ranger
    ("Go-left", 1),  # right ranger
    ("Go-down", 2),  # up ranger
    ("Go-up", 2),  # down ranger
)


def avoidance_action(ranges_m: np.ndarray, d_c_m: np.ndarray | tuple[float, float, float]) -> str | None:
    """The avoidance action the rangers call for, or None when every ranger is outside its safety zone.

    Parameters
    ----------
    ranges_m : array_like, shape (6,)
        Ranges (forward, back, left, right, up, down), metres; nan for no reading.
    d_c_m : array_like, shape (3,)
        Safety distances on the body x, y, z axes, metres (paper: 0.3 m each).

    Returns
    -------
    str or None
        One of 'Backward', 'Forward', 'Go-right', 'Go-left', 'Go-down', 'Go-up'; the ranger with the
        smallest r_i / d_c of its axis wins.
    """
    r = np.asarray(ranges_m, dtype=float).reshape(6)
    d = np.asarray(d_c_m, dtype=float).reshape(3)
    best, best_ratio = None, 1.0
    for i, (action, axis) in enumerate(AVOIDANCE_ACTIONS):
        ri, di = float(r[i]), float(d[axis])
        if not (math.isfinite(ri) and di > 0.0):
            continue
        ratio = ri / di
        if ratio < best_ratio:
            best, best_ratio = action, ratio
    return best


def peer_avoidance_action(x_m: float, y_m: float, altitude_m: float, yaw_rad: float,
                          peers_m: dict[int, tuple[float, float, float]], safety_m: float, band_m: float
                          ) -> tuple[str, int] | None:
    r"""The avoidance action for the nearest peer inside the safety zone, or None.

    The peer's offset in the body frame (x forward, y left)::

        b_x =  cos(psi) dx + sin(psi) dy,    b_y = -sin(psi) dx + cos(psi) dy

    picks the axis: ``|b_x| >= |b_y|`` -> Backward (ahead) or Forward (behind), else Go-right (on the left)
    or Go-left (on the right), as the rangers would for an obstacle there.

    Parameters
    ----------
    x_m, y_m, altitude_m, yaw_rad : float
        Own estimated pose (world ENU, yaw from +x counter-clockwise).
    peers_m : dict of int -> (x_m, y_m, altitude_m)
        Live peers' latest shared positions.
    safety_m : float
        Horizontal safety distance, m.
    band_m : float
        A peer is at the same altitude within this, m.

    Returns
    -------
    (str, int) or None
        The action and the peer's id.
    """
    best: tuple[float, int, float, float] | None = None
    for pid, (px, py, pz) in peers_m.items():
        dx, dy = px - x_m, py - y_m
        d = math.hypot(dx, dy)
        if d < safety_m and abs(pz - altitude_m) < band_m and (best is None or d < best[0]):
            best = (d, pid, dx, dy)
    if best is None:
        return None
    _, pid, dx, dy = best
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    bx, by = c * dx + s * dy, -s * dx + c * dy
    if abs(bx) >= abs(by):
        return ("Backward" if bx > 0 else "Forward"), pid
    return ("Go-right" if by > 0 else "Go-left"), pid
