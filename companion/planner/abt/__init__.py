"""Generic Adaptive Belief Tree (ABT) POMDP solver with a numba-compiled core.

Public API: :class:`ABTSolver`, :class:`ChangeReport`, the model protocols :class:`Model` and
:class:`CompiledModel`, and :func:`is_compiled`. The solver knows nothing about the problem domain.
"""

from .protocol import CompiledModel, Model, is_compiled
from .solver import ABTSolver, ChangeReport

__all__ = ["ABTSolver", "ChangeReport", "CompiledModel", "Model", "is_compiled"]
