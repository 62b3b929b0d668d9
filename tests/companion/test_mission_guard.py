"""The mission's guard on a doubtful estimate: Forward only where the rangers themselves see room."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from companion.actions import Action
from companion.config import load_config
from companion.localisation import RangerInnovation
from companion.mission import Mission
from tests.conftest import SCENARIO_ONE


def _mission(tmp_path: Path) -> Mission:
    path = tmp_path / "uav0.toml"
    path.write_text(f'[scenario]\npath = "{SCENARIO_ONE}"\n[camera]\nsource = "none"\n'
                    f'[log]\ndir = "{tmp_path / "logs"}"\n')
    return Mission(load_config(path))


def _disagreeing(m: Mission) -> None:
    """2 s of ranger sets whose hits the EKF rejected (the estimate is metres off)."""
    gated = tuple(RangerInnovation(n, 1.0, 3.0, -2.0, 0.01, 400.0, "gated")
                  for n in ("forward", "back", "left", "right", "up", "down"))
    for k in range(20):
        m._agreement.add(0.1 * k, gated)


def test_a_doubtful_estimate_turns_instead_of_flying_at_a_wall(tmp_path: Path) -> None:
    m = _mission(tmp_path)
    m._ranges = np.array([1.0, 4.0, 2.0, 0.6, 1.2, 1.5])  # a wall 1 m ahead: less than the move and its stop
    assert m._guard(Action.FORWARD) is None  # the estimate agrees with the map: the planner's map checks hold
    _disagreeing(m)
    turn, why = m._guard(Action.FORWARD)
    assert turn is Action.TURN_LEFT and "doubtful" in why  # towards the side with more room
    m._ranges = np.array([1.0, 4.0, 0.6, 2.0, 1.2, 1.5])
    assert m._guard(Action.FORWARD)[0] is Action.TURN_RIGHT
    assert m._guard(Action.TURN_LEFT) is None and m._guard(Action.GO_UP) is None  # only Forward moves the UAV on


def test_a_doubtful_estimate_still_flies_forward_into_room_the_rangers_see(tmp_path: Path) -> None:
    m = _mission(tmp_path)
    _disagreeing(m)
    m._ranges = np.array([4.0, 4.0, 1.0, 1.0, 1.2, 1.5])  # nothing in range ahead, 1 m on each side
    assert m._guard(Action.FORWARD) is None
    m._ranges = np.array([4.0, 4.0, 1.0, 0.45, 1.2, 1.5])  # a wall inside the standoff on the right
    assert m._guard(Action.FORWARD) is not None
