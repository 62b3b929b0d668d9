"""A mission's validity verdict (sitl_harness.run.invalid_reasons) from its harness and its companions' faults."""

from __future__ import annotations

from types import SimpleNamespace

from companion.flightlog import FAULT_AUTOPILOT, FAULT_LOCKSTEP_WAIT
from sitl_harness.run import invalid_reasons


def _harness(lockstep: bool) -> SimpleNamespace:
    clock = SimpleNamespace(rejoins=[], drops=[]) if lockstep else None
    return SimpleNamespace(lockstep=clock, sim=SimpleNamespace(dt_s=1 / 120), compiled_in_flight=[])


def test_an_autopilot_command_that_failed_on_wall_time_makes_a_lockstep_mission_invalid() -> None:
    """Seen at a load of 16 on 2 cores: MAVSDK set the take-off altitude five times without an answer and every UAV
    'failed' at t = 1 s; such a run measured the machine, not the search, and must be redone, not counted."""
    error = "ActionError: PARAMETER_ERROR; origin: set_takeoff_altitude()"
    failed = SimpleNamespace(faults=[(1.0, FAULT_AUTOPILOT, error)])
    fine = SimpleNamespace(faults=[(3.0, "offboard", "attempt 1 refused")])
    reasons = invalid_reasons(_harness(lockstep=True), [failed, fine, None])
    assert reasons == [f"uav0: an autopilot command failed: {error}"]
    assert invalid_reasons(_harness(lockstep=False), [failed, fine, None]) == []  # realtime: a real failure


def test_waits_past_their_limit_are_one_reason_per_companion() -> None:
    late = SimpleNamespace(faults=[(t, FAULT_LOCKSTEP_WAIT, f"step ending at t={t:.2f} s ran past its wait")
                                   for t in (2.0, 2.1, 2.2)])
    assert invalid_reasons(_harness(lockstep=True), [None, late]) == [
        "uav1: step ending at t=2.00 s ran past its wait (3 such steps)"]
