"""One closed-loop localisation flight of :mod:`benchmarks.bench_ekf`: a UAV in the simulator (JSBSim, the
harness's sensors and autopilot) flies the benchmark's route on the localiser's estimate, as the companion
would; :func:`fly` returns its estimate and truth samples. The method and the figures are in
:mod:`benchmarks.bench_ekf`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from benchmarks.ekf_route import Carrot, cached_anchors, nearest_anchor, route
from companion.frames import wrap_pi
from companion.localisation import EkfConfig, RangerEkf
from companion.localisation.mcl import MclConfig, ParticleLocaliser
from companion.planner.avoidance import avoidance_action
from companion.world import KnownMap, Scenario, load_scenario
from sitl_harness.flightstack import LandedState, Px4Mode, SetpointTarget
from sitl_harness.sim import SimConfig, Simulation

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = {"one": ROOT / "scenarios" / "scenario_one.toml", "two": ROOT / "scenarios" / "scenario_two.toml"}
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


def world(name: str) -> tuple[Scenario, KnownMap]:
    if name not in _MAPS:
        sc = load_scenario(SCENARIOS[name])
        _MAPS[name] = (sc, KnownMap(sc))
    return _MAPS[name]


def _reflex_offset_body(action: str, cfg: FlightConfig) -> tuple[float, float]:
    """Body (forward, right) displacement of an avoidance action over one t_f, metres (DESIGN *Actions*)."""
    return {
        "Backward": (-cfg.v_x_m_s * cfg.t_f_s / 2.0, 0.0),
        "Forward": (cfg.v_x_m_s * cfg.t_f_s / 2.0, 0.0),  # back ranger: the mirror of Backward
        "Go-left": (0.0, -cfg.v_y_m_s * cfg.t_f_s),
        "Go-right": (0.0, cfg.v_y_m_s * cfg.t_f_s),
    }.get(action, (0.0, 0.0))


def fly(cfg: FlightConfig, known_map: KnownMap | None = None, scenario: Scenario | None = None,
        verbose: bool = False, verbose_window: tuple[float, float] = (0.0, -1.0)) -> FlightResult:
    """Fly one closed-loop lawnmower flight on the EKF; see the module docstring."""
    if scenario is None or known_map is None:
        scenario, known_map = world(cfg.scenario)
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
    plan = route(cfg, known_map, (start.x_m, start.y_m))
    carrot = Carrot(plan)
    heading = start.yaw_rad
    z_fly = cfg.altitude_m + 0.1
    anchors = cached_anchors(cfg.scenario, known_map, z_fly, cfg.clearance_m, cfg.anchor_min_info) if cfg.relocalise \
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
                        detour = nearest_anchor(known_map, anchors, est, z_fly, cfg.clearance_m)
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
