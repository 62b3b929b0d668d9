"""Small plain-Python models used by the planner tests."""

from __future__ import annotations

import numpy as np

LISTEN, OPEN_LEFT, OPEN_RIGHT = 0, 1, 2


class Tiger:
    """Episodic Tiger problem, written against the plain-Python model protocol only.

    A tiger is behind the left or the right door. LISTEN costs 1 and reports the tiger's side with
    probability 0.85. Opening a door ends the episode: +10 for the free door, -100 for the tiger's door.
    States and observations are strings, so the solver has to intern them.
    """

    n_actions = 3
    discount = 0.95

    def sample_initial(self, rng: np.random.Generator) -> str:
        return "tiger-left" if rng.random() < 0.5 else "tiger-right"

    def step(self, state: str, action: int, rng: np.random.Generator) -> tuple[str, str | None, float, bool]:
        if state == "done":
            return "done", None, 0.0, True
        side = state.split("-")[1]
        if action == LISTEN:
            other = "right" if side == "left" else "left"
            heard = side if rng.random() < 0.85 else other
            return state, "hear-" + heard, -1.0, False
        opened = "left" if action == OPEN_LEFT else "right"
        return "done", None, (-100.0 if opened == side else 10.0), True

    def legal_actions(self, state: str) -> list[int]:
        return [] if state == "done" else [LISTEN, OPEN_LEFT, OPEN_RIGHT]

    def heuristic(self, state: str) -> float:
        return 0.0 if state == "done" else 10.0
