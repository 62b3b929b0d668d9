"""The commander's PX4 rules, without sockets."""

import math

from sitl_harness.flightstack import FlightStack, LandedState, MavResult, NavEstimate, Px4Mode, SetpointTarget
from sitl_harness.params import ParamTable

GROUND = NavEstimate(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
AIR = NavEstimate(0.0, 0.0, -1.5, 0.0, 0.0, 0.0, 0.0)
SP = SetpointTarget((1.0, 0.0, -1.5), None, 0.0, None)


def airborne() -> FlightStack:
    fs = FlightStack(ParamTable())
    assert fs.arm() == MavResult.ACCEPTED
    assert fs.takeoff(GROUND) == MavResult.ACCEPTED
    fs.update(GROUND, on_ground=False, sim_s=0.1)
    fs.update(AIR, on_ground=False, sim_s=3.0)
    assert fs.landed_state == LandedState.IN_AIR
    return fs


def test_takeoff_needs_arming_and_reaches_hold() -> None:
    fs = FlightStack(ParamTable())
    assert fs.takeoff(GROUND) == MavResult.DENIED
    fs = airborne()
    nav = NavEstimate(0.0, 0.0, -fs.params["MIS_TAKEOFF_ALT"], 0.0, 0.0, 0.0, 0.0)
    fs.update(nav, on_ground=False, sim_s=4.0)
    assert fs.mode == Px4Mode.LOITER


def test_disarm_refused_in_air_unless_forced() -> None:
    fs = airborne()
    assert fs.disarm() == MavResult.DENIED
    assert fs.armed
    assert fs.disarm(force=True) == MavResult.ACCEPTED
    assert not fs.armed


def test_offboard_rejected_without_stream() -> None:
    fs = airborne()
    assert fs.set_mode(6, 0, AIR, wall_s=10.0) == MavResult.TEMPORARILY_REJECTED
    fs.on_setpoint(SP, sim_s=3.0, wall_s=10.0)
    assert fs.set_mode(6, 0, AIR, wall_s=10.6) == MavResult.TEMPORARILY_REJECTED  # stream went stale
    fs.on_setpoint(SP, sim_s=3.0, wall_s=10.7)
    assert fs.set_mode(6, 0, AIR, wall_s=10.8) == MavResult.ACCEPTED
    assert fs.mode == Px4Mode.OFFBOARD


def test_setpoint_loss_holds_then_lands_then_disarms() -> None:
    fs = airborne()
    fs.on_setpoint(SP, sim_s=3.0, wall_s=0.0)
    fs.set_mode(6, 0, AIR, wall_s=0.1)
    demand = fs.update(AIR, on_ground=False, sim_s=3.5)
    assert demand is not None and demand.pos_ned_m == SP.pos_ned_m
    fs.update(AIR, on_ground=False, sim_s=4.1)  # COM_OF_LOSS_T = 1 s after the last setpoint
    assert fs.mode == Px4Mode.LOITER
    fs.update(AIR, on_ground=False, sim_s=4.1 + fs.params["COM_FAIL_ACT_T"] - 0.1)
    assert fs.mode == Px4Mode.LOITER
    fs.update(AIR, on_ground=False, sim_s=4.1 + fs.params["COM_FAIL_ACT_T"] + 0.01)
    assert fs.mode == Px4Mode.LAND
    fs.update(GROUND, on_ground=True, sim_s=20.0)
    assert fs.landed_state == LandedState.ON_GROUND and fs.armed
    fs.update(GROUND, on_ground=True, sim_s=20.0 + fs.params["COM_DISARM_LAND"] + 0.01)
    assert not fs.armed
    assert any("failsafe" in e for e in fs.events)


def test_lockstep_commit_keeps_stream_fresh_only_while_streaming() -> None:
    fs = airborne()
    fs.on_setpoint(SP, sim_s=3.0, wall_s=100.0)
    fs.set_mode(6, 0, AIR, wall_s=100.0)
    fs.refresh_stream(until_sim_s=10.0, wall_s=100.2)  # stream alive: the step counts as fresh
    fs.update(AIR, on_ground=False, sim_s=10.0)
    assert fs.mode == Px4Mode.OFFBOARD
    fs.refresh_stream(until_sim_s=20.0, wall_s=101.0)  # no setpoint for 1 s of wall time: not fresh
    fs.update(AIR, on_ground=False, sim_s=11.5)
    assert fs.mode == Px4Mode.LOITER


def test_crash_refuses_everything() -> None:
    fs = airborne()
    fs.crash("collision with pillar")
    assert not fs.armed
    assert fs.arm() == MavResult.DENIED
    assert fs.update(AIR, on_ground=False, sim_s=5.0) is None
    assert math.isfinite(fs.params["MIS_TAKEOFF_ALT"])


def test_auto_disarm_without_takeoff() -> None:
    fs = FlightStack(ParamTable())
    fs.arm()
    fs.update(GROUND, on_ground=True, sim_s=fs.params["COM_DISARM_PRFLT"] + 0.01)
    assert not fs.armed
