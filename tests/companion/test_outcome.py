"""How a mission ended: the outcome names, the console line and the JSON result file (companion.outcome)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from companion.outcome import MissionReport, MissionResult, Outcome, ResultFileError


def _found() -> MissionReport:
    return MissionReport("uav0", MissionResult(Outcome.FOUND, t_s=16.700000000000003, target_xy_m=(-4.0213, 5.0571),
                                               target_tag_id=1, explored_cells=40, steps=17, faults=["a", "b"]))


def test_the_console_line_reads_as_before() -> None:
    assert _found().line() == "uav0: found at (-4.02, 5.06) m after 16.7 s, 17 steps, 40 cells explored, 2 faults"
    peer = MissionReport("uav2", MissionResult(Outcome.FOUND_BY_PEER, t_s=17.0, found_by=0, explored_cells=31,
                                               steps=18))
    assert peer.line() == "uav2: found by peer 0 after 17.0 s, 18 steps, 31 cells explored, 0 faults"


def test_a_result_file_reads_back_what_was_written(tmp_path: Path) -> None:
    path = tmp_path / "uav0.result.json"
    _found().write(path)
    assert MissionReport.read(path) == _found()
    data = json.loads(path.read_text())
    assert data["format"] == 1 and data["outcome"] == "found" and data["target_xy_m"] == [-4.0213, 5.0571]
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temporary file left behind


def test_outcome_names_and_which_end_a_mission_normally() -> None:
    assert [str(o) for o in Outcome] == ["found", "found by peer", "not found", "policy done", "link lost", "crashed",
                                         "failed"]
    assert {o for o in Outcome if o.normal} == {Outcome.FOUND, Outcome.FOUND_BY_PEER, Outcome.NOT_FOUND,
                                                Outcome.POLICY_DONE}


@pytest.mark.parametrize(("change", "key"), [
    (None, "<file>"),  # no file
    ("{not json", "<file>"),
    ("[1, 2]", "<file>"),
    ({"outcome": "landed"}, "outcome"),
    ({"outcome": ["found"]}, "outcome"),
    ({"format": 2}, "format"),
    ({"t_s": "16.7"}, "t_s"),
    ({"t_s": None}, "t_s"),
    ({"explored_cells": 4.0}, "explored_cells"),
    ({"target_xy_m": [1.0]}, "target_xy_m"),
    ({"faults": [1]}, "faults"),
])
def test_a_missing_or_garbled_result_file_is_an_error_naming_the_key(tmp_path: Path, change: object,
                                                                      key: str) -> None:
    path = tmp_path / "r.json"
    if isinstance(change, str):
        path.write_text(change)
    elif isinstance(change, dict):
        path.write_text(json.dumps({**_found().to_json(), **change}))
    with pytest.raises(ResultFileError) as err:
        MissionReport.read(path)
    assert err.value.key == key
