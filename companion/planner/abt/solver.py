"""ABT solver: the Python-facing API over the compiled core (:mod:`.core`).

Typical loop::

    solver = ABTSolver(model, seed=1, ucb_c=5.0)
    while not done:
        solver.improve(episodes=10_000)          # or time_s=0.1
        a = solver.best_action()
        s, o, r, done = environment.step(a)
        solver.update(a, o)                      # re-root, prune, top up particles
        if the map changed:
            model.<mutate>(...)
            solver.apply_changes(states=..., heuristic_states=...)

Design
------
* One compiled ABT core for every model (see :mod:`.core`); plain-Python models go through the bridge of
  :mod:`.bridge`. There is no second pure-Python copy of the algorithm to keep in sync.
* The tree is a struct of preallocated numpy arrays (:class:`~.tree.Tree`) on anonymous mappings: a re-root
  compacts it in place and returns the pages it no longer uses. The compiled loops stop with ``NEED_GROW``
  before they would overflow; this class then doubles the arrays and resumes with the same random stream.
* Every compiled call gets a seed derived from ``(seed, call number)``, so for an episode budget the tree
  depends only on the seed and the call sequence, whatever else uses numba's or numpy's generators.
* Wall-time budgets run in chunks sized to a few milliseconds of search, timed here.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import resource
import time
from collections.abc import Callable, Hashable, Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import core, tree
from .bridge import PythonModelAdapter, bridge_heuristic, bridge_legal, bridge_step
from .protocol import is_compiled

_LIBC_NAME = ctypes.util.find_library("c")
_MALLOC_TRIM = getattr(ctypes.CDLL(_LIBC_NAME), "malloc_trim", None) if _LIBC_NAME else None


def release_free_memory() -> bool:
    """Return the C heap's free pages to the operating system (glibc ``malloc_trim(0)``).

    The tree arrays live on mappings of their own (:func:`.tree.release_unused` returns their unused
    pages after a re-root); the small per-step arrays (the previous belief, the subtree map) come from
    the C heap, whose free pages glibc otherwise keeps resident.
    Costs well under a millisecond; a no-op (returns False) where the C library has no ``malloc_trim``.
    """
    if _MALLOC_TRIM is None:
        return False
    _MALLOC_TRIM(0)
    return True


def peak_rss_bytes() -> int:
    """Peak resident memory of this process, bytes: the kernel's high-water mark ``VmHWM``.

    Not ``getrusage``'s ``ru_maxrss``: on Linux that is also at least the resident memory of the process
    image an ``execve`` replaced, so a process started by a large parent (the simulator harness forks
    each companion) reports the parent's size. ``ru_maxrss`` only where /proc is missing.
    """
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


@dataclass
class ChangeReport:
    """Outcome of :meth:`ABTSolver.apply_changes`.

    Attributes
    ----------
    affected_entries : int
        History entries whose state was reported affected (transition, reward or observation).
    heuristic_entries : int
        Entries whose state's heuristic changed.
    repaired_histories : int
        Sequences re-simulated, re-scored or deleted.
    total_histories : int
        Live sequences before the change.
    model_steps : int
        Generative-model calls made by the repair.
    seconds : float
        Wall time of the repair.
    """

    affected_entries: int
    heuristic_entries: int
    repaired_histories: int
    total_histories: int
    model_steps: int
    seconds: float


class ABTSolver:
    """Adaptive Belief Tree (Kurniawati & Yadav 2013) online POMDP solver.

    Parameters
    ----------
    model : Model or CompiledModel
        Problem following :mod:`.protocol`.
    seed : int
        Seed of every random choice of the solver (and of the Python model's ``rng``).
    ucb_c : float
        UCB exploration constant ``c`` (scale it with the reward range; TAPIR uses 5 for RockSample).
    max_depth : int
        Maximum episode depth relative to the current root.
    min_particles : int
        Particles kept at the root after each real step (particle-filter top-up); also the size of the
        initial belief sample.
    compiled : bool or None
        Force (``True``) or refuse (``False``) the model's compiled functions; ``None`` picks them when
        present.
    pf_tries_per_particle : int
        Rejection-sampling budget of the particle filter, per missing particle.
    capacity : int
        Initial node capacity (entries get 16 times as many rows, sequences and root slots 4 times). Spare
        capacity costs address space, not memory (the arrays are mappings whose pages the kernel backs
        once written), so the default is large enough that a RockSample search at 10,000 episodes per
        step never grows: a growth copies the arrays, briefly holding them twice. Beyond it the arrays
        double.
    estimator : {"mean", "max"}
        ``"mean"`` (default): ``Q(b,a)`` is the mean discounted return of the histories through ``(b,a)``.
        This equals TAPIR's visit-weighted ``mean`` belief estimator applied recursively.
        ``"max"``: ``V(b) = max_a Q(b,a)`` backed up into the parent's ``Q``. On RockSample(7,8) the max
        backup made the rover dither (12.6 +- 2.2 over 12 runs, against 16.5 +- 2.6 for the mean).
    """

    def __init__(
        self,
        model: Any,
        *,
        seed: int = 0,
        ucb_c: float = 1.0,
        max_depth: int = 90,
        min_particles: int = 1000,
        compiled: bool | None = None,
        pf_tries_per_particle: int = 100,
        capacity: int = 1 << 16,
        estimator: str = "mean",
    ) -> None:
        self.model = model
        self.seed = int(seed)
        self.ucb_c = float(ucb_c)
        self.max_depth = int(max_depth)
        self.min_particles = int(min_particles)
        self.gamma = float(model.discount)
        self.n_actions = int(model.n_actions)
        self.pf_tries_per_particle = int(pf_tries_per_particle)
        use_jit = is_compiled(model) if compiled is None else bool(compiled)
        if use_jit and not is_compiled(model):
            raise TypeError("model has no jit_step/jit_heuristic/jit_legal/jit_data")
        self.compiled = use_jit
        self._rng = np.random.default_rng([self.seed, 7])
        self._calls = 0
        self._adapter: PythonModelAdapter | None = None
        if use_jit:
            self._fns = (model.jit_step, model.jit_heuristic, model.jit_legal)
            self._data = model.jit_data
        else:
            self._adapter = PythonModelAdapter(model, np.random.default_rng([self.seed, 11]))
            self._fns = (bridge_step, bridge_heuristic, bridge_legal)
            self._data = np.int64(self._adapter.id)
        if estimator not in ("max", "mean"):
            raise ValueError("estimator must be 'max' or 'mean'")
        self.estimator = estimator
        self._est = tree.MAX_BACKUP if estimator == "max" else tree.MEAN_BACKUP
        self._cap = int(capacity)
        self._t = tree.allocate_tree(self.n_actions, self._cap, 16 * self._cap, 4 * self._cap, 4 * self._cap)
        self._t.meta[tree.ESTIMATOR] = self._est
        self._dt = core.data_type(self._data)
        self._last_eps = 0
        self._last_secs = 0.0
        self._steps_taken = 0
        self.belief_lost = False
        states = [self._encode(model.sample_initial(self._rng)) for _ in range(self.min_particles)]
        self._ensure(entries=len(states), seqs=len(states), nodes=1)
        _, heur, legal = self._fns
        self._k("add_particles")(self._t, np.asarray(states, np.int64), self.gamma, heur, legal, self._data)

    # ------------------------------------------------------------------------------------------------
    # helpers
    # ------------------------------------------------------------------------------------------------
    def __del__(self) -> None:
        if getattr(self, "_adapter", None) is not None:
            self._adapter.close()

    def _encode(self, state: Hashable) -> int:
        return int(state) if self._adapter is None else self._adapter.state_id(state)

    def _decode(self, sid: int) -> Any:
        return int(sid) if self._adapter is None else self._adapter.states[int(sid)]

    def _k(self, name: str) -> Any:
        """Compiled entry point of core function ``name`` for this model's data type."""
        return core.entry(name, self._dt)

    def _next_seed(self) -> int:
        self._calls += 1
        return int(np.random.SeedSequence([self.seed, self._calls]).generate_state(1)[0])

    def _ensure(self, entries: int = 0, seqs: int = 0, nodes: int = 0) -> None:
        """Grow the arrays (doubling) so that the given additional items fit."""
        t = self._t
        m = t.meta
        cn, ce, cs, cr = t.nd_v.shape[0], t.e_state.shape[0], t.s_start.shape[0], t.root_seq.shape[0]
        need_n = int(m[tree.N_NODES]) + nodes + 1
        need_e = int(m[tree.N_ENTRIES]) + entries + self.max_depth + 2
        need_s = int(m[tree.N_SEQS]) + seqs + 1
        need_r = int(m[tree.N_ROOT]) + seqs + 1

        def grown(cap: int, need: int) -> int:
            while cap < need:
                cap *= 2
            return cap

        new = (grown(cn, need_n), grown(ce, need_e), grown(cs, need_s), grown(cr, need_r))
        if 2 * need_n > t.h_val.shape[0] or new != (cn, ce, cs, cr):
            self._t = tree.grow_tree(t, self.n_actions, *new)

    # ------------------------------------------------------------------------------------------------
    # search
    # ------------------------------------------------------------------------------------------------
    def improve(self, episodes: int | None = None, time_s: float | None = None) -> int:
        """Run ABT episodes from the current belief.

        Parameters
        ----------
        episodes : int, optional
            Episode budget (deterministic for a given seed and call sequence).
        time_s : float, optional
            Wall-time budget in seconds. With both, stops at whichever comes first.

        Returns
        -------
        int
            Episodes run.
        """
        if episodes is None and time_s is None:
            raise ValueError("give episodes and/or time_s")
        step, heur, legal = self._fns
        run = self._k("run_episodes")
        t0 = time.perf_counter()
        done = 0
        chunk = 256
        seed = self._next_seed()
        while True:
            n = (episodes - done) if episodes is not None else 1 << 60
            if time_s is not None:
                n = min(n, chunk)
            if n <= 0:
                break
            d, status = run(self._t, n, seed, self.gamma, self.ucb_c, self.max_depth, step, heur,
                            legal, self._data)
            seed = -1  # later chunks go on with the same random stream
            done += d
            if status == core.NEED_GROW:
                self._ensure(entries=16 * self.max_depth, seqs=16, nodes=16)
                continue
            if status == core.NO_PARTICLES:
                self.belief_lost = True
                break
            if time_s is not None:
                el = time.perf_counter() - t0
                if el >= time_s:
                    break
                rate = done / max(el, 1e-6)
                chunk = int(min(max(rate * min(0.01, time_s - el), 16), 1 << 20))
        self._last_eps = done
        self._last_secs = time.perf_counter() - t0
        return done

    def action_values(self) -> np.ndarray:
        """Root action values ``Q(b0, a)``.

        Returns
        -------
        float64 (n_actions,)
            ``NaN`` for untried or illegal actions.
        """
        t = self._t
        q = np.full(self.n_actions, np.nan)
        if t.meta[tree.N_NODES] == 0:
            return q
        n = t.an_n[0]
        ok = (n > 0) & t.legal[0]
        q[ok] = t.an_r[0, ok] / n[ok]  # Q = S / n
        return q

    def action_visits(self) -> np.ndarray:
        """Root visit counts ``n(b0, a)``, int64 (n_actions,)."""
        if self._t.meta[tree.N_NODES] == 0:
            return np.zeros(self.n_actions, np.int64)
        return self._t.an_n[0].astype(np.int64)

    def legal_root_actions(self) -> np.ndarray:
        """Indices of the root belief's legal actions, int64 (k,)."""
        if self._t.meta[tree.N_NODES] == 0:
            return np.zeros(0, np.int64)
        return np.flatnonzero(self._t.legal[0])

    def forbid_root_actions(self, forbidden: np.ndarray) -> None:
        """Make actions illegal at the root belief, on top of the model's own legal mask.

        For what the caller knows of the real situation and the model's states cannot hold (e.g. how
        uncertain the real state is). Takes effect for the episodes that follow; values already backed up
        through a forbidden action are no longer reported (:meth:`action_values` skips illegal actions).

        Parameters
        ----------
        forbidden : array_like of bool, shape (n_actions,)
            True for an action that may not be chosen now.
        """
        mask = np.asarray(forbidden, dtype=bool).reshape(self.n_actions)
        if self._t.meta[tree.N_NODES] > 0:
            self._t.legal[0] &= ~mask

    def best_action(self) -> int:
        """Recommended action: ``argmax_a Q(b0, a)`` over tried legal actions (lowest index on ties).

        Falls back to the first legal action when nothing was tried, and -1 without a belief.
        """
        q = self.action_values()
        if np.all(np.isnan(q)):
            legal = self.legal_root_actions()
            return int(legal[0]) if legal.size else -1
        return int(np.nanargmax(q))

    def root_states(self) -> list[Any]:
        """States of the root particles (the current belief sample)."""
        t = self._t
        nr = int(t.meta[tree.N_ROOT])
        ids = t.e_state[t.s_start[t.root_seq[:nr]]]
        return [self._decode(s) for s in ids]

    # ------------------------------------------------------------------------------------------------
    # real steps
    # ------------------------------------------------------------------------------------------------
    def update(self, action: int, observation: Hashable) -> bool:
        """Advance the belief after executing ``action`` and receiving ``observation``.

        Re-roots at ``child(root, action, observation)``, keeps its subtree (and the histories' suffixes
        below it), drops everything else, and tops the root up to ``min_particles`` with a particle
        filter (sample from the previous belief, step with ``action``, keep matching observations),
        then the model's ``generate_particles`` if it has one.

        Returns
        -------
        bool
            Whether an existing subtree was reused.
        """
        step, heur, legal = self._fns
        a = int(action)
        obs = int(observation) if self._adapter is None else self._adapter.obs_id(observation)
        t = self._t
        nr = int(t.meta[tree.N_ROOT])
        prev = t.e_state[t.s_start[t.root_seq[:nr]]].copy()
        child = tree.hash_get(t, 0, a, obs) if t.meta[tree.N_NODES] > 0 else -1
        new_id, _counts = core.subtree_map(t, child)
        core.compact(t, new_id)
        tree.release_unused(t)
        mp = self.min_particles
        self._ensure(entries=mp, seqs=mp, nodes=1)
        need = mp - int(self._t.meta[tree.N_ROOT])
        if need > 0:
            self._k("particle_filter")(self._t, prev, a, obs, need, need * self.pf_tries_per_particle,
                                       self._next_seed(), self.gamma, step, heur, legal, self._data)
        need = mp - int(self._t.meta[tree.N_ROOT])
        gen = getattr(self.model, "generate_particles", None)
        if need > 0 and gen is not None:
            extra = gen(a, observation, need, self._rng)
            if len(extra):
                self._ensure(entries=len(extra), seqs=len(extra), nodes=1)
                ids = np.asarray([self._encode(s) for s in extra], np.int64)
                self._k("add_particles")(self._t, ids, self.gamma, heur, legal, self._data)
        self.belief_lost = int(self._t.meta[tree.N_ROOT]) == 0
        self._steps_taken += 1
        if self._adapter is not None:
            self._compact_states()
        release_free_memory()
        return child >= 0

    def _compact_states(self) -> None:
        """Python path: forget interned states no longer referenced by the tree."""
        t = self._t
        ne = int(t.meta[tree.N_ENTRIES])
        if len(self._adapter.states) <= 2 * max(ne, 1024):
            return
        used = np.unique(t.e_state[:ne])
        remap = self._adapter.compact(used)
        t.e_state[:ne] = remap[t.e_state[:ne]]

    # ------------------------------------------------------------------------------------------------
    # model changes
    # ------------------------------------------------------------------------------------------------
    def _keys(self, states: Iterable[Hashable] | None, predicate: Callable[[Any], bool] | None) -> np.ndarray:
        """Sorted int64 ids of tree states that are in ``states`` or satisfy ``predicate``."""
        t = self._t
        ne = int(t.meta[tree.N_ENTRIES])
        keys: list[int] = []
        if states is not None:
            if self._adapter is None:
                keys.extend(int(s) for s in states)
            else:
                for s in states:
                    sid = self._adapter._state_ids.get(s)
                    if sid is not None:
                        keys.append(sid)
        if predicate is not None:
            uniq = np.unique(t.e_state[:ne])
            keys.extend(int(u) for u in uniq if predicate(self._decode(u)))
        return np.unique(np.asarray(keys, np.int64))

    def apply_changes(
        self,
        states: Iterable[Hashable] | None = None,
        predicate: Callable[[Any], bool] | None = None,
        *,
        heuristic_states: Iterable[Hashable] | None = None,
        heuristic_predicate: Callable[[Any], bool] | None = None,
        deleted_states: Iterable[Hashable] | None = None,
        deleted_predicate: Callable[[Any], bool] | None = None,
        transition_before: bool = True,
        refresh_legal: bool = False,
    ) -> ChangeReport:
        """Repair the tree after the caller changed the model in place.

        The caller first mutates the model (for a compiled model, the arrays in ``jit_data``), then says
        which states the change touches. Only the histories that visit them are repaired; the rest of
        the tree is kept.

        Parameters
        ----------
        states, predicate : optional
            States whose outgoing transition, reward or observation changed (set of states, or a
            ``state -> bool`` test run on the distinct states in the tree). With ``transition_before``,
            the step *into* such a state is re-simulated as well (for example a cell that became an
            obstacle).
        heuristic_states, heuristic_predicate : optional
            States whose heuristic value changed. Only the leaves of histories are re-scored; nothing is
            re-simulated.
        deleted_states, deleted_predicate : optional
            States that are no longer possible. Histories starting in one are removed together with the
            particle. Elsewhere the state is handled like ``states``.
        transition_before : bool
            Also re-simulate the transition that led into an affected state.
        refresh_legal : bool
            Recompute the legal masks of nodes holding affected states (for changes that alter legality).

        Returns
        -------
        ChangeReport
            What was repaired and what it cost.
        """
        t0 = time.perf_counter()
        step, heur, legal = self._fns
        t = self._t
        steps0 = int(t.meta[tree.N_STEPS])
        aff = core.entry_flags(t, self._keys(states, predicate))
        hz = core.entry_flags(t, self._keys(heuristic_states, heuristic_predicate))
        dl = core.entry_flags(t, self._keys(deleted_states, deleted_predicate))
        if refresh_legal:
            self._k("recompute_legal")(t, aff | dl, legal, self._data)
        total = int(np.count_nonzero(t.s_len[: int(t.meta[tree.N_SEQS])]))
        seq, end = 0, int(t.meta[tree.N_SEQS])
        repaired = 0
        seed = self._next_seed()
        while seq < end:
            seq, status, r = self._k("repair")(self._t, aff, hz, dl, transition_before, seq, end,
                                               seed, self.gamma, step, heur, legal, self._data)
            seed = -1
            repaired += r
            if status == core.NEED_GROW:
                longest = int(self._t.s_len[:end].max(initial=1))
                self._ensure(entries=max(longest, 1) * 64, seqs=1, nodes=64)
        self.belief_lost = int(self._t.meta[tree.N_ROOT]) == 0
        return ChangeReport(
            affected_entries=int(aff.sum() + dl.sum()),
            heuristic_entries=int(hz.sum()),
            repaired_histories=repaired,
            total_histories=total,
            model_steps=int(self._t.meta[tree.N_STEPS]) - steps0,
            seconds=time.perf_counter() - t0,
        )

    # ------------------------------------------------------------------------------------------------
    # statistics
    # ------------------------------------------------------------------------------------------------
    def memory_bytes(self) -> int:
        """Bytes in the tree's used rows: the memory it occupies (spare capacity costs address space only,
        and a re-root returns the pages it no longer uses, see :func:`.tree.release_unused`)."""
        return tree.used_bytes(self._t)

    def statistics(self) -> dict[str, float]:
        """Search statistics.

        Returns
        -------
        dict
            ``episodes`` (total), ``last_episodes``, ``last_seconds``, ``episodes_per_s`` (of the last
            :meth:`improve`), ``nodes``, ``entries``, ``sequences``, ``particles`` (root),
            ``model_steps``, ``tree_bytes``, ``peak_rss_bytes`` (process), ``real_steps``, ``compiled``.
        """
        m = self._t.meta
        return {
            "episodes": int(m[tree.N_EPISODES]),
            "last_episodes": self._last_eps,
            "last_seconds": self._last_secs,
            "episodes_per_s": self._last_eps / self._last_secs if self._last_secs > 0 else 0.0,
            "nodes": int(m[tree.N_NODES]),
            "entries": int(m[tree.N_ENTRIES]),
            "sequences": int(m[tree.N_SEQS]),
            "particles": int(m[tree.N_ROOT]),
            "model_steps": int(m[tree.N_STEPS]),
            "tree_bytes": self.memory_bytes(),
            "peak_rss_bytes": peak_rss_bytes(),
            "real_steps": self._steps_taken,
            "compiled": self.compiled,
        }

    @property
    def tree(self) -> tree.Tree:
        """The underlying struct-of-arrays tree (read-only use)."""
        return self._t
