"""A raw pymavlink companion for tests that need exact control of what is sent (and when).

It listens like MAVSDK does (udpin on the companion port) and speaks the lockstep protocol
(docs/LOCKSTEP.md).
"""

from __future__ import annotations

import os
import time

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

from companion.protocol import LOCKSTEP_COMMIT_CMD, MavResult


class RawCompanion:
    """Context manager: a pymavlink endpoint listening on ``udpin:127.0.0.1:port``."""

    def __init__(self, port: int, sysid: int) -> None:
        self.sysid = sysid
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=sysid,
                                               source_component=196, dialect="common")
        self.seq = 0

    def __enter__(self) -> RawCompanion:
        hb = self.conn.wait_heartbeat(timeout=15)
        assert hb is not None, "no heartbeat"
        return self

    def __exit__(self, *exc: object) -> None:
        self.conn.close()

    def recv(self, kind: str | list[str], timeout_s: float = 5.0, cond=None):
        """Next message of a type (optionally satisfying ``cond``), or None on time-out."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            msg = self.conn.recv_match(type=kind, blocking=True, timeout=max(0.01, deadline - time.monotonic()))
            if msg is not None and (cond is None or cond(msg)):
                return msg
        return None

    def command(self, cmd: int, *params: float, timeout_s: float = 3.0) -> int:
        """COMMAND_LONG to the autopilot; return the ACK result."""
        p = [*params, *([0.0] * (7 - len(params)))]
        self.conn.mav.command_long_send(self.sysid, 1, cmd, 0, *p)
        ack = self.recv("COMMAND_ACK", timeout_s, lambda m: m.command == cmd)
        assert ack is not None, f"no ACK for command {cmd}"
        return ack.result

    def set_mode(self, main: int, sub: int = 0) -> int:
        """DO_SET_MODE with PX4 custom main/sub mode."""
        return self.command(176, 1 | 128, main, sub)

    def position(self, n: float, e: float, d: float, yaw: float = 0.0) -> None:
        """One SET_POSITION_TARGET_LOCAL_NED (LOCAL_NED, position + yaw)."""
        self.conn.mav.set_position_target_local_ned_send(0, self.sysid, 1, 1, 2552, n, e, d, 0, 0, 0, 0, 0, 0,
                                                         yaw, 0)

    def step(self, duration_s: float, timeout_s: float = 20.0) -> None:
        """Commit one lockstep step and wait until the harness has simulated it."""
        self.seq += 1
        seq = self.seq
        self.conn.mav.command_long_send(self.sysid, 1, LOCKSTEP_COMMIT_CMD, 0, duration_s, seq, 0, 0, 0, 0, 0)
        ack = self.recv("COMMAND_ACK", timeout_s,
                        lambda m: m.command == LOCKSTEP_COMMIT_CMD and m.result_param2 == seq
                        and m.result == MavResult.ACCEPTED)
        assert ack is not None, f"step {seq} not completed"

    def heartbeat(self) -> None:
        """A companion heartbeat (MAV_TYPE_ONBOARD_CONTROLLER)."""
        self.conn.mav.heartbeat_send(18, 8, 0, 0, 0)
