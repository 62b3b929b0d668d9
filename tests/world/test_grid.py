"""Exploration grid: row-major ids, centres, searchable cells."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from companion.world import ExplorationGrid, Scenario, load_scenario
from tests.world.conftest import to_toml


def test_ids_are_row_major(scenario_one: Scenario) -> None:
    g = ExplorationGrid(scenario_one)
    assert (g.n_cols, g.n_rows, g.n_cells) == (12, 13, 156)
    x0, y0 = scenario_one.hall.x_min_m, scenario_one.hall.y_min_m
    assert g.cell_id(x0 + 0.5, y0 + 0.5) == 0
    assert g.cell_id(x0 + 1.5, y0 + 0.5) == 1
    assert g.cell_id(x0 + 0.5, y0 + 1.5) == g.n_cols
    assert g.cell_id(x0 + 11.99, y0 + 12.99) == g.n_cells - 1
    assert g.cell_rc(g.n_cols + 3) == (1, 3)
    for outside in [(x0 - 0.01, 0.0), (6.0, 0.0), (0.0, 10.5), (0.0, -2.6), (np.nan, 0.0)]:
        assert g.cell_id(*outside) == -1


def test_center_roundtrip(scenario_two: Scenario) -> None:
    g = ExplorationGrid(scenario_two)
    ids = np.arange(g.n_cells)
    np.testing.assert_array_equal(g.cell_ids(g.centers_m), ids)
    for i in (0, 17, g.n_cells - 1):
        assert g.cell_id(*g.cell_center(i)) == i
        x0, y0, x1, y1 = g.cell_bounds(i)
        assert (x1 - x0, y1 - y0) == pytest.approx((1.0, 1.0))
    with pytest.raises(IndexError):
        g.cell_center(g.n_cells)


def test_searchable_rule(scenario_one: Scenario) -> None:
    g = ExplorationGrid(scenario_one)
    # rows start at the hall's y_min = -2.5: cell x in [5, 6], y in [7.5, 8.5] is 80 % covered
    # by the NE sofa (x in [5.2, 6.0], y in [7.0, 9.0])
    sofa_cell = g.cell_id(5.5, 8.0)
    assert g.bounds_m[sofa_cell] == pytest.approx([5.0, 7.5, 6.0, 8.5])
    assert g.free_fraction[sofa_cell] == pytest.approx(0.2, abs=1e-9)
    assert not g.searchable[sofa_cell]
    # pillar_sw (x in [-2.25, -1.75], y in [2.25, 2.75]) covers 0.25 x 0.25 of cell [-3, -2] x [1.5, 2.5]
    pillar_cell = g.cell_id(-2.1, 2.4)
    assert g.free_fraction[pillar_cell] == pytest.approx(1 - 0.25 * 0.25, abs=1e-9)
    assert g.searchable[pillar_cell]
    # the lintel over the west door of the NE room does not hide the floor: of cell
    # [1, 2] x [7.5, 8.5] only the wall strip x in [1.0, 1.1], y in [8.1, 8.5] is blocked
    assert g.free_fraction[g.cell_id(1.05, 7.6)] == pytest.approx(1 - 0.1 * 0.4, abs=1e-9)
    assert g.searchable.dtype == bool and g.searchable.shape == (g.n_cells,)
    assert 0.9 * g.n_cells < g.n_searchable < g.n_cells
    assert all(g.searchable[g.cell_id(t.x_m, t.y_m)] for t in scenario_one.targets.values())


def test_clipped_last_cells(tmp_path: Path) -> None:
    doc = {
        "name": "odd",
        "hall": {"x_min_m": 0.0, "x_max_m": 5.5, "y_min_m": 0.0, "y_max_m": 3.0, "ceiling_m": 2.5},
        "starts": [{"position_m": [1.0, 1.0, 0.2]}],
        "targets": [{"name": "T", "position_m": [4.0, 2.0], "tag_id": 7}],
    }
    path = tmp_path / "odd.toml"
    path.write_text(to_toml(doc))
    g = ExplorationGrid(load_scenario(path))
    assert (g.n_cols, g.n_rows) == (6, 3)
    assert g.cell_center(5) == pytest.approx((5.25, 0.5))
    assert g.cell_id(5.4, 0.5) == 5
    assert g.searchable.all()
    g2 = ExplorationGrid(load_scenario(path), cell_size_m=0.5)
    assert (g2.n_cols, g2.n_rows) == (11, 6)
