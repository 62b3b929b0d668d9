"""A mission's validity verdict (sitl_harness.summary.invalid_reasons) from its harness and its companions' faults."""

from __future__ import annotations

from types import SimpleNamespace

from companion.flightlog import FAULT_AUTOPILOT, FAULT_CAMERA, FAULT_LOCKSTEP_WAIT, FAULT_MESH
from sitl_harness.summary import invalid_reasons


def _harness(lockstep: bool, drops: list[tuple[int, float, str]] | None = None) -> SimpleNamespace:
    clock = SimpleNamespace(rejoins=[], drops=[]) if lockstep else None
    return SimpleNamespace(lockstep=clock, sim=SimpleNamespace(dt_s=1 / 120), compiled_in_flight=[],
                           lockstep_drops=drops or [])


def test_a_companion_dropped_while_its_process_ran_makes_the_mission_invalid() -> None:
    """Seen at a load of 17 on 2 cores: no heartbeat of any companion reached the harness for 3 s at t = 1 s, all
    three were dropped and ended "link lost"; a companion whose process ended (a crash into a wall ends its
    mission) is dropped as "ended", which is its outcome, not a fault of the run."""
    drops = [(0, 1.0, "gone (no heartbeat)"), (1, 40.0, "ended"), (2, 7.5, "silent")]
    assert invalid_reasons(_harness(lockstep=True, drops=drops), [None, None, None]) == [
        "uav0 dropped from the lockstep at t=1.0 s while its process ran (gone (no heartbeat))",
        "uav2 dropped from the lockstep at t=7.5 s while its process ran (silent)"]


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


def test_a_companion_without_its_mesh_or_camera_makes_the_mission_invalid() -> None:
    """Seen with a test suite on the machine beside a campaign: another process took uav2's mesh port between the
    mission's choice of free ports and the companion's bind; uav2 searched alone for 374 s, never heard the
    detection and hit a pillar. That was not the 3-UAV team the run claims to measure."""
    error = "cannot open the mesh link: [Errno 98] Address already in use"
    alone = SimpleNamespace(faults=[(0.0, FAULT_MESH, error)])
    blind = SimpleNamespace(faults=[(0.0, FAULT_CAMERA, "no frame source")])
    assert invalid_reasons(_harness(lockstep=True), [None, blind, alone]) == [
        "uav1: no frame source", f"uav2: {error}"]
    assert invalid_reasons(_harness(lockstep=False), [alone]) == [f"uav0: {error}"]  # in realtime too
