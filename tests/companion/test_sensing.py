"""The lookout's check on a sighting: a tag placed off the free floor betrays a lost estimate."""

from __future__ import annotations

from companion.sensing import Lookout
from companion.world import ExplorationGrid, KnownMap, Scenario


def test_a_tag_is_reported_only_on_free_floor(scenario_two: Scenario, map_two: KnownMap) -> None:
    """Beside the east room wall (x 4.4 .. 4.6) the floor is free; under it, or outside the hall, a tag could not lie.
    The wall's cell (x 4 .. 5) is not searchable, yet a tag beside the wall in it is on free floor."""
    faults: list[tuple[str, str]] = []
    grid = ExplorationGrid(scenario_two)
    lookout = Lookout(grid, map_two, scenario_two.hall, [4], lambda kind, detail: faults.append((kind, detail)))
    assert not grid.searchable[grid.cell_id(4.2, 7.5)]
    assert lookout._on_free_floor(4.2, 7.5) and lookout._on_free_floor(9.0, 6.0)
    assert not lookout._on_free_floor(4.5, 7.5)  # under the wall
    assert not lookout._on_free_floor(11.5, 6.0)  # outside the hall
