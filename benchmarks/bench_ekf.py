"""Localisation in closed loop: scripted lawnmower flights in the simulator, the localiser vs ground truth.

Run::

    .venv/bin/python -m benchmarks.bench_ekf                       # 20 seeds x 300 s, both scenarios
    .venv/bin/python -m benchmarks.bench_ekf --quick               # 3 seeds x 60 s
    .venv/bin/python -m benchmarks.bench_ekf --seeds 5 --duration-s 120 --scenario one --workers 2
    .venv/bin/python -m benchmarks.bench_ekf --first-seed 20        # held-out seeds 20-39
    .venv/bin/python -m benchmarks.bench_ekf --set localiser=ekf    # the EKF instead of the particles (default mcl)

Each flight (one UAV, JSBSim physics, the paper's noise: the harness spawns the vehicle N(0, 0.5 m) per
axis off the scenario's start while its autopilot boots at local (0, 0, 0); odometry random walk
0.2 m/sqrt(s) and 5 deg/sqrt(s) in flight; rangers 0.01 m noise, 4 m range) does what the companion does:

1. the EKF starts at the scenario's start pose with sigma 0.5 m (x, y) and 3 deg (the only prior the
   companion has; the truth is the spawn draw, so the initial error is exactly the paper's);
2. arm, take off to ``altitude_m``, switch to offboard and hover ``hover_s`` (5 s) at the scenario's
   start (clear of obstacles, where the path begins) while yawing ``init_sweep_deg`` (90 deg) so the beams
   sweep the walls and the filter locks on before moving;
3. fly the lawnmower path (``route='structure'``, default: the boustrophedon cut to where the rangers fix x and y,
   see :func:`_route`; ``--set route=hall`` for ``companion.planner.lawnmower`` over the whole hall; 0.8 m
   clearance, as the mission) for ``duration_s`` *on the
   EKF's estimate*: every ``refresh_s`` (0.1 s) the carrot on the path advances ``speed_m_s``
   (the paper's v_x = 0.8 m/s) unless that puts it more than ``lookahead_m`` from the estimate, and
   becomes the offboard position setpoint with the path velocity as feed-forward (braking into corners at
   ``decel_m_s2``), through ``target_local = odom_now + R(odom_yaw - ekf_yaw) (target_world - ekf_world)``
   (local NED); at the path's end it is flown back to its first waypoint after the start pose and holds
   there (see :class:`_Carrot`).

Policy choices of the benchmark (each a :class:`FlightConfig` field, ``--set FIELD=VALUE`` on the command
line; ``--ekf FIELD=VALUE`` for the filter):

* heading: ``yaw_mode='spin'`` (default): the companion turns at the paper's v_psi = 30 deg/s while it
  flies, so that the four horizontal beams scan every direction each 3 s (a slow 4-beam lidar). Measured
  (10 seeds x 300 s, scenario one / two): spin 0.29 / 0.69 m RMSE, 4.3 / 3.9 deg; fixed 45 deg off the walls
  0.82 / 1.75 m, 18 / 33 deg; fixed along the walls 1.11 / 1.37 m; active (``heading_score``) 0.76 / 0.81 m.
* the avoidance reflex (``reflex``, default on): :func:`companion.planner.avoidance.avoidance_action` with
  d_c = 0.3 m overrides the path for one t_f with the DESIGN's back-off (Backward -v_x t_f / 2, Go-left /
  Go-right v_y t_f), so that collisions measure localisation, not the absence of the reflex.
* ``relocalise`` (default off; measured worse): when the filter's sigma exceeds ``lost_sigma_m`` detour to
  the nearest :func:`anchor_points` point. With 4 m rangers the anchors that rest on pillars do not
  re-localise a filter that is already 0.4 m off (the pillar beams are rejected as edge / unmodelled), so the
  vehicle hovers there and drifts: 1.9 / 2.5 m RMSE.
* ``slow_sigma_m`` / ``slow_speed_m_s`` (default off): the odometry drifts per second of flight, not per
  metre, so slowing down in the open makes the error per metre of path larger.
* the structure route's connections may cross open space: in scenario two the 8.9 m diagonal from the
  west entry zone (-8.1, -1.7) to the main door (0, 2.3), 6 m of it with nothing fixing x within 4 m,
  is where most of its runs above 1 m start (t = 42-56 s). Restricting the connections' search to
  localisable cells (even with one 0.2 m cell of slack) does not connect those two places, so the
  diagonal stays (not measured further).
* the way back ends at the route's first waypoint after the start pose, not at the start pose: scenario
  two's start has no structure within 4 m in x, and the vehicle held there at the end of the flight while
  x drifted freely at 0.2 m/sqrt(s) (with the Gauss-Markov filter 6 of the 20 runs had their largest error
  at t = 300-306 s). With this and ``localised_sigma_m`` below (filter of the time, 20 seeds x 300 s):
  scenario two 0.205 -> 0.186 m RMSE, 13 -> 10 runs above 1 m; scenario one 0.145 -> 0.135 m, 5 -> 4
  runs (its start is near a wall). Flying the route back and forth for the whole flight instead measured
  0.172 m in scenario one (the hold at the end of its 46 m route is easy).
* ``localised_sigma_m`` (0.2 m): the errors are sampled from the first ranger update on the path at
  which the filter's own largest position sigma is at most 0.2 m; before that (scenario two only: up to 3.8 s
  on the first leg, flying to structure from the start, where the spawn error N(0, 0.5 m) plus the hover's
  drift is not observable in x) the error is the initialisation's, reported apart as
  ``max error before localised`` (up to 1.52 m, 20 seeds) and not counted as divergence. Scenario one is localised at
  the first update of the path.

The EKF is fed as the MAVLink streams would: LOCAL_POSITION_NED + ATTITUDE at 30 Hz, the six
DISTANCE_SENSOR readings at 10 Hz. Errors are sampled at every ranger update during step 3 once the
filter is localised.

Figures per scenario (all samples of all seeds pooled):

* position RMSE (2-D) and yaw RMSE of the EKF, and of dead reckoning (the odometry mapped from the
  nominal start, no ranger correction) in the same runs;
* ``in 2-sigma``: fraction of samples with the 2-D position error inside the filter's own 2-sigma
  region, i.e. the squared Mahalanobis distance e^T P_xy^-1 e <= 6.18 (the chi-square(2) quantile
  of 95.45 %, the 2-D equivalent of 2 sigma); per-axis and yaw figures beside it;
* max position error over all runs (> 1 m counts as divergence), collisions;
* throughput: horizontal ranger readings per second of wall time spent in ``update_rangers``
  (each reading with its 7-ray Jacobian stencil; the up/down beams are extra).
"""

from __future__ import annotations

import argparse
import math
import multiprocessing as mp
import os
import time
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from companion.frames import wrap_pi
from companion.localisation import EkfConfig, RangerEkf
from companion.localisation.mcl import MclConfig, ParticleLocaliser
from companion.planner.avoidance import avoidance_action
from companion.planner.lawnmower import _dedupe, _Grid, _runs, lawnmower_path
from companion.world import KnownMap, LevelClearance, Scenario, load_scenario
from sitl_harness.flightstack import LandedState, Px4Mode, SetpointTarget
from sitl_harness.sim import SimConfig, Simulation

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = {"one": ROOT / "scenarios" / "scenario_one.toml", "two": ROOT / "scenarios" / "scenario_two.toml"}
GOALS = {"one": 0.15, "two": 0.25}
CHI2_2D_2SIGMA = 6.18  # P(chi2(2) <= 6.18) = 0.9545
ODOM_PERIOD_S = 1.0 / 30.0
RANGER_PERIOD_S = 0.1


@dataclass(frozen=True)
class FlightConfig:
    """One scripted flight (the benchmark's policy; every choice is an option, see the module docstring).

    Attributes
    ----------
    scenario, seed : str, int
        Which hall, and the seed of the simulation (spawn error, odometry drift, ranger noise).
    duration_s : float
        Length of the lawnmower phase, s.
    altitude_m : float
        Take-off altitude, m (the flight altitude is 0.1 m above it).
    hover_s : float
        Initialisation hover after take-off, s (paper: 5 s).
    init_sweep_deg : float
        Yaw swept during the hover (from the start heading on), degrees: the beams sweep the walls.
    yaw_mode : {'spin', 'fixed', 'active'}
        Heading while flying: a constant spin at ``spin_deg_s`` (default, the paper's v_psi: the four beams
        scan every direction each 3 s), ``heading_deg`` (e.g. 45 deg off the axis-aligned walls), or the
        most informative heading reachable (:meth:`RangerEkf.heading_score`).
    speed_m_s : float
        Cruise speed along the path, m/s (paper: v_x = 0.8 m/s); position setpoint plus velocity feed-forward.
    slow_speed_m_s, slow_sigma_m : float
        Cruise at ``slow_speed_m_s`` while the filter's largest position standard deviation exceeds
        ``slow_sigma_m`` (inf: never).
    lookahead_m : float
        The carrot waits while it is farther than this from the estimate, m.
    decel_m_s2 : float
        The feed-forward velocity brakes at this rate into every corner of the path, m/s^2.
    refresh_s : float
        Offboard setpoint period, s.
    relocalise : bool
        When the filter's largest position standard deviation exceeds ``lost_sigma_m``, leave the path
        for the nearest *anchor* (a free point where one sweep of the rangers fixes x and y, see
        :func:`anchor_points`, reached in a straight line with the path's clearance) until it is below
        ``found_sigma_m``, then resume the path where it was left; a path stretch that cannot be flown
        within the sigma budget (no progress between two detours) is skipped to its next anchored point.
    lost_sigma_m, found_sigma_m, anchor_min_info : float
        The hysteresis of the detour, m, and the anchor criterion (see :func:`anchor_points`).
    reflex : bool
        The avoidance reflex (:func:`companion.planner.avoidance.avoidance_action` with ``d_c_m``): for
        one ``t_f`` it overrides the path with a back-off on the axis of the ranger inside the zone.
    drift_feedforward : bool
        Add the filter's drift-rate estimate to the velocity feed-forward (see :func:`_setpoint`): the
        autopilot's velocity includes the odometry's drift rate.
    initial_sigma_m, initial_yaw_sigma_deg : float
        The filter's initial standard deviations; it starts at the scenario's start pose (the harness
        puts the vehicle N(0, 0.5 m) per axis off it, the yaw as named).
    localised_sigma_m : float
        The errors are sampled from the first ranger update on the path at which the filter's largest
        position standard deviation is at most this, m (the filter says it is localised; once).
    """

    scenario: str = "one"
    seed: int = 0
    duration_s: float = 300.0
    altitude_m: float = 1.2
    hover_s: float = 5.0
    init_sweep_deg: float = 90.0
    heading_deg: float = 135.0
    yaw_mode: str = "spin"
    spin_deg_s: float = 30.0
    speed_m_s: float = 0.8
    slow_speed_m_s: float = 0.8
    slow_sigma_m: float = math.inf
    lookahead_m: float = 0.5
    decel_m_s2: float = 0.5
    refresh_s: float = 0.1
    lane_spacing_m: float = 1.2
    clearance_m: float = 0.8
    route: str = "structure"
    route_range_m: float = 3.0
    route_min_info: float = 3.0
    relocalise: bool = False
    lost_sigma_m: float = 0.3
    found_sigma_m: float = 0.1
    anchor_min_info: float = 3.0
    reflex: bool = True
    drift_feedforward: bool = True
    d_c_m: tuple[float, float, float] = (0.3, 0.3, 0.3)
    t_f_s: float = 1.0
    v_x_m_s: float = 0.8
    v_y_m_s: float = 0.4
    v_z_m_s: float = 0.5
    v_psi_deg_s: float = 30.0
    initial_sigma_m: float = 0.5
    initial_yaw_sigma_deg: float = 3.0
    localised_sigma_m: float = 0.2
    ekf: EkfConfig = field(default_factory=EkfConfig)
    localiser: str = "mcl"
    particles: int = 1000


@dataclass
class FlightResult:
    """Samples of one flight (during the lawnmower phase), at each ranger update.

    Arrays: ``t_s`` (M,), ``truth`` / ``ekf`` / ``dr`` (M, 3) as (x, y, yaw), ``cov`` (M, 3, 3).
    """

    scenario: str
    seed: int
    t_s: np.ndarray
    truth: np.ndarray
    ekf: np.ndarray
    dr: np.ndarray
    cov: np.ndarray
    crashed_by: str | None
    horizontal_readings: int
    update_wall_s: float
    gated: int
    used: int
    path_done_m: float
    reflexes: int = 0
    detours: int = 0
    skipped_m: float = 0.0
    t_localised_s: float = math.nan
    init_max_m: float = 0.0


_MAPS: dict[str, tuple[Scenario, KnownMap]] = {}


def _world(name: str) -> tuple[Scenario, KnownMap]:
    if name not in _MAPS:
        sc = load_scenario(SCENARIOS[name])
        _MAPS[name] = (sc, KnownMap(sc))
    return _MAPS[name]


class _Carrot:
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


def _reflex_offset_body(action: str, cfg: FlightConfig) -> tuple[float, float]:
    """Body (forward, right) displacement of an avoidance action over one t_f, metres (DESIGN *Actions*)."""
    return {
        "Backward": (-cfg.v_x_m_s * cfg.t_f_s / 2.0, 0.0),
        "Forward": (cfg.v_x_m_s * cfg.t_f_s / 2.0, 0.0),  # back ranger: the mirror of Backward
        "Go-left": (0.0, -cfg.v_y_m_s * cfg.t_f_s),
        "Go-right": (0.0, cfg.v_y_m_s * cfg.t_f_s),
    }.get(action, (0.0, 0.0))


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


def _anchors(name: str, known_map: KnownMap, z_m: float, clearance_m: float, min_info: float) -> np.ndarray:
    key = (name, round(z_m, 3), round(clearance_m, 3), round(min_info, 3))
    if key not in _ANCHORS:
        _ANCHORS[key] = anchor_points(known_map, z_m, clearance_m, min_info)
    return _ANCHORS[key]


def _localisable_grid(known_map: KnownMap, z_m: float, range_m: float, min_info: float,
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


def _route(cfg: FlightConfig, known_map: KnownMap, start_xy_m: tuple[float, float]) -> np.ndarray:
    """The lawnmower waypoints (N, 2) flown, from the start: over all free space or near structure.

    ``route='hall'``: :func:`companion.planner.lawnmower.lawnmower_path` over the hall's free space.
    ``route='structure'`` (default): the same boustrophedon (lanes along x, ``lane_spacing_m`` apart, free
    with ``clearance_m``, each lane cut to its *localisable* runs -- where one sweep of the rangers cut at
    ``route_range_m`` fixes x and y, see :func:`_localisable_grid` -- runs shorter than 1 m dropped), visited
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
        ok = _localisable_grid(known_map, z, cfg.route_range_m, cfg.route_min_info)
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


def _nearest_anchor(known_map: KnownMap, anchors: np.ndarray, p_m: np.ndarray, z_m: float,
                    clearance_m: float) -> np.ndarray | None:
    """The nearest anchor reachable from p in a straight line with the clearance (None if none of the 30 nearest)."""
    d = np.linalg.norm(anchors - p_m, axis=1)
    for k in np.argsort(d)[:30]:
        a = anchors[k]
        if known_map.segment_free((p_m[0], p_m[1], z_m), (a[0], a[1], z_m), radius_m=clearance_m):
            return a
    return None


def fly(cfg: FlightConfig, known_map: KnownMap | None = None, scenario: Scenario | None = None,
        verbose: bool = False, verbose_window: tuple[float, float] = (0.0, -1.0)) -> FlightResult:
    """Fly one closed-loop lawnmower flight on the EKF; see the module docstring."""
    if scenario is None or known_map is None:
        scenario, known_map = _world(cfg.scenario)
    sim = Simulation(scenario, 1, SimConfig(params={"MIS_TAKEOFF_ALT": cfg.altitude_m, "MPC_XY_VEL_MAX": 1.0}),
                     seed=cfg.seed, known_map=known_map)
    v = sim.vehicles[0]
    start = scenario.starts_for(1)[0]
    # the companion knows only the scenario's start: the harness spawned the vehicle N(0, 0.5 m) off it
    if cfg.localiser == "mcl":
        ekf = ParticleLocaliser(known_map, (start.x_m, start.y_m), start.yaw_rad, start.z_m,
                                MclConfig(particles=cfg.particles, initial_sigma_m=cfg.initial_sigma_m,
                                          initial_yaw_sigma_deg=cfg.initial_yaw_sigma_deg, seed=cfg.seed))
    else:
        ekf = RangerEkf(known_map, (start.x_m, start.y_m), start.yaw_rad, start.z_m,
                        replace(cfg.ekf, initial_sigma_m=cfg.initial_sigma_m,
                                initial_yaw_sigma_deg=cfg.initial_yaw_sigma_deg))
    plan = _route(cfg, known_map, (start.x_m, start.y_m))
    carrot = _Carrot(plan)
    heading = start.yaw_rad
    z_fly = cfg.altitude_m + 0.1
    anchors = _anchors(cfg.scenario, known_map, z_fly, cfg.clearance_m, cfg.anchor_min_info) if cfg.relocalise \
        else np.zeros((0, 2))
    path_pts = np.array([carrot.point(si) for si in np.arange(0.0, carrot.s[-1], 0.25)])
    path_s = np.arange(0.0, carrot.s[-1], 0.25)
    anchored = (np.min(np.linalg.norm(path_pts[:, None] - anchors[None], axis=2), axis=1) <= 0.3
                if len(anchors) else np.ones(len(path_s), bool))
    detour: np.ndarray | None = None
    detours, skipped, s_last_detour = 0, 0.0, -math.inf

    v.fs.arm()
    v.fs.takeoff(v.nav())
    t_odom = t_rng = t_sp = 0.0
    phase = "takeoff"
    t_phase = 0.0
    target = np.array([start.x_m, start.y_m])
    samples: list[tuple[float, ...]] = []
    covs: list[np.ndarray] = []
    update_wall = 0.0
    readings = gated = used = reflexes = 0
    t_end = math.inf
    ranges = np.full(6, np.nan)
    t_localised, init_max = math.nan, 0.0
    reflex_until = -math.inf
    reflex_sp: tuple[float, float] | None = None
    while sim.t_s < t_end:
        sim.step()
        t = sim.t_s
        if v.crashed_by is not None:
            break
        nav = v.nav()
        if t >= t_odom - 1e-9:
            t_odom += ODOM_PERIOD_S
            in_air = v.fs.landed_state != LandedState.ON_GROUND
            ekf.predict_odometry(t, nav.n_m, nav.e_m, nav.yaw_rad, in_air, nav.d_m)
        if t >= t_rng - 1e-9:
            t_rng += RANGER_PERIOD_S
            ranges = v.read_rangers()
            roll, pitch, _ = v.state.euler_rad
            w0 = time.perf_counter()
            rec = ekf.update_rangers(t, ranges, roll, pitch)
            update_wall += time.perf_counter() - w0
            readings += 4
            gated += sum(1 for i in rec.innovations if i.gated)
            used += sum(1 for i in rec.innovations if i.used)
            if phase == "path":
                (tx, ty, _), tyaw = sim.truth_enu(0)
                ex, ey, _, eyaw = ekf.pose
                if math.isnan(t_localised) and np.linalg.eigvalsh(rec.covariance[:2, :2])[-1] <= \
                        cfg.localised_sigma_m**2:
                    t_localised = t - t_phase
                if math.isnan(t_localised):  # still on the way to structure: the spawn error, not sampled
                    init_max = max(init_max, math.hypot(ex - tx, ey - ty))
                else:
                    dr = (start.x_m + nav.e_m, start.y_m + nav.n_m, wrap_pi(math.pi / 2 - nav.yaw_rad))
                    samples.append((t, tx, ty, tyaw, ex, ey, eyaw, *dr))
                    covs.append(rec.covariance)
            if verbose and (round(t / RANGER_PERIOD_S) % 10 == 0 or verbose_window[0] <= t <= verbose_window[1]):
                (tx, ty, _), tyaw = sim.truth_enu(0)
                ex, ey, _, eyaw = ekf.pose
                sd = np.sqrt(np.diag(rec.covariance))
                st = " ".join(f"{i.name[0]}:{i.status[:4]}:{i.innovation_m:+.2f}" for i in rec.innovations[:4])
                print(f"{t:6.1f} {phase:7s} truth {tx:6.2f} {ty:6.2f} {math.degrees(tyaw):7.1f}  "
                      f"ekf {ex:6.2f} {ey:6.2f} {math.degrees(eyaw):7.1f}  "
                      f"sd {sd[0]:.2f} {sd[1]:.2f} {math.degrees(sd[2]):4.1f}  "
                      f"tgt {target[0]:5.2f} {target[1]:5.2f} hdg {math.degrees(heading):6.1f}  {st}")
        if phase == "takeoff" and v.fs.mode == Px4Mode.LOITER and t > 1.0:
            # hover at the scenario's start (clear of obstacles; the path starts there), whatever the spawn
            phase, t_phase = "hover", t
            target = np.array([start.x_m, start.y_m])
        elif phase == "hover" and t - t_phase >= cfg.hover_s:
            phase, t_phase = "path", t
            t_end = t + cfg.duration_s
        if phase in ("hover", "path") and t >= t_sp - 1e-9:
            t_sp = t + cfg.refresh_s
            ex, ey, ez, eyaw = ekf.pose
            vel = (0.0, 0.0)
            # --- the avoidance reflex overrides the path for one t_f (paper: priority over the planner)
            action = avoidance_action(ranges, cfg.d_c_m) if cfg.reflex and phase == "path" else None
            if action in ("Go-up", "Go-down"):
                action = None  # vertical: the flight altitude is held by the position loop
            if action is not None and t >= reflex_until:
                reflexes += 1
                reflex_until = t + cfg.t_f_s
                fwd, right = _reflex_offset_body(action, cfg)
                c, s = math.cos(nav.yaw_rad), math.sin(nav.yaw_rad)  # body -> local NED
                reflex_sp = (nav.n_m + c * fwd - s * right, nav.e_m + s * fwd + c * right)
            if t < reflex_until and reflex_sp is not None:
                sp = SetpointTarget((reflex_sp[0], reflex_sp[1], nav.d_m + (ez - cfg.altitude_m - 0.1)), None,
                                    nav.yaw_rad, None)
            else:
                if phase == "path":
                    sd_max = math.sqrt(float(np.linalg.eigvalsh(ekf.covariance[:2, :2])[-1]))
                    speed = cfg.slow_speed_m_s if sd_max > cfg.slow_sigma_m else cfg.speed_m_s
                    est = np.array([ex, ey])
                    if detour is None and cfg.relocalise and sd_max > cfg.lost_sigma_m:
                        detour = _nearest_anchor(known_map, anchors, est, z_fly, cfg.clearance_m)
                        if detour is not None:
                            detours += 1
                            if carrot.s_cmd - s_last_detour < 0.3:  # no progress: skip to the next anchored point
                                ahead = np.flatnonzero((path_s > carrot.s_cmd + 0.5) & anchored)
                                if len(ahead):
                                    skipped += path_s[ahead[0]] - carrot.s_cmd
                                    carrot.s_cmd = float(path_s[ahead[0]])
                            s_last_detour = carrot.s_cmd
                    if detour is not None and sd_max < cfg.found_sigma_m:
                        detour = None
                    if detour is not None:
                        # fly to the anchor: carrot-like, lookahead ahead of the estimate on the straight leg
                        gap = detour - est
                        dist = float(np.linalg.norm(gap))
                        step = min(dist, cfg.lookahead_m)
                        target = est + (gap / dist * step if dist > 1e-9 else 0.0)
                        vs = min(speed, math.sqrt(2.0 * cfg.decel_m_s2 * dist))
                        vel = tuple(gap / dist * vs) if dist > 1e-9 else (0.0, 0.0)
                    else:
                        target, moved = carrot.advance(est, speed * cfg.refresh_s, cfg.lookahead_m)
                        if moved:
                            vel = tuple(carrot.velocity(carrot.s_cmd, speed, cfg.decel_m_s2))
                    if cfg.yaw_mode == "spin":
                        heading += math.radians(cfg.spin_deg_s) * cfg.refresh_s
                    elif cfg.yaw_mode == "active":
                        heading = _choose_heading(ekf, heading, target, cfg.refresh_s, cfg.v_psi_deg_s)
                    else:
                        heading = math.radians(cfg.heading_deg)
                else:  # initialisation hover: sweep the beams over the walls
                    heading = start.yaw_rad + math.radians(cfg.init_sweep_deg) * min((t - t_phase) / cfg.hover_s, 1.0)
                drift = tuple(ekf.drift_rate[:2]) if cfg.drift_feedforward else (0.0, 0.0)
                sp = _setpoint(nav, (ex, ey, ez, eyaw), (target[0], target[1], cfg.altitude_m + 0.1), heading, vel,
                               drift)
            v.fs.on_setpoint(sp, t, t)
            if v.fs.mode != Px4Mode.OFFBOARD:
                v.fs.set_mode(6, 0, nav, t)
    a = np.array(samples).reshape(-1, 10)
    return FlightResult(cfg.scenario, cfg.seed, a[:, 0], a[:, 1:4], a[:, 4:7], a[:, 7:10],
                        np.array(covs).reshape(-1, 3, 3), v.crashed_by, readings,
                        update_wall, gated, used, carrot.s_cmd, reflexes, detours, skipped, t_localised,
                        init_max)


def _choose_heading(ekf: RangerEkf, heading: float, target_xy: np.ndarray, dt_s: float,
                    v_psi_deg_s: float = 30.0) -> float:
    """Active heading: the candidate (within the yaw-rate reach) with the smallest expected covariance."""
    step = math.radians(v_psi_deg_s) * dt_s
    cands = heading + np.array([0.0, -step, step, -2 * step, 2 * step])
    score = ekf.heading_score(cands, xy_m=target_xy)
    k = int(np.argmin(score))
    return float(cands[0] if score[0] <= score[k] * 1.02 else cands[k])


def _setpoint(nav: object, est: tuple[float, float, float, float], target_enu: tuple[float, float, float],
              heading_enu_rad: float, vel_enu_m_s: tuple[float, float] = (0.0, 0.0),
              drift_enu_m_s: tuple[float, float] = (0.0, 0.0)) -> SetpointTarget:
    """World target -> local NED setpoint through the EKF's estimate (what the companion does).

    target_local = odom_now + R(odom_yaw - ekf_yaw_ned) (target_world - ekf_world), NED; the world
    velocity feed-forward is rotated by the same R. The autopilot's velocity estimate includes the
    odometry's drift rate b (world frame, :attr:`RangerEkf.drift_rate`), so the velocity that moves the
    vehicle at v in the world is v_local = R (v + b).
    """
    ex, ey, ez, eyaw = est
    ekf_yaw_ned = math.pi / 2 - eyaw
    a = nav.yaw_rad - ekf_yaw_ned  # type: ignore[attr-defined]
    c, s = math.cos(a), math.sin(a)
    dn, de = target_enu[1] - ey, target_enu[0] - ex
    n = nav.n_m + c * dn - s * de  # type: ignore[attr-defined]
    e = nav.e_m + s * dn + c * de  # type: ignore[attr-defined]
    d = nav.d_m + (ez - target_enu[2])  # type: ignore[attr-defined]
    vn, ve = vel_enu_m_s[1] + drift_enu_m_s[1], vel_enu_m_s[0] + drift_enu_m_s[0]
    vel = (c * vn - s * ve, s * vn + c * ve, 0.0)
    yaw = wrap_pi(math.pi / 2 - heading_enu_rad + a)
    return SetpointTarget((n, e, d), vel, yaw, None)


# ------------------------------------------------------------------------------------------------
# statistics
# ------------------------------------------------------------------------------------------------


def _stats(all_results: list[FlightResult]) -> dict[str, float]:
    results = [r for r in all_results if len(r.t_s)] or all_results
    t = np.concatenate([r.truth for r in results])
    e = np.concatenate([r.ekf for r in results])
    d = np.concatenate([r.dr for r in results])
    p = np.concatenate([r.cov for r in results])
    err = e[:, :2] - t[:, :2]
    yaw_err = wrap_pi(e[:, 2] - t[:, 2])
    dr_err = d[:, :2] - t[:, :2]
    dr_yaw = wrap_pi(d[:, 2] - t[:, 2])
    pxy = p[:, :2, :2]
    m2 = np.einsum("ni,nij,nj->n", err, np.linalg.inv(pxy), err)
    sx, sy, syaw = np.sqrt(p[:, 0, 0]), np.sqrt(p[:, 1, 1]), np.sqrt(p[:, 2, 2])
    wall = sum(r.update_wall_s for r in results)
    n_read = sum(r.horizontal_readings for r in results)
    norm = np.linalg.norm(err, axis=1)
    return {
        "runs": len(all_results),
        "samples": len(t),
        "rmse_m": float(np.sqrt(np.mean(np.sum(err**2, axis=1)))),
        "yaw_rmse_deg": math.degrees(float(np.sqrt(np.mean(yaw_err**2)))),
        "in2sigma": float(np.mean(m2 <= CHI2_2D_2SIGMA)),
        "in2sigma_axes": float(np.mean((np.abs(err[:, 0]) <= 2 * sx) & (np.abs(err[:, 1]) <= 2 * sy))),
        "in2sigma_yaw": float(np.mean(np.abs(yaw_err) <= 2 * syaw)),
        "p95_m": float(np.percentile(norm, 95)),
        "max_m": float(norm.max()),
        "runs_over_1m": sum(1 for r in all_results if not len(r.t_s)
                            or np.max(np.linalg.norm(r.ekf[:, :2] - r.truth[:, :2], axis=1)) > 1),
        "collisions": sum(1 for r in all_results if r.crashed_by is not None),
        "dr_rmse_m": float(np.sqrt(np.mean(np.sum(dr_err**2, axis=1)))),
        "dr_yaw_rmse_deg": math.degrees(float(np.sqrt(np.mean(dr_yaw**2)))),
        "dr_max_m": float(np.linalg.norm(dr_err, axis=1).max()),
        "updates_per_s": n_read / wall if wall > 0 else math.nan,
        "gated_frac": sum(r.gated for r in results) / max(n_read, 1),
        "path_m": float(np.mean([r.path_done_m for r in results])),
        "reflexes": float(np.mean([r.reflexes for r in results])),
        "detours": float(np.mean([r.detours for r in results])),
        "skipped_m": float(np.mean([r.skipped_m for r in results])),
        "t_localised_s": float(np.nanmax([r.t_localised_s for r in all_results])),
        "init_max_m": float(max(r.init_max_m for r in all_results)),
    }


def _run_one(cfg: FlightConfig) -> FlightResult:
    try:
        import numba

        numba.set_num_threads(1)  # one process per core; the 30-ray casts gain nothing from threads
    except (ImportError, ValueError):
        pass
    return fly(cfg)


def _overrides(name: str, defaults: dict[str, object], items: list[str]) -> dict[str, object]:
    """Parse FIELD=VALUE overrides of the fields ``defaults`` names, the value converted to the default's type."""
    out: dict[str, object] = {}
    for item in items:
        key, _, text = item.partition("=")
        if key not in defaults:
            raise SystemExit(f"{name} has no field {key!r}")
        cur = defaults[key]
        if isinstance(cur, bool):
            out[key] = text.lower() in ("1", "true", "yes", "on")
        elif isinstance(cur, (int, float, str)):
            out[key] = type(cur)(text)
        elif isinstance(cur, tuple):
            out[key] = tuple(float(x) for x in text.split(","))
        else:
            raise SystemExit(f"cannot override {key!r} from the command line")
    return out


def _ekf_config(ranger_sigma_m: float, items: list[str]) -> EkfConfig:
    """The filter's configuration from ``--ranger-sigma-m`` and the ``--ekf FIELD=VALUE`` overrides, the fields by
    their flat names (the relocaliser's as ``reloc``, ``reloc_*`` and ``lockout_*``: EkfConfig.from_flat)."""
    return EkfConfig.from_flat(**{"ranger_sigma_m": ranger_sigma_m,
                                  **_overrides("EkfConfig", EkfConfig().flat(), items)})


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--first-seed", type=int, default=0, help="fly seeds first-seed .. first-seed + seeds - 1")
    ap.add_argument("--duration-s", type=float, default=300.0)
    ap.add_argument("--scenario", choices=("one", "two", "both"), default="both")
    ap.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--quick", action="store_true", help="3 seeds x 60 s")
    ap.add_argument("--heading-deg", type=float, default=FlightConfig.heading_deg,
                    help="world yaw flown (ENU); off-axis headings keep the yaw observable on axis-aligned walls")
    ap.add_argument("--yaw-mode", choices=("fixed", "spin", "active"), default=FlightConfig.yaw_mode,
                    help="heading while flying: fixed, constant spin, or active (most informative for the EKF)")
    ap.add_argument("--altitude-m", type=float, default=FlightConfig.altitude_m)
    ap.add_argument("--initial-sigma-m", type=float, default=FlightConfig.initial_sigma_m)
    ap.add_argument("--ranger-sigma-m", type=float, default=EkfConfig.ranger_sigma_m)
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="override any FlightConfig field (repeatable), e.g. --set reflex=False")
    ap.add_argument("--ekf", action="append", default=[], metavar="FIELD=VALUE",
                    help="override any EkfConfig field (repeatable; the relocaliser's by their flat names "
                         "reloc, reloc_* and lockout_*), e.g. --ekf reloc_window=5")
    args = ap.parse_args(argv)
    seeds, duration = (3, 60.0) if args.quick else (args.seeds, args.duration_s)
    names = ("one", "two") if args.scenario == "both" else (args.scenario,)
    ekf_cfg = _ekf_config(args.ranger_sigma_m, args.ekf)
    base = replace(FlightConfig(duration_s=duration, heading_deg=args.heading_deg, yaw_mode=args.yaw_mode,
                                altitude_m=args.altitude_m, initial_sigma_m=args.initial_sigma_m, ekf=ekf_cfg),
                   **_overrides("FlightConfig", {f.name: getattr(FlightConfig(), f.name) for f in fields(FlightConfig)},
                                args.set))
    cfgs = [replace(base, scenario=n, seed=s) for n in names
            for s in range(args.first_seed, args.first_seed + seeds)]
    w0 = time.perf_counter()
    if base.relocalise:  # before the workers fork, so that they share the anchor maps
        for n in names:
            _anchors(n, _world(n)[1], base.altitude_m + 0.1, base.clearance_m, base.anchor_min_info)
    if args.workers > 1:
        with mp.get_context("fork").Pool(args.workers) as pool:
            results = pool.map(_run_one, cfgs, chunksize=1)
    else:
        results = [_run_one(c) for c in cfgs]
    wall = time.perf_counter() - w0
    print(f"bench_ekf: localiser {base.localiser}, {seeds} seeds from {args.first_seed} x {duration:.0f} s per "
          f"scenario, yaw mode {base.yaw_mode} "
          f"(heading {base.heading_deg:.0f} deg), cruise {base.speed_m_s} m/s, "
          f"reflex {'on' if base.reflex else 'off'}, relocalise {'on' if base.relocalise else 'off'}, "
          f"{args.workers} workers, {wall:.0f} s wall")
    if args.set or args.ekf:
        print("overrides: " + " ".join(args.set + [f"ekf.{e}" for e in args.ekf]))
    rows = [
        ("position RMSE [m]", "rmse_m", "{:.3f}", "<= {goal}"),
        ("yaw RMSE [deg]", "yaw_rmse_deg", "{:.2f}", "<= 3"),
        ("in 2-sigma (2-D chi2) [%]", "in2sigma", "{:.1%}", ">= 95%"),
        ("in 2-sigma (per axis) [%]", "in2sigma_axes", "{:.1%}", ""),
        ("yaw in 2-sigma [%]", "in2sigma_yaw", "{:.1%}", ""),
        ("p95 position error [m]", "p95_m", "{:.3f}", ""),
        ("max position error [m]", "max_m", "{:.3f}", "< 1"),
        ("runs with error > 1 m", "runs_over_1m", "{:d}", "0"),
        ("collisions", "collisions", "{:d}", "0"),
        ("dead reckoning RMSE [m]", "dr_rmse_m", "{:.3f}", ""),
        ("dead reckoning yaw RMSE [deg]", "dr_yaw_rmse_deg", "{:.1f}", ""),
        ("dead reckoning max [m]", "dr_max_m", "{:.2f}", ""),
        ("ranger updates / s", "updates_per_s", "{:,.0f}", ">= 2,000"),
        ("gated readings [%]", "gated_frac", "{:.1%}", ""),
        ("path flown per run [m]", "path_m", "{:.0f}", ""),
        ("reflex actions per run", "reflexes", "{:.1f}", ""),
        ("relocalisation detours per run", "detours", "{:.1f}", ""),
        ("path skipped per run [m]", "skipped_m", "{:.1f}", ""),
        ("longest time to localise [s]", "t_localised_s", "{:.1f}", ""),
        ("max error before localised [m]", "init_max_m", "{:.2f}", ""),
    ]
    stats = {n: _stats([r for r in results if r.scenario == n]) for n in names}
    head = f"{'':32s}" + "".join(f"{'scenario ' + n:>16s}" for n in names) + f"{'goal':>22s}"
    print(head)
    print("-" * len(head))
    for label, key, fmt, goal in rows:
        vals = "".join(f"{fmt.format(stats[n][key]):>16s}" for n in names)
        g = goal.format(goal="/".join(f"{GOALS[n]:.2f}" for n in names)) if goal else ""
        print(f"{label:32s}{vals}{g:>22s}")
    for r in results:
        if r.crashed_by is not None:
            t_last = r.t_s[-1] if len(r.t_s) else 0.0
            print(f"  scenario {r.scenario} seed {r.seed}: {r.crashed_by} at t = {t_last:.1f} s")


if __name__ == "__main__":
    main()
