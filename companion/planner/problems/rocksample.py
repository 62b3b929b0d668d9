"""RockSample(n, k) with TAPIR's semantics, as a compiled and a plain-Python model.

Problem (Smith & Simmons 2004; TAPIR's ``problems/rocksample``)
----------------------------------------------------------------
A rover on an ``H x W`` grid knows its position and the positions of ``k`` rocks, but not which rocks are
good.

* Actions: ``NORTH, SOUTH, EAST, WEST, SAMPLE, CHECK_0 .. CHECK_{k-1}``.
* Moves are deterministic. Moving EAST from the last column exits: reward ``+10``, terminal. A move off the
  map is illegal: the rover stays and gets ``-100``.
* SAMPLE on an unsampled rock gives ``+10`` if it is good and ``-10`` if bad, and the rock becomes bad.
  SAMPLE anywhere else (no rock, or a rock already sampled) is illegal: ``-100``.
* CHECK_i returns GOOD/BAD. The sensor is correct with probability
  ``eta(d) = (1 + 2^(-d / d0)) / 2``, where ``d`` is the Euclidean distance to rock ``i`` and
  ``d0 = 20`` (TAPIR's ``halfEfficiencyDistance``).
* Discount ``0.95``. Initial belief: the start cell, each rock good with probability 1/2.
* Legal actions (TAPIR's ``legal`` history heuristic): moves that stay on the map (EAST is always legal),
  SAMPLE only on an unsampled rock, CHECK_i only for unsampled rocks. The solver searches only legal
  actions; the -100 penalties remain in the dynamics.

Heuristic: the exact value of the fully observed MDP from a state. It is solved once by value iteration
over (cell, mask of good unsampled rocks), ``49 x 256`` entries for RockSample(7, 8)::

    V(p, m) = max( 10                                  if p is in the last column (exit east),
                   pen(p') + gamma V(p', m)            for each on-map neighbour p',
                   10 + gamma V(p, m - {i})            if rock i is at p and i is in m )

Map. ``MAP_7_8`` uses TAPIR's map-file format (``rows cols``, then one line per row: ``S`` start,
``o`` rock, ``.`` free, ``G`` goal column). TAPIR's own ``map-7-8.txt`` was not available to check. The
layout used is the 7x8 map with 8 rocks distributed with POMDPy (a Python port of TAPIR), in TAPIR's
format: the rock positions of Smith & Simmons' ``Init_7_8`` reflected top-to-bottom (``row = 6 - y``).
That is the same geometry, so returns compare with both TAPIR and the published figures. Rock ``i`` is
the ``i``-th ``o`` in row-major reading order. Pass another map string to ``RockSample`` for another
layout.

State encoding (int64): ``cell | good_mask << 6 | sampled_mask << 14`` with ``cell = row * W + col``.
``TERMINAL = 1 << 30`` is the absorbing state after exiting. Observations are ``NONE = 0``, ``GOOD = 1``,
``BAD = 2``.

Model changes: :meth:`RockSample.set_cell_penalty` adds a reward for entering cells (a hazard), re-solves
the heuristic in place and returns the predicates :meth:`ABTSolver.apply_changes` needs.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numba
import numpy as np

NORTH, SOUTH, EAST, WEST, SAMPLE, CHECK = 0, 1, 2, 3, 4, 5
NONE, GOOD, BAD = 0, 1, 2
TERMINAL = 1 << 30
CELL_BITS = 6
ROCK_BITS = 8

MAP_7_8 = """7 8
.o.....G
.....o.G
..oo...G
S.....oG
.......G
o..o...G
..o....G
"""

# indices into the int parameter vector / float parameter vector of jit_data
_I_H, _I_W, _I_K, _I_START = 0, 1, 2, 3
_F_GAMMA, _F_EXIT, _F_GOOD, _F_BAD, _F_ILLEGAL = 0, 1, 2, 3, 4

_DR = np.array([-1, 1, 0, 0], np.int64)  # NORTH, SOUTH, EAST, WEST
_DC = np.array([0, 0, 1, -1], np.int64)


def parse_map(text: str) -> tuple[int, int, tuple[int, int], list[tuple[int, int]]]:
    """Parse a TAPIR-format map.

    Returns
    -------
    rows, cols : int
        Size of the grid without the goal column.
    start : (int, int)
        Start cell ``(row, col)``.
    rocks : list of (int, int)
        Rock cells in reading order.
    """
    lines = [ln for ln in text.strip().splitlines() if ln.strip()]
    rows = int(lines[0].split()[0])
    grid = lines[1 : 1 + rows]
    cols = max(len(ln.rstrip("G")) for ln in grid)
    start = (-1, -1)
    rocks: list[tuple[int, int]] = []
    for r, ln in enumerate(grid):
        for c, ch in enumerate(ln):
            if ch == "S":
                start = (r, c)
            elif ch == "o":
                rocks.append((r, c))
    if start[0] < 0:
        raise ValueError("map has no start cell 'S'")
    return rows, cols, start, rocks


# ------------------------------------------------------------------------------------------------------
# compiled model functions
# ------------------------------------------------------------------------------------------------------


@numba.njit(cache=True)
def jit_step(data, s, a):
    """RockSample generative step: ``(s, a) -> (s', o, r, terminal)`` (see module docstring)."""
    ints, rock_at, eff, _vtab, fl, pen = data
    if s == TERMINAL:
        return np.int64(TERMINAL), np.int64(NONE), 0.0, True
    h = ints[_I_H]
    w = ints[_I_W]
    cell = s & 63
    good = (s >> CELL_BITS) & 255
    sampled = (s >> (CELL_BITS + ROCK_BITS)) & 255
    row = cell // w
    col = cell - row * w
    if a < SAMPLE:
        if a == EAST and col == w - 1:
            return np.int64(TERMINAL), np.int64(NONE), fl[_F_EXIT], True
        nr = row + _DR[a]
        nc = col + _DC[a]
        if nr < 0 or nr >= h or nc < 0 or nc >= w:
            return np.int64(s), np.int64(NONE), -fl[_F_ILLEGAL], False
        nc2 = nr * w + nc
        return np.int64((s & ~63) | nc2), np.int64(NONE), pen[nc2], False
    if a == SAMPLE:
        i = rock_at[cell]
        if i < 0 or (sampled >> i) & 1:
            return np.int64(s), np.int64(NONE), -fl[_F_ILLEGAL], False
        r = fl[_F_GOOD] if (good >> i) & 1 else -fl[_F_BAD]
        good &= ~(1 << i)
        sampled |= 1 << i
        s2 = cell | (good << CELL_BITS) | (sampled << (CELL_BITS + ROCK_BITS))
        return np.int64(s2), np.int64(NONE), r, False
    i = a - CHECK
    is_good = (good >> i) & 1
    correct = np.random.random() < eff[cell, i]
    o = GOOD if (is_good == 1) == correct else BAD
    return np.int64(s), np.int64(o), 0.0, False


@numba.njit(cache=True)
def jit_heuristic(data, s):
    """Exact MDP value ``V(cell, good & ~sampled)`` (0 for the terminal state)."""
    vtab = data[3]
    if s == TERMINAL:
        return 0.0
    good = (s >> CELL_BITS) & 255
    sampled = (s >> (CELL_BITS + ROCK_BITS)) & 255
    return vtab[s & 63, good & ~sampled]


@numba.njit(cache=True)
def jit_legal(data, s, out):
    """Legal-action mask of ``s`` (bool (5 + k,)): on-map moves, EAST, SAMPLE/CHECK of unsampled rocks."""
    ints = data[0]
    rock_at = data[1]
    out[:] = False
    if s == TERMINAL:
        return
    h = ints[_I_H]
    w = ints[_I_W]
    k = ints[_I_K]
    cell = s & 63
    sampled = (s >> (CELL_BITS + ROCK_BITS)) & 255
    row = cell // w
    col = cell - row * w
    out[NORTH] = row > 0
    out[SOUTH] = row < h - 1
    out[EAST] = True
    out[WEST] = col > 0
    i = rock_at[cell]
    out[SAMPLE] = i >= 0 and ((sampled >> i) & 1) == 0
    for j in range(k):
        out[CHECK + j] = ((sampled >> j) & 1) == 0


@numba.njit(cache=True)
def solve_mdp(h, w, rock_cells, pen, gamma, exit_r, good_r, tol=1e-10):
    """Value iteration for the fully observed RockSample MDP.

    Parameters
    ----------
    rock_cells : int64 (k,)
        Cell of each rock.
    pen : float64 (h*w,)
        Extra reward for entering each cell.

    Returns
    -------
    float64 (h*w, 2**k)
        ``V(cell, mask of good unsampled rocks)``.
    """
    k = rock_cells.shape[0]
    nm = 1 << k
    nc = h * w
    rock_at = np.full(nc, -1, np.int64)
    for i in range(k):
        rock_at[rock_cells[i]] = i
    v = np.zeros((nc, nm))
    for _ in range(100000):
        delta = 0.0
        for m in range(nm):
            for c in range(nc):
                row = c // w
                col = c - row * w
                best = -np.inf
                if col == w - 1:
                    best = exit_r
                for d in range(4):
                    nr = row + _DR[d]
                    ncol = col + _DC[d]
                    if 0 <= nr < h and 0 <= ncol < w:
                        c2 = nr * w + ncol
                        q = pen[c2] + gamma * v[c2, m]
                        if q > best:
                            best = q
                i = rock_at[c]
                if i >= 0 and (m >> i) & 1:
                    q = good_r + gamma * v[c, m & ~(1 << i)]
                    if q > best:
                        best = q
                dv = abs(best - v[c, m])
                if dv > delta:
                    delta = dv
                v[c, m] = best
        if delta < tol:
            break
    return v


# ------------------------------------------------------------------------------------------------------
# model object
# ------------------------------------------------------------------------------------------------------


@dataclass
class RockSampleChange:
    """Description of a model change for :meth:`ABTSolver.apply_changes`.

    Attributes
    ----------
    predicate : callable
        ``state -> bool``: states whose incoming or outgoing step changed (use ``transition_before``).
    heuristic_predicate : callable
        ``state -> bool``: states whose heuristic value changed.
    """

    predicate: Callable[[int], bool]
    heuristic_predicate: Callable[[int], bool]


class RockSample:
    """RockSample model implementing both the Python and the compiled model protocol.

    Parameters
    ----------
    map_text : str
        TAPIR-format map (default :data:`MAP_7_8`).
    discount : float
        ``gamma``.
    half_efficiency_distance : float
        ``d0`` of the sensor model.
    good_reward, bad_penalty, exit_reward, illegal_penalty : float
        Reward magnitudes (TAPIR defaults 10, 10, 10, 100).
    """

    def __init__(
        self,
        map_text: str = MAP_7_8,
        discount: float = 0.95,
        half_efficiency_distance: float = 20.0,
        good_reward: float = 10.0,
        bad_penalty: float = 10.0,
        exit_reward: float = 10.0,
        illegal_penalty: float = 100.0,
    ) -> None:
        self.rows, self.cols, self.start, self.rocks = parse_map(map_text)
        self.n_rocks = len(self.rocks)
        if self.rows * self.cols > 64 or self.n_rocks > ROCK_BITS:
            raise ValueError("this encoding supports at most 64 cells and 8 rocks")
        self.n_actions = CHECK + self.n_rocks
        self.discount = float(discount)
        self.d0 = float(half_efficiency_distance)
        nc = self.rows * self.cols
        self.rock_cells = np.array([r * self.cols + c for r, c in self.rocks], np.int64)
        rock_at = np.full(nc, -1, np.int64)
        rock_at[self.rock_cells] = np.arange(self.n_rocks)
        eff = np.zeros((nc, self.n_rocks))
        for cell in range(nc):
            r, c = divmod(cell, self.cols)
            for i, (rr, rc) in enumerate(self.rocks):
                d = math.hypot(r - rr, c - rc)
                eff[cell, i] = 0.5 * (1.0 + 2.0 ** (-d / self.d0))
        ints = np.array([self.rows, self.cols, self.n_rocks, self.start[0] * self.cols + self.start[1]],
                        np.int64)
        fl = np.array([self.discount, exit_reward, good_reward, bad_penalty, illegal_penalty], np.float64)
        self.penalty = np.zeros(nc)
        self.vtab = solve_mdp(self.rows, self.cols, self.rock_cells, self.penalty, self.discount, exit_reward,
                              good_reward)
        self.rock_at = rock_at
        self.eff = eff
        self.fl = fl
        self.jit_data = (ints, rock_at, eff, self.vtab, fl, self.penalty)
        self.jit_step = jit_step
        self.jit_heuristic = jit_heuristic
        self.jit_legal = jit_legal

    # ---- encoding ------------------------------------------------------------------------------------
    def encode(self, row: int, col: int, good: int, sampled: int = 0) -> int:
        """State integer of cell ``(row, col)`` with rock masks ``good`` and ``sampled``."""
        return (row * self.cols + col) | (good << CELL_BITS) | (sampled << (CELL_BITS + ROCK_BITS))

    def decode(self, s: int) -> tuple[int, int, int, int]:
        """``(row, col, good_mask, sampled_mask)`` of a non-terminal state."""
        cell = s & 63
        return cell // self.cols, cell % self.cols, (s >> CELL_BITS) & 255, (s >> (CELL_BITS + ROCK_BITS)) & 255

    # ---- Python protocol ------------------------------------------------------------------------------
    def sample_initial(self, rng: np.random.Generator) -> int:
        """Start cell, each rock good with probability 1/2."""
        return self.encode(self.start[0], self.start[1], int(rng.integers(1 << self.n_rocks)), 0)

    def step(self, s: int, a: int, rng: np.random.Generator) -> tuple[int, int, float, bool]:
        """Pure-Python generative step (same semantics as :func:`jit_step`)."""
        if s == TERMINAL:
            return TERMINAL, NONE, 0.0, True
        row, col, good, sampled = self.decode(s)
        cell = s & 63
        if a < SAMPLE:
            if a == EAST and col == self.cols - 1:
                return TERMINAL, NONE, float(self.fl[_F_EXIT]), True
            nr, nc = row + int(_DR[a]), col + int(_DC[a])
            if not (0 <= nr < self.rows and 0 <= nc < self.cols):
                return s, NONE, -float(self.fl[_F_ILLEGAL]), False
            c2 = nr * self.cols + nc
            return (s & ~63) | c2, NONE, float(self.penalty[c2]), False
        if a == SAMPLE:
            i = int(self.rock_at[cell])
            if i < 0 or (sampled >> i) & 1:
                return s, NONE, -float(self.fl[_F_ILLEGAL]), False
            r = float(self.fl[_F_GOOD]) if (good >> i) & 1 else -float(self.fl[_F_BAD])
            return self.encode(row, col, good & ~(1 << i), sampled | (1 << i)), NONE, r, False
        i = a - CHECK
        correct = rng.random() < self.eff[cell, i]
        return s, (GOOD if bool((good >> i) & 1) == correct else BAD), 0.0, False

    def legal_actions(self, s: int) -> list[int]:
        """Legal action indices of ``s``."""
        if s == TERMINAL:
            return []
        row, col, _good, sampled = self.decode(s)
        out = [EAST]
        if row > 0:
            out.append(NORTH)
        if row < self.rows - 1:
            out.append(SOUTH)
        if col > 0:
            out.append(WEST)
        i = int(self.rock_at[s & 63])
        if i >= 0 and not (sampled >> i) & 1:
            out.append(SAMPLE)
        out.extend(CHECK + j for j in range(self.n_rocks) if not (sampled >> j) & 1)
        return sorted(out)

    def heuristic(self, s: int) -> float:
        """Exact MDP value (table lookup)."""
        if s == TERMINAL:
            return 0.0
        _r, _c, good, sampled = self.decode(s)
        return float(self.vtab[s & 63, good & ~sampled])

    # ---- changes -----------------------------------------------------------------------------------------
    def set_cell_penalty(self, cells: Iterable[tuple[int, int]], value: float) -> RockSampleChange:
        """Set the reward for entering each ``(row, col)`` in ``cells`` to ``value`` (in place).

        The heuristic table is re-solved in place, so compiled functions see the new model without
        recompiling.

        Returns
        -------
        RockSampleChange
            Predicates for the states whose steps changed (entering a changed cell, with
            ``transition_before``) and for the states whose heuristic changed.
        """
        changed = {r * self.cols + c for r, c in cells}
        for cell in changed:
            self.penalty[cell] = value
        old = self.vtab.copy()
        self.vtab[:] = solve_mdp(self.rows, self.cols, self.rock_cells, self.penalty, self.discount,
                                 float(self.fl[_F_EXIT]), float(self.fl[_F_GOOD]))
        hchanged = np.abs(self.vtab - old) > 1e-12

        def predicate(s: int) -> bool:
            return s != TERMINAL and (s & 63) in changed

        def heuristic_predicate(s: int) -> bool:
            if s == TERMINAL:
                return False
            good = (s >> CELL_BITS) & 255
            sampled = (s >> (CELL_BITS + ROCK_BITS)) & 255
            return bool(hchanged[s & 63, good & ~sampled])

        return RockSampleChange(predicate, heuristic_predicate)
