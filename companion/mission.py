"""The mission loop: one decision every t_f, over small interfaces (link, localiser, camera, policy, log).

Phases (:data:`companion.flightlog.PHASES`): connect -> wait for a local position and armable -> arm, take off to
the search altitude -> stream setpoints, start OFFBOARD -> hover ``hover_init_s`` (localisation settles) -> every
step: fuse telemetry into the EKF, look for the tag, mark explored cells, pick an action (the avoidance reflex
first, then the policy on the estimate and its uncertainty), fly it -> land when the target is found (by this UAV
or, heard over the mesh, by a peer), the policy is done or t_max has passed. After a detection the UAV holds until
every live peer has acknowledged it (or ``mesh.ack_wait_s``), then lands.

Safety: every reference is flown in the autopilot's odometry frame through :class:`ReferenceLimiter`
(:mod:`companion.reference`): the estimate chooses the action, the airframe flies the action's body displacement,
so an estimate that jumps by metres never becomes a dash. The avoidance reflex reads the raw rangers (and the
peers' shared positions) at ``setpoint_hz`` in every phase from take-off to touchdown, taking over from the
autopilot's own take-off or landing in OFFBOARD when it must.

Mesh (``mesh.enabled``): every t_f the companion publishes its explored cells, its position and the
target status, and polls the peers' messages after each step. Every strategy reports a detection and
avoids peers; only *informed* feeds the peers' confirmed cells to the planner's belief (and relays
them in its own messages).

Time: in lockstep (the harness, docs/LOCKSTEP.md) each step is committed and the mission clock is
simulated time; otherwise it is the wall clock and a step is a t_f period. The same code runs both.
Faults (link lost, offboard refused, a telemetry glitch) are logged to the console and the flight log,
and handled as configured: the autopilot's own failsafe holds or lands, the companion waits for the
link to return or exits. No fault raises out of :meth:`Mission.run`.

Start-up: the compiled code (the planner's numba kernels) is built, or loaded from numba's cache, before the
autopilot link opens (:meth:`Mission.warm_up`), so the companion's first heartbeat says it is ready to fly
(the harness counts its lockstep join time-out from it). Once the clock runs, a step that goes on without
its telemetry or camera frame (:data:`LOCKSTEP_WAIT_S`) and a numba compilation are faults of the kinds
:data:`companion.flightlog.FAULT_LOCKSTEP_WAIT` and :data:`companion.flightlog.FAULT_COMPILED_IN_FLIGHT`,
which make a lockstep mission unrepeatable (the harness marks it invalid).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from companion.actions import Action, ActionSpeeds, Pose, action_reference, apply_action
from companion.config import CompanionConfig
from companion.flightlog import (
    FAULT_AUTOPILOT,
    FAULT_COMPILED_IN_FLIGHT,
    FAULT_LOCKSTEP_WAIT,
    FlightLog,
    prune_logs,
)
from companion.frames import wrap_pi, yaw_enu_to_ned, yaw_ned_to_enu
from companion.jit import CompileWatch
from companion.link import LinkError, LinkLost, MavsdkLink, OdometrySample, RangerSample
from companion.localisation import RANGER_INDEX_BY_ORIENTATION, EkfConfig, Localiser, RangerEkf, ranger_index
from companion.mesh_link import MeshLink, load_key
from companion.outcome import MissionResult, Outcome
from companion.planner.avoidance import AVOIDANCE_ACTIONS, ClosingSpeeds, avoidance_action, peer_avoidance_action
from companion.planner.lawnmower import lawnmower_path
from companion.planner.search import AbtPolicy, divided_zone
from companion.policy import LawnmowerPolicy, Policy
from companion.protocol import ATTITUDE_HZ, ODOMETRY_HZ, RANGER_HZ
from companion.reference import ReferenceLimiter
from companion.service import ServiceNotifier
from companion.strategy import Strategy
from companion.vision import (
    CameraIntrinsics,
    SimCameraSource,
    TagDetector,
    VideoCaptureSource,
    footprint_cells,
    tag_world_position,
)
from companion.vision import Pose as CameraPose
from companion.world import ExplorationGrid, KnownMap, LevelClearance, StartPose

__all__ = ["LAWNMOWER_CLEARANCE_M", "Mission", "MissionResult"]
#: Lanes keep this far from obstacles: d_c (0.3 m) + half the frame (0.15 m) + one second of the paper's drift
#: (0.2 m) + the braking of a stop (0.2 m) and a Forward step's overrun of a waypoint, so that the reflex has
#: room to act before the frame touches (0.8 m measured too little: the first U-turn of start 0 met the wall).
LAWNMOWER_CLEARANCE_M = 1.0
#: Land only where nothing is closer than this plus twice the estimate's sigma to the descent column (UAV
#: half-size 0.25 m and some), m.
LANDING_CLEARANCE_M = 0.7
#: The floor is under the UAV when the down ranger reads at least the autopilot's altitude less this, m.
FLOOR_TOLERANCE_M = 0.15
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
#: A peer's avoidance move is flown only when its straight path, with the braking after it, keeps this clearance
#: from the map plus twice the estimate's largest position sigma (at most PEER_MOVE_MAX_M); otherwise the UAV
#: hovers and leaves the way out to the peer, which avoids it too (seen: two Forward away from a peer under a door's
#: lintel, at 1.2 m/s when the ranger reflex fired), m.
PEER_MOVE_RADIUS_M = 0.2
PEER_MOVE_MAX_M = 0.6
#: An action starts from the last reference while the odometry is within this of it (the UAV tracks its plan),
#: else from the odometry pose, m.
PLAN_TRACK_M = 0.3
#: A correction larger than this within one step is a relocalisation: it moves the plan, never the aircraft, m.
CORRECTION_JUMP_M = 0.3
#: Corrections are followed only while the estimate's largest position sigma is at most this: those of a converged
#: estimate are the odometry's drift; those of one still converging (after take-off, after open space) fix the
#: estimate, and move the plan only, m.
CORRECTION_SIGMA_M = 0.3
#: A ranger reflex backs off faster by at most this (the paper's v_y): a false closing speed must not become a dash,
#: m/s.
PUSH_MAX_M_S = 0.4
#: During the autopilot's own take-off and landing the reflex is armed above this altitude (odometry), m.
REFLEX_MIN_ALTITUDE_M = 0.1
#: The autopilot's landing is commanded again after the reflex interrupted it, at most this often.
LAND_ATTEMPTS = 3
_DOWN = ranger_index("down")
#: Lockstep: wall seconds to wait for a step's telemetry or camera frame before going on without it (a fault:
#: the step may then differ between runs).
LOCKSTEP_WAIT_S = 5.0
log = logging.getLogger("companion.mission")


class _Reflex(NamedTuple):
    """An avoidance action the reflex calls for, why, whether a peer (not a ranger) called for it, and the speed at
    which the ranger that fired saw its obstacle close (m/s; 0 for a peer)."""

    action: Action
    reason: str
    from_peer: bool
    closing_m_s: float = 0.0


class _Fault(Exception):
    """Ends the mission with an outcome after the fault has been logged."""

    def __init__(self, outcome: Outcome, detail: str) -> None:
        super().__init__(detail)
        self.outcome = outcome


class Mission:
    """One UAV's mission.

    Parameters
    ----------
    config : CompanionConfig
    link_factory : callable(config) -> MavsdkLink-like async context manager
        Injected for tests; the default connects with MAVSDK to ``config.autopilot.url``.
    camera_factory : callable(config, intrinsics) -> Camera or None
    log_factory : callable(config) -> FlightLog
    mesh_factory : callable(config, grid_cells, clock) -> MeshLink or None
        The default opens :class:`MeshLink` from ``[mesh]`` when ``mesh.enabled``, on the mission clock.
    notifier : ServiceNotifier, optional
        systemd readiness and watchdog (fed on every step); the default is a no-op outside systemd.
    localiser_factory : callable(config, known_map, start) -> Localiser
        The default is the map-based EKF (:class:`RangerEkf`) from ``[localisation]``, started at the scenario
        start; tests inject one that misbehaves (e.g. an estimate that jumps).
    """

    def __init__(self, config: CompanionConfig,
                 link_factory: Callable[[CompanionConfig], MavsdkLink] | None = None,
                 camera_factory: Callable[[CompanionConfig, CameraIntrinsics], object] | None = None,
                 log_factory: Callable[[CompanionConfig], FlightLog] | None = None,
                 mesh_factory: Callable[[CompanionConfig, int, Callable[[], float]], MeshLink | None] | None = None,
                 notifier: ServiceNotifier | None = None,
                 localiser_factory: Callable[[CompanionConfig, KnownMap, StartPose], Localiser] | None = None) -> None:
        self.cfg = config
        self.notifier = notifier or ServiceNotifier(environ={})
        self._link_factory = link_factory or _default_link
        self._camera_factory = camera_factory or _default_camera
        self._log_factory = log_factory or _default_log
        self._mesh_factory = mesh_factory or _default_mesh
        if config.mesh.enabled and config.mesh.key_file is not None:
            load_key(config.mesh.key_file)  # MeshKeyError: asked for the mesh and cannot have it, a config error
            if not config.mesh.mission_id:
                log.warning("mesh: no mesh.mission_id: a recording of an earlier mission under this key is told "
                            "apart only by its timestamps; set a new one for every mission (docs/DEPLOY.md)")
        self.scenario = config.load_scenario()
        self.known_map = KnownMap(self.scenario)
        # every clearance test of the mission and its planner, layer by layer (never the whole 3-D field)
        self.clearance = LevelClearance(self.known_map, cap_m=max(LAWNMOWER_CLEARANCE_M, PEER_MOVE_MAX_M,
                                                                  LANDING_CLEARANCE_M / 2.0))
        self.grid = ExplorationGrid(self.scenario)
        m = config.mission
        self.speeds = ActionSpeeds(m.v_x_m_s, m.v_y_m_s, m.v_z_m_s, math.radians(m.v_psi_deg_s), m.t_f_s)
        self.start = config.start_pose(self.scenario)
        self.tag_ids = set(config.resolved_target_tag_ids(self.scenario))
        cam = config.camera
        self.intrinsics = CameraIntrinsics.from_hfov(cam.width_px, cam.height_px, cam.hfov_deg)
        self.ekf = (localiser_factory or _default_localiser)(config, self.known_map, self.start)
        self.detector = TagDetector(self.tag_ids)
        self.explored: set[int] = set()
        self.team_cells: set[int] = set()  # peers' confirmed cells applied to the belief (strategy informed)
        self.mesh: MeshLink | None = None
        self.camera: object | None = None
        self.policy: Policy | None = None  # built once the clock is known
        self._latest_cell: int | None = None
        self._next_publish_s = 0.0
        self.result = MissionResult(Outcome.FAILED)
        self.lockstep = False
        self.t_s = 0.0
        self._seq = 0
        self._last_odom: OdometrySample | None = None
        self._attitude = (0.0, 0.0, 0.0)  # roll, pitch, odometry yaw NED
        self._ranges = np.full(6, np.nan)
        self._closing = ClosingSpeeds(config.localisation.ranger_max_m)  # towards what each ranger sees (the reflex)
        self._limiter = ReferenceLimiter(self.speeds, m.brake_m_s2)  # every reference sent (companion.reference)
        self._mapping: tuple[Pose, Pose] | None = None  # (estimate, odometry) at the last step
        self._pending_m = (0.0, 0.0)  # estimate corrections not yet flown (odometry frame)
        self._shift_m = (0.0, 0.0)  # the part of them this step flies
        self._pending_rangers: dict[float, dict[int, float]] = {}
        self._next_wall = self._t0_wall = 0.0
        self._clock_s = 0.0  # lockstep: simulated time at the end of the last committed step
        self._clock_started = False  # the first step is committed (lockstep) or the wall clock runs
        self.phase = "take-off"  # the flight phase (companion.flightlog.PHASES)

    def make_policy(self, episodes_per_step: int | None = None) -> Policy:
        """The configured policy; built after the clock probe (ABT's budget depends on it).

        ``episodes_per_step`` overrides ``planner.episodes_per_step`` (and the time budget), e.g. for a
        warm-up decision that compiles the planner.
        """
        pl, m, cam = self.cfg.planner, self.cfg.mission, self.cfg.camera
        if pl.policy == "abt":
            zone = divided_zone(self.grid, self.cfg.uav.index, self.cfg.mesh.team_size) \
                if pl.strategy == Strategy.DIVIDED else None
            return AbtPolicy(self.known_map, self.grid, self.speeds, reward_option=pl.reward_option,
                             episodes_per_step=episodes_per_step or pl.episodes_per_step,
                             time_budget_s=None if self.lockstep or episodes_per_step else pl.time_budget_s,
                             discount=pl.discount,
                             ucb_c=pl.ucb_c, max_depth=pl.max_depth, share_confidence=pl.share_confidence,
                             strategy=pl.strategy, zone_m=zone, min_altitude_m=m.min_altitude_m,
                             max_altitude_m=m.max_altitude_m, search_altitude_m=m.search_altitude_m,
                             hfov_deg=cam.hfov_deg, aspect=cam.width_px / cam.height_px, seed=m.seed,
                             clearance=self.clearance)
        plan = lawnmower_path(self.known_map, self.cfg.mission.search_altitude_m, clearance_m=LAWNMOWER_CLEARANCE_M,
                              start_xy_m=(self.start.x_m, self.start.y_m), clearance=self.clearance)
        return LawnmowerPolicy(plan.waypoints_m, self.speeds)

    def warm_up(self) -> float:
        """Build the compiled code of the mission (numba compiles it, or loads it from its cache) before any clock.

        A short decision of a throwaway policy from the start pose compiles the planner, and one query of each kind
        the map's ray and point kernels (:meth:`KnownMap.warm_up`: the EKF, the camera footprint, the landing spot).
        Returns the wall time, s.
        """
        t0 = time.monotonic()
        self.known_map.warm_up()
        s = self.start
        self.make_policy(episodes_per_step=20).decide(Pose(s.x_m, s.y_m, self.cfg.mission.search_altitude_m,
                                                           s.yaw_rad))
        elapsed_s = time.monotonic() - t0
        log.info("planner ready (%.1f s)", elapsed_s)
        return elapsed_s

    # ------------------------------------------------------------------ the mission
    async def run(self) -> MissionResult:
        """Fly the mission; never raises for a fault (the result says how it ended)."""
        with self._log_factory(self.cfg) as flog, CompileWatch(self._on_compile):
            self.flog = flog
            logging.getLogger("companion").addHandler(flog.handler(clock=lambda: self.t_s))
            self.warm_up()  # before the link: the first heartbeat tells the harness this companion is ready
            try:
                camera = self._camera_factory(self.cfg, self.intrinsics)
            except Exception as err:  # a missing camera is a fault, not a crash
                self._fault("camera", str(err))
                camera = None
            try:
                self.mesh = self._mesh_factory(self.cfg, self.grid.n_cells, lambda: self.t_s)
            except (OSError, ValueError) as err:  # no mesh: the UAV searches alone
                self._fault("mesh", f"cannot open the mesh link: {err}")
            try:
                async with self._link_factory(self.cfg) as link, contextlib.nullcontext(self.mesh):
                    self.link = link
                    await self._fly(camera)
            except _Fault as fault:
                self.result.outcome = fault.outcome
            except (LinkError, TimeoutError, OSError) as err:
                self._fault("link", str(err))
                self.result.outcome = Outcome.LINK_LOST if isinstance(err, LinkLost) else Outcome.FAILED
            except Exception as err:  # a MAVSDK action/offboard error we did not expect: a fault, not a crash
                self._fault(FAULT_AUTOPILOT, f"{type(err).__name__}: {err}")
                self.result.outcome = Outcome.FAILED
            finally:
                if camera is not None:
                    camera.close()
                if self.mesh is not None:
                    self._log_mesh()
                    self.mesh.close()
            self.result.t_s = self.result.t_s or self.t_s
            self.result.explored_cells = len(self.explored)
            self.result.faults += [f"flight log: {n} {kind} error(s)" for kind, n in flog.faults.items()]
            self.notifier.stopping(f"{self.result.outcome} after {self.result.steps} steps")
            log.info("mission ended: %s at t = %.1f s after %d steps, %d cells explored", self.result.outcome,
                     self.t_s, self.result.steps, self.result.explored_cells)
        return self.result

    async def _fly(self, camera: object | None) -> None:
        cfg, link = self.cfg, self.link
        self.camera = camera
        log.info("connected to autopilot sysid %d on %s", link.autopilot_sysid, cfg.autopilot.url)
        self.notifier.ready(f"connected to autopilot sysid {link.autopilot_sysid} on {cfg.autopilot.url}")
        await link.wait_ready()
        if camera is not None:
            camera.read(timeout_s=0.0)  # connect now: the harness renders frames for connected clients only
        await self._detect_clock()
        if link.armed:  # e.g. the watchdog restarted this process in flight: do not start a new mission
            self._fault("armed at start", "the autopilot is already armed (a restart in flight?): landing")
            await link.land()
            await self._wait_state(lambda: not link.armed, 60.0, None)
            raise _Fault(Outcome.FAILED, "landed instead of starting a mission in flight")
        self.policy = self.make_policy()
        if self.team_cells:
            self.policy.apply_peer_cells(self.team_cells)
        altitude = cfg.mission.search_altitude_m
        self._enter("take-off")
        await link.arm_and_take_off(altitude)
        climbed = lambda: self._odom_alt() > altitude - 0.15  # noqa: E731
        if await self._wait_state(climbed, 30.0, "take-off", guarded=True):
            await self._hold(climbed, 30.0, altitude_m=altitude)  # the reflex took over: climb on in offboard
        else:
            await self._start_offboard()
        # initialise localisation over the start, holding the odometry point where the climb ended (an estimate
        # that converges by metres must not move the airframe; module companion.reference)
        self._enter("init hover")
        await self._hold(lambda: False, cfg.mission.hover_init_s, altitude_m=altitude)
        self._enter("search")
        while not await self._manoeuvre():
            pass
        self.result.t_s = self.t_s  # the search ends here; landing follows
        if self.mesh is not None:
            if self.result.outcome in (Outcome.FOUND, Outcome.FOUND_BY_PEER):  # hold until the team has heard
                self._enter("ack hold")
                await self._hold(lambda: self.mesh.detection_acked or not self.mesh.live_peers(),
                                 self.cfg.mesh.ack_wait_s)
            self.mesh.end_mission()
        self._enter("landing")
        spot = await self._to_clear_floor(await self._to_landing_spot())
        await self._lower_to(LANDING_HANDOVER_ALTITUDE_M, spot)
        self.notifier.status("landing")
        for _ in range(LAND_ATTEMPTS):
            try:
                await link.land()
            except Exception as err:  # e.g. DENIED after a crash: report, do not die
                self._fault("land", str(err))
                return
            if not await self._wait_state(lambda: not link.armed, 60.0, None, guarded=True):
                return
        self._fault("land", f"the reflex interrupted the landing {LAND_ATTEMPTS} times: hovering for the failsafe")

    async def _manoeuvre(self) -> bool:
        """One decision and its execution over t_f; True when the mission is over.

        The reflex first, else the policy on the estimate (and its uncertainty), then
        :meth:`_fly_action` flies the action in the odometry frame while the camera looks.
        """
        m = self.cfg.mission
        if self.t_s >= m.t_max_s:
            self.result.outcome = Outcome.NOT_FOUND
            return True
        if self.policy.done:
            self.result.outcome = Outcome.POLICY_DONE
            return True
        if self._peer_found():
            return True
        reflex = self._reflex()
        if reflex:
            action = reflex.action
        else:
            action = self.policy.decide(self._pose(), pose_sigma_m=self._sigma_max_m())
            self.flog.planner(self.t_s, self.policy.statistics())

        def look() -> bool:
            found = self._look(self.camera)
            self.policy.observe(self.explored, found)
            return found or self._peer_found()

        return await self._fly_action(action, reflex, look)

    async def _fly_action(self, action: Action, reflex: _Reflex | None,
                          each_step: Callable[[], bool] | None = None) -> bool:
        """Fly one action over t_f in the odometry frame; True as soon as ``each_step()`` (after every
        setpoint period) says the mission is over.

        The action's target is the odometry pose the plan starts from (:meth:`_plan_start`) moved by the
        action's body displacement, fixed when it is chosen, and flown as a reference with a velocity
        feed-forward (:func:`companion.actions.action_reference`) through :class:`ReferenceLimiter`. The
        estimate does not enter: a relocalisation changes the next decision, not this one. The reflex is
        checked on every ranger set: a ranger reflex pre-empts the action (and a peer's avoidance, whose
        move may head for a wall), a peer's avoidance pre-empts only the policy; the pre-empting action
        starts its own reference.
        """
        m = self.cfg.mission
        start, velocity = self._plan_start(from_odometry=reflex is not None)
        target = self._target(start, action, "reflex" if reflex else "policy", reflex.reason if reflex else "")
        push = self._push(start, target, reflex)
        n_sub = max(1, round(m.t_f_s * m.setpoint_hz))
        dt, k0 = m.t_f_s / n_sub, 0
        for k in range(n_sub):
            self._check_armed()
            ref, ref_velocity = action_reference(start, target, velocity, m.t_f_s, (k + 1 - k0) * dt, m.brake_m_s2)
            ref_velocity = (ref_velocity[0] + push[0], ref_velocity[1] + push[1], ref_velocity[2])
            await self._send_reference(ref, self._with_shift_rate(ref_velocity, dt), dt)
            await self._step(dt)
            moved = (self._shift_m[0] + push[0] * dt, self._shift_m[1] + push[1] * dt)
            start, target = (_shifted(p, moved) for p in (start, target))
            if each_step is not None and each_step():
                return True
            if reflex is None or reflex.from_peer:
                new = self._reflex(with_peers=reflex is None)
                if new is not None:
                    reflex, k0 = new, k + 1
                    start, velocity = self._plan_start(from_odometry=True)
                    target = self._target(start, new.action, "reflex", new.reason)
                    push = self._push(start, target, reflex)
        return False

    def _reflex(self, with_peers: bool = True) -> _Reflex | None:
        """The avoidance the reflex calls for, from the raw rangers first, then (``with_peers``) the peers' shared
        positions; never from the estimate, in every phase of flight.

        The closing speed along each beam is the larger of the range rate and the commanded reference's speed
        towards it (the companion knows what it commands; a range rate misses a fast approach it takes for a
        beam's jump). The down ranger fires only on something above the floor (:data:`FLOOR_TOLERANCE_M`): the
        floor is meant to be near at take-off and landing, furniture under a descent is not.

        Peers: two UAVs closer than ``mesh.peer_safety_m`` resolve it by one rule both apply
        (:func:`peer_avoidance_action`): they part vertically, the higher index up and the lower down (a move
        that would meet the map becomes a hover). A lost peer is avoided at its last position (its autopilot's
        failsafe holds it there, then lands), horizontally.
        """
        m = self.cfg.mission
        ranges = self._ranges.copy()
        if not ranges[_DOWN] < self._odom_alt() - FLOOR_TOLERANCE_M:
            ranges[_DOWN] = np.nan  # the floor itself (take-off, landing): only something standing on it fires
        closing = np.maximum(self._closing.speeds_m_s, self._commanded_closing_m_s())
        action = avoidance_action(ranges, m.d_c_m, closing, m.reflex_latency_s, m.brake_m_s2)
        if action is not None:
            beam = [a for a, _ in AVOIDANCE_ACTIONS].index(action)
            return _Reflex(Action(action.lower()), f"ranges {np.round(self._ranges, 2).tolist()}", False,
                           float(self._closing.speeds_m_s[beam]))
        if self.mesh is None or not with_peers:
            return None
        pose = self._pose()
        peer_table = self.mesh.peers()
        peers = {pid: (p.latest.x_m, p.latest.y_m, p.latest.altitude_m)
                 for pid, p in peer_table.items() if p.latest is not None}
        m = self.cfg.mission
        hit = peer_avoidance_action(pose.x_m, pose.y_m, pose.z_m, pose.yaw_rad, peers, self.cfg.mesh.peer_safety_m,
                                    self.cfg.mesh.peer_altitude_band_m, own_id=self.cfg.uav.index,
                                    live_ids={pid for pid, p in peer_table.items() if p.live},
                                    altitude_band_m=(m.min_altitude_m, m.max_altitude_m),
                                    climb_m=self.speeds.v_z_m_s * self.speeds.t_f_s)
        if hit is None:
            return None
        px, py, _ = peers[hit[1]]
        why = f"peer uav {hit[1]} at {math.hypot(px - pose.x_m, py - pose.y_m):.2f} m"
        action = Action(hit[0].lower())
        if action is Action.HOVER or self._move_clear(pose, action):
            return _Reflex(action, why, True)
        return _Reflex(Action.HOVER, f"{why}; its avoidance move would meet the map", True)

    @staticmethod
    def _push(start: Pose, target: Pose, reflex: _Reflex | None) -> tuple[float, float]:
        """A ranger reflex's extra velocity away from its obstacle (odometry frame, m/s): the speed the ranger saw it
        close with, along the avoidance move. The odometry does not see a creep (its own drift), so the move alone
        (0.4 m/s) only slowed a UAV creeping at 0.5 m/s towards a wall; with it the reference backs off faster
        than the creep, within the limiter's v_x."""
        if reflex is None or reflex.from_peer or reflex.closing_m_s <= 0.0:
            return 0.0, 0.0
        dx, dy = target.x_m - start.x_m, target.y_m - start.y_m
        n, v = math.hypot(dx, dy), min(reflex.closing_m_s, PUSH_MAX_M_S)
        return (0.0, 0.0) if n < 1e-6 else (v * dx / n, v * dy / n)

    def _commanded_closing_m_s(self) -> np.ndarray:
        """The commanded reference's speed towards each ranger's beam (forward, back, left, right; up and down 0),
        shape (6,), m/s, from the odometry frame's heading (the body axes do not drift)."""
        vx, vy = self._limiter.velocity_m_s
        psi = self._odom_pose().yaw_rad
        f = math.cos(psi) * vx + math.sin(psi) * vy
        left = -math.sin(psi) * vx + math.cos(psi) * vy
        return np.maximum(np.array([f, -f, left, -left, 0.0, 0.0]), 0.0)

    def _move_clear(self, pose: Pose, action: Action) -> bool:
        """Whether ``action``'s straight path from ``pose``, and on by its braking distance ``v^2 / (2 a)``, keeps
        ``min(PEER_MOVE_RADIUS_M + 2 sigma_max, PEER_MOVE_MAX_M)`` from the map."""
        target = apply_action(pose, action, self.speeds)
        d = np.array([target.x_m - pose.x_m, target.y_m - pose.y_m, target.z_m - pose.z_m])
        length_m = float(np.linalg.norm(d))
        if length_m < 1e-6:
            return True
        speed = length_m / self.speeds.t_f_s
        a = np.array([pose.x_m, pose.y_m, pose.z_m])
        end = a + d * (1.0 + speed * speed / (2.0 * self.cfg.mission.brake_m_s2) / length_m)
        return self.clearance.segment_free(a, end, min(PEER_MOVE_RADIUS_M + 2.0 * self._sigma_max_m(), PEER_MOVE_MAX_M))

    def _sigma_max_m(self) -> float:
        """The estimate's largest position standard deviation (its x, y covariance's largest eigenvalue), m."""
        return math.sqrt(float(np.linalg.eigvalsh(self.ekf.covariance[:2, :2])[-1]))

    def _peer_found(self) -> bool:
        """A peer's detection heard over the mesh ends this UAV's search."""
        det = self.mesh.team_detection if self.mesh is not None else None
        if det is None or det[0] == self.cfg.uav.index:
            return False
        self.result.outcome = Outcome.FOUND_BY_PEER
        self.result.found_by, self.result.target_xy_m = det[0], (det[1], det[2])
        log.info("target found by uav %d at (%.2f, %.2f) m (heard over the mesh)", *det)
        return True

    async def _hold(self, done: Callable[[], bool], limit_s: float, at: Pose | None = None,
                    altitude_m: float | None = None) -> None:
        """Hover, or move to the world point ``at``, until ``done()`` or ``limit_s``; the reflex guards it.

        A hover holds the odometry point where it began (:meth:`_plan_start`), at ``altitude_m`` when given:
        the estimate does not move it. A move maps ``at`` into the odometry frame through the estimate once
        per t_f (the plan) and the reference travels there within the speeds (:class:`ReferenceLimiter`).
        When the reflex fires, its avoidance is flown (:meth:`_fly_action`) and a hover then holds where
        that left the UAV.
        """
        m = self.cfg.mission
        t_end, dt = self.t_s + limit_s, 1.0 / m.setpoint_hz
        goal, next_plan_s = None, self.t_s
        while not done() and self.t_s < t_end - 1e-6:
            self._check_armed()
            reflex = self._reflex()
            if reflex is not None:
                await self._fly_action(reflex.action, reflex)
                goal, next_plan_s = None, self.t_s
                continue
            if at is not None and self.t_s >= next_plan_s - 1e-9:
                goal, next_plan_s = self._world_to_odom(at), self.t_s + m.t_f_s
            elif goal is None:
                here = self._plan_start()[0]
                goal = here if altitude_m is None else Pose(here.x_m, here.y_m, altitude_m, here.yaw_rad)
            await self._send_reference(goal, self._with_shift_rate((0.0, 0.0, 0.0), dt), dt)
            await self._step(dt)
            goal = _shifted(goal, self._shift_m)
            if self.camera is not None:  # keep the stream flowing (see _wait_state)
                self.camera.read(timeout_s=0.0)

    async def _to_landing_spot(self) -> Pose:
        """Move over clear floor first when furniture is under (or beside) the descent from here; returns the spot."""
        pose = self._pose()
        margin_m = min(LANDING_CLEARANCE_M + 2.0 * self._sigma_max_m(), 1.5)
        x, y = self.known_map.landing_spot(pose.x_m, pose.y_m, pose.z_m + 0.1, margin_m)
        spot = Pose(x, y, pose.z_m, pose.yaw_rad)
        if math.hypot(x - pose.x_m, y - pose.y_m) < 0.05:
            return spot
        log.info("landing spot: moving %.2f m to (%.2f, %.2f) m, clear of obstacles",
                 math.hypot(x - pose.x_m, y - pose.y_m), x, y)
        await self._fly_to(spot, 20.0)
        return spot

    async def _fly_to(self, point: Pose, limit_s: float) -> None:
        """Hold ``point`` until the estimate is within 0.15 m of it, or for ``limit_s``."""
        await self._hold(lambda: math.hypot(self._pose().x_m - point.x_m, self._pose().y_m - point.y_m) < 0.15,
                         limit_s, at=point)

    def _floor_below(self) -> bool:
        """The down ranger sees the floor, not furniture: it reads at least the autopilot's altitude above the
        take-off floor (less :data:`FLOOR_TOLERANCE_M`; a tilt only lengthens the reading). An autopilot whose
        height follows the terrain under it makes this always true, so the landing is then as without it."""
        down_m = self._ranges[_DOWN]
        return not math.isfinite(down_m) or down_m >= self._odom_alt() - FLOOR_TOLERANCE_M

    async def _to_clear_floor(self, spot: Pose) -> Pose:
        """Before landing, lower to :data:`LANDING_CHECK_ALTITUDE_M` over the spot and make sure the floor is under
        the UAV; if not (the estimate was off and the spot the
        map gave is over furniture, or the map lacks the furniture), try rings of points around, reachable in
        a straight line on the map, until the down ranger sees the floor, and land a little farther out (the
        edge crossed lies behind). Lands where it is, with a fault, when no point shows the floor. Returns the
        point to land at."""
        here = await self._lower_to(LANDING_CHECK_ALTITUDE_M, spot)  # first: the autopilot's descent drifts
        if self._floor_below():
            return here
        log.info("landing: something %.2f m under the UAV, probing for clear floor",
                 self._odom_alt() - float(self._ranges[_DOWN]))
        for radius_m in FLOOR_PROBE_RINGS_M:
            for k in range(FLOOR_PROBE_POINTS):
                a = here.yaw_rad + 2.0 * math.pi * k / FLOOR_PROBE_POINTS
                probe, beyond = (Pose(here.x_m + r * math.cos(a), here.y_m + r * math.sin(a), here.z_m, here.yaw_rad)
                                 for r in (radius_m, radius_m + FLOOR_EDGE_MARGIN_M))
                if not self.clearance.segment_free((here.x_m, here.y_m, here.z_m),
                                                   (beyond.x_m, beyond.y_m, beyond.z_m), LANDING_CLEARANCE_M / 2.0):
                    continue
                if await self._floor_at(probe) and await self._floor_at(beyond):
                    log.info("landing: clear floor at (%.2f, %.2f) m", beyond.x_m, beyond.y_m)
                    return beyond
        self._fault("landing", "no clear floor found around the landing spot: landing where the UAV is")
        return self._pose()

    async def _lower_to(self, altitude_m: float, over: Pose) -> Pose:
        """Descend to ``altitude_m`` (by the autopilot's altitude, 10 s at most) over the point ``over``, held
        through the estimate; returns the point held."""
        here = Pose(over.x_m, over.y_m, min(self._pose().z_m, altitude_m), over.yaw_rad)
        await self._hold(lambda: self._odom_alt() < altitude_m + 0.1, 10.0, at=here)
        return here

    async def _floor_at(self, point: Pose) -> bool:
        """Fly to ``point`` (within 0.15 m by the estimate, 8 s at most), dwell for fresh ranger sets, and
        tell whether the floor is below (:meth:`_floor_below`)."""
        await self._fly_to(point, 8.0)
        await self._hold(lambda: False, 0.3, at=point)
        return self._floor_below()

    def _target(self, pose: Pose, action: Action, source: str, reason: str = "") -> Pose:
        """Log the action and return its world target (altitude kept inside the configured band)."""
        m = self.cfg.mission
        t = apply_action(pose, action, self.speeds)
        self.result.steps += 1
        self.flog.action(self.t_s, self.result.steps, action.value, source, reason)
        return Pose(t.x_m, t.y_m, min(max(t.z_m, m.min_altitude_m), m.max_altitude_m), t.yaw_rad)

    # ------------------------------------------------------------------ clock
    async def _detect_clock(self) -> None:
        mode = self.cfg.clock.mode
        if mode == "realtime":
            self.lockstep = False
        else:
            self._seq += 1
            self.lockstep = await self.link.commit_step(self.cfg.mission.t_f_s, self._seq)
            self._clock_s = self.cfg.mission.t_f_s
            if mode == "lockstep" and not self.lockstep:
                raise _Fault(Outcome.FAILED,
                             self._fault("clock", "lockstep requested but the autopilot does not support it"))
        log.info("clock: %s", "lockstep (simulated time)" if self.lockstep else "realtime")
        self._clock_started = True
        self._next_wall = self._t0_wall = time.monotonic()
        self._ingest()

    async def _step(self, duration_s: float | None = None) -> None:
        """One step: commit it (lockstep) or wait for its end (realtime); then fuse what arrived."""
        dt = self.cfg.mission.t_f_s if duration_s is None else duration_s
        self.notifier.watchdog()
        if self.lockstep:
            self._seq += 1
            try:
                await self.link.commit_step(dt, self._seq)
            except LinkError as err:
                await self._link_lost(str(err))
            self._clock_s += dt
            await self._telemetry_until(self._clock_s)
        else:
            self._next_wall = max(self._next_wall + dt, time.monotonic() - dt)  # late: no burst of missed steps
            await asyncio.sleep(max(0.0, self._next_wall - time.monotonic()))
            if not self.link.link_alive(self.cfg.autopilot.link_loss_timeout_s):
                await self._link_lost("no telemetry")
                self._next_wall = time.monotonic()  # the clock goes on from now, not from before the loss
        self._ingest()
        self._track_estimate(dt)
        self._share()

    async def _telemetry_until(self, t_s: float) -> None:
        """Lockstep: wait until the step's last odometry, attitude and ranger samples are all in.

        MAVSDK hands each stream and the step's ACK to Python through separate subscriptions, so the ACK
        can overtake the last samples of any stream; fusing a step only once every stream's last sample is
        there keeps a seed's mission the same. The harness sends odometry and attitude at
        :data:`~companion.protocol.ODOMETRY_HZ` and :data:`~companion.protocol.ATTITUDE_HZ` and the rangers at
        :data:`~companion.protocol.RANGER_HZ` of simulated time. A wall-time limit (:data:`LOCKSTEP_WAIT_S`)
        guards against a harness that stopped sending; running past it is a fault (the step may then differ between
        runs). What arrived is checked once more at the limit, so a process stopped while it waited is not a fault by
        itself.
        """
        q = self.link.q
        deadline = time.monotonic() + LOCKSTEP_WAIT_S
        while True:
            odom_in = bool(q.odometry) and q.odometry[-1].t_s > t_s - 1.0 / ODOMETRY_HZ - 0.005  # the last one
            att_in = bool(q.attitude) and q.attitude[-1].t_s > t_s - 1.0 / ATTITUDE_HZ - 0.005
            rangers_in = len(q.rangers) >= 6 and q.rangers[-6].t_s == q.rangers[-1].t_s > t_s - 1.0 / RANGER_HZ - 0.005
            if odom_in and att_in and rangers_in:
                return
            if time.monotonic() >= deadline:
                break
            await asyncio.sleep(0.0005)
        missing = [name for name, arrived in (("odometry", odom_in), ("attitude", att_in), ("rangers", rangers_in))
                   if not arrived]
        self._fault(FAULT_LOCKSTEP_WAIT, f"step ending at t={t_s:.2f} s ran past its telemetry wait "
                    f"({LOCKSTEP_WAIT_S:g} s): {', '.join(missing)} incomplete")

    async def _wait_state(self, done: Callable[[], bool], limit_s: float, what: str | None,
                          guarded: bool = False) -> bool:
        """Step (in 0.1 s steps) until ``done()`` or ``limit_s`` of mission time; a fault if ``what``.

        ``guarded`` (the autopilot's own take-off and landing): once airborne, the reflex is checked on every
        step, and when it fires the companion takes over in OFFBOARD and flies the avoidance. Returns True
        when it did (the UAV is then in OFFBOARD where the avoidance left it), False otherwise.
        """
        t_end = self.t_s + limit_s
        while not done():
            if self.t_s >= t_end - 1e-6:
                if what is not None:
                    raise _Fault(Outcome.FAILED, self._fault(what, f"not done within {limit_s:g} s"))
                return False
            await self._step(min(0.1, self.cfg.mission.t_f_s))
            if self.camera is not None:  # keep the stream flowing: the harness skips frames a full client cannot take
                self.camera.read(timeout_s=0.0)
            if guarded and self.link.armed and self._odom_alt() > REFLEX_MIN_ALTITUDE_M and not done():
                reflex = self._reflex()
                if reflex is not None:
                    log.info("reflex during %s: %s (%s), taking over in offboard", self.phase,
                             reflex.action.value, reflex.reason)
                    await self._start_offboard()
                    await self._fly_action(reflex.action, reflex)
                    return True
        return False

    async def _link_lost(self, detail: str) -> None:
        ap = self.cfg.autopilot
        self._fault("link lost", detail)
        if ap.on_link_loss == "exit":
            raise _Fault(Outcome.LINK_LOST, "exiting as configured (autopilot.on_link_loss = exit)")
        deadline = time.monotonic() + ap.reconnect_wait_s
        self.notifier.status(f"link lost ({detail}), waiting up to {ap.reconnect_wait_s:g} s")
        while time.monotonic() < deadline:
            self.notifier.watchdog()
            await asyncio.sleep(0.2)
            if self.link.link_alive(ap.link_loss_timeout_s):
                self._fault("link back", "telemetry resumed; the autopilot's failsafe may have changed mode")
                if self.lockstep:
                    return
                await self._start_offboard()
                return
        raise _Fault(Outcome.LINK_LOST, f"no link for {ap.reconnect_wait_s:g} s")

    # ------------------------------------------------------------------ sensing
    def _ingest(self) -> None:
        """Feed queued telemetry to the EKF in time order; log pose, rangers and the EKF state."""
        odometry, attitude, rangers, texts = self.link.drain()
        for text in texts:
            log.info("autopilot: %s", text)
        att = iter(attitude)
        next_att = next(att, None)
        ranger_sets = self._group_rangers(rangers)
        events: list[tuple[float, int, object]] = [(o.t_s, 0, o) for o in odometry]
        events += [(t, 1, r) for t, r in ranger_sets]
        for t, kind, item in sorted(events, key=lambda e: (e[0], e[1])):
            while next_att is not None and next_att.t_s <= t:
                self._attitude = (next_att.roll_rad, next_att.pitch_rad, next_att.yaw_ned_rad)
                next_att = next(att, None)
            if self.lockstep:
                self.t_s = max(self.t_s, t)
            if kind == 0:
                o = item
                self._last_odom = o
                in_air = self._odom_alt() > 0.05  # from the sample itself: heartbeats (armed) run on wall time
                self.ekf.predict_odometry(o.t_s, o.n_m, o.e_m, self._attitude[2], in_air, odom_d_m=o.d_m)
            else:
                self._closing.update(t, item)
                self._ranges = item
                upd = self.ekf.update_rangers(t, item, self._attitude[0], self._attitude[1])
                x, y, z, yaw = self.ekf.pose
                self.flog.rangers(t, item)
                self.flog.pose(t, x, y, z, yaw, self.ekf.covariance)
                self.flog.ekf(t, {"x_m": x, "y_m": y, "z_m": z, "yaw_rad": yaw,
                                  "covariance": self.ekf.covariance.tolist(),
                                  "innovations": [_innovation(i) for i in getattr(upd, "innovations", ())]})
        while next_att is not None:
            self._attitude = (next_att.roll_rad, next_att.pitch_rad, next_att.yaw_ned_rad)
            next_att = next(att, None)
        if not self.lockstep:
            self.t_s = time.monotonic() - self._t0_wall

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

    def _odom_alt(self) -> float:
        return -self._last_odom.d_m if self._last_odom is not None else 0.0

    def _pose(self) -> Pose:
        """The pose flown on: x, y, yaw from the EKF; z the autopilot's own altitude above the take-off floor.

        The autopilot's altitude comes from its downward laser and does not drift (the paper takes it as
        exact). Taking z from there, rather than from the EKF's down-ranger-versus-map altitude, keeps a wrong
        x, y estimate over furniture from also commanding a wrong height.
        """
        x, y, _, yaw = self.ekf.pose
        return Pose(x, y, self._odom_alt(), yaw)

    def _look(self, camera: object | None) -> bool:
        """Newest camera frame: the target's tag? And which cells did the camera really see?"""
        if camera is None:
            return False
        frame = self._frame(camera)
        if frame is None:
            return False
        x, y, z, yaw = self.ekf.pose  # z: the camera's height over the floor from the down ranger
        cam_pose = CameraPose(x, y, z, self._attitude[0], self._attitude[1], yaw)
        cells = footprint_cells(cam_pose, frame.intrinsics, self.grid, self.known_map)
        new = set(int(c) for c in cells) - self.explored
        self.explored |= new
        if new:
            self._latest_cell = max(new)
            self.flog.explored(self.t_s, (self.grid.n_rows, self.grid.n_cols), self.grid.cell_size_m,
                               (self.scenario.hall.x_min_m, self.scenario.hall.y_min_m), sorted(self.explored))
        self.flog.camera_jpeg(self.t_s, frame.image)
        for det in self.detector.detect(frame.image):
            fix = tag_world_position(det, cam_pose, frame.intrinsics, self.ekf.covariance)
            if fix is None:
                continue
            tx, ty = float(fix.xy_m[0]), float(fix.xy_m[1])
            cell = self.grid.cell_id(tx, ty)
            if cell < 0 or not self.grid.searchable[cell]:  # the tag lies on searchable floor: a lost estimate
                self._fault("detection", f"tag {det.tag_id} placed at ({tx:.2f}, {ty:.2f}) m, off the searchable "
                            "floor: the pose estimate is off, not reported")
                continue
            self.flog.detection(self.t_s, det.tag_id, tx, ty, fix.cov_xy_m2)
            log.info("target tag %d found at (%.2f, %.2f) m", det.tag_id, tx, ty)
            self.result.outcome = Outcome.FOUND
            self.result.target_xy_m = (tx, ty)
            self.result.target_tag_id = det.tag_id
            self.result.found_by = self.cfg.uav.index
            self._publish()  # at once; the link repeats it until every live peer has acknowledged
            return True
        return False

    def _frame(self, camera: object) -> object | None:
        """The newest camera frame. In lockstep, the one the harness rendered at the end of the step just
        simulated (waiting up to :data:`LOCKSTEP_WAIT_S` for it, else a fault and the newest older one), so that the
        same seed sees the same frames."""
        if not self.lockstep:
            return camera.read(timeout_s=0.0)
        frame, deadline = None, time.monotonic() + LOCKSTEP_WAIT_S
        while True:
            newer = camera.read(timeout_s=max(0.0, deadline - time.monotonic()))
            frame = newer or frame
            if frame is not None and frame.t_s >= self._clock_s - 0.05:
                return frame
            if time.monotonic() >= deadline:
                break
        self._fault(FAULT_LOCKSTEP_WAIT, f"step ending at t={self._clock_s:.2f} s ran past its camera wait "
                    f"({LOCKSTEP_WAIT_S:g} s): no frame of the step")
        return frame

    # ------------------------------------------------------------------ sharing
    def _share(self) -> None:
        """After each step: read the peers' messages, apply what they confirmed, publish every t_f."""
        if self.mesh is None:
            return
        self.mesh.poll()
        informed = self.cfg.planner.strategy == Strategy.INFORMED
        for cells in self.mesh.take_confirmed().values():
            if informed:
                new = set(cells) - self.team_cells - self.explored
                self.team_cells |= new
                if new and self.policy is not None:  # before take-off they wait in team_cells
                    self.policy.apply_peer_cells(new)
        if self.t_s >= self._next_publish_s - 1e-9:
            self._publish()
            self._log_mesh()
            self._next_publish_s = self.t_s + self.cfg.mission.t_f_s

    def _publish(self) -> None:
        """Publish this UAV's observation: explored cells (and the team's, when informed), pose, target."""
        if self.mesh is None:
            return
        x, y, _, _ = self.ekf.pose
        r = self.result
        found = r.outcome == Outcome.FOUND and r.target_xy_m is not None
        latest = self._latest_cell
        message = self.mesh.make_message(
            explored=frozenset(self.explored | self.team_cells), target_detected=found,
            target_x_m=r.target_xy_m[0] if found else 0.0, target_y_m=r.target_xy_m[1] if found else 0.0,
            detector_id=self.cfg.uav.index if found else None, latest_cell=latest,
            explorer_id=None if latest is None else self.cfg.uav.index,
            x_m=x, y_m=y, altitude_m=self._odom_alt())
        self.mesh.publish(message)

    def _log_mesh(self) -> None:
        mesh = self.mesh
        assert mesh is not None
        self.flog.mesh(self.t_s, {
            "counters": mesh.counters.as_dict(),
            "peers": {str(pid): {"live": p.live, "last_heard_s": p.last_heard_s, "messages": p.messages}
                      for pid, p in mesh.peers().items()},
            "applied_cells": len(self.team_cells), "team_detection": mesh.team_detection})

    # ------------------------------------------------------------------ acting
    def _odom_pose(self) -> Pose:
        """The autopilot's odometry pose written as ENU (x east, y north, z altitude, the ENU yaw of its heading):
        the frame every reference is flown in (:mod:`companion.reference`)."""
        o = self._last_odom
        if o is None:
            return Pose(0.0, 0.0, 0.0, 0.0)
        return Pose(o.e_m, o.n_m, -o.d_m, yaw_ned_to_enu(self._attitude[2]))

    def _world_to_odom(self, point: Pose) -> Pose:
        r"""A world point in the odometry frame, through the estimate now (for a move to a world point only).

        With the estimate (x, y, psi) and the odometry pose (x_o, y_o, psi_o) at the same instant, the odometry
        frame is the world turned by :math:`\delta = \psi_o - \psi`::

            p_o = (x_o, y_o) + R(delta) (p - (x, y)),   psi_p,o = psi_p + delta,   z unchanged (not drifted)
        """
        est, odo = self._pose(), self._odom_pose()
        delta = wrap_pi(odo.yaw_rad - est.yaw_rad)
        c, s = math.cos(delta), math.sin(delta)
        dx, dy = point.x_m - est.x_m, point.y_m - est.y_m
        return Pose(odo.x_m + c * dx - s * dy, odo.y_m + s * dx + c * dy, point.z_m, wrap_pi(point.yaw_rad + delta))

    def _plan_start(self, from_odometry: bool = False) -> tuple[Pose, tuple[float, float, float]]:
        """Where the next action starts (odometry frame) and with what velocity: the last reference while the UAV
        tracks it (within :data:`PLAN_TRACK_M`), so that a string of actions flies as one smooth reference;
        else, and always for an avoidance (``from_odometry``: the reference may lie towards what is avoided),
        where the odometry is, at its velocity."""
        odo, ref = self._odom_pose(), self._limiter.last
        near = ref is not None and math.dist((ref.x_m, ref.y_m, ref.z_m), (odo.x_m, odo.y_m, odo.z_m)) <= PLAN_TRACK_M
        if near and not from_odometry:
            return ref, (*self._limiter.velocity_m_s, 0.0)
        o = self._last_odom
        velocity = (o.ve_m_s, o.vn_m_s, -o.vd_m_s) if o is not None else (0.0, 0.0, 0.0)
        self._limiter.reset(odo, velocity[:2])
        return odo, velocity

    async def _send_reference(self, ref: Pose, velocity_m_s: tuple[float, float, float] | None, dt_s: float) -> None:
        """Send an odometry-frame reference (and feed-forward) through the limiter, as local NED."""
        if self._last_odom is None:
            return
        out = self._limiter.limit(ref, velocity_m_s, dt_s)
        p, v = out.pose, out.velocity_m_s
        vel_ned = (v[1], v[0], -v[2]) if velocity_m_s is not None else None
        await self.link.set_position_ned(p.y_m, p.x_m, -p.z_m, yaw_enu_to_ned(p.yaw_rad), vel_ned)

    def _track_estimate(self, dt_s: float) -> None:
        r"""After a step: how far the plan moves (odometry frame) to follow the estimate's latest correction.

        The estimate moved by :math:`\Delta\hat p` and the odometry by :math:`\Delta p_o` over the step; what the
        odometry did not see is the estimate's correction, which in the odometry frame (turned by delta) is::

            c = (p_o' - p_o) - R(delta') (p' - p)

        A small one of a converged estimate (``|c| <= CORRECTION_JUMP_M``, sigma <= :data:`CORRECTION_SIGMA_M`: the
        rangers pulling the estimate back as the odometry drifts) is queued and flown at most v_x (the reference's
        own limit; 0.4 m/s lagged behind the paper's drift), with its rate as a feed-forward, so the airframe stays
        where the estimate says without a dash; any other (a relocalisation, an estimate still converging) is
        dropped with what was queued, and moves only the next plan (the next decision, the next world target). Sets
        ``_shift_m`` for the step.
        """
        est, odo = self._pose(), self._odom_pose()
        prev, self._mapping = self._mapping, (est, odo)
        self._shift_m = (0.0, 0.0)
        if prev is None or self._last_odom is None:
            return
        delta = wrap_pi(odo.yaw_rad - est.yaw_rad)
        c, s = math.cos(delta), math.sin(delta)
        ex, ey = est.x_m - prev[0].x_m, est.y_m - prev[0].y_m
        cx = (odo.x_m - prev[1].x_m) - (c * ex - s * ey)
        cy = (odo.y_m - prev[1].y_m) - (s * ex + c * ey)
        if math.hypot(cx, cy) > CORRECTION_JUMP_M or self._sigma_max_m() > CORRECTION_SIGMA_M:
            self._pending_m = (0.0, 0.0)
            return
        px, py = self._pending_m[0] + cx, self._pending_m[1] + cy
        n, step = math.hypot(px, py), self.speeds.v_x_m_s * dt_s
        k = 1.0 if n <= step else step / n
        self._shift_m = (px * k, py * k)
        self._pending_m = (px - self._shift_m[0], py - self._shift_m[1])
        self._limiter.shift(*self._shift_m)

    def _with_shift_rate(self, velocity_m_s: tuple[float, float, float], dt_s: float) -> tuple[float, float, float]:
        """A feed-forward plus the rate at which the last step's correction moved the plan (so that the position
        loop does not lag behind a drift being flown out)."""
        return velocity_m_s[0] + self._shift_m[0] / dt_s, velocity_m_s[1] + self._shift_m[1] / dt_s, velocity_m_s[2]

    def _check_armed(self) -> None:
        if not self.link.armed:
            raise _Fault(Outcome.CRASHED, self._fault("disarmed in flight", "the autopilot disarmed (collision?)"))

    async def _start_offboard(self) -> None:
        """Stream the odometry pose as a setpoint (the limiter starts there at rest), then OFFBOARD, retrying with
        backoff."""
        ap = self.cfg.autopilot
        here = self._odom_pose()
        self._limiter.reset(here)
        self._pending_m = (0.0, 0.0)
        await self._send_reference(here, None, 0.0)
        await asyncio.sleep(ap.setpoint_stream_lead_s)  # PX4: the stream must live before the switch (wall)
        backoff = ap.offboard_retry_backoff_s
        for attempt in range(1, ap.offboard_retry_max + 1):
            self.notifier.watchdog()
            try:
                await self.link.start_offboard()
                log.info("offboard started")
                return
            except Exception as err:  # OffboardError from MAVSDK: report and retry
                self._fault("offboard", f"attempt {attempt} refused: {err}")
                await asyncio.sleep(backoff)
                backoff *= 2
        raise _Fault(Outcome.FAILED, self._fault("offboard", f"refused {ap.offboard_retry_max} times"))

    def _enter(self, phase: str) -> None:
        """Enter a flight phase (:data:`companion.flightlog.PHASES`): logged, and what the reflex reports."""
        self.phase = phase
        self.flog.phase(self.t_s, phase)
        log.info("phase: %s", phase)

    def _on_compile(self, name: str, duration_s: float) -> None:
        """A numba compilation (:class:`CompileWatch`): a fault once the clock runs, since it stalled a step."""
        if self._clock_started:
            self._fault(FAULT_COMPILED_IN_FLIGHT, f"{name} compiled at t={self.t_s:.1f} s, after the clock started "
                        f"({duration_s:.1f} s)")

    def _fault(self, kind: str, detail: str) -> str:
        text = f"{kind}: {detail}"
        log.warning(text)
        self.result.faults.append(text)
        if hasattr(self, "flog"):
            self.flog.fault(self.t_s, kind, detail)
        return text


def _shifted(p: Pose, d_m: tuple[float, float]) -> Pose:
    return Pose(p.x_m + d_m[0], p.y_m + d_m[1], p.z_m, p.yaw_rad)


def _innovation(i: object) -> dict[str, object]:
    keys = ("measured_m", "predicted_m", "innovation_m", "s_m2", "status")
    return {k: (getattr(i, k) if not isinstance(getattr(i, k, None), float) or math.isfinite(getattr(i, k))
                else None) for k in keys if hasattr(i, k)}


def _default_localiser(cfg: CompanionConfig, known_map: KnownMap, start: StartPose) -> RangerEkf:
    loc = cfg.localisation
    return RangerEkf(known_map, (start.x_m, start.y_m), start.yaw_rad,
                     config=EkfConfig(initial_sigma_m=loc.initial_sigma_m,
                                      initial_yaw_sigma_deg=loc.initial_yaw_sigma_deg,
                                      drift_sigma_m_per_sqrt_s=loc.odom_drift_sigma_m,
                                      drift_yaw_sigma_deg_per_sqrt_s=loc.odom_drift_yaw_sigma_deg,
                                      range_sigma_m=loc.ranger_sigma_m, gate_sigma=loc.gate_sigma,
                                      max_range_m=loc.ranger_max_m))


def _default_link(cfg: CompanionConfig) -> MavsdkLink:
    ap = cfg.autopilot
    return MavsdkLink(ap.url, cfg.uav.sysid, ap.mavsdk_compid, ap.connect_timeout_s)


def _default_camera(cfg: CompanionConfig, intrinsics: CameraIntrinsics) -> object | None:
    cam = cfg.camera
    if cam.source == "none":
        return None
    if cam.source == "sim":
        return SimCameraSource(cam.host, cam.port, intrinsics)
    return VideoCaptureSource(cam.device, intrinsics)


def _default_mesh(cfg: CompanionConfig, grid_cells: int, clock: Callable[[], float]) -> MeshLink | None:
    return MeshLink.from_config(cfg, grid_cells=grid_cells, clock=clock) if cfg.mesh.enabled else None


def _default_log(cfg: CompanionConfig) -> FlightLog:
    from companion import __version__

    for old in prune_logs(cfg.log.dir, cfg.log.keep_n - 1, cfg.log.keep_gb):  # room for this mission
        log.info("log retention: removed %s", old)
    return FlightLog(cfg.log.dir, cfg.to_dict(), seed=cfg.mission.seed, version=__version__, uav_name=cfg.uav.name,
                     camera_jpeg_hz=cfg.log.camera_jpeg_hz, flush_s=cfg.log.flush_s)
