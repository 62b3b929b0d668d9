"""The live view (sitl_harness.live and its parts): reading a growing MCAP file, a harness streamed to a client."""

from __future__ import annotations

import json
import threading
from pathlib import Path

import foxglove
import pytest

from sitl_harness.live import LiveMission
from sitl_harness.live_sinks import LiveOptions, is_loopback
from sitl_harness.mcap_tail import McapTail
from sitl_harness.server import Harness, HarnessConfig
from sitl_harness.sim import SimConfig
from tests.conftest import SCENARIO_ONE, free_udp_base
from tests.harness.foxglove_client import FoxgloveClient


def _write(path: Path, n: int) -> None:
    ctx = foxglove.Context()
    with foxglove.open_mcap(str(path), context=ctx, allow_overwrite=True) as writer:
        channel = foxglove.Channel("/n", schema={"type": "object"}, context=ctx)
        for i in range(n):
            channel.log({"i": i}, log_time=i * 1_000_000)
            if i == n // 2:
                writer.flush()


def test_a_growing_file_is_read_whole_records_at_a_time_each_message_once(tmp_path: Path) -> None:
    whole = tmp_path / "whole.mcap"
    _write(whole, 40)
    data = whole.read_bytes()
    growing = tmp_path / "growing.mcap"
    growing.write_bytes(b"")
    seen: list[int] = []
    with McapTail(growing) as tail, growing.open("ab") as writer:
        written = 0
        for cut in (5, 200, len(data) // 2, len(data) // 2 + 7, len(data) - 3, len(data)):  # cuts inside records
            writer.write(data[written:cut])
            writer.flush()
            written = cut
            for rec in tail.poll():
                assert (rec.topic, rec.message_encoding, rec.log_time_ns) == ("/n", "json", len(seen) * 1_000_000)
                seen.append(json.loads(rec.data)["i"])
        assert seen == list(range(40))
        assert tail.finished and tail.poll() == []


def test_only_loopback_addresses_are_loopback() -> None:
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.10") and not is_loopback("example.org")


@pytest.fixture
def harness() -> Harness:
    cfg = HarnessConfig(scenario=SCENARIO_ONE, n_uavs=2, clock="realtime", speed=4.0, base_port=free_udp_base(2),
                        gcs_port=0, camera_base_port=0, sim=SimConfig(physics="python"))
    with Harness(cfg) as h:
        yield h


def test_unwatched_the_view_does_nothing_watched_it_streams_every_uav_and_the_latched_map(harness: Harness) -> None:
    with LiveMission(harness, LiveOptions(port=0)) as live:
        harness.run(until_sim_s=0.5)
        assert not live.server.watched
        assert live.view.scene.truth_at(0, 0.0) is None  # not even sampled

        topics = {"/truth/uav0/pose", "/truth/uav1/pose", "/map", "/live/team"}
        result: list[object] = []

        def watch() -> None:
            with FoxgloveClient(live.server.url, want=lambda t: t in topics, connect_timeout_s=10) as client:
                client.run(until_s=30, done=lambda seen: all(len(seen.messages.get(t, ())) >= 3 for t in topics
                                                                if t != "/map") and "/map" in seen.messages)
                result.append(client)

        watcher = threading.Thread(target=watch)
        watcher.start()
        assert live.server.wait_watched(10.0)
        harness.run(until_sim_s=3.0)
        watcher.join(timeout=30)
    (client,) = result
    for i in range(2):
        poses = client.decode(f"/truth/uav{i}/pose")
        assert len(poses) >= 3 and all(p.frame_id == "world" for p in poses)
        assert poses[-1].pose.position.y == pytest.approx(harness.sim.truth_enu(i)[0][1], abs=0.05)
    (map_update,) = client.decode("/map")[:1]
    assert map_update.entities[0].id == "map"  # sent to the client that subscribed after it was first logged
