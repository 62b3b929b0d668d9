#!/usr/bin/env python3
"""HIL check of the autopilot link, with the companion's own link code (props off).

Connects to ``autopilot.url`` of a companion configuration (serial on a board, UDP to the simulator),
listens for ``--seconds`` and prints the heartbeat, the flight mode, armed, the local position and every
DISTANCE_SENSOR (id, orientation, distance, rate); then, on a disarmed vehicle, streams a hold-here
setpoint, switches to OFFBOARD, waits for the autopilot to report OFFBOARD, and switches back to HOLD.
The vehicle is never armed. Exit status 0 and a last line ``PASS`` when everything the companion needs
is there, else 1 and ``FAIL: <what>``.

    check_link.py --config /etc/uav-search/uav0.toml
    check_link.py --config deploy/config/sim-uav0.toml      # against `sitl-harness serve`
"""

from __future__ import annotations

import asyncio
import json
import math
import sys
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

from mavsdk.asyncio.plugins.telemetry import FlightMode
from mavsdk.logging import LogLevel, log_subscribe

from companion.config import load_config
from companion.link import AttitudeSample, LinkError, MavsdkLink, OdometrySample, RangerSample
from companion.localisation import RANGER_GEOMETRY

from _common import config_parser, exit_status, verdict

NAME_BY_ORIENTATION = {g.orientation: g.name for g in RANGER_GEOMETRY}
Sample = TypeVar("Sample", OdometrySample, AttitudeSample)


async def wait_until(done: Callable[[], bool], timeout_s: float) -> bool:
    """Poll ``done()`` every 20 ms for at most ``timeout_s``; its last value."""
    deadline = time.monotonic() + timeout_s
    while not done() and time.monotonic() < deadline:
        await asyncio.sleep(0.02)
    return done()


def rate_hz(times_s: list[float]) -> float:
    """Messages per second from their autopilot timestamps."""
    span = max(times_s) - min(times_s) if len(times_s) > 1 else 0.0
    return (len(times_s) - 1) / span if span > 0 else 0.0


async def count_heartbeats(link: MavsdkLink, stamps: list[float]) -> None:
    """Record the arrival time of every HEARTBEAT from the autopilot (component 1)."""
    async for msg in link.direct.subscribe_message("HEARTBEAT"):
        if msg.component_id == 1 and json.loads(msg.fields_json).get("autopilot") == 12:  # MAV_AUTOPILOT_PX4
            stamps.append(time.monotonic())


def report_latest(name: str, samples: list[Sample], describe: Callable[[Sample], str]) -> list[str]:
    """Print the last of the ``name`` messages, as ``describe`` puts it, and their rate; a problem if none came."""
    if not samples:
        return [f"no {name} in the window"]
    print(f"  {name}: {describe(samples[-1])}, {rate_hz([s.t_s for s in samples]):.1f} Hz")
    return []


def report_rangers(rangers: list[RangerSample], min_hz: float) -> list[str]:
    """Print every DISTANCE_SENSOR seen, per (id, orientation); the problems for the companion."""
    by_sensor: dict[tuple[int, int], list[RangerSample]] = defaultdict(list)
    for r in rangers:
        by_sensor[(r.sensor_id, r.orientation)].append(r)
    problems = []
    for (sid, orient), samples in sorted(by_sensor.items()):
        hz, last = rate_hz([s.t_s for s in samples]), samples[-1]
        name = NAME_BY_ORIENTATION.get(orient, "not used by the companion")
        print(f"  DISTANCE_SENSOR id {sid} orientation {orient} ({name}): {last.distance_m:.2f} m "
              f"(max {last.max_m:.2f} m), {hz:.1f} Hz")
        if orient in NAME_BY_ORIENTATION and hz < min_hz:
            problems.append(f"{name} ranger at {hz:.1f} Hz < {min_hz:g} Hz")
    seen = {orient for _, orient in by_sensor}
    problems += [f"no {g.name} ranger (orientation {g.orientation})" for g in RANGER_GEOMETRY
                 if g.orientation not in seen]
    return problems


async def check_offboard(link: MavsdkLink, lead_s: float) -> list[str]:
    """Stream a hold-here setpoint, start OFFBOARD disarmed, see the mode, stop back to HOLD."""
    if link.armed:
        return ["the vehicle is armed: disarm it (and take the props off) before the offboard check"]
    q = link.q
    if not await wait_until(lambda: bool(q.odometry and q.attitude), 2.0):
        return ["no local position or attitude to hold: offboard not tried"]
    o, yaw = q.odometry[-1], q.attitude[-1].yaw_ned_rad
    await link.set_position_ned(o.n_m, o.e_m, o.d_m, yaw)
    print(f"offboard: streaming a setpoint at the current position for {lead_s:g} s (PX4 needs the stream "
          f"first), then OFFBOARD")
    await asyncio.sleep(lead_s)
    try:
        await link.start_offboard()
    except Exception as err:  # OffboardError: the autopilot's answer
        await link.offboard.stop()
        return [f"OFFBOARD refused: {err}. PX4 switches to OFFBOARD only while setpoints arrive faster than "
                "2 Hz (COM_OF_LOSS_T) and with a valid local position (EKF2 with the rangers / vision / flow); "
                "a preflight check that fails (commander's STATUSTEXT above) also refuses it"]
    entered = await wait_until(lambda: link.flight_mode == FlightMode.OFFBOARD, 3.0)
    armed_during = link.armed
    await link.offboard.stop()  # ends the stream, then HOLD
    left = await wait_until(lambda: link.flight_mode != FlightMode.OFFBOARD, 3.0)
    print(f"offboard: accepted; heartbeat mode {'OFFBOARD' if entered else 'never OFFBOARD'}, then "
          f"{link.flight_mode.name}; armed {armed_during}")
    problems = []
    if not entered:
        problems.append("OFFBOARD acknowledged but never shown in the heartbeat")
    if not left:
        problems.append("still OFFBOARD after stopping the stream")
    if armed_during:
        problems.append("the vehicle armed during the offboard check")
    return problems


async def inspect(link: MavsdkLink, seconds: float, min_ranger_hz: float) -> list[str]:
    """Listen for ``seconds`` and print what arrives; the problems for the companion."""
    print(f"heartbeat: autopilot sysid {link.autopilot_sysid}")
    heartbeats: list[float] = []
    hb_task = asyncio.get_running_loop().create_task(count_heartbeats(link, heartbeats))
    problems = []
    if not await wait_until(lambda: bool(link.q.odometry), 5.0):
        problems.append("no LOCAL_POSITION_NED within 5 s")
    link.drain()
    await asyncio.sleep(seconds)  # the measuring window
    odometry, attitude, rangers, texts = link.drain()
    hb_task.cancel()
    await asyncio.gather(hb_task, return_exceptions=True)
    for text in texts:
        print(f"  autopilot STATUSTEXT: {text}")
    hb_hz = (len(heartbeats) - 1) / (heartbeats[-1] - heartbeats[0]) if len(heartbeats) > 1 else 0.0
    print(f"  HEARTBEAT: {len(heartbeats)} in {seconds:g} s ({hb_hz:.1f} Hz); mode {link.flight_mode.name}, "
          f"armed {link.armed}, landed state {link.landed_state.name}")
    if len(heartbeats) < max(1, math.floor(seconds * 0.5)):
        problems.append(f"only {len(heartbeats)} heartbeats in {seconds:g} s")
    problems += report_latest("LOCAL_POSITION_NED", odometry, lambda o: (
        f"n {o.n_m:.2f} e {o.e_m:.2f} d {o.d_m:.2f} m, v ({o.vn_m_s:.2f}, {o.ve_m_s:.2f}, {o.vd_m_s:.2f}) m/s"))
    problems += report_latest("ATTITUDE", attitude, lambda a: (
        f"roll {math.degrees(a.roll_rad):.1f} pitch {math.degrees(a.pitch_rad):.1f} "
        f"yaw {math.degrees(a.yaw_ned_rad):.1f} deg"))
    return problems + report_rangers(rangers, min_ranger_hz)


async def check(config_path: Path, url: str | None, seconds: float, min_ranger_hz: float, offboard: bool) -> bool:
    """The whole check; True when it passed."""
    cfg = load_config(config_path)
    ap = cfg.autopilot
    url = url or ap.url
    print(f"connecting to {url} as sysid {cfg.uav.sysid} compid {ap.mavsdk_compid} ...")
    try:
        async with MavsdkLink(url, cfg.uav.sysid, ap.mavsdk_compid, ap.connect_timeout_s) as link:
            problems = await inspect(link, seconds, min_ranger_hz)
            if offboard:
                problems += await check_offboard(link, ap.setpoint_stream_lead_s)
    except LinkError as err:
        problems = [str(err)]
    return verdict(problems)


def main(argv: list[str] | None = None) -> int:
    """Command line; exit status 0 on PASS, 1 on FAIL, 2 for a bad configuration."""
    p = config_parser(__doc__)
    p.add_argument("--url", help="MAVSDK connection URL instead of the configuration's autopilot.url")
    p.add_argument("--seconds", type=float, default=3.0, help="measuring window, s (default 3)")
    p.add_argument("--min-ranger-hz", type=float, default=5.0, help="slowest acceptable ranger rate (default 5)")
    p.add_argument("--no-offboard", action="store_true", help="skip the offboard check")
    args = p.parse_args(argv)
    log_subscribe(lambda level, *_: level < LogLevel.WARN)  # MAVSDK's own chatter: warnings and errors only
    return exit_status(lambda: asyncio.run(check(args.config, args.url, args.seconds, args.min_ranger_hz,
                                                 not args.no_offboard)))


if __name__ == "__main__":
    sys.exit(main())
