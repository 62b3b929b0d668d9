"""Fixtures: the scenarios' known maps and a tiny synthetic room."""

from __future__ import annotations

from pathlib import Path

import pytest

from companion.world import KnownMap, Scenario, load_scenario

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def scenario_one() -> Scenario:
    return load_scenario(ROOT / "scenarios" / "scenario_one.toml")


@pytest.fixture(scope="session")
def map_one(scenario_one: Scenario) -> KnownMap:
    return KnownMap(scenario_one)


@pytest.fixture(scope="session")
def map_two() -> KnownMap:
    return KnownMap(load_scenario(ROOT / "scenarios" / "scenario_two.toml"))
