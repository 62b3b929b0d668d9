"""The mission loop: one decision every t_f, over small interfaces (link, localiser, camera, policy, log).

Phases (:data:`companion.flightlog.PHASES`): connect -> wait for a local position and armable -> arm, take off to
the search altitude -> stream setpoints, start OFFBOARD -> hover ``hover_init_s`` (localisation settles) -> every
step: fuse telemetry into the EKF, look for the tag, mark explored cells, pick an action (the avoidance reflex
first, then the policy on the estimate and its uncertainty), fly it -> land when the target is found (by this UAV
or, heard over the mesh, by a peer), the policy is done or t_max has passed. After a detection the UAV holds until
every live peer has acknowledged it (or ``mesh.ack_wait_s``), then lands.

The mission holds its parts and runs the phases over them: the world and components built from the configuration
(:mod:`companion.assembly`), the clock (:mod:`companion.clock`: lockstep or realtime, the same code on both), the
telemetry fused into the localiser and the camera's view (:mod:`companion.sensing`), the reference path
(:mod:`companion.tracking`) and the offboard control that streams it (:mod:`companion.offboard`), the avoidance
reflex (:mod:`companion.reflex`), the approach to a landing (:mod:`companion.landing`) and the mesh
(:mod:`companion.sharing`).

Safety: every reference is flown in the autopilot's odometry frame through the reference path: the estimate
chooses the action, the airframe flies the action's body displacement, so an estimate that jumps by metres never
becomes a dash. The reflex reads the raw rangers (and the peers' shared positions) at ``setpoint_hz`` in every
phase from take-off to touchdown, taking over from the autopilot's own take-off or landing in OFFBOARD when it
must.

Faults (link lost, offboard refused, a telemetry glitch) are logged to the console and the flight log,
and handled as configured: the autopilot's own failsafe holds or lands, the companion waits for the
link to return or exits. No fault raises out of :meth:`Mission.run`.

Start-up: the compiled code (the planner's numba kernels) is built, or loaded from numba's cache, before the
autopilot link opens (:meth:`Mission.warm_up`), so the companion's first heartbeat says it is ready to fly
(the harness counts its lockstep join time-out from it). Once the clock runs, a numba compilation is a fault of
the kind :data:`companion.flightlog.FAULT_COMPILED_IN_FLIGHT`, as is a step run past its lockstep wait: either
makes a lockstep mission unrepeatable (the harness marks it invalid).
"""

from __future__ import annotations

import contextlib
import logging
import math
import time
from collections.abc import Callable

import numpy as np

from companion.actions import Action, ActionSpeeds, CarriedMotion, Pose, action_reference, apply_action
from companion.assembly import (
    World,
    camera_intrinsics,
    default_camera,
    default_link,
    default_log,
    default_mesh,
    make_policy,
)
from companion.assembly import default_localiser as _default_localiser  # the name the tests import from here
from companion.clock import MissionClock
from companion.config import CompanionConfig, MissionConfig
from companion.flightlog import FAULT_AUTOPILOT, FAULT_CAMERA, FAULT_COMPILED_IN_FLIGHT, FAULT_MESH, FlightLog
from companion.jit import CompileWatch
from companion.landing import Landing
from companion.link import LinkError, LinkLost, MavsdkLink
from companion.localisation import Localiser
from companion.mesh_link import MeshLink, load_key
from companion.offboard import MissionAbort, Offboard
from companion.outcome import MissionResult, Outcome
from companion.policy import Policy
from companion.reflex import Avoidance, Reflex, push_m_s, shared_positions
from companion.sensing import Lookout, Telemetry
from companion.service import ServiceNotifier
from companion.sharing import Observation, Sharing
from companion.tracking import PlanTracker, shifted
from companion.vision import CameraIntrinsics
from companion.world import KnownMap, StartPose

__all__ = ["Mission", "MissionResult", "takeoff_slot"]
#: During the autopilot's own take-off and landing the reflex is armed above this altitude (odometry), m.
REFLEX_MIN_ALTITUDE_M = 0.1
#: The autopilot's landing is commanded again after the reflex interrupted it, at most this often.
LAND_ATTEMPTS = 3
log = logging.getLogger("companion.mission")


def takeoff_slot(index: int, team_size: int, m: MissionConfig) -> tuple[float, float]:
    r"""When UAV ``index`` of a team of ``team_size`` takes off after the first, and to which altitude, ``(s, m)``.

    The team leaves the start line one at a time and climbs to altitudes one step ``h`` apart, the first highest::

        delay_i = i * takeoff_stagger_s,    z_i = clip(z_s + h ((n - 1) / 2 - i), z_min, z_max)

    with ``z_s`` = ``search_altitude_m`` and the planner's band ``[z_min, z_max]``. A climbing UAV then passes only
    below the peers already hovering, and the init hovers are vertically parted while the estimates are still off
    by the start's N(0, 0.5 m), too far off for the peers' shared positions to part them (seen: two UAVs spawned
    1.25 m apart drifted together by 0.9 m during a common climb to 1.5 m and met at its top).
    """
    z = m.search_altitude_m + m.takeoff_altitude_step_m * ((team_size - 1) / 2.0 - index)
    return index * m.takeoff_stagger_s, min(max(z, m.min_altitude_m), m.max_altitude_m)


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

    The defaults are those of :mod:`companion.assembly`.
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
        self._link_factory = link_factory or default_link
        self._camera_factory = camera_factory or default_camera
        self._log_factory = log_factory or default_log
        self._mesh_factory = mesh_factory or default_mesh
        if config.mesh.enabled and config.mesh.key_file is not None:
            load_key(config.mesh.key_file)  # MeshKeyError: asked for the mesh and cannot have it, a config error
            if not config.mesh.mission_id:
                log.warning("mesh: no mesh.mission_id: a recording of an earlier mission under this key is told "
                            "apart only by its timestamps; set a new one for every mission (docs/DEPLOY.md)")
        self.world = World.from_config(config)
        self.speeds = ActionSpeeds.from_config(config)
        self.intrinsics = camera_intrinsics(config)
        self.ekf = (localiser_factory or _default_localiser)(config, self.world.known_map, self.world.start)
        self.lookout = Lookout(self.world.grid, self.world.known_map, self.world.scenario.hall, self.world.tag_ids,
                               self.fault)
        self.sharing = Sharing(config)
        self.camera: object | None = None
        self.policy: Policy | None = None  # built once the clock is known
        self.result = MissionResult(Outcome.FAILED)
        self.clock = MissionClock(self.fault)
        self._team_starts = self.world.scenario.starts_for(config.mesh.team_size)
        self.telemetry = Telemetry(self.ekf, config.localisation.ranger_max_m,
                                   math.radians(config.localisation.ranger_fov_deg) / 2.0, self._peer_positions)
        self.tracker = PlanTracker(self.speeds, config.mission.brake_m_s2)  # every reference sent
        self.reflex = Reflex(config, self.speeds, self.world.horizontal)
        self.landing = Landing(self, self.telemetry, self.world.known_map, self.world.clearance,
                               self.world.horizontal)
        self.phase = "take-off"  # the flight phase (companion.flightlog.PHASES)

    @property
    def t_s(self) -> float:
        """The mission time (:attr:`MissionClock.t_s`), s."""
        return self.clock.t_s

    def make_policy(self, episodes_per_step: int | None = None) -> Policy:
        """The configured policy (:func:`companion.assembly.make_policy`); built after the clock probe (ABT's budget
        depends on it). ``episodes_per_step`` overrides ``planner.episodes_per_step`` (and the time budget)."""
        return make_policy(self.cfg, self.world, self.speeds, self.clock.lockstep, episodes_per_step)

    def warm_up(self) -> float:
        """Build the compiled code of the mission (numba compiles it, or loads it from its cache) before any clock.

        A short decision of a throwaway policy from the start pose compiles the planner, and one query of each kind
        the map's ray and point kernels (:meth:`KnownMap.warm_up`: the EKF, the camera footprint, the landing spot).
        Returns the wall time, s.
        """
        t0 = time.monotonic()
        self.world.known_map.warm_up()
        s = self.world.start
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
                self.fault(FAULT_CAMERA, str(err))
                camera = None
            try:
                self.sharing.mesh = self._mesh_factory(self.cfg, self.world.grid.n_cells, lambda: self.t_s)
            except (OSError, ValueError) as err:  # no mesh: the UAV searches alone
                self.fault(FAULT_MESH, f"cannot open the mesh link: {err}")
            try:
                async with self._link_factory(self.cfg) as link, contextlib.nullcontext(self.sharing.mesh):
                    self.link = link
                    self.offboard = Offboard(link, self.cfg.autopilot, self.tracker, self.telemetry, self.clock,
                                             self.notifier, self.fault)
                    await self._fly(camera)
            except MissionAbort as abort:
                self.result.outcome = abort.outcome
            except (LinkError, TimeoutError, OSError) as err:
                self.fault("link", str(err))
                self.result.outcome = Outcome.LINK_LOST if isinstance(err, LinkLost) else Outcome.FAILED
            except Exception as err:  # a MAVSDK action/offboard error we did not expect: a fault, not a crash
                if type(err).__module__.startswith("mavsdk"):
                    self.fault(FAULT_AUTOPILOT, f"{type(err).__name__}: {err}")
                else:  # a bug of ours, not the autopilot's: the traceback to the log, the mission a failure
                    log.exception("internal error")
                    self.fault("internal", f"{type(err).__name__}: {err}")
                self.result.outcome = Outcome.FAILED
            finally:
                if camera is not None:
                    camera.close()
                if self.sharing.mesh is not None:
                    self.sharing.log(flog, self.t_s)
                    self.sharing.mesh.close()
            self.result.t_s = self.result.t_s or self.t_s
            self.result.explored_cells = len(self.lookout.explored)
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
        await self._start_clock()
        if link.armed:  # e.g. the watchdog restarted this process in flight: do not start a new mission
            self.fault("armed at start", "the autopilot is already armed (a restart in flight?): landing")
            await link.land()
            await self._wait_state(lambda: not link.armed, 60.0, None)
            raise MissionAbort(Outcome.FAILED, "landed instead of starting a mission in flight")
        self.policy = self.make_policy()
        if self.sharing.team_cells:
            self.policy.apply_peer_cells(self.sharing.team_cells)
        index, team_size = (cfg.uav.index, cfg.mesh.team_size) if cfg.mesh.enabled else (0, 1)  # no mesh: alone
        delay_s, altitude = takeoff_slot(index, team_size, cfg.mission)
        self._enter("take-off")
        if delay_s > 0.0:  # on the ground, in the lockstep, while the team's earlier UAVs climb
            await self._wait_state(lambda: False, delay_s, None)
        await link.arm_and_take_off(altitude)
        climbed = lambda: self.telemetry.odom_alt_m() > altitude - 0.15  # noqa: E731
        if await self._wait_state(climbed, 30.0, "take-off", guarded=True):
            await self.hold(climbed, 30.0, altitude_m=altitude)  # the reflex took over: climb on in offboard
        else:
            await self.offboard.start()
        # initialise localisation over the start, holding the odometry point where the climb ended (an estimate
        # that converges by metres must not move the airframe; module companion.reference)
        self._enter("init hover")
        await self.hold(lambda: False, cfg.mission.hover_init_s, altitude_m=altitude,
                        sweep_rad=math.radians(cfg.mission.init_sweep_deg))
        self._enter("search")
        while not await self._manoeuvre():
            pass
        self.result.t_s = self.t_s  # the search ends here; landing follows
        mesh = self.sharing.mesh
        if mesh is not None:
            if self.result.outcome in (Outcome.FOUND, Outcome.FOUND_BY_PEER):  # hold until the team has heard
                self._enter("ack hold")
                await self.hold(lambda: mesh.detection_acked or not mesh.live_peers(), self.cfg.mesh.ack_wait_s)
            mesh.end_mission()
        self._enter("landing")
        await self.landing.approach()
        self.notifier.status("landing")
        for _ in range(LAND_ATTEMPTS):
            try:
                await link.land()
            except Exception as err:  # e.g. DENIED after a crash: report, do not die
                self.fault("land", str(err))
                return
            if not await self._wait_state(lambda: not link.armed, 60.0, None, guarded=True):
                return
        self.fault("land", f"the reflex interrupted the landing {LAND_ATTEMPTS} times: hovering for the failsafe")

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
            pose, sigma_m = self.pose(), self.sigma_max_m()
            action = self.policy.decide(pose, pose_sigma_m=sigma_m, carried=self._carried(pose))
            self.flog.planner(self.t_s, self.policy.statistics())
            mesh = self.sharing.mesh
            room = (self.reflex.make_room(pose, action, mesh.peers(), sigma_m, self.t_s) if mesh is not None else None)
            if room is not None:  # a peer's altitude below or above: keep the gap, move apart to make room
                reflex = room
                action = reflex.action

        def look() -> bool:
            found = self._look(self.camera)
            self.policy.observe(self.lookout.explored, found)
            return found or self._peer_found()

        return await self._fly_action(action, reflex, look)

    async def _fly_action(self, action: Action, reflex: Avoidance | None,
                          each_step: Callable[[], bool] | None = None) -> bool:
        """Fly one action over t_f in the odometry frame; True as soon as ``each_step()`` (after every
        setpoint period) says the mission is over.

        The action's target is the odometry pose the plan starts from (:meth:`PlanTracker.plan_start`) moved by the
        action's body displacement, fixed when it is chosen, and flown as a reference with a velocity
        feed-forward (:func:`companion.actions.action_reference`) through the limiter. The
        estimate does not enter: a relocalisation changes the next decision, not this one. The reflex is
        checked on every ranger set: a ranger reflex pre-empts the action (and a peer's avoidance, whose
        move may head for a wall), a peer's avoidance pre-empts only the policy, and a ranger reflex calling
        for another avoidance pre-empts a ranger reflex (its move heads for something else: seen, a go-right
        flown for its whole second into a wall); the pre-empting action starts its own reference.
        """
        m = self.cfg.mission
        start, velocity = self._plan_start(from_odometry=reflex is not None)
        target = self._target(start, action, "reflex" if reflex else "policy", reflex.reason if reflex else "")
        push = push_m_s(start, target, reflex)
        n_sub = max(1, round(m.t_f_s * m.setpoint_hz))
        dt, k0 = m.t_f_s / n_sub, 0
        for k in range(n_sub):
            self.offboard.check_armed()
            ref, ref_velocity = action_reference(start, target, velocity, m.t_f_s, (k + 1 - k0) * dt, m.brake_m_s2)
            ref_velocity = (ref_velocity[0] + push[0], ref_velocity[1] + push[1], ref_velocity[2])
            await self.offboard.send(ref, self.tracker.with_shift_rate(ref_velocity, dt), dt)
            await self._step(dt)
            shift = self.tracker.shift_m
            moved = (shift[0] + push[0] * dt, shift[1] + push[1] * dt)
            start, target = (shifted(p, moved) for p in (start, target))
            if each_step is not None and each_step():
                return True
            if each_step is None:
                self._drain_camera()
            new = self._reflex(with_peers=reflex is None)
            flying_it = reflex is not None and not reflex.from_peer and new is not None and new.action is reflex.action
            if new is not None and not flying_it:  # a ranger reflex already flying this avoidance goes on
                reflex, k0 = new, k + 1
                start, velocity = self._plan_start(from_odometry=True)
                target = self._target(start, new.action, "reflex", new.reason)
                push = push_m_s(start, target, reflex)
        return False

    def _drain_camera(self) -> None:
        """Take the newest camera frame and drop it, between looks: the harness skips the frames a client whose
        buffer is full cannot take, and a look that then misses its step's frame stalls the lockstep (seen: a reflex
        flown through the initialisation hover left the stream unread for a second; the search's first look waited
        5 s and the mission was invalid)."""
        if self.camera is not None:
            self.camera.read(timeout_s=0.0)

    def _reflex(self, with_peers: bool = True) -> Avoidance | None:
        """The avoidance the reflex (:mod:`companion.reflex`) calls for, from the raw rangers first, then
        (``with_peers``) the peers' shared positions."""
        gain = self.cfg.autopilot.position_gain_1_s
        commanded = self.tracker.commanded_velocity_m_s(self.telemetry.odom_pose(), gain)
        hit = self.reflex.from_rangers(self.telemetry, commanded)
        mesh = self.sharing.mesh
        if hit is not None or mesh is None or not with_peers:
            return hit
        return self.reflex.from_peers(self.pose(), mesh.peers(), self.sigma_max_m(), self.t_s)

    def sigma_max_m(self) -> float:
        """The estimate's largest position standard deviation (:meth:`Telemetry.sigma_max_m`), m."""
        return self.telemetry.sigma_max_m()

    def _peer_found(self) -> bool:
        """A peer's detection heard over the mesh ends this UAV's search."""
        det = self.sharing.peer_detection()
        if det is None:
            return False
        self.result.outcome = Outcome.FOUND_BY_PEER
        self.result.found_by, self.result.target_xy_m = det[0], (det[1], det[2])
        log.info("target found by uav %d at (%.2f, %.2f) m (heard over the mesh)", *det)
        return True

    async def hold(self, done: Callable[[], bool], limit_s: float, at: Pose | None = None,
                   altitude_m: float | None = None, sweep_rad: float = 0.0) -> None:
        """Hover, or move to the world point ``at``, until ``done()`` or ``limit_s``; the reflex guards it.

        A hover holds the odometry point where it began (:meth:`PlanTracker.plan_start`), at ``altitude_m`` when
        given: the estimate does not move it. A move maps ``at`` into the odometry frame through the estimate once
        per t_f (the plan) and the reference travels there within the speeds (the limiter).
        When the reflex fires, its avoidance is flown (:meth:`_fly_action`) and a hover then holds where
        that left the UAV. ``sweep_rad`` turns a hover's heading out and back over ``limit_s`` from the heading
        it began with, a triangle ``psi(t) = psi_0 + sweep (1 - |2 t / limit_s - 1|)`` (the limiter keeps it
        within v_psi); it moves no position.
        """
        m = self.cfg.mission
        t_start, dt = self.t_s, 1.0 / m.setpoint_hz
        t_end = t_start + limit_s
        goal, next_plan_s, yaw0 = None, self.t_s, None
        while not done() and self.t_s < t_end - 1e-6:
            self.offboard.check_armed()
            reflex = self._reflex()
            if reflex is not None:
                await self._fly_action(reflex.action, reflex)
                goal, next_plan_s = None, self.t_s
                continue
            if at is not None and self.t_s >= next_plan_s - 1e-9:
                goal = self.tracker.to_odom(at, self.pose(), self.telemetry.odom_pose())
                next_plan_s = self.t_s + m.t_f_s
            elif goal is None:
                here = self._plan_start()[0]
                goal = here if altitude_m is None else Pose(here.x_m, here.y_m, altitude_m, here.yaw_rad)
                yaw0 = here.yaw_rad if yaw0 is None else yaw0
            if sweep_rad and yaw0 is not None:  # a hover (a move to ``at`` sets no yaw0)
                phase = min(max((self.t_s + dt - t_start) / limit_s, 0.0), 1.0)
                goal = Pose(goal.x_m, goal.y_m, goal.z_m, yaw0 + sweep_rad * (1.0 - abs(2.0 * phase - 1.0)))
            await self.offboard.send(goal, self.tracker.with_shift_rate((0.0, 0.0, 0.0), dt), dt)
            await self._step(dt)
            goal = shifted(goal, self.tracker.shift_m)
            self._drain_camera()

    def _target(self, pose: Pose, action: Action, source: str, reason: str = "") -> Pose:
        """Log the action and return its world target (altitude kept inside the configured band)."""
        m = self.cfg.mission
        t = apply_action(pose, action, self.speeds)
        self.result.steps += 1
        self.flog.action(self.t_s, self.result.steps, action.value, source, reason)
        return Pose(t.x_m, t.y_m, min(max(t.z_m, m.min_altitude_m), m.max_altitude_m), t.yaw_rad)

    # ------------------------------------------------------------------ clock
    async def _start_clock(self) -> None:
        """Probe the clock (``clock.mode``; a fault when lockstep is required and refused), start it, fuse the first
        telemetry."""
        mode = self.cfg.clock.mode
        if not await self.clock.probe(self.link, mode, self.cfg.mission.t_f_s) and mode == "lockstep":
            raise MissionAbort(Outcome.FAILED, self.fault("clock",
                                                    "lockstep requested but the autopilot does not support it"))
        log.info("clock: %s", "lockstep (simulated time)" if self.clock.lockstep else "realtime")
        self.clock.start()
        self._ingest()

    async def _step(self, duration_s: float | None = None) -> None:
        """One step of the clock (:meth:`MissionClock.advance`); then fuse what arrived, follow the estimate's
        correction and share."""
        dt = self.cfg.mission.t_f_s if duration_s is None else duration_s
        self.notifier.watchdog()
        await self.clock.advance(self.link, dt, self.cfg.autopilot.link_loss_timeout_s, self.offboard.link_lost)
        self._ingest()
        b = self.ekf.drift_rate
        self.tracker.follow(self.pose(), self.telemetry.odom_pose(), self.telemetry.odometry is not None,
                            self.sigma_max_m(), dt, (float(b[0]), float(b[1])))
        self.sharing.after_step(self.t_s, self._observation(), self.policy, self.flog)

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
                    raise MissionAbort(Outcome.FAILED, self.fault(what, f"not done within {limit_s:g} s"))
                return False
            await self._step(min(0.1, self.cfg.mission.t_f_s))
            self._drain_camera()
            if guarded and self.link.armed and self.telemetry.odom_alt_m() > REFLEX_MIN_ALTITUDE_M and not done():
                reflex = self._reflex()
                if reflex is not None:
                    log.info("reflex during %s: %s (%s), taking over in offboard", self.phase,
                             reflex.action.value, reflex.reason)
                    await self.offboard.start()
                    await self._fly_action(reflex.action, reflex)
                    return True
        return False

    # ------------------------------------------------------------------ sensing
    def _peer_positions(self) -> np.ndarray:
        """The peers' latest shared positions (x, y, altitude), shape (K, 3), m; a peer not heard yet stands at its
        start in the scenario (start j for peer j, as the team is laid out; seen: before the first messages, on the
        ground, two peers in the side fans took the particles 0.85 m off); (0, 3) without a mesh."""
        mesh = self.sharing.mesh
        if mesh is None:
            return np.zeros((0, 3))
        heard = shared_positions(mesh.peers())
        starts = self._team_starts
        own = self.cfg.uav.index
        at = [heard.get(j, (s.x_m, s.y_m, s.z_m)) for j, s in enumerate(starts) if j != own] + \
            [xyz for pid, xyz in heard.items() if pid >= len(starts)]
        return np.array(at, dtype=float).reshape(-1, 3)

    def _ingest(self) -> None:
        """Feed queued telemetry to the localiser in time order (:meth:`Telemetry.ingest`); the clock follows it."""
        self.telemetry.ingest(self.link.drain(), self.flog, self.clock.sample_at)
        self.clock.read_wall()

    def pose(self) -> Pose:
        """The pose flown on: x, y, yaw from the EKF; z the autopilot's own altitude above the take-off floor.

        The autopilot's altitude comes from its downward laser and does not drift (the paper takes it as
        exact). Taking z from there, rather than from the EKF's down-ranger-versus-map altitude, keeps a wrong
        x, y estimate over furniture from also commanding a wrong height.
        """
        x, y, _, yaw = self.ekf.pose
        return Pose(x, y, self.telemetry.odom_alt_m(), yaw)

    def _look(self, camera: object | None) -> bool:
        """Newest camera frame: the target's tag? And which cells did the camera really see?"""
        if camera is None:
            return False
        frame = self.clock.frame(camera)
        if frame is None:
            return False
        seen = self.lookout.look(frame, self.ekf.pose, self.telemetry.attitude, self.ekf.covariance, self.flog,
                                 self.t_s)
        if seen is None:
            return False
        log.info("target tag %d found at (%.2f, %.2f) m", seen.tag_id, *seen.xy_m)
        self.result.outcome = Outcome.FOUND
        self.result.target_xy_m = seen.xy_m
        self.result.target_tag_id = seen.tag_id
        self.result.found_by = self.cfg.uav.index
        self.sharing.publish(self._observation())  # at once; the link repeats it until every live peer has acked
        return True

    def _observation(self) -> Observation:
        """What this UAV publishes now: its cells, its estimate at the autopilot's altitude, its own detection."""
        x, y, _, _ = self.ekf.pose
        r = self.result
        found = r.outcome == Outcome.FOUND and r.target_xy_m is not None
        return Observation(self.lookout.explored, self.lookout.latest_cell, x, y, self.telemetry.odom_alt_m(),
                           r.target_xy_m if found else None)

    # ------------------------------------------------------------------ acting
    def _plan_start(self, from_odometry: bool = False) -> tuple[Pose, tuple[float, float, float]]:
        """Where the next action starts (:meth:`PlanTracker.plan_start`), from the odometry now."""
        t = self.telemetry
        return self.tracker.plan_start(t.odom_pose(), t.odom_velocity_m_s(), from_odometry)

    def _carried(self, pose: Pose) -> CarriedMotion:
        """What the airframe carries into the next action (:meth:`PlanTracker.carried`), turned from the odometry
        frame into the world's by the estimate ``pose``'s yaw less the odometry's."""
        t = self.telemetry
        odo = t.odom_pose()
        return self.tracker.carried(odo, t.odom_velocity_m_s()).rotated(pose.yaw_rad - odo.yaw_rad)

    def _enter(self, phase: str) -> None:
        """Enter a flight phase (:data:`companion.flightlog.PHASES`): logged, and what the reflex reports."""
        self.phase = phase
        self.flog.phase(self.t_s, phase)
        log.info("phase: %s", phase)

    def _on_compile(self, name: str, duration_s: float) -> None:
        """A numba compilation (:class:`CompileWatch`): a fault once the clock runs, since it stalled a step."""
        if self.clock.started:
            self.fault(FAULT_COMPILED_IN_FLIGHT, f"{name} compiled at t={self.t_s:.1f} s, after the clock started "
                       f"({duration_s:.1f} s)")

    def fault(self, kind: str, detail: str) -> str:
        """Log a fault (console, flight log, result); returns its text."""
        text = f"{kind}: {detail}"
        log.warning(text)
        self.result.faults.append(text)
        if hasattr(self, "flog"):
            self.flog.fault(self.t_s, kind, detail)
        return text
