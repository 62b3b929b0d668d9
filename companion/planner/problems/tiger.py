"""Tiger (Kaelbling, Littman & Cassandra 1998): the smallest POMDP, written as a plain-Python model.

It is the example of :mod:`companion.planner.abt`'s :class:`~companion.planner.abt.Model` protocol (see
docs/PLANNER.md): nothing but ``n_actions``, ``discount`` and four methods, with strings as states and
observations. The solver interns them and runs its compiled core through the interpreter bridge.

A tiger is behind the left or the right door. ``LISTEN`` costs 1 and reports the tiger's side correctly
with probability 0.85. Opening a door ends the episode: +10 for the free door, -100 for the tiger's.
"""

from __future__ import annotations

import numpy as np

__all__ = ["LISTEN", "OPEN_LEFT", "OPEN_RIGHT", "Tiger"]

LISTEN, OPEN_LEFT, OPEN_RIGHT = 0, 1, 2


class Tiger:
    """Episodic Tiger.

    States: ``"tiger-left"``, ``"tiger-right"`` and the absorbing ``"done"``. Observations:
    ``"hear-left"``, ``"hear-right"`` after ``LISTEN``, ``None`` after opening a door.

    Attributes
    ----------
    listen_accuracy : float
        Probability that ``LISTEN`` reports the tiger's true side.
    """

    n_actions = 3
    discount = 0.95

    def __init__(self, listen_accuracy: float = 0.85) -> None:
        self.listen_accuracy = float(listen_accuracy)

    def sample_initial(self, rng: np.random.Generator) -> str:
        """The tiger is behind either door with probability 1/2."""
        return "tiger-left" if rng.random() < 0.5 else "tiger-right"

    def step(self, state: str, action: int, rng: np.random.Generator) -> tuple[str, str | None, float, bool]:
        """``(s, a) -> (s', o, r, terminal)``."""
        if state == "done":
            return "done", None, 0.0, True
        side = state.split("-")[1]
        if action == LISTEN:
            other = "right" if side == "left" else "left"
            heard = side if rng.random() < self.listen_accuracy else other
            return state, "hear-" + heard, -1.0, False
        opened = "left" if action == OPEN_LEFT else "right"
        return "done", None, (-100.0 if opened == side else 10.0), True

    def legal_actions(self, state: str) -> list[int]:
        """Every action while the doors are closed."""
        return [] if state == "done" else [LISTEN, OPEN_LEFT, OPEN_RIGHT]

    def heuristic(self, state: str) -> float:
        """Upper bound of the value: open the free door at once (+10)."""
        return 0.0 if state == "done" else 10.0
