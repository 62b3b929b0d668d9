"""Generic Adaptive Belief Tree (ABT) POMDP solver with a numba-compiled core.

Public API: :class:`ABTSolver`, :class:`ChangeReport`, the model protocols :class:`Model` and
:class:`CompiledModel`, :func:`is_compiled`, and :func:`peak_rss_bytes` (the process's, for statistics).
The solver knows nothing about the problem domain.
"""

from .protocol import CompiledModel, Model, is_compiled
from .solver import ABTSolver, ChangeReport, peak_rss_bytes

__all__ = ["ABTSolver", "ChangeReport", "CompiledModel", "Model", "is_compiled", "peak_rss_bytes"]
