"""The reflex's peer rules on shared positions (companion.reflex.Reflex): the vertical parting, and what holds it."""

from __future__ import annotations

from companion.actions import Action, ActionSpeeds, Pose
from companion.config import CompanionConfig
from companion.mesh_link import PeerInfo, ShareMessage
from companion.reflex import Reflex
from companion.world import HORIZONTAL_SLAB_M, KnownMap, LevelClearance


def _peer(pid: int, x_m: float, y_m: float, altitude_m: float, t_s: float) -> PeerInfo:
    msg = ShareMessage(sender_id=pid, timestamp_s=t_s, x_m=x_m, y_m=y_m, altitude_m=altitude_m)
    return PeerInfo(pid, ("127.0.0.1", 1), 0.0, t_s, True, 1, msg, False)


def _reflex(map_one: KnownMap, own_id: int) -> Reflex:
    cfg = CompanionConfig().with_overrides(uav__index=own_id)
    return Reflex(cfg, ActionSpeeds(), LevelClearance(map_one, (1.5,), slab_m=HORIZONTAL_SLAB_M))


def test_two_peers_part_by_index(map_one: KnownMap) -> None:
    """uav1 and uav2 0.4 m apart at one altitude in the open: the lower id descends, the higher climbs."""
    here = Pose(0.0, 2.0, 1.5, 0.0)
    assert _reflex(map_one, 1).from_peers(here, {2: _peer(2, 0.4, 2.0, 1.5, 10.0)}, 0.1, 10.0).action is Action.GO_DOWN
    assert _reflex(map_one, 2).from_peers(here, {1: _peer(1, 0.4, 2.0, 1.5, 10.0)}, 0.1, 10.0).action is Action.GO_UP


def test_a_parting_onto_a_third_peer_is_held_and_the_pair_moves_apart(map_one: KnownMap) -> None:
    """uav1 parts downwards from uav2, but uav0 is 0.7 m below it (its message a second old: it may have climbed
    0.5 m since): uav1 does not descend (seen: the two lower UAVs of three met) but backs away from uav2, which is
    0.4 m ahead of it (seen: two held partings hovered 0.3 m apart and met)."""
    here = Pose(0.0, 2.0, 2.0, 0.0)
    peers = {2: _peer(2, 0.4, 2.0, 2.0, 10.0), 0: _peer(0, 0.2, 2.1, 1.3, 9.0)}
    held = _reflex(map_one, 1).from_peers(here, peers, 0.1, 10.0)
    assert held.action is Action.BACKWARD and "peer uav 2" in held.reason and "moving apart" in held.reason
    top = Pose(0.0, 2.0, 2.5, 0.0)  # uav2 at the band's top cannot climb: it moves apart too, forwards here
    assert _reflex(map_one, 2).from_peers(top, {1: _peer(1, -0.4, 2.0, 2.5, 10.0)}, 0.1, 10.0).action \
        is Action.FORWARD
    alone = {2: peers[2], 0: _peer(0, 3.0, 2.1, 1.3, 9.0)}  # uav0 far away horizontally
    assert _reflex(map_one, 1).from_peers(here, alone, 0.1, 10.0).action is Action.GO_DOWN


def test_a_stale_shared_position_counts_as_nearer(map_one: KnownMap) -> None:
    """A peer 1.4 m away by a message a second old may have flown 0.8 m towards the UAV since: they part. Just sent,
    the same position is outside the 1 m zone; a lost peer's position is where it stays, and is not grown."""
    here = Pose(0.0, 2.0, 1.5, 0.0)
    stale = _peer(2, 1.4, 2.0, 1.5, 9.0)
    assert _reflex(map_one, 1).from_peers(here, {2: stale}, 0.1, 10.0).action is Action.GO_DOWN
    assert _reflex(map_one, 1).from_peers(here, {2: _peer(2, 1.4, 2.0, 1.5, 10.0)}, 0.1, 10.0) is None
    lost = PeerInfo(2, ("127.0.0.1", 1), 0.0, 9.0, False, 1, stale.latest, False)
    assert _reflex(map_one, 1).from_peers(here, {2: lost}, 0.1, 10.0) is None


def test_an_uncertain_estimate_parts_from_a_peer_farther_away(map_one: KnownMap) -> None:
    """A peer 2.0 m away by its fresh shared position: outside the 1 m zone of a converged estimate (sigma 0.1 m),
    inside that of one 0.6 m uncertain (1 + 2 x 0.6 m), as right after take-off: they part before they meet."""
    here = Pose(0.0, 2.0, 1.5, 0.0)
    peer = {2: _peer(2, 2.0, 2.0, 1.5, 10.0)}
    assert _reflex(map_one, 1).from_peers(here, peer, 0.1, 10.0) is None
    assert _reflex(map_one, 1).from_peers(here, peer, 0.6, 10.0).action is Action.GO_DOWN


def test_an_uncertain_uav_between_two_peers_holds_instead_of_parting_towards_either(map_one: KnownMap) -> None:
    """uav1, its estimate 0.8 m uncertain (a 2.5 m zone), has uav0 0.4 m above it and uav2 0.4 m below, 2.3 and
    2.4 m away by its estimate: a descent from uav0 meets uav2's altitude and a climb from uav2 meets uav0's, so
    it hovers, on every step (seen, scenario two seed 19: it parted down and up on alternate steps and met uav2,
    0.3 m away in truth). Converged (sigma 0.1 m), both peers are outside its zone and it flies on."""
    here = Pose(0.0, 2.0, 1.7, 0.0)
    peers = {0: _peer(0, -2.3, 2.0, 2.1, 10.0), 2: _peer(2, 2.4, 2.0, 1.3, 10.0)}
    for near_x in (-2.3, -2.45):  # uav0 the nearer, then uav2: the answer does not flip
        peers[0] = _peer(0, near_x, 2.0, 2.1, 10.0)
        held = _reflex(map_one, 1).from_peers(here, peers, 0.8, 10.0)
        assert held.action is Action.HOVER, held
    assert _reflex(map_one, 1).from_peers(here, peers, 0.1, 10.0) is None


def test_a_climb_onto_a_peer_above_becomes_a_move_that_makes_room(map_one: KnownMap) -> None:
    """uav0 0.9 m below uav2 and 0.2 m behind it wants to climb: it does not (their gap stays) but backs away from
    uav2, and the climb is flown once they are apart. Seen (scenario two, seed 9017): a hover instead left the two
    stacked for 400 s, uav0 refused its Go-up and uav2 its Go-down on every step, and the target was never found."""
    low = Pose(0.0, 2.0, 1.5, 0.0)
    above = {2: _peer(2, 0.2, 2.0, 2.4, 10.0)}
    room = _reflex(map_one, 0).make_room(low, Action.GO_UP, above, 0.1, 10.0)
    assert room.action is Action.BACKWARD and "uav 2" in room.reason and room.from_peer
    high = Pose(0.2, 2.0, 2.4, 0.0)  # and uav2's descent onto uav0 makes room the other way
    assert _reflex(map_one, 2).make_room(high, Action.GO_DOWN, {0: _peer(0, 0.0, 2.0, 1.5, 10.0)}, 0.1, 10.0) \
        .action is Action.FORWARD
    assert _reflex(map_one, 0).make_room(low, Action.GO_DOWN, above, 0.1, 10.0) is None  # away from it
    assert _reflex(map_one, 0).make_room(low, Action.FORWARD, above, 0.1, 10.0) is None  # not vertical
    apart = {2: _peer(2, 1.2, 2.0, 2.4, 10.0)}
    assert _reflex(map_one, 0).make_room(low, Action.GO_UP, apart, 0.1, 10.0) is None


def test_a_move_that_makes_room_never_heads_into_the_map(map_one: KnownMap) -> None:
    """Backing away from the peer ahead would take uav0 into the pillar 0.35 m behind it (pillar_sw, x -2.25..-1.75):
    it hovers instead. In the open the same pair backs away."""
    beside = Pose(-1.4, 2.5, 1.5, 0.0)
    room = _reflex(map_one, 0).make_room(beside, Action.GO_UP, {2: _peer(2, -1.2, 2.5, 2.4, 10.0)}, 0.1, 10.0)
    assert room.action is Action.HOVER and "making room" in room.reason
    assert _reflex(map_one, 0).make_room(Pose(0.0, 2.5, 1.5, 0.0), Action.GO_UP, {2: _peer(2, 0.2, 2.5, 2.4, 10.0)},
                                         0.1, 10.0).action is Action.BACKWARD
