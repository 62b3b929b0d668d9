"""The approach to a landing (companion.landing) on scenario two's map, the mission and the autopilot faked: the spot
it moves to is one a straight path reaches clear of the map, and a relocalisation on the way that puts the map in
the way of that path makes it choose again."""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable

import numpy as np
import pytest

from companion.actions import Pose
from companion.landing import LANDING_CLEARANCE_M, LANDING_HANDOVER_ALTITUDE_M, Landing
from companion.world import HORIZONTAL_SLAB_M, KnownMap, LevelClearance
from companion.world.scenario_file import load_scenario
from tests.conftest import SCENARIO_TWO

#: Just north of scenario two's cross wall (its south face at y = 2.9, no door within 1.5 m): the map's nearest
#: landing column lies across the wall.
NORTH_OF_WALL = Pose(-4.65, 3.75, 1.6, 0.0)
SIGMA_M = 0.15


class FakeFlight:
    """The mission's side of a landing: each move to a point arrives there at once, unless a relocalisation is
    scheduled for it (the estimate jumps, and the move ends if its ``done`` says so)."""

    def __init__(self, pose: Pose, jumps: tuple[Pose, ...] = ()) -> None:
        self._pose, self._jumps = pose, list(jumps)
        self.moves: list[tuple[Pose, Pose]] = []  # (from, to) of each move to a point
        self.faults: list[str] = []

    def pose(self) -> Pose:
        return self._pose

    def sigma_max_m(self) -> float:
        return SIGMA_M

    async def hold(self, done: Callable[[], bool], limit_s: float, at: Pose | None = None,
                   altitude_m: float | None = None) -> None:
        if at is None:
            return
        self.moves.append((self._pose, at))
        if self._jumps:
            self._pose = self._jumps.pop(0)
            if done():
                return
        self._pose = Pose(at.x_m, at.y_m, at.z_m, at.yaw_rad)

    def fault(self, kind: str, detail: str) -> str:
        self.faults.append(f"{kind}: {detail}")
        return detail


class FloorTelemetry:
    """The down ranger sees the floor; the altitude is the flight's."""

    def __init__(self, flight: FakeFlight) -> None:
        self._flight = flight

    def floor_below(self) -> bool:
        return True

    def odom_alt_m(self) -> float:
        return self._flight.pose().z_m


@pytest.fixture(scope="module")
def world() -> tuple[KnownMap, LevelClearance, LevelClearance]:
    known_map = KnownMap(load_scenario(SCENARIO_TWO))
    return (known_map, LevelClearance(known_map, cap_m=1.0),
            LevelClearance(known_map, cap_m=1.5, slab_m=HORIZONTAL_SLAB_M))


def land(world: tuple[KnownMap, LevelClearance, LevelClearance], flight: FakeFlight) -> None:
    known_map, clearance, horizontal = world
    asyncio.run(Landing(flight, FloorTelemetry(flight), known_map, clearance, horizontal).approach())  # type: ignore[arg-type]


def xy(pose: Pose) -> tuple[float, float]:
    return pose.x_m, pose.y_m


def path_min_m(horizontal: LevelClearance, a: Pose, b: Pose) -> float:
    return horizontal.segment_min((a.x_m, a.y_m, a.z_m), (b.x_m, b.y_m, a.z_m))


def test_the_spot_is_one_a_straight_path_reaches(world: tuple[KnownMap, LevelClearance, LevelClearance]) -> None:
    """The nearest landing column is across the cross wall; the UAV moves to one on its own side instead, its path
    at least half the landing's clearance from the map, and lands there."""
    known_map, _, horizontal = world
    p = NORTH_OF_WALL
    spots = known_map.landing_spots(p.x_m, p.y_m, p.z_m + 0.1, LANDING_CLEARANCE_M + 2.0 * SIGMA_M)
    assert spots[0, 1] < 2.9 and path_min_m(horizontal, p, Pose(*spots[0], p.z_m, 0.0)) == 0.0  # through the wall
    north = spots[spots[:, 1] > 3.1][0]  # the nearest on the UAV's side
    flight = FakeFlight(p)
    land(world, flight)
    start, spot = flight.moves[0]
    assert start == p and spot.y_m > 3.1
    assert math.hypot(spot.x_m - p.x_m, spot.y_m - p.y_m) < math.hypot(*(north - (p.x_m, p.y_m))) + 0.4  # a lattice
    assert path_min_m(horizontal, p, spot) >= LANDING_CLEARANCE_M / 2.0 + SIGMA_M
    assert {xy(m[1]) for m in flight.moves[1:]} == {xy(spot)}  # down over the spot
    assert flight.pose().z_m == LANDING_HANDOVER_ALTITUDE_M and not flight.faults


def test_a_relocalisation_that_puts_the_map_in_the_way_chooses_again(
        world: tuple[KnownMap, LevelClearance, LevelClearance]) -> None:
    """South of the wall the nearest spot is reached straight; on the way the estimate jumps north of the wall (the
    UAV was there): the UAV does not fly on to the spot through the wall but moves to one on the north side."""
    _, _, horizontal = world
    south = Pose(-4.65, 2.25, 1.6, 0.0)
    flight = FakeFlight(south, jumps=(NORTH_OF_WALL,))
    land(world, flight)
    (a0, first), (a1, second) = flight.moves[:2]
    assert a0 == south and first.y_m < 2.9 and path_min_m(horizontal, south, first) > 0.5
    assert a1 == NORTH_OF_WALL and path_min_m(horizontal, NORTH_OF_WALL, first) == 0.0
    assert second.y_m > 3.1 and path_min_m(horizontal, NORTH_OF_WALL, second) >= LANDING_CLEARANCE_M / 2.0 + SIGMA_M
    assert xy(flight.pose()) == xy(second) and flight.pose().z_m == LANDING_HANDOVER_ALTITUDE_M


def test_a_uav_beside_a_wall_moves_away_from_it(world: tuple[KnownMap, LevelClearance, LevelClearance]) -> None:
    """0.45 m from the cross wall, nearer than the path's clearance: the path may start there and move away (the
    first move leaves, it does not land beside the wall)."""
    _, _, horizontal = world
    p = Pose(-4.65, 3.55, 1.6, 0.0)
    assert float(horizontal.at(np.array([[p.x_m, p.y_m, p.z_m]]))[0]) < LANDING_CLEARANCE_M / 2.0 + SIGMA_M
    flight = FakeFlight(p)
    land(world, flight)
    spot = flight.moves[0][1]
    assert spot.y_m > p.y_m + 0.3 and path_min_m(horizontal, p, spot) > 0.3


def test_a_path_that_keeps_meeting_the_map_ends_in_a_landing_where_the_uav_is(
        world: tuple[KnownMap, LevelClearance, LevelClearance]) -> None:
    """Every choice's move is cut by a relocalisation across the wall: after the last the UAV lands where it is,
    not at a spot the map stands in front of."""
    south = Pose(-4.65, 2.25, 1.6, 0.0)
    flight = FakeFlight(south, jumps=(NORTH_OF_WALL, south, NORTH_OF_WALL, south))
    land(world, flight)
    assert len({xy(m[1]) for m in flight.moves[:4]}) == 2  # the south spot and the north one, in turn
    assert {xy(m[1]) for m in flight.moves[4:]} == {xy(south)}  # then down where it is
