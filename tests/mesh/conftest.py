"""Shared fixtures of the mesh-link tests: a team key, the scenarios' grid sizes, a settable clock."""

from __future__ import annotations

from pathlib import Path

import pytest

from companion.world import ExplorationGrid, load_scenario

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
KEY = bytes(range(32))


class FakeClock:
    """Mission time set by the test, s."""

    def __init__(self, t_s: float = 100.0) -> None:
        self.t_s = t_s

    def __call__(self) -> float:
        return self.t_s

    def advance(self, dt_s: float) -> None:
        self.t_s += dt_s


@pytest.fixture
def key() -> bytes:
    return KEY


@pytest.fixture
def clock() -> FakeClock:
    return FakeClock()


@pytest.fixture(scope="session")
def grid_cells() -> dict[str, int]:
    return {name: ExplorationGrid(load_scenario(SCENARIOS / f"scenario_{name}.toml")).n_cells
            for name in ("one", "two")}
