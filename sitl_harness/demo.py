"""Scripted demo flight: `sitl-harness serve` with N UAVs, each flown by real MAVSDK (native 4.x).

Run: ``python -m sitl_harness.demo --scenario scenarios/scenario_one.toml --uavs 3 --log-dir logs``

Each UAV: connect, wait for a local position and armable, arm, take off, fly 2 m forward in its body
frame with an offboard position setpoint, turn 90 degrees, hold, land, auto-disarm. At the end the
demo reads the harness's ground-truth log and prints where each UAV really is against what was
commanded. The coroutines below are also what the integration tests fly. Every wait is on telemetry
state with a time-out, never on a sleep.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import os
import signal
import subprocess
import sys
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mavsdk.asyncio import Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync, PositionNedYaw
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync
from mavsdk.logging import LogLevel, log_subscribe

__all__ = ["Drone", "body_forward_then_turn", "connect", "go_to", "land", "take_off", "wait_ready", "wait_until"]


@dataclass
class Drone:
    """The MAVSDK plugins of one connected autopilot."""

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
        if system is None:
            raise TimeoutError(f"no autopilot heartbeat on udp port {port} within {timeout_s} s")
        yield Drone(system, TelemetryAsync(system), ActionAsync(system), OffboardAsync(system))


async def wait_until(stream: AsyncIterator[Any], pred: Callable[[Any], bool], timeout_s: float) -> Any:
    """First item of a telemetry subscription that satisfies ``pred`` (TimeoutError otherwise)."""

    async def first() -> Any:
        async for item in stream:
            if pred(item):
                return item
        raise RuntimeError("telemetry stream ended")

    return await asyncio.wait_for(first(), timeout_s)


async def wait_ready(d: Drone) -> None:
    """Local position and armable (never health_all_ok: it is always False without GPS)."""
    await wait_until(d.telemetry.subscribe_health(), lambda h: h.is_local_position_ok and h.is_armable, 15.0)


async def take_off(d: Drone, altitude_m: float) -> None:
    """Arm, take off to ``altitude_m`` (MIS_TAKEOFF_ALT) and wait for the hold that follows."""
    await d.action.set_takeoff_altitude(altitude_m)
    await d.action.arm()
    await d.action.takeoff()
    await wait_until(d.telemetry.subscribe_position_velocity_ned(),
                     lambda pv: pv.position.down_m < -(altitude_m - 0.1), 30.0)
    await wait_until(d.telemetry.subscribe_flight_mode(), lambda m: FlightMode(m) == FlightMode.HOLD, 10.0)


async def go_to(d: Drone, north_m: float, east_m: float, down_m: float, yaw_deg: float,
                tol_m: float = 0.05, tol_deg: float = 2.0, timeout_s: float = 30.0) -> None:
    """Offboard position setpoint (local NED) and wait until it is reached and the vehicle is still."""
    await d.offboard.set_position_ned(PositionNedYaw(north_m, east_m, down_m, yaw_deg))

    def settled(pv: Any) -> bool:
        p, v = pv.position, pv.velocity
        dist = math.dist((p.north_m, p.east_m, p.down_m), (north_m, east_m, down_m))
        return dist < tol_m and math.hypot(v.north_m_s, v.east_m_s, v.down_m_s) < 0.05

    async def reached() -> None:
        while True:
            await wait_until(d.telemetry.subscribe_position_velocity_ned(), settled, timeout_s)
            att = await d.telemetry.attitude_euler()
            if abs((att.yaw_deg - yaw_deg + 180.0) % 360.0 - 180.0) < tol_deg:
                return

    await asyncio.wait_for(reached(), timeout_s)


async def land(d: Drone) -> None:
    """Land and wait for the auto-disarm after touchdown."""
    await d.action.land()
    await wait_until(d.telemetry.subscribe_armed(), lambda armed: not armed, 40.0)


async def body_forward_then_turn(d: Drone, altitude_m: float, forward_m: float, turn_deg: float) -> None:
    """Take off, fly ``forward_m`` along the body x axis, turn ``turn_deg`` (clockwise), hold, land."""
    await wait_ready(d)
    await take_off(d, altitude_m)
    pv = await d.telemetry.position_velocity_ned()
    yaw = (await d.telemetry.attitude_euler()).yaw_deg
    n, e = pv.position.north_m, pv.position.east_m
    await d.offboard.set_position_ned(PositionNedYaw(n, e, -altitude_m, yaw))  # stream before starting
    await d.offboard.start()
    tn, te = n + forward_m * math.cos(math.radians(yaw)), e + forward_m * math.sin(math.radians(yaw))
    await go_to(d, tn, te, -altitude_m, yaw)
    await go_to(d, tn, te, -altitude_m, yaw + turn_deg)
    await d.offboard.stop()
    await wait_until(d.telemetry.subscribe_flight_mode(), lambda m: FlightMode(m) == FlightMode.HOLD, 5.0)
    await land(d)


async def _fly_team(base_port: int, n: int, altitude_m: float) -> None:
    async def one(i: int) -> None:
        async with connect(base_port + i, i + 1) as d:
            await body_forward_then_turn(d, altitude_m, forward_m=2.0, turn_deg=90.0)
            print(f"uav{i}: took off to {altitude_m} m, flew 2 m forward, turned 90 deg, landed, disarmed")

    await asyncio.gather(*(one(i) for i in range(n)))


def main(argv: list[str] | None = None) -> int:
    """Start the harness, fly the team, stop the harness, print the outcome from ground truth."""
    ap = argparse.ArgumentParser(description="scripted MAVSDK demo flight against sitl-harness serve")
    ap.add_argument("--scenario", default="scenarios/scenario_one.toml")
    ap.add_argument("--uavs", type=int, default=3)
    ap.add_argument("--log-dir", default="logs")
    ap.add_argument("--altitude-m", type=float, default=1.5)
    ap.add_argument("--base-port", type=int, default=14540)
    args = ap.parse_args(argv)
    log_subscribe(lambda level, *_: level < LogLevel.WARN)  # MAVSDK: keep warnings and errors only
    log_dir = Path(args.log_dir)
    before = set(log_dir.glob("harness-*.mcap"))
    cmd = [sys.executable, "-m", "sitl_harness.cli", "serve", "--scenario", args.scenario, "--uavs", str(args.uavs),
           "--base-port", str(args.base_port), "--log-dir", str(log_dir)]
    harness = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    assert harness.stdout is not None
    for line in harness.stdout:
        print(line, end="")
        if line.strip() == "ready":
            break
    else:
        return harness.wait() or 1
    try:
        asyncio.run(_fly_team(args.base_port, args.uavs, args.altitude_m))
    finally:
        harness.send_signal(signal.SIGINT)
        print(harness.communicate(timeout=30)[0], end="")
    from sitl_harness.truthlog import read_truth

    (log,) = set(log_dir.glob("harness-*.mcap")) - before
    poses, events = read_truth(log)
    print(f"ground truth ({log}); the difference is the autopilot's odometry drift, which only the companion's")
    print("  map-based localisation corrects:")
    for uav, track in sorted(poses.items()):
        _, x0, y0, _, yaw0 = track[0]
        _, x1, y1, z1, yaw1 = track[-1]
        ex, ey = x0 + 2.0 * math.cos(yaw0), y0 + 2.0 * math.sin(yaw0)
        dyaw = math.degrees(math.remainder(yaw1 - (yaw0 - math.pi / 2), 2 * math.pi))
        crashes = [e["event"] for e in events if e["uav"] == uav and e["event"].startswith("crashed")]
        print(f"  uav{uav}: ends at ({x1:+.2f}, {y1:+.2f}, {z1:.2f}) m, {math.hypot(x1 - ex, y1 - ey):.2f} m and "
              f"{abs(dyaw):.1f} deg from the command{'; ' + crashes[0] if crashes else ''}")
    print("outcome: all UAVs flew and landed" if not any(e["event"].startswith("crashed") for e in events)
          else "outcome: a collision ended a flight")
    return 0


if __name__ == "__main__":
    sys.exit(main())
