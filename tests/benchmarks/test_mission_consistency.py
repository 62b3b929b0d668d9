"""`benchmarks.mission_consistency` on a synthetic campaign folder: the logs of tests/harness/test_report.py."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from benchmarks.mission_consistency import measure
from tests.harness.test_report import _write_logs


def test_errors_are_counted_in_sigmas_and_lost_estimates_apart(tmp_path: Path) -> None:
    """uav0's estimate is 0.3 m off with a sigma of 0.31 m and it collided; uav1's is on its truth; uav2 has no log."""
    run = tmp_path / "campaign" / "runs" / "r0"
    run.mkdir(parents=True)
    _write_logs(run).rename(run / "harness-test.mcap")
    (run / "summary.json").write_text(json.dumps({"valid": True, "config": {"uavs": 3},
                                                  "collision_details": [{"uav": 0}]}))
    c = measure([tmp_path / "campaign"], step_s=0.5, lost_m=0.25)
    assert c.flights == 2
    assert [(r, u, h) for r, u, _, h in c.lost] == [("r0", 0, True)] and c.lost[0][2] == pytest.approx(0.3, abs=0.01)
    assert c.beyond(1.0) == 0.0 and 0.4 < c.beyond(0.9) < 0.7  # uav0's samples (0.96 sigma off) of both UAVs'
    assert c.beyond(0.9, below_m=0.25) == 0.0  # the lost estimate set apart
