"""Fixtures for the vision tests: scenario one with a raised ceiling (so 4 m altitude fits), renderers."""

from __future__ import annotations

import dataclasses

import pytest

from companion.world import ExplorationGrid, KnownMap, Scenario
from sitl_harness.camera import CameraModel, CameraRenderer


def raised(scenario: Scenario, ceiling_m: float = 6.0) -> Scenario:
    """The scenario with its ceiling raised (pillars keep their height)."""
    return dataclasses.replace(scenario, hall=dataclasses.replace(scenario.hall, ceiling_m=ceiling_m))


@pytest.fixture(scope="session")
def tall_one(scenario_one: Scenario) -> Scenario:
    return raised(scenario_one)


@pytest.fixture(scope="session")
def tall_map(tall_one: Scenario) -> KnownMap:
    return KnownMap(tall_one)


@pytest.fixture(scope="session")
def tall_grid(tall_one: Scenario) -> ExplorationGrid:
    return ExplorationGrid(tall_one)


@pytest.fixture(scope="session")
def renderer(tall_one: Scenario, tall_map: KnownMap) -> CameraRenderer:
    return CameraRenderer(tall_one, tall_map, CameraModel(), seed=3)


@pytest.fixture(scope="session")
def clean_renderer(tall_one: Scenario, tall_map: KnownMap) -> CameraRenderer:
    """No blur, no noise: pixel values are the drawn shades."""
    return CameraRenderer(tall_one, tall_map, CameraModel(blur_sigma_px=0.0, noise_sigma=0.0), seed=3)
