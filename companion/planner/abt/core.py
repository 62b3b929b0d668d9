"""Compiled ABT core: one numba implementation shared by every model.

The whole search (episodes, backups, re-rooting, the particle filter, change repair) lives here, written
once as ``numba.njit`` functions. The model enters as three numba dispatchers passed as arguments
(``step``, ``heuristic``, ``legal``) plus an opaque ``data`` value handed back to them, so numba
specialises the core per model type:

* a compiled model passes its own ``jit_step``/``jit_heuristic``/``jit_legal`` and ``jit_data``;
* a plain-Python model passes the generic bridge dispatchers of :mod:`.bridge`, which call back into the
  interpreter through ``numba.objmode`` (``data`` is then the bridge id).

There is therefore no second, pure-Python copy of the algorithm: the "Python path" is this same core with a
slow model.

Model functions (all receive ``data`` first)::

    step(data, s: int64, a: int64) -> (s_next: int64, obs: int64, reward: float64, terminal: bool)
    heuristic(data, s: int64) -> float64
    legal(data, s: int64, out: bool[A]) -> None     # writes the legal-action mask of state s

The model functions enter as first-class function values (``numba.types.FunctionType``): the solver
compiles each entry point for an explicit signature built from the *type* of ``data``
(:func:`model_signature`), not for the dispatcher objects. The compiled code is therefore the same for
every model with the same ``data`` type, and every function here is cached on disk (``cache=True``;
numba writes next to the sources, or under ``NUMBA_CACHE_DIR`` when set, which a read-only install
needs). The first run on a machine compiles (LLVM, tens of seconds and 60-100 MB of transient memory);
later processes load the object code. A call through a function pointer is not inlined, which costs a few
nanoseconds per model call.

Randomness uses numba's internal generator (``np.random.*`` inside jitted code). Every public entry point
takes a ``seed`` and calls ``np.random.seed(seed)`` first, so a run is a pure function of its inputs; the
resumable loops take ``seed = -1`` to go on with the generator where the interrupted call left it, so growing
the arrays mid-budget does not change the result.

Value estimates
---------------
Two estimators share the arrays (``meta[ESTIMATOR]``).

*Mean* (default; the visit-weighted ``mean`` estimator of TAPIR applied recursively, as in POMCP): the
return of history entry ``i`` is ``G_i = r_i + gamma G_{i+1}`` with ``G_k = h(s_k)`` at the leaf (0 if
terminal), and::

    R(b,a) = sum of G_i over the entries i at (b,a),    Q(b,a) = R(b,a) / n(b,a)

*Max*: for a belief node ``b`` and action ``a`` with visit count ``n(b,a)``, summed immediate rewards
``R(b,a)`` and children ``b' = child(b, a, o)`` entered by ``n_in(b')`` histories::

    C(b,a) = sum_o n_in(b') V(b')
    S(b,a) = R(b,a) + gamma C(b,a)                      (one array, ``an_r``, kept incrementally)
    Q(b,a) = S(b,a) / n(b,a)
    V(b)   = max_{a legal, n(b,a)>0} Q(b,a)              if any action was tried at b
           = H(b) / n_H(b)                              otherwise (mean heuristic of the histories ending at b)

For the mean estimator ``S(b,a) = R(b,a)``, the sum of returns, so ``Q = S / n`` serves both.

Selection (UCB1, untried legal actions first, chosen uniformly among them)::

    a* = argmax_a  Q(b,a) + c sqrt(ln N(b) / n(b,a)),   N(b) = sum_a n(b,a)

Backup of one history ``e_0 .. e_k`` (leaf ``e_k``) with sign ``+1`` (add) or ``-1`` (remove). Counts change
only for entries ``i >= j``: ``j = 0`` for a new episode, the first re-simulated entry for a repair::

    leaf (if k >= j):      H(b_k) += sign h_k ;  n_H(b_k) += sign
    edges (i >= j):        n(b_i,a_i) += sign ;  n_in(b_{i+1}) += sign
    mean, every i < k:     R(b_i,a_i) += sign G_i        (G_i of entries above j changes with the suffix)
    max,  edges (i >= j):  S(b_i,a_i) += sign r_i
    max,  every i < k:     S(b_i,a_i) += gamma (n_in'(b_{i+1}) V'(b_{i+1}) - n_in(b_{i+1}) V(b_{i+1})),
                           V(b_i) recomputed from its action row

Removing the old suffix and adding the new one therefore backs up exactly the difference. ``C`` stays
exact because a node's statistics only change through histories that pass through all of its ancestors.
"""

from __future__ import annotations

from functools import cache
from typing import Any

import numba
import numpy as np
from numba import types

from .tree import (
    ESTIMATOR,
    MEAN_BACKUP,
    N_ENTRIES,
    N_EPISODES,
    N_NODES,
    N_ROOT,
    N_SEQS,
    N_STEPS,
    Tree,
    allocate_tree,
    hash_get,
    hash_put,
    rehash,
)

# status codes returned by the resumable loops
OK = 0
NEED_GROW = 1
NO_PARTICLES = 2

# --------------------------------------------------------------------------------------------------
# values and selection
# --------------------------------------------------------------------------------------------------


@numba.njit(cache=True)
def node_value(t: Tree, b: int, gamma: float) -> float:
    """``V(b) = max_a Q(b,a)`` over tried legal actions, else the mean leaf heuristic (see module doc)."""
    best = -np.inf
    for a in range(t.an_n.shape[1]):
        n = t.an_n[b, a]
        if n > 0 and t.legal[b, a]:
            q = t.an_r[b, a] / n
            if q > best:
                best = q
    if best > -np.inf:
        return best
    if t.nd_hn[b] > 0:
        return t.nd_hsum[b] / t.nd_hn[b]
    return 0.0


@numba.njit(cache=True)
def select_action(t: Tree, b: int, gamma: float, c: float) -> int:
    """Untried legal action (uniformly) if any, else UCB1 ``argmax Q + c sqrt(ln N / n)``; -1 if none legal."""
    n_actions = t.an_n.shape[1]
    untried = 0
    total = 0
    for a in range(n_actions):
        if t.legal[b, a]:
            if t.an_n[b, a] == 0:
                untried += 1
            else:
                total += t.an_n[b, a]
    if untried > 0:
        k = np.random.randint(untried)
        for a in range(n_actions):
            if t.legal[b, a] and t.an_n[b, a] == 0:
                if k == 0:
                    return a
                k -= 1
    if total == 0:
        return -1
    log_n = np.log(total)
    best = -np.inf
    best_a = -1
    for a in range(n_actions):
        if t.legal[b, a]:
            n = t.an_n[b, a]
            u = t.an_r[b, a] / n + c * np.sqrt(log_n / n)
            if u > best:
                best = u
                best_a = a
    return best_a


# --------------------------------------------------------------------------------------------------
# backup
# --------------------------------------------------------------------------------------------------


@numba.njit(cache=True)
def backup(t: Tree, seq: int, j: int, sign: int, gamma: float) -> None:
    """Add (``sign=+1``) or remove (``sign=-1``) the contribution of entries ``>= j`` of ``seq``.

    Implements the backup equations of the module docstring, walking from the leaf to the root and
    propagating value changes of each child into its parent's ``C(b,a)``.
    """
    st = t.s_start[seq]
    k = t.s_len[seq] - 1
    b = t.e_node[st + k]
    old_v = t.nd_v[b]
    old_n = t.nd_nin[b]
    if k >= j:
        t.nd_hsum[b] += sign * t.s_leafv[seq]
        t.nd_hn[b] += sign
    if k >= j + 1:
        t.nd_nin[b] += sign
    if t.meta[ESTIMATOR] == MEAN_BACKUP:
        # S(b,a) holds the sum of discounted returns G_i = r_i + gamma G_{i+1} (G_k = h), so Q = S / n is
        # the Monte-Carlo mean; entries above j see their return change through G.
        g = t.s_leafv[seq]
        for i in range(k - 1, -1, -1):
            g = t.e_reward[st + i] + gamma * g
            bi = t.e_node[st + i]
            a = t.e_action[st + i]
            if i >= j:
                t.an_n[bi, a] += sign
            if i >= j + 1:
                t.nd_nin[bi] += sign
            t.an_r[bi, a] += sign * g
        return
    t.nd_v[b] = node_value(t, b, gamma)
    child = b
    for i in range(k - 1, -1, -1):
        dc = t.nd_nin[child] * t.nd_v[child] - old_n * old_v
        b = t.e_node[st + i]
        a = t.e_action[st + i]
        if i >= j:
            t.an_n[b, a] += sign
            t.an_r[b, a] += sign * t.e_reward[st + i]
        t.an_r[b, a] += gamma * dc  # S = R + gamma C
        old_v = t.nd_v[b]
        old_n = t.nd_nin[b]
        if i >= j + 1:
            t.nd_nin[b] += sign
        t.nd_v[b] = node_value(t, b, gamma)
        child = b


# --------------------------------------------------------------------------------------------------
# tree growth helpers
# --------------------------------------------------------------------------------------------------


@numba.njit(cache=True)
def _new_node(t, parent, a, obs, state, term, legal, data) -> int:
    """Append a belief node under ``(parent, a, obs)``; its legal mask comes from ``state``."""
    n = t.meta[N_NODES]
    t.meta[N_NODES] = n + 1
    n_actions = t.an_n.shape[1]
    t.nd_parent[n] = parent
    t.nd_action[n] = a
    t.nd_obs[n] = obs
    t.nd_v[n] = 0.0
    t.nd_nin[n] = 0
    t.nd_hsum[n] = 0.0
    t.nd_hn[n] = 0
    t.nd_np[n] = 0
    for i in range(n_actions):
        t.an_n[n, i] = 0
        t.an_r[n, i] = 0.0
        t.legal[n, i] = False
    if not term:
        legal(data, state, t.legal[n])
    if parent >= 0:
        hash_put(t, n)
    return n


@numba.njit(cache=True)
def _has_room(t: Tree, entries: int, nodes: int) -> bool:
    """Whether ``entries`` more entries, ``nodes`` more nodes, one sequence and one root slot fit."""
    m = t.meta
    return (
        m[N_ENTRIES] + entries <= t.e_state.shape[0]
        and m[N_NODES] + nodes <= t.nd_v.shape[0]
        and 2 * (m[N_NODES] + nodes) <= t.h_val.shape[0]
        and m[N_SEQS] + 1 <= t.s_start.shape[0]
        and m[N_ROOT] + 1 <= t.root_seq.shape[0]
    )


@numba.njit(cache=True)
def _push_root(t: Tree, seq: int) -> None:
    r = t.meta[N_ROOT]
    t.root_seq[r] = seq
    t.s_rpos[seq] = r
    t.meta[N_ROOT] = r + 1


@numba.njit(cache=True)
def _remove_root(t: Tree, seq: int) -> None:
    """O(1) swap-remove of ``seq`` from the root particle array."""
    pos = t.s_rpos[seq]
    if pos < 0:
        return
    last = t.meta[N_ROOT] - 1
    moved = t.root_seq[last]
    t.root_seq[pos] = moved
    t.s_rpos[moved] = pos
    t.s_rpos[seq] = -1
    t.meta[N_ROOT] = last


@numba.njit(cache=True)
def add_particle(t, state, term, gamma, heuristic, legal, data) -> int:
    """Add ``state`` as a root particle: a one-entry history whose leaf value is ``heuristic(state)``.

    Creates the root node on an empty tree. Returns the new sequence id.
    """
    if t.meta[N_NODES] == 0:
        _new_node(t, -1, -1, 0, state, term, legal, data)
    e = t.meta[N_ENTRIES]
    t.meta[N_ENTRIES] = e + 1
    t.e_state[e] = state
    t.e_action[e] = -1
    t.e_reward[e] = 0.0
    t.e_node[e] = 0
    t.e_term[e] = term
    t.nd_np[0] += 1
    seq = t.meta[N_SEQS]
    t.meta[N_SEQS] = seq + 1
    t.s_start[seq] = e
    t.s_len[seq] = 1
    t.s_leafv[seq] = 0.0 if term else heuristic(data, state)
    t.s_rpos[seq] = -1
    if not term:
        _push_root(t, seq)
    backup(t, seq, 0, 1, gamma)
    return seq


# --------------------------------------------------------------------------------------------------
# episodes
# --------------------------------------------------------------------------------------------------


@numba.njit(cache=True)
def run_episodes(t, n_episodes, seed, gamma, c, max_depth, step, heuristic, legal, data):
    """Run up to ``n_episodes`` ABT episodes from the root.

    Each episode samples a root particle, descends by :func:`select_action`, steps the model, stops at
    the first new belief node (or a terminal state, or ``max_depth``), scores the leaf with the
    heuristic and backs up (:func:`backup` with ``j=0, sign=+1``).

    Returns
    -------
    done : int
        Episodes completed.
    status : int
        ``OK``, ``NEED_GROW`` (grow the arrays and call again) or ``NO_PARTICLES``.
    """
    if seed >= 0:
        np.random.seed(seed)
    done = 0
    while done < n_episodes:
        n_root = t.meta[N_ROOT]
        if n_root == 0:
            return done, NO_PARTICLES
        if not _has_room(t, max_depth + 1, 1):
            return done, NEED_GROW
        src = t.root_seq[np.random.randint(n_root)]
        s = t.e_state[t.s_start[src]]
        seq = t.meta[N_SEQS]
        e0 = t.meta[N_ENTRIES]
        e = e0
        b = 0
        term = False
        created = False
        depth = 0
        while True:
            t.e_state[e] = s
            t.e_node[e] = b
            t.e_term[e] = term
            t.e_action[e] = -1
            t.nd_np[b] += 1
            if created or term or depth >= max_depth:
                break
            a = select_action(t, b, gamma, c)
            if a < 0:
                break
            s2, o, r, term = step(data, s, a)
            t.meta[N_STEPS] += 1
            t.e_action[e] = a
            t.e_reward[e] = r
            child = hash_get(t, b, a, o)
            if child < 0:
                child = _new_node(t, b, a, o, s2, term, legal, data)
                created = True
            b = child
            s = s2
            e += 1
            depth += 1
        t.meta[N_ENTRIES] = e + 1
        t.meta[N_SEQS] = seq + 1
        t.s_start[seq] = e0
        t.s_len[seq] = e + 1 - e0
        t.s_leafv[seq] = 0.0 if term else heuristic(data, s)
        t.s_rpos[seq] = -1
        _push_root(t, seq)
        backup(t, seq, 0, 1, gamma)
        t.meta[N_EPISODES] += 1
        done += 1
    return done, OK


# --------------------------------------------------------------------------------------------------
# re-rooting and pruning
# --------------------------------------------------------------------------------------------------


@numba.njit(cache=True)
def subtree_map(t: Tree, r: int):
    """Map the subtree of ``r`` to new ids (``r -> 0``), keeping creation order.

    A child is always created after its parent, so one forward pass suffices.

    Returns
    -------
    new_id : int32 (n_nodes,)
        New id of each kept node, -1 for pruned nodes.
    counts : int64 (3,)
        Kept nodes, entries and sequences.
    """
    nn = t.meta[N_NODES]
    new_id = np.full(nn, -1, np.int32)
    counts = np.zeros(3, np.int64)
    if r < 0:
        return new_id, counts
    new_id[r] = 0
    k = 1
    for n in range(r + 1, nn):
        p = t.nd_parent[n]
        if p >= r and new_id[p] >= 0:
            new_id[n] = k
            k += 1
    counts[0] = k
    for seq in range(t.meta[N_SEQS]):
        st = t.s_start[seq]
        ln = t.s_len[seq]
        kept = 0
        for i in range(ln - 1, -1, -1):
            if new_id[t.e_node[st + i]] < 0:
                break
            kept += 1
        if kept > 0:
            counts[1] += kept
            counts[2] += 1
    return new_id, counts


@numba.njit(cache=True)
def compact(t: Tree, new_id: np.ndarray) -> None:
    """Re-root ``t`` in place on the kept subtree (``new_id >= 0``, the new root at 0).

    Histories passing through the new root keep their suffix below it; everything else is dropped, so the
    memory after a real step is proportional to the reachable subtree only. Working in place (no second
    tree) is safe because every row moves towards the front, never past one still to be read:

    * nodes: ``new_id[n] <= n``, visited in increasing ``n``;
    * sequences, visited in id order: the ``kept``-th kept one goes to row ``kept <= seq``, and its entries
      to ``ne``, the kept length of the sequences before it. Sequence ``seq`` was created at entry
      position ``p >=`` the summed creation lengths of the sequences before it, and a repair only rewrites
      a sequence at the end of the entries (beyond every earlier position) and never longer than it was,
      so ``ne <= p <=`` the sequence's current start.

    Counters (model steps, episodes) and the estimator are kept.
    """
    n_actions = t.an_n.shape[1]
    k = 0
    for n in range(t.meta[N_NODES]):
        m = new_id[n]
        if m < 0:
            continue
        if m == 0:
            t.nd_parent[0] = -1
            t.nd_action[0] = -1
            t.nd_obs[0] = 0
        else:
            t.nd_parent[m] = new_id[t.nd_parent[n]]
            t.nd_action[m] = t.nd_action[n]
            t.nd_obs[m] = t.nd_obs[n]
        t.nd_v[m] = t.nd_v[n]
        t.nd_nin[m] = t.nd_nin[n]
        t.nd_hsum[m] = t.nd_hsum[n]
        t.nd_hn[m] = t.nd_hn[n]
        t.nd_np[m] = 0
        for a in range(n_actions):
            t.an_n[m, a] = t.an_n[n, a]
            t.an_r[m, a] = t.an_r[n, a]
            t.legal[m, a] = t.legal[n, a]
        k += 1
    t.meta[N_NODES] = k
    rehash(t)
    t.meta[N_ROOT] = 0
    ne = 0
    kept = 0
    for seq in range(t.meta[N_SEQS]):
        st = t.s_start[seq]
        ln = t.s_len[seq]
        first = ln
        for i in range(ln - 1, -1, -1):
            if new_id[t.e_node[st + i]] < 0:
                break
            first = i
        if first == ln:
            continue
        t.s_start[kept] = ne
        t.s_len[kept] = ln - first
        t.s_leafv[kept] = t.s_leafv[seq]
        t.s_rpos[kept] = -1
        for e in range(st + first, st + ln):
            nb = new_id[t.e_node[e]]
            t.e_state[ne] = t.e_state[e]
            t.e_action[ne] = t.e_action[e]
            t.e_reward[ne] = t.e_reward[e]
            t.e_node[ne] = nb
            t.e_term[ne] = t.e_term[e]
            t.nd_np[nb] += 1
            ne += 1
        if not t.e_term[t.s_start[kept]]:
            _push_root(t, kept)
        kept += 1
    t.meta[N_ENTRIES] = ne
    t.meta[N_SEQS] = kept


@numba.njit(cache=True)
def particle_filter(t, src_states, action, obs, need, max_tries, seed, gamma, step, heuristic, legal, data):
    """Top up the root with particles consistent with the real ``(action, obs)``.

    Samples a state uniformly from ``src_states`` (the previous belief), steps it with ``action`` and
    keeps the successor when the simulated observation equals ``obs`` (rejection sampling). The caller
    guarantees capacity for ``need`` particles.

    Parameters
    ----------
    src_states : int64 (M,)
        Particles of the belief before the real step.

    Returns
    -------
    int
        Number of particles added.
    """
    np.random.seed(seed)
    added = 0
    m = src_states.shape[0]
    if m == 0:
        return 0
    for _ in range(max_tries):
        if added >= need:
            break
        s = src_states[np.random.randint(m)]
        s2, o, _r, term = step(data, s, action)
        t.meta[N_STEPS] += 1
        if o == obs and not term:
            add_particle(t, s2, False, gamma, heuristic, legal, data)
            added += 1
    return added


@numba.njit(cache=True)
def add_particles(t, states, gamma, heuristic, legal, data) -> None:
    """Add each of ``states`` (int64 (M,)) as a non-terminal root particle."""
    for i in range(states.shape[0]):
        add_particle(t, states[i], False, gamma, heuristic, legal, data)


# --------------------------------------------------------------------------------------------------
# model changes
# --------------------------------------------------------------------------------------------------


@numba.njit(cache=True)
def repair(t, affected, heur_changed, deleted, before, seq_begin, seq_end, seed, gamma, step, heuristic,
           legal, data):
    """Repair the histories touched by a model change (resumable over ``[seq_begin, seq_end)``).

    For each live sequence:

    * first entry ``deleted``: remove its whole contribution (``backup(seq, 0, -1)``) and the particle;
    * else let ``f`` be its first ``affected`` entry and ``j = f - 1`` if ``before`` (the transition *into*
      the affected state may have changed) else ``f``. Remove the contribution of entries ``>= j``,
      re-simulate from entry ``j`` with the same actions (stopping at a new node, a terminal state, an
      action now illegal, or the old length), re-score the leaf and add the new contribution;
    * else if only its leaf's heuristic changed, re-score the leaf (``j = k``).

    The repaired sequence is rewritten at the end of the entry arrays (its old entries become garbage
    reclaimed by the next re-root), so its id and root-particle slot are unchanged.

    Parameters
    ----------
    affected, heur_changed, deleted : bool (n_entries,)
        Per-entry flags for the entries that existed when the change was applied.

    Returns
    -------
    next_seq : int
        First sequence not processed (``seq_end`` when done).
    status : int
        ``OK`` or ``NEED_GROW``.
    repaired : int
        Sequences re-simulated or re-scored in this call.
    """
    if seed >= 0:
        np.random.seed(seed)
    repaired = 0
    for seq in range(seq_begin, seq_end):
        ln = t.s_len[seq]
        if ln == 0:
            continue
        st = t.s_start[seq]
        k = ln - 1
        if deleted[st]:
            backup(t, seq, 0, -1, gamma)
            for i in range(ln):
                t.nd_np[t.e_node[st + i]] -= 1
            _remove_root(t, seq)
            t.s_len[seq] = 0
            repaired += 1
            continue
        f = -1
        for i in range(ln):
            if affected[st + i] or (i > 0 and deleted[st + i]):
                f = i
                break
        if f < 0:
            if heur_changed[st + k] and not t.e_term[st + k]:
                backup(t, seq, k, -1, gamma)
                t.s_leafv[seq] = heuristic(data, t.e_state[st + k])
                backup(t, seq, k, 1, gamma)
                repaired += 1
            continue
        j = f - 1 if (before and f > 0) else f
        if j >= k:
            if not t.e_term[st + k]:
                backup(t, seq, k, -1, gamma)
                t.s_leafv[seq] = heuristic(data, t.e_state[st + k])
                backup(t, seq, k, 1, gamma)
                repaired += 1
            continue
        if not _has_room(t, ln, 1):
            return seq, NEED_GROW, repaired
        backup(t, seq, j, -1, gamma)
        for i in range(j + 1, ln):
            t.nd_np[t.e_node[st + i]] -= 1
        ne = t.meta[N_ENTRIES]
        for i in range(j + 1):
            t.e_state[ne + i] = t.e_state[st + i]
            t.e_action[ne + i] = t.e_action[st + i]
            t.e_reward[ne + i] = t.e_reward[st + i]
            t.e_node[ne + i] = t.e_node[st + i]
            t.e_term[ne + i] = t.e_term[st + i]
        i = j
        s = t.e_state[st + j]
        b = t.e_node[st + j]
        term = False
        while True:
            a = t.e_action[st + i]
            if i >= k or a < 0 or not t.legal[b, a]:
                t.e_action[ne + i] = -1
                break
            s2, o, r, term = step(data, s, a)
            t.meta[N_STEPS] += 1
            t.e_action[ne + i] = a
            t.e_reward[ne + i] = r
            child = hash_get(t, b, a, o)
            created = False
            if child < 0:
                child = _new_node(t, b, a, o, s2, term, legal, data)
                created = True
            i += 1
            t.e_state[ne + i] = s2
            t.e_node[ne + i] = child
            t.e_term[ne + i] = term
            t.e_action[ne + i] = -1
            t.nd_np[child] += 1
            s = s2
            b = child
            if created or term:
                break
        t.meta[N_ENTRIES] = ne + i + 1
        t.s_start[seq] = ne
        t.s_len[seq] = i + 1
        t.s_leafv[seq] = 0.0 if term else heuristic(data, s)
        backup(t, seq, j, 1, gamma)
        repaired += 1
    return seq_end, OK, repaired


@numba.njit(cache=True)
def entry_flags(t: Tree, keys: np.ndarray) -> np.ndarray:
    """Per-entry flag: the entry's state is in the sorted key array ``keys`` (int64 (K,)).

    Returns
    -------
    bool (n_entries,)
    """
    ne = t.meta[N_ENTRIES]
    out = np.zeros(ne, np.bool_)
    if keys.shape[0] == 0:
        return out
    idx = np.searchsorted(keys, t.e_state[:ne])
    for e in range(ne):
        i = idx[e]
        if i < keys.shape[0] and keys[i] == t.e_state[e]:
            out[e] = True
    return out


@numba.njit(cache=True)
def recompute_legal(t: Tree, changed: np.ndarray, legal, data) -> None:
    """Refresh the legal mask of every node holding an entry flagged in ``changed`` (bool (n_entries,))."""
    for e in range(changed.shape[0]):
        if changed[e] and not t.e_term[e]:
            legal(data, t.e_state[e], t.legal[t.e_node[e]])


# --------------------------------------------------------------------------------------------------
# entry points compiled for a model's data type
# --------------------------------------------------------------------------------------------------


def data_type(data: Any) -> types.Type:
    """The numba type of a model's ``data`` (the key of :func:`entry`)."""
    return numba.typeof(data)


@cache
def entry(name: str, dt: types.Type) -> Any:
    """Entry point of the model-taking core function ``name`` compiled for data type ``dt``.

    The model functions are typed by signature (``numba.types.FunctionType``), not by dispatcher::

        step(data, int64, int64) -> (int64, int64, float64, bool)
        heuristic(data, int64) -> float64
        legal(data, int64, bool[::1]) -> None

    so the compiled code is cached on disk and one compilation serves every model whose ``data`` has
    the type ``dt``. The entry point is called like the function itself, with the model's dispatchers.
    Compiled (or loaded from the cache) on first use.
    """
    i64, f64, b1 = types.int64, types.float64, types.boolean
    mask = types.Array(b1, 1, "C")
    ids = types.Array(i64, 1, "C")
    step = types.FunctionType(types.Tuple((i64, i64, f64, b1))(dt, i64, i64))
    heur = types.FunctionType(f64(dt, i64))
    legal = types.FunctionType(types.none(dt, i64, mask))
    tt = numba.typeof(allocate_tree(1, 1, 1, 1, 1))
    sigs = {
        "run_episodes": (tt, i64, i64, f64, f64, i64, step, heur, legal, dt),
        "particle_filter": (tt, ids, i64, i64, i64, i64, i64, f64, step, heur, legal, dt),
        "add_particles": (tt, ids, f64, heur, legal, dt),
        "repair": (tt, mask, mask, mask, b1, i64, i64, i64, f64, step, heur, legal, dt),
        "recompute_legal": (tt, mask, legal, dt),
    }
    return globals()[name].compile(sigs[name])
