"""``SearchParams``: the knobs of the search model and of its policy, each with its one default.

Built once from the companion's configuration (:meth:`SearchParams.from_config`) and handed to
:class:`~companion.planner.search.AbtPolicy`, which hands it on to its
:class:`~companion.planner.search.SearchModel`. The manoeuvre speeds are not here: they are
:class:`companion.actions.ActionSpeeds`, shared with the reflex and the lawnmower.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from companion.strategy import STRATEGIES, Strategy

if TYPE_CHECKING:
    from companion.config import CompanionConfig

__all__ = ["SearchParams"]


@dataclass(frozen=True)
class SearchParams:
    """The search model's and the policy's parameters (defaults: the configuration's, the paper's).

    Model (:class:`~companion.planner.search.SearchModel`)
    ------------------------------------------------------
    reward_option : {'A', 'B'}
        ``planner.reward_option``: row set of the paper's reward table.
    discount : float
        ``planner.discount`` (gamma).
    min_altitude_m, max_altitude_m : float
        ``mission.*``: the altitude band; the levels are ``min + k v_z t_f`` up to ``max``.
    search_altitude_m : float
        ``mission.search_altitude_m`` (recorded; the heuristic has a field per altitude level).
    hfov_deg, aspect : float
        ``camera.hfov_deg`` and ``camera.width_px / camera.height_px``.
    lattice_m : float
        Position lattice step ``q``.
    yaw_step_deg : float
        Yaw bin; must divide ``v_psi t_f``.
    sigma_xy_m, sigma_yaw_deg : float
        Pose noise per manoeuvre (paper: 0.2 m, 5 deg).
    p_detect, z_good_m : float
        Detection probability inside the footprint and the altitude above which it falls.
    uav_radius_m : float
        Collision distance ``r``: a move that comes closer than this to the known map is a hit (0.2 m, about the
        frame's half-size; see :mod:`.model`).
    collision_margin_m : float, optional
        Half-side ``m`` of the square of poses around a lattice point over which its clearance is the least
        (None: ``lattice_m / 2``, every pose that snaps onto it).
    zone_m : (x0, y0, x1, y1), optional
        The assigned zone (strategy *divided*, e.g. :func:`.model.divided_zone`); leaving it is "out of flying
        zone". The policy hands it to the model only under strategy *divided*.

    Policy (:class:`~companion.planner.search.AbtPolicy`)
    -----------------------------------------------------
    strategy : {'independent', 'divided', 'informed'}
        ``planner.strategy``.
    share_confidence : float
        ``planner.share_confidence`` (lambda).
    episodes_per_step : int
        ``planner.episodes_per_step`` (used when ``time_budget_s`` is None).
    time_budget_s : float, optional
        ``planner.time_budget_s`` in realtime; None for the episode budget (lockstep).
    ucb_c : float
        ``planner.ucb_c`` (30 suits values near 1000; see :mod:`benchmarks.bench_search`).
    estimator : {'max', 'mean'}
        The solver's value estimator (see :class:`~companion.planner.search.AbtPolicy`).
    max_depth : int
        ``planner.max_depth``.
    n_particles : int
        Size of the target particle set and of each root belief.
    safety_m : float
        The avoidance reflex's horizontal safety distance d_c, m (:meth:`AbtPolicy.uncertain_moves`); 0 turns the
        root check off.
    brake_m_s2 : float
        The reference's deceleration when an action stops the UAV (``mission.brake_m_s2``), m/s^2: the root check
        extends a move by its braking distance.
    seed : int
        ``mission.seed``.
    """

    # model
    reward_option: str = "A"
    discount: float = 0.95
    min_altitude_m: float = 0.5
    max_altitude_m: float = 2.5
    search_altitude_m: float = 1.5
    hfov_deg: float = 70.0
    aspect: float = 4.0 / 3.0
    lattice_m: float = 0.1
    yaw_step_deg: float = 5.0
    sigma_xy_m: float = 0.2
    sigma_yaw_deg: float = 5.0
    p_detect: float = 0.95
    z_good_m: float = 3.5
    uav_radius_m: float = 0.2
    collision_margin_m: float | None = None
    zone_m: tuple[float, float, float, float] | None = None
    # policy
    strategy: str = "independent"
    share_confidence: float = 0.9
    episodes_per_step: int = 2000
    time_budget_s: float | None = None
    ucb_c: float = 30.0
    estimator: str = "max"
    max_depth: int = 90
    n_particles: int = 1000
    safety_m: float = 0.3
    brake_m_s2: float = 1.5
    seed: int = 0

    def __post_init__(self) -> None:
        if self.zone_m is not None:
            object.__setattr__(self, "zone_m", tuple(float(v) for v in self.zone_m))
        if self.strategy not in STRATEGIES:
            raise ValueError(f"strategy must be one of {STRATEGIES}, got {self.strategy!r}")
        if self.strategy == Strategy.DIVIDED and self.zone_m is None:
            raise ValueError("strategy 'divided' needs zone_m")

    @classmethod
    def from_config(cls, cfg: CompanionConfig, *, zone_m: Sequence[float] | None = None) -> SearchParams:
        """The parameters of ``[planner]``, ``[mission]`` and ``[camera]``; the rest keep their defaults.

        ``zone_m`` is the UAV's zone under strategy *divided* (it depends on the grid, which the configuration
        only names). The budget is ``planner.time_budget_s``; a lockstep mission replaces it with None.
        """
        pl, m, cam = cfg.planner, cfg.mission, cfg.camera
        return cls(reward_option=pl.reward_option, discount=pl.discount, min_altitude_m=m.min_altitude_m,
                   max_altitude_m=m.max_altitude_m, search_altitude_m=m.search_altitude_m, hfov_deg=cam.hfov_deg,
                   aspect=cam.width_px / cam.height_px, zone_m=zone_m, strategy=pl.strategy,
                   share_confidence=pl.share_confidence, episodes_per_step=pl.episodes_per_step,
                   time_budget_s=pl.time_budget_s, ucb_c=pl.ucb_c, max_depth=pl.max_depth, safety_m=m.d_c_m[0],
                   brake_m_s2=m.brake_m_s2, seed=m.seed)
