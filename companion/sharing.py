"""This UAV's side of the mesh (``mesh.enabled``): what it shares with its peers and what it takes from them.

After each step the companion polls the peers' messages and, every t_f, publishes its explored cells, its position
and the target status (a detection at once, when it is made: the link repeats it until every live peer has
acknowledged it). Every strategy reports a detection and avoids peers (:mod:`companion.reflex`); only *informed*
feeds the peers' confirmed cells to the planner's belief, and relays them in its own messages.
"""

from __future__ import annotations

from typing import NamedTuple

from companion.config import CompanionConfig
from companion.flightlog import FlightLog
from companion.mesh_link import MeshLink
from companion.policy import Policy
from companion.strategy import Strategy

__all__ = ["Observation", "Sharing"]


class Observation(NamedTuple):
    """What this UAV publishes: the cells its camera has seen (and the latest of them), its position estimate at the
    autopilot's altitude (m), and where it found the target (None: not found by this UAV)."""

    explored: set[int]
    latest_cell: int | None
    x_m: float
    y_m: float
    altitude_m: float
    target_xy_m: tuple[float, float] | None


class Sharing:
    """The mesh link of one UAV (None: it searches alone) and the peers' cells it has applied.

    Parameters
    ----------
    cfg : CompanionConfig
        ``uav.index``, ``planner.strategy`` and ``mission.t_f_s``.

    Attributes
    ----------
    mesh : MeshLink or None
        Set once the mission has opened it.
    team_cells : set of int
        The peers' confirmed cells applied to the planner's belief (strategy informed).
    """

    def __init__(self, cfg: CompanionConfig) -> None:
        self.mesh: MeshLink | None = None
        self.team_cells: set[int] = set()
        self._own_id = cfg.uav.index
        self._informed = cfg.planner.strategy == Strategy.INFORMED
        self._t_f_s = cfg.mission.t_f_s
        self._next_publish_s = 0.0

    def after_step(self, t_s: float, obs: Observation, policy: Policy | None, flog: FlightLog) -> None:
        """Read the peers' messages, apply what they confirmed to ``policy`` (None: before take-off, the cells wait
        in :attr:`team_cells`), publish ``obs`` every t_f."""
        if self.mesh is None:
            return
        self.mesh.poll()
        for cells in self.mesh.take_confirmed().values():
            if self._informed:
                new = set(cells) - self.team_cells - obs.explored
                self.team_cells |= new
                if new and policy is not None:
                    policy.apply_peer_cells(new)
        if t_s >= self._next_publish_s - 1e-9:
            self.publish(obs)
            self.log(flog, t_s)
            self._next_publish_s = t_s + self._t_f_s

    def publish(self, obs: Observation) -> None:
        """Publish ``obs``, with the team's cells when informed."""
        if self.mesh is None:
            return
        found = obs.target_xy_m is not None
        latest = obs.latest_cell
        message = self.mesh.make_message(
            explored=frozenset(obs.explored | self.team_cells), target_detected=found,
            target_x_m=obs.target_xy_m[0] if found else 0.0, target_y_m=obs.target_xy_m[1] if found else 0.0,
            detector_id=self._own_id if found else None, latest_cell=latest,
            explorer_id=None if latest is None else self._own_id,
            x_m=obs.x_m, y_m=obs.y_m, altitude_m=obs.altitude_m)
        self.mesh.publish(message)

    def log(self, flog: FlightLog, t_s: float) -> None:
        """The mesh's counters and peer table into the flight log."""
        mesh = self.mesh
        assert mesh is not None
        flog.mesh(t_s, {
            "counters": mesh.counters.as_dict(),
            "peers": {str(pid): {"live": p.live, "last_heard_s": p.last_heard_s, "messages": p.messages}
                      for pid, p in mesh.peers().items()},
            "applied_cells": len(self.team_cells), "team_detection": mesh.team_detection})

    def peer_detection(self) -> tuple[int, float, float] | None:
        """A peer's detection heard over the mesh (its id and the target's x, y, m); None without one."""
        det = self.mesh.team_detection if self.mesh is not None else None
        return None if det is None or det[0] == self._own_id else det
