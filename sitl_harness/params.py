"""The autopilot emulator's parameter table, with PX4's names, types and meanings.

Only parameters that the emulator honours are listed; PARAM_SET of an unknown name is ignored with a
STATUSTEXT, as PX4 does. Values are floats internally; MAVLink carries REAL32 (type 9) or INT32 (type 6).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["PARAM_INT32", "PARAM_REAL32", "ParamSpec", "ParamTable", "default_params"]

PARAM_INT32 = 6
PARAM_REAL32 = 9


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: PX4 name, default, MAVLink type, bounds and a one-line meaning."""

    name: str
    default: float
    mav_type: int
    min_value: float
    max_value: float
    doc: str


_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("MIS_TAKEOFF_ALT", 2.5, PARAM_REAL32, 0.0, 80.0, "take-off altitude above home, m"),
    ParamSpec("MPC_TKO_SPEED", 1.5, PARAM_REAL32, 0.1, 5.0, "take-off climb speed, m/s"),
    ParamSpec("MPC_LAND_SPEED", 0.7, PARAM_REAL32, 0.1, 3.0, "landing descent speed, m/s"),
    ParamSpec("COM_OF_LOSS_T", 1.0, PARAM_REAL32, 0.0, 60.0, "offboard setpoint loss timeout, s (sim time)"),
    ParamSpec("COM_OBL_RC_ACT", 4, PARAM_INT32, 0, 7, "offboard-loss action after the hold: 4 land, 5 hold"),
    ParamSpec("COM_FAIL_ACT_T", 5.0, PARAM_REAL32, 0.0, 25.0, "hold this long before the failsafe action, s"),
    ParamSpec("COM_DISARM_LAND", 2.0, PARAM_REAL32, -1.0, 20.0, "auto-disarm after landing, s (-1 off)"),
    ParamSpec("COM_DISARM_PRFLT", 10.0, PARAM_REAL32, -1.0, 20.0, "auto-disarm if no take-off, s (-1 off)"),
    ParamSpec("MPC_XY_VEL_MAX", 2.0, PARAM_REAL32, 0.0, 20.0, "maximum horizontal speed, m/s"),
    ParamSpec("MPC_Z_VEL_MAX_UP", 1.5, PARAM_REAL32, 0.5, 8.0, "maximum climb speed, m/s"),
    ParamSpec("MPC_Z_VEL_MAX_DN", 1.0, PARAM_REAL32, 0.5, 4.0, "maximum descent speed, m/s"),
    ParamSpec("NAV_ACC_RAD", 0.1, PARAM_REAL32, 0.05, 10.0, "take-off acceptance radius, m"),
)


class ParamTable:
    """Name -> value store with PX4 ordering (index = position in the table)."""

    def __init__(self, overrides: dict[str, float] | None = None) -> None:
        self.specs = {s.name: s for s in _SPECS}
        self.names = [s.name for s in _SPECS]
        self.values = {s.name: float(s.default) for s in _SPECS}
        for name, value in (overrides or {}).items():
            if not self.set(name, value):
                raise ValueError(f"unknown or out-of-range autopilot parameter {name}={value!r}")

    def __getitem__(self, name: str) -> float:
        return self.values[name]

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
