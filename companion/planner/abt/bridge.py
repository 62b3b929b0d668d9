"""Bridge that lets a plain-Python model drive the compiled ABT core.

The core (:mod:`.core`) only sees integer states and observations and calls ``step(data, s, a)``,
``heuristic(data, s)`` and ``legal(data, s, out)``. For a Python model the three functions below are
generic compiled stubs that jump back into the interpreter with ``numba.objmode``; ``data`` is the id of a
:class:`PythonModelAdapter` in a registry. The adapter interns the model's hashable states and observations
as integer ids, so any Python state type works. The stubs are compiled once for all Python models.
"""

from __future__ import annotations

import itertools
from collections.abc import Hashable
from typing import Any

import numba
import numpy as np

_REGISTRY: dict[int, PythonModelAdapter] = {}
_IDS = itertools.count(1)


class PythonModelAdapter:
    """Interns a Python model's states/observations and exposes integer-id callbacks.

    Parameters
    ----------
    model : Model
        Object following :class:`~companion.planner.abt.protocol.Model`.
    rng : numpy.random.Generator
        Generator handed to the model's ``step`` (seeded by the solver, so runs are reproducible).
    """

    def __init__(self, model: Any, rng: np.random.Generator) -> None:
        self.model = model
        self.rng = rng
        self.n_actions = int(model.n_actions)
        self.states: list[Hashable] = []
        self._state_ids: dict[Hashable, int] = {}
        self.observations: list[Hashable] = []
        self._obs_ids: dict[Hashable, int] = {}
        self.id = next(_IDS)
        _REGISTRY[self.id] = self

    def close(self) -> None:
        """Drop the adapter from the registry."""
        _REGISTRY.pop(self.id, None)

    # interning -----------------------------------------------------------------------------------
    def state_id(self, state: Hashable) -> int:
        """Integer id of ``state`` (assigned on first sight)."""
        sid = self._state_ids.get(state)
        if sid is None:
            sid = len(self.states)
            self._state_ids[state] = sid
            self.states.append(state)
        return sid

    def obs_id(self, obs: Hashable) -> int:
        """Integer id of observation ``obs`` (assigned on first sight)."""
        oid = self._obs_ids.get(obs)
        if oid is None:
            oid = len(self.observations)
            self._obs_ids[obs] = oid
            self.observations.append(obs)
        return oid

    def compact(self, used: np.ndarray) -> np.ndarray:
        """Keep only the states whose ids are in ``used`` (sorted unique int64 (K,)); return the id map.

        Returns
        -------
        int64 (n_states,)
            New id for each old id (-1 when dropped).
        """
        remap = np.full(len(self.states), -1, np.int64)
        remap[used] = np.arange(used.shape[0])
        self.states = [self.states[i] for i in used.tolist()]
        self._state_ids = {s: i for i, s in enumerate(self.states)}
        return remap

    # callbacks -----------------------------------------------------------------------------------
    def step(self, sid: int, action: int) -> tuple[int, int, float, bool]:
        s2, obs, reward, terminal = self.model.step(self.states[sid], int(action), self.rng)
        return self.state_id(s2), self.obs_id(obs), float(reward), bool(terminal)

    def heuristic(self, sid: int) -> float:
        return float(self.model.heuristic(self.states[sid]))

    def legal(self, sid: int, out: np.ndarray) -> None:
        acts = self.model.legal_actions(self.states[sid])
        arr = np.asarray(acts)
        if arr.dtype == np.bool_ and arr.shape == out.shape:
            out[:] = arr
        else:
            out[:] = False
            out[arr.astype(np.int64)] = True


def _py_step(mid: int, s: int, a: int) -> tuple[int, int, float, bool]:
    return _REGISTRY[mid].step(s, a)


def _py_heuristic(mid: int, s: int) -> float:
    return _REGISTRY[mid].heuristic(s)


def _py_legal(mid: int, s: int, out: np.ndarray) -> None:
    _REGISTRY[mid].legal(s, out)


@numba.njit
def bridge_step(mid: int, s: int, a: int) -> tuple[int, int, float, bool]:
    """Compiled stub: ``step`` of the Python model registered under ``mid``."""
    with numba.objmode(s2="int64", o="int64", r="float64", term="boolean"):
        s2, o, r, term = _py_step(mid, s, a)
    return s2, o, r, term


@numba.njit
def bridge_heuristic(mid: int, s: int) -> float:
    """Compiled stub: ``heuristic`` of the Python model registered under ``mid``."""
    with numba.objmode(h="float64"):
        h = _py_heuristic(mid, s)
    return h


@numba.njit
def bridge_legal(mid: int, s: int, out: np.ndarray) -> None:
    """Compiled stub: writes the legal mask (bool (A,)) of the Python model registered under ``mid``."""
    with numba.objmode():
        _py_legal(mid, s, out)
