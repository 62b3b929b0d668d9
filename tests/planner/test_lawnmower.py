"""Lawnmower coverage path: free with clearance, covering, deterministic."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from companion.planner.lawnmower import lawnmower_path
from companion.world import ExplorationGrid, KnownMap, LevelClearance

ALT_M = 1.3


def _dist_to_polyline(points: np.ndarray, wp: np.ndarray) -> np.ndarray:
    a, b = wp[:-1][None], wp[1:][None]
    p = points[:, None]
    ab = b - a
    t = np.clip(((p - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-12), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1).min(axis=1)


@pytest.mark.parametrize("which", ["one", "two"])
def test_waypoints_free_with_clearance_and_covering(which: str, request: pytest.FixtureRequest) -> None:
    km: KnownMap = request.getfixturevalue(f"map_{which}")
    start = km.scenario.starts_for(1)[0]
    plan = lawnmower_path(km, ALT_M, lane_spacing_m=1.2, clearance_m=0.5, start_xy_m=(start.x_m, start.y_m))
    wp = plan.waypoints_m
    assert wp.ndim == 2 and wp.shape[1] == 2 and len(wp) > 10
    np.testing.assert_allclose(wp[0], (start.x_m, start.y_m))
    clr = km.clearance_at(np.column_stack([wp, np.full(len(wp), ALT_M)]))
    assert np.all(clr >= 0.5)
    for a, b in itertools.pairwise(wp):
        assert km.segment_free((a[0], a[1], ALT_M), (b[0], b[1], ALT_M), radius_m=0.5)
    grid = ExplorationGrid(km.scenario)
    d = _dist_to_polyline(grid.centers_m[grid.searchable], wp)
    assert np.mean(d <= 1.0) >= 0.8


def test_deterministic_and_axis(map_one: KnownMap) -> None:
    a = lawnmower_path(map_one, ALT_M, start_xy_m=(0.0, -1.0))
    b = lawnmower_path(map_one, ALT_M, start_xy_m=(0.0, -1.0))
    np.testing.assert_array_equal(a.waypoints_m, b.waypoints_m)
    c = lawnmower_path(map_one, ALT_M, axis="y", lane_spacing_m=1.5)
    seg = np.array(c.segments_m)
    np.testing.assert_allclose(seg[:, 0, 0], seg[:, 1, 0])  # lanes along y: constant x
    with pytest.raises(ValueError):
        lawnmower_path(map_one, ALT_M, lane_spacing_m=0.0)


def test_shared_clearance_gives_the_same_path(map_one: KnownMap) -> None:
    # the mission passes its own LevelClearance (cap 1 m, layers computed on first use): same path as the
    # lawnmower's own; one that cannot answer for the clearance asked is refused
    own = lawnmower_path(map_one, ALT_M, clearance_m=0.8, start_xy_m=(0.0, -1.0))
    shared = lawnmower_path(map_one, ALT_M, clearance_m=0.8, start_xy_m=(0.0, -1.0),
                            clearance=LevelClearance(map_one, cap_m=1.0))
    np.testing.assert_array_equal(own.waypoints_m, shared.waypoints_m)
    with pytest.raises(ValueError, match="cap_m"):
        lawnmower_path(map_one, ALT_M, clearance_m=0.8, clearance=LevelClearance(map_one, cap_m=0.5))
