"""The mesh network emulator: the link model on given times, the [network] table, the options, the relay."""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import math
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from companion.protocol import LOCKSTEP_COMMIT_CMD
from companion.world import KnownMap, ScenarioError, load_scenario
from sitl_harness.net_options import add_net_arguments, net_config_from_args
from sitl_harness.netem import Delivery, NetworkModel, obstacles_crossed
from sitl_harness.netspec import NetworkSpec, NetworkSpecError, Partition, scenario_network
from sitl_harness.truthlog import read_network_stats
from tests.conftest import ROOT, SCENARIO_ONE, free_udp_base, harness_process
from tests.harness.mav_client import RawCompanion

DATAGRAM = b"m" * 63  # a scenario-one mesh message's size


def _binomial_ok(k: int, n: int, p: float, sigmas: float = 5.0) -> bool:
    return abs(k - n * p) <= sigmas * math.sqrt(n * p * (1 - p)) + 1


def _send_all(model: NetworkModel, times_s: list[float], sender: int = 0,
              payload: bytes | None = None) -> list[Delivery]:
    """Offer one datagram per time (payload: its index, unless given), routing as the harness does, then drain."""
    out: list[Delivery] = []
    for k, t in enumerate(times_s):
        out += model.pop_due(t)
        model.offer(sender, payload if payload is not None else k.to_bytes(4, "big") + DATAGRAM, t)
        model.route()
    return out + model.pop_due(math.inf)


def _index(d: Delivery) -> int:
    return int.from_bytes(d.data[:4], "big")


@pytest.fixture(scope="module")
def map_one() -> KnownMap:
    return KnownMap(load_scenario(SCENARIO_ONE))


# ------------------------------------------------------------------------------------------ link model


def test_loss_rate_is_binomial_and_counted() -> None:
    n = 4000
    model = NetworkModel(NetworkSpec(loss=0.3), 2, seed=3)
    got = _send_all(model, [k * 0.01 for k in range(n)])
    lost = n - len(got)
    assert _binomial_ok(lost, n, 0.3)
    link = model.stats()["links"]["0->1"]
    assert link["dropped"]["loss"] == lost and link["delivered"] == len(got) and link["in_flight"] == 0
    assert model.stats()["links"]["1->0"]["offered"] == 0


def test_latency_is_fixed_and_jitter_uniform() -> None:
    times = [k * 1.0 for k in range(2000)]
    exact = _send_all(NetworkModel(NetworkSpec(latency_ms=100), 2), times)
    assert all(d.t_s - times[_index(d)] == pytest.approx(0.1, abs=1e-12) for d in exact)
    jittered = _send_all(NetworkModel(NetworkSpec(latency_ms=100, jitter_ms=20), 2, seed=1), times)
    delay = np.array([d.t_s - times[_index(d)] for d in jittered])
    assert len(delay) == 2000
    assert delay.min() >= 0.08 - 1e-9 and delay.max() <= 0.12 + 1e-9
    assert delay.mean() == pytest.approx(0.1, abs=0.002)
    assert delay.std() == pytest.approx(0.02 / math.sqrt(3), rel=0.1)  # U(-J, J) has sd J / sqrt(3)


def test_duplicates_arrive_twice() -> None:
    n = 4000
    model = NetworkModel(NetworkSpec(duplicate=0.25, latency_ms=50, jitter_ms=10), 2, seed=5)
    got = _send_all(model, [k * 0.5 for k in range(n)])
    copies = [d for d in got if d.copy]
    assert _binomial_ok(len(copies), n, 0.25)
    assert len(got) == n + len(copies)
    originals = {d.data: d for d in got if not d.copy}
    assert all(c.data in originals for c in copies)
    s = model.stats()["total"]
    assert s["duplicated"] == len(copies) and s["delivered"] == len(got) and s["in_flight"] == 0


def _inversions(got: list[Delivery]) -> int:
    order = [_index(d) for d in got]
    return sum(1 for a, b in itertools.pairwise(order) if b < a)


def test_jitter_reorders_and_a_steady_link_does_not() -> None:
    times = [k * 0.01 for k in range(500)]  # 10 ms apart
    steady = _send_all(NetworkModel(NetworkSpec(latency_ms=100), 2), times)
    assert [_index(d) for d in steady] == list(range(500))
    jittered = _send_all(NetworkModel(NetworkSpec(latency_ms=100, jitter_ms=30), 2, seed=2), times)
    assert _inversions(jittered) > 50
    assert [d.t_s for d in jittered] == sorted(d.t_s for d in jittered)  # delivered in due order


def test_reorder_holds_datagrams_back() -> None:
    times = [k * 0.01 for k in range(1000)]
    got = _send_all(NetworkModel(NetworkSpec(latency_ms=20, reorder=0.2, reorder_delay_ms=50), 2, seed=4), times)
    delay = np.array([d.t_s - times[_index(d)] for d in got])
    held = np.isclose(delay, 0.07)
    assert np.all(held | np.isclose(delay, 0.02))
    assert _binomial_ok(int(held.sum()), 1000, 0.2)
    assert _inversions(got) > 0


def test_bandwidth_cap_spaces_deliveries_and_tail_drops() -> None:
    # 125-byte datagrams on a 10 kbit/s link: 1000 bits take 0.1 s each
    model = NetworkModel(NetworkSpec(bandwidth_kbps=10, queue_limit=5, latency_ms=10), 2)
    for k in range(8):
        model.offer(0, bytes([k]) * 125, 0.0)
    got = model.pop_due(math.inf)
    assert [d.data[0] for d in got] == [0, 1, 2, 3, 4]
    assert [d.t_s for d in got] == pytest.approx([0.11, 0.21, 0.31, 0.41, 0.51])
    assert model.stats()["links"]["0->1"]["dropped"]["queue"] == 3
    model.offer(0, bytes([9]) * 125, 0.35)  # two still wait (ends 0.4, 0.5): accepted, after the last one
    assert [d.t_s for d in model.pop_due(math.inf)] == pytest.approx([0.61])


def test_obstacles_between_points_are_counted(map_one: KnownMap) -> None:
    z = 1.5
    assert obstacles_crossed(map_one, [5.0, 4.0, z], [3.0, 4.0, z]) == 0  # open hall
    assert obstacles_crossed(map_one, [5.0, 4.0, z], [5.0, 6.0, z]) == 1  # ne_partition_south
    assert obstacles_crossed(map_one, [3.5, 4.0, z], [3.5, 6.0, z]) == 0  # through its door
    assert obstacles_crossed(map_one, [0.0, 6.0, z], [5.0, 4.0, z]) == 2  # the west and the south partition
    assert obstacles_crossed(map_one, [-2.0, 1.5, z], [-2.0, 3.5, z]) == 1  # pillar_sw


def test_walls_between_two_uavs_increase_loss(map_one: KnownMap) -> None:
    # uav0 in the hall south of the north-east room's wall, uav1 behind it, uav2 in the open, as far as uav1
    pos = np.array([[5.0, 4.0, 1.5], [5.0, 6.0, 1.5], [3.0, 4.0, 1.5]])
    model = NetworkModel(NetworkSpec(wall_loss=0.5), 3, seed=9, positions=lambda: pos, known_map=map_one)
    n = 2000
    _send_all(model, [k * 0.01 for k in range(n)])
    links = model.stats()["links"]
    assert _binomial_ok(links["0->1"]["dropped"]["walls"], n, 0.5)
    assert links["0->2"]["delivered"] == n
    with pytest.raises(ValueError, match="positions"):
        NetworkModel(NetworkSpec(wall_loss=0.5), 3)


def test_distance_loss_follows_its_law() -> None:
    pos = np.array([[0.0, 0.0, 1.5], [0.0, 7.0, 1.5], [0.0, 1.5, 1.5]])
    model = NetworkModel(NetworkSpec(distance_ref_m=2.0, distance_scale_m=5.0), 3, seed=8, positions=lambda: pos)
    n = 4000
    _send_all(model, [k * 0.01 for k in range(n)])
    links = model.stats()["links"]
    assert _binomial_ok(links["0->1"]["dropped"]["distance"], n, 1 - math.exp(-(7.0 - 2.0) / 5.0))
    assert links["0->2"]["delivered"] == n  # within the reference distance


def test_blackouts_and_partitions_drop_exactly_in_their_windows() -> None:
    spec = NetworkSpec(blackouts=((2.0, 3.0),), partitions=(Partition(5.0, 6.0, ((0, 1), (2,))),), latency_ms=5)
    model = NetworkModel(spec, 3, seed=1)
    times = [k / 10 for k in range(100)]  # 0.0 .. 9.9 s
    got: list[Delivery] = []
    for t in times:
        got += model.pop_due(t)
        for sender in (2, 0, 1):
            model.offer(sender, DATAGRAM + t.hex().encode(), t)
        model.route()
    got += model.pop_due(math.inf)
    sent_at = {d: float.fromhex(d.data[len(DATAGRAM):].decode()) for d in got}
    assert not any(2.0 <= t < 3.0 for t in sent_at.values())
    cut = [d for d in got if 5.0 <= sent_at[d] < 6.0]
    assert {(d.sender, d.receiver) for d in cut} == {(0, 1), (1, 0)}
    assert len(got) == 100 * 6 - 10 * 6 - 10 * 4
    total = model.stats()["total"]["dropped"]
    assert (total["blackout"], total["partition"]) == (60, 40)
    isolated = NetworkModel(NetworkSpec(partitions=(Partition(0.0, 1.0, ((0, 1),)),)), 3)
    isolated.offer(2, DATAGRAM, 0.5)
    isolated.offer(0, DATAGRAM, 0.5)
    assert {(d.sender, d.receiver) for d in isolated.pop_due(1.0)} == {(0, 1)}  # uav2, in no group, is cut off


FULL = NetworkSpec(loss=0.1, latency_ms=30, jitter_ms=20, duplicate=0.1, reorder=0.1, bandwidth_kbps=20,
                   queue_limit=4, distance_ref_m=3.0, distance_scale_m=10.0)


def _run_team(seed: int, order: tuple[int, ...]) -> list[tuple[float, int, int, bytes, bool]]:
    pos = np.array([[0.0, 0.0, 1.0], [4.0, 0.0, 1.0], [0.0, 8.0, 1.0]])
    model = NetworkModel(FULL, 3, seed=seed, positions=lambda: pos)
    out = []
    for k in range(300):
        t = k * 0.05
        out += model.pop_due(t)
        for sender in order:
            model.offer(sender, bytes([sender, k % 256]) * 40, t)
        model.route()
    out += model.pop_due(math.inf)
    return [(d.t_s, d.sender, d.receiver, d.data, d.copy) for d in out]


def test_same_seed_same_deliveries_whatever_the_interleaving() -> None:
    a = _run_team(11, (0, 1, 2))
    assert a == _run_team(11, (0, 1, 2))
    assert a == _run_team(11, (2, 0, 1))  # senders read in another order at the same instants
    assert a != _run_team(12, (0, 1, 2))


def test_tap_sees_every_datagram_in_routing_order() -> None:
    model = NetworkModel(NetworkSpec(loss=1.0), 3)
    seen: list[tuple[int, bytes, float]] = []
    model.tap = lambda sender, data, t_s: seen.append((sender, data, t_s))
    for sender, data, t in [(2, b"c", 0.5), (0, b"a", 0.5), (2, b"d", 0.5), (1, b"e", 0.25)]:
        model.offer(sender, data, t)
    assert model.pop_due(1.0) == []  # every copy lost: the tap sees what entered the relay
    assert seen == [(1, b"e", 0.25), (0, b"a", 0.5), (2, b"c", 0.5), (2, b"d", 0.5)]


# ------------------------------------------------------------------------------------------ configuration


def _scenario_with(tmp_path: Path, table: str) -> Path:
    path = tmp_path / "net.toml"
    path.write_text(SCENARIO_ONE.read_text() + "\n" + table)
    return path


def test_network_table_loads(tmp_path: Path) -> None:
    path = _scenario_with(tmp_path, """
[network]
loss = 0.2
latency_ms = 40
queue_limit = 8
blackouts = [[10, 12.5]]

[[network.partitions]]
t_start_s = 30
t_end_s = 40
groups = [[0, 1], [2]]
""")
    net = scenario_network(load_scenario(path))
    assert net == NetworkSpec(loss=0.2, latency_ms=40.0, queue_limit=8, blackouts=((10.0, 12.5),),
                              partitions=(Partition(30.0, 40.0, ((0, 1), (2,))),))
    assert load_scenario(SCENARIO_ONE).network_table is None and scenario_network(load_scenario(SCENARIO_ONE)) is None


@pytest.mark.parametrize(("table", "key"), [
    ("loss = 1.5", "network.loss"),
    ("los = 0.1", "network.los"),
    ("latency_ms = -1", "network.latency_ms"),
    ("jitter_ms = 'big'", "network.jitter_ms"),
    ("queue_limit = 0", "network.queue_limit"),
    ("blackouts = [[3, 2]]", "network.blackouts[0]"),
    ("blackouts = [[1, 2, 3]]", "network.blackouts[0]"),
    ("[[network.partitions]]\nt_start_s = 1\nt_end_s = 2\ngroups = [[0, 1], [1]]", "network.partitions[0].groups"),
    ("[[network.partitions]]\nt_start_s = 1\nt_end_s = 2\ngroups = [0, 1]", "network.partitions[0].groups"),
    ("[[network.partitions]]\nt_start_s = 1\ngroups = [[0]]", "network.partitions[0].t_end_s"),
])
def test_bad_network_table_names_file_and_key(tmp_path: Path, table: str, key: str) -> None:
    path = _scenario_with(tmp_path, "[network]\n" + table + "\n")
    scenario = load_scenario(path)  # the companion keeps the table as it is; the harness reads it
    with pytest.raises(ScenarioError) as info:
        scenario_network(scenario)
    assert info.value.key == key and str(info.value).startswith(f"{path}: {key} = ")


def test_command_line_overrides_the_scenario(tmp_path: Path) -> None:
    parser = argparse.ArgumentParser()
    add_net_arguments(parser)
    base = scenario_network(load_scenario(_scenario_with(tmp_path, "[network]\nloss = 0.2\nlatency_ms = 40\n")))
    args = parser.parse_args(["--net-loss", "0.3", "--net-latency-ms", "100", "--net-blackout", "1:2",
                              "--net-blackout", "5:6.5", "--net-partition", "3:4:0,1/2", "--relay-base-port", "16000"])
    net = net_config_from_args(args, base)
    assert net == NetworkSpec(loss=0.3, latency_ms=100.0, blackouts=((1.0, 2.0), (5.0, 6.5)),
                              partitions=(Partition(3.0, 4.0, ((0, 1), (2,))),))
    assert (args.relay_base_port, args.mesh_base_port) == (16000, 15000)
    assert net_config_from_args(parser.parse_args([]), base) == base
    with pytest.raises(ValueError, match=r"--net-loss 1\.2"):
        net_config_from_args(parser.parse_args(["--net-loss", "1.2"]), base)
    with pytest.raises(ValueError, match="--net-blackout"):
        net_config_from_args(parser.parse_args(["--net-blackout", "4:3"]), base)
    with pytest.raises(SystemExit):
        parser.parse_args(["--net-partition", "3:4"])
    with pytest.raises(NetworkSpecError, match="reorder"):
        NetworkSpec(reorder=-0.1)


# ------------------------------------------------------------------------------------------ the relay


def _bind_pair() -> tuple[int, list[socket.socket]]:
    base = free_udp_base(2)
    socks = []
    for i in range(2):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", base + i))
        s.setblocking(False)
        socks.append(s)
    return base, socks


def _read(sock: socket.socket) -> list[tuple[bytes, tuple[str, int]]]:
    out = []
    while True:
        try:
            out.append(sock.recvfrom(2048))
        except BlockingIOError:
            return out


def _step_all(comps: list[RawCompanion], duration_s: float) -> None:
    """Commit one step on every companion, then wait until the harness has simulated it for each."""
    for c in comps:
        c.seq += 1
        c.conn.mav.command_long_send(c.sysid, 1, LOCKSTEP_COMMIT_CMD, 0, duration_s, c.seq, 0, 0, 0, 0, 0)
    for c in comps:
        ack = c.recv("COMMAND_ACK", 20.0, lambda m, c=c: m.command == LOCKSTEP_COMMIT_CMD and m.result_param2 == c.seq
                     and m.result == 0)
        assert ack is not None, f"uav{c.sysid - 1}: step {c.seq} not completed"


def test_relay_delivers_after_the_latency_in_simulated_time(tmp_path: Path) -> None:
    mesh, mesh_socks = _bind_pair()  # the companions' mesh sockets
    relay = free_udp_base(2)
    args = ("--clock", "lockstep", "--physics", "python", "--relay-base-port", str(relay),
            "--mesh-base-port", str(mesh), "--net-latency-ms", "100")
    try:
        with harness_process(tmp_path, *args, uavs=2) as hp:
            assert any(f"mesh relay udp 127.0.0.1:{relay + 1} -> companion mesh port {mesh + 1}" in line
                       for line in hp.banner)
            with RawCompanion(hp.base_port, 1) as c0, RawCompanion(hp.base_port + 1, 2) as c1:
                comps = [c0, c1]
                _step_all(comps, 0.02)
                _step_all(comps, 0.02)  # simulated time 0.04 s
                mesh_socks[0].sendto(b"from uav0", ("127.0.0.1", relay))  # sent, then the commit: leaves at 0.04
                for _ in range(4):  # 0.06 .. 0.12 s: not due yet
                    _step_all(comps, 0.02)
                    assert _read(mesh_socks[1]) == []
                _step_all(comps, 0.02)  # 0.14 s: due, and in the socket before the step's ACK
                assert _read(mesh_socks[1]) == [(b"from uav0", ("127.0.0.1", relay))]
                mesh_socks[1].sendto(b"from uav1", ("127.0.0.1", relay + 1))
                for _ in range(5):
                    _step_all(comps, 0.02)
                assert _read(mesh_socks[0]) == [(b"from uav1", ("127.0.0.1", relay + 1))]
                time.sleep(0.05)
                assert _read(mesh_socks[0]) == [] and _read(mesh_socks[1]) == []  # nobody hears itself
            hp.stop()
            stats = read_network_stats(hp.log_file())
    finally:
        for s in mesh_socks:
            s.close()
    assert stats is not None and stats["total"]["received"] == 2
    assert stats["links"]["0->1"]["delivered"] == 1 and stats["links"]["1->0"]["delivered"] == 1
    assert stats["total"]["bytes_delivered"] == len(b"from uav0") + len(b"from uav1")


def test_harness_relays_the_scenarios_network_unless_given_one(tmp_path: Path) -> None:
    from sitl_harness.server import Harness, HarnessConfig
    from sitl_harness.sim import SimConfig

    path = _scenario_with(tmp_path, "[network]\nloss = 0.25\n")
    ports = {"base_port": free_udp_base(2), "gcs_port": 0, "camera_base_port": 0, "mesh_base_port": free_udp_base(2)}
    cfg = HarnessConfig(scenario=path, n_uavs=2, relay_base_port=free_udp_base(2), sim=SimConfig(physics="python"),
                        **ports)
    with Harness(cfg) as h:
        assert h.relay is not None and h.relay.model.spec == NetworkSpec(loss=0.25)
        assert h.relay_endpoints() == [(cfg.relay_base_port + i, cfg.mesh_base_port + i) for i in range(2)]
        assert h.net_stats()["total"]["received"] == 0
    with Harness(dataclasses.replace(cfg, net=NetworkSpec(latency_ms=5))) as h:
        assert h.relay is not None and h.relay.model.spec == NetworkSpec(latency_ms=5)
    with Harness(dataclasses.replace(cfg, relay_base_port=0)) as h:
        assert h.relay is None and h.net_stats() is None and h.relay_endpoints() == []
        with pytest.raises(ValueError, match="relay_base_port"):
            h.set_mesh_tap(print)


def test_serve_rejects_a_bad_network_option() -> None:
    r = subprocess.run([sys.executable, "-m", "sitl_harness.cli", "serve", "--scenario", str(SCENARIO_ONE),
                        "--gcs-port", "0", "--net-wall-loss", "2"], capture_output=True, text=True, cwd=ROOT,
                       timeout=60)
    assert r.returncode == 2 and "--net-wall-loss 2.0" in r.stderr and "Traceback" not in r.stderr
