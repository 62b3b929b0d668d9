"""PX4-like commander and navigator: arming, modes, take-off, land, offboard and its failsafe.

Pure logic with no I/O, so it is unit-tested without sockets. The MAVLink endpoint turns commands into
calls here and reads ``armed``, ``custom_mode`` and ``landed_state`` back for telemetry. Every position
and yaw here is in the autopilot's own local NED frame, that is the drifting odometry estimate, because
a real PX4 flies on its estimate, not on ground truth.

Rules copied from PX4 (see ../shared/MAVLINK.md):

* OFFBOARD is accepted only while a setpoint stream is alive (last setpoint < 0.5 s old, wall time:
  MAVSDK streams on the wall clock).
* In OFFBOARD, no fresh setpoint for ``COM_OF_LOSS_T`` seconds of simulated time triggers the failsafe:
  hold (AUTO.LOITER) for ``COM_FAIL_ACT_T``, then ``COM_OBL_RC_ACT`` (4 land, 5 keep holding).
* Take-off climbs to ``MIS_TAKEOFF_ALT`` above home at ``MPC_TKO_SPEED``, then holds.
* Land descends at ``MPC_LAND_SPEED``; ``COM_DISARM_LAND`` seconds after touchdown the vehicle disarms.
* Disarm is refused in the air unless forced (param2 = 21196), as PX4 does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

from companion.frames import wrap_pi
from companion.protocol import MavResult
from sitl_harness.params import ParamTable

__all__ = [
    "FORCE_DISARM_MAGIC",
    "Demand",
    "FlightStack",
    "LandedState",
    "MavResult",
    "NavEstimate",
    "Px4Mode",
    "SetpointTarget",
]

FORCE_DISARM_MAGIC = 21196.0
OFFBOARD_ALIVE_WALL_S = 0.5


class LandedState(IntEnum):
    """MAV_LANDED_STATE values (EXTENDED_SYS_STATE.landed_state)."""

    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


def _px4(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


class Px4Mode(IntEnum):
    """PX4 custom_mode values, (main << 16) | (sub << 24)."""

    POSCTL = _px4(3)
    TAKEOFF = _px4(4, 2)
    LOITER = _px4(4, 3)
    RTL = _px4(4, 5)
    LAND = _px4(4, 6)
    OFFBOARD = _px4(6)


@dataclass(frozen=True)
class NavEstimate:
    """The autopilot's own estimate (local NED, metres, m/s, rad) that the commander flies on."""

    n_m: float
    e_m: float
    d_m: float
    vn_m_s: float
    ve_m_s: float
    vd_m_s: float
    yaw_rad: float


@dataclass(frozen=True)
class Demand:
    """What the commander asks the position controller for, in local NED.

    ``pos_ned_m`` None means velocity control on ``vel_ned_m_s``; with both given the velocity is a
    feed-forward. ``yaw_rad`` None means ``yaw_rate_rad_s`` is used (0 holds the current yaw).
    """

    pos_ned_m: tuple[float, float, float] | None
    vel_ned_m_s: tuple[float, float, float] | None
    yaw_rad: float | None
    yaw_rate_rad_s: float = 0.0


@dataclass(frozen=True)
class SetpointTarget:
    """A decoded SET_POSITION_TARGET_LOCAL_NED, already expressed in local NED.

    Fields the type_mask ignores are None.
    """

    pos_ned_m: tuple[float, float, float] | None
    vel_ned_m_s: tuple[float, float, float] | None
    yaw_rad: float | None
    yaw_rate_rad_s: float | None


class FlightStack:
    """Commander + navigator of one emulated PX4.

    Parameters
    ----------
    params : ParamTable
        The vehicle's parameters (read live, so PARAM_SET takes effect at once).
    """

    def __init__(self, params: ParamTable) -> None:
        self.params = params
        self.armed = False
        self.crashed = False
        self.mode = Px4Mode.POSCTL
        self.landed_state = LandedState.ON_GROUND
        self.events: list[str] = []
        self._demand: Demand | None = None
        self._offboard: SetpointTarget | None = None
        self._last_sp_sim_s = -math.inf
        self._last_sp_wall_s = -math.inf
        self._failsafe_since_s: float | None = None
        self._armed_at_s = 0.0
        self._touchdown_at_s: float | None = None
        self._takeoff_alt_m = 0.0
        self._t_s = 0.0

    # ----------------------------------------------------------------- commands (return MAV_RESULT)
    def arm(self) -> MavResult:
        """COMPONENT_ARM_DISARM param1 = 1: accepted on the ground when not crashed."""
        if self.crashed:
            return MavResult.DENIED
        if self.armed:
            return MavResult.ACCEPTED
        if self.landed_state != LandedState.ON_GROUND:
            return MavResult.DENIED
        self.armed = True
        self._armed_at_s = self._t_s
        self._touchdown_at_s = None
        if self.mode in (Px4Mode.LAND, Px4Mode.TAKEOFF):
            self.mode = Px4Mode.LOITER
        self._event("armed")
        return MavResult.ACCEPTED

    def disarm(self, force: bool = False) -> MavResult:
        """COMPONENT_ARM_DISARM param1 = 0: refused in the air unless forced (kill)."""
        if not self.armed:
            return MavResult.ACCEPTED
        if self.landed_state != LandedState.ON_GROUND and not force:
            return MavResult.DENIED
        self._disarm("disarmed" if not force else "killed")
        return MavResult.ACCEPTED

    def takeoff(self, nav: NavEstimate) -> MavResult:
        """NAV_TAKEOFF: climb to MIS_TAKEOFF_ALT above home, then hold."""
        if not self.armed or self.crashed:
            return MavResult.DENIED
        self._takeoff_alt_m = self.params["MIS_TAKEOFF_ALT"]
        self.mode = Px4Mode.TAKEOFF
        self._failsafe_since_s = None
        self._demand = Demand((nav.n_m, nav.e_m, -self._takeoff_alt_m), None, nav.yaw_rad)
        if self.landed_state == LandedState.ON_GROUND:
            self.landed_state = LandedState.TAKEOFF
        self._event(f"takeoff to {self._takeoff_alt_m:.2f} m")
        return MavResult.ACCEPTED

    def land(self, nav: NavEstimate) -> MavResult:
        """NAV_LAND: descend at MPC_LAND_SPEED holding x, y and yaw."""
        if not self.armed or self.crashed:
            return MavResult.DENIED
        self.mode = Px4Mode.LAND
        self._failsafe_since_s = None
        self._demand = Demand(None, (0.0, 0.0, self.params["MPC_LAND_SPEED"]), nav.yaw_rad)
        self._hold_xy = (nav.n_m, nav.e_m)
        if self.landed_state != LandedState.ON_GROUND:
            self.landed_state = LandedState.LANDING
        self._event("landing")
        return MavResult.ACCEPTED

    def set_mode(self, main_mode: int, sub_mode: int, nav: NavEstimate, wall_s: float) -> MavResult:
        """DO_SET_MODE with PX4 main/sub mode (param2/param3)."""
        if self.crashed:
            return MavResult.DENIED
        mode = _px4(main_mode, sub_mode if main_mode == 4 else 0)
        if mode == Px4Mode.OFFBOARD:
            if wall_s - self._last_sp_wall_s > OFFBOARD_ALIVE_WALL_S or self._offboard is None:
                return MavResult.TEMPORARILY_REJECTED
            self.mode = Px4Mode.OFFBOARD
            self._failsafe_since_s = None
            self._event("offboard")
            return MavResult.ACCEPTED
        if mode == Px4Mode.LOITER:
            self._hold(nav)
            self._event("hold")
            return MavResult.ACCEPTED
        if mode == Px4Mode.LAND:
            return self.land(nav)
        if mode == Px4Mode.TAKEOFF:
            return self.takeoff(nav)
        if mode == Px4Mode.POSCTL:
            self._hold(nav)
            self.mode = Px4Mode.POSCTL
            return MavResult.ACCEPTED
        return MavResult.UNSUPPORTED

    def on_setpoint(self, target: SetpointTarget, sim_s: float, wall_s: float) -> None:
        """A setpoint arrived (any mode): it keeps the offboard stream alive."""
        self._offboard = target
        self._last_sp_wall_s = wall_s
        self._last_sp_sim_s = sim_s

    def refresh_stream(self, until_sim_s: float, wall_s: float) -> None:
        """Lockstep: a committed step counts as a fresh setpoint while the wall-clock stream is alive."""
        if wall_s - self._last_sp_wall_s <= OFFBOARD_ALIVE_WALL_S:
            self._last_sp_sim_s = max(self._last_sp_sim_s, until_sim_s)

    def crash(self, why: str) -> None:
        """A collision ended this flight: motors cut, no command is accepted any more."""
        self.crashed = True
        self._disarm(f"crashed: {why}")

    # ----------------------------------------------------------------- periodic update
    def update(self, nav: NavEstimate, on_ground: bool, sim_s: float) -> Demand | None:
        """Advance timers and mode logic; return the controller demand, or None for motors off.

        Parameters
        ----------
        nav : NavEstimate
            Current estimate in local NED.
        on_ground : bool
            The land detector's verdict (feet in contact and nearly still).
        sim_s : float
            Simulated time, s.
        """
        self._t_s = sim_s
        if not self.armed:
            self.landed_state = LandedState.ON_GROUND
            return None
        self._update_landed(nav, on_ground, sim_s)
        if not self.armed:
            return None
        if self.mode == Px4Mode.OFFBOARD:
            if sim_s - self._last_sp_sim_s > self.params["COM_OF_LOSS_T"]:
                self._hold(nav)
                self._failsafe_since_s = sim_s
                self._event("failsafe: offboard setpoints lost, holding")
            else:
                return self._offboard_demand()
        failsafe_due = self._failsafe_since_s is not None and self.mode == Px4Mode.LOITER and (
            sim_s - self._failsafe_since_s >= self.params["COM_FAIL_ACT_T"]
        )
        if failsafe_due:
            self._failsafe_since_s = None
            if int(self.params["COM_OBL_RC_ACT"]) == 4:
                self.land(nav)
                self._event("failsafe: landing")
        if self.mode == Px4Mode.TAKEOFF and abs(-nav.d_m - self._takeoff_alt_m) < self.params["NAV_ACC_RAD"]:
            self.mode = Px4Mode.LOITER  # hold at the take-off setpoint, as PX4's navigator does
            self._event("takeoff complete, holding")
        if self.mode == Px4Mode.LAND:
            n, e = self._hold_xy
            speed = self.params["MPC_LAND_SPEED"]
            self._demand = Demand((n, e, nav.d_m), (0.0, 0.0, speed), self._demand.yaw_rad)
        if self.landed_state == LandedState.ON_GROUND and self.mode != Px4Mode.TAKEOFF:
            return None
        return self._demand

    # ----------------------------------------------------------------- helpers
    def _offboard_demand(self) -> Demand:
        sp = self._offboard
        assert sp is not None
        return Demand(sp.pos_ned_m, sp.vel_ned_m_s, sp.yaw_rad, sp.yaw_rate_rad_s or 0.0)

    def _hold(self, nav: NavEstimate) -> None:
        self.mode = Px4Mode.LOITER
        alt_d = nav.d_m if self.landed_state != LandedState.ON_GROUND else 0.0
        self._demand = Demand((nav.n_m, nav.e_m, alt_d), None, wrap_pi(nav.yaw_rad))

    def _update_landed(self, nav: NavEstimate, on_ground: bool, sim_s: float) -> None:
        if self.landed_state == LandedState.TAKEOFF and not on_ground:
            self.landed_state = LandedState.IN_AIR
        elif self.landed_state in (LandedState.IN_AIR, LandedState.LANDING) and on_ground:
            if self.mode == Px4Mode.LAND or self._demand_descends():
                self.landed_state = LandedState.ON_GROUND
                self._touchdown_at_s = sim_s
                self._event("landed")
        elif self.landed_state == LandedState.ON_GROUND and not on_ground:
            self.landed_state = LandedState.IN_AIR
        if self.landed_state == LandedState.ON_GROUND:
            if self.mode == Px4Mode.OFFBOARD and self._offboard_wants_air(nav):
                self.landed_state = LandedState.TAKEOFF
                return
            since = self._touchdown_at_s if self._touchdown_at_s is not None else self._armed_at_s
            limit = self.params["COM_DISARM_LAND" if self._touchdown_at_s is not None else "COM_DISARM_PRFLT"]
            if limit >= 0 and sim_s - since >= limit:
                self._disarm("auto-disarmed on the ground")

    def _demand_descends(self) -> bool:
        sp = self._offboard if self.mode == Px4Mode.OFFBOARD else None
        if sp is None:
            return self.mode == Px4Mode.LAND
        if sp.vel_ned_m_s is not None and sp.pos_ned_m is None:
            return sp.vel_ned_m_s[2] > 0.0
        return sp.pos_ned_m is not None and sp.pos_ned_m[2] > -0.15

    def _offboard_wants_air(self, nav: NavEstimate) -> bool:
        sp = self._offboard
        if sp is None:
            return False
        if sp.pos_ned_m is not None:
            return sp.pos_ned_m[2] < nav.d_m - 0.15
        return sp.vel_ned_m_s is not None and sp.vel_ned_m_s[2] < -0.05

    def _disarm(self, why: str) -> None:
        self.armed = False
        self.landed_state = LandedState.ON_GROUND if not self.crashed else self.landed_state
        if self.mode in (Px4Mode.LAND, Px4Mode.OFFBOARD, Px4Mode.TAKEOFF):
            self.mode = Px4Mode.LOITER
        self._failsafe_since_s = None
        self._demand = None
        self._event(why)

    def _event(self, text: str) -> None:
        self.events.append(text)
