"""The closed-loop localisation benchmark's route: the lawnmower path cut to where the rangers fix the pose, the
anchor points a lost filter flies back to, and the carrot that walks the path on the estimate.

Used by :func:`benchmarks.ekf_flight.fly`; :mod:`benchmarks.bench_ekf` describes the method.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from companion.planner.lawnmower import _dedupe, _Grid, _runs, lawnmower_path
from companion.world import KnownMap, LevelClearance

if TYPE_CHECKING:
    from benchmarks.ekf_flight import FlightConfig


class Carrot:
    """A point moving along a polyline, kept a bounded distance ahead of the vehicle's estimate.

    The route is flown there and back, the way back ending at its second waypoint (the first one after
    the start pose), where the vehicle then holds: the start pose may lie where nothing fixes the
    position (scenario two: no structure within 4 m in x), where holding lets the odometry drift freely.
    """

    def __init__(self, waypoints_m: np.ndarray) -> None:
        w = np.asarray(waypoints_m, dtype=float)
        back = w[::-1][1:-1] if len(w) > 2 else w[::-1][1:]
        self.w = np.vstack([w, back])  # there and back again, not quite to the start
        seg = np.linalg.norm(np.diff(self.w, axis=0), axis=1)
        self.s = np.concatenate([[0.0], np.cumsum(seg)])
        self.s_cmd = 0.0

    def _segment(self, s: float) -> tuple[int, float]:
        s = min(max(s, 0.0), self.s[-1])
        k = min(int(np.searchsorted(self.s, s, side="right")) - 1, len(self.w) - 2)
        return k, (s - self.s[k]) / max(self.s[k + 1] - self.s[k], 1e-12)

    def point(self, s: float) -> np.ndarray:
        k, u = self._segment(s)
        return self.w[k] + u * (self.w[k + 1] - self.w[k])

    def velocity(self, s: float, speed_m_s: float, decel_m_s2: float) -> np.ndarray:
        """Feed-forward velocity at arc length s: ``speed`` along the leg, braking into its end.

        v = min(speed, sqrt(2 a d_end)) along the leg's direction, d_end the distance left on the leg, so
        the vehicle does not overshoot the lawnmower's turns (the path's clearance is only 0.5 m).
        """
        k, _ = self._segment(s)
        d = self.w[k + 1] - self.w[k]
        left = max(self.s[k + 1] - min(s, self.s[-1]), 0.0)
        v = min(speed_m_s, math.sqrt(2.0 * decel_m_s2 * left))
        return v * d / max(float(np.linalg.norm(d)), 1e-12)

    def advance(self, p_est: np.ndarray, step_m: float, lookahead_m: float) -> tuple[np.ndarray, bool]:
        """Move the carrot ``step_m`` on unless that puts it more than ``lookahead_m`` from the estimate.

        Returns the carrot point and whether it moved the full step (then the path's velocity is fed
        forward).
        """
        s_new = min(self.s_cmd + step_m, self.s[-1])
        moved = False
        if np.linalg.norm(self.point(s_new) - p_est) <= lookahead_m:
            moved = s_new > self.s_cmd
            self.s_cmd = s_new
        elif np.linalg.norm(self.point(self.s_cmd) - p_est) <= lookahead_m:
            # partial step: bisect for the farthest point within the lookahead
            lo, hi = self.s_cmd, s_new
            for _ in range(12):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if np.linalg.norm(self.point(mid) - p_est) <= lookahead_m else (lo, mid)
            self.s_cmd = lo
        return self.point(self.s_cmd), moved


_ANCHORS: dict[tuple[str, float, float, float], np.ndarray] = {}


def anchor_points(known_map: KnownMap, z_m: float, clearance_m: float, min_info: float = 3.0,
                  cell_m: float = 0.25, max_range_m: float = 3.0) -> np.ndarray:
    r"""Free points where one full sweep of a horizontal ranger fixes both x and y.

    On a ``cell_m`` grid at the flight altitude, every point with clearance >= ``clearance_m`` casts 72
    rays (every 5 deg) and their finite-difference position gradients :math:`g_k = \partial r_k /
    \partial (x, y)` (exact ray casts against the scenario's boxes, rays that hit within ``max_range_m`` and stay on one
    surface under a 2 cm shift)
    form :math:`J = \sum_k g_k g_k^T`; the point is an anchor when :math:`\lambda_{min}(J) \ge`
    ``min_info`` (about that many sweep rays constrain the weakest direction). ``max_range_m`` is 1 m
    short of the rangers' 4 m, so that an anchor still holds for an estimate that is off by the
    detour's sigma budget.

    Returns
    -------
    ndarray, shape (M, 2)
        Anchor points (x, y), metres.
    """
    lo, hi = known_map.origin_m[:2], known_map.upper_m[:2]
    xs = np.arange(lo[0] + cell_m / 2, hi[0], cell_m)
    ys = np.arange(lo[1] + cell_m / 2, hi[1], cell_m)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    pts = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, z_m)])
    pts = pts[known_map.clearance_at(pts) >= clearance_m]
    ang = np.radians(np.arange(0.0, 360.0, 5.0))
    dirs = np.tile(np.column_stack([np.cos(ang), np.sin(ang), np.zeros_like(ang)]), (len(pts), 1))
    o = np.repeat(pts, len(ang), axis=0)
    eps = 0.02
    cast = known_map.raycast_analytic  # exact boxes: no voxel staircase posing as x-y information
    r0 = cast(o, dirs, max_range_m)
    rx = cast(o + np.array([eps, 0.0, 0.0]), dirs, max_range_m)
    ry = cast(o + np.array([0.0, eps, 0.0]), dirs, max_range_m)
    hit = (np.maximum(np.maximum(r0, rx), ry) < max_range_m - 1e-6) & (np.abs(rx - r0) < 3 * eps) & (
        np.abs(ry - r0) < 3 * eps)
    g = np.where(hit[:, None], np.column_stack([(rx - r0) / eps, (ry - r0) / eps]), 0.0).reshape(len(pts), -1, 2)
    info = np.einsum("nki,nkj->nij", g, g)
    return pts[np.linalg.eigvalsh(info)[:, 0] >= min_info, :2]


def cached_anchors(name: str, known_map: KnownMap, z_m: float, clearance_m: float, min_info: float) -> np.ndarray:
    key = (name, round(z_m, 3), round(clearance_m, 3), round(min_info, 3))
    if key not in _ANCHORS:
        _ANCHORS[key] = anchor_points(known_map, z_m, clearance_m, min_info)
    return _ANCHORS[key]


def localisable_grid(known_map: KnownMap, z_m: float, range_m: float, min_info: float,
                      cell_m: float = 0.2) -> np.ndarray:
    """Boolean (nx, ny) grid of ``cell_m`` cells over the hall: one full sweep of the horizontal rangers, cut
    at ``range_m``, fixes both x and y there (:func:`anchor_points`' criterion, lambda_min(J) >= ``min_info``)."""
    lo, hi = known_map.origin_m[:2], known_map.upper_m[:2]
    nx, ny = math.ceil((hi[0] - lo[0]) / cell_m - 1e-9), math.ceil((hi[1] - lo[1]) / cell_m - 1e-9)
    good = anchor_points(known_map, z_m, 0.0, min_info, cell_m, range_m)
    ok = np.zeros((nx, ny), bool)
    ij = np.clip(np.floor((good - lo) / cell_m).astype(int), 0, [nx - 1, ny - 1])
    ok[ij[:, 0], ij[:, 1]] = True
    return ok


_ROUTES: dict[tuple[object, ...], np.ndarray] = {}


def route(cfg: FlightConfig, known_map: KnownMap, start_xy_m: tuple[float, float]) -> np.ndarray:
    """The lawnmower waypoints (N, 2) flown, from the start: over all free space or near structure.

    ``route='hall'``: :func:`companion.planner.lawnmower.lawnmower_path` over the hall's free space.
    ``route='structure'`` (default): the same boustrophedon (lanes along x, ``lane_spacing_m`` apart, free
    with ``clearance_m``, each lane cut to its *localisable* runs -- where one sweep of the rangers cut at
    ``route_range_m`` fixes x and y, see :func:`localisable_grid` -- runs shorter than 1 m dropped), visited
    nearest-first and joined by the lawnmower's collision-free A* connections (which may cross open space).
    The issue's premise: the odometry drift accumulates in open space and the rangers correct near
    structure, so a localisation benchmark flies where the rangers keep seeing it.
    """
    z = cfg.altitude_m + 0.1
    key = (cfg.scenario, cfg.route, round(z, 3), cfg.lane_spacing_m, cfg.clearance_m, cfg.route_range_m,
           cfg.route_min_info, start_xy_m)
    if key in _ROUTES:
        return _ROUTES[key]
    if cfg.route == "hall":
        wp = lawnmower_path(known_map, z, cfg.lane_spacing_m, cfg.clearance_m, start_xy_m=start_xy_m).waypoints_m
    elif cfg.route == "structure":
        ok = localisable_grid(known_map, z, cfg.route_range_m, cfg.route_min_info)
        lo, hi, cell = known_map.origin_m[:2], known_map.upper_m[:2], 0.2
        band = (lo[1] + cfg.clearance_m, hi[1] - cfg.clearance_m)
        n = math.floor((band[1] - band[0]) / cfg.lane_spacing_m + 1e-9) + 1
        first = band[0] + 0.5 * ((band[1] - band[0]) - (n - 1) * cfg.lane_spacing_m)
        xs = lo[0] + (np.arange(math.ceil((hi[0] - lo[0]) / known_map.voxel_m - 1e-9)) + 0.5) * known_map.voxel_m
        segments: list[np.ndarray] = []
        for k in range(n):
            yl = first + k * cfg.lane_spacing_m
            pts = np.column_stack([xs, np.full(xs.size, yl), np.full(xs.size, z)])
            ij = np.clip(np.floor((pts[:, :2] - lo) / cell).astype(int), 0, [ok.shape[0] - 1, ok.shape[1] - 1])
            usable = (known_map.clearance_at(pts) >= cfg.clearance_m) & ok[ij[:, 0], ij[:, 1]]
            for i0, i1 in _runs(usable):
                x0, x1 = xs[i0] + 0.1, xs[i1] - 0.1
                if x1 - x0 >= 1.0:
                    segments.append(np.array([[x0, yl], [x1, yl]]))
        grid = _Grid(LevelClearance(known_map, [z], cap_m=cfg.clearance_m), z, cfg.clearance_m, 0.1)
        pos = np.asarray(start_xy_m, dtype=float)
        waypoints, remaining = [pos], list(range(len(segments)))
        while remaining:  # nearest-first by path length, as lawnmower_path orders its lanes
            goals: dict[tuple[int, int], list[tuple[int, int]]] = {}
            for si in remaining:
                for end in (0, 1):
                    goals.setdefault(grid.cell(segments[si][end]), []).append((si, end))
            cells, goal_cell = grid.search(grid.cell(pos), set(goals))
            if goal_cell is None:
                break
            si, end = min(goals[goal_cell])
            seg = segments[si] if end == 0 else segments[si][::-1]
            waypoints.extend(grid.connect(pos, seg[0], cells))
            waypoints.append(seg[1])
            pos = seg[1]
            remaining.remove(si)
        wp = _dedupe(np.array(waypoints))
    else:
        raise ValueError(f"route must be 'hall' or 'structure', got {cfg.route!r}")
    _ROUTES[key] = wp
    return wp


def nearest_anchor(known_map: KnownMap, anchors: np.ndarray, p_m: np.ndarray, z_m: float,
                    clearance_m: float) -> np.ndarray | None:
    """The nearest anchor reachable from p in a straight line with the clearance (None if none of the 30 nearest)."""
    d = np.linalg.norm(anchors - p_m, axis=1)
    for k in np.argsort(d)[:30]:
        a = anchors[k]
        if known_map.segment_free((p_m[0], p_m[1], z_m), (a[0], a[1], z_m), radius_m=clearance_m):
            return a
    return None
