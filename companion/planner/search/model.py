r"""The paper's Ob-Dec-POMDP search model for one UAV, as a compiled model of the generic ABT solver.

The solver (:mod:`companion.planner.abt`) knows nothing of UAVs; everything about them is here.

State (one ``int64``, bit fields from the least significant bit)
-----------------------------------------------------------------
========== ======= ===============================================================================
field      bits    meaning
========== ======= ===============================================================================
``ix``     ``bx``  x lattice index, ``x = x_min + ix * q`` (``q = lattice_m``, default 0.1 m)
``iy``     ``by``  y lattice index, ``y = y_min + iy * q``
``iyaw``   7       yaw bin, ``psi = iyaw * dpsi`` (``dpsi = 5 deg``: the turn ``v_psi t_f`` is 6 bins
                   and the paper's yaw noise N(0, 5 deg) is one bin)
``iz``     3       altitude level, ``z = z_min + iz * v_z t_f`` (altitude is exact: downward laser)
``it``     ``bt``  target: index into the searchable cells of the :class:`ExplorationGrid`
``done``   1       absorbing terminal state (after a detection or a collision)
``seen``   ``nb``  cells explored *in this simulated history*, as an alias bitset: cell ``(r, c)`` owns
                   bit ``(r mod A) * B + (c mod B)``
========== ======= ===============================================================================

The explored set of the mission is too large for the state. It lives in the model data
(``explored``, one byte per cell) and is fixed within a planning step (documented choice): the policy
writes the mission's explored cells there before each decision. The ``seen`` bitset only remembers
what a simulated history explored itself, so a history is not paid twice for one cell. Cells that
alias (``A`` rows or ``B`` columns apart, ``A x B <= nb``, at least 5 x 5) share a bit: the second one
seen in a history earns nothing. That errs on the side of less reward, and histories of the tree's
depth rarely reach it.

Actions (the search actions; avoidance actions belong to the reflex, not to the search)
-----------------------------------------------------------------------------------------
``0 FORWARD, 1 TURN_LEFT, 2 TURN_RIGHT, 3 HOVER, 4 GO_UP, 5 GO_DOWN`` (the order of
:data:`companion.actions.SEARCH_ACTIONS`). The transition is the paper's Eq. (3)-(4)::

    P_r(t+1) = P_r(t) + T_r(t) dP_r(t),    dP_r(t) = V_m(t) dt + P_wt(t)

    T_r = [[cos(psi + psi_w), -sin(psi + psi_w)], [sin(psi + psi_w), cos(psi + psi_w)]]  (x, y block)

    x_w, y_w ~ N(0, sigma_xy = 0.2 m),  psi_w ~ N(0, sigma_psi = 5 deg)   (every manoeuvre)
    Forward: dx_body = v_x t_f;  Turn: psi += +-v_psi t_f;  Go-up / Go-down: z += +-v_z t_f (exact)

and the new pose is rounded onto the lattice. Numbers come from numba's generator (``np.random``
inside jitted code), which the solver seeds.

Observations
------------
``obs = detected | collision << 1 | out_of_zone << 2 | ranges << 3 | (first_new_cell + 1) << 11`` where
``first_new_cell`` is the smallest id among the cells newly explored by this step (``-1``: none).

* Ranges: the paper's local observation includes "the distance from the surrounding obstacles in the
  map" (the multi-ranger). ``ranges`` holds the four horizontal rangers (front, left, back, right, 2 bits
  each) at the new pose, binned ``[0, 0.25), [0.25, 0.5), [0.5, 0.75), >= 0.75`` m (:func:`_ranges`, marched
  on the clearance lattice). Far from obstacles all read "far" and do not split the tree; near walls and
  doors they separate the histories by where the pose noise put them, so the tree plans closed-loop where
  a hit is possible instead of open-loop on a position spread that grows ``0.2 m sqrt(depth)``. Without
  them an open-loop plan of three turns and three Forwards through a 1.4 m door (scenario two) hit in
  36 % of the histories (mean estimator, ucb_c 10: P4 found in 7 of 10 runs without them, 9 of 10 with them;
  P3 7 of 10 either way).

* Footprint: the camera looks down (70 deg HFOV, 4:3), image width across the body. A point
  ``p`` is in view when, in the body frame ``(f, l) = R(-psi) (p - (x, y))``,
  ``|f| <= z tan(vfov / 2)`` and ``|l| <= z tan(hfov / 2)``, ``tan(vfov / 2) = 3/4 tan(hfov / 2)``.
* A cell is explored when its centre is in view and it is searchable. Occlusion by obstacles is not
  modelled here (the mission's explored set, from :func:`companion.vision.footprint_cells`, is).
* The target (at its cell's centre) in view is detected with probability
  ``p_d(z) = p_0`` for ``z <= z_good`` (0.95, 3.5 m), ``p_0 max(0, 1 - (z - z_good) / z_good)`` above.
  No false positives.

Rewards (the paper's table, options A / B)
-------------------------------------------
``r = c(a) + 60 n_new + 300 [detected] - 700 / 350 [hit an obstacle] - 600 [out of flying zone]`` with
the action costs ``c``: Forward -10 / -3, Turns -10 / -5, Go-up and Go-down -10 / -10, Hover
-10 / -50. (The table's +400 rewards belong to the avoidance actions, which the search never picks.)

* Hitting an obstacle: a lattice point ``p_k`` of the move (sampled every lattice step, at the new altitude)
  is closer to the known map than ``r = uav_radius_m`` (default 0.2 m, about the frame's half-size: 0.3 m, the
  reflex's ``d_c``, narrows the doors so much that the search finds P2 in 80 % of runs instead of 95 %) and than
  the move's start ``p_0`` (at its own altitude)::

      hit  <=>  exists k: c(p_k) < min(r, c(p_0)),    c(p) = min { c_map(p') : |p' - p|_inf <= m }

  ``c_map`` is the map's voxel clearance at the search altitudes (:class:`companion.world.LevelClearance`) and
  ``m = collision_margin_m`` (default ``q / 2``) covers every pose that snaps onto ``p``, so a pose whose
  lattice point the model calls free is at least ``r`` from the map: the model is at least as conservative
  as the mission's reflex (and the abstract simulator's, 0.2 m). ``c`` is precomputed in whole centimetres
  (``clear_cm[ix, iy, iz]``, uint8), so the step is O(1) per sample. The ``c(p_0)`` term matters only for
  a start inside the margin, which only the root can be (the real pose, snapped): from there a move that
  does not get closer is not a hit. Without it every action from such a root was a hit (all -710), Forward
  won the tie and the reflex refused it for the rest of the mission (issue 4, P2 seed 9). Terminal.
* Out of flying zone: the new position is outside the zone (the hall shrunk by ``uav_radius_m``, and
  with strategy *divided* the UAV's assigned rectangle), or the altitude would leave
  ``[min_altitude_m, max_altitude_m]``. The move is refused (the UAV stays), not terminal.
* Detection is terminal.

Heuristic
---------
``h(s) = K + gamma^n_turn H(x, y, z)`` with ``K = c_F / (1 - gamma)`` (``c_F`` the Forward cost) and
``H(p) = max_u gamma^(d(p, u) / (v_x t_f)) rho(p, u) U(u) / (1 - gamma^k_c)``, ``U(u) = 60 + 300 p_0 b(u)``,
over unexplored searchable cells ``u``, with ``d`` the collision-free path length (8-connected Dijkstra on a
``2 q`` lattice of the altitude levels, computed in -log space), ``b`` the target belief and
``k_c = cell / (v_x t_f)``. ``rho`` is the probability of no hit along the path: from a lattice point of
clearance ``c`` a manoeuvre hits with ``p(c) = P(|N(0, sigma_xy)| > c - r) = erfc((c - r) / (sigma_xy sqrt 2))``,
so a lattice step of length ``l`` costs::

    (l / (v_x t_f)) (-ln gamma - ln(1 - p(c)))            (-ln rho: the hits, their penalty left out)

and a source costs ``-ln(U(u) / (1 - gamma^k_c))``. The lattices of the altitude levels are joined column-wise
(a Go-up or Go-down costs one step, ``-ln gamma``), so a level whose way out is under a lintel still sees the
cells beyond it through the level below. It is recomputed whenever the explored set or the belief changes
(:meth:`SearchModel.refresh`).

``K + H`` is the discounted value of flying the path, every step costing ``c_F``, and then exploring one new
cell every ``k_c`` steps (an optimistic continuation, as UCB wants; without it the gradient
``(1 - gamma) H`` per step was below the noise of the action values and the UAV wandered once its surroundings
were explored). With ``K`` the heuristic is consistent along the path, ``h(s) = c_F + gamma h(s')``; without
it (``h = H``) every step of a deeper history lost ``|c_F|`` against the leaf's promise, so the subtree of
the most visited action (the deepest) looked the worst and the root values sat within ~10 of each other.
``rho`` tells the field that a door or a corridor costs hits under the pose noise, which the tree sees only
a few steps deep; without it the UAV stalled in front of doors (scenario two, max estimator, ucb_c 10: P3 and
P4 found in 9 of 10 runs without it, 10 of 10 with it).

The field ``H(x, y, z)`` ignores the heading, but only Forward translates, so a UAV facing away from the
path must turn first. The heuristic therefore discounts ``H`` by the turns needed to face the field's
steepest ascent ``psi*`` (the best of the 8 lattice neighbours; none at the field's sources)::

    n_turn = max(0, |wrap(psi - psi*)| - pi / 8) / (v_psi t_f)

(the ``pi / 8`` slack covers the 45 deg quantisation of ``psi*``, so the bound stays optimistic). Without it
the root action values differed by less than their noise whenever the UAV faced across or away from the
path (the first action's effect is a turn, whose value only shows two or three steps deeper than the
2000-episode tree reliably sees), and in scenario one the UAV wandered in explored space instead of
entering the north-east room (P2 found in 6 of 10 runs; 9 of 10 with the term).

Legal actions
-------------
Forward, Go-up and Go-down are illegal where their noise-free move is a hit (:func:`jit_legal`), so the
search does not spend the first visits of every new node near a wall on sure collisions. The policy widens Forward's
check to its own root rule under the estimate's uncertainty (:meth:`SearchModel.set_forward_margin`: the clearance
``d_c + 2 sigma`` over the move and its braking), so that no node plans on a Forward the next root would refuse, and
hands it its hold rule (:meth:`SearchModel.set_hold_margin`): where the clearance is below ``d_c + 2 sigma`` plus
the hold's creep, only Forward (or, without it, Hover) is legal.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from companion.actions import ActionSpeeds
from companion.world import ExplorationGrid, KnownMap, LevelClearance, exact_cap_m

from .kernels import (
    _BT,
    _LFWD,
    _NX,
    _NY,
    _NYAW,
    _RFWD,
    _RHOLD,
    _SH_T,
    _VX,
    N_ACTIONS,
    YAW_BITS,
    Z_BITS,
    _ascent_direction,
    _dijkstra_value,
    _fields,
    _in_view,
    _p_detect,
    _pack,
    jit_heuristic,
    jit_legal,
    jit_step,
)
from .params import SearchParams

__all__ = ["REWARDS", "SearchModel", "divided_zone"]

#: The paper's reward table (Sec. IV-F), per option.
REWARDS: dict[str, dict[str, float]] = {
    "A": {"detect": 300.0, "new_cell": 60.0, "hit": -700.0, "out_of_zone": -600.0, "forward": -10.0,
          "turn": -10.0, "up_down": -10.0, "hover": -10.0, "avoidance": 400.0},
    "B": {"detect": 300.0, "new_cell": 60.0, "hit": -350.0, "out_of_zone": -600.0, "forward": -3.0,
          "turn": -5.0, "up_down": -10.0, "hover": -50.0, "avoidance": 400.0},
}

def divided_zone(grid: ExplorationGrid, index: int, n_uavs: int, axis: str = "x") -> tuple[float, float, float, float]:
    """Zone of UAV ``index`` under strategy *divided*: the hall cut into ``n_uavs`` equal strips.

    Parameters
    ----------
    grid : ExplorationGrid
    index, n_uavs : int
        UAV index (0-based, west to east for ``axis='x'``) and team size.
    axis : {'x', 'y'}
        Strips across x (default) or y.

    Returns
    -------
    (x0, y0, x1, y1) : tuple of float
        The zone rectangle, metres.
    """
    if not 0 <= index < n_uavs:
        raise ValueError(f"index {index} not in 0..{n_uavs - 1}")
    x0, y0, x1, y1 = grid.x_min_m, grid.y_min_m, grid.x_max_m, grid.y_max_m
    if axis == "x":
        w = (x1 - x0) / n_uavs
        return x0 + index * w, y0, x0 + (index + 1) * w, y1
    h = (y1 - y0) / n_uavs
    return x0, y0 + index * h, x1, y0 + (index + 1) * h


# ------------------------------------------------------------------------------------------------------
# model object
# ------------------------------------------------------------------------------------------------------


class SearchModel:
    """The search Ob-Dec-POMDP of one UAV (compiled model of :class:`~companion.planner.abt.ABTSolver`).

    Parameters
    ----------
    known_map : KnownMap
        The known map (collisions).
    grid : ExplorationGrid
        The exploration grid (cells, searchable mask).
    speeds : ActionSpeeds
        ``v_x, v_z, v_psi, t_f`` (v_y belongs to the avoidance actions).
    params : SearchParams
        Rewards, discount, altitude band, camera, lattice, noise, detection, collision radius and margin, zone
        (:class:`~companion.planner.search.params.SearchParams`; its policy fields are unused here).
    clearance : LevelClearance, optional
        The known map's clearance to share (the mission's, with ``cap_m >= max(0.8, uav_radius_m + 0.1)``);
        by default one of the model's own, its layers at ``z_levels`` computed now.
    """

    n_actions = N_ACTIONS

    def __init__(
        self,
        known_map: KnownMap,
        grid: ExplorationGrid,
        speeds: ActionSpeeds | None = None,
        params: SearchParams | None = None,
        *,
        clearance: LevelClearance | None = None,
    ) -> None:
        pa = params or SearchParams()
        if pa.reward_option not in REWARDS:
            raise ValueError(f"reward_option must be 'A' or 'B', got {pa.reward_option!r}")
        sp = speeds or ActionSpeeds()
        self.known_map, self.grid, self.speeds, self.params = known_map, grid, sp, pa
        self.reward_option = pa.reward_option
        self.rewards = dict(REWARDS[pa.reward_option])
        self.discount = float(pa.discount)
        self.lattice_m = q = float(pa.lattice_m)
        hall = known_map.hall
        self.x0, self.y0 = hall.x_min_m, hall.y_min_m
        nx = math.floor(hall.width_m / q + 1e-9) + 1
        ny = math.floor(hall.depth_m / q + 1e-9) + 1
        dz = sp.climb_m
        nz = math.floor((pa.max_altitude_m - pa.min_altitude_m) / dz + 1e-9) + 1
        if nz > (1 << Z_BITS):
            raise ValueError("too many altitude levels")
        self.z_levels = pa.min_altitude_m + dz * np.arange(nz)
        turn_deg = math.degrees(sp.turn_rad)
        yaw_step_deg = pa.yaw_step_deg
        self.dyaw = math.radians(yaw_step_deg)
        nyaw = round(360.0 / yaw_step_deg)
        if nyaw > (1 << YAW_BITS) or abs(turn_deg / yaw_step_deg - round(turn_deg / yaw_step_deg)) > 1e-6:
            raise ValueError("yaw_step_deg must divide v_psi t_f and give at most 128 bins")
        self.target_cells = np.flatnonzero(grid.searchable).astype(np.int64)
        nt = len(self.target_cells)
        self.target_index = np.full(grid.n_cells, -1, np.int64)
        self.target_index[self.target_cells] = np.arange(nt)
        bx, by, bt = (max(1, int(n - 1).bit_length()) for n in (nx, ny, nt))
        sh_y = bx
        sh_yaw = sh_y + by
        sh_z = sh_yaw + YAW_BITS
        sh_t = sh_z + Z_BITS
        sh_done = sh_t + bt
        sh_seen = sh_done + 1
        nb = 63 - sh_seen
        side = math.isqrt(nb)
        if side < 5:
            raise ValueError(f"only {nb} bits left for the explored bitset; use a coarser lattice")
        aa = side
        ab = nb // side
        rows, cols = np.divmod(np.arange(grid.n_cells), grid.n_cols)
        self.alias = ((rows % aa) * ab + (cols % ab)).astype(np.int64)
        self.seen_bits = nb
        # clearance on the lattice at each level: the least over the square of half-side m around the lattice
        # point (every pose that snaps to it), whole centimetres rounded down (O(1) lookups)
        self.uav_radius_m = uav_radius_m = float(pa.uav_radius_m)
        self.collision_margin_m = q / 2.0 if pa.collision_margin_m is None else float(pa.collision_margin_m)
        cap_m = max(0.8, self.uav_radius_m + 0.1)
        if clearance is None:
            clearance = LevelClearance(known_map, self.z_levels, cap_m=cap_m)
        elif clearance.map is not known_map or clearance.cap_m < cap_m:
            raise ValueError(f"clearance must be of this known map with cap_m >= {cap_m} m")
        self.clearance = clearance
        cap_exact_m = exact_cap_m(cap_m, known_map.voxel_m)  # a shared one may reach farther: same field here
        gx = self.x0 + q * np.arange(nx)
        gy = self.y0 + q * np.arange(ny)
        px, py = np.meshgrid(gx, gy, indexing="ij")
        clear = np.zeros((nx, ny, nz), np.uint8)
        for k, z in enumerate(self.z_levels):
            pts = np.column_stack([px.ravel(), py.ravel(), np.full(px.size, z)])
            c_m = np.minimum(self.clearance.min_in_square(pts, self.collision_margin_m), cap_exact_m)
            c_cm = np.floor(100.0 * c_m + 1e-6)
            clear[:, :, k] = np.clip(c_cm, 0, 255).reshape(nx, ny)
        self.clear_cm = clear
        self.blocked = blocked = clear < 100.0 * self.uav_radius_m
        zx0, zy0 = hall.x_min_m + uav_radius_m, hall.y_min_m + uav_radius_m
        zx1, zy1 = hall.x_max_m - uav_radius_m, hall.y_max_m - uav_radius_m
        self.zone_m = pa.zone_m
        if self.zone_m is not None:
            zx0, zy0 = max(zx0, self.zone_m[0]), max(zy0, self.zone_m[1])
            zx1, zy1 = min(zx1, self.zone_m[2]), min(zy1, self.zone_m[3])
        self.zone = ((px >= zx0) & (px <= zx1) & (py >= zy0) & (py <= zy1)).astype(np.uint8)
        self.explored = np.zeros(grid.n_cells, np.uint8)
        self.searchable = grid.searchable.astype(np.uint8)
        # heuristic lattice: 2q, free at each altitude level (a door's lintel blocks the upper levels)
        hf = 2
        self.search_altitude_m = float(pa.search_altitude_m)
        self.h_free = ~blocked[::hf, ::hf, :] & (self.zone[::hf, ::hf, None] != 0)
        hx, hy = self.h_free.shape[:2]
        self.hfield = np.zeros((hx, hy, nz))
        self.hdir = np.full((hx, hy, nz), np.nan)
        self._h_xy = (px[::hf, ::hf], py[::hf, ::hf])
        self._h_step = 2 * q / sp.forward_m
        # risk of a hit per manoeuvre from each heuristic lattice point: the pose noise (per axis N(0, sigma_xy))
        # carries the UAV past its clearance margin, p = P(|N(0, sigma_xy)| > c - r) = erfc((c - r) / (sigma sqrt 2));
        # a hit ends the history, so in -log space it adds -ln(1 - p) per manoeuvre (the penalty itself ignored)
        c_h = self.clear_cm[::hf, ::hf, :] / 100.0 - self.uav_radius_m
        p_hit = np.array([math.erfc(v / (pa.sigma_xy_m * math.sqrt(2.0))) for v in np.maximum(c_h, 0.0).ravel()])
        self._h_risk = -np.log1p(-np.minimum(p_hit, 0.999)).reshape(c_h.shape)
        r = self.rewards
        cost = np.array([r["forward"], r["turn"], r["turn"], r["hover"], r["up_down"], r["up_down"]], np.float64)
        tan_h = math.tan(math.radians(pa.hfov_deg) / 2)
        self.tan_h, self.tan_v = tan_h, tan_h / pa.aspect
        self.p_detect, self.z_good_m = float(pa.p_detect), float(pa.z_good_m)
        self.ints = np.array([bx, by, bt, sh_y, sh_yaw, sh_z, sh_t, sh_done, sh_seen, nx, ny, nyaw, nz, grid.n_cols,
                              grid.n_rows, aa, ab, nt, hx, hy, hf], np.int64)
        self.fl = np.array([self.x0, self.y0, q, grid.x_min_m, grid.y_min_m, grid.cell_size_m, sp.forward_m,
                            sp.turn_rad, dz, pa.sigma_xy_m, math.radians(pa.sigma_yaw_deg), self.tan_h, self.tan_v,
                            pa.p_detect, pa.z_good_m, pa.min_altitude_m, self.dyaw, r["detect"], r["new_cell"],
                            r["hit"], r["out_of_zone"], self.discount, 100.0 * self.uav_radius_m,
                            r["forward"] / (1.0 - self.discount),  # K = c_F / (1 - gamma)
                            100.0 * self.uav_radius_m, sp.forward_m,  # Forward's legality (r_F, l_F)
                            0.0], np.float64)  # the holds' (r_H)
        self._clear_cap_cm = math.floor(100.0 * cap_exact_m + 1e-6)
        self.cost = cost
        self.jit_data = (self.ints, self.fl, self.cost, self.clear_cm, self.zone, self.explored, self.searchable,
                         self.target_cells, self.alias, self.hfield, self.hdir)
        self.jit_step = jit_step
        self.jit_heuristic = jit_heuristic
        self.jit_legal = jit_legal
        # initial belief source (set by the policy): root pose state and target particles
        self.root_state = 0
        self.target_particles = self.target_cells.copy()
        self.refresh()

    # ---- encoding ------------------------------------------------------------------------------------
    def encode(self, x_m: float, y_m: float, z_m: float, yaw_rad: float, target_cell: int, seen: int = 0,
               done: int = 0) -> int:
        """State of a world pose (snapped onto the lattice, altitude to the nearest level, clipped)."""
        ix = int(np.clip(round((x_m - self.x0) / self.lattice_m), 0, self.ints[_NX] - 1))
        iy = int(np.clip(round((y_m - self.y0) / self.lattice_m), 0, self.ints[_NY] - 1))
        iyaw = round(yaw_rad / self.dyaw) % int(self.ints[_NYAW])
        iz = int(np.argmin(np.abs(self.z_levels - z_m)))
        it = int(self.target_index[target_cell])
        if it < 0:
            raise ValueError(f"cell {target_cell} is not searchable")
        return int(_pack(self.ints, ix, iy, iyaw, iz, it, done, seen))

    def decode(self, s: int) -> dict[str, float | int]:
        """Fields of a state: ``x_m, y_m, z_m, yaw_rad, target_cell, done, seen``."""
        ix, iy, iyaw, iz, it, done, seen = (int(v) for v in _fields(self.ints, np.int64(s)))
        return {"x_m": self.x0 + ix * self.lattice_m, "y_m": self.y0 + iy * self.lattice_m,
                "z_m": float(self.z_levels[iz]), "yaw_rad": iyaw * self.dyaw,
                "target_cell": int(self.target_cells[it]), "done": done, "seen": seen}

    def with_target(self, s: int, target_cell: int) -> int:
        """``s`` with its target field replaced."""
        sh, bt = int(self.ints[_SH_T]), int(self.ints[_BT])
        return (int(s) & ~(((1 << bt) - 1) << sh)) | (int(self.target_index[target_cell]) << sh)

    # ---- updates between planning steps --------------------------------------------------------------
    def set_explored(self, cells: Iterable[int]) -> None:
        """Mark cells explored in place (compiled functions see it without recompiling)."""
        idx = np.fromiter((int(c) for c in cells), np.int64)
        if idx.size:
            self.explored[idx] = 1

    def set_forward_margin(self, radius_m: float | None = None, length_m: float | None = None) -> None:
        """Forward is legal from a node (:func:`jit_legal`) only when its path along the heading, ``length_m`` long,
        keeps ``radius_m`` from the map, or does not get closer than its start: the policy's rule at the root under
        the estimate's uncertainty, with the braking (:meth:`AbtPolicy.uncertain_moves`), so that the tree does not
        plan on Forwards the next root will refuse. None: ``r_hit`` and the nominal ``v_x t_f``."""
        self.fl[_RFWD] = 100.0 * (self.uav_radius_m if radius_m is None else max(radius_m, self.uav_radius_m))
        self.fl[_LFWD] = self.speeds.forward_m if length_m is None else max(length_m, self.speeds.forward_m)

    def set_hold_margin(self, radius_m: float = 0.0) -> None:
        """Where the clearance is below ``radius_m``, the turns, Go-up and Go-down are illegal, and Hover is legal only
        when Forward is not (:func:`jit_legal`): the policy's hold rule at the root (:meth:`AbtPolicy.unsafe_hold`),
        so that the tree plans to turn before it reaches a door's jamb rather than beside it. 0 turns it off; the
        margin is kept below the lattice's clearance cap (a larger one would forbid every hold)."""
        self.fl[_RHOLD] = min(100.0 * max(radius_m, 0.0), self._clear_cap_cm - 1.0)

    def refresh(self, belief: np.ndarray | None = None) -> None:
        """Recompute the heuristic field from the explored set and a target belief over cells.

        Parameters
        ----------
        belief : float64 (n_cells,), optional
            Target probability per cell (default uniform over the searchable unexplored cells).
        """
        g = self.grid
        open_cells = (self.searchable != 0) & (self.explored == 0)
        if belief is None:
            belief = open_cells / max(1, int(open_cells.sum()))
        u = self.rewards["new_cell"] + self.rewards["detect"] * self.p_detect * np.asarray(belief, float)
        hx, hy, nz = self.hfield.shape
        ids = g.cell_ids(np.column_stack([self._h_xy[0].ravel(), self._h_xy[1].ravel()])).reshape(hx, hy)
        # continuing exploration: one new cell every k_c = cell / (v_x t_f) steps, U / (1 - gamma^k_c)
        k_c = g.cell_size_m / self.fl[_VX]
        # a lattice step entering a point of hit risk p costs (2 q / v_x t_f) (-ln gamma - ln(1 - p))
        step_cost = self._h_step * (-math.log(self.discount) + self._h_risk)
        src = np.full((hx, hy, nz), np.inf)
        for k in range(nz):
            ok = (ids >= 0) & self.h_free[:, :, k]
            cells = np.where(ok, ids, 0)
            valid = ok & open_cells[cells]
            src[:, :, k][valid] = -np.log(u[cells[valid]] / (1.0 - self.discount**k_c))
        # one Go-up / Go-down between levels costs a step: -ln gamma
        self.hfield[:] = _dijkstra_value(np.ascontiguousarray(self.h_free), src, step_cost, -math.log(self.discount))
        for k in range(nz):
            self.hdir[:, :, k] = _ascent_direction(self.hfield[:, :, k])

    # ---- Python protocol (so the model also runs through the plain-Python path) ----------------------
    def sample_initial(self, rng: np.random.Generator) -> int:
        """The root pose with a target cell drawn from the target particles."""
        cell = int(self.target_particles[rng.integers(len(self.target_particles))])
        return self.with_target(self.root_state, cell)

    def step(self, s: int, a: int, rng: np.random.Generator) -> tuple[int, int, float, bool]:
        """Generative step (the compiled one; ``rng`` unused: numba's generator draws)."""
        s2, o, r, t = jit_step(self.jit_data, np.int64(s), np.int64(a))
        return int(s2), int(o), float(r), bool(t)

    def legal_actions(self, s: int) -> np.ndarray:
        """Legal-action mask of ``s``."""
        out = np.zeros(N_ACTIONS, np.bool_)
        jit_legal(self.jit_data, np.int64(s), out)
        return out

    def heuristic(self, s: int) -> float:
        """Leaf value estimate (see module docstring)."""
        return float(jit_heuristic(self.jit_data, np.int64(s)))

    # ---- geometry shared with the abstract simulator -------------------------------------------------
    def in_footprint(self, x_m: float, y_m: float, z_m: float, yaw_rad: float, px: float, py: float) -> bool:
        """Whether floor point ``(px, py)`` is in the camera footprint of pose ``(x, y, z, yaw)``."""
        return bool(_in_view(self.fl, x_m, y_m, z_m, math.cos(yaw_rad), math.sin(yaw_rad), px, py))

    def footprint_cells(self, x_m: float, y_m: float, z_m: float, yaw_rad: float) -> np.ndarray:
        """Searchable cells whose centres are in the footprint (int64, sorted)."""
        c = self.grid.centers_m
        dx, dy = c[:, 0] - x_m, c[:, 1] - y_m
        cs, sn = math.cos(yaw_rad), math.sin(yaw_rad)
        f, lat = cs * dx + sn * dy, -sn * dx + cs * dy
        ok = (np.abs(f) <= z_m * self.tan_v) & (np.abs(lat) <= z_m * self.tan_h) & self.grid.searchable
        return np.flatnonzero(ok).astype(np.int64)

    def p_detect_at(self, z_m: float) -> float:
        """Detection probability at altitude ``z_m``."""
        return float(_p_detect(self.fl, z_m))
