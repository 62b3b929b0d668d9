"""The camera footprint as explored cells."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from companion.vision import CameraIntrinsics, Pose, footprint_cells, project_points
from companion.vision.geometry import camera_rotation
from companion.world import ExplorationGrid, KnownMap, Scenario

INTR = CameraIntrinsics.from_hfov(640, 480, 70.0)


def test_more_cells_at_higher_altitude(tall_map: KnownMap, tall_grid: ExplorationGrid) -> None:
    counts = [footprint_cells(Pose(0.5, 1.0, h, 0.0, 0.0, math.pi / 2), INTR, tall_grid, tall_map).size
              for h in (1.0, 2.0, 3.0, 4.0)]
    # camera over a cell centre: 1, 3x3, 5x3, 5x5 cells have their centre in view (1.4 h x 1.05 h);
    # at 4 m the corner cell (2.5, 3.0) is behind pillar_se (x 1.75 .. 2.25, y 2.25 .. 2.75, 3 m)
    assert counts == [1, 9, 15, 24], counts


def test_cells_are_under_the_image(tall_map: KnownMap, tall_grid: ExplorationGrid) -> None:
    pose = Pose(-0.3, 0.2, 2.5, 0.1, -0.15, 0.7)
    cells = footprint_cells(pose, INTR, tall_grid, tall_map)
    centres = np.column_stack([tall_grid.centers_m[cells], np.zeros(cells.size)])
    uv, depth = project_points(centres, pose.position_m, camera_rotation(0.1, -0.15, 0.7), INTR)
    assert cells.size >= 4 and np.all(depth > 0)
    assert np.all((uv[:, 0] >= -0.5) & (uv[:, 0] <= 639.5) & (uv[:, 1] >= -0.5) & (uv[:, 1] <= 479.5))
    # tilting right (roll > 0 looks left) moves the footprint: its mean moves towards +y when facing east
    left = footprint_cells(Pose(-0.3, 0.2, 2.5, 0.3, 0.0, 0.0), INTR, tall_grid, tall_map)
    level = footprint_cells(Pose(-0.3, 0.2, 2.5, 0.0, 0.0, 0.0), INTR, tall_grid, tall_map)
    assert tall_grid.centers_m[left, 1].mean() > tall_grid.centers_m[level, 1].mean() + 0.3


def test_a_wall_hides_the_cells_behind_it(tall_one: Scenario, tall_map: KnownMap,
                                          tall_grid: ExplorationGrid) -> None:
    # 0.5 m south of the 3 m partition y = 4.9 .. 5.1 (x 1 .. 6, door at x 2.8 .. 4.2), 2 m up, looking north
    pose = Pose(5.0, 4.4, 2.0, 0.0, 0.3, math.pi / 2)
    bare = dataclasses.replace(tall_one, boxes=())
    seen = set(footprint_cells(pose, INTR, tall_grid, tall_map, only_searchable=False).tolist())
    unblocked = set(footprint_cells(pose, INTR, tall_grid, KnownMap(bare), only_searchable=False).tolist())
    behind = {c for c in unblocked if tall_grid.centers_m[c, 1] > 5.1}
    assert behind and not (behind & seen)
    assert {c for c in unblocked if tall_grid.centers_m[c, 1] < 4.9} <= seen  # the near side is still seen


def test_box_top_hides_its_cells_and_bad_poses(tall_one: Scenario, tall_map: KnownMap,
                                               tall_grid: ExplorationGrid) -> None:
    pillar = next(b for b in tall_one.boxes if b.name == "pillar_sw")  # 0.5 x 0.5, 3 m
    cx, cy = (pillar.min_m[0] + pillar.max_m[0]) / 2, (pillar.min_m[1] + pillar.max_m[1]) / 2
    cell = tall_grid.cell_id(cx, cy)
    bare_map = KnownMap(dataclasses.replace(tall_one, boxes=()))
    assert cell in footprint_cells(Pose(cx, cy, 3.5), INTR, tall_grid, bare_map, only_searchable=False)
    # from straight above at 3.5 m the pillar's top covers the middle of its cell: not explored
    assert cell not in footprint_cells(Pose(cx, cy, 3.5), INTR, tall_grid, tall_map, only_searchable=False)
    assert footprint_cells(Pose(0.0, 0.0, -0.5), INTR, tall_grid, tall_map).size == 0
    assert footprint_cells(Pose(0.0, 0.0, 2.0, math.pi, 0.0, 0.0), INTR, tall_grid, tall_map).size == 0


def test_every_searchable_cell_can_be_explored(scenario_one: Scenario, scenario_two: Scenario) -> None:
    """A camera 1 m above a searchable cell's centre, level, explores it, in both scenarios: no cell holds its share of
    the target belief for ever. Seen: the 24 cells of scenario two whose centres lie under a room wall, the office wall
    or a cabinet (80 % free) were searchable and never explored, and drew UAVs beside them for hundreds of seconds."""
    for sc in (scenario_one, scenario_two):
        grid, known_map = ExplorationGrid(sc), KnownMap(sc)
        for cell in np.flatnonzero(grid.searchable):
            x, y = grid.centers_m[cell]
            assert cell in footprint_cells(Pose(x, y, 1.0, 0.0, 0.0, 0.0), INTR, grid, known_map), (sc.name, x, y)
    wall_cell = ExplorationGrid(scenario_two).cell_id(4.5, 7.5)  # on the east room wall, x 4.4 .. 4.6
    assert not ExplorationGrid(scenario_two).searchable[wall_cell]
