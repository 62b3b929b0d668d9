"""``sitl-harness serve``: the simulated team behind N PX4-like MAVLink endpoints, one event loop.

One thread, one loop: poll every socket without blocking, run the wall-clock duties (heartbeats,
SYS_STATUS, lockstep time-outs), then advance simulated time: in ``realtime`` to follow the wall clock,
in ``lockstep`` as far as every companion has committed. Inputs from a companion whose committed step
is still being simulated wait for the end of that step, so a seed gives the same mission bit for bit.
With a mesh relay (``relay_base_port``), every tick reads the relay sockets before it simulates and sends
the mesh datagrams due after it, before the step ACKs (``sitl_harness.netem``). A :class:`HarnessObserver`
(the live view, ``sitl_harness.live``) is shown the loop once per iteration, after the ACKs went out, and every
event and mesh delivery; it must not change the simulation.
"""

from __future__ import annotations

import dataclasses
import math
import select
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Protocol

import numpy as np

from companion.jit import CompileWatch
from companion.protocol import LOCKSTEP_COMMIT_CMD
from companion.world import KnownMap, Scenario, load_scenario
from sitl_harness.autopilot import Autopilot
from sitl_harness.camera import CameraModel, CameraRenderer
from sitl_harness.camera_stream import CameraStreamServer
from sitl_harness.clock import Lockstep
from sitl_harness.mavlink_io import MavLink, mav
from sitl_harness.netem import Delivery, MeshRelay, NetworkModel
from sitl_harness.netspec import NetworkSpec, scenario_network
from sitl_harness.sim import SimConfig, Simulation
from sitl_harness.truthlog import TruthLog

__all__ = ["CAMERA_FRAMES", "TAGLESS_GREY", "Harness", "HarnessConfig", "HarnessObserver"]

_IMMEDIATE = {"HEARTBEAT", "PING"}
#: Lockstep: a companion whose heartbeats (MAVSDK sends them at 1 Hz of wall time) stopped this long ago has ended;
#: it is dropped from the lockstep at once rather than after step_timeout_s. Wall seconds. A live companion starved
#: of CPU sends none either: at 3 s, one of twelve companions on a 2-core machine at load 6 was dropped during its
#: take-off and its mission marked invalid (a companion the mission runner started is dropped the moment its
#: process ends, :meth:`Harness.companion_ended`, so this only bounds the wait for one started elsewhere).
COMPANION_LOST_S = 10.0
#: :attr:`HarnessConfig.camera_frames`' choices.
CAMERA_FRAMES = ("tags", "full")
#: The grey level of a frame in which no tag can show, with ``camera_frames = 'tags'`` (the floor's mean shade).
TAGLESS_GREY = 128


@dataclass(frozen=True)
class HarnessConfig:
    """How to run the harness.

    Attributes
    ----------
    scenario : Path
    n_uavs : int
    clock : str
        'realtime' or 'lockstep'.
    seed : int
    log_dir : Path or None
        Where the ground-truth MCAP goes (None: no log).
    host : str
        Loopback address the companions listen on.
    base_port : int
        UAV i's companion listens on base_port + i (PX4 SITL: 14540).
    gcs_port : int
        A GCS listens here (QGroundControl / MAVProxy: 14550); 0 disables the GCS link.
    speed : float
        Realtime only: simulated seconds per wall second.
    step_timeout_s, join_timeout_s : float
        Lockstep drop time-outs, wall seconds; the join time-out counts from a companion's first heartbeat.
    pose_log_hz : float
        Truth pose rate in the log, Hz of simulated time.
    camera_base_port : int
        UAV i's downward camera is served on TCP camera_base_port + i (0 disables the cameras).
    camera_hz : float
        Camera frame rate, Hz of simulated time; frames are rendered only while a client is connected.
    camera : CameraModel
    camera_frames : str
        'tags' (the default): a frame in which no tag of the mission can show (:meth:`CameraRenderer.shows_tag`,
        from the true pose) is sent as a uniform grey frame (:data:`TAGLESS_GREY`) instead of being rendered; every
        other frame is rendered in full. 'full': every frame is rendered. The companion's detections are the same
        either way unless its detector would have seen a tag in a rendered frame with none in it (it has not in the
        10,000 tag-free frames of ``benchmarks/bench_vision.py``); what differs is what a tag-free frame looks like
        (the flight log's camera thumbnails) and its cost (no rendering; detecting a uniform frame costs a quarter).
    target : str or None
        The one scenario target whose AprilTag lies on the floor this mission (e.g. 'P1'); None lays them all.
    sim : SimConfig
    net : NetworkSpec or None
        The emulated mesh network; None: the scenario's ``[network]`` table, or a perfect network without one.
    relay_base_port : int
        UAV i's mesh datagrams are relayed from UDP relay_base_port + i (its companion's mesh peer); 0: no relay.
    mesh_base_port : int
        UAV i's companion listens for mesh datagrams on UDP mesh_base_port + i (its ``mesh.port``).
    """

    scenario: Path
    n_uavs: int = 3
    clock: str = "realtime"
    seed: int = 0
    log_dir: Path | None = None
    host: str = "127.0.0.1"
    base_port: int = 14540
    gcs_port: int = 14550
    speed: float = 1.0
    step_timeout_s: float = 10.0
    join_timeout_s: float = 60.0
    pose_log_hz: float = 30.0
    camera_base_port: int = 5600
    camera_hz: float = 10.0
    camera: CameraModel = field(default_factory=CameraModel)
    camera_frames: str = "tags"
    target: str | None = None
    sim: SimConfig = field(default_factory=SimConfig)
    net: NetworkSpec | None = None
    relay_base_port: int = 0
    mesh_base_port: int = 15000

    def __post_init__(self) -> None:
        if self.clock not in ("realtime", "lockstep"):
            raise ValueError(f"clock must be 'realtime' or 'lockstep', not {self.clock!r}")
        if self.n_uavs < 1:
            raise ValueError(f"n_uavs must be >= 1, not {self.n_uavs}")
        if self.camera_frames not in CAMERA_FRAMES:
            raise ValueError(f"camera_frames must be one of {CAMERA_FRAMES}, not {self.camera_frames!r}")


class HarnessObserver(Protocol):
    """Watches the harness loop (:meth:`Harness.set_observer`); called from the loop's thread."""

    def tick(self, harness: Harness) -> None:
        """Once per loop iteration, after what was due was sent (in lockstep: the step ACKs)."""

    def event(self, uav: int, t_s: float, text: str) -> None:
        """A vehicle event (collision, mode change, failsafe, lockstep drop) at simulated time ``t_s``."""

    def delivered(self, delivery: Delivery) -> None:
        """A mesh datagram the relay delivers."""


class Harness:
    """The running harness (a context manager: sockets and the log are closed on exit).

    Parameters
    ----------
    config : HarnessConfig
    scenario : Scenario, optional
        Already loaded scenario (else loaded from ``config.scenario``).
    known_map : KnownMap, optional
        Already built map, reused.

    Attributes
    ----------
    compiled_in_flight : list of (str, float, float)
        (function, simulated time s, wall time of the compilation s) of every numba compilation in :meth:`run`
        once simulated time has advanced: each stalled every companion's step.
    """

    def __init__(self, config: HarnessConfig, scenario: Scenario | None = None,
                 known_map: KnownMap | None = None) -> None:
        self.config = config
        self._observer: HarnessObserver | None = None
        self.scenario = scenario or load_scenario(config.scenario)
        scenario_net = scenario_network(self.scenario)  # a bad [network] table is refused before anything opens
        if config.target is not None and config.target not in self.scenario.targets:
            raise ValueError(f"target {config.target!r} is not one of the scenario's {sorted(self.scenario.targets)}")
        self.log: TruthLog | None = None
        if config.log_dir is not None:
            stamp = time.strftime("%Y%m%d-%H%M%S")
            name = f"harness-{self.scenario.name}-{config.clock}-seed{config.seed}-{stamp}.mcap"
            self.log = TruthLog(Path(config.log_dir) / name, config.n_uavs)
        self.sim = Simulation(self.scenario, config.n_uavs, config.sim, config.seed, known_map,
                              on_event=self._on_event)
        if self.log is not None:
            self.log.map(list(self.scenario.boxes))
        self.lockstep = Lockstep(config.n_uavs, self.sim.dt_s, config.step_timeout_s, config.join_timeout_s) \
            if config.clock == "lockstep" else None
        self.autopilots: list[Autopilot] = []
        self._links: list[tuple[MavLink, int, bool]] = []
        for v in self.sim.vehicles:
            link = MavLink(config.host, config.base_port + v.index, v.index + 1)
            gcs = MavLink(config.host, config.gcs_port, v.index + 1) if config.gcs_port else None
            self.autopilots.append(Autopilot(v, link, gcs, self._on_commit))
            self._links.append((link, v.index, False))
            if gcs is not None:
                self._links.append((gcs, v.index, True))
        self._fd_map = {link.fileno(): (link, i, g) for link, i, g in self._links}
        self.cameras: list[CameraStreamServer] = []
        self.relay: MeshRelay | None = None
        if config.relay_base_port:
            spec = config.net or scenario_net or NetworkSpec()
            model = NetworkModel(spec, config.n_uavs, config.seed, self._truth_positions, self.sim.known_map)
            try:
                self.relay = MeshRelay(model, config.relay_base_port, config.mesh_base_port, config.host)
            except OSError:
                self.close()
                raise
            model.delivery_tap = self._on_delivery
        self._renderers: list[CameraRenderer | None] = []
        if config.camera_base_port:
            try:
                for v in self.sim.vehicles:
                    self.cameras.append(CameraStreamServer(config.host, config.camera_base_port + v.index))
            except OSError:
                self.close()
                raise
            self._renderers = [None] * config.n_uavs
        self._tagless_frame = np.full((config.camera.height_px, config.camera.width_px), TAGLESS_GREY, np.uint8)
        self._camera_every = max(1, round(1.0 / (config.camera_hz * self.sim.dt_s)))
        self._last_frame_tick = [-self._camera_every] * config.n_uavs
        self._queues: list[deque[mav.MAVLink_message]] = [deque() for _ in self.sim.vehicles]
        self._commit_src: list[tuple[int, int]] = [(0, 0)] * config.n_uavs
        self._pose_every = max(1, round(1.0 / (config.pose_log_hz * self.sim.dt_s)))
        self._last_logged_sp: list[object] = [None] * config.n_uavs
        self._stop = threading.Event()
        self._next_progress_wall = 0.0
        self.overruns = 0
        self.compiled_in_flight: list[tuple[str, float, float]] = []
        self._ended = [False] * config.n_uavs  # its companion's process has ended (companion_ended)
        self._armed_once = [False] * config.n_uavs
        #: (uav, t_s, why) of every drop from the lockstep: why is "ended" (its process ended, or its flight: crashed,
        #: or landed and disarmed), "gone (no heartbeat)" or "silent"
        self.lockstep_drops: list[tuple[int, float, str]] = []

    # ------------------------------------------------------------------ public
    def camera_ports(self) -> list[int]:
        """TCP port of every UAV's camera stream (empty when cameras are off)."""
        return [cam.port for cam in self.cameras]

    def endpoints(self) -> list[tuple[int, int]]:
        """(sysid, companion UDP port) of every UAV."""
        return [(v.index + 1, self.config.base_port + v.index) for v in self.sim.vehicles]

    def relay_endpoints(self) -> list[tuple[int, int]]:
        """(relay UDP port, companion mesh UDP port) of every UAV (empty without a relay)."""
        return self.relay.endpoints() if self.relay is not None else []

    def net_stats(self) -> dict[str, object] | None:
        """The mesh relay's counters (:meth:`sitl_harness.netem.NetworkModel.stats`), None without a relay."""
        return self.relay.stats() if self.relay is not None else None

    def set_mesh_tap(self, tap: Callable[[int, bytes, float], None] | None) -> None:
        """Show every mesh datagram entering the relay to ``tap(sender, data, t_s)`` (None: stop).

        It is called in the relay's deterministic routing order, with the simulated time the datagram was read at.

        Raises
        ------
        ValueError
            Without a relay (``relay_base_port`` 0).
        """
        if self.relay is None:
            raise ValueError("no mesh relay: set relay_base_port")
        self.relay.model.tap = tap

    def set_observer(self, observer: HarnessObserver | None) -> None:
        """Show the loop, its events and its mesh deliveries to ``observer`` (None: stop)."""
        self._observer = observer

    def stop(self) -> None:
        """Ask the loop to return (thread-safe; signal handlers call it)."""
        self._stop.set()

    def companion_ended(self, uav: int) -> None:
        """UAV ``uav``'s companion process has ended (thread-safe; the mission runner calls it).

        Lockstep: it is dropped as soon as it holds the clock, as one whose heartbeats stopped, also when it was
        never heard (it ended before connecting), for which the clock would otherwise wait.
        """
        self._ended[uav] = True

    def run(self, until_sim_s: float = math.inf, until_wall_s: float = math.inf) -> None:
        """Run until :meth:`stop`, or until simulated / wall time reaches a bound.

        The map's kernels are built (or loaded from numba's cache) first, and the cameras' renderers, before
        simulated time can advance: built in the loop at the first frame, they would stall it for seconds, long
        enough on a loaded machine for the companions' heartbeats to look stopped (:data:`COMPANION_LOST_S`).
        """
        self.sim.known_map.warm_up()
        for uav in range(len(self._renderers)):
            self._renderer(uav)
        with CompileWatch(self._on_compile):
            self._run(until_sim_s, until_wall_s)

    def _on_compile(self, name: str, duration_s: float) -> None:
        if self.sim.ticks > 0:
            self.compiled_in_flight.append((name, self.sim.t_s, duration_s))

    def _run(self, until_sim_s: float, until_wall_s: float) -> None:
        wall0 = time.monotonic()
        sim0 = self.sim.t_s
        dt = self.sim.dt_s
        while not self._stop.is_set():
            wall = time.monotonic()
            if wall - wall0 >= until_wall_s or self.sim.t_s >= until_sim_s - 1e-9:
                return
            self._wall_duties(wall)
            if self._observer is not None:
                self._observer.tick(self)
            if self.lockstep is None or self.lockstep.limit() == math.inf:
                target = sim0 + (wall - wall0) * self.config.speed
                ahead = target - self.sim.t_s
                if ahead > 0.5:  # fell behind the wall clock: re-base rather than sprint
                    self.overruns += 1
                    sim0, wall0 = self.sim.t_s, wall
                    ahead = 0.0
                n = int(ahead / dt)
                if n == 0:
                    self._poll(timeout_s=min(dt, (dt - ahead) / self.config.speed))
                    continue
                for _ in range(min(n, 25)):
                    self._tick()
                self._poll(0.0)
            else:
                limit = self.lockstep.limit()
                left = math.ceil((until_sim_s - self.sim.t_s) / dt - 1e-6) if until_sim_s < math.inf else 25
                n = int(min(limit - self.sim.ticks, 25, left))
                if n <= 0:
                    self._poll(timeout_s=0.005)
                    sim0, wall0 = self.sim.t_s, time.monotonic()
                    continue
                for _ in range(n):
                    self._tick()
                self._poll(0.0)
                sim0, wall0 = self.sim.t_s, time.monotonic()

    # ------------------------------------------------------------------ loop parts
    def _tick(self) -> None:
        sim = self.sim
        if self.relay is not None:
            self.relay.intake(sim.t_s)  # datagrams read while the clock stood at this instant leave from it
        sim.step()
        t = sim.t_s
        if self.relay is not None:
            self.relay.deliver(t)  # before _complete_steps ACKs: a resumed companion has its datagrams
        for ap in self.autopilots:
            ap.sim_tick(t)
        if self.log is not None and sim.ticks % self._pose_every == 0:
            for v in sim.vehicles:
                s = v.state
                pos, yaw = sim.truth_enu(v.index)
                self.log.pose(v.index, t, pos, yaw, s.euler_rad[0], -s.euler_rad[1])
        if self.cameras and self.lockstep is None and sim.ticks % self._camera_every == 0:
            for v in sim.vehicles:
                self._render_camera(v.index)
        if self.lockstep is not None:
            self._complete_steps()

    def _render_camera(self, uav: int) -> None:
        """Render and publish a UAV's downward camera from its true pose, if someone watches it.

        Realtime: every 1 / camera_hz. Lockstep: at the end of each committed step (at most camera_hz), before
        the step's ACK, so the companion always gets the frame of the instant it resumes at and none is
        dropped for a busy client. The frame's noise is seeded by its tick, so frames do not depend on when
        a client connected, nor on which frames before were rendered. With ``camera_frames = 'tags'`` a frame no
        tag can show in is the uniform :data:`TAGLESS_GREY` frame, not rendered (see :class:`HarnessConfig`).
        """
        sim, cam = self.sim, self.cameras[uav]
        if not cam.has_clients:
            return
        renderer = self._renderer(uav)
        v = sim.vehicles[uav]
        pos, yaw = sim.truth_enu(uav)
        roll, pitch, _ = v.state.euler_rad
        if self.config.camera_frames == "full" or renderer.shows_tag(pos, roll, pitch, yaw):
            frame = renderer.render(pos, roll, pitch, yaw, frame_index=sim.ticks)
        else:
            frame = self._tagless_frame
        cam.publish(sim.t_s, sim.ticks, frame)
        self._last_frame_tick[uav] = sim.ticks

    def _renderer(self, uav: int) -> CameraRenderer:
        """UAV ``uav``'s camera renderer, built on first use (its floor texture, shared by the team, takes seconds)."""
        renderer = self._renderers[uav]
        if renderer is None:
            scenario = self.scenario
            if self.config.target is not None:
                scenario = dataclasses.replace(scenario, targets={self.config.target:
                                                                  scenario.targets[self.config.target]})
            renderer = CameraRenderer(scenario, self.sim.known_map, self.config.camera, seed=self.config.seed,
                                      noise_seed=self.config.seed * 1000 + uav)
            self._renderers[uav] = renderer
        return renderer

    def _complete_steps(self) -> None:
        assert self.lockstep is not None
        for done in self.lockstep.completed(self.sim.ticks):
            self._drain_queue(done.uav)
            if self.cameras and self.sim.ticks - self._last_frame_tick[done.uav] >= self._camera_every:
                self._render_camera(done.uav)
            ap = self.autopilots[done.uav]
            ap.sim_tick(self.sim.t_s)
            ap.ack_step(*self._commit_src[done.uav], done.seq, 0)

    def _wall_duties(self, wall: float) -> None:
        for ap in self.autopilots:
            ap.wall_tick(wall)
        if self.lockstep is not None and wall >= self._next_progress_wall:
            # MAVSDK keeps a command open 3 s per IN_PROGRESS ACK: re-send it while a step waits on others
            self._next_progress_wall = wall + 1.0
            for uav, seq in enumerate(self.lockstep.pending):
                if seq is not None:
                    self.autopilots[uav].ack_step(*self._commit_src[uav], seq, 5)
        self._flush()
        if self.lockstep is not None:
            for v in self.sim.vehicles:
                self._armed_once[v.index] |= v.fs.armed
            heard = [ap.companion_seen_wall > -math.inf for ap in self.autopilots]  # ready: its first heartbeat
            gone = [ended or (h and ap.companion_seen_wall < wall - COMPANION_LOST_S)
                    for ended, h, ap in zip(self._ended, heard, self.autopilots, strict=True)]
            ready = [h or ended for h, ended in zip(heard, self._ended, strict=True)]
            for uav in self.lockstep.check_timeouts(self.sim.ticks, wall, gone, ready):
                v = self.sim.vehicles[uav]  # its flight is over: crashed, or landed and disarmed after flying
                over = self._ended[uav] or v.crashed_by is not None or (self._armed_once[uav] and not v.fs.armed)
                why = "ended" if over else "gone (no heartbeat)" if gone[uav] else "silent"
                self.lockstep_drops.append((uav, self.sim.t_s, why))
                self.sim.event(uav, f"lockstep: companion {why}, uav{uav} dropped from the lockstep")
                self.autopilots[uav].statustext("lockstep: dropped, failsafe applies", severity=4)
                self._drain_queue(uav)

    def _poll(self, timeout_s: float) -> None:
        fds = list(self._fd_map) + [fd for cam in self.cameras for fd in cam.fds()]
        if self.relay is not None:
            fds += self.relay.fds()
        try:
            ready, _, _ = select.select(fds, [], [], max(0.0, timeout_s))
        except InterruptedError:
            return
        readable = set(ready)
        for cam in self.cameras:
            cam.poll(readable)
        wall = time.monotonic()
        for fd in ready:
            if self.relay is not None and self.relay.owns(fd):
                self.relay.receive(self.sim.t_s, fd)
                continue
            if fd not in self._fd_map:
                continue  # a camera socket: served by poll() above
            link, uav, from_gcs = self._fd_map[fd]
            for msg in link.receive():
                self._inbound(uav, msg, wall, from_gcs)
        self._flush()

    def _flush(self) -> None:
        """Send everything queued on every link (telemetry, ACKs), in the order it was queued."""
        for link, _, _ in self._links:
            link.flush()

    def _inbound(self, uav: int, msg: mav.MAVLink_message, wall: float, from_gcs: bool) -> None:
        kind = msg.get_type()
        is_commit = kind == "COMMAND_LONG" and msg.command == LOCKSTEP_COMMIT_CMD
        if is_commit:
            self._commit_src[uav] = (msg.get_srcSystem(), msg.get_srcComponent())
        queued = (
            self.lockstep is not None and not from_gcs and not is_commit and kind not in _IMMEDIATE
            and not self.lockstep.accepts_input(uav, self.sim.ticks)
        )
        if queued:
            q = self._queues[uav]
            if kind == "SET_POSITION_TARGET_LOCAL_NED" and q and q[-1].get_type() == kind:
                q[-1] = msg  # a stream: only the newest setpoint matters
            else:
                q.append(msg)
            return
        self._apply(uav, msg, wall, from_gcs)

    def _apply(self, uav: int, msg: mav.MAVLink_message, wall: float, from_gcs: bool) -> None:
        ap = self.autopilots[uav]
        ap.handle(msg, wall, from_gcs)
        v = self.sim.vehicles[uav]
        if self.log is not None and v.last_setpoint is not self._last_logged_sp[uav]:
            sp = v.last_setpoint
            if sp != self._last_logged_sp[uav]:
                nav = v.nav_now()
                self.log.setpoint(uav, self.sim.t_s, {
                    "pos_ned_m": sp.pos_ned_m, "vel_ned_m_s": sp.vel_ned_m_s,
                    "yaw_rad": sp.yaw_rad, "yaw_rate_rad_s": sp.yaw_rate_rad_s,
                    "odom_pos_ned_m": (nav.n_m, nav.e_m, nav.d_m),
                    "odom_vel_ned_m_s": (nav.vn_m_s, nav.ve_m_s, nav.vd_m_s), "odom_yaw_rad": nav.yaw_rad,
                })
            self._last_logged_sp[uav] = sp

    def _drain_queue(self, uav: int) -> None:
        q = self._queues[uav]
        wall = time.monotonic()
        while q:
            self._apply(uav, q.popleft(), wall, False)

    def _on_commit(self, uav: int, duration_s: float, seq: int, wall_s: float) -> bool:
        if self.lockstep is None:
            return False
        deadline = self.lockstep.commit(uav, duration_s, seq, self.sim.ticks)
        self.sim.vehicles[uav].fs.refresh_stream(deadline * self.sim.dt_s, wall_s)
        return True

    def _truth_positions(self) -> np.ndarray:
        """True positions of every UAV (world ENU), m, shape (n_uavs, 3)."""
        return np.array([self.sim.truth_enu(v.index)[0] for v in self.sim.vehicles])

    def _on_event(self, uav: int, t_s: float, text: str) -> None:
        if self.log is not None:
            self.log.event(uav, t_s, text)
        if self._observer is not None:
            self._observer.event(uav, t_s, text)

    def _on_delivery(self, d: Delivery) -> None:
        if self.log is not None:
            self.log.delivery(d.t_s, d.sender, d.receiver, len(d.data), d.copy)
        if self._observer is not None:
            self._observer.delivered(d)

    # ------------------------------------------------------------------ context manager
    def close(self) -> None:
        """Close every socket and finish the log (with the mesh relay's final counters)."""
        for link, _, _ in self._links:
            link.close()
        self._links.clear()
        for cam in getattr(self, "cameras", []):
            cam.close()
        if self.relay is not None:
            self.relay.close()
            if self.log is not None and not self.log.closed:
                self.log.network(self.sim.t_s, self.relay.stats())
        if self.log is not None:
            self.log.close()

    def __enter__(self) -> Harness:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
