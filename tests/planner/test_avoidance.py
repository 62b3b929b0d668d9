"""The ranger avoidance reflex."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.planner.avoidance import ClosingSpeeds, avoidance_action, vertical_move_meets_peer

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


def test_an_approach_fires_the_reflex_earlier_by_its_stopping_distance() -> None:
    r = np.array([0.37, 3.0, 3.0, 3.0, 3.0, 3.0])  # 7 cm outside the zone
    assert avoidance_action(r, D_C) is None
    closing = np.array([0.45, 0.0, 0.0, 0.0, 0.0, 0.0])  # stop: 0.45 * 0.15 + 0.45^2 / 3 = 0.135 m
    assert avoidance_action(r, D_C, closing, latency_s=0.15, brake_m_s2=1.5) == "Backward"
    assert avoidance_action(r, D_C, closing[::-1], latency_s=0.15, brake_m_s2=1.5) is None  # moving away


def test_closing_speeds_follow_the_range_rate_and_ignore_jumps() -> None:
    rng = np.random.default_rng(4)
    rates = ClosingSpeeds(ranger_max_m=4.0)
    for k in range(6):  # forward wall approached at 0.5 m/s, right wall receding, 1 cm noise
        r = np.array([1.0 - 0.05 * k, 4.0, 2.0, 1.0 + 0.05 * k, 1.0, 1.5]) + rng.normal(0.0, 0.01, 6)
        v = rates.update(0.1 * k, np.minimum(r, 4.0))
    assert abs(v[0] - 0.5) < 0.15 and v[3] == 0.0 and v[1] == 0.0  # back at max range: nothing seen
    assert v[4] == 0.0 and v[5] == 0.0  # up and down are never used
    jump = ClosingSpeeds(ranger_max_m=4.0)
    for k, fwd in enumerate([3.0, 3.0, 0.8, 0.8]):  # a beam swept onto a nearer surface: not motion
        v = jump.update(0.1 * k, np.array([fwd, 3.0, 3.0, 3.0, 1.0, 1.5]))
    assert v[0] == 0.0
    swept = ClosingSpeeds(ranger_max_m=4.0)  # a turn brings a pillar into the beam, then the UAV closes on it
    for k, fwd in enumerate([3.1, 0.55, 0.50, 0.45]):
        v = swept.update(0.1 * k, np.array([fwd, 3.0, 3.0, 3.0, 1.0, 1.5]))
        assert v[0] == (0.0 if k < 3 else pytest.approx(0.5))  # from the third reading since the sweep on


def test_peer_in_the_safety_zone_is_avoided_on_its_body_axis() -> None:
    from companion.planner.avoidance import peer_avoidance_action

    # facing +y (yaw 90 deg): a peer 0.6 m north is ahead, one 0.6 m west is on the left
    assert peer_avoidance_action(0.0, 0.0, 1.5, math.pi / 2, {1: (0.0, 0.6, 1.5)}, 1.0, 0.5) == ("Backward", 1)
    assert peer_avoidance_action(0.0, 0.0, 1.5, math.pi / 2, {2: (-0.6, 0.0, 1.4)}, 1.0, 0.5) == ("Go-right", 2)
    # the nearest of two wins; a peer out of the zone or at another altitude is ignored
    peers = {1: (0.0, -0.8, 1.5), 2: (0.5, 0.0, 1.5), 3: (0.1, 0.0, 2.5)}
    assert peer_avoidance_action(0.0, 0.0, 1.5, 0.0, peers, 1.0, 0.5) == ("Backward", 2)
    assert peer_avoidance_action(0.0, 0.0, 1.5, 0.0, {1: (1.2, 0.0, 1.5), 3: (0.1, 0.0, 2.5)}, 1.0, 0.5) is None


def test_two_peers_that_see_each_other_resolve_it_by_one_rule() -> None:
    """Issue 12: UAVs 0 and 1 face each other 0.6 m apart; each applies the rule to what it heard of the other.
    They part vertically, the higher one up and the lower down (at one altitude, the higher id up); at the band's edge
    one holds and the other parts;
    a lost peer is avoided horizontally whatever its index."""
    from companion.planner.avoidance import peer_avoidance_action

    band = (0.5, 2.5)

    def rule(own: int, at: tuple[float, float, float], yaw: float, other: int, where: tuple[float, float, float],
             live: bool = True) -> tuple[str, int] | None:
        live_ids = {other} if live else set()
        return peer_avoidance_action(*at, yaw, {other: where}, 1.0, 0.5, own_id=own, live_ids=live_ids,
                                     altitude_band_m=band, climb_m=0.5)

    uav0, uav1 = (0.0, 0.0, 1.5), (0.6, 0.0, 1.5)
    assert rule(0, uav0, 0.0, 1, uav1) == ("Go-down", 1) and rule(1, uav1, math.pi, 0, uav0) == ("Go-up", 0)
    top0, top1 = (0.0, 0.0, 2.5), (0.6, 0.0, 2.45)
    assert rule(0, top0, 0.0, 1, top1) == ("Go-down", 1) and rule(1, top1, math.pi, 0, top0) == ("Hover", 0)
    low1 = (0.6, 0.0, 1.2)  # uav1 0.3 m below uav0: the higher one climbs, whatever the ids (seen: a higher id
    # 0.16 m below its peer climbed into it)
    assert rule(0, uav0, 0.0, 1, low1) == ("Go-up", 1) and rule(1, low1, math.pi, 0, uav0) == ("Go-down", 0)
    assert rule(0, uav0, 0.0, 1, uav1, live=False) == ("Backward", 1)
    assert peer_avoidance_action(*uav0, 0.0, {1: uav1}, 1.0, 0.5) == ("Backward", 1)  # no rule without an id


def test_a_vertical_move_onto_a_nearby_peer_is_refused() -> None:
    """Seen: two UAVs parted vertically, then one descended onto the other (stacked 0.28 m apart, they met)."""
    below = {2: (0.3, 0.0, 1.5)}  # a peer 0.3 m away horizontally, 0.7 m below
    assert vertical_move_meets_peer(0.0, 0.0, 2.2, -0.5, below, safety_m=1.0, band_m=0.5) == 2
    assert vertical_move_meets_peer(0.0, 0.0, 2.2, 0.5, below, safety_m=1.0, band_m=0.5) is None  # away from it
    assert vertical_move_meets_peer(0.0, 0.0, 2.2, 0.0, below, safety_m=1.0, band_m=0.5) is None  # not vertical
    far = {2: (1.5, 0.0, 1.5)}
    assert vertical_move_meets_peer(0.0, 0.0, 2.2, -0.5, far, safety_m=1.0, band_m=0.5) is None
    above = {0: (0.0, 0.2, 2.9)}
    assert vertical_move_meets_peer(0.0, 0.0, 2.2, 0.5, above, safety_m=1.0, band_m=0.5) == 0
    two_below = {1: (0.6, 0.0, 1.5), 3: (0.0, -0.4, 1.6)}  # the nearer one is named
    assert vertical_move_meets_peer(0.0, 0.0, 2.2, -0.5, two_below, safety_m=1.0, band_m=0.5) == 3


def test_a_stale_peer_altitude_counts_as_it_may_have_moved_since() -> None:
    """A peer 0.6 m above a climb's end shared its altitude a second ago; it may have descended 0.5 m since (seen: a
    UAV climbed back into a peer that was descending, parted from a third one): the climb is refused. The same
    message just sent does not refuse it."""
    above = {1: (0.2, 0.0, 2.1)}
    assert vertical_move_meets_peer(0.0, 0.0, 1.0, 0.5, above, safety_m=1.0, band_m=0.5, ages_s={1: 0.0},
                                    v_z_m_s=0.5) is None
    assert vertical_move_meets_peer(0.0, 0.0, 1.0, 0.5, above, safety_m=1.0, band_m=0.5, ages_s={1: 1.0},
                                    v_z_m_s=0.5) == 1


def test_an_oblique_wall_fires_on_its_distance_not_on_the_beams_ranges() -> None:
    """A wall at 45 deg across the forward and right beams, 0.28 m away: each beam reads 0.40 m, outside d_c,
    the wall's distance 0.40 / sqrt(2) is inside."""
    r = np.array([0.40, 4.0, 4.0, 0.40, 1.0, 1.5])
    assert avoidance_action(r, D_C) == "Backward"
    r[3] = 4.0  # the right beam sees nothing: a wall ahead, 0.40 m away
    assert avoidance_action(r, D_C) is None
    # a wall 0.5 m away at 45 deg (beams 0.71 m), closed on at 0.6 m/s along its normal (0.85 m/s on each beam)
    r = np.array([0.71, 4.0, 0.71, 4.0, 1.0, 1.5])
    closing = np.array([0.85, 0.0, 0.85, 0.0, 0.0, 0.0])
    assert avoidance_action(r, D_C, closing, latency_s=0.3, brake_m_s2=1.5) == "Backward"
    assert avoidance_action(r, D_C, closing / 2, latency_s=0.3, brake_m_s2=1.5) is None


def test_the_known_motion_counts_as_closing_speed() -> None:
    """A beam that swept onto a wall has no range rate yet; the autopilot's 1 m/s towards it does count."""
    r = np.array([0.8, 4.0, 4.0, 4.0, 1.0, 1.5])
    assert avoidance_action(r, D_C, np.zeros(6), 0.3, 1.5) is None
    motion = np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    assert avoidance_action(r, D_C, np.zeros(6), 0.3, 1.5, motion) == "Backward"


def test_an_avoidance_never_heads_for_a_nearer_obstacle() -> None:
    """The left beam closes fast (a turn's sweep) at 1.0 m; going right would head for the wall 0.8 m away on
    the right: the UAV stops instead."""
    r = np.array([4.0, 4.0, 1.0, 0.8, 1.0, 1.5])
    closing = np.array([0.0, 0.0, 1.4, 0.0, 0.0, 0.0])
    assert avoidance_action(r, D_C, closing, 0.3, 1.5) == "Hover"
    r[3] = 1.2
    assert avoidance_action(r, D_C, closing, 0.3, 1.5) == "Go-right"
