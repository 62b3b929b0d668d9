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


def test_peer_in_the_safety_zone_is_avoided_on_its_body_axis() -> None:
    from companion.planner.avoidance import peer_avoidance_action

    # facing +y (yaw 90 deg): a peer 0.6 m north is ahead, one 0.6 m west is on the left
    assert peer_avoidance_action(0.0, 0.0, 1.5, math.pi / 2, {1: (0.0, 0.6, 1.5)}, 1.0, 0.5) == ("Backward", 1)
    assert peer_avoidance_action(0.0, 0.0, 1.5, math.pi / 2, {2: (-0.6, 0.0, 1.4)}, 1.0, 0.5) == ("Go-right", 2)
    # the nearest of two wins; a peer out of the zone or at another altitude is ignored
    peers = {1: (0.0, -0.8, 1.5), 2: (0.5, 0.0, 1.5), 3: (0.1, 0.0, 2.5)}
    assert peer_avoidance_action(0.0, 0.0, 1.5, 0.0, peers, 1.0, 0.5) == ("Backward", 2)
    assert peer_avoidance_action(0.0, 0.0, 1.5, 0.0, {1: (1.2, 0.0, 1.5), 3: (0.1, 0.0, 2.5)}, 1.0, 0.5) is None
