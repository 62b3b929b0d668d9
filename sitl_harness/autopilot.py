"""The autopilot emulator of one UAV: PX4's onboard-link behaviour over real MAVLink/UDP.

It answers what MAVSDK sends (../shared/MAVLINK.md, sections 3-8): HEARTBEAT with PX4 modes,
COMMAND_ACK for every command (UNSUPPORTED rather than silence), parameters, HOME_POSITION and
AUTOPILOT_VERSION on request, and streams telemetry unprompted: LOCAL_POSITION_NED, ODOMETRY,
ATTITUDE, ATTITUDE_QUATERNION, EXTENDED_SYS_STATE, one DISTANCE_SENSOR per ranger, SYS_STATUS with the
GPS-denied bits. Heartbeat and SYS_STATUS run on the wall clock; the other streams on simulated time.

The lockstep commit (docs/LOCKSTEP.md) is ``COMMAND_LONG(MAV_CMD_USER_1 = 31010, param1 = step
duration s, param2 = step sequence)``: ACKed IN_PROGRESS at once and ACCEPTED when the step is done.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from companion.protocol import ATTITUDE_HZ, LOCKSTEP_COMMIT_CMD, ODOMETRY_HZ, RANGER_HZ, MavResult
from sitl_harness.flightstack import FORCE_DISARM_MAGIC, SetpointTarget
from sitl_harness.mavlink_io import MavLink, mav
from sitl_harness.params import PARAM_INT32, ParamTable
from sitl_harness.physics.model import euler_to_quat
from sitl_harness.sensors import RANGERS

if TYPE_CHECKING:
    from sitl_harness.sim import Vehicle

__all__ = ["Autopilot", "StreamRates"]

_NAN = float("nan")
_NAN21 = [_NAN] * 21

# SYS_STATUS sensor bits (MAV_SYS_STATUS_SENSOR)
_GYRO, _ACCEL, _MAG, _BARO = 0x1, 0x2, 0x4, 0x8
_VISION_POS = 0x40  # MAV_SYS_STATUS_SENSOR_VISION_POSITION: GPS-denied local position
_LASER = 0x100
_MOTORS = 0x8000
_AHRS = 0x200000
_PREARM = 0x10000000
_SENSORS = _GYRO | _ACCEL | _MAG | _BARO | _VISION_POS | _LASER | _AHRS | _MOTORS

# MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_PX4, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED / SAFETY_ARMED
_QUAD, _PX4, _CUSTOM, _ARMED = 2, 12, 1, 128


@dataclass
class StreamRates:
    """Default stream periods, seconds (0 disables). SET_MESSAGE_INTERVAL changes them per vehicle."""

    local_position_s: float = 1 / ODOMETRY_HZ
    odometry_s: float = 1 / ODOMETRY_HZ
    attitude_s: float = 1 / ATTITUDE_HZ
    attitude_quaternion_s: float = 1 / ATTITUDE_HZ
    extended_sys_state_s: float = 1 / 5
    distance_sensor_s: float = 1 / RANGER_HZ
    home_position_s: float = 2.0


_MSG_TO_STREAM = {
    mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: "local_position_s",
    mav.MAVLINK_MSG_ID_ODOMETRY: "odometry_s",
    mav.MAVLINK_MSG_ID_ATTITUDE: "attitude_s",
    mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: "attitude_quaternion_s",
    mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: "extended_sys_state_s",
    mav.MAVLINK_MSG_ID_DISTANCE_SENSOR: "distance_sensor_s",
    mav.MAVLINK_MSG_ID_HOME_POSITION: "home_position_s",
}


class Autopilot:
    """PX4 look-alike for one vehicle.

    Parameters
    ----------
    vehicle : Vehicle
        The simulated vehicle (flight stack, estimate, truth, rangers).
    link : MavLink
        Onboard link to the companion (udpout to 14540 + i).
    gcs_link : MavLink or None
        GCS link (udpout to 14550): a reduced set of telemetry, commands accepted as well.
    on_commit : callable(index, duration_s, seq, wall_s) -> bool
        The clock's commit handler; returns False when the harness is not in lockstep (the commit is
        then ACKed UNSUPPORTED).
    """

    def __init__(
        self,
        vehicle: Vehicle,
        link: MavLink,
        gcs_link: MavLink | None,
        on_commit: Callable[[int, float, int, float], bool],
        rates: StreamRates | None = None,
    ) -> None:
        self.vehicle = vehicle
        self.sysid = vehicle.index + 1
        self.link = link
        self.gcs_link = gcs_link
        self.on_commit = on_commit
        self.rates = rates or StreamRates()
        self.params: ParamTable = vehicle.fs.params
        self._next: dict[str, float] = {}
        self._due_s = 0.0  # earliest next send time of any sim-time stream
        self._next_heartbeat_wall = 0.0
        self._next_status_wall = 0.0
        self._last_hb_state: tuple[bool, int] | None = None
        self.commands_seen = 0
        self.companion_seen_wall = -math.inf

    # ------------------------------------------------------------------ inbound
    def handle(self, msg: mav.MAVLink_message, wall_s: float, from_gcs: bool = False) -> None:
        """Dispatch one inbound message from the companion or the GCS."""
        kind = msg.get_type()
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            if msg.target_system in (0, self.sysid) and msg.target_component in (0, 1):
                self._command(msg, wall_s, from_gcs)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            if msg.target_system in (0, self.sysid):
                self._setpoint(msg, wall_s)
        elif kind in ("PARAM_REQUEST_READ", "PARAM_SET", "PARAM_REQUEST_LIST"):
            if msg.target_system in (0, self.sysid):
                self._param(msg, from_gcs)
        elif kind == "PING":
            if msg.target_system == 0:
                self._out(from_gcs).ping_send(
                    msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()
                )
        elif kind == "HEARTBEAT" and not from_gcs:
            self.companion_seen_wall = wall_s

    def _out(self, from_gcs: bool) -> mav.MAVLink:
        return self.gcs_link.mav if from_gcs and self.gcs_link is not None else self.link.mav

    def ack(self, msg: mav.MAVLink_message, result: int, from_gcs: bool = False, param2: int = 0) -> None:
        """COMMAND_ACK from this autopilot's sysid/compid 1 to the sender."""
        self._out(from_gcs).command_ack_send(
            msg.command, int(result), 0, param2, msg.get_srcSystem(), msg.get_srcComponent()
        )

    def ack_step(self, sysid: int, compid: int, seq: int, result: int) -> None:
        """Answer a lockstep commit: IN_PROGRESS when taken, ACCEPTED when the step is done."""
        self.link.mav.command_ack_send(LOCKSTEP_COMMIT_CMD, int(result), 0, seq, sysid, compid)

    def _command(self, msg: mav.MAVLink_message, wall_s: float, from_gcs: bool) -> None:
        self.commands_seen += 1
        cmd = msg.command
        fs = self.vehicle.fs
        nav = self.vehicle.nav()
        if cmd == LOCKSTEP_COMMIT_CMD:
            seq = int(msg.param2)
            self._commit_from = (msg.get_srcSystem(), msg.get_srcComponent())
            if self.on_commit(self.vehicle.index, float(msg.param1), seq, wall_s):
                self.ack_step(*self._commit_from, seq, MavResult.IN_PROGRESS)
            else:
                self.ack(msg, MavResult.UNSUPPORTED, from_gcs, seq)
            return
        if cmd == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            result = fs.arm() if msg.param1 >= 0.5 else fs.disarm(force=abs(msg.param2 - FORCE_DISARM_MAGIC) < 0.5)
        elif cmd == mav.MAV_CMD_NAV_TAKEOFF:
            if not math.isnan(msg.param7) and msg.param7 > 0.0:
                self.params.set("MIS_TAKEOFF_ALT", float(msg.param7))  # AMSL, home is at 0 m AMSL
            result = fs.takeoff(nav)
        elif cmd == mav.MAV_CMD_NAV_LAND:
            result = fs.land(nav)
        elif cmd == mav.MAV_CMD_DO_SET_MODE:
            result = fs.set_mode(int(msg.param2), int(msg.param3), nav, wall_s)
        elif cmd == mav.MAV_CMD_NAV_LOITER_UNLIM:
            result = fs.set_mode(4, 3, nav, wall_s)
        elif cmd in (mav.MAV_CMD_REQUEST_MESSAGE, mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES):
            msg_id = int(msg.param1) if cmd == mav.MAV_CMD_REQUEST_MESSAGE else 148
            sender = self._one_shot(msg_id, from_gcs)
            self.ack(msg, MavResult.ACCEPTED if sender else MavResult.DENIED, from_gcs)
            if sender:
                sender()
            return
        elif cmd == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._set_interval(int(msg.param1), float(msg.param2))
        else:
            result = MavResult.UNSUPPORTED
        self.ack(msg, result, from_gcs)
        self.send_heartbeat()  # PX4 pitfall P4: make armed / mode visible at once
        self.flush_events()

    def _setpoint(self, msg: mav.MAVLink_message, wall_s: float) -> None:
        target = decode_setpoint(msg, self.vehicle.nav())
        if target is not None:
            self.vehicle.fs.on_setpoint(target, self.vehicle.sim_s, wall_s)
            self.vehicle.last_setpoint = target

    def _param(self, msg: mav.MAVLink_message, from_gcs: bool) -> None:
        kind = msg.get_type()
        if kind == "PARAM_REQUEST_LIST":
            for name in self.params.names:
                self._param_value(name, from_gcs)
            return
        name = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else ""
        if kind == "PARAM_REQUEST_READ" and msg.param_index >= 0 and not name:
            if msg.param_index < len(self.params):
                self._param_value(self.params.names[msg.param_index], from_gcs)
            return
        if name not in self.params.specs:
            self.statustext(f"unknown parameter {name}", severity=4)
            return
        if kind == "PARAM_SET":
            value = float(msg.param_value)
            if self.params.specs[name].mav_type == PARAM_INT32:  # INT32 travels bit-cast in the float field
                value = float(struct.unpack("<i", struct.pack("<f", msg.param_value))[0])
            if self.params.set(name, value):
                self.vehicle.params_changed()
            else:
                self.statustext(f"parameter {name} out of range: {msg.param_value}", severity=4)
        self._param_value(name, from_gcs)

    def _param_value(self, name: str, from_gcs: bool) -> None:
        spec = self.params.specs[name]
        value = self.params[name]
        if spec.mav_type == PARAM_INT32:  # INT32 travels bit-cast in the float field, as PX4 does
            value = struct.unpack("<f", struct.pack("<i", int(value)))[0]
        self._out(from_gcs).param_value_send(
            name.encode(), value, spec.mav_type, len(self.params), self.params.index(name)
        )

    def _set_interval(self, msg_id: int, interval_us: float) -> MavResult:
        stream = _MSG_TO_STREAM.get(msg_id)
        if stream is None:
            return MavResult.ACCEPTED if msg_id in (mav.MAVLINK_MSG_ID_SYS_STATUS, 0) else MavResult.DENIED
        if interval_us < 0:
            setattr(self.rates, stream, 0.0)
        elif interval_us > 0:
            setattr(self.rates, stream, interval_us * 1e-6)
        else:
            setattr(self.rates, stream, getattr(StreamRates(), stream))
        self._next.pop(stream, None)
        self._due_s = 0.0
        return MavResult.ACCEPTED

    def _one_shot(self, msg_id: int, from_gcs: bool) -> Callable[[], None] | None:
        out = self._out(from_gcs)
        senders: dict[int, Callable[[], None]] = {
            mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION: lambda: self._autopilot_version(out),
            mav.MAVLINK_MSG_ID_HOME_POSITION: lambda: self._home(out),
            mav.MAVLINK_MSG_ID_HEARTBEAT: self.send_heartbeat,
            mav.MAVLINK_MSG_ID_SYS_STATUS: lambda: self._sys_status(out),
            mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: lambda: self._ext_state(out),
            mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: lambda: self._local_position(out),
            mav.MAVLINK_MSG_ID_ATTITUDE: lambda: self._attitude(out),
        }
        return senders.get(msg_id)

    # ------------------------------------------------------------------ outbound, wall clock
    def wall_tick(self, wall_s: float) -> None:
        """Heartbeat at 1 Hz and SYS_STATUS at 2 Hz on the wall clock, also while lockstep waits."""
        if wall_s >= self._next_heartbeat_wall:
            self._next_heartbeat_wall = wall_s + 1.0
            self.send_heartbeat()
        if wall_s >= self._next_status_wall:
            self._next_status_wall = wall_s + 0.5
            self._sys_status(self.link.mav)
            if self.gcs_link is not None:
                self._sys_status(self.gcs_link.mav)

    def send_heartbeat(self) -> None:
        """HEARTBEAT as PX4 encodes it, on both links."""
        fs = self.vehicle.fs
        base = _CUSTOM | (_ARMED if fs.armed else 0)
        state = 4 if fs.armed else (5 if fs.crashed else 3)  # ACTIVE / CRITICAL / STANDBY
        for link in (self.link, self.gcs_link):
            if link is not None:
                link.mav.heartbeat_send(_QUAD, _PX4, base, int(fs.mode), state)

    def _sys_status(self, out: mav.MAVLink) -> None:
        fs = self.vehicle.fs
        health = _SENSORS if not fs.crashed else _SENSORS & ~_MOTORS
        if not fs.crashed and not fs.armed:
            health |= _PREARM
        present = _SENSORS | _PREARM
        out.sys_status_send(present, present, health, 200, 16000, -1, 90, 0, 0, 0, 0, 0, 0)

    # ------------------------------------------------------------------ outbound, simulated time
    def sim_tick(self, sim_s: float) -> None:
        """Send every sim-time stream that is due at ``sim_s``."""
        if self.vehicle.fs.events:
            self.flush_events()
        if sim_s + 1e-9 < self._due_s:
            return
        rates = self.rates
        out = self.link.mav
        nxt = self._next
        for stream, sender in (
            ("local_position_s", self._local_position),
            ("odometry_s", self._odometry),
            ("attitude_s", self._attitude),
            ("attitude_quaternion_s", self._attitude_quaternion),
            ("extended_sys_state_s", self._ext_state),
            ("distance_sensor_s", self._distance_sensors),
            ("home_position_s", self._home),
        ):
            period = getattr(rates, stream)
            if period <= 0.0:
                continue
            due = nxt.get(stream)
            if due is None or sim_s + 1e-9 >= due:
                nxt[stream] = (due if due is not None and sim_s - due < period else sim_s) + period
                sender(out)
        if self.gcs_link is not None and sim_s + 1e-9 >= nxt.get("gcs", 0.0):
            nxt["gcs"] = sim_s + 0.1
            self._local_position(self.gcs_link.mav)
            self._attitude(self.gcs_link.mav)
            self._ext_state(self.gcs_link.mav)
        self._due_s = min(nxt.values(), default=math.inf)

    def flush_events(self) -> None:
        """Turn the flight stack's new events into STATUSTEXT (and the truth log, via the vehicle).

        Every event is a mode, armed or landed change, so a HEARTBEAT follows at once: MAVSDK updates
        armed and flight mode only on heartbeats, which run on the wall clock (pitfall P4), and in a fast
        lockstep a companion would otherwise see a disarm many simulated seconds late.
        """
        events = self.vehicle.fs.events
        if not events:
            return
        while events:
            text = events.pop(0)
            self.vehicle.log_event(text)
            self.statustext(text, severity=2 if text.startswith("crashed") else 6)
        self.send_heartbeat()

    def statustext(self, text: str, severity: int = 6) -> None:
        """STATUSTEXT on both links (severity: MAV_SEVERITY, 6 info, 4 warning, 2 critical)."""
        for link in (self.link, self.gcs_link):
            if link is not None:
                link.mav.statustext_send(severity, text[:50].encode())

    def _boot_ms(self) -> int:
        return int(self.vehicle.sim_s * 1000.0) & 0xFFFFFFFF

    def _local_position(self, out: mav.MAVLink) -> None:
        nav = self.vehicle.nav()
        out.local_position_ned_send(
            self._boot_ms(), nav.n_m, nav.e_m, nav.d_m, nav.vn_m_s, nav.ve_m_s, nav.vd_m_s
        )

    def _attitude_est(self) -> tuple[float, float, float, tuple[float, float, float]]:
        v = self.vehicle
        roll, pitch, _ = v.state.euler_rad
        p, q, r = v.state.rates_frd_rad_s
        return roll, pitch, v.nav().yaw_rad, (p, q, r + v.drift.yaw_rate_err_rad_s)

    def _attitude(self, out: mav.MAVLink) -> None:
        roll, pitch, yaw, (p, q, r) = self._attitude_est()
        out.attitude_send(self._boot_ms(), roll, pitch, yaw, p, q, r)

    def _attitude_quaternion(self, out: mav.MAVLink) -> None:
        roll, pitch, yaw, (p, q, r) = self._attitude_est()
        out.attitude_quaternion_send(self._boot_ms(), *euler_to_quat(roll, pitch, yaw), p, q, r, [0.0] * 4)

    def _odometry(self, out: mav.MAVLink) -> None:
        nav = self.vehicle.nav()
        roll, pitch, yaw, (p, q, r) = self._attitude_est()
        w, x, y, z = euler_to_quat(roll, pitch, yaw)
        # velocity in body FRD, as PX4 sends it: v_b = R^T v_ned
        vb = _ned_to_frd(roll, pitch, yaw, nav.vn_m_s, nav.ve_m_s, nav.vd_m_s)
        out.odometry_send(
            int(self.vehicle.sim_s * 1e6), 1, 12, nav.n_m, nav.e_m, nav.d_m, [w, x, y, z],
            vb[0], vb[1], vb[2], p, q, r, _NAN21, _NAN21, 0, 3, 100,
        )

    def _ext_state(self, out: mav.MAVLink) -> None:
        out.extended_sys_state_send(0, int(self.vehicle.fs.landed_state))

    def _distance_sensors(self, out: mav.MAVLink) -> None:
        ranges = self.vehicle.read_rangers()
        max_cm = round(self.vehicle.ranger_max_m * 100)
        ms = self._boot_ms()
        for spec, r in zip(RANGERS, ranges, strict=True):
            out.distance_sensor_send(ms, 2, max_cm, round(r * 100), 0, spec.sensor_id, spec.orientation, 0)

    def _home(self, out: mav.MAVLink) -> None:
        out.home_position_send(0, 0, 0, 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0)

    def _autopilot_version(self, out: mav.MAVLink) -> None:
        caps = (
            mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT
            | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
            | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
            | mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        )
        out.autopilot_version_send(caps, 0x010F0000, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, self.sysid)


def decode_setpoint(msg: mav.MAVLink_message, nav: object) -> SetpointTarget | None:
    """SET_POSITION_TARGET_LOCAL_NED -> a local-NED target, as PX4's mavlink receiver reads it.

    type_mask bits: 0-2 ignore position, 3-5 velocity, 6-8 acceleration, 10 yaw, 11 yaw rate.
    BODY_NED (8) and BODY_FRD (12) velocities are rotated by the current yaw estimate only (PX4 and
    MAVLINK.md P9); body-frame positions (BODY_OFFSET_NED 9, BODY_NED 8, BODY_FRD 12) are offsets from
    the current estimated pose, rotated by its yaw, and LOCAL_OFFSET_NED (7) offsets from the position.
    Unsupported frames are dropped (None).
    """
    frame = msg.coordinate_frame
    mask = msg.type_mask
    body = frame in (8, 9, 12)
    if frame not in (1, 7, 8, 9, 12):
        return None
    c, s = math.cos(nav.yaw_rad), math.sin(nav.yaw_rad)
    pos = vel = None
    if not mask & 0x7:
        x, y, z = msg.x, msg.y, msg.z
        if body:
            x, y = c * x - s * y, s * x + c * y
        if body or frame == 7:
            x, y, z = x + nav.n_m, y + nav.e_m, z + nav.d_m
        pos = (x, y, z)
    if not mask & 0x38:
        vx, vy = msg.vx, msg.vy
        if body:
            vx, vy = c * vx - s * vy, s * vx + c * vy
        vel = (vx, vy, msg.vz)
    if pos is None and vel is None:
        return None
    yaw = None if mask & 0x400 else float(msg.yaw) + (nav.yaw_rad if frame in (9,) else 0.0)
    yaw_rate = None if mask & 0x800 else float(msg.yaw_rate)
    return SetpointTarget(pos, vel, yaw, yaw_rate)


def _ned_to_frd(roll: float, pitch: float, yaw: float, vn: float, ve: float, vd: float) -> tuple[float, ...]:
    r"""Rotate a NED vector into body FRD: :math:`v_b = R_{zyx}(\phi, \theta, \psi)^T v_n`."""
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    x = cp * cy * vn + cp * sy * ve - sp * vd
    y = (sr * sp * cy - cr * sy) * vn + (sr * sp * sy + cr * cy) * ve + sr * cp * vd
    z = (cr * sp * cy + sr * sy) * vn + (cr * sp * sy - sr * cy) * ve + cr * cp * vd
    return (x, y, z)
