"""The live view end to end: a real Foxglove WebSocket client watches `sitl-harness run --live`, then its replay."""

from __future__ import annotations

import math
import signal
import subprocess
import sys
from pathlib import Path

from companion.flightlog import read_flight_log
from companion.world import load_scenario
from tests.conftest import SCENARIO_ONE, free_tcp_base
from tests.harness.foxglove_client import FoxgloveClient
from tests.system.test_team import MISSION_WALL_S, finish, mission, run

SAME = ("found", "found_by", "time_to_find_s", "target_error_m", "collisions", "coverage_fraction", "messages_sent")


def _inside_hall(pose: object) -> bool:
    hall = load_scenario(SCENARIO_ONE).hall
    p = pose.pose.position
    return all(map(math.isfinite, (p.x, p.y, p.z))) and hall.x_min_m <= p.x <= hall.x_max_m \
        and hall.y_min_m <= p.y <= hall.y_max_m and -0.1 <= p.z <= hall.ceiling_m


def test_a_client_watches_every_uav_live_and_the_mission_is_the_one_flown_unwatched(tmp_path: Path) -> None:
    port = free_tcp_base(1)
    with mission(tmp_path / "live", "--live", str(port), seed=2) as proc:
        with FoxgloveClient(f"ws://127.0.0.1:{port}", want=lambda topic: "/camera/" not in topic) as client:
            seen = client.run(until_s=MISSION_WALL_S)
        watched = finish(proc, tmp_path / "live")
    assert seen.closed  # the server stopped with the mission
    assert "time" in seen.server_info["capabilities"]
    topics = {ch["topic"]: ch for ch in seen.channels.values()}
    for i in range(3):
        ch = topics[f"/truth/uav{i}/pose"]
        assert (ch["encoding"], ch["schemaName"], ch["schemaEncoding"]) == ("protobuf", "foxglove.PoseInFrame",
                                                                            "protobuf")
        poses = client.decode(f"/truth/uav{i}/pose")
        assert len(poses) > 50, (i, len(poses))
        assert all(p.frame_id == "world" and _inside_hall(p) for p in poses)
        assert max(p.pose.position.z for p in poses) > 0.5  # it flew
        assert topics[f"/uav{i}/ekf"]["encoding"] == "json"  # the companion's own log, forwarded
        assert client.decode(f"/uav{i}/ekf"), i
        assert client.decode(f"/live/uav{i}/error"), i
    for topic in ("/map", "/targets", "/live/team", "/live/mesh", "/live/explored"):
        assert topics[topic]["schemaName"] == "foxglove.SceneUpdate", topic
    assert len(client.decode("/map")[0].entities[0].cubes) == len(load_scenario(SCENARIO_ONE).boxes)
    assert any(e.lines for u in client.decode("/live/mesh") for e in u.entities)  # deliveries were drawn
    assert seen.times_ns == sorted(seen.times_ns) and seen.times_ns[-1] > 10e9  # simulated time

    unwatched = run(tmp_path / "plain", seed=2)
    for summary in (watched, unwatched):  # a mission out of the lockstep (a loaded machine) says why it differs
        assert summary["valid"], summary["invalid_reasons"]
    assert {k: watched[k] for k in SAME} == {k: unwatched[k] for k in SAME}
    assert watched["found"]

    # the same run's logs, replayed into the same view
    replay_port = free_tcp_base(1)
    cmd = [sys.executable, "-m", "sitl_harness.cli", "replay", str(tmp_path / "live"), "--live", str(replay_port),
           "--speed", "20", "--wait-s", "120"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        with FoxgloveClient(f"ws://127.0.0.1:{replay_port}", want=lambda topic: "/camera/" not in topic) as client:
            replayed = client.run(until_s=120)
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            proc.wait(timeout=10)
    assert proc.returncode == 0, out
    assert replayed.closed
    for i in range(3):
        assert len(client.decode(f"/truth/uav{i}/pose")) > 50
        assert client.decode(f"/live/uav{i}/error"), i
    assert any(e.lines for u in client.decode("/live/mesh") for e in u.entities)
    assert {ch["topic"] for ch in replayed.channels.values()} >= set(topics)  # the same view (and the setpoints)

    # the view's own topics written beside the logs, so that DIR/*.mcap opened together show it too
    done = subprocess.run([*cmd[:5], "--mcap"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    scene = read_flight_log(tmp_path / "live" / "scene.mcap")
    assert {m.topic for m in scene.messages} >= {"/live/team", "/live/mesh", "/live/explored", "/targets"}
    assert not {m.topic for m in scene.messages} & {"/map", "/uav0/ekf"}  # not a copy of the logs
