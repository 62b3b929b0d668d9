"""What one UAV's mission is built from, read from its configuration.

:mod:`companion.config` parses and checks the configuration and loads nothing; this module loads what it names
and builds the parts :class:`companion.mission.Mission` holds:

* the world (:class:`World`): the scenario file, its known map, that map's clearance, the exploration grid, the
  configured start pose and the target tags;
* the components, each the default of one of the mission's factories (tests inject their own): the localiser
  (:func:`default_localiser`), the autopilot link, the camera, the mesh link and the flight log;
* the policy (:func:`make_policy`): ABT on the search model, or the lawnmower.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, replace

from companion.actions import ActionSpeeds
from companion.config import CompanionConfig, ConfigError
from companion.flightlog import FlightLog, prune_logs
from companion.landing import LANDING_CLEARANCE_M
from companion.link import MavsdkLink
from companion.localisation import EkfConfig, Localiser, RangerEkf
from companion.localisation.mcl import MclConfig, ParticleLocaliser
from companion.mesh_link import MeshLink
from companion.planner.lawnmower import lawnmower_path
from companion.planner.search import UNCERTAIN_REACH_MAX_M, AbtPolicy, SearchParams, divided_zone
from companion.policy import LawnmowerPolicy, Policy
from companion.reflex import PEER_MOVE_MAX_M
from companion.strategy import Strategy
from companion.vision import CameraIntrinsics, SimCameraSource, VideoCaptureSource
from companion.world import HORIZONTAL_SLAB_M, BeamFan, ExplorationGrid, KnownMap, LevelClearance, Scenario, StartPose
from companion.world import load_scenario as load_scenario_file

__all__ = [
    "LAWNMOWER_CLEARANCE_M",
    "World",
    "camera_intrinsics",
    "default_camera",
    "default_link",
    "default_localiser",
    "default_log",
    "default_mesh",
    "load_scenario",
    "make_policy",
    "start_pose",
    "target_tag_ids",
]
#: Lanes keep this far from obstacles: d_c (0.3 m) + half the frame (0.15 m) + one second of the paper's drift
#: (0.2 m) + the braking of a stop (0.2 m) and a Forward step's overrun of a waypoint, so that the reflex has
#: room to act before the frame touches (0.8 m measured too little: the first U-turn of start 0 met the wall).
LAWNMOWER_CLEARANCE_M = 1.0
log = logging.getLogger(__name__)


# ---------------------------------------------------------------------------------------------------- the world
def load_scenario(cfg: CompanionConfig) -> Scenario:
    """Load ``scenario.path``.

    Raises
    ------
    ConfigError
        When the file does not exist (the scenario's own errors are :class:`ScenarioError`).
    """
    path = cfg.scenario.path
    if path.is_dir():
        raise ConfigError(cfg.source, "scenario.path", str(path), "a folder, not a scenario file")
    if not path.is_file():
        raise ConfigError(cfg.source, "scenario.path", str(path), "no such file")
    return load_scenario_file(path)


def start_pose(cfg: CompanionConfig, scenario: Scenario) -> StartPose:
    """The configured start pose: ``starts_for(mesh.team_size)[start_index]`` with the overrides applied."""
    sc = cfg.scenario
    base = scenario.starts_for(cfg.mesh.team_size)[sc.start_index]
    return StartPose(
        x_m=base.x_m if sc.start_x_m is None else sc.start_x_m,
        y_m=base.y_m if sc.start_y_m is None else sc.start_y_m,
        z_m=base.z_m,
        yaw_rad=base.yaw_rad if sc.start_yaw_deg is None else math.radians(sc.start_yaw_deg),
    )


def target_tag_ids(cfg: CompanionConfig, scenario: Scenario) -> tuple[int, ...]:
    """``mission.target_tag_ids``, or the scenario's target tag ids when not configured."""
    if cfg.mission.target_tag_ids is not None:
        return cfg.mission.target_tag_ids
    return tuple(sorted({t.tag_id for t in scenario.targets.values()}))


@dataclass(frozen=True)
class World:
    """The known world of one UAV's mission.

    Attributes
    ----------
    scenario : Scenario
    known_map : KnownMap
    clearance : LevelClearance
        Every clearance test of the mission and its planner, layer by layer (never the whole 3-D field), exact up
        to the largest clearance any of them asks for.
    horizontal : LevelClearance
        The horizontal clearance (:data:`~companion.world.HORIZONTAL_SLAB_M`) the moves under an uncertain
        horizontal position are tested on: the planner's root rule and the peers' avoidance moves.
    grid : ExplorationGrid
    start : StartPose
        The configured start (:func:`start_pose`).
    tag_ids : frozenset of int
        The target tags (:func:`target_tag_ids`).
    """

    scenario: Scenario
    known_map: KnownMap
    clearance: LevelClearance
    horizontal: LevelClearance
    grid: ExplorationGrid
    start: StartPose
    tag_ids: frozenset[int]

    @classmethod
    def from_config(cls, cfg: CompanionConfig) -> World:
        """Load the configured scenario and build its map, clearance and grid."""
        scenario = load_scenario(cfg)
        known_map = KnownMap(scenario)
        clearance = LevelClearance(known_map, cap_m=max(LAWNMOWER_CLEARANCE_M, PEER_MOVE_MAX_M,
                                                        LANDING_CLEARANCE_M / 2.0))
        horizontal = LevelClearance(known_map, cap_m=max(UNCERTAIN_REACH_MAX_M, PEER_MOVE_MAX_M),
                                    slab_m=HORIZONTAL_SLAB_M)
        return cls(scenario, known_map, clearance, horizontal, ExplorationGrid(scenario), start_pose(cfg, scenario),
                   frozenset(target_tag_ids(cfg, scenario)))


# ---------------------------------------------------------------------------------------------------- the parts
def camera_intrinsics(cfg: CompanionConfig) -> CameraIntrinsics:
    """The pinhole intrinsics of ``[camera]``."""
    cam = cfg.camera
    return CameraIntrinsics.from_hfov(cam.width_px, cam.height_px, cam.hfov_deg)


def make_policy(cfg: CompanionConfig, world: World, speeds: ActionSpeeds, lockstep: bool,
                episodes_per_step: int | None = None) -> Policy:
    """The configured policy (``planner.policy``).

    ABT plans ``planner.episodes_per_step`` episodes per decision in lockstep, else within
    ``planner.time_budget_s`` of wall time; ``episodes_per_step`` overrides both (e.g. a warm-up decision that
    compiles the planner). The lawnmower flies lanes :data:`LAWNMOWER_CLEARANCE_M` clear of the map.
    """
    pl, m = cfg.planner, cfg.mission
    if pl.policy == "abt":
        zone = divided_zone(world.grid, cfg.uav.index, cfg.mesh.team_size) \
            if pl.strategy == Strategy.DIVIDED else None
        params = SearchParams.from_config(cfg, zone_m=zone)
        if lockstep or episodes_per_step:
            params = replace(params, episodes_per_step=episodes_per_step or params.episodes_per_step,
                             time_budget_s=None)
        return AbtPolicy(world.known_map, world.grid, speeds, params, clearance=world.clearance,
                         horizontal=world.horizontal)
    start = world.start
    plan = lawnmower_path(world.known_map, m.search_altitude_m, clearance_m=LAWNMOWER_CLEARANCE_M,
                          start_xy_m=(start.x_m, start.y_m), clearance=world.clearance)
    return LawnmowerPolicy(plan.waypoints_m, speeds)


def default_localiser(cfg: CompanionConfig, known_map: KnownMap, start: StartPose) -> Localiser:
    """The localiser of ``[localisation]``, started at ``start``: the map-based EKF, or the particle filter."""
    loc = cfg.localisation
    beam = BeamFan(loc.ranger_fov_deg, loc.ranger_fan_rays)
    if loc.method == "mcl":
        return ParticleLocaliser(known_map, (start.x_m, start.y_m), start.yaw_rad,
                                 config=MclConfig(particles=loc.particles, initial_sigma_m=loc.initial_sigma_m,
                                                  initial_yaw_sigma_deg=loc.initial_yaw_sigma_deg,
                                                  odom_drift_sigma_m=loc.odom_drift_sigma_m,
                                                  odom_drift_yaw_sigma_deg=loc.odom_drift_yaw_sigma_deg,
                                                  ranger_max_m=loc.ranger_max_m, beam=beam, seed=cfg.mission.seed))
    return RangerEkf(known_map, (start.x_m, start.y_m), start.yaw_rad,
                     config=EkfConfig(initial_sigma_m=loc.initial_sigma_m,
                                      initial_yaw_sigma_deg=loc.initial_yaw_sigma_deg,
                                      odom_drift_sigma_m=loc.odom_drift_sigma_m,
                                      odom_drift_yaw_sigma_deg=loc.odom_drift_yaw_sigma_deg,
                                      ranger_sigma_m=loc.ranger_sigma_m, gate_sigma=loc.gate_sigma,
                                      ranger_max_m=loc.ranger_max_m, beam=beam))


def default_link(cfg: CompanionConfig) -> MavsdkLink:
    """MAVSDK to ``autopilot.url``."""
    ap = cfg.autopilot
    return MavsdkLink(ap.url, cfg.uav.sysid, ap.mavsdk_compid, ap.connect_timeout_s)


def default_camera(cfg: CompanionConfig, intrinsics: CameraIntrinsics) -> object | None:
    """The camera of ``camera.source``: the harness's stream, a device through OpenCV, or none."""
    cam = cfg.camera
    if cam.source == "none":
        return None
    if cam.source == "sim":
        return SimCameraSource(cam.host, cam.port, intrinsics)
    return VideoCaptureSource(cam.device, intrinsics)


def default_mesh(cfg: CompanionConfig, grid_cells: int, clock: Callable[[], float]) -> MeshLink | None:
    """The mesh link of ``[mesh]`` on the mission clock ``clock``, when ``mesh.enabled``."""
    return MeshLink.from_config(cfg, grid_cells=grid_cells, clock=clock) if cfg.mesh.enabled else None


def default_log(cfg: CompanionConfig) -> FlightLog:
    """A new flight log in ``log.dir``, after the retention made room for it."""
    from companion import __version__

    for old in prune_logs(cfg.log.dir, cfg.log.keep_n - 1, cfg.log.keep_gb):  # room for this mission
        log.info("log retention: removed %s", old)
    return FlightLog(cfg.log.dir, cfg.to_dict(), seed=cfg.mission.seed, version=__version__, uav_name=cfg.uav.name,
                     camera_jpeg_hz=cfg.log.camera_jpeg_hz, flush_s=cfg.log.flush_s)
