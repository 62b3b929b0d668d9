"""The mission's validity faults (issue 13): a lockstep wait run past, a compilation once the clock runs."""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator
from pathlib import Path
from types import SimpleNamespace

import pytest

from companion import clock as clock_module
from companion.config import load_config
from companion.flightlog import FAULT_AUTOPILOT, FAULT_COMPILED_IN_FLIGHT, FAULT_LOCKSTEP_WAIT
from companion.mission import Mission
from tests.conftest import SCENARIO_ONE


@pytest.fixture
def mission(tmp_path: Path) -> Mission:
    path = tmp_path / "uav0.toml"
    path.write_text(f'[scenario]\npath = "{SCENARIO_ONE}"\n[clock]\nmode = "lockstep"\n[log]\ndir = "{tmp_path}"\n')
    m = Mission(load_config(path))
    m.clock.lockstep = True
    return m


def _queues(t_s: float | None) -> SimpleNamespace:
    """A link's sample queues, holding the last samples of a step ending at ``t_s`` (None: empty)."""
    if t_s is None:
        return SimpleNamespace(odometry=[], attitude=[], rangers=[])
    sample = SimpleNamespace(t_s=t_s)
    return SimpleNamespace(odometry=[sample], attitude=[sample], rangers=[sample] * 6)


def test_a_step_that_runs_past_its_telemetry_wait_is_a_fault(mission: Mission,
                                                             monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(clock_module, "LOCKSTEP_WAIT_S", 0.05)
    asyncio.run(mission.clock.telemetry_until(_queues(None), 3.0))
    assert mission.result.faults == [f"{FAULT_LOCKSTEP_WAIT}: step ending at t=3.00 s ran past its telemetry wait "
                                     "(0.05 s): odometry, attitude, rangers incomplete"]


def test_telemetry_there_at_the_limit_is_no_fault(mission: Mission, monkeypatch: pytest.MonkeyPatch) -> None:
    """A process stopped while it waited finds the limit passed: what arrived meanwhile still counts."""
    monkeypatch.setattr(clock_module, "LOCKSTEP_WAIT_S", 0.0)
    asyncio.run(mission.clock.telemetry_until(_queues(3.0), 3.0))
    assert mission.result.faults == []


def test_a_step_without_its_camera_frame_is_a_fault(mission: Mission, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(clock_module, "LOCKSTEP_WAIT_S", 0.05)
    mission.clock.sim_s = 2.0
    old = SimpleNamespace(t_s=1.0)
    frames = iter([old])
    camera = SimpleNamespace(read=lambda timeout_s: next(frames, None))
    assert mission.clock.frame(camera) is old  # the newest older frame, after the fault
    assert mission.result.faults == [f"{FAULT_LOCKSTEP_WAIT}: step ending at t=2.00 s ran past its camera wait "
                                     "(0.05 s): no frame of the step"]


def test_a_compilation_is_a_fault_once_the_clock_runs(mission: Mission) -> None:
    mission._on_compile("jit_step", 12.0)  # the warm-up's, before the first commit
    assert mission.result.faults == []
    mission.clock.started, mission.clock.t_s = True, 4.2
    mission._on_compile("raycast_many", 1.5)
    assert mission.result.faults == [f"{FAULT_COMPILED_IN_FLIGHT}: raycast_many compiled at t=4.2 s, after the clock "
                                     "started (1.5 s)"]


class _MavsdkStyleError(Exception):
    """Stands for a MAVSDK plugin's error (ActionError, OffboardError): its class lives in a mavsdk module."""


_MavsdkStyleError.__module__ = "mavsdk.plugins.action"


@pytest.mark.parametrize(("error", "kind"), [(_MavsdkStyleError("DENIED"), FAULT_AUTOPILOT),
                                             (AttributeError("'Mission' object has no attribute 'mesh'"), "internal")])
def test_an_unexpected_error_is_the_autopilots_only_when_mavsdk_raised_it(tmp_path: Path, error: Exception,
                                                                          kind: str) -> None:
    """Seen: a bug of ours (an AttributeError) reported as "an autopilot command failed", which a lockstep campaign
    counts as an invalid run (the machine's fault) instead of a failure of the software."""
    path = tmp_path / "uav0.toml"
    path.write_text(f'[scenario]\npath = "{SCENARIO_ONE}"\n[camera]\nsource = "none"\n[log]\ndir = "{tmp_path}"\n')

    @contextlib.asynccontextmanager
    async def link_factory(cfg: object) -> AsyncIterator[SimpleNamespace]:
        yield SimpleNamespace()

    m = Mission(load_config(path), link_factory=link_factory)

    async def fly(camera: object) -> None:
        raise error

    m._fly = fly  # type: ignore[method-assign]
    result = asyncio.run(m.run())
    assert result.outcome == "failed"
    assert [f.split(":")[0] for f in result.faults] == [kind]
