"""The ABT belief tree's storage: a struct of preallocated arrays, their allocation, growth and release, and
the open-addressing child table.

:mod:`.core` runs the search over this storage; the solver (:mod:`.solver`) allocates a tree, grows it when a
resumable loop of the core says so, and releases the unused rows after a re-root. The arrays live on
anonymous mappings of their own so that the kernel backs a page only when it is written.
"""

from __future__ import annotations

import mmap
from typing import NamedTuple

import numba
import numpy as np

# meta[] slots (int64 scalars the jitted code mutates in place)
N_NODES = 0
N_ENTRIES = 1
N_SEQS = 2
N_ROOT = 3
N_STEPS = 4  # generative-model calls made by the core (cost counter)
N_EPISODES = 5
ESTIMATOR = 6  # 0: max backup (TAPIR), 1: Monte-Carlo mean of returns (POMCP-style)
META_SIZE = 8

MAX_BACKUP = 0
MEAN_BACKUP = 1

_HASH_MUL = 6364136223846793005  # odd 63-bit multiplier (Knuth MMIX LCG constant)
_HASH_MUL2 = 1442695040888963407


class Tree(NamedTuple):
    """Struct-of-arrays belief tree (all arrays preallocated; counts in ``meta``).

    Shapes use ``Cn`` nodes, ``A`` actions, ``Ch`` hash slots, ``Ce`` entries, ``Cs`` sequences and
    ``Cr`` root-particle slots.

    Attributes
    ----------
    meta : int64 (8,)
        Counters: nodes, entries, sequences, root particles, model steps, episodes.
    nd_parent, nd_action : int32 (Cn,)
        Parent belief node and the action leading to this node (-1 at the root).
    nd_obs : int64 (Cn,)
        Observation leading to this node.
    nd_v : float64 (Cn,)
        Cached value ``V(b)``.
    nd_nin : int32 (Cn,)
        ``n_in(b)``: histories that entered ``b`` through its parent edge.
    nd_hsum, nd_hn : float64 (Cn,), int32 (Cn,)
        Sum and count of heuristic values of histories ending at ``b``.
    nd_np : int32 (Cn,)
        Number of particles (history entries) at ``b``.
    an_n, an_r : int32/float64 (Cn, A)
        Action-node statistics ``n(b,a)`` and ``S(b,a)`` (``Q = S / n``, see the module docstring).
    legal : bool (Cn, A)
        Legal-action mask of each belief node.
    h_val : int32 (Ch,)
        Open-addressing child table: the child node id, found by hashing its key ``(b*A + a, o)`` and
        compared against the child's own ``nd_parent, nd_action, nd_obs`` (``-1`` is empty), so a slot
        costs 4 bytes.
    e_state : int64 (Ce,)
        History entries: the state (the observation received after the entry's action is the ``nd_obs``
        of the next entry's node, so it is not stored again).
    e_action, e_node : int32 (Ce,)
        Action taken (-1 for a leaf entry) and owning belief node.
    e_reward : float64 (Ce,)
        Immediate reward of the entry's action.
    e_term : bool (Ce,)
        The entry's state is terminal.
    s_start : int64 (Cs,)
        First entry of each history sequence (a sequence's entries are contiguous).
    s_len : int32 (Cs,)
        Number of entries (0 marks a deleted sequence).
    s_leafv : float64 (Cs,)
        Heuristic value recorded at the sequence's leaf.
    s_rpos : int32 (Cs,)
        Position of the sequence in ``root_seq`` (-1 when its start state is terminal).
    root_seq : int32 (Cr,)
        Sequences whose first entry is a non-terminal particle of the root: the root belief, sampled
        uniformly, with O(1) swap-remove through ``s_rpos``.
    """

    meta: np.ndarray
    nd_parent: np.ndarray
    nd_action: np.ndarray
    nd_obs: np.ndarray
    nd_v: np.ndarray
    nd_nin: np.ndarray
    nd_hsum: np.ndarray
    nd_hn: np.ndarray
    nd_np: np.ndarray
    an_n: np.ndarray
    an_r: np.ndarray
    legal: np.ndarray
    h_val: np.ndarray
    e_state: np.ndarray
    e_action: np.ndarray
    e_reward: np.ndarray
    e_node: np.ndarray
    e_term: np.ndarray
    s_start: np.ndarray
    s_len: np.ndarray
    s_leafv: np.ndarray
    s_rpos: np.ndarray
    root_seq: np.ndarray


def _used_rows(t: Tree) -> dict[str, int]:
    """Rows in use of each growable array of ``t`` (``meta`` and the child table excluded)."""
    nn, ne, ns, nr = (int(x) for x in t.meta[:4])
    prefix = {"nd_": nn, "an_": nn, "legal": nn, "e_": ne, "s_": ns, "root_seq": nr}
    return {name: rows for name in t._fields for p, rows in prefix.items() if name.startswith(p)}


def _zeros(shape: int | tuple[int, ...], dtype: type | np.dtype) -> np.ndarray:
    """A zeroed array on a private anonymous mapping of its own.

    The kernel backs a page only once it is written, so spare capacity costs address space, not memory,
    and :func:`release_unused` can hand pages back after a re-root (they read as zeros again). The mapping
    is unmapped when the last array viewing it is freed.
    """
    shape = (shape,) if isinstance(shape, int) else tuple(shape)
    count = int(np.prod(shape))
    buf = mmap.mmap(-1, max(count * np.dtype(dtype).itemsize, 1), flags=mmap.MAP_PRIVATE)
    return np.frombuffer(buf, dtype, count=count).reshape(shape)


def _mapping(a: np.ndarray) -> mmap.mmap | None:
    """The mapping an array from :func:`_zeros` views (None for an ordinary array)."""
    base = a
    while base is not None and not isinstance(base, mmap.mmap):
        base = getattr(base, "base", None)
    return base


def _release_rows(a: np.ndarray, used: int) -> int:
    """Give the whole pages of ``a`` past its first ``used`` rows back to the kernel; returns the bytes."""
    buf = _mapping(a)
    if buf is None:
        return 0
    start = -(-used * a.strides[0] // mmap.PAGESIZE) * mmap.PAGESIZE
    length = (len(buf) - start) // mmap.PAGESIZE * mmap.PAGESIZE
    if length <= 0:
        return 0
    buf.madvise(mmap.MADV_DONTNEED, start, length)
    return length


def release_unused(t: Tree) -> int:
    """Return the pages past the used rows of every array of ``t`` (nodes, entries, sequences, root slots).

    After an in-place re-root (:func:`compact`) the arrays keep their capacity, but the rows beyond the
    counts in ``meta`` are garbage; this makes them cost no memory until they are written again.

    Returns
    -------
    int
        Bytes released.
    """
    return sum(_release_rows(getattr(t, name), rows) for name, rows in _used_rows(t).items())


def used_bytes(t: Tree) -> int:
    """Bytes in the used rows of ``t`` (what it occupies; spare capacity is address space only)."""
    rows = _used_rows(t)
    return sum(rows[name] * a.strides[0] if name in rows else a.nbytes for name, a in zip(t._fields, t, strict=True))


def allocate_tree(n_actions: int, cn: int, ce: int, cs: int, cr: int) -> Tree:
    """Allocate an empty tree.

    Parameters
    ----------
    n_actions : int
        ``A``.
    cn, ce, cs, cr : int
        Capacities for nodes, entries, sequences and root particles; the hash table gets the power of two
        ``>= 2 cn``. Capacity costs memory only once written (:func:`_zeros`).

    Returns
    -------
    Tree
        Zeroed arrays, ``h_val`` filled with -1.
    """
    ch = 1 << max(4, int(2 * cn - 1).bit_length())
    h_val = _zeros(ch, np.int32)
    h_val.fill(-1)
    return Tree(
        meta=np.zeros(META_SIZE, np.int64),
        nd_parent=_zeros(cn, np.int32),
        nd_action=_zeros(cn, np.int32),
        nd_obs=_zeros(cn, np.int64),
        nd_v=_zeros(cn, np.float64),
        nd_nin=_zeros(cn, np.int32),
        nd_hsum=_zeros(cn, np.float64),
        nd_hn=_zeros(cn, np.int32),
        nd_np=_zeros(cn, np.int32),
        an_n=_zeros((cn, n_actions), np.int32),
        an_r=_zeros((cn, n_actions), np.float64),
        legal=_zeros((cn, n_actions), np.bool_),
        h_val=h_val,
        e_state=_zeros(ce, np.int64),
        e_action=_zeros(ce, np.int32),
        e_reward=_zeros(ce, np.float64),
        e_node=_zeros(ce, np.int32),
        e_term=_zeros(ce, np.bool_),
        s_start=_zeros(cs, np.int64),
        s_len=_zeros(cs, np.int32),
        s_leafv=_zeros(cs, np.float64),
        s_rpos=_zeros(cs, np.int32),
        root_seq=_zeros(cr, np.int32),
    )


def grow_tree(t: Tree, n_actions: int, cn: int, ce: int, cs: int, cr: int) -> Tree:
    """Copy ``t`` into arrays with at least the given capacities (hash table rebuilt if it grows).

    Returns
    -------
    Tree
        New tree with identical contents.
    """
    cn = max(cn, t.nd_v.shape[0])
    ce = max(ce, t.e_state.shape[0])
    cs = max(cs, t.s_start.shape[0])
    cr = max(cr, t.root_seq.shape[0])
    new = allocate_tree(n_actions, cn, ce, cs, cr)
    new.meta[:] = t.meta
    for name, rows in _used_rows(t).items():
        getattr(new, name)[:rows] = getattr(t, name)[:rows]
    if new.h_val.shape[0] == t.h_val.shape[0]:
        new.h_val[:] = t.h_val
    else:
        rehash(new)
    return new


# --------------------------------------------------------------------------------------------------
# child table
# --------------------------------------------------------------------------------------------------


@numba.njit(cache=True, inline="always")
def _slot(key: int, obs: int, mask: int) -> int:
    """Hash ``(key, obs)`` to a start slot: multiply-xorshift mix, masked to the table size."""
    x = key * _HASH_MUL + obs * _HASH_MUL2
    x = x ^ (x >> 29)
    return x & mask


@numba.njit(cache=True)
def hash_get(t: Tree, b: int, a: int, obs: int) -> int:
    """Child node of belief ``b`` under action ``a`` and observation ``obs``, or -1 (linear probing)."""
    mask = t.h_val.shape[0] - 1
    i = _slot(b * t.an_n.shape[1] + a, obs, mask)
    while True:
        n = t.h_val[i]
        if n == -1:
            return -1
        if t.nd_parent[n] == b and t.nd_action[n] == a and t.nd_obs[n] == obs:
            return n
        i = (i + 1) & mask


@numba.njit(cache=True)
def hash_put(t: Tree, n: int) -> None:
    """Insert node ``n`` under its key ``(nd_parent*A + nd_action, nd_obs)``; load factor stays <= 1/2."""
    mask = t.h_val.shape[0] - 1
    i = _slot(t.nd_parent[n] * t.an_n.shape[1] + t.nd_action[n], t.nd_obs[n], mask)
    while t.h_val[i] != -1:
        i = (i + 1) & mask
    t.h_val[i] = n


@numba.njit(cache=True)
def rehash(t: Tree) -> None:
    """Rebuild the child table from the node arrays (every non-root node has one entry)."""
    t.h_val[:] = -1
    for n in range(1, t.meta[N_NODES]):
        hash_put(t, n)
