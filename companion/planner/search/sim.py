"""The search model's own abstract simulator: a truth pose flown with the paper's noise, a fixed target.

Each step ``t_f``: the policy decides from the truth pose (perfect localisation: the noise is in the
flight, not in the estimate), the action's pose change is applied with Eq. (3)-(4) of the paper
(``x_w, y_w ~ N(0, 0.2 m)``, ``psi_w ~ N(0, 5 deg)``, continuous, not on the lattice), then the camera
footprint at the new pose marks the searchable cells whose centres it covers as explored, and a target
in the footprint is detected with ``p_d(z)``. A move that would bring the UAV within ``uav_radius_m`` of
the known map is stopped by the reflex (the UAV stays, a near-collision is counted), as is a move out of
the altitude band or the hall. The reflex test is :meth:`KnownMap.segment_free` (sampled every half voxel)
on the model's :class:`~companion.world.LevelClearance`, equal to the map's field up to its cap, so the whole
3-D clearance field is never built (scenario two: peak RSS 233 MB, was 315).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from companion.actions import Action, Pose, apply_action
from companion.frames import wrap_pi

from .model import SearchModel
from .params import SearchParams

__all__ = ["AbstractSearchSim", "SimResult", "run_episode"]


@dataclass
class SimResult:
    """Outcome of one simulated search.

    Attributes
    ----------
    found : bool
    time_s : float
        Time of the detection (or of the end).
    steps : int
    blocked : int
        Moves stopped by the reflex.
    explored : int
        Cells explored.
    actions : dict
        Count per action name.
    """

    found: bool
    time_s: float
    steps: int
    blocked: int
    explored: int
    actions: dict[str, int] = field(default_factory=dict)


class AbstractSearchSim:
    """Abstract world of the search model.

    Parameters
    ----------
    model : SearchModel
        Geometry, speeds, camera and detection model (the truth uses the same ones).
    start : Pose
        Start pose (at the search altitude).
    target_xy_m : (float, float)
        The target's position.
    seed : int
    sigma_xy_m, sigma_yaw_deg : float
        Flight noise per manoeuvre (default the model's default, :class:`.SearchParams`).
    uav_radius_m : float
        Reflex distance (default the model's default collision radius).
    """

    def __init__(self, model: SearchModel, start: Pose, target_xy_m: tuple[float, float], seed: int = 0,
                 sigma_xy_m: float = SearchParams.sigma_xy_m, sigma_yaw_deg: float = SearchParams.sigma_yaw_deg,
                 uav_radius_m: float = SearchParams.uav_radius_m) -> None:
        self.model = model
        self.pose = start
        self.target_xy_m = (float(target_xy_m[0]), float(target_xy_m[1]))
        self.rng = np.random.default_rng([int(seed), 3])
        self.sigma_xy_m, self.sigma_yaw = sigma_xy_m, math.radians(sigma_yaw_deg)
        self.uav_radius_m = uav_radius_m
        self.explored: set[int] = set()
        self.blocked = 0
        self.t_s = 0.0
        self._look()

    def _look(self) -> bool:
        p, m = self.pose, self.model
        self.explored |= {int(c) for c in m.footprint_cells(p.x_m, p.y_m, p.z_m, p.yaw_rad)}
        if m.in_footprint(p.x_m, p.y_m, p.z_m, p.yaw_rad, *self.target_xy_m):
            return bool(self.rng.random() < m.p_detect_at(p.z_m))
        return False

    def step(self, action: Action) -> bool:
        """Fly ``action`` for one ``t_f``; return whether the target was detected."""
        m, p = self.model, self.pose
        aim = apply_action(p, action, m.speeds)
        psi_w = self.rng.normal(0.0, self.sigma_yaw)
        x_w, y_w = self.rng.normal(0.0, self.sigma_xy_m, size=2)
        c, s = math.cos(p.yaw_rad + psi_w), math.sin(p.yaw_rad + psi_w)
        fwd = m.speeds.forward_m if action is Action.FORWARD else 0.0
        # Eq. (3)-(4): P(t+1) = P(t) + T_r(psi + psi_w) (V_m dt + P_w)
        new = Pose(p.x_m + c * (fwd + x_w) - s * y_w, p.y_m + s * (fwd + x_w) + c * y_w, aim.z_m,
                   wrap_pi(aim.yaw_rad + psi_w))
        self.t_s += m.speeds.t_f_s
        z_ok = m.z_levels[0] - 1e-6 <= new.z_m <= m.z_levels[-1] + 1e-6
        if not z_ok or not self._segment_free((p.x_m, p.y_m, new.z_m), (new.x_m, new.y_m, new.z_m)):
            self.blocked += 1
            new = Pose(p.x_m, p.y_m, p.z_m, new.yaw_rad)
        self.pose = new
        return self._look()

    def _segment_free(self, a: tuple[float, float, float], b: tuple[float, float, float]) -> bool:
        """The reflex test: :meth:`KnownMap.segment_free` with the reflex radius.

        With a radius up to its cap it uses the model's :class:`~companion.world.LevelClearance` (equal to the
        full field there), so the map's whole 3-D clearance field is never built.
        """
        lc = self.model.clearance
        if 0.0 < self.uav_radius_m <= lc.cap_m:
            return lc.segment_free(a, b, self.uav_radius_m)
        return self.model.known_map.segment_free(a, b, radius_m=self.uav_radius_m)


def run_episode(policy, sim: AbstractSearchSim, t_max_s: float = 600.0, observe: bool = True) -> SimResult:
    """Fly ``policy`` in ``sim`` until detection or ``t_max_s``.

    ``policy.observe(explored, detected)`` is called after each step when the policy has it.
    """
    counts: dict[str, int] = {}
    steps = 0
    obs_fn = getattr(policy, "observe", None) if observe else None
    if obs_fn is not None:
        obs_fn(sim.explored, False)
    while sim.t_s < t_max_s:
        a = policy.decide(sim.pose)
        counts[a.value] = counts.get(a.value, 0) + 1
        found = sim.step(a)
        steps += 1
        if obs_fn is not None:
            obs_fn(sim.explored, found)
        if found:
            return SimResult(True, sim.t_s, steps, sim.blocked, len(sim.explored), counts)
    return SimResult(False, sim.t_s, steps, sim.blocked, len(sim.explored), counts)
