"""The emulator's one parameter table (sitl_harness.params.PARAMS) and its two users: the MAVLink ParamTable and
the flight controller's ControllerParams."""

from __future__ import annotations

import dataclasses
import math

import pytest

from sitl_harness.control import ControllerParams
from sitl_harness.params import PARAM_INT32, PARAMS, ParamTable, param_spec

#: The controller's fields that are the emulator's own, not PX4 parameters.
OWN = {"dt_s", "pos_divisor", "mpc_thr_hover"}


def test_every_parameter_is_defined_once_with_its_default_inside_its_bounds() -> None:
    names = [s.name for s in PARAMS]
    assert len(names) == len(set(names))
    for s in PARAMS:
        assert s.min_value <= s.default <= s.max_value, s
        assert s.doc and s.name.isupper(), s


def test_the_served_parameters_keep_their_mavlink_order() -> None:
    table = ParamTable()
    assert table.names == ["MIS_TAKEOFF_ALT", "MPC_TKO_SPEED", "MPC_LAND_SPEED", "COM_OF_LOSS_T", "COM_OBL_RC_ACT",
                           "COM_FAIL_ACT_T", "COM_DISARM_LAND", "COM_DISARM_PRFLT", "MPC_XY_VEL_MAX",
                           "MPC_Z_VEL_MAX_UP", "MPC_Z_VEL_MAX_DN", "NAV_ACC_RAD"]
    assert table.specs["COM_OBL_RC_ACT"].mav_type == PARAM_INT32
    assert "MPC_XY_P" not in table  # a controller gain is not served: PARAM_SET of it is ignored, as before
    with pytest.raises(ValueError, match="MPC_XY_P"):
        ParamTable({"MPC_XY_P": 1.0})


def test_every_controller_field_but_its_own_is_a_parameter_of_the_table_in_si_units() -> None:
    cp = ControllerParams()
    for f in dataclasses.fields(ControllerParams):
        if f.name in OWN:
            assert "px4" not in f.metadata
            continue
        spec = param_spec(f.metadata["px4"])
        si = math.radians(spec.default) if spec.unit.startswith("deg") else spec.default
        assert getattr(cp, f.name) == si, f.name
    assert cp.mpc_tiltmax_air_rad == math.radians(35.0) and cp.mc_yawrate_max_rad_s == math.radians(90.0)


def test_the_controller_takes_the_served_parameters_from_the_live_table() -> None:
    assert ControllerParams.from_params(ParamTable()) == ControllerParams()
    table = ParamTable({"MPC_XY_VEL_MAX": 1.25, "MPC_Z_VEL_MAX_DN": 0.75, "MIS_TAKEOFF_ALT": 1.5})
    assert ControllerParams.from_params(table) == ControllerParams(mpc_xy_vel_max_m_s=1.25, mpc_z_vel_max_dn_m_s=0.75)
