"""Shared fixtures of the world-model tests."""

from __future__ import annotations

from pathlib import Path

import pytest

from companion.world import KnownMap, Scenario, load_scenario

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


@pytest.fixture(scope="session")
def scenario_one() -> Scenario:
    return load_scenario(SCENARIOS / "scenario_one.toml")


@pytest.fixture(scope="session")
def scenario_two() -> Scenario:
    return load_scenario(SCENARIOS / "scenario_two.toml")


@pytest.fixture(scope="session")
def map_one(scenario_one: Scenario) -> KnownMap:
    return KnownMap(scenario_one)


@pytest.fixture(scope="session")
def map_two(scenario_two: Scenario) -> KnownMap:
    return KnownMap(scenario_two)


def to_toml(doc: dict, prefix: str = "") -> str:
    """A tiny TOML writer for test documents (scalars, arrays of scalars, tables, arrays of tables)."""

    def scalar(v: object) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, list):
            return "[" + ", ".join(scalar(x) for x in v) + "]"
        return repr(v)

    lines: list[str] = []
    subs: list[str] = []
    for k, v in doc.items():
        key = f"{prefix}.{k}" if prefix else k
        if isinstance(v, dict):
            subs.append(f"\n[{key}]\n" + to_toml(v, key))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for item in v:
                subs.append(f"\n[[{key}]]\n" + to_toml(item, key))
        else:
            lines.append(f"{k} = {scalar(v)}")
    return "\n".join(lines) + "\n" + "".join(subs)
