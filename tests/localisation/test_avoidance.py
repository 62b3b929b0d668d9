"""The ranger avoidance reflex."""

from __future__ import annotations

import math

import numpy as np

from companion.planner.avoidance import avoidance_action

D_C = (0.3, 0.3, 0.3)


def test_nothing_close_no_action() -> None:
    assert avoidance_action(np.array([4.0, 4.0, 2.0, 1.0, 1.5, 1.3]), D_C) is None
    assert avoidance_action(np.full(6, math.nan), D_C) is None


def test_each_ranger_backs_off_on_its_axis() -> None:
    expected = ["Backward", "Forward", "Go-right", "Go-left", "Go-down", "Go-up"]
    for i, action in enumerate(expected):
        r = np.full(6, 3.0)
        r[i] = 0.2
        assert avoidance_action(r, D_C) == action


def test_deepest_intrusion_wins_per_axis_distance() -> None:
    r = np.array([0.25, 3.0, 0.1, 3.0, 3.0, 3.0])
    assert avoidance_action(r, D_C) == "Go-right"
    # with a larger y zone the same left reading is relatively shallower than forward's
    assert avoidance_action(np.array([0.05, 3.0, 0.25, 3.0, 3.0, 3.0]), (0.3, 0.6, 0.3)) == "Backward"
