"""Real-time factor of `sitl-harness` in lockstep: 3 UAVs, every sensor on, MAVLink out.

Run: ``.venv/bin/python -m benchmarks.bench_harness [--sim-s 120] [--profile]``

The harness runs in this process (physics 250 Hz, rangers 10 Hz each, odometry 30 Hz, attitude 30 Hz,
truth log on); three pymavlink companions in a second process arm, take off, fly offboard and commit
1 s steps as fast as the harness completes them. Beside it, from the same run: JSBSim alone (three
vehicles, hover commands, no controller, no sensors) and the whole harness on the pure-Python model.
Goal (issue 2): lockstep real-time factor >= 50x on this 2-core machine.
"""

from __future__ import annotations

import argparse
import cProfile
import math
import multiprocessing as mp
import pstats
import struct
import tempfile
import time
from pathlib import Path

from companion.protocol import LOCKSTEP_COMMIT_CMD
from sitl_harness.physics import QuadParams, make_physics
from sitl_harness.server import Harness, HarnessConfig
from sitl_harness.sim import SimConfig

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "scenario_one.toml"
GOAL_RTF = 50.0


def _acks(data: bytes) -> list[tuple[int, int, int]]:
    """(command, result, result_param2) of every COMMAND_ACK in a datagram, without decoding the rest.

    MAVLink 2 frame: 0xFD, len, incompat, compat, seq, sysid, compid, msgid (3 bytes), payload, CRC (2),
    signature (13) if incompat & 1. COMMAND_ACK (77) payload, zero-truncated: command u16, result u8,
    progress u8, result_param2 i32.
    """
    out, i = [], 0
    while i + 12 <= len(data):
        if data[i] != 0xFD:
            i += 1
            continue
        plen, incompat = data[i + 1], data[i + 2]
        msgid = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
        if msgid == 77:
            payload = data[i + 10 : i + 10 + plen].ljust(10, b"\0")
            cmd, result, _progress, param2 = struct.unpack_from("<HBBi", payload)
            out.append((cmd, result, param2))
        i += 12 + plen + (13 if incompat & 1 else 0)
    return out


def _companions(base_port: int, n: int, sim_s: float, ready: mp.Event) -> None:
    """Three lean companions: take off, fly a square offboard, commit 1 s steps until sim_s.

    They send with pymavlink but only scan datagrams for COMMAND_ACK (a MAVSDK companion parses
    telemetry in C++), so the figure is the harness's, not a Python telemetry parser's.
    """
    import os

    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    conns = []
    for i in range(n):
        c = mavutil.mavlink_connection(f"udpin:127.0.0.1:{base_port + i}", source_system=i + 1,
                                       source_component=196, dialect="common")
        conns.append(c)
    ready.set()
    for c in conns:
        c.wait_heartbeat(timeout=30)
        c.port.setblocking(True)
        c.port.settimeout(30.0)

    def wait_ack(i: int, cmd: int, seq: int | None = None) -> None:
        while True:
            for ack_cmd, result, param2 in _acks(conns[i].port.recv(65536)):
                if ack_cmd == cmd and (seq is None or (result == 0 and param2 == seq)):
                    return

    def command(i: int, cmd: int, *p: float) -> None:
        params = [*p, *([0.0] * (7 - len(p)))]
        conns[i].mav.command_long_send(i + 1, 1, cmd, 0, *params)
        wait_ack(i, cmd)

    def step(seq: int) -> None:
        for i, c in enumerate(conns):
            c.mav.command_long_send(i + 1, 1, LOCKSTEP_COMMIT_CMD, 0, 1.0, seq, 0, 0, 0, 0, 0)
        for i in range(n):
            wait_ack(i, LOCKSTEP_COMMIT_CMD, seq)

    for i in range(n):
        command(i, 400, 1)
        command(i, 22, *([math.nan] * 7))
    seq = 0
    for _ in range(5):
        seq += 1
        step(seq)
    for i in range(n):
        conns[i].mav.set_position_target_local_ned_send(0, i + 1, 1, 1, 2552, 0, 0, -2.5, 0, 0, 0, 0, 0, 0, 0, 0)
        command(i, 176, 129, 6, 0)
    while seq < sim_s:
        seq += 1
        k = seq % 20
        for i in range(n):  # a 2 m square, one corner every 5 s
            n_m, e_m = [(0, 0), (2, 0), (2, 2), (0, 2)][k // 5]
            conns[i].mav.set_position_target_local_ned_send(0, i + 1, 1, 1, 2552, n_m, e_m, -2.5, 0, 0, 0, 0, 0, 0,
                                                            0, 0)
        step(seq)
    for c in conns:
        c.close()


def harness_rtf(physics: str, sim_s: float, profile: bool = False) -> float:
    """Simulated seconds per wall second of a lockstep harness driven by three companions."""
    from tests.conftest import free_udp_base

    base = free_udp_base(3)
    with tempfile.TemporaryDirectory() as tmp:
        cfg = HarnessConfig(scenario=SCENARIO, n_uavs=3, clock="lockstep", seed=1, log_dir=Path(tmp),
                            base_port=base, gcs_port=0, camera_base_port=0,
                            sim=SimConfig(physics=physics))
        with Harness(cfg) as harness:
            ready = mp.Event()
            proc = mp.Process(target=_companions, args=(base, 3, sim_s, ready))
            proc.start()
            ready.wait(30)
            harness.run(until_sim_s=1e-3)  # connect, first commits
            t0_sim, t0 = harness.sim.t_s, time.perf_counter()
            prof = cProfile.Profile() if profile else None
            if prof:
                prof.enable()
            harness.run(until_sim_s=sim_s)
            wall = time.perf_counter() - t0
            if prof:
                prof.disable()
                pstats.Stats(prof).sort_stats("tottime").print_stats(25)
            harness.stop()
            proc.join(10)
            if proc.is_alive():
                proc.terminate()
            return (harness.sim.t_s - t0_sim) / wall


def jsbsim_only_rtf(sim_s: float) -> float:
    """Three JSBSim vehicles at 250 Hz with constant hover commands, nothing else."""
    params = QuadParams()
    quads = [make_physics("jsbsim", params) for _ in range(3)]
    for i, q in enumerate(quads):
        q.reset((0.0, 2.0 * i, 0.0), 0.0)
    cmd = (params.hover_cmd,) * 4
    n = round(sim_s / quads[0].dt_s)
    t0 = time.perf_counter()
    for _ in range(n):
        for q in quads:
            q.step(cmd)
    return sim_s / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sim-s", type=float, default=120.0, help="simulated seconds per case")
    ap.add_argument("--profile", action="store_true", help="cProfile the JSBSim harness run")
    args = ap.parse_args()
    full = harness_rtf("jsbsim", args.sim_s, args.profile)
    pure = harness_rtf("python", args.sim_s)
    bare = jsbsim_only_rtf(min(args.sim_s, 60.0))
    print(f"\nlockstep, 3 UAVs, every sensor on, {args.sim_s:.0f} s simulated")
    print(f"  harness on JSBSim          {full:7.1f}x real time   goal >= {GOAL_RTF:.0f}x  "
          f"{'MET' if full >= GOAL_RTF else 'NOT MET'}")
    print(f"  harness on pure-Python     {pure:7.1f}x real time")
    print(f"  JSBSim alone (3 vehicles)  {bare:7.1f}x real time   (physics only, no control/sensors/MAVLink)")


if __name__ == "__main__":
    main()
