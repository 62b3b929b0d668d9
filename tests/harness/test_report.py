"""`sitl_harness.report`: collision details and the trajectories figure, on synthetic logs.

The logs are written with the project's own writers (the harness's TruthLog, the companion's FlightLog), in
the layout `sitl-harness run` leaves: DIR/truth.mcap and DIR/uav<i>/<flight log>.mcap.
"""

from __future__ import annotations

import math
import struct
import time
from pathlib import Path

import numpy as np
import pytest

from companion.flightlog import FlightLog
from companion.world import load_scenario
from sitl_harness.report import (
    SIGMA_BAND_MIN_M,
    TRAJECTORIES_SIZE_PX,
    MissionLogs,
    collision_details,
    plot_trajectories,
)
from sitl_harness.truthlog import TruthLog
from tests.conftest import SCENARIO_TWO

# uav0 flies east along y = 2 and hits pillar_sw at 12.0 s in search; uav1 and uav2 meet at 20.0 s, uav1 in
# "ack hold", uav2 without a flight log.
COV = [[0.09, 0.02, 0.0], [0.02, 0.04, 0.0], [0.0, 0.0, math.radians(4.0) ** 2]]


def _write_logs(out: Path, seconds: float = 25.0, rate_hz: float = 10.0) -> Path:
    truth = out / "truth.mcap"
    with TruthLog(truth, 3) as log:
        for k in range(int(seconds * rate_hz) + 1):
            t = k / rate_hz
            log.pose(0, t, (-8.0 + 0.5 * t, 2.0, 1.2), math.radians(10.0))
            log.pose(1, t, (3.0, 8.0 - 0.1 * t, 1.0), math.radians(-90.0))
            log.pose(2, t, (3.0, 5.0, 1.0), 0.0)
        log.event(0, 0.5, "armed")
        log.event(0, 12.0, "crashed: collision with pillar_sw")
        log.event(1, 20.0, "crashed: collision with uav2")
        log.event(2, 20.0, "crashed: collision with uav1")
        log.event(1, 21.0, "landed")
    for uav, phases in ((0, [(0.0, "take-off"), (3.0, "init hover"), (6.0, "search")]),
                        (1, [(0.0, "take-off"), (5.0, "search"), (19.5, "ack hold")])):
        with FlightLog(out / f"uav{uav}", {"uav": {"index": uav}}, seed=uav, version="test",
                       uav_name=f"uav{uav}", camera_jpeg_hz=0.0) as flog:
            for t, phase in phases:
                flog.phase(t, phase)
            for k in range(int(seconds * rate_hz) + 1):
                t = k / rate_hz
                x = -8.0 + 0.5 * t + 0.3 if uav == 0 else 3.0
                y = 2.0 if uav == 0 else 8.0 - 0.1 * t
                flog.ekf(t, {"x_m": x, "y_m": y, "z_m": 1.1, "yaw_rad": math.radians(12.0), "covariance": COV})
                # the forward ranger reads the time, so the last one before the collision is recognisable
                flog.rangers(t, [t, 3.0, 1.5, float("nan"), 2.3, 1.2 + uav])
                flog.action(t, k, "east" if k % 2 else "north", "reflex" if k == 119 else "policy",
                            f"step {k}")
    return truth


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> MissionLogs:
    out = tmp_path_factory.mktemp("mission")
    return MissionLogs.read(out, _write_logs(out), 3)


def test_each_collision_is_explained_from_the_logs_at_its_time(logs: MissionLogs) -> None:
    details = collision_details(logs.events, logs.truth, logs.tracks)
    assert [(d["uav"], d["t_s"], d["object"]) for d in details] == [
        (0, 12.0, "pillar_sw"), (1, 20.0, "uav2"), (2, 20.0, "uav1")]  # "armed" and "landed" are no collisions
    wall, uav1, uav2 = details
    assert wall["phase"] == "search" and uav1["phase"] == "ack hold"
    assert wall["true_pose"] == {"x_m": -2.0, "y_m": 2.0, "z_m": 1.2, "yaw_deg": 10.0}
    assert wall["estimated_pose"] == {"x_m": -1.7, "y_m": 2.0, "z_m": 1.1, "yaw_deg": 12.0}
    # sqrt of the largest eigenvalue of [[0.09, 0.02], [0.02, 0.04]], and the yaw's 4 degrees
    assert wall["sigma_m"] == pytest.approx(math.sqrt(0.065 + math.sqrt(0.025**2 + 0.02**2)), abs=1e-3)
    assert wall["yaw_sigma_deg"] == pytest.approx(4.0, abs=0.01)
    assert wall["rangers_m"] == [12.0, 3.0, 1.5, None, 2.3, 1.2]  # forward .. down; right never read
    assert (wall["last_action"], wall["chosen_by"], wall["last_action_reason"]) == ("north", "policy", "step 120")
    assert uav1["true_pose"]["y_m"] == 6.0 and uav1["rangers_m"][0] == 20.0 and uav1["rangers_m"][5] == 2.2
    # no flight log: the truth only
    assert uav2["phase"] == "unknown" and uav2["estimated_pose"] is None and uav2["chosen_by"] is None
    assert uav2["rangers_m"] == [None] * 6 and uav2["true_pose"] == {"x_m": 3.0, "y_m": 5.0, "z_m": 1.0,
                                                                     "yaw_deg": 0.0}


def test_the_values_are_the_last_logged_at_or_before_the_collision(logs: MissionLogs) -> None:
    just_before = [{"t_s": 11.95, "uav": 0, "event": "crashed: collision with hall wall"},
                   {"t_s": 0.0, "uav": 0, "event": "crashed: collision with ceiling"}]
    early, first = collision_details(just_before, logs.truth, logs.tracks)
    assert early["rangers_m"][0] == 11.9 and early["last_action"] == "east" and early["chosen_by"] == "reflex"
    assert early["object"] == "hall wall" and first["object"] == "ceiling" and first["phase"] == "take-off"
    before_any = collision_details([{"t_s": -1.0, "uav": 1, "event": "crashed: collision with uav0"}],
                                   logs.truth, logs.tracks)[0]
    assert before_any["phase"] == "unknown" and before_any["estimated_pose"] is None
    assert before_any["true_pose"]["y_m"] == 8.0  # the first truth sample when none is earlier


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def test_trajectories_png_is_written_at_its_size(logs: MissionLogs, tmp_path: Path) -> None:
    scenario = load_scenario(SCENARIO_TWO)
    details = collision_details(logs.events, logs.truth, logs.tracks)
    t0 = time.monotonic()
    path = plot_trajectories(tmp_path / "out" / "trajectories.png", scenario, logs.truth, logs.tracks, "P3",
                             (14.0, 1, 3.1, 6.2), details, "synthetic")
    assert time.monotonic() - t0 < 5.0
    assert _png_size(path) == TRAJECTORIES_SIZE_PX
    assert path.stat().st_size > 50_000  # the map and the paths, not an empty canvas
    assert 2 * logs.tracks[0].ekf[0, 5] > SIGMA_BAND_MIN_M  # the synthetic estimate is wide enough for circles


def test_trajectories_drawn_over_the_scenarios_map(logs: MissionLogs, tmp_path: Path) -> None:
    """The figure shows the map: with the same paths, two scenarios give different images."""
    import matplotlib.image

    a = plot_trajectories(tmp_path / "a.png", load_scenario(SCENARIO_TWO), logs.truth, logs.tracks, None)
    from tests.conftest import SCENARIO_ONE

    b = plot_trajectories(tmp_path / "b.png", load_scenario(SCENARIO_ONE), logs.truth, logs.tracks, None)
    ia, ib = matplotlib.image.imread(a), matplotlib.image.imread(b)
    assert ia.shape == ib.shape and np.abs(ia - ib).mean() > 0.01


def test_a_failing_figure_is_reported_and_does_not_fail_the_mission(logs: MissionLogs, tmp_path: Path,
                                                                     monkeypatch: pytest.MonkeyPatch,
                                                                     capsys: pytest.CaptureFixture[str]) -> None:
    from types import SimpleNamespace

    from sitl_harness import run

    def broken(*_: object) -> Path:
        raise RuntimeError("no fonts today")

    monkeypatch.setattr(run, "plot_trajectories", broken)
    summary = {"config": {"target": "P3", "uavs": 3, "strategy": "informed", "reward": "B"}, "found": False,
               "found_by": None, "time_to_find_s": None, "seed": 1, "collisions": 0, "collision_details": []}
    harness = SimpleNamespace(scenario=load_scenario(SCENARIO_TWO))
    run._write_trajectories(tmp_path / "trajectories.png", harness, SimpleNamespace(detection=None), summary, logs)
    assert "trajectories.png not written: RuntimeError: no fonts today" in capsys.readouterr().err
    assert not (tmp_path / "trajectories.png").exists()


def test_the_estimates_largest_error_is_measured_against_the_truth(logs: MissionLogs) -> None:
    """uav0's estimate is 0.3 m east of its truth throughout, uav1's on it; uav2 has no flight log."""
    from sitl_harness.summary import _flight_log_figures

    figures = [_flight_log_figures(t, logs.truth.get(i, [])) for i, t in enumerate(logs.tracks)]
    assert figures[0].max_error_m == pytest.approx(0.3, abs=1e-3) and figures[0].rmse_m == pytest.approx(0.3, abs=1e-3)
    assert figures[1].max_error_m == pytest.approx(0.0, abs=1e-3)
    assert figures[2].max_error_m is None and figures[2].rmse_m is None


def test_the_printed_summary_has_a_line_per_collision(logs: MissionLogs) -> None:
    from sitl_harness.summary import _explain

    wall = collision_details(logs.events, logs.truth, logs.tracks)[0]
    assert _explain(wall) == ("uav0 hit pillar_sw at 12.0 s in search, estimate 0.30 m off, sigma 0.31 m, "
                              "last action north by the policy")
