"""A campaign's record: ``DIR/results.csv``, one row per run, ``DIR/collisions.csv``, one row per collision of a
completed run, and ``DIR/campaign.json``, its mission options.

``results.csv`` gets one :class:`ResultRow` per run as it finishes (flushed), so an interrupted campaign
restarted with the same ``--out`` skips every run id already recorded; a failed or timed-out run is done
again only with ``--retry-failed``, an invalid one only with ``--retry-invalid``.

The mission options (clock, ``t_max``, base seed, extra mission arguments) are kept in ``DIR/campaign.json``
and a restart with different ones is refused (:func:`check_resume`), so one ``results.csv`` never mixes
incomparable runs.

``collisions.csv`` (:class:`CollisionsFile`) lists every collision of the completed runs with its explanation
from the run's ``summary.json`` (``collision_details``: phase, object, true and estimated pose, the estimate's
sigma, the rangers, the last action and who chose it), so that a campaign's losses are read in one table,
also once the runs' folders are gone. It is appended as each run is recorded; a campaign of an older version
lists only the collisions of the runs recorded since.
"""

from __future__ import annotations

import csv
import json
import math
import os
import threading
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from sitl_harness.campaign.grid import CampaignConfig, CampaignError, Configuration

__all__ = ["COLLISION_COLUMNS", "MISLOCALISED_M", "CollisionsFile", "ResultRow", "ResultsFile", "check_resume",
           "collision_records", "commits_flown", "read_results"]

#: A UAV whose estimate was ever this far from the truth, m, was mislocalised: the cells it marked explored and the
#: positions it shared were metres off, and its own margins from the map were measured from the wrong place.
MISLOCALISED_M = 2.0

@dataclass
class ResultRow:
    """One row of ``results.csv``: one run, whatever its outcome.

    ``status`` is ``ok`` (the mission ran; found or not), ``invalid`` (it ran, but its summary says it is not
    a valid measurement), ``failed`` (non-zero exit, no readable summary, or a worker error) or ``timeout``;
    ``reason`` says why for the last three (an invalid run's reasons joined by ``; ``). The mission's figures
    are None unless ``status`` is ``ok`` or ``invalid`` (an invalid run's are kept to look at, never counted);
    ``localisation_rmse_m`` is the mean over the UAVs of each one's RMSE. ``wall_time_s`` is the wall time
    of the mission process, start-up included. ``uavs_lost`` is the number of distinct UAVs with a collision
    (from the summary's ``collision_details``; None when the summary has none, as a mission of an older
    version), ``uavs_mislocalised`` the number of UAVs whose estimate was at some time more than
    :data:`MISLOCALISED_M` from the truth (from ``localisation_max_error_m``; None likewise). ``commit`` is the
    git commit of the code that flew the mission (its summary's ``commit``: :func:`sitl_harness.provenance.
    code_commit`; empty when the summary has none, as a mission of an older version or a failed one), so that a
    campaign resumed with other code shows it. New columns go last, so an older results.csv's columns are a
    prefix of these (see :class:`ResultsFile`).
    """

    run_id: str
    scenario: str
    uavs: int
    strategy: str
    reward: str
    target: str
    seed: int
    status: str
    reason: str = ""
    found: bool | None = None
    found_by: int | None = None
    time_to_find_s: float | None = None
    target_error_m: float | None = None
    coverage_fraction: float | None = None
    collisions: int | None = None
    messages_sent: int | None = None
    messages_lost: int | None = None
    localisation_rmse_m: float | None = None
    wall_time_s: float | None = None
    uavs_lost: int | None = None
    uavs_mislocalised: int | None = None
    commit: str = ""

    @property
    def configuration(self) -> Configuration:
        """The configuration of this run."""
        return Configuration(self.scenario, self.uavs, self.strategy, self.reward, self.target)

    def to_csv(self) -> dict[str, str]:
        """The row as CSV fields (None -> empty, booleans -> true/false)."""
        out = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if value is None:
                out[f.name] = ""
            elif isinstance(value, bool):
                out[f.name] = "true" if value else "false"
            else:
                out[f.name] = str(value)
        return out

    @classmethod
    def from_csv(cls, record: dict[str, str]) -> ResultRow:
        """Parse a row written by :meth:`to_csv`.

        Raises
        ------
        ValueError
            When a field is missing or does not parse.
        """
        kwargs: dict[str, Any] = {}
        for f in fields(cls):
            text = record.get(f.name)
            if text is None:
                raise ValueError(f"results.csv: no column {f.name!r}")
            kind = str(f.type)
            if text == "" and "None" in kind:
                kwargs[f.name] = None
            elif kind.startswith("bool"):
                if text not in ("true", "false"):
                    raise ValueError(f"results.csv: {f.name} = {text!r} is not true/false")
                kwargs[f.name] = text == "true"
            elif kind.startswith("int"):
                kwargs[f.name] = int(text)
            elif kind.startswith("float"):
                kwargs[f.name] = float(text)
            else:
                kwargs[f.name] = text
        return cls(**kwargs)


_COLUMNS = [f.name for f in fields(ResultRow)]


def commits_flown(rows: Iterable[ResultRow]) -> Counter[str]:
    """How many of the measured runs (completed or invalid: those with a summary) each commit flew; ``""`` for
    runs that did not record theirs (a version before the ``commit`` column)."""
    return Counter(r.commit for r in rows if r.status in ("ok", "invalid"))


def _append_csv(path: Path, columns: Sequence[str], records: Sequence[dict[str, str]]) -> None:
    """Append rows to a CSV file (its header first when it is new or empty), flushed to disk."""
    new = not path.exists() or path.stat().st_size == 0
    with path.open("a", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns)
        if new:
            writer.writeheader()
        writer.writerows(records)
        f.flush()
        os.fsync(f.fileno())


def _known_columns(names: Sequence[str] | None) -> bool:
    """Whether a results.csv header is this version's or an older one's (a prefix of today's columns)."""
    return bool(names) and list(names) == _COLUMNS[:len(names)]


def read_results(path: Path) -> dict[str, ResultRow]:
    """The rows of a results.csv by run id, read without changing the file; for a run recorded twice
    (``--retry-failed``), the later row.

    A file of an older version (its columns a prefix of today's) reads with the missing columns empty, and a last
    line cut short by a crash is left out, as :class:`ResultsFile` would upgrade and cut them: a report is written
    from another code's record (a campaign still flying, a snapshot's) without touching it.

    Raises
    ------
    CampaignError
        When the file is not a results.csv of this version or an older one.
    """
    if not path.exists() or path.stat().st_size == 0:
        return {}
    with path.open(newline="", encoding="utf-8") as f:
        text = f.read()
    complete = text[:text.rfind("\n") + 1]
    reader = csv.DictReader(complete.splitlines(keepends=True))
    if not _known_columns(reader.fieldnames):
        raise CampaignError(f"{path}: its columns are not those of a campaign's results.csv")
    try:  # a column the header lacks reads empty; a row shorter than its header is still refused (None)
        return {row.run_id: row for row in (ResultRow.from_csv({c: rec.get(c, "") for c in _COLUMNS})
                                             for rec in reader)}
    except ValueError as err:
        raise CampaignError(f"{path}: {err}") from err


class ResultsFile:
    """``results.csv``: read the rows recorded so far, append rows one at a time (flushed).

    A last line cut short by a crash of the campaign itself is dropped (and cut from the file) before
    anything is appended, so a resumed campaign redoes that run.

    A results.csv of an older version, whose columns are a prefix of today's (columns are only ever added
    at the end, e.g. ``uavs_lost``), is upgraded in place when opened: rewritten with today's header and
    the missing columns empty, so its runs are kept (read as unknown there, not redone) and new rows line
    up with the header. Any other set of columns is refused with :class:`CampaignError` by :meth:`rows`.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self._lock = threading.Lock()
        self._repair()

    def _repair(self) -> None:
        if not self.path.exists():
            return
        data = self.path.read_bytes()
        if data and not data.endswith(b"\n"):
            with self.path.open("r+b") as f:
                f.truncate(data.rfind(b"\n") + 1)
        self._upgrade()

    def _upgrade(self) -> None:
        """Rewrite an older version's file (its columns a proper prefix of today's) with today's columns."""
        with self.path.open(newline="") as f:
            reader = csv.DictReader(f)
            old = reader.fieldnames
            if not _known_columns(old) or len(old) == len(_COLUMNS):
                return  # today's file, empty, or not a results.csv at all (rows() refuses the last)
            records = list(reader)
        tmp = self.path.with_name(self.path.name + ".upgrade")
        with tmp.open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=_COLUMNS, restval="")
            writer.writeheader()
            writer.writerows(records)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.path)

    def rows(self) -> dict[str, ResultRow]:
        """The recorded rows by run id (:func:`read_results`).

        Raises
        ------
        CampaignError
            When the file is not a results.csv of this version.
        """
        return read_results(self.path)

    def append(self, row: ResultRow) -> None:
        """Append one row and flush it to disk."""
        with self._lock:
            _append_csv(self.path, _COLUMNS, [row.to_csv()])


#: The columns of ``collisions.csv``: the run, then one ``collision_details`` entry flattened (poses in m and deg,
#: the six ranges in :data:`sitl_harness.report.RANGER_ORDER`, space-separated, ``-`` for no reading).
COLLISION_COLUMNS = ("run_id", "scenario", "uavs", "strategy", "reward", "target", "seed", "uav", "t_s", "phase",
                     "object", "true_x_m", "true_y_m", "true_z_m", "true_yaw_deg", "est_x_m", "est_y_m", "est_z_m",
                     "est_yaw_deg", "error_m", "sigma_m", "yaw_sigma_deg", "rangers_m", "last_action", "chosen_by",
                     "last_action_reason")


def _cell(value: Any) -> str:
    return "" if value is None else str(value)


def collision_records(row: ResultRow, details: list[dict[str, Any]]) -> list[dict[str, str]]:
    """The ``collisions.csv`` rows of one run: its ``collision_details`` entries, flattened beside the run's key.

    ``error_m`` is the horizontal distance between the true and the estimated pose (empty without an estimate).
    Keys a detail lacks (a summary of an older version) are left empty.
    """
    out = []
    for d in details:
        rec = {k: _cell(getattr(row, k)) for k in COLLISION_COLUMNS[:7]}
        true, est = d.get("true_pose") or {}, d.get("estimated_pose") or {}
        for prefix, pose in (("true", true), ("est", est)):
            for axis in ("x_m", "y_m", "z_m", "yaw_deg"):
                rec[f"{prefix}_{axis}"] = _cell(pose.get(axis))
        if true and est:
            rec["error_m"] = f"{math.hypot(true['x_m'] - est['x_m'], true['y_m'] - est['y_m']):.3f}"
        ranges = d.get("rangers_m") or ()
        rec["rangers_m"] = " ".join("-" if r is None else f"{r:g}" for r in ranges)
        for k in ("uav", "t_s", "phase", "object", "sigma_m", "yaw_sigma_deg", "last_action", "chosen_by",
                  "last_action_reason"):
            rec[k] = _cell(d.get(k))
        out.append({k: rec.get(k, "") for k in COLLISION_COLUMNS})
    return out


class CollisionsFile:
    """``collisions.csv``: every collision of the completed runs, appended one run at a time (flushed)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._lock = threading.Lock()

    def append(self, row: ResultRow, details: list[dict[str, Any]]) -> None:
        """Append the collisions of one run (see :func:`collision_records`); nothing for a run without any."""
        records = collision_records(row, details)
        if not records:
            return
        with self._lock:
            _append_csv(self.path, COLLISION_COLUMNS, records)

    def records(self) -> list[dict[str, str]]:
        """The rows recorded so far (none when there is no file)."""
        if not self.path.exists():
            return []
        with self.path.open(newline="") as f:
            return list(csv.DictReader(f))


def check_resume(config: CampaignConfig) -> None:
    """Record the campaign's mission options in ``campaign.json``, or check them against those recorded.

    Raises
    ------
    CampaignError
        When ``campaign.json`` is not a campaign's record, or records other mission options.
    """
    path = config.out / "campaign.json"
    options = config.mission_options()
    if path.exists():
        try:
            recorded = json.loads(path.read_text())
        except (OSError, ValueError) as err:  # ValueError: not JSON, or not UTF-8
            raise CampaignError(f"{path}: not a campaign's record ({err}): use another --out") from err
        if not isinstance(recorded, dict):
            raise CampaignError(f"{path}: not a campaign's record (a JSON {type(recorded).__name__}, not an "
                                f"object): use another --out")
        if diff := [k for k in options if recorded.get(k) != options[k]]:
            k = diff[0]
            raise CampaignError(f"{config.out} holds a campaign run with {k} = {recorded.get(k)!r}, not "
                                f"{options[k]!r}: use another --out, or the same mission options")
    else:
        path.write_text(json.dumps(options, indent=2) + "\n")
