"""Typed access to the TOML tables of a scenario file: :class:`TableReader`.

The scenario loader (:mod:`companion.world.scenario_file`) reads every table through it, and so does the
simulator harness for the scenario's ``[network]`` table: each value is checked for its type (and, where
asked, its sign and length) and every error is a :class:`~companion.world.scenario.ScenarioError` naming
the file, the dotted key and the value.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from companion.world.scenario import ScenarioError

__all__ = ["TableReader"]


def _finite(x: float) -> bool:
    """Whether a TOML number is finite as a float (an integer of 309 digits or more overflows)."""
    try:
        return math.isfinite(x)
    except OverflowError:
        return False


_MISSING = object()


class TableReader:
    """Typed, path-aware access to a TOML table of a scenario file; every error names file, key and value."""

    def __init__(self, source: Path) -> None:
        self.source = source

    def fail(self, key: str, value: Any, problem: str) -> ScenarioError:
        return ScenarioError(self.source, key, value, problem)

    def table(self, value: Any, key: str) -> dict[str, Any]:
        if not isinstance(value, dict):
            raise self.fail(key, value, f"expected a table, got {type(value).__name__}")
        return value

    def array_of_tables(self, value: Any, key: str) -> list[dict[str, Any]]:
        if not isinstance(value, list):
            raise self.fail(key, value, f"expected an array of tables, got {type(value).__name__}")
        for i, item in enumerate(value):
            self.table(item, f"{key}[{i}]")
        return value

    def keys(self, tab: dict[str, Any], path: str, required: set[str], optional: set[str]) -> None:
        for k, v in tab.items():
            if k not in required and k not in optional:
                where = f"{path}.{k}" if path else k
                allowed = ", ".join(sorted(required | optional))
                raise self.fail(where, v, f"unknown key (allowed: {allowed})")
        for k in sorted(required):
            if k not in tab:
                where = f"{path}.{k}" if path else k
                raise self.fail(where, None, "missing required key")

    def string(self, tab: dict[str, Any], k: str, path: str, default: Any = _MISSING) -> str:
        v = tab.get(k, default)
        if v is _MISSING:
            raise self.fail(f"{path}.{k}" if path else k, None, "missing required key")
        if not isinstance(v, str) or not v:
            raise self.fail(f"{path}.{k}" if path else k, v, "expected a non-empty string")
        return v

    def number(
        self,
        tab: dict[str, Any],
        k: str,
        path: str,
        default: Any = _MISSING,
        positive: bool = False,
    ) -> float:
        key = f"{path}.{k}" if path else k
        v = tab.get(k, default)
        if v is _MISSING:
            raise self.fail(key, None, "missing required key")
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise self.fail(key, v, f"expected a number, got {type(v).__name__}")
        if not _finite(v):
            raise self.fail(key, v, "must be finite")
        if positive and v <= 0:
            raise self.fail(key, v, "must be > 0")
        return float(v)

    def integer(self, tab: dict[str, Any], k: str, path: str) -> int:
        key = f"{path}.{k}"
        v = tab.get(k, _MISSING)
        if v is _MISSING:
            raise self.fail(key, None, "missing required key")
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.fail(key, v, f"expected an integer, got {type(v).__name__}")
        return v

    def vector(
        self, tab: dict[str, Any], k: str, path: str, lengths: tuple[int, ...], positive: bool = False
    ) -> tuple[float, ...]:
        key = f"{path}.{k}"
        v = tab.get(k, _MISSING)
        if v is _MISSING:
            raise self.fail(key, None, "missing required key")
        want = " or ".join(str(n) for n in lengths)
        if not isinstance(v, list) or len(v) not in lengths:
            raise self.fail(key, v, f"expected an array of {want} numbers")
        for x in v:
            if isinstance(x, bool) or not isinstance(x, int | float) or not _finite(x):
                raise self.fail(key, v, f"expected an array of {want} finite numbers")
            if positive and x <= 0:
                raise self.fail(key, v, "every component must be > 0")
        return tuple(float(x) for x in v)

