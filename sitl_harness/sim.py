"""The simulated team: N vehicles (physics + PX4-like controller + commander + sensors) on one clock.

Each base tick (``dt_s`` = 1/250 s) every vehicle runs its attitude and rate loops and steps its
physics; every ``outer_div`` ticks (50 Hz) the commander, the position/velocity loops' setpoint, the
odometry drift and the collision checks run. Nothing here knows about MAVLink or wall time, so the
same seed gives the same trajectories bit for bit.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from companion.frames import enu_to_ned, wrap_pi, yaw_enu_to_ned
from companion.world import BeamFan, KnownMap, Scenario
from sitl_harness.control import Controller, ControllerParams, NavState, Setpoint
from sitl_harness.flightstack import Demand, FlightStack, NavEstimate, SetpointTarget
from sitl_harness.params import ParamTable
from sitl_harness.physics import QuadParams, QuadState, make_physics
from sitl_harness.sensors import TRUTH_FAN, OdometryDrift, OdometryNoise, RangerArray

__all__ = ["SimConfig", "Simulation", "Vehicle"]


@dataclass(frozen=True)
class SimConfig:
    """Everything about the simulated world that is not the scenario.

    Attributes
    ----------
    physics : str
        'jsbsim' (default) or 'python' (the pure-Python cross-check model).
    dt_s : float
        Physics base step, s (250 Hz).
    outer_div : int
        Commander, position loops, drift and collision checks run every ``outer_div`` ticks.
    odometry : OdometryNoise
    ranger_max_m, ranger_noise_m : float
    ranger_fan : BeamFan
        The rangers' field of view (:data:`~sitl_harness.sensors.TRUTH_FAN`: the VL53L1X's 27 deg; ``BeamFan(0, 1)``:
        single rays).
    frame_m : float
        UAV frame size: two UAVs closer than this collide; the map is checked on a disk of this diameter.
    params : dict
        PX4 parameter overrides for every vehicle (e.g. ``{"COM_OF_LOSS_T": 0.5}``).
    """

    physics: str = "jsbsim"
    dt_s: float = 1.0 / 250.0
    outer_div: int = 5
    odometry: OdometryNoise = field(default_factory=OdometryNoise)
    ranger_max_m: float = 4.0
    ranger_noise_m: float = 0.01
    ranger_fan: BeamFan = TRUTH_FAN
    frame_m: float = 0.3
    params: dict[str, float] = field(default_factory=dict)


class Vehicle:
    """One simulated UAV: truth, the autopilot's estimate and its flight stack."""

    def __init__(self, sim: Simulation, index: int, start_enu: tuple[float, float, float], yaw_enu_rad: float,
                 rng: np.random.Generator) -> None:
        cfg = sim.config
        self.sim = sim
        self.index = index
        self.fs = FlightStack(ParamTable(cfg.params))
        self.physics = make_physics(cfg.physics, QuadParams())
        n, e, _ = enu_to_ned(*start_enu)
        self.start_ned_m = (n, e)
        drift_rng = np.random.default_rng(rng.integers(2**63))
        n, e = sim.spawn_point(n, e, cfg.odometry.initial_sigma_m, drift_rng)
        self.spawn_ned_m = (n, e)
        self.state: QuadState = self.physics.reset((n, e, 0.0), yaw_enu_to_ned(yaw_enu_rad))
        self.controller = Controller(self._controller_params())
        self.rest_d_m = self.state.pos_ned_m[2]
        self.drift = OdometryDrift((n, e), cfg.odometry, drift_rng)
        self.ranger_rng = np.random.default_rng(rng.integers(2**63))
        self.ranger_max_m = cfg.ranger_max_m
        self.setpoint: Setpoint | None = None
        self.last_setpoint: SetpointTarget | None = None
        self.crashed_by: str | None = None
        self._nav_tick = -1
        self._nav: NavEstimate | None = None

    def _controller_params(self) -> ControllerParams:
        return ControllerParams.from_params(self.fs.params)

    def params_changed(self) -> None:
        """A PARAM_SET landed: rebuild the controller when one of its limits changed (PX4 applies them live)."""
        new = self._controller_params()
        if new != self.controller.params:
            self.controller = Controller(new)

    @property
    def sim_s(self) -> float:
        """Simulated time, s."""
        return self.sim.t_s

    def nav(self) -> NavEstimate:
        """The autopilot's drifting estimate, local NED (cached per tick)."""
        if self._nav_tick != self.sim.ticks:
            self._nav = self.nav_now()
            self._nav_tick = self.sim.ticks
        assert self._nav is not None
        return self._nav

    def nav_now(self) -> NavEstimate:
        """The autopilot's drifting estimate of the vehicle's state now, local NED (not cached: for the log)."""
        s = self.state
        n, e, d = s.pos_ned_m
        vn, ve, vd = s.vel_ned_m_s
        pn, pe = self.drift.position(n, e)
        qn, qe = self.drift.velocity(vn, ve)
        yaw = wrap_pi(s.euler_rad[2] + self.drift.yaw_err_rad)
        return NavEstimate(pn, pe, d - self.rest_d_m, qn, qe, vd, yaw)

    def read_rangers(self) -> np.ndarray:
        """This UAV's six ranges now, m (the others stand in the beams as spheres)."""
        return self.sim.read_rangers(self.index)

    def log_event(self, text: str) -> None:
        """Record an event of this vehicle in the truth log."""
        self.sim.event(self.index, text)

    def outer_update(self, dt_s: float) -> None:
        """50 Hz: drift, commander, new controller setpoint."""
        s = self.state
        in_air = not s.on_ground
        self.drift.advance(s.pos_ned_m[0], s.pos_ned_m[1], dt_s, in_air)
        nav = self.nav()
        on_ground = s.on_ground and abs(s.vel_ned_m_s[2]) < 0.2
        demand = self.fs.update(nav, on_ground, self.sim.t_s)
        self.setpoint = None if demand is None else _to_setpoint(demand, self.rest_d_m)

    def inner_update(self) -> None:
        """250 Hz: controller (on the estimate) and physics (on truth)."""
        if self.setpoint is None or self.crashed_by is not None:
            cmd = (0.0, 0.0, 0.0, 0.0)
            self.controller.reset()
        else:
            s = self.state
            nav = self.nav()
            navstate = NavState(
                pos_ned_m=(nav.n_m, nav.e_m, s.pos_ned_m[2]),
                vel_ned_m_s=(nav.vn_m_s, nav.ve_m_s, nav.vd_m_s),
                euler_rad=(s.euler_rad[0], s.euler_rad[1], nav.yaw_rad),
                rates_frd_rad_s=s.rates_frd_rad_s,
            )
            cmd = self.controller.update(navstate, self.setpoint)
        self.state = self.physics.step(cmd)

    def crash(self, why: str) -> None:
        """End this flight: motors cut, the vehicle drops, the commander refuses everything."""
        if self.crashed_by is None:
            self.crashed_by = why
            self.physics.stop()
            self.fs.crash(why)


def _to_setpoint(demand: Demand, rest_d_m: float) -> Setpoint:
    """Commander demand (local NED, z from the floor) -> controller setpoint (z of the CG, world NED)."""
    pos = demand.pos_ned_m
    if pos is not None:
        pos = (pos[0], pos[1], pos[2] + rest_d_m)
    return Setpoint(pos_ned_m=pos, vel_ned_m_s=demand.vel_ned_m_s, yaw_rad=demand.yaw_rad,
                    yaw_rate_rad_s=demand.yaw_rate_rad_s)


class Simulation:
    """N vehicles in one scenario on one simulated clock.

    Parameters
    ----------
    scenario : Scenario
    n_uavs : int
    config : SimConfig
    seed : int
        Seeds every noise stream (one child generator per vehicle).
    known_map : KnownMap, optional
        Reused if given (building the voxel map takes a moment).
    on_event : callable(uav, t_s, text), optional
        Receives every event (collisions, mode changes); the truth log is attached here.
    """

    def __init__(self, scenario: Scenario, n_uavs: int, config: SimConfig | None = None, seed: int = 0,
                 known_map: KnownMap | None = None,
                 on_event: Callable[[int, float, str], None] | None = None) -> None:
        self.config = config or SimConfig()
        self.scenario = scenario
        self.known_map = known_map if known_map is not None else KnownMap(scenario)
        self.t_s = 0.0
        self.ticks = 0
        self.on_event = on_event
        self.rangers = RangerArray(self.known_map, self.config.ranger_max_m, self.config.ranger_noise_m,
                                   uav_radius_m=self.config.frame_m / 2, fan=self.config.ranger_fan)
        root = np.random.default_rng(np.random.SeedSequence(seed))
        starts = scenario.starts_for(n_uavs)
        self._spawned: list[tuple[float, float]] = []
        self.vehicles = [
            Vehicle(self, i, (s.x_m, s.y_m, s.z_m), s.yaw_rad, np.random.default_rng(root.integers(2**63)))
            for i, s in enumerate(starts)
        ]
        self._ring = [(math.cos(a) * self.config.frame_m / 2, math.sin(a) * self.config.frame_m / 2)
                      for a in np.linspace(0.0, 2 * math.pi, 8, endpoint=False)]
        for v in self.vehicles:
            v.outer_update(0.0)

    def spawn_point(self, n_m: float, e_m: float, sigma_m: float, rng: np.random.Generator) -> tuple[float, float]:
        """Where a vehicle whose scenario start is (n_m, e_m) really stands: N(0, sigma_m^2) per axis off it.

        Draws that would put the frame within 0.1 m of an obstacle, or within 0.6 m of a vehicle already
        placed, or beyond 3 sigma, are drawn again (deterministically, from the same stream).
        """
        for _ in range(100):
            dn, de = rng.normal(0.0, sigma_m, 2) if sigma_m > 0 else (0.0, 0.0)
            if math.hypot(dn, de) > 3 * sigma_m * math.sqrt(2) and sigma_m > 0:
                continue
            n, e = n_m + float(dn), e_m + float(de)
            clear = self.known_map.clearance_m(e, n, 0.5) >= self.config.frame_m / 2 + 0.1
            apart = all(math.dist((n, e), p) >= 0.6 for p in self._spawned)
            if (clear and apart) or sigma_m == 0:
                self._spawned.append((n, e))
                return n, e
        raise RuntimeError(f"no safe spawn point near start ({e_m:.2f}, {n_m:.2f})")

    @property
    def dt_s(self) -> float:
        """Base step, s."""
        return self.config.dt_s

    def step(self) -> None:
        """Advance every vehicle by one base tick."""
        for v in self.vehicles:
            v.inner_update()
        self.ticks += 1
        self.t_s = self.ticks * self.config.dt_s
        if self.ticks % self.config.outer_div == 0:
            outer_dt = self.config.outer_div * self.config.dt_s
            for v in self.vehicles:
                v.outer_update(outer_dt)
            self._check_collisions()

    def truth_enu(self, index: int) -> tuple[tuple[float, float, float], float]:
        """True (ENU position, ENU yaw) of a vehicle."""
        s = self.vehicles[index].state
        n, e, d = s.pos_ned_m
        return (e, n, -d), wrap_pi(math.pi / 2 - s.euler_rad[2])

    def read_rangers(self, index: int) -> np.ndarray:
        """Six ranges of vehicle ``index``, the other vehicles in the beams."""
        own = self.vehicles[index]
        others = np.array([v.state.pos_ned_m for v in self.vehicles if v is not own and v.crashed_by is None])
        rot = _rot_frd_to_ned(*own.state.euler_rad)
        return self.rangers.read(np.array(own.state.pos_ned_m), rot, others.reshape(-1, 3), own.ranger_rng)

    def event(self, index: int, text: str) -> None:
        """Forward a vehicle event to the listener."""
        if self.on_event is not None:
            self.on_event(index, self.t_s, text)

    def _check_collisions(self) -> None:
        """Ground truth: a frame touching the map, or two frames closer than ``frame_m``, ends the flight."""
        flying = [v for v in self.vehicles if v.crashed_by is None and not v.state.on_ground]
        for v in flying:
            n, e, d = v.state.pos_ned_m
            x, y, z = e, n, -d
            pts = np.array([(x + dx, y + dy, z) for dx, dy in self._ring] + [(x, y, z + 0.05)])
            hit = self.known_map.is_occupied(pts)
            if hit.any():
                v.crash(f"collision with {self._obstacle_name(pts[int(np.argmax(hit))])}")
        alive = [v for v in self.vehicles if v.crashed_by is None]
        for i, a in enumerate(alive):
            for b in alive[i + 1:]:
                if math.dist(a.state.pos_ned_m, b.state.pos_ned_m) < self.config.frame_m:
                    if a.state.on_ground and b.state.on_ground:
                        continue
                    a.crash(f"collision with uav{b.index}")
                    b.crash(f"collision with uav{a.index}")

    def _obstacle_name(self, p: np.ndarray) -> str:
        hall = self.scenario.hall
        for box in self.scenario.boxes:
            if all(box.min_m[k] - 0.05 <= p[k] <= box.max_m[k] + 0.05 for k in range(3)):
                return box.name
        if p[2] >= hall.ceiling_m - 0.05:
            return "ceiling"
        return "hall wall"


def _rot_frd_to_ned(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """ZYX rotation matrix body FRD -> NED, shape (3, 3)."""
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch),
                              math.cos(yaw), math.sin(yaw))
    return np.array([
        [cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy],
        [cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy],
        [-sp, sr * cp, cr * cp],
    ])
