"""The mission's pure parts: the team's take-off slots."""

from __future__ import annotations

import dataclasses

from companion.config import MissionConfig
from companion.mission import takeoff_slot


def test_the_team_takes_off_one_at_a_time_to_altitudes_a_step_apart_the_first_highest() -> None:
    """Issue 12: UAV i waits i * takeoff_stagger_s and climbs to its own altitude, inside the planner's band."""
    m = MissionConfig()  # 1.5 m, steps of 0.5 m, 2 s apart, band 0.5..2.5 m
    assert [takeoff_slot(i, 3, m) for i in range(3)] == [(0.0, 2.0), (2.0, 1.5), (4.0, 1.0)]
    assert takeoff_slot(0, 1, m) == (0.0, 1.5)  # alone: the search altitude at once
    assert [z for _, z in (takeoff_slot(i, 2, m) for i in range(2))] == [1.75, 1.25]
    six = [z for _, z in (takeoff_slot(i, 6, m) for i in range(6))]
    assert six == [2.5, 2.25, 1.75, 1.25, 0.75, 0.5]  # clipped into the band
    together = dataclasses.replace(m, takeoff_stagger_s=0.0, takeoff_altitude_step_m=0.0)
    assert {takeoff_slot(i, 3, together) for i in range(3)} == {(0.0, 1.5)}  # the paper's common take-off
