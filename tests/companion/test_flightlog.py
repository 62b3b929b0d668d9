"""The flight log: round trip through mcap + mcap_protobuf, crash survival, write-failure resilience."""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from companion.config import load_config
from companion.flightlog import FlightLog, prune_logs, read_flight_log, recover_flight_log

ROOT = Path(__file__).resolve().parents[2]
N_STEPS = 8
DT_S = 0.5


def write_mission(fl: FlightLog) -> None:
    """A short mission: N_STEPS steps of every kind of message at t = 1.0 + k DT_S."""
    for k in range(N_STEPS):
        t = 1.0 + k * DT_S
        fl.pose(t, 0.1 * k, -1.0, 1.5, math.pi / 2, np.diag([0.04, 0.05, 0.01]))
        fl.rangers(t, [1.0, 2.0, 3.0, 4.0, 1.3, 1.5])
        fl.camera_jpeg(t, np.full((48, 64, 3), 40 * k % 255, np.uint8))
        fl.explored(t, (13, 12), 1.0, (-6.0, -2.5), [0, 13, 14 + k])
        fl.ekf(t, {"x_m": 0.1 * k, "y_m": -1.0, "z_m": 1.5, "yaw_rad": math.pi / 2,
                   "covariance": np.diag([0.04, 0.05, 0.01]), "innovations": [{"name": "forward", "innov": 0.01}]})
        fl.autopilot(t, {"odom_t_s": t - 0.01, "n_m": -1.0, "e_m": 0.1 * k, "d_m": -1.5, "vn_m_s": 0.0,
                         "ve_m_s": 0.2, "vd_m_s": 0.0, "yaw_ned_rad": 0.0})
        fl.action(t, k, "Forward", "planner", "max Q")
        fl.planner(t, {"episodes": np.int64(500), "q": [1.0, float("nan")]})
        fl.log_line(t, logging.INFO, f"step {k}")
    fl.detection(4.0, 2, 3.5, 7.5, np.diag([0.01, 0.02]))
    fl.fault(4.2, "link_loss", "no heartbeat for 3 s")


def test_round_trip(tmp_path: Path) -> None:
    cfg = load_config(ROOT / "deploy" / "config" / "sim-uav0.toml")
    path = tmp_path / "mission.mcap"
    with FlightLog(path, cfg.to_dict(), seed=7, version="0.1.0", uav_name="uav0", camera_jpeg_hz=1.0) as fl:
        write_mission(fl)
        assert not fl.faults and fl.dropped == 0

    expected = {
        "/uav0/pose": N_STEPS, "/uav0/odometry": N_STEPS, "/tf": N_STEPS,
        **{f"/uav0/ranger/{n}": N_STEPS for n in ("forward", "back", "left", "right", "up", "down")},
        "/uav0/camera/jpeg": 4,  # 1 Hz of mission time over 3.5 s at 2 Hz: t = 1, 2, 3, 4
        "/uav0/explored": N_STEPS, "/uav0/ekf": N_STEPS, "/uav0/actions": N_STEPS, "/uav0/planner": N_STEPS,
        "/uav0/log": N_STEPS, "/uav0/detections": 1, "/uav0/faults": 1, "/uav0/autopilot": N_STEPS,
    }
    schemas = {"/uav0/pose": "foxglove.PoseInFrame", "/uav0/odometry": "foxglove.Odometry",
               "/tf": "foxglove.FrameTransform", "/uav0/ranger/up": "foxglove.LaserScan",
               "/uav0/camera/jpeg": "foxglove.CompressedImage", "/uav0/explored": "foxglove.Grid",
               "/uav0/detections": "foxglove.SceneUpdate", "/uav0/log": "foxglove.Log",
               "/uav0/ekf": "uav_search.EkfState", "/uav0/actions": "uav_search.Action",
               "/uav0/faults": "uav_search.Fault", "/uav0/planner": "uav_search.PlannerStep",
               "/uav0/autopilot": "uav_search.AutopilotOdometry"}

    factory = DecoderFactory()
    decoders = {}
    counts: Counter[str] = Counter()
    times: dict[str, list[int]] = {}
    decoded: dict[str, list] = {}
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[factory])
        summary = reader.get_summary()
        assert summary is not None  # a closed log is complete and indexed
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            counts[channel.topic] += 1
            times.setdefault(channel.topic, []).append(message.log_time)
            if channel.topic in schemas:
                assert schema.name == schemas[channel.topic], channel.topic
            if channel.message_encoding == "json":
                assert schema.encoding == "jsonschema"
                assert json.loads(schema.data)["title"] == schema.name
                decoded.setdefault(channel.topic, []).append(json.loads(message.data))
            else:
                if schema.id not in decoders:
                    decoders[schema.id] = factory.decoder_for(channel.message_encoding, schema)
                decoded.setdefault(channel.topic, []).append(decoders[schema.id](message.data))
    assert dict(counts) == expected

    step_ns = [round((1.0 + k * DT_S) * 1e9) for k in range(N_STEPS)]
    for topic in ("/uav0/pose", "/tf", "/uav0/ranger/down", "/uav0/ekf", "/uav0/log", "/uav0/explored"):
        assert times[topic] == step_ns, topic  # log time = the t_s given, monotonic
    assert times["/uav0/camera/jpeg"] == [1_000_000_000, 2_000_000_000, 3_000_000_000, 4_000_000_000]
    assert times["/uav0/detections"] == [4_000_000_000] and times["/uav0/faults"] == [4_200_000_000]

    # message contents and their own timestamps
    pose = decoded["/uav0/pose"][3]
    assert pose.frame_id == "world" and pose.timestamp.seconds == 2 and pose.timestamp.nanos == 500_000_000
    assert pose.pose.position.x == pytest.approx(0.3) and pose.pose.orientation.z == pytest.approx(math.sqrt(0.5))
    odom = decoded["/uav0/odometry"][0]
    cov = np.array(odom.pose_covariance).reshape(6, 6)
    assert cov[0, 0] == pytest.approx(0.04) and cov[1, 1] == pytest.approx(0.05) and cov[5, 5] == pytest.approx(0.01)
    tf = decoded["/tf"][0]
    assert (tf.parent_frame_id, tf.child_frame_id) == ("world", "uav0/base_link")
    scan = decoded["/uav0/ranger/left"][0]
    assert list(scan.ranges) == pytest.approx([3.0]) and scan.frame_id == "uav0/base_link"
    img = decoded["/uav0/camera/jpeg"][0]
    assert img.format == "jpeg" and bytes(img.data[:2]) == b"\xff\xd8"
    grid = decoded["/uav0/explored"][2]
    cells = np.frombuffer(grid.data, np.uint8)
    assert grid.column_count == 12 and cells.size == 13 * 12 and set(np.flatnonzero(cells)) == {0, 13, 16}
    assert (grid.pose.position.x, grid.pose.position.y) == (-6.0, -2.5)
    ent = decoded["/uav0/detections"][0].entities[0]
    assert ent.id == "tag2" and ent.spheres[0].pose.position.x == pytest.approx(3.5) and "tag 2" in ent.texts[0].text
    assert decoded["/uav0/log"][5].message == "step 5"
    ekf = decoded["/uav0/ekf"][1]
    assert ekf["t_s"] == 1.5 and ekf["covariance"][1][1] == pytest.approx(0.05) and ekf["innovations"][0]["innov"]
    assert decoded["/uav0/actions"][2] == {"t_s": 2.0, "step": 2, "action": "Forward", "source": "planner",
                                          "reason": "max Q"}
    assert decoded["/uav0/planner"][0]["q"] == [1.0, None]
    assert decoded["/uav0/autopilot"][3]["ve_m_s"] == 0.2 and decoded["/uav0/autopilot"][3]["e_m"] == pytest.approx(0.3)
    assert decoded["/uav0/faults"][0]["kind"] == "link_loss"

    assert metadata["mission"]["seed"] == "7" and metadata["mission"]["version"] == "0.1.0"
    assert metadata["config"]["uav.index"] == "0"
    assert metadata["config"]["autopilot.url"] == "udpin://127.0.0.1:14540"
    assert metadata["config"]["mission.d_c_m"] == "[0.3, 0.3, 0.3]"

    # the tolerant reader agrees
    contents = read_flight_log(path)
    assert not contents.truncated
    assert Counter(m.topic for m in contents.messages) == counts
    assert json.loads(contents.attachments["config.json"])["uav"]["index"] == 0


def test_directory_names_the_file(tmp_path: Path) -> None:
    with FlightLog(tmp_path / "logs", {}, seed=3, version="x", uav_name="uav2") as fl:
        fl.pose(0.0, 0, 0, 0, 0)
    assert fl.path is not None and fl.path.parent == tmp_path / "logs"
    assert fl.path.name.startswith("uav2-") and fl.path.name.endswith("-seed3.mcap")
    with FlightLog(tmp_path / "logs", {}, seed=3, version="x", uav_name="uav2") as fl2:
        pass
    assert fl2.path != fl.path  # never overwrites


def test_logging_handler(tmp_path: Path) -> None:
    path = tmp_path / "h.mcap"
    logger = logging.getLogger("companion.test_handler")
    logger.setLevel(logging.DEBUG)
    with FlightLog(path, {}, 0, "x") as fl:
        h = fl.handler(level=logging.INFO)
        logger.addHandler(h)
        try:
            fl.pose(12.5, 0, 0, 0, 0)
            logger.debug("not forwarded")
            logger.warning("battery %d %%", 30)
            logging.getLogger("foxglove.log_sink_set").warning("not forwarded either")
        finally:
            logger.removeHandler(h)
    logs = read_flight_log(path).topic("/uav0/log")
    assert len(logs) == 1
    msg = logs[0].message
    assert msg.message == "battery 30 %" and msg.name == "companion.test_handler" and msg.level == 3  # WARNING
    assert logs[0].log_time_ns == 12_500_000_000  # stamped with the mission clock


_CRASH_SCRIPT = textwrap.dedent(
    """
    import os, signal, sys, time
    from companion.flightlog import FlightLog
    fl = FlightLog(sys.argv[1], {"uav": {"index": 0}}, 5, "crash-test", flush_s=0.25)
    t0 = time.monotonic()
    k = 0
    while time.monotonic() - t0 < 2.0:
        fl.pose(0.05 * k, 0.0, 0.0, 1.0, 0.0)
        fl.action(0.05 * k, k, "Hover", "policy")
        print(k, time.monotonic() - t0, flush=True)
        k += 1
        time.sleep(0.02)
    os.kill(os.getpid(), signal.SIGKILL)
    """
)


def test_sigkill_leaves_a_readable_file(tmp_path: Path) -> None:
    path = tmp_path / "crash.mcap"
    proc = subprocess.run([sys.executable, "-c", _CRASH_SCRIPT, str(path)], capture_output=True, text=True,
                          cwd=ROOT, timeout=30)
    assert proc.returncode == -signal.SIGKILL
    rows = [line.split() for line in proc.stdout.splitlines()]
    written = [(int(k), float(t)) for k, t in rows]
    t_kill = written[-1][1]
    must_have = [k for k, t in written if t < t_kill - 0.25 - 0.3]  # all but the last flush period (+ margin)
    assert len(must_have) > 20

    contents = read_flight_log(path)
    assert contents.truncated  # no summary: the process died
    assert contents.metadata["mission"]["version"] == "crash-test"
    actions = [m.message["step"] for m in contents.topic("/uav0/actions")]
    poses = contents.topic("/uav0/pose")
    assert actions == list(range(len(actions)))  # a prefix, in order
    assert len(actions) >= len(must_have) and len(poses) >= len(must_have)
    times = [m.log_time_ns for m in poses]
    assert times == sorted(times) and times[:3] == [0, 50_000_000, 100_000_000]

    # the stock stream reader reads the same prefix (and stops at the unfinished chunk)
    from mcap.records import Message
    from mcap.stream_reader import StreamReader

    n = 0
    with path.open("rb") as f, contextlib.suppress(Exception):  # the unfinished last chunk
        for rec in StreamReader(f).records:
            n += isinstance(rec, Message)
    assert n == len(contents.messages)

    # recovery rewrites a complete, indexed file
    fixed = tmp_path / "fixed.mcap"
    assert recover_flight_log(path, fixed) == len(contents.messages)
    with fixed.open("rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None
        assert sum(1 for _ in reader.iter_messages()) == len(contents.messages)
        assert {m.name for m in reader.iter_metadata()} == {"config", "mission"}


def test_flush_period_bounds_the_loss(tmp_path: Path) -> None:
    path = tmp_path / "live.mcap"
    with FlightLog(path, {}, 0, "x", flush_s=0.1) as fl:
        fl.action(1.0, 1, "Hover", "policy")
        time.sleep(0.4)  # the background flusher runs even when the mission loop is blocked
        assert [m.message["step"] for m in read_flight_log(path).topic("/uav0/actions")] == [1]


class _FailingWriter:
    """Delegates to the real writer until ``fail_after`` flushes, then raises as a full disk does."""

    def __init__(self, real: object, fail_after: int) -> None:
        self.real = real
        self.fail_after = fail_after
        self.flushes = 0

    def flush(self) -> None:
        self.flushes += 1
        if self.flushes > self.fail_after:
            raise RuntimeError("FoxgloveError: MCAP error: No space left on device")
        self.real.flush()  # type: ignore[attr-defined]

    def close(self) -> None:
        self.real.close()  # type: ignore[attr-defined]


def test_write_failure_is_counted_not_raised(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    path = tmp_path / "fail.mcap"
    fl = FlightLog(path, {}, 0, "x", flush_s=10.0)
    fl._writer = _FailingWriter(fl._writer, fail_after=1)
    fl.action(0.0, 0, "Hover", "policy")
    fl.flush()  # ok
    fl.action(1.0, 1, "Hover", "policy")
    with caplog.at_level(logging.ERROR, logger="companion.flightlog"):
        fl.fault(2.0, "x", "y")  # flushes: the writer fails
    assert fl.faults["write"] == 1 and not fl.ok
    assert any("write error" in r.getMessage() for r in caplog.records)
    for k in range(5):  # the mission goes on
        fl.pose(3.0 + k, 0, 0, 0, 0)
        fl.camera_jpeg(3.0 + k, np.zeros((8, 8), np.uint8))
        fl.ekf(3.0 + k, {"x_m": 0})
    fl.flush()
    fl.close()
    fl.close()
    assert fl.faults["write"] == 1 and fl.dropped == 15
    steps = [m.message["step"] for m in read_flight_log(path).topic("/uav0/actions")]
    assert steps[:1] == [0]  # what was flushed before the failure is on disk


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full")
def test_disk_full(tmp_path: Path) -> None:
    link = tmp_path / "full.mcap"
    link.symlink_to("/dev/full")
    with FlightLog(link, {"a": 1}, 0, "x", flush_s=0.05) as fl:
        for k in range(200):
            fl.ekf(0.1 * k, {"x_m": 1.0, "pad": "x" * 100})
        assert fl.faults["write"] >= 1 and fl.dropped > 0 and not fl.ok


def test_unwritable_location(tmp_path: Path) -> None:
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    with FlightLog(blocker / "logs" / "m.mcap", {}, 0, "x") as fl:
        fl.pose(0.0, 0, 0, 0, 0)
        fl.log_line(0.0, "INFO", "hello")
    assert fl.faults["open"] == 1 and fl.dropped == 2 and not fl.ok


def test_bad_values_are_counted(tmp_path: Path) -> None:
    path = tmp_path / "bad.mcap"
    with FlightLog(path, {}, 0, "x") as fl:
        fl.pose(0.0, 0, 0, 0, 0, cov=np.eye(2))  # wrong covariance shape
        fl.rangers(0.0, [1.0, 2.0], orientations=("forward", "sideways"))  # unknown ranger
        fl.pose(1.0, 0, 0, 0, 0)
    assert fl.faults["encode"] == 2
    assert len(read_flight_log(path).topic("/uav0/pose")) == 1


def test_prune_logs(tmp_path: Path) -> None:
    for k in range(5):
        p = tmp_path / f"m{k}.mcap"
        p.write_bytes(b"x" * 1000)
        os.utime(p, (1000 + k, 1000 + k))
    deleted = prune_logs(tmp_path, keep_n=3, keep_gb=1.0)
    assert sorted(p.name for p in deleted) == ["m0.mcap", "m1.mcap"]
    deleted = prune_logs(tmp_path, keep_n=10, keep_gb=1.5e-6)  # 1500 bytes: one file
    assert sorted(p.name for p in deleted) == ["m2.mcap", "m3.mcap"]
    assert [p.name for p in tmp_path.iterdir()] == ["m4.mcap"]
