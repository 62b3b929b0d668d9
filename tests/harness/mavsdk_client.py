"""A small MAVSDK (native 4.x asyncio) client used by the integration tests.

Everything waits on telemetry state with a time-out, never on sleeps.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from dataclasses import dataclass
from typing import Any

from mavsdk.asyncio import Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync, PositionNedYaw
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync


@dataclass
class Drone:
    """The plugins of one connected autopilot."""

    system: Any
    telemetry: TelemetryAsync
    action: ActionAsync
    offboard: OffboardAsync


@asynccontextmanager
async def connect(port: int, sysid: int, timeout_s: float = 15.0) -> AsyncIterator[Drone]:
    """Listen on udpin://127.0.0.1:port as a companion (sysid, compid 196) and wait for the autopilot."""
    async with Mavsdk(Configuration.create_manual(sysid, 196, True)) as msdk:
        await msdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await msdk.first_autopilot(timeout_s=timeout_s)
        assert system is not None, f"no autopilot on {port}"
        yield Drone(system, TelemetryAsync(system), ActionAsync(system), OffboardAsync(system))


async def wait_until(stream: AsyncIterator[Any], pred: Callable[[Any], bool], timeout_s: float) -> Any:
    """First item of a telemetry subscription that satisfies ``pred``."""
    async def first() -> Any:
        async for item in stream:
            if pred(item):
                return item
        raise AssertionError("stream ended")

    return await asyncio.wait_for(first(), timeout_s)


async def wait_ready(d: Drone) -> None:
    """Local position and armable (never health_all_ok: always False GPS-denied)."""
    await wait_until(d.telemetry.subscribe_health(),
                     lambda h: h.is_local_position_ok and h.is_armable, 15.0)


async def pose(d: Drone) -> tuple[float, float, float, float]:
    """(north, east, down, yaw_deg) of the autopilot's estimate."""
    pv = await d.telemetry.position_velocity_ned()
    att = await d.telemetry.attitude_euler()
    return pv.position.north_m, pv.position.east_m, pv.position.down_m, att.yaw_deg


async def take_off(d: Drone, altitude_m: float) -> None:
    """Arm, take off to ``altitude_m`` and wait for the hold that follows."""
    await d.action.set_takeoff_altitude(altitude_m)
    await d.action.arm()
    await d.action.takeoff()
    await wait_until(d.telemetry.subscribe_position_velocity_ned(),
                     lambda pv: pv.position.down_m < -(altitude_m - 0.1), 30.0)
    await wait_until(d.telemetry.subscribe_flight_mode(), lambda m: FlightMode(m) == FlightMode.HOLD, 10.0)


async def go_to(d: Drone, north_m: float, east_m: float, down_m: float, yaw_deg: float,
                tol_m: float = 0.05, tol_deg: float = 2.0, timeout_s: float = 30.0) -> None:
    """Offboard position setpoint (local NED) and wait until reached and settled."""
    await d.offboard.set_position_ned(PositionNedYaw(north_m, east_m, down_m, yaw_deg))

    async def reached() -> None:
        while True:
            pv = await wait_until(d.telemetry.subscribe_position_velocity_ned(), lambda _: True, 5.0)
            att = await d.telemetry.attitude_euler()
            p, v = pv.position, pv.velocity
            dist = math.dist((p.north_m, p.east_m, p.down_m), (north_m, east_m, down_m))
            speed = math.hypot(v.north_m_s, v.east_m_s, v.down_m_s)
            dyaw = (att.yaw_deg - yaw_deg + 180.0) % 360.0 - 180.0
            if dist < tol_m and speed < 0.05 and abs(dyaw) < tol_deg:
                return

    await asyncio.wait_for(reached(), timeout_s)


async def land(d: Drone) -> None:
    """Land and wait for the auto-disarm."""
    await d.action.land()
    await wait_until(d.telemetry.subscribe_armed(), lambda armed: not armed, 40.0)


async def body_forward_then_turn(d: Drone, altitude_m: float, forward_m: float, turn_deg: float) -> None:
    """The flight of the tests: take off, forward in the body frame, turn, hold, land."""
    await wait_ready(d)
    await take_off(d, altitude_m)
    n, e, _, yaw = await pose(d)
    tn = n + forward_m * math.cos(math.radians(yaw))
    te = e + forward_m * math.sin(math.radians(yaw))
    await d.offboard.set_position_ned(PositionNedYaw(n, e, -altitude_m, yaw))
    await d.offboard.start()
    await go_to(d, tn, te, -altitude_m, yaw)
    await go_to(d, tn, te, -altitude_m, yaw + turn_deg)
    await d.offboard.stop()
    await wait_until(d.telemetry.subscribe_flight_mode(), lambda m: FlightMode(m) == FlightMode.HOLD, 5.0)
    await land(d)
