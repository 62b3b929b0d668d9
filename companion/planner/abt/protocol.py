"""Model protocols for the generic ABT solver.

The solver knows nothing about the problem. A problem is any object with the members below.

Plain-Python model (:class:`Model`)
    States and observations are any hashable values. This always works, through the compiled core and an
    interpreter bridge. It is several times slower than a compiled model: RockSample takes about 6x
    longer per episode, and slower models or richer states cost more.

Compiled model (:class:`CompiledModel`)
    A :class:`Model` that also provides numba-compiled functions over integer states. The solver then runs
    entirely in machine code. States and observations must be ``int64`` (pack small records into an
    integer). The functions read their parameters from ``jit_data`` (any numba-typable value, e.g. a tuple
    of arrays). A model change can mutate those arrays in place, so nothing is recompiled. The functions
    draw random numbers with ``np.random.*``, which inside jitted code is numba's generator, seeded by the
    solver.

Legality convention: a belief node's legal actions are computed once from the first state that reaches it.
Legality must therefore be a function of the action-observation history: every state in one belief gets
the same mask. This holds for RockSample and for problems where the robot knows its own pose. ``step``
must still accept any action (for example by charging a penalty).
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Model(Protocol):
    """Generative POMDP model used by :class:`~companion.planner.abt.solver.ABTSolver`.

    Attributes
    ----------
    n_actions : int
        Actions are ``0 .. n_actions-1``.
    discount : float
        Discount factor ``gamma`` in ``(0, 1]``.

    Optional members
    ----------------
    generate_particles(action, observation, n, rng) -> list of states
        Fallback used when the particle filter cannot reach the minimum particle count after a real step.
        It returns states consistent with the new belief.
    """

    n_actions: int
    discount: float

    def sample_initial(self, rng: np.random.Generator) -> Hashable:
        """Draw one state from the initial belief ``b0``."""
        ...

    def step(self, state: Any, action: int, rng: np.random.Generator) -> tuple[Any, Hashable, float, bool]:
        """Generative model: ``(s, a) -> (s', o, r, terminal)``."""
        ...

    def legal_actions(self, state: Any) -> Sequence[int] | np.ndarray:
        """Legal actions in ``state``: indices, or a bool mask of shape ``(n_actions,)``."""
        ...

    def heuristic(self, state: Any) -> float:
        """Value estimate of a new leaf; an upper bound (such as an MDP value) works best with UCB."""
        ...


@runtime_checkable
class CompiledModel(Model, Protocol):
    """A :class:`Model` over ``int64`` states that also provides numba-compiled functions.

    Attributes
    ----------
    jit_data : Any
        Passed as the first argument to every ``jit_*`` function (tuple of arrays, array, ...).
    jit_step : numba dispatcher
        ``jit_step(data, s: int64, a: int64) -> (s_next: int64, obs: int64, reward: float64, terminal: bool)``.
    jit_heuristic : numba dispatcher
        ``jit_heuristic(data, s: int64) -> float64``.
    jit_legal : numba dispatcher
        ``jit_legal(data, s: int64, out: bool[n_actions]) -> None`` writes the legal mask in place.
    """

    jit_data: Any
    jit_step: Any
    jit_heuristic: Any
    jit_legal: Any


def is_compiled(model: Any) -> bool:
    """Whether ``model`` provides the compiled fast path."""
    return all(hasattr(model, name) for name in ("jit_data", "jit_step", "jit_heuristic", "jit_legal"))
