"""pymavlink plumbing shared by the harness: MAVLink 2, common dialect, one UDP socket per link."""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mav

__all__ = ["MavLink", "mav"]


class MavLink:
    """One MAVLink endpoint that sends to ``host:port`` from a stable local socket (PX4's udpout style).

    Replies (MAVSDK's ``udpin`` answers the sender's address) come back to the same socket.

    Parameters
    ----------
    host, port : str, int
        Where the peer listens (the companion on 14540+i, a GCS on 14550).
    sysid : int
        This autopilot's system id; component id is always 1 (MAV_COMP_ID_AUTOPILOT1).
    """

    def __init__(self, host: str, port: int, sysid: int) -> None:
        self.conn = mavutil.mavlink_connection(
            f"udpout:{host}:{port}", source_system=sysid, source_component=1, dialect="common"
        )
        self.mav: mav.MAVLink = self.conn.mav
        self._out = _Datagrams(self.conn)
        self.mav.file = self._out  # pymavlink's MAVLink.send() writes packed messages here
        self.bad_packets = 0

    def fileno(self) -> int:
        """The socket's file descriptor, for ``select``."""
        return self.conn.port.fileno()

    def receive(self) -> list[mav.MAVLink_message]:
        """Every message waiting on the socket; malformed bytes are counted and dropped."""
        out: list[mav.MAVLink_message] = []
        while True:
            try:
                msg = self.conn.recv_msg()
            except Exception:  # pymavlink raises on some garbage; count it and drop it
                self.bad_packets += 1
                continue
            if msg is None:
                return out
            if msg.get_type() == "BAD_DATA":
                self.bad_packets += 1
                continue
            out.append(msg)

    def flush(self) -> None:
        """Send what has been queued since the last flush."""
        self._out.flush()

    def close(self) -> None:
        """Close the socket."""
        self._out.flush()
        self.conn.close()


class _Datagrams:
    """Packs consecutive MAVLink messages into UDP datagrams of at most ``limit`` bytes, as PX4 does
    on UDP links (one datagram per send cycle); MAVSDK and pymavlink parse several messages per datagram."""

    def __init__(self, conn: mavutil.mavudp, limit: int = 1200) -> None:
        self.conn = conn
        self.limit = limit
        self.parts: list[bytes] = []
        self.size = 0

    def write(self, buf: bytes) -> None:
        if self.size + len(buf) > self.limit:
            self.flush()
        self.parts.append(buf)
        self.size += len(buf)

    def flush(self) -> None:
        if self.parts:
            self.conn.write(b"".join(self.parts))
            self.parts.clear()
            self.size = 0
