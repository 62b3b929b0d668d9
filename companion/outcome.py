"""How a companion's mission ended: the contract between a companion and whatever started it (the harness's
``sitl-harness run``, a board's launch).

* :class:`Outcome`: how the mission ended, one of a fixed set of names.
* :class:`MissionResult`: the outcome with its figures (simulated time, steps, explored cells, faults, the target).
* :class:`MissionReport`: one UAV's result, as the console line a person reads at the end of ``companion run``::

      uav0: found at (-4.02, 5.06) m after 16.7 s, 17 steps, 40 cells explored, 0 faults

  and as the JSON result file it writes when ``log.result_file`` is set (written whole or not at all), e.g.::

      {"format": 1, "uav": "uav0", "outcome": "found", "t_s": 16.7, "target_xy_m": [-4.02, 5.06],
       "target_tag_id": 1, "found_by": null, "explored_cells": 40, "steps": 17, "faults": []}

  which :meth:`MissionReport.read` reads back (:class:`ResultFileError` for a missing or garbled file).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import Any

from companion.errors import FileKeyError

__all__ = ["RESULT_FORMAT", "MissionReport", "MissionResult", "Outcome", "ResultFileError"]

#: Version of the result file's layout.
RESULT_FORMAT = 1


class Outcome(StrEnum):
    """How a mission ended (its value is the name in the console line and the result file)."""

    FOUND = "found"  #: this UAV saw the target
    FOUND_BY_PEER = "found by peer"  #: a peer reported the target over the mesh
    NOT_FOUND = "not found"  #: t_max passed
    POLICY_DONE = "policy done"  #: the policy had nothing left to do (the lawnmower's sweep ended)
    LINK_LOST = "link lost"  #: the autopilot link was lost (and not back in time, or autopilot.on_link_loss = exit)
    CRASHED = "crashed"  #: the autopilot disarmed in flight (a collision)
    FAILED = "failed"  #: any other fault ended it (a refused offboard, a phase that did not finish, ...)

    @property
    def normal(self) -> bool:
        """Whether the mission ran to its end (found, not found, or nothing left to do): exit status 0."""
        return self in (Outcome.FOUND, Outcome.FOUND_BY_PEER, Outcome.NOT_FOUND, Outcome.POLICY_DONE)


@dataclass
class MissionResult:
    """How a mission ended."""

    outcome: Outcome
    t_s: float = 0.0
    target_xy_m: tuple[float, float] | None = None
    target_tag_id: int | None = None
    found_by: int | None = None
    explored_cells: int = 0
    steps: int = 0
    faults: list[str] = field(default_factory=list)


class ResultFileError(FileKeyError):
    """A result file that is missing, unreadable or not one (the key is ``<file>`` for the file itself)."""


@dataclass(frozen=True)
class MissionReport:
    """One UAV's mission result under its name (``uav.name``)."""

    uav: str
    result: MissionResult

    def line(self) -> str:
        """The console line."""
        r = self.result
        by = f" {r.found_by}" if r.outcome == Outcome.FOUND_BY_PEER else ""
        target = f" at ({r.target_xy_m[0]:.2f}, {r.target_xy_m[1]:.2f}) m" if r.target_xy_m else ""
        return (f"{self.uav}: {r.outcome}{by}{target} after {r.t_s:.1f} s, {r.steps} steps, "
                f"{r.explored_cells} cells explored, {len(r.faults)} faults")

    def to_json(self) -> dict[str, Any]:
        """The result file's content."""
        r = dataclasses.asdict(self.result)
        r["outcome"] = str(self.result.outcome)
        r["target_xy_m"] = list(self.result.target_xy_m) if self.result.target_xy_m is not None else None
        return {"format": RESULT_FORMAT, "uav": self.uav, **r}

    def write(self, path: str | Path) -> None:
        """Write the result file: whole (a temporary file beside it, then renamed) or not at all.

        Raises
        ------
        OSError
            When it cannot be written.
        """
        path = Path(path)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        try:
            tmp.write_text(json.dumps(self.to_json(), indent=1) + "\n")
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)

    @classmethod
    def read(cls, path: str | Path) -> MissionReport:
        """Read a result file written by :meth:`write`.

        Raises
        ------
        ResultFileError
            When the file is missing or unreadable, is not JSON, or a key is missing or of the wrong kind.
        """
        try:
            data = json.loads(Path(path).read_text())
        except FileNotFoundError:
            raise ResultFileError(path, "<file>", str(path), "no such file") from None
        except (OSError, UnicodeDecodeError, ValueError) as err:  # json.JSONDecodeError is a ValueError
            raise ResultFileError(path, "<file>", str(path), f"not a result file: {err}") from None
        if not isinstance(data, dict):
            raise ResultFileError(path, "<file>", data, "not a JSON object")

        def get(key: str, ok: Any, what: str, optional: bool = False) -> Any:
            value = data.get(key)
            if not ((optional and value is None) or ok(value)):
                raise ResultFileError(path, key, value, f"must be {what}")
            return value

        get("format", lambda v: v == RESULT_FORMAT, f"{RESULT_FORMAT}")
        outcome = get("outcome", lambda v: isinstance(v, str) and v in {o.value for o in Outcome},
                      f"one of {[o.value for o in Outcome]}")
        xy = get("target_xy_m", lambda v: isinstance(v, list) and len(v) == 2 and all(_number(x) for x in v),
                 "[x, y] in m or null", optional=True)
        result = MissionResult(
            outcome=Outcome(outcome),
            t_s=float(get("t_s", _number, "a number of seconds")),
            target_xy_m=(float(xy[0]), float(xy[1])) if xy is not None else None,
            target_tag_id=get("target_tag_id", _integer, "an integer or null", optional=True),
            found_by=get("found_by", _integer, "an integer or null", optional=True),
            explored_cells=get("explored_cells", _integer, "an integer"),
            steps=get("steps", _integer, "an integer"),
            faults=get("faults", lambda v: isinstance(v, list) and all(isinstance(x, str) for x in v),
                       "a list of strings"),
        )
        return cls(get("uav", lambda v: isinstance(v, str), "a string"), result)


def _integer(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _number(v: Any) -> bool:
    return _integer(v) or (isinstance(v, float) and math.isfinite(v))
