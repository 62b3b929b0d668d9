"""Commanding the autopilot in flight: the reference stream, the switch to OFFBOARD, a lost link and a disarm.

Every reference goes through the reference path (:mod:`companion.tracking`) and out as a local NED position
setpoint with its velocity feed-forward. PX4 accepts OFFBOARD only while setpoints stream, so the switch streams
the odometry pose first (the limiter at rest there) for ``autopilot.setpoint_stream_lead_s``, and retries a refusal
with backoff. A lost link is handled as ``autopilot.on_link_loss`` says: the mission ends, or waits up to
``autopilot.reconnect_wait_s`` for the telemetry to resume (the autopilot's own failsafe holds or lands meanwhile)
and, in realtime, switches to OFFBOARD again. A disarm in flight ends the mission (a crash). A fault that ends the
mission raises :class:`MissionAbort`.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable
from typing import Protocol

from companion.actions import Pose
from companion.clock import MissionClock
from companion.config import AutopilotConfig
from companion.outcome import Outcome
from companion.sensing import Telemetry
from companion.service import ServiceNotifier
from companion.tracking import PlanTracker

__all__ = ["MissionAbort", "Offboard", "OffboardLink"]
log = logging.getLogger(__name__)


class MissionAbort(Exception):
    """Ends the mission with an outcome after the fault has been logged."""

    def __init__(self, outcome: Outcome, detail: str) -> None:
        super().__init__(detail)
        self.outcome = outcome


class OffboardLink(Protocol):
    """What the offboard control needs of the autopilot link (:class:`companion.link.MavsdkLink`)."""

    @property
    def armed(self) -> bool: ...

    async def set_position_ned(self, n_m: float, e_m: float, d_m: float, yaw_ned_rad: float,
                               velocity_ned_m_s: tuple[float, float, float] | None = None) -> None: ...

    async def start_offboard(self) -> None: ...

    def link_alive(self, timeout_s: float) -> bool: ...


class Offboard:
    """The offboard control of one autopilot.

    Parameters
    ----------
    link : OffboardLink
    autopilot : AutopilotConfig
    tracker : PlanTracker
        The reference path every setpoint goes through.
    telemetry : Telemetry
        The odometry (no setpoint before the first sample).
    clock : MissionClock
        In lockstep a link back needs no new OFFBOARD switch.
    notifier : ServiceNotifier
        Fed while waiting (systemd's watchdog).
    fault : callable(kind, detail) -> str
        Reports a fault; returns its text.
    """

    def __init__(self, link: OffboardLink, autopilot: AutopilotConfig, tracker: PlanTracker, telemetry: Telemetry,
                 clock: MissionClock, notifier: ServiceNotifier, fault: Callable[[str, str], str]) -> None:
        self._link, self._ap = link, autopilot
        self._tracker, self._telemetry, self._clock = tracker, telemetry, clock
        self._notifier, self._fault = notifier, fault

    async def send(self, ref: Pose, velocity_m_s: tuple[float, float, float] | None, dt_s: float) -> None:
        """Send an odometry-frame reference (and feed-forward) through the limiter, as local NED."""
        if self._telemetry.odometry is None:
            return
        await self._link.set_position_ned(*self._tracker.setpoint(ref, velocity_m_s, dt_s))

    def check_armed(self) -> None:
        """A disarm in flight ends the mission (``crashed``)."""
        if not self._link.armed:
            raise MissionAbort(Outcome.CRASHED,
                               self._fault("disarmed in flight", "the autopilot disarmed (collision?)"))

    async def start(self) -> None:
        """Stream the odometry pose as a setpoint (the limiter starts there at rest), then OFFBOARD, retrying with
        backoff."""
        ap = self._ap
        here = self._telemetry.odom_pose()
        self._tracker.reset(here)
        await self.send(here, None, 0.0)
        await asyncio.sleep(ap.setpoint_stream_lead_s)  # PX4: the stream must live before the switch (wall)
        backoff = ap.offboard_retry_backoff_s
        for attempt in range(1, ap.offboard_retry_max + 1):
            self._notifier.watchdog()
            try:
                await self._link.start_offboard()
                log.info("offboard started")
                return
            except Exception as err:  # OffboardError from MAVSDK: report and retry
                self._fault("offboard", f"attempt {attempt} refused: {err}")
                await asyncio.sleep(backoff)
                backoff *= 2
        raise MissionAbort(Outcome.FAILED, self._fault("offboard", f"refused {ap.offboard_retry_max} times"))

    async def link_lost(self, detail: str) -> None:
        """The link is lost (``detail`` says how): end the mission, or return once the link is back."""
        ap = self._ap
        self._fault("link lost", detail)
        if ap.on_link_loss == "exit":
            raise MissionAbort(Outcome.LINK_LOST, "exiting as configured (autopilot.on_link_loss = exit)")
        deadline = time.monotonic() + ap.reconnect_wait_s
        self._notifier.status(f"link lost ({detail}), waiting up to {ap.reconnect_wait_s:g} s")
        while time.monotonic() < deadline:
            self._notifier.watchdog()
            await asyncio.sleep(0.2)
            if self._link.link_alive(ap.link_loss_timeout_s):
                self._fault("link back", "telemetry resumed; the autopilot's failsafe may have changed mode")
                if self._clock.lockstep:
                    return
                await self.start()
                return
        raise MissionAbort(Outcome.LINK_LOST, f"no link for {ap.reconnect_wait_s:g} s")
