"""The mission clock: lockstep with the simulator, or the wall clock.

In lockstep (the harness, docs/LOCKSTEP.md) the companion commits each step to the simulator, the mission time is
the simulated time of the telemetry, and a step ends once its last samples (and, when the mission looks, its
camera frame) are in, so that the same seed flies the same mission. Otherwise the mission time is the wall
clock and a step is a period of it. The same mission code runs on both: the clock is probed at start-up by
committing a first step, which a harness in lockstep accepts and a real PX4 (or the harness in realtime) does not.

A lockstep step that goes on without its telemetry or frame after :data:`LOCKSTEP_WAIT_S` of wall time is a fault
of the kind :data:`companion.flightlog.FAULT_LOCKSTEP_WAIT`: the step may then differ between runs, which makes
the mission unrepeatable (the harness marks it invalid).
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Awaitable, Callable, Sequence
from typing import Protocol

from companion.flightlog import FAULT_LOCKSTEP_WAIT
from companion.link import AttitudeSample, LinkError, OdometrySample, RangerSample
from companion.protocol import ATTITUDE_HZ, ODOMETRY_HZ, RANGER_HZ
from companion.vision import Camera, Frame

__all__ = ["LOCKSTEP_WAIT_S", "MissionClock", "SampleQueues", "StepLink"]
#: Lockstep: wall seconds to wait for a step's telemetry or camera frame before going on without it (a fault:
#: the step may then differ between runs).
LOCKSTEP_WAIT_S = 5.0


class SampleQueues(Protocol):
    """The link's queues of telemetry samples not yet drained, oldest first."""

    odometry: Sequence[OdometrySample]
    attitude: Sequence[AttitudeSample]
    rangers: Sequence[RangerSample]


class StepLink(Protocol):
    """What the clock needs of the autopilot link (:class:`companion.link.MavsdkLink`)."""

    q: SampleQueues

    async def commit_step(self, duration_s: float, seq: int) -> bool: ...

    def link_alive(self, timeout_s: float) -> bool: ...


class MissionClock:
    """The mission time and the steps that advance it.

    Parameters
    ----------
    fault : callable(kind, detail)
        Reports a fault (a lockstep wait run past).

    Attributes
    ----------
    lockstep : bool
        The simulator's clock runs (after :meth:`probe`); else the wall clock.
    started : bool
        The first step is committed (lockstep) or the wall clock runs (:meth:`start`).
    t_s : float
        The mission time, s: in lockstep the latest telemetry sample's (:meth:`sample_at`), else the wall time
        since :meth:`start` (:meth:`read_wall`).
    sim_s : float
        Lockstep: the simulated time at the end of the last committed step, s.
    """

    def __init__(self, fault: Callable[[str, str], object]) -> None:
        self.lockstep = False
        self.started = False
        self.t_s = 0.0
        self.sim_s = 0.0
        self._fault = fault
        self._seq = 0
        self._next_wall = self._t0_wall = 0.0

    async def probe(self, link: StepLink, mode: str, t_f_s: float) -> bool:
        """Which clock runs (``clock.mode``): never lockstep in ``realtime``; else lockstep when the autopilot
        accepts a first committed step of ``t_f_s``. Returns :attr:`lockstep`."""
        if mode == "realtime":
            self.lockstep = False
        else:
            self._seq += 1
            self.lockstep = await link.commit_step(t_f_s, self._seq)
            self.sim_s = t_f_s
        return self.lockstep

    def start(self) -> None:
        """The clock runs from now (the wall clock's origin)."""
        self.started = True
        self._next_wall = self._t0_wall = time.monotonic()

    async def advance(self, link: StepLink, dt_s: float, link_loss_timeout_s: float,
                      on_link_lost: Callable[[str], Awaitable[None]]) -> None:
        """One step of ``dt_s``: commit it and wait for its telemetry (lockstep), or wait for its end (realtime).

        A link that fails the commit (lockstep) or whose telemetry stopped for ``link_loss_timeout_s`` (realtime)
        is handed to ``on_link_lost(detail)``, which raises to end the mission or returns once the link is back.
        """
        if self.lockstep:
            self._seq += 1
            try:
                await link.commit_step(dt_s, self._seq)
            except LinkError as err:
                await on_link_lost(str(err))
            self.sim_s += dt_s
            await self.telemetry_until(link.q, self.sim_s)
        else:
            self._next_wall = max(self._next_wall + dt_s, time.monotonic() - dt_s)  # late: no burst of missed steps
            await asyncio.sleep(max(0.0, self._next_wall - time.monotonic()))
            if not link.link_alive(link_loss_timeout_s):
                await on_link_lost("no telemetry")
                self._next_wall = time.monotonic()  # the clock goes on from now, not from before the loss

    def sample_at(self, t_s: float) -> None:
        """A telemetry sample of simulated time ``t_s`` is fused: in lockstep the mission time follows it."""
        if self.lockstep:
            self.t_s = max(self.t_s, t_s)

    def read_wall(self) -> None:
        """Realtime: the mission time is the wall time since :meth:`start`."""
        if not self.lockstep:
            self.t_s = time.monotonic() - self._t0_wall

    async def telemetry_until(self, q: SampleQueues, t_s: float) -> None:
        """Lockstep: wait until the step's last odometry, attitude and ranger samples are all in ``q``.

        MAVSDK hands each stream and the step's ACK to Python through separate subscriptions, so the ACK
        can overtake the last samples of any stream; fusing a step only once every stream's last sample is
        there keeps a seed's mission the same. The harness sends odometry and attitude at
        :data:`~companion.protocol.ODOMETRY_HZ` and :data:`~companion.protocol.ATTITUDE_HZ` and the rangers at
        :data:`~companion.protocol.RANGER_HZ` of simulated time. A wall-time limit (:data:`LOCKSTEP_WAIT_S`)
        guards against a harness that stopped sending; running past it is a fault (the step may then differ between
        runs). What arrived is checked once more at the limit, so a process stopped while it waited is not a fault by
        itself.
        """
        deadline = time.monotonic() + LOCKSTEP_WAIT_S
        while True:
            odom_in = bool(q.odometry) and q.odometry[-1].t_s > t_s - 1.0 / ODOMETRY_HZ - 0.005  # the last one
            att_in = bool(q.attitude) and q.attitude[-1].t_s > t_s - 1.0 / ATTITUDE_HZ - 0.005
            rangers_in = len(q.rangers) >= 6 and q.rangers[-6].t_s == q.rangers[-1].t_s > t_s - 1.0 / RANGER_HZ - 0.005
            if odom_in and att_in and rangers_in:
                return
            if time.monotonic() >= deadline:
                break
            await asyncio.sleep(0.0005)
        missing = [name for name, arrived in (("odometry", odom_in), ("attitude", att_in), ("rangers", rangers_in))
                   if not arrived]
        self._fault(FAULT_LOCKSTEP_WAIT, f"step ending at t={t_s:.2f} s ran past its telemetry wait "
                    f"({LOCKSTEP_WAIT_S:g} s): {', '.join(missing)} incomplete")

    def frame(self, camera: Camera) -> Frame | None:
        """The newest camera frame. In lockstep, the one the harness rendered at the end of the step just
        simulated (waiting up to :data:`LOCKSTEP_WAIT_S` for it, else a fault and the newest older one), so that the
        same seed sees the same frames."""
        if not self.lockstep:
            return camera.read(timeout_s=0.0)
        frame, deadline = None, time.monotonic() + LOCKSTEP_WAIT_S
        while True:
            newer = camera.read(timeout_s=max(0.0, deadline - time.monotonic()))
            frame = newer or frame
            if frame is not None and frame.t_s >= self.sim_s - 0.05:
                return frame
            if time.monotonic() >= deadline:
                break
        self._fault(FAULT_LOCKSTEP_WAIT, f"step ending at t={self.sim_s:.2f} s ran past its camera wait "
                    f"({LOCKSTEP_WAIT_S:g} s): no frame of the step")
        return frame
