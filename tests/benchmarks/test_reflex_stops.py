"""`benchmarks.reflex_stops` on a synthetic campaign folder: two UAVs fly east at 0.8 m/s and their forward rangers
fire the reflex (Backward) at 5 s; uav0 brakes at 1 m/s^2, uav1 carries on for 1 s and hits the wall."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from benchmarks.reflex_stops import firings, main
from companion.flightlog import FlightLog
from sitl_harness.truthlog import TruthLog


def _x_m(uav: int, t: float) -> float:
    if t <= 5.0:
        return 0.8 * t
    if uav == 0:
        dt = min(t - 5.0, 0.8)  # 1 m/s^2 from 0.8 m/s: 0.32 m in 0.8 s
        return 4.0 + 0.8 * dt - 0.5 * dt * dt
    return 4.0 + 0.8 * min(t - 5.0, 1.0)  # 0.8 m more, then the wall


def _campaign(tmp_path: Path) -> Path:
    run = tmp_path / "campaign" / "runs" / "r0"
    run.mkdir(parents=True)
    with TruthLog(run / "harness-test.mcap", 2) as log:
        for k in range(101):
            for uav in (0, 1):
                log.pose(uav, k / 10, (_x_m(uav, k / 10), 2.0 * uav, 1.2), 0.0)
        log.event(1, 6.0, "crashed: collision with hall wall")
    for uav in (0, 1):
        with FlightLog(run / f"uav{uav}", {"uav": {"index": uav}}, seed=uav, version="test", uav_name=f"uav{uav}",
                       camera_jpeg_hz=0.0) as flog:
            flog.action(4.0, 1, "forward", "policy", "")
            flog.action(5.0, 2, "backward", "reflex", "ranges [0.7, 4.0, 4.0, 4.0, 1.8, 1.2]")
            flog.action(5.0, 2, "backward", "reflex", "ranges [0.7, 4.0, 4.0, 4.0, 1.8, 1.2]")  # logged twice
            flog.action(5.5, 3, "go-down", "reflex", "peer uav 1 at 1.2 m")  # a peer's: not a ranger firing
    (run / "summary.json").write_text(json.dumps({"valid": True, "config": {"uavs": 2},
                                                  "collision_details": [{"uav": 1, "t_s": 6.0}]}))
    return tmp_path / "campaign"


def test_each_firing_gets_its_true_closing_speed_and_the_distance_still_closed(tmp_path: Path) -> None:
    campaign = _campaign(tmp_path)
    braked, carried = sorted(firings(campaign / "runs" / "r0"), key=lambda f: f.uav)
    assert (braked.action, braked.t_s, braked.collided, carried.collided) == ("backward", 5.0, False, True)
    assert braked.closing_m_s == pytest.approx(0.8, abs=0.03) and carried.closing_m_s == pytest.approx(0.8, abs=0.01)
    # 0.32 and 0.8 m, to the 10 Hz truth's differencing
    assert braked.closed_m == pytest.approx(0.32, abs=0.05) and carried.closed_m == pytest.approx(0.8, abs=0.06)


def test_the_report_counts_the_firings_beyond_each_model(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """uav0 closed 0.32 m: inside the configured model (0.8 x 0.3 + 0.8^2 / 3 = 0.45 m); uav1's collision leaves
    its firing out of the shares and puts it first among the worst."""
    assert main([str(_campaign(tmp_path))]) == 0
    out = capsys.readouterr().out
    assert out.startswith("2 ranger firings, 2 closing at >= 0.3 m/s (1 followed by a collision")
    configured = next(line for line in out.splitlines() if "configured" in line)
    assert configured.split()[:3] == ["0.30", "1.50", "0.0"]
    assert 0.6 < float(configured.split()[-5]) < 1.0  # the p90 ratio of the one firing kept: inside the model
    worst = out.split("closed farthest beyond the configured model:\n")[1].splitlines()
    assert worst[0].startswith("  r0 uav1 t=5.00 s backward: closing 0.80 m/s") and worst[0].endswith("collided")
    assert len(worst) == 2  # the firing logged twice counts once
