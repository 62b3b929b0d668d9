"""The lawnmower policy flies its path with the paper's discrete actions."""

from __future__ import annotations

import itertools
import math

import numpy as np

from companion.actions import Action, ActionSpeeds, Pose, apply_action
from companion.policy import LawnmowerPolicy


def _fly(policy: LawnmowerPolicy, pose: Pose, steps: int) -> list[Pose]:
    track = [pose]
    for _ in range(steps):
        if policy.done:
            break
        pose = apply_action(pose, policy.decide(pose), policy.speeds)
        track.append(pose)
    return track


def _distance_to_path(p: Pose, path: np.ndarray) -> float:
    best = math.inf
    for a, b in itertools.pairwise(path):
        ab = b - a
        t = min(max(float(np.dot((p.x_m, p.y_m) - a, ab) / np.dot(ab, ab)), 0.0), 1.0)
        best = min(best, float(np.hypot(*((p.x_m, p.y_m) - (a + t * ab)))))
    return best


def test_flies_a_boustrophedon_path_to_its_end_close_to_the_lanes() -> None:
    path = np.array([[0.0, 0.0], [8.0, 0.0], [8.0, 1.2], [0.0, 1.2], [0.0, 2.4], [8.0, 2.4]])
    policy = LawnmowerPolicy(path, ActionSpeeds())
    track = _fly(policy, Pose(0.0, 0.0, 1.5, 0.0), 200)
    assert policy.done
    assert len(track) < 80  # about 30 m of path at 0.8 m a step, plus the turns
    assert max(_distance_to_path(p, path) for p in track) < 0.6
    assert policy.decide(track[-1]) is Action.HOVER


def test_a_sideways_offset_is_turned_out_not_flown_along() -> None:
    path = np.array([[0.0, 0.0], [20.0, 0.0]])
    policy = LawnmowerPolicy(path, ActionSpeeds())
    policy.index = 1
    start = Pose(0.0, -1.0, 1.5, 0.0)  # 1 m right of the lane, heading along it
    assert policy.decide(start) is Action.TURN_LEFT
    track = _fly(policy, start, 30)
    assert all(abs(p.y_m) < 0.3 for p in track[4:])
