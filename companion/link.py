"""The companion's link to its autopilot: native MAVSDK 4.x (asyncio), the same for PX4 and the harness.

What it uses (../shared/MAVLINK.md): Telemetry for armed / flight mode / landed state / health and
STATUSTEXT; Action for arm, take-off, hold, land; Offboard for position setpoints in local NED; and
MavlinkDirect for the streams whose every sample matters, with their timestamps (LOCAL_POSITION_NED,
ATTITUDE, DISTANCE_SENSOR per ranger id), and for the harness's lockstep commit (docs/LOCKSTEP.md),
sent as COMMAND_LONG 31010 with ``send_command``, which waits through IN_PROGRESS ACKs for the final one.

Samples are queued as they arrive (MAVSDK's threads hand them to the event loop) and the mission loop
drains them in time order once per step. Nothing here raises on a telemetry glitch: a malformed
message is counted and dropped.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import time
from collections import deque
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass, field
from typing import Any

from mavsdk.asyncio import Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync, MavlinkDirectError, MavlinkMessage
from mavsdk.asyncio.plugins.offboard import OffboardAsync, PositionNedYaw, VelocityNedYaw
from mavsdk.asyncio.plugins.telemetry import FlightMode, LandedState, TelemetryAsync

from companion.protocol import LOCKSTEP_COMMIT_CMD, MavResult

__all__ = ["AttitudeSample", "LinkError", "LinkLost", "MavsdkLink", "OdometrySample", "RangerSample"]

log = logging.getLogger("companion.link")


class LinkError(RuntimeError):
    """The autopilot could not be reached or refused what the mission needs."""


class LinkLost(LinkError):
    """The autopilot stopped answering: no heartbeat, or no final ACK of a lockstep step."""


@dataclass(frozen=True)
class OdometrySample:
    """LOCAL_POSITION_NED: the autopilot's (drifting) estimate. t_s from time_boot_ms."""

    t_s: float
    n_m: float
    e_m: float
    d_m: float
    vn_m_s: float
    ve_m_s: float
    vd_m_s: float


@dataclass(frozen=True)
class AttitudeSample:
    """ATTITUDE: roll, pitch and the odometry's (drifting) NED yaw, rad."""

    t_s: float
    roll_rad: float
    pitch_rad: float
    yaw_ned_rad: float


@dataclass(frozen=True)
class RangerSample:
    """One DISTANCE_SENSOR: MAV_SENSOR_ORIENTATION, id and distance in metres."""

    t_s: float
    sensor_id: int
    orientation: int
    distance_m: float
    max_m: float


@dataclass
class _Queues:
    odometry: deque[OdometrySample] = field(default_factory=deque)
    attitude: deque[AttitudeSample] = field(default_factory=deque)
    rangers: deque[RangerSample] = field(default_factory=deque)
    status_text: deque[str] = field(default_factory=deque)


class MavsdkLink:
    """One autopilot over MAVSDK. Use as an async context manager.

    Parameters
    ----------
    url : str
        MAVSDK connection URL: ``udpin://127.0.0.1:14540`` (simulator, PX4 SITL) or
        ``serial:///dev/ttyAMA0:921600`` (a board's telemetry port).
    sysid, compid : int
        The companion's own MAVLink ids (sysid = the UAV's, compid 196 by default).
    connect_timeout_s : float
    """

    def __init__(self, url: str, sysid: int, compid: int = 196, connect_timeout_s: float = 10.0) -> None:
        self.url = url
        self.sysid = sysid
        self.compid = compid
        self.connect_timeout_s = connect_timeout_s
        self.q = _Queues()
        self.armed = False
        self.flight_mode = FlightMode.UNKNOWN
        self.landed_state = LandedState.UNKNOWN
        self.last_rx_wall = -math.inf
        self.malformed = 0
        self._msdk: Mavsdk | None = None
        self._tasks: list[asyncio.Task[None]] = []
        self.telemetry: TelemetryAsync
        self.action: ActionAsync
        self.offboard: OffboardAsync
        self.direct: MavlinkDirectAsync
        self.autopilot_sysid = 0

    async def __aenter__(self) -> MavsdkLink:
        try:  # MAVSDK's own time-out has been seen not to fire: bound the whole connection here too
            system = await asyncio.wait_for(self._connect(), self.connect_timeout_s + 5.0)
        except TimeoutError:
            system = None
        if system is None:
            await self.__aexit__(None, None, None)
            raise LinkLost(f"no autopilot heartbeat on {self.url} within {self.connect_timeout_s:g} s")
        self.telemetry = TelemetryAsync(system)
        self.action = ActionAsync(system)
        self.offboard = OffboardAsync(system)
        self.direct = MavlinkDirectAsync(system)
        self.last_rx_wall = time.monotonic()
        self._spawn(self._direct("LOCAL_POSITION_NED", self._on_position))
        self._spawn(self._direct("ATTITUDE", self._on_attitude))
        self._spawn(self._direct("DISTANCE_SENSOR", self._on_ranger))
        self._spawn(self._follow(self.telemetry.subscribe_armed(), self._set_armed))
        self._spawn(self._follow(self.telemetry.subscribe_flight_mode(), self._set_mode))
        self._spawn(self._follow(self.telemetry.subscribe_landed_state(), self._set_landed))
        self._spawn(self._follow(self.telemetry.subscribe_status_text(), self._on_status_text))
        return self

    async def _connect(self) -> Any:
        """The first autopilot on ``url`` (its system id read), or None."""
        self._msdk = Mavsdk(Configuration.create_manual(self.sysid, self.compid, True))
        await self._msdk.__aenter__()
        await self._msdk.add_any_connection(self.url)
        system = await self._msdk.first_autopilot(timeout_s=self.connect_timeout_s)
        if system is not None:
            self.autopilot_sysid = await system.get_system_id()
        return system

    async def __aexit__(self, *exc: object) -> None:
        for task in self._tasks:
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        self._tasks.clear()
        if self._msdk is not None:
            msdk, self._msdk = self._msdk, None
            await msdk.__aexit__(None, None, None)

    # ------------------------------------------------------------------ streams
    def _spawn(self, coro: Any) -> None:
        self._tasks.append(asyncio.get_running_loop().create_task(coro))

    async def _follow(self, stream: AsyncIterator[Any], sink: Callable[[Any], None]) -> None:
        async for item in stream:
            try:
                sink(item)
            except Exception as err:  # a glitch in one sample never kills the link
                self.malformed += 1
                log.debug("dropped telemetry sample: %s", err)

    async def _direct(self, name: str, sink: Callable[[dict[str, Any]], None]) -> None:
        async for msg in self.direct.subscribe_message(name):
            try:
                sink(json.loads(msg.fields_json))
            except (ValueError, KeyError, TypeError) as err:
                self.malformed += 1
                log.debug("dropped %s: %s", name, err)

    def _touch(self) -> None:
        self.last_rx_wall = time.monotonic()

    def _on_position(self, f: dict[str, Any]) -> None:
        self._touch()
        self.q.odometry.append(OdometrySample(f["time_boot_ms"] * 1e-3, float(f["x"]), float(f["y"]), float(f["z"]),
                                              float(f["vx"]), float(f["vy"]), float(f["vz"])))

    def _on_attitude(self, f: dict[str, Any]) -> None:
        self._touch()
        self.q.attitude.append(AttitudeSample(f["time_boot_ms"] * 1e-3, float(f["roll"]), float(f["pitch"]),
                                              float(f["yaw"])))

    def _on_ranger(self, f: dict[str, Any]) -> None:
        self._touch()
        self.q.rangers.append(RangerSample(f["time_boot_ms"] * 1e-3, int(f["id"]), int(f["orientation"]),
                                           float(f["current_distance"]) / 100.0, float(f["max_distance"]) / 100.0))

    def _set_armed(self, armed: bool) -> None:
        self.armed = bool(armed)

    def _set_mode(self, mode: int) -> None:
        self.flight_mode = FlightMode(mode)

    def _set_landed(self, state: int) -> None:
        self.landed_state = LandedState(state)

    def _on_status_text(self, st: Any) -> None:
        self.q.status_text.append(str(getattr(st, "text", st)))

    def link_alive(self, timeout_s: float) -> bool:
        """True while telemetry arrived within ``timeout_s`` of wall time."""
        return time.monotonic() - self.last_rx_wall <= timeout_s

    # ------------------------------------------------------------------ commands
    async def wait_ready(self, timeout_s: float = 20.0) -> None:
        """Local position and armable (never health_all_ok: always False without GPS)."""

        async def ready() -> None:
            async for health in self.telemetry.subscribe_health():
                if health.is_local_position_ok and health.is_armable:
                    return

        try:
            await asyncio.wait_for(ready(), timeout_s)
        except TimeoutError as err:
            raise LinkError(f"autopilot not armable with a local position within {timeout_s:g} s") from err

    async def arm_and_take_off(self, altitude_m: float) -> None:
        """Set MIS_TAKEOFF_ALT, arm and command take-off (PX4 climbs and then holds)."""
        await self.action.set_takeoff_altitude(altitude_m)
        await self.action.arm()
        await self.action.takeoff()

    async def set_position_ned(self, n_m: float, e_m: float, d_m: float, yaw_ned_rad: float,
                               velocity_ned_m_s: tuple[float, float, float] | None = None) -> None:
        """Stream an offboard position setpoint, with a velocity feed-forward when given (MAVSDK re-sends it
        at 20 Hz; PX4 adds the feed-forward to its position loop's output)."""
        pos = PositionNedYaw(n_m, e_m, d_m, math.degrees(yaw_ned_rad))
        if velocity_ned_m_s is None:
            await self.offboard.set_position_ned(pos)
        else:
            vel = VelocityNedYaw(*velocity_ned_m_s, math.degrees(yaw_ned_rad))
            await self.offboard.set_position_velocity_ned(pos, vel)

    async def start_offboard(self) -> None:
        """Switch to OFFBOARD (the setpoint stream must already run)."""
        await self.offboard.start()

    async def hold(self) -> None:
        """AUTO.LOITER."""
        await self.action.hold()

    async def land(self) -> None:
        """AUTO.LAND (PX4 disarms after touchdown)."""
        await self.action.land()

    async def commit_step(self, duration_s: float, seq: int) -> bool:
        """Lockstep: commit a step and wait until the harness has simulated it.

        Returns False when the autopilot does not support lockstep (a real PX4, or the harness in realtime).
        """
        fields = {"target_system": self.autopilot_sysid, "target_component": 1, "command": LOCKSTEP_COMMIT_CMD,
                  "confirmation": 0, "param1": float(duration_s), "param2": float(seq), "param3": 0.0,
                  "param4": 0.0, "param5": 0.0, "param6": 0.0, "param7": 0.0}
        msg = MavlinkMessage("COMMAND_LONG", self.sysid, self.compid, self.autopilot_sysid, 1, json.dumps(fields))
        try:
            ack = await self.direct.send_command(msg)
        except MavlinkDirectError as err:
            raise LinkLost(f"no final ACK for lockstep step {seq}: {err}") from err
        try:
            result = int(json.loads(ack.fields_json)["result"])
        except (ValueError, KeyError, TypeError) as err:
            raise LinkLost(f"no final ACK for lockstep step {seq}") from err
        if result == MavResult.UNSUPPORTED:
            return False
        if result != MavResult.ACCEPTED:
            raise LinkError(f"lockstep step {seq} answered with MAV_RESULT {result}")
        return True

    def drain(self) -> tuple[list[OdometrySample], list[AttitudeSample], list[RangerSample], list[str]]:
        """Every sample queued since the last call, oldest first."""
        out = (list(self.q.odometry), list(self.q.attitude), list(self.q.rangers), list(self.q.status_text))
        self.q.odometry.clear()
        self.q.attitude.clear()
        self.q.rangers.clear()
        self.q.status_text.clear()
        return out
