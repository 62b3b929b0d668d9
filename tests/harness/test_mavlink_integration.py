"""Real `sitl-harness serve` processes flown by the real mavsdk package (and raw pymavlink) on loopback."""

from __future__ import annotations

import asyncio
import json
import math
import os
import signal
import threading
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

from companion.protocol import LOCKSTEP_COMMIT_CMD
from sitl_harness import demo as mc
from sitl_harness.truthlog import read_truth
from tests.conftest import free_udp_base, harness_process
from tests.harness.mav_client import RawCompanion

pytestmark = pytest.mark.integration
NO_NOISE = ("--odom-init-sigma-m", "0", "--odom-drift-sigma-m", "0", "--odom-drift-yaw-sigma-deg", "0")


def _angle_deg(a_rad: float, b_rad: float) -> float:
    return abs(math.degrees((a_rad - b_rad + math.pi) % (2 * math.pi) - math.pi))


def test_mavsdk_flies_body_forward_turn_hold_land(tmp_path: Path) -> None:
    with harness_process(tmp_path, *NO_NOISE) as hp:
        async def fly() -> None:
            async with mc.connect(hp.base_port, 1) as d:
                assert await d.system.get_system_id() == 1
                await mc.body_forward_then_turn(d, altitude_m=1.5, forward_m=2.0, turn_deg=90.0)
                assert not await d.telemetry.armed()

        asyncio.run(fly())
        out = hp.stop()
    assert "stopped, log closed" in out
    poses, events = read_truth(hp.log_file())
    _t0, x0, y0, _, yaw0 = poses[0][0]
    _, x1, y1, z1, yaw1 = poses[0][-1]
    # commanded: 2 m along the start heading (north, ENU yaw 90 deg), then a right turn of 90 deg
    ex, ey = x0 + 2.0 * math.cos(yaw0), y0 + 2.0 * math.sin(yaw0)
    assert math.hypot(x1 - ex, y1 - ey) < 0.15
    assert _angle_deg(yaw1, yaw0 - math.pi / 2) < 5.0
    assert z1 < 0.15
    peak = max(p[3] for p in poses[0])
    assert 1.4 < peak < 1.75  # the take-off altitude (CG 0.1 m above the feet)
    texts = [e["event"] for e in events]
    assert "armed" in texts and "landed" in texts and any("disarmed" in t for t in texts)
    # each setpoint is logged with the autopilot's own odometry at that instant: the hold's setpoint where the
    # vehicle is, then the 2 m step ahead of it
    with hp.log_file().open("rb") as f:
        sps = [json.loads(m.data) for _, _, m in make_reader(f).iter_messages(topics=["/truth/uav0/setpoint"])]
    gaps = [math.dist(sp["pos_ned_m"][:2], sp["odom_pos_ned_m"][:2]) for sp in sps if sp["pos_ned_m"] is not None]
    assert gaps[0] < 0.05 and max(gaps) == pytest.approx(2.0, abs=0.1)
    assert all(len(sp["odom_vel_ned_m_s"]) == 3 and math.isfinite(sp["odom_yaw_rad"]) for sp in sps)


def test_three_mavsdk_clients_fly_at_once_without_crosstalk(tmp_path: Path) -> None:
    # the PX4 SITL ports exactly: UAV i on 14540 + i
    base = 14540
    altitudes = (1.0, 1.5, 2.0)
    with harness_process(tmp_path, "--base-port", str(base), *NO_NOISE, uavs=3) as hp:
        async def one(i: int) -> int:
            async with mc.connect(base + i, i + 1) as d:
                await mc.body_forward_then_turn(d, altitude_m=altitudes[i], forward_m=1.0 + i, turn_deg=0.0)
                return await d.system.get_system_id()

        async def all_three() -> list[int]:
            return list(await asyncio.gather(*(one(i) for i in range(3))))

        assert asyncio.run(all_three()) == [1, 2, 3]
        hp.stop()
    poses, _ = read_truth(hp.log_file())
    for i in range(3):
        track = poses[i]
        _, x0, y0, _, _yaw0 = track[0]
        _, x1, y1, _, _ = track[-1]
        assert max(p[3] for p in track) == pytest.approx(altitudes[i] + 0.1, abs=0.15)
        assert math.hypot(x1 - x0, y1 - y0) == pytest.approx(1.0 + i, abs=0.15)


def test_offboard_rejected_without_stream_and_failsafe_when_it_stops(tmp_path: Path) -> None:
    with harness_process(tmp_path, "--param", "COM_FAIL_ACT_T=2", *NO_NOISE) as hp, \
            RawCompanion(hp.base_port, 1) as c:
        assert c.command(400, 1) == 0  # arm
        assert c.command(22, *([math.nan] * 7)) == 0  # take-off to MIS_TAKEOFF_ALT
        assert c.recv("LOCAL_POSITION_NED", 30, lambda m: m.z < -2.3) is not None
        assert c.set_mode(6) == 1  # OFFBOARD without a stream: TEMPORARILY_REJECTED
        for _ in range(10):
            c.position(0.0, 0.0, -2.5)
            c.recv("LOCAL_POSITION_NED", 1.0)
        assert c.set_mode(6) == 0
        modes = []

        def mode_is(custom: int):
            return lambda m: m.get_srcSystem() == 1 and m.custom_mode == custom and modes.append(custom) is None

        assert c.recv("HEARTBEAT", 3, mode_is(6 << 16)) is not None
        # the stream stops: hold (AUTO.LOITER) after COM_OF_LOSS_T, land after COM_FAIL_ACT_T
        assert c.recv("HEARTBEAT", 5, mode_is((4 << 16) | (3 << 24))) is not None
        assert c.recv("HEARTBEAT", 6, mode_is((4 << 16) | (6 << 24))) is not None
        assert c.recv("HEARTBEAT", 20, lambda m: m.get_srcSystem() == 1 and not m.base_mode & 128) is not None
    _, events = read_truth(hp.log_file())
    texts = [e["event"] for e in events]
    assert any("failsafe: offboard setpoints lost" in t for t in texts)
    assert any("failsafe: landing" in t for t in texts)


def test_unknown_command_is_unsupported_and_params_answer(tmp_path: Path) -> None:
    with harness_process(tmp_path) as hp, RawCompanion(hp.base_port, 1) as c:
        assert c.command(31337) == 3  # UNSUPPORTED, not silence
        c.conn.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", 1.5, 9)
        pv = c.recv("PARAM_VALUE", 3, lambda m: m.param_id == "MIS_TAKEOFF_ALT")
        assert pv is not None and pv.param_value == pytest.approx(1.5)
        assert c.command(512, 242) == 0
        assert c.recv("HOME_POSITION", 3) is not None
        status = c.recv("SYS_STATUS", 3)
        assert status.onboard_control_sensors_health & 0x40  # VISION_POSITION: local position without GPS
        assert status.onboard_control_sensors_health & 0x10000000  # pre-arm checks pass
        assert not status.onboard_control_sensors_present & 0x20  # no GPS


def test_lockstep_same_seed_same_trajectory_bit_for_bit(tmp_path: Path) -> None:
    def mission(run: int) -> list:
        with harness_process(tmp_path / f"run{run}", "--clock", "lockstep", "--seed", "7") as hp, \
                RawCompanion(hp.base_port, 1) as c:
            c.heartbeat()
            assert c.command(400, 1) == 0
            c.conn.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", 1.2, 9)
            assert c.recv("PARAM_VALUE", 3) is not None
            assert c.command(22, *([math.nan] * 7)) == 0
            for _ in range(4):
                c.step(1.0)
            c.position(1.0, 0.5, -1.2, 0.5)
            assert c.set_mode(6) == 0
            for k in range(6):
                c.position(1.0 + 0.3 * k, 0.5, -1.2, 0.5)
                c.step(1.0)
            out = hp.stop()
            assert "stopped" in out
            poses, _ = read_truth(hp.log_file())
            return poses[0]

    a, b = mission(0), mission(1)
    assert len(a) == len(b) > 200
    assert a == b
    assert a[-1][0] == pytest.approx(10.0, abs=0.05)  # ten committed seconds, not one more
    assert math.hypot(a[-1][1] - a[0][1], a[-1][2] - a[0][2]) > 1.0  # it flew


def test_lockstep_drops_a_silent_companion_and_goes_on(tmp_path: Path) -> None:
    args = ("--clock", "lockstep", "--join-timeout-s", "2", "--step-timeout-s", "2")
    with harness_process(tmp_path, *args, uavs=2) as hp, RawCompanion(hp.base_port, 1) as c, \
            RawCompanion(hp.base_port + 1, 2) as silent:
        c.heartbeat()
        silent.heartbeat()  # ready, but it never commits: 2 s later it is dropped
        for _ in range(3):
            c.step(1.0, timeout_s=10.0)
        hp.stop()
    poses, events = read_truth(hp.log_file())
    assert any("uav1 dropped" in e["event"] and e["uav"] == 1 for e in events)
    assert poses[0][-1][0] == pytest.approx(3.0, abs=0.05)


def test_lockstep_waits_for_a_companion_until_it_is_ready(tmp_path: Path) -> None:
    """The join time-out counts from a companion's first heartbeat: one still building its planner holds the clock."""
    args = ("--clock", "lockstep", "--join-timeout-s", "1", "--step-timeout-s", "1")
    with harness_process(tmp_path, *args, uavs=2) as hp, RawCompanion(hp.base_port, 1) as c:
        c.heartbeat()
        c.seq += 1
        c.conn.mav.command_long_send(1, 1, LOCKSTEP_COMMIT_CMD, 0, 1.0, c.seq, 0, 0, 0, 0, 0)
        done = lambda m: m.command == LOCKSTEP_COMMIT_CMD and m.result_param2 == c.seq and m.result == 0  # noqa: E731
        assert c.recv("COMMAND_ACK", 3.0, done) is None  # uav1 not heard: the clock waits, past the join time-out
        with RawCompanion(hp.base_port + 1, 2) as late:
            late.heartbeat()  # ready; it never commits: 1 s later it is dropped and uav0's step completes
            assert c.recv("COMMAND_ACK", 5.0, done) is not None
        hp.stop()
    _, events = read_truth(hp.log_file())
    assert any("uav1 dropped" in e["event"] for e in events)


def test_gcs_sees_every_vehicle(tmp_path: Path) -> None:
    gcs_port = free_udp_base(1)
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=255, source_component=190)
    try:
        with harness_process(tmp_path, uavs=3, gcs_port=gcs_port):
            seen: set[int] = set()
            for _ in range(200):
                hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=3)
                if hb is not None:
                    seen.add(hb.get_srcSystem())
                if seen == {1, 2, 3}:
                    break
            assert seen == {1, 2, 3}
    finally:
        gcs.close()


def test_sigterm_stops_cleanly_with_log_closed(tmp_path: Path) -> None:
    with harness_process(tmp_path, uavs=2) as hp:
        out = hp.stop(signal.SIGTERM)
        assert hp.proc.returncode == 0
        assert "stopped, log closed" in out
    from mcap.reader import make_reader

    with hp.log_file().open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics.message_count > 0


def test_more_uavs_than_starts_are_laid_out_along_the_start_line(tmp_path: Path) -> None:
    with harness_process(tmp_path, "--duration-s", "0.5", uavs=5) as hp:
        hp.proc.wait(timeout=30)
    poses, _ = read_truth(hp.log_file())
    starts = [(track[0][1], track[0][2]) for track in poses.values()]
    assert len(starts) == 5
    assert min(math.dist(a, b) for i, a in enumerate(starts) for b in starts[i + 1:]) >= 0.99


def _three_frames(tmp_path: Path, *args: str) -> list:
    """UAV 1's first three camera frames from a `serve` with ``args``."""
    from companion.vision.camera import SimCameraSource
    from companion.vision.geometry import CameraIntrinsics
    from tests.conftest import free_tcp_base

    port = free_tcp_base(2)
    intr = CameraIntrinsics.from_hfov(640, 480, 70.0)
    with harness_process(tmp_path, *args, uavs=2, camera_base_port=port) as hp:
        assert any(f"tcp://127.0.0.1:{port + 1}" in line for line in hp.banner)
        with SimCameraSource("127.0.0.1", port + 1, intr) as cam:
            frames = []
            for _ in range(100):
                frame = cam.read(timeout_s=2.0)
                if frame is not None:
                    frames.append(frame)
                if len(frames) == 3:
                    break
    assert len(frames) == 3
    assert all(f.image.shape == (480, 640) and f.image.dtype.name == "uint8" for f in frames)
    assert frames[0].t_s < frames[1].t_s < frames[2].t_s
    return frames


def test_downward_camera_streams_frames_on_simulated_time(tmp_path: Path) -> None:
    frames = _three_frames(tmp_path, "--camera-frames", "full")
    assert frames[0].image.mean() > 30  # the lit floor 10 cm below the camera, not a black frame
    assert (frames[0].image != frames[1].image).any()  # sensor noise differs frame to frame


def test_a_frame_no_tag_can_show_in_is_uniform_grey_by_default(tmp_path: Path) -> None:
    """UAV 1 stands on the floor far from every tag: with ``--camera-frames tags`` (the default) its frames are sent
    without being rendered."""
    from sitl_harness.server import TAGLESS_GREY

    frames = _three_frames(tmp_path)
    assert all((f.image == TAGLESS_GREY).all() for f in frames)


def test_a_companion_that_ended_before_it_was_heard_is_dropped_at_once() -> None:
    """`run` tells the harness when a companion's process ends: one that never connected no longer holds the clock."""
    from sitl_harness.server import Harness, HarnessConfig
    from tests.conftest import SCENARIO_ONE

    cfg = HarnessConfig(SCENARIO_ONE, n_uavs=2, clock="lockstep", base_port=free_udp_base(2), gcs_port=0,
                        camera_base_port=0)
    with Harness(cfg) as harness:
        loop = threading.Thread(target=harness.run)
        loop.start()
        try:
            time.sleep(1.0)
            assert harness.lockstep.drops == []  # neither heard: the clock waits for both
            harness.companion_ended(1)
            time.sleep(0.5)
            assert harness.lockstep.drops == [(1, 0)] and harness.lockstep.rejoins == []
        finally:
            harness.stop()
            loop.join(timeout=10)
