"""The autopilot emulator's parameters, PX4-style: one table of every parameter's name, default, unit and range.

:data:`PARAMS` holds each parameter once, with PX4's name, its default in PX4's unit (degrees, not radians), its
bounds and a one-line meaning, as PX4's parameter YAML files do. Two users draw on it:

* :class:`ParamTable`, the emulator's live store of the parameters it serves over MAVLink (``served``: listed by
  PARAM_REQUEST_LIST in this order, set by PARAM_SET within their bounds, and by ``--param``); PARAM_SET of any
  other name is ignored with a STATUSTEXT, as PX4 does for an unknown one. Values are floats internally; MAVLink
  carries REAL32 (type 9) or INT32 (type 6).
* :class:`sitl_harness.control.ControllerParams`, whose fields named after a PX4 parameter take their defaults
  from here (converted to SI units) and, for the served ones, their live values from a :class:`ParamTable`
  (:meth:`~sitl_harness.control.ControllerParams.from_params`).

The bounds of the parameters that are not served are the emulator's own wide ones around the default (nothing sets
them at run time); PX4's published ranges may be narrower.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["PARAMS", "PARAM_INT32", "PARAM_REAL32", "ParamSpec", "ParamTable", "default_params", "param_spec"]

PARAM_INT32 = 6
PARAM_REAL32 = 9


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: PX4 name, default (in ``unit``), unit, bounds, a one-line meaning, MAVLink type, and whether
    the emulator serves it over MAVLink."""

    name: str
    default: float
    unit: str
    min_value: float
    max_value: float
    doc: str
    mav_type: int = PARAM_REAL32
    served: bool = False


def _served(name: str, default: float, unit: str, lo: float, hi: float, doc: str,
            mav_type: int = PARAM_REAL32) -> ParamSpec:
    return ParamSpec(name, default, unit, lo, hi, doc, mav_type, served=True)


#: Every parameter of the emulator. The served ones first, in their MAVLink order (PARAM_VALUE.param_index).
PARAMS: tuple[ParamSpec, ...] = (
    # commander and navigator (sitl_harness.flightstack), served
    _served("MIS_TAKEOFF_ALT", 2.5, "m", 0.0, 80.0, "take-off altitude above home"),
    _served("MPC_TKO_SPEED", 1.5, "m/s", 0.1, 5.0, "take-off climb speed"),
    _served("MPC_LAND_SPEED", 0.7, "m/s", 0.1, 3.0, "landing descent speed"),
    _served("COM_OF_LOSS_T", 1.0, "s", 0.0, 60.0, "offboard setpoint loss timeout (sim time)"),
    _served("COM_OBL_RC_ACT", 4, "", 0, 7, "offboard-loss action after the hold: 4 land, 5 hold", PARAM_INT32),
    _served("COM_FAIL_ACT_T", 5.0, "s", 0.0, 25.0, "hold this long before the failsafe action"),
    _served("COM_DISARM_LAND", 2.0, "s", -1.0, 20.0, "auto-disarm after landing (-1 off)"),
    _served("COM_DISARM_PRFLT", 10.0, "s", -1.0, 20.0, "auto-disarm if no take-off (-1 off)"),
    # velocity limits of the position controller (sitl_harness.control), served
    _served("MPC_XY_VEL_MAX", 2.0, "m/s", 0.0, 20.0, "maximum horizontal speed (PX4 12 m/s; indoor 2)"),
    _served("MPC_Z_VEL_MAX_UP", 1.5, "m/s", 0.5, 8.0, "maximum climb speed (PX4 3 m/s; indoor 1.5)"),
    _served("MPC_Z_VEL_MAX_DN", 1.0, "m/s", 0.5, 4.0, "maximum descent speed (PX4 1.5 m/s; indoor 1)"),
    _served("NAV_ACC_RAD", 0.1, "m", 0.05, 10.0, "take-off acceptance radius"),
    # position and velocity loops (mc_pos_control); velocity gains in acceleration units, as PX4's *_ACC
    ParamSpec("MPC_XY_P", 0.95, "1/s", 0.0, 2.0, "horizontal position gain"),
    ParamSpec("MPC_Z_P", 1.2, "1/s", 0.0, 2.0, "vertical position gain"),
    ParamSpec("MPC_XY_VEL_P_ACC", 2.5, "1/s", 0.0, 10.0, "horizontal velocity gain, m/s^2 per m/s"),
    ParamSpec("MPC_XY_VEL_I_ACC", 0.4, "1/s^2", 0.0, 60.0, "horizontal velocity integral gain, m/s^2 per m"),
    ParamSpec("MPC_XY_VEL_D_ACC", 0.2, "", 0.0, 2.0, "horizontal velocity derivative gain, m/s^2 per m/s^2"),
    ParamSpec("MPC_Z_VEL_P_ACC", 4.0, "1/s", 0.0, 15.0, "vertical velocity gain, m/s^2 per m/s"),
    ParamSpec("MPC_Z_VEL_I_ACC", 2.0, "1/s^2", 0.0, 3.0, "vertical velocity integral gain, m/s^2 per m"),
    ParamSpec("MPC_Z_VEL_D_ACC", 0.0, "", 0.0, 2.0, "vertical velocity derivative gain, m/s^2 per m/s^2"),
    ParamSpec("MPC_ACC_HOR", 3.0, "m/s^2", 0.0, 15.0, "limit on the horizontal acceleration demand"),
    ParamSpec("MPC_TILTMAX_AIR", 35.0, "deg", 1.0, 89.0, "maximum tilt of the thrust vector (PX4 45; indoor 35)"),
    ParamSpec("MPC_THR_MIN", 0.08, "", 0.0, 1.0, "minimum collective thrust fraction in flight"),
    ParamSpec("MPC_THR_MAX", 1.0, "", 0.0, 1.0, "maximum collective thrust fraction in flight"),
    ParamSpec("MPC_THR_XY_MARG", 0.3, "", 0.0, 0.5, "horizontal thrust margin kept when vertical thrust saturates"),
    ParamSpec("MPC_VELD_LP", 5.0, "Hz", 0.0, 100.0, "low-pass cut-off on the velocity derivative of the D term"),
    # attitude loop (mc_att_control)
    ParamSpec("MC_ROLL_P", 6.5, "1/s", 0.0, 20.0, "roll attitude gain"),
    ParamSpec("MC_PITCH_P", 6.5, "1/s", 0.0, 20.0, "pitch attitude gain"),
    ParamSpec("MC_YAW_P", 2.8, "1/s", 0.0, 10.0, "yaw attitude gain"),
    ParamSpec("MC_YAW_WEIGHT", 0.4, "", 0.0, 1.0, "weight of yaw relative to roll and pitch in the attitude error"),
    ParamSpec("MC_ROLLRATE_MAX", 220.0, "deg/s", 0.0, 1800.0, "maximum roll rate"),
    ParamSpec("MC_PITCHRATE_MAX", 220.0, "deg/s", 0.0, 1800.0, "maximum pitch rate"),
    ParamSpec("MC_YAWRATE_MAX", 90.0, "deg/s", 0.0, 1800.0, "maximum yaw rate (PX4 200; indoor 90)"),
    # rate loop (mc_rate_control): outputs are normalised torques (a torque of 1 moves each rotor's thrust
    # fraction by +-0.5); P per rad/s, I per rad, D per rad/s^2
    ParamSpec("MC_ROLLRATE_P", 0.25, "", 0.0, 1.0, "roll rate gain"),
    ParamSpec("MC_ROLLRATE_I", 0.2, "", 0.0, 5.0, "roll rate integral gain"),
    ParamSpec("MC_ROLLRATE_D", 0.003, "", 0.0, 0.1, "roll rate derivative gain"),
    ParamSpec("MC_RR_INT_LIM", 0.3, "", 0.0, 1.0, "roll rate integrator limit"),
    ParamSpec("MC_PITCHRATE_P", 0.25, "", 0.0, 1.0, "pitch rate gain"),
    ParamSpec("MC_PITCHRATE_I", 0.2, "", 0.0, 5.0, "pitch rate integral gain"),
    ParamSpec("MC_PITCHRATE_D", 0.003, "", 0.0, 0.1, "pitch rate derivative gain"),
    ParamSpec("MC_PR_INT_LIM", 0.3, "", 0.0, 1.0, "pitch rate integrator limit"),
    ParamSpec("MC_YAWRATE_P", 0.6, "", 0.0, 2.0, "yaw rate gain"),
    ParamSpec("MC_YAWRATE_I", 0.3, "", 0.0, 5.0, "yaw rate integral gain"),
    ParamSpec("MC_YAWRATE_D", 0.0, "", 0.0, 0.1, "yaw rate derivative gain"),
    ParamSpec("MC_YR_INT_LIM", 0.3, "", 0.0, 1.0, "yaw rate integrator limit"),
    ParamSpec("IMU_DGYRO_CUTOFF", 30.0, "Hz", 0.0, 1000.0, "low-pass cut-off of the angular acceleration (D term)"),
)

_BY_NAME = {s.name: s for s in PARAMS}
_SERVED = tuple(s for s in PARAMS if s.served)


def param_spec(name: str) -> ParamSpec:
    """The spec of parameter ``name`` (KeyError for a name not in :data:`PARAMS`)."""
    return _BY_NAME[name]


class ParamTable:
    """Name -> value store of the served parameters, with PX4 ordering (index = position among them)."""

    def __init__(self, overrides: dict[str, float] | None = None) -> None:
        self.specs = {s.name: s for s in _SERVED}
        self.names = [s.name for s in _SERVED]
        self.values = {s.name: float(s.default) for s in _SERVED}
        for name, value in (overrides or {}).items():
            if not self.set(name, value):
                raise ValueError(f"unknown or out-of-range autopilot parameter {name}={value!r}")

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def __contains__(self, name: object) -> bool:
        return name in self.values

    def __len__(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        """Index of ``name`` in the table (PARAM_VALUE.param_index)."""
        return self.names.index(name)

    def set(self, name: str, value: float) -> bool:
        """Set a parameter; return False for an unknown name or a value out of bounds."""
        spec = self.specs.get(name)
        if spec is None or not (spec.min_value <= value <= spec.max_value):
            return False
        self.values[name] = float(round(value)) if spec.mav_type == PARAM_INT32 else float(value)
        return True


def default_params() -> ParamTable:
    """A fresh table with PX4-like defaults."""
    return ParamTable()
