"""The error every input file of the project raises: it names the file, the key and the value."""

from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = ["FileKeyError"]


class FileKeyError(ValueError):
    """A bad value in an input file, e.g. ``scenarios/x.toml: targets.P1 = [99.0, 1.0]: outside the hall``.

    Parameters
    ----------
    source : str or Path
        The file (or a pseudo-source such as ``"<overrides>"``).
    key : str
        Dotted path of the offending key, e.g. ``mission.d_c_m[1]`` or ``starts[2]``.
    value : Any
        The offending value.
    problem : str
        What is wrong with it.
    """

    def __init__(self, source: str | Path, key: str, value: Any, problem: str) -> None:
        self.source = str(source)
        self.key = key
        self.value = value
        self.problem = problem
        super().__init__(f"{self.source}: {key} = {value!r}: {problem}")
