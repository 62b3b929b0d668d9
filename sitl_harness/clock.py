"""Lockstep bookkeeping: who has committed which step, how far simulated time may advance.

Protocol (docs/LOCKSTEP.md): a companion commits a step with COMMAND_LONG MAV_CMD_USER_1 (31010),
param1 = step duration in simulated seconds, param2 = its step sequence number. The harness answers
IN_PROGRESS at once and ACCEPTED with result_param2 = seq when simulated time reaches the end of the step.
Simulated time advances only up to the earliest deadline among the UAVs still in the lockstep. A UAV
whose companion leaves the simulation waiting at its deadline for longer than ``step_timeout_s`` of wall
time is dropped: the others go on, and its autopilot meets a silent companion as PX4 would (offboard-loss
failsafe). Before its first commit the limit is ``join_timeout_s``, counted from the companion's "ready" (its
first heartbeat: a companion connects once its planner is built), so building the planner never counts; until
then the clock waits for it. A dropped participant that commits again rejoins; every drop and rejoin is kept
(:attr:`Lockstep.drops`, :attr:`Lockstep.rejoins`), since a mission with a rejoin went on without one of its
companions for a while and a seed no longer fixes it.

All times are integer ticks of the physics base step, so deadlines never drift.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

__all__ = ["Lockstep", "StepDone"]


@dataclass(frozen=True)
class StepDone:
    """A committed step that simulated time has completed: ACK ``seq`` ACCEPTED to UAV ``uav``."""

    uav: int
    seq: int


class Lockstep:
    """Commit table for ``n_uavs`` participants.

    Parameters
    ----------
    n_uavs : int
    dt_s : float
        Physics base step, s.
    step_timeout_s : float
        Wall seconds a participant may keep the simulation waiting at its deadline before it is dropped.
    join_timeout_s : float
        The same before its first commit, counted from the participant's "ready" (see :meth:`check_timeouts`).

    Attributes
    ----------
    drops : list of (int, int)
        (participant, tick) of every drop, in order.
    rejoins : list of (int, int)
        (participant, tick) of every commit of a dropped participant, in order.
    """

    def __init__(self, n_uavs: int, dt_s: float, step_timeout_s: float = 10.0, join_timeout_s: float = 60.0) -> None:
        self.dt_s = dt_s
        self.step_timeout_s = step_timeout_s
        self.join_timeout_s = join_timeout_s
        self.deadline = [0] * n_uavs
        self.active = [True] * n_uavs
        self.pending: list[int | None] = [None] * n_uavs
        self.last_seq: list[int | None] = [None] * n_uavs
        self.committed_once = [False] * n_uavs
        self.waiting_since: list[float | None] = [None] * n_uavs
        self.drops: list[tuple[int, int]] = []
        self.rejoins: list[tuple[int, int]] = []

    def commit(self, uav: int, duration_s: float, seq: int, now_tick: int) -> int:
        """Register a commit; return the step's deadline tick (a repeated seq is not counted twice)."""
        if self.pending[uav] == seq or (self.last_seq[uav] == seq and self.pending[uav] is None):
            return self.deadline[uav]
        ticks = max(1, round(duration_s / self.dt_s))
        base = self.deadline[uav] if self.active[uav] else now_tick
        if not self.active[uav]:
            self.rejoins.append((uav, now_tick))
        self.active[uav] = True
        self.deadline[uav] = max(base, now_tick) + ticks
        self.pending[uav] = seq
        self.last_seq[uav] = seq
        self.committed_once[uav] = True
        self.waiting_since[uav] = None
        return self.deadline[uav]

    def limit(self) -> float:
        """The tick simulated time may run up to (inf when nobody is in the lockstep)."""
        ticks = [d for d, a in zip(self.deadline, self.active, strict=True) if a]
        return min(ticks) if ticks else math.inf

    def accepts_input(self, uav: int, now_tick: int) -> bool:
        """True when a UAV's inputs apply now: it is out of the lockstep or the clock stands at its deadline."""
        return not self.active[uav] or now_tick >= self.deadline[uav]

    def completed(self, now_tick: int) -> list[StepDone]:
        """Steps finished at ``now_tick``; each is reported once."""
        done = []
        for uav, seq in enumerate(self.pending):
            if seq is not None and now_tick >= self.deadline[uav]:
                done.append(StepDone(uav, seq))
                self.pending[uav] = None
        return done

    def check_timeouts(self, now_tick: int, wall_s: float, gone: Sequence[bool] = (),
                       ready: Sequence[bool] = ()) -> list[int]:
        """Drop participants that hold the clock for too long; return the newly dropped.

        ``gone[uav]`` True (its companion's heartbeats have stopped: the process ended or died) drops a
        participant holding the clock at once, instead of after ``step_timeout_s``. ``ready[uav]`` False (its
        companion has not been heard yet) holds a participant's join time-out before its first commit: the
        clock waits for it (without ``ready``, every participant is ready from the start).
        """
        dropped = []
        for uav in range(len(self.deadline)):
            joining = not self.committed_once[uav] and uav < len(ready) and not ready[uav]
            if not self.active[uav] or now_tick < self.deadline[uav] or joining:
                self.waiting_since[uav] = None
                continue
            if self.waiting_since[uav] is None:
                self.waiting_since[uav] = wall_s
            limit = self.step_timeout_s if self.committed_once[uav] else self.join_timeout_s
            if wall_s - self.waiting_since[uav] > limit or (uav < len(gone) and gone[uav]):
                self.active[uav] = False
                self.waiting_since[uav] = None
                self.drops.append((uav, now_tick))
                dropped.append(uav)
        return dropped
