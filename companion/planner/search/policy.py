"""``AbtPolicy``: the ABT planner on the search model, behind :class:`companion.policy.Policy`.

One decision per step::

    action = policy.decide(pose)             # EKF estimate -> a search action (or an escape beside the map)
    ... fly it, look ...
    policy.observe(explored_cells_now, detected)
    policy.apply_peer_cells(cells)           # strategy 'informed' only; the mesh confirms them first

Belief and tree (documented choices)
------------------------------------
* The pose part of the state is observed: each decision starts from the EKF estimate (snapped onto
  the model's lattice). The target part is a particle set over searchable cells kept here
  (``target_particles``): uniform over the searchable cells weighted by their free floor fraction at the
  start; after each step, every particle in a cell the UAV's own camera explored survives with
  probability ``1 - p_d`` (Bayes with the detection model, no false positives); a peer's cell removes
  a fraction ``lambda`` of the particles in it (the paper's confidence factor). Removed particles
  are replaced by resampling the survivors, so the count stays ``n_particles``.
* The tree is rebuilt every step from that belief (root particles = current pose x target particles).
  Re-rooting with :meth:`ABTSolver.update` would need the real continuous pose to match a simulated
  child, which on a 0.1 m lattice with N(0, 0.2 m) noise it almost never does, and the explored set
  (model data) changes between steps anyway, so reuse would need a repair of most histories. Rebuilding
  costs one allocation and ``n_root`` heuristic calls.
* The explored set is fixed within a planning step (model data), see :mod:`.model`.

Budget: ``episodes_per_step`` (lockstep, deterministic per seed), or ``time_budget_s`` (realtime).
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from dataclasses import replace

import numpy as np

from companion.actions import SEARCH_ACTIONS, Action, ActionSpeeds, CarriedMotion, Pose, apply_action, braked_end_m
from companion.planner.abt import ABTSolver
from companion.planner.abt import tree as abt_tree
from companion.strategy import STRATEGIES, Strategy
from companion.world import HORIZONTAL_SLAB_M, ExplorationGrid, KnownMap, LevelClearance

from .model import SearchModel
from .params import SearchParams

__all__ = ["ESCAPES", "HOLD_CREEP_M", "HOLD_SIGMA_MAX_M", "STRATEGIES", "UNCERTAIN_REACH_MAX_M", "AbtPolicy"]

#: Tree capacity (nodes) of a decision on a wall-time budget: about one node per episode, and 0.8 s made 50-100 k
#: episodes here (0.5 s, the default budget, about 60 % of that; more on a faster core). Unused capacity is address
#: space, not memory; a tree that outgrows the solver's default (65,536) is copied once into arrays twice as large,
#: briefly holding both (measured at 0.8 s: the companion's peak 277 MB instead of 263 in a realtime scenario-two
#: mission).
TIMED_CAPACITY_NODES = 1 << 18
#: A move is illegal at the root when, this many of the estimate's standard deviations off, its path would come
#: within the safety distance of the map (:meth:`AbtPolicy.uncertain_moves`).
POSE_SIGMAS = 2.0
#: The largest clearance that rule asks of a move, m (the horizontal clearance's cap): ``d_c + 2 sigma`` up to
#: sigma = 0.6 m (scenario one's 90th percentile of the estimate's sigma; a forward under a larger sigma still may
#: not come closer than this).
UNCERTAIN_REACH_MAX_M = 1.5
#: The search actions :meth:`AbtPolicy.uncertain_moves` checks: those that move the UAV.
_MOVES = (Action.FORWARD, Action.GO_UP, Action.GO_DOWN)
#: The search actions that hold the UAV's horizontal position (:meth:`AbtPolicy.unsafe_hold`).
_HOLDS = (Action.TURN_LEFT, Action.TURN_RIGHT, Action.HOVER, Action.GO_UP, Action.GO_DOWN)
#: The hold rule applies while the estimate's sigma is at most this, m: a converged estimate knows where the map is;
#: a less certain one may hold and look around until the rangers fix it (the tracker's ``CORRECTION_SIGMA_M``).
HOLD_SIGMA_MAX_M = 0.3
#: How far the airframe creeps over a hold, m, beside the estimate's uncertainty: the odometry's drift, seen by the
#: localiser only after it moved the UAV, and flown out after that (scenario two, 1,005 holds that followed a hold,
#: seeds 9100-9105: the true displacement over the second was 0.16 m at the median, 0.24 m at the 75th percentile
#: and 0.32 m at the 90th; the odometry and the reference moved as much, the estimate saw it).
HOLD_CREEP_M = 0.15
#: The moves that take a UAV off a position it may not hold (:meth:`AbtPolicy.escape`): the reflex's horizontal
#: avoidance moves, which the search's own actions lack.
ESCAPES = (Action.BACKWARD, Action.GO_LEFT, Action.GO_RIGHT)
#: The horizontal disc a climb or a descent checks (:meth:`AbtPolicy._disc_meets_new_layer`): rings at these
#: fractions of its radius, this many points on each (0.2 m apart on a 1 m ring).
_DISC_RINGS = (0.25, 0.5, 0.75, 1.0)
_DISC_POINTS = 32


class AbtPolicy:
    """ABT on the Ob-Dec-POMDP search model; implements :class:`companion.policy.Policy`.

    Parameters
    ----------
    known_map : KnownMap
    grid : ExplorationGrid
    speeds : ActionSpeeds
        From ``mission.v_*`` and ``mission.t_f_s`` (:meth:`ActionSpeeds.from_config`).
    params : SearchParams
        The policy's and its model's parameters (:meth:`SearchParams.from_config`): budget (``episodes_per_step``,
        or ``time_budget_s`` when not None), ``ucb_c``, ``estimator``, ``max_depth``, ``strategy`` (*independent*
        and *divided* ignore peer cells; *divided* confines the UAV to ``zone_m``, out-of-zone penalty outside
        it), ``share_confidence`` (lambda), ``n_particles``, ``safety_m``, ``seed``; the rest go to the model.
        The estimator ``'max'`` (default) backs up ``V(b) = max_a Q(b, a)``: with the mean, the first visits of
        every action at each new node (the untried-first rule) drag the values of a deep subtree towards those of a
        random walk, which near walls and doors means collisions, so the UAV avoided doors (measurements in
        :mod:`benchmarks.bench_search`). ``safety_m`` is the avoidance reflex's horizontal safety distance d_c: a
        root move that would come within it of the map under the estimate's uncertainty is illegal
        (:meth:`uncertain_moves`); 0 turns that off.
    clearance : LevelClearance, optional
        The known map's clearance to share with the model (see :class:`SearchModel`).
    horizontal : LevelClearance, optional
        The known map's horizontal clearance (``slab_m`` :data:`~companion.world.HORIZONTAL_SLAB_M`, ``cap_m`` at
        least :data:`UNCERTAIN_REACH_MAX_M`) for :meth:`uncertain_moves` (default: built here).
    """

    def __init__(
        self,
        known_map: KnownMap,
        grid: ExplorationGrid,
        speeds: ActionSpeeds | None = None,
        params: SearchParams | None = None,
        *,
        clearance: LevelClearance | None = None,
        horizontal: LevelClearance | None = None,
    ) -> None:
        pa = params or SearchParams()
        if horizontal is None:
            horizontal = LevelClearance(known_map, cap_m=UNCERTAIN_REACH_MAX_M, slab_m=HORIZONTAL_SLAB_M)
        elif not horizontal.horizontal or horizontal.map is not known_map:
            raise ValueError("horizontal must be the horizontal clearance of this known map")
        self.horizontal = horizontal
        self.params = pa
        self.strategy = pa.strategy
        self.model = SearchModel(known_map, grid, speeds,
                                 pa if pa.strategy == Strategy.DIVIDED else replace(pa, zone_m=None),
                                 clearance=clearance)
        self.grid = grid
        self.speeds = speeds or ActionSpeeds()
        self.safety_m = float(pa.safety_m)
        self.brake_m_s2 = float(pa.brake_m_s2)
        self.episodes_per_step = int(pa.episodes_per_step)
        self.time_budget_s = pa.time_budget_s
        self.ucb_c = float(pa.ucb_c)
        self.estimator = pa.estimator
        self.max_depth = int(pa.max_depth)
        self.share_confidence = float(pa.share_confidence)
        self.seed = int(pa.seed)
        self.n_particles = int(pa.n_particles)
        self._rng = np.random.default_rng([self.seed, 101])
        self._step = 0
        self._found = False
        self._explored: set[int] = set()
        self._last_action: Action | None = None
        self.last_stats: dict[str, float | int | str | None] = {}
        cells = self.model.target_cells
        w = grid.free_fraction[cells]
        if self.model.zone_m is not None:
            x0, y0, x1, y1 = self.model.zone_m
            c = grid.centers_m[cells]
            w = w * ((c[:, 0] >= x0) & (c[:, 0] <= x1) & (c[:, 1] >= y0) & (c[:, 1] <= y1))
        self.target_particles = self._rng.choice(cells, size=self.n_particles, p=w / w.sum()).astype(np.int64)
        self._sync_model()

    def uncertain_moves(self, pose: Pose, pose_sigma_m: float, carried: CarriedMotion | None = None) -> np.ndarray:
        r"""The search actions whose path, under the estimate's uncertainty, comes too close to the map.

        The model's states carry the pose on a lattice with a fixed manoeuvre noise; the real estimate may be far
        less certain (after open space, before the rangers fix it). Forward, from the estimate ``p_0`` along its
        nominal path ``p(s)`` (sampled every half voxel) and on by the braking distance ``u^2 / (2 a)`` at its
        speed ``u`` (the reference brakes from ``u`` when the next action stops the UAV: 0.21 m past the model's end
        at the paper's 0.8 m/s; seen: a UAV that braked into a door's jamb) is unsafe when::

            min_s c(p(s)) < min(d_c + k sigma, c(p_0)) - v / 2,      k = POSE_SIGMAS

        with ``c`` the map's horizontal clearance (:attr:`horizontal`: the obstacles within
        :data:`~companion.world.HORIZONTAL_SLAB_M` of the altitude, the ceiling and the floor left out, capped at
        :data:`UNCERTAIN_REACH_MAX_M`), ``sigma`` = ``pose_sigma_m`` and ``v`` the voxel: a UAV ``k`` sigma off its
        estimate would meet the reflex's zone on the way. With the 3-D clearance, 0.4 m below scenario one's 3 m
        ceiling ``c`` was never above 0.4 m, and a UAV whose estimate was 0.36 m uncertain (0.5 m off) flew a
        Forward 0.7 m from a pillar's corner and met the pillar. The ``c(p_0)`` term lets a UAV that is already
        that close move along or away from the map (only getting closer is refused); turns and Hover are always
        legal here (:meth:`unsafe_hold` has their own rule), so an uncertain UAV can look around until the rangers fix
        its pose.

        Go-up and Go-down (with their braking) are unsafe when, at an altitude on the way, the horizontal disc of
        radius ``min(d_c + k sigma, c_cap)`` around the estimate meets the map where it does not at the current
        altitude (:meth:`_disc_meets_new_layer`): the altitude is exact (the down laser), but a descent beside a low
        wall or a climb beside a lintel brings the uncertain horizontal position into that wall's layer (seen: a
        UAV 0.35 m off its estimate drifted over the 2.5 m office wall at 2.6 m and met its top when the policy
        descended 0.4 m from it).

        The motion the airframe carries into the move (``carried``, world offsets from the estimate: where the move
        starts, the reference's lead over the airframe, and where the airframe stops when the move stops it,
        :meth:`companion.tracking.PlanTracker.carried`) counts: Forward's rule holds from the estimate to the
        start and from there along the move shifted by the lead, and Go-up and Go-down check the disc at the stop
        as well (seen: a Go-up chosen at 1.06 m/s towards a door; 0.5 m on, at 2.5 m, the UAV met the door's 2.4 m
        lintel).

        Returns
        -------
        ndarray of bool, shape (len(SEARCH_ACTIONS),)
        """
        out = np.zeros(len(SEARCH_ACTIONS), bool)
        if pose_sigma_m <= 0.0 or self.safety_m <= 0.0:
            return out
        clearance = self.horizontal
        v = clearance.voxel_m
        a = np.array([pose.x_m, pose.y_m, pose.z_m])
        c0 = float(clearance.at(a[None, :])[0])
        reach_m = self._reach_m(pose_sigma_m)
        carried = carried or CarriedMotion()
        lead = np.array([*carried.start_xy_m, 0.0])
        stop = a + np.array([*carried.stop_xy_m, 0.0])
        centres = (a, stop) if float(np.hypot(*carried.stop_xy_m)) >= v / 2.0 else (a,)
        for i, action in enumerate(SEARCH_ACTIONS):
            if action not in _MOVES:
                continue
            end = braked_end_m(pose, apply_action(pose, action, self.speeds), self.speeds.t_f_s, self.brake_m_s2)
            if end is None:
                continue
            if action is Action.FORWARD:
                least = min(clearance.segment_min(a, a + lead), clearance.segment_min(a + lead, end + lead))
                out[i] = least < min(reach_m, c0) - v / 2.0
            else:
                out[i] = any(self._disc_meets_new_layer(p, float(end[2]), reach_m) for p in centres)
        return out

    def unsafe_hold(self, pose: Pose, pose_sigma_m: float, carried: CarriedMotion | None = None) -> bool:
        r"""Whether the UAV may not hold its horizontal position (turn, hover, climb or descend) where it is.

        Forward is checked along its path (:meth:`uncertain_moves`); a hold is a manoeuvre too. For a second the
        airframe holds its odometry, which drifts unseen (0.2 m per sqrt(s); the localiser sees it only where a
        beam meets the map) and catches up with its reference. Seen: of 22 scenario-two collisions in the search, the
        last policy action was a hold in every one but one, 14 of them decided where the estimate's clearance was
        below ``d_c + 2 sigma`` (the east door's jamb 0.29 m from a converged estimate, sigma 0.05 m, during a
        Go-up). So a hold is unsafe when, at the estimate or where the airframe stops (``carried``)::

            min(c(p_0), c(p_stop)) < min(d_c + k sigma + e, c_cap) - v / 2,     sigma <= HOLD_SIGMA_MAX_M

        with the notation of :meth:`uncertain_moves` and ``e`` = :data:`HOLD_CREEP_M`, what the airframe creeps over
        the hold. A less certain estimate may hold: its turns let the rangers
        fix it, and its clearance says little.
        """
        reach_m = self._hold_reach_m(pose_sigma_m)
        return reach_m > 0.0 and self._held_clearance_m(pose, carried or CarriedMotion()) < reach_m

    def _held_clearance_m(self, pose: Pose, carried: CarriedMotion) -> float:
        """The least horizontal clearance of a hold: at the estimate and at the braked stop it carries, m."""
        a = np.array([pose.x_m, pose.y_m, pose.z_m])
        stop = a + np.array([*carried.stop_xy_m, 0.0])
        return float(self.horizontal.at(np.stack([a, stop])).min())

    def _hold_reach_m(self, pose_sigma_m: float) -> float:
        """The clearance a hold must have, ``min(d_c + k sigma + e, c_cap) - v / 2`` (:meth:`unsafe_hold`), m; 0 when
        the rule does not apply (no uncertainty given, no d_c, or an estimate less certain than
        :data:`HOLD_SIGMA_MAX_M`)."""
        if pose_sigma_m <= 0.0 or self.safety_m <= 0.0 or pose_sigma_m > HOLD_SIGMA_MAX_M:
            return 0.0
        clearance = self.horizontal
        return min(self._reach_m(pose_sigma_m) + HOLD_CREEP_M, clearance.cap_m) - clearance.voxel_m / 2.0

    def escape(self, pose: Pose, pose_sigma_m: float, carried: CarriedMotion | None = None) -> Action | None:
        """The move off a position the UAV may not hold when no search action is legal (:meth:`unsafe_hold`): of
        :data:`ESCAPES`, flown from where the next action starts (the reference's lead, ``carried``), the one whose
        braked end has the most clearance, if that is more than the hold has and the path never comes closer than
        the hold is. None when none does (the UAV then holds as before)."""
        carried = carried or CarriedMotion()
        clearance = self.horizontal
        v = clearance.voxel_m
        a = np.array([pose.x_m, pose.y_m, pose.z_m])
        lead = np.array([*carried.start_xy_m, 0.0])
        held = self._held_clearance_m(pose, carried)
        to_lead_m = clearance.segment_min(a, a + lead)
        best, best_m = None, held + v
        for action in ESCAPES:
            end = braked_end_m(pose, apply_action(pose, action, self.speeds), self.speeds.t_f_s, self.brake_m_s2)
            path_m = min(to_lead_m, clearance.segment_min(a + lead, end + lead))
            end_m = float(clearance.at((end + lead)[None, :])[0])
            if path_m >= held - v / 2.0 and end_m > best_m:
                best, best_m = action, end_m
        return best

    def _reach_m(self, pose_sigma_m: float) -> float:
        """The clearance a move must keep under the estimate's uncertainty, ``min(d_c + k sigma, c_cap)``, m."""
        return min(self.safety_m + POSE_SIGMAS * pose_sigma_m, self.horizontal.cap_m)

    def _tree_forward_margin(self, pose_sigma_m: float) -> None:
        """Hand the root's Forward rule to the tree (:meth:`SearchModel.set_forward_margin`): the clearance
        ``min(d_c + k sigma, c_cap) - v / 2`` over the move and its braking ``u^2 / (2 a)``. With the tree's own
        ``r_hit`` (0.2 m) and no braking, the tree planned on Forwards the next root refused, and the UAV turned
        left and right in front of a wall (scenario two: 15 % of all steps were such turn reversals, 62 % of them
        with Forward refused)."""
        m = self.model
        if pose_sigma_m <= 0.0 or self.safety_m <= 0.0:
            m.set_forward_margin()
            return
        origin = Pose(0.0, 0.0, 0.0, 0.0)
        braked = braked_end_m(origin, apply_action(origin, Action.FORWARD, self.speeds), self.speeds.t_f_s,
                              self.brake_m_s2)
        m.set_forward_margin(self._reach_m(pose_sigma_m) - self.horizontal.voxel_m / 2.0, float(np.hypot(*braked[:2])))

    def _disc_meets_new_layer(self, p_m: np.ndarray, z_end_m: float, radius_m: float) -> bool:
        """Whether the horizontal disc of ``radius_m`` around ``p_m`` (shape (3,)) meets the map at some altitude
        between ``p_m``'s and ``z_end_m`` (every voxel) at a point it does not already meet across ``p_m``'s
        altitude: the disc sampled on rings of :data:`_DISC_RINGS` fractions of the radius, :data:`_DISC_POINTS`
        points each.

        A point counts as already met only when the map holds it both at the current altitude ``z_0`` and one
        voxel against the move (``z_0 + v`` for a descent, ``z_0 - v`` for a climb): an obstacle that spans the
        UAV's altitude, which the horizontal check and the rangers deal with. An obstacle whose top (or underside)
        lies in the current voxel layer is new: seen, a UAV at 2.49 m, in the top layer of the 2.5 m office wall,
        descended onto it.
        """
        known_map = self.model.known_map
        v = known_map.voxel_m
        rings = np.asarray(_DISC_RINGS) * radius_m
        a = np.linspace(0.0, 2.0 * np.pi, _DISC_POINTS, endpoint=False)
        xy = np.concatenate([np.stack([p_m[0] + r * np.cos(a), p_m[1] + r * np.sin(a)], axis=1) for r in rings])
        steps = max(1, int(np.ceil(abs(z_end_m - p_m[2]) / v)))
        behind_m = p_m[2] - np.sign(z_end_m - p_m[2]) * v
        z = np.concatenate([[behind_m], np.linspace(p_m[2], z_end_m, steps + 1)])  # (L + 1,): behind, z_0, ...
        pts = np.concatenate([np.column_stack([xy, np.full(len(xy), zk)]) for zk in z])
        occ = known_map.is_occupied(pts).reshape(len(z), len(xy))
        return bool((occ[2:] & ~(occ[0] & occ[1])).any())

    # ---- Policy protocol ---------------------------------------------------------------------------
    @property
    def done(self) -> bool:
        """True after a detection (the mission then lands)."""
        return self._found

    def decide(self, pose: Pose, pose_sigma_m: float = 0.0, carried: CarriedMotion | None = None) -> Action:
        """Plan from ``pose`` (world ENU estimate, its largest position standard deviation ``pose_sigma_m``, the
        airframe carrying ``carried``) and the current target belief; return a search action, or an escape
        (:meth:`escape`). Moves :meth:`uncertain_moves` calls unsafe are illegal at the root, and so are the holds
        where :meth:`unsafe_hold` says the UAV may not hold; when that leaves no legal action, the UAV escapes."""
        t0 = time.perf_counter()
        if self._found:
            return Action.HOVER
        m = self.model
        cell0 = int(m.target_particles[0])
        m.root_state = m.encode(pose.x_m, pose.y_m, pose.z_m, pose.yaw_rad, cell0)
        self._tree_forward_margin(pose_sigma_m)
        m.set_hold_margin(self._hold_reach_m(pose_sigma_m))
        unsafe = self.uncertain_moves(pose, pose_sigma_m, carried)
        moves_only = unsafe.copy()
        holds_unsafe = self.unsafe_hold(pose, pose_sigma_m, carried)
        if holds_unsafe:
            unsafe[[SEARCH_ACTIONS.index(h) for h in _HOLDS]] = True
        solver = self._solve(unsafe, t0)
        a = solver.best_action()
        escape = None
        if a < 0 and holds_unsafe:
            escape = self.escape(pose, pose_sigma_m, carried)
            if escape is None:  # nowhere better to go: hold as before
                unsafe = moves_only
                solver = self._solve(unsafe, t0)
                a = solver.best_action()
        a = 3 if a < 0 else a  # no belief: hover
        q = solver.action_values()
        st = solver.statistics()
        self._step += 1
        forbidden = [SEARCH_ACTIONS[i].value for i in np.flatnonzero(unsafe)]
        self._last_action = escape or SEARCH_ACTIONS[a]
        self.last_stats = {
            "step": self._step,
            "action": self._last_action.value,
            "value": float(q[a]) if np.isfinite(q[a]) and escape is None else None,
            "q": [float(v) if np.isfinite(v) else None for v in q],
            "visits": [int(v) for v in solver.action_visits()],
            "episodes": int(st["last_episodes"]),
            "episodes_per_s": float(st["episodes_per_s"]),
            "nodes": int(st["nodes"]),
            "entries": int(st["entries"]),
            "depth": _tree_depth(solver),
            "time_s": time.perf_counter() - t0,
            "tree_bytes": int(st["tree_bytes"]),
            "peak_rss_bytes": int(st["peak_rss_bytes"]),
            "belief_cells": int(np.unique(self.target_particles).size),
            "explored_cells": len(self._explored),
            "strategy": self.strategy,
            "pose_sigma_m": float(pose_sigma_m),
            "forbidden": forbidden,
            "escape": escape is not None,
        }
        return self._last_action

    def _solve(self, forbidden: np.ndarray, t0: float) -> ABTSolver:
        """A tree from the model's root state with ``forbidden`` (shape (n_actions,)) illegal at the root, improved
        on the budget (episodes, or the time left since ``t0``)."""
        seed = int(np.random.SeedSequence([self.seed, self._step]).generate_state(1)[0] >> 1)
        capacity = {"capacity": TIMED_CAPACITY_NODES} if self.time_budget_s is not None else {}
        solver = ABTSolver(self.model, seed=seed, ucb_c=self.ucb_c, max_depth=self.max_depth,
                           min_particles=self.n_particles, estimator=self.estimator, **capacity)
        if forbidden.any():
            solver.forbid_root_actions(forbidden)
        if self.time_budget_s is not None:
            left = self.time_budget_s - (time.perf_counter() - t0)
            solver.improve(time_s=max(left, 1e-3))
        else:
            solver.improve(episodes=self.episodes_per_step)
        return solver

    # ---- observations ------------------------------------------------------------------------------
    def observe(self, explored_cells_now: Iterable[int], detected: bool) -> None:
        """Update the belief after a step.

        Parameters
        ----------
        explored_cells_now : iterable of int
            All cells the UAV's own camera has explored so far (the mission's set; only the new ones
            matter).
        detected : bool
            The target was seen this step (the policy is then done).
        """
        if detected:
            self._found = True
            return
        now = {int(c) for c in explored_cells_now}
        new = now - self._explored
        self._explored |= new
        if new:  # nothing new: the belief and the heuristic field stay as they are
            self._remove(new, self.model.p_detect)
            self._sync_model(new)

    def apply_peer_cells(self, cells: Iterable[int]) -> int:
        """A peer explored ``cells`` (confirmed by the mesh): remove ``lambda`` of the particles in them.

        Only with strategy *informed*; the others have no peer information (returns 0).

        Returns
        -------
        int
            Particles removed (before resampling back to ``n_particles``).
        """
        if self.strategy != "informed":
            return 0
        cs = {int(c) for c in cells}
        removed = self._remove(cs, self.share_confidence)
        self._sync_model(cs)
        return removed

    def statistics(self) -> dict[str, float | int | str | None]:
        """Planner statistics of the last decision (for the flight log's planner step)."""
        return dict(self.last_stats)

    # ---- internals -----------------------------------------------------------------------------------
    def _remove(self, cells: set[int], fraction: float) -> int:
        r"""Remove ``round(fraction k_c)`` of the ``k_c`` particles of each cell, then resample to size.

        With ``fraction = p_d`` this is the Bayes update for a miss, ``b'(c) \propto (1 - p_d) b(c)``;
        with ``fraction = lambda`` the paper's shared-observation rule.
        """
        p = self.target_particles
        keep = np.ones(p.size, bool)
        for c in cells:
            idx = np.flatnonzero(p == c)
            k = round(fraction * idx.size)
            if k:
                keep[self._rng.choice(idx, size=k, replace=False)] = False
        removed = int((~keep).sum())
        if removed == 0:
            return 0
        kept = p[keep]
        if kept.size == 0:  # belief exhausted: back to uniform over what is not explored
            open_cells = self.model.target_cells[self.model.explored[self.model.target_cells] == 0]
            kept = open_cells if open_cells.size else self.model.target_cells
        self.target_particles = np.concatenate([kept, self._rng.choice(kept, size=removed)])
        return removed

    def _sync_model(self, explored_new: Iterable[int] = ()) -> None:
        """Write the explored cells, the particles and the heuristic field into the model."""
        m = self.model
        m.set_explored(explored_new)
        m.target_particles = self.target_particles
        belief = np.bincount(self.target_particles, minlength=self.grid.n_cells) / self.target_particles.size
        m.refresh(belief)


def _tree_depth(solver: ABTSolver) -> int:
    """Depth of the deepest belief node (root = 0)."""
    t = solver.tree
    n = int(t.meta[abt_tree.N_NODES])
    if n == 0:
        return 0
    depth = np.zeros(n, np.int64)
    par = t.nd_parent[:n]
    for i in range(1, n):  # parents precede children
        depth[i] = depth[par[i]] + 1 if par[i] >= 0 else 0
    return int(depth.max())
