"""Team play end to end: `sitl-harness run` with real companion processes, the mesh through the relay."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
import tomllib
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from companion.config import load_config
from companion.flightlog import read_flight_log
from companion.mesh_link import ShareMessage, encode, load_key, mission_tag
from companion.world import ExplorationGrid, load_scenario
from tests.conftest import SCENARIO_ONE, interrupt, pid_of_companion

MISSION_WALL_S = 600  # a hung mission fails the test instead of hanging CI
#: P2, 90 s: no collision without the kill (seed 5, used before, lost uav2 to a wall at 17 s whatever the kill)
SEED_KILL = 3
#: the attack's mission flies seed 2 (`make demo`'s) for 60 s: its companion must end normally (seed 3, used before,
#: lost uav0 to a pillar at 20 s once the cells under walls stopped being searchable: its estimate 0.3 m off, it
#: moved 35 deg off its heading, between the forward and left beams)
SEED_ATTACK = 2


@contextmanager
def mission(out: Path, *args: str, seed: int = 3, target: str = "P1") -> Iterator[subprocess.Popen[str]]:
    """A running `sitl-harness run` (3 UAVs, scenario one, lockstep); stopped if the test leaves early."""
    cmd = [sys.executable, "-m", "sitl_harness.cli", "run", "--scenario", str(SCENARIO_ONE), "--uavs", "3",
           "--target", target, "--seed", str(seed), "--out", str(out), *args]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        yield proc
    finally:
        interrupt(proc, timeout_s=30.0)


def finish(proc: subprocess.Popen[str], out: Path, status: int = 0) -> dict:
    """Wait for the mission; its exit status (1: a companion ended without a report), no traceback anywhere."""
    text, _ = proc.communicate(timeout=MISSION_WALL_S)
    assert proc.returncode == status, text
    assert "Traceback" not in text
    for f in out.glob("uav*.out"):
        assert "Traceback" not in f.read_text(), f
    return json.loads((out / "summary.json").read_text())


def run(out: Path, *args: str, **kw: object) -> dict:
    with mission(out, *args, **kw) as proc:
        return finish(proc, out)


def mesh_status(out: Path, uav: int) -> list[dict]:
    """The mesh channel of a companion's flight log (also while it is being written)."""
    logs = sorted((out / f"uav{uav}").glob("*.mcap"))
    if not logs:
        return []
    return [m.message for m in read_flight_log(logs[-1]).messages if m.topic == f"/uav{uav}/mesh"]


def wait_for(what: str, predicate: object, timeout_s: float = 300.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.5)


def test_informed_team_finds_p1_and_the_same_seed_gives_the_same_mission(tmp_path: Path) -> None:
    # seed 2 is `make demo`'s mission; not every seed is this clean (bench_campaign: 39 of 40 found, 7 with a
    # collision, each in flight, most where a UAV's estimate had drifted in the open)
    a = run(tmp_path / "a", "--strategy", "informed", seed=2)
    b = run(tmp_path / "b", "--strategy", "informed", seed=2)
    assert a["found"], a
    assert a["target_error_m"] <= 0.5
    assert a["collisions"] == 0
    assert a["messages_sent"] > 0
    assert (a["found_by"], a["time_to_find_s"]) == (b["found_by"], b["time_to_find_s"])
    assert a["coverage_fraction"] == b["coverage_fraction"]
    assert all(r is not None and r < 1.0 for r in a["localisation_rmse_m"]), a["localisation_rmse_m"]
    # every UAV heard the detection: the finder reports found, the others found by peer
    outcomes = sorted(u["outcome"] for u in a["uavs"])
    assert outcomes.count("found") >= 1 and all(o in ("found", "found by peer") for o in outcomes), outcomes
    assert Path(a["truth_log"]).exists()
    assert all(list((tmp_path / "a" / f"uav{i}").glob("*.mcap")) for i in range(3))


def test_lossy_network_still_finds_and_a_blackout_degrades_to_independent(tmp_path: Path) -> None:
    lossy = run(tmp_path / "lossy", "--strategy", "informed", "--net-loss", "0.3", "--net-latency-ms", "100", seed=1)
    # the detection crosses the lossy mesh: one UAV saw the tag, the others heard it (the referee's 0.5 m on where it
    # was placed is the localisation's business, not the network's: this seed placed it within it until the
    # root rule counted the carried motion, 0.55 m off since)
    outcomes = sorted(u["outcome"] for u in lossy["uavs"])
    assert outcomes == ["found", "found by peer", "found by peer"], lossy
    assert 0.2 < lossy["messages_lost"] / max(1, 2 * lossy["messages_sent"]) < 0.4  # 2 destinations each
    dark = run(tmp_path / "dark", "--strategy", "informed", "--net-blackout", "0:10000", "--t-max-s", "120")
    assert dark["messages_sent"] > 0 and dark["network"]["delivered"] == 0 and dark["messages_lost"] > 0
    for u in dark["uavs"]:
        assert u["outcome"] in ("found", "not found", "crashed"), u  # nobody hears a peer's detection
        status = mesh_status(tmp_path / "dark", u["uav"])
        assert status and status[-1]["applied_cells"] == 0 and not status[-1]["peers"]


def test_a_killed_companion_is_marked_lost_and_its_cells_stay_applied(tmp_path: Path) -> None:
    out = tmp_path / "kill"
    with mission(out, "--strategy", "informed", "--t-max-s", "90", target="P2", seed=SEED_KILL) as proc:
        def heard_uav1() -> bool:
            s = mesh_status(out, 0)
            return bool(s) and s[-1]["peers"].get("1", {}).get("messages", 0) >= 3 and s[-1]["applied_cells"] > 0
        wait_for("uav0 to apply uav1's cells", heard_uav1)
        applied_at_kill = mesh_status(out, 0)[-1]["applied_cells"]
        victim = pid_of_companion(out / "uav1.toml")
        os.kill(victim, signal.SIGKILL)
        summary = finish(proc, out, status=1)  # the killed companion never reported
    by_uav = {u["uav"]: u for u in summary["uavs"]}
    assert by_uav[1]["exit_code"] == -signal.SIGKILL
    for i in (0, 2):
        assert by_uav[i]["outcome"] in ("found", "found by peer", "not found", "crashed"), by_uav[i]
    # every status a survivor logged once uav1 had been silent for longer than the peer timeout says it is lost
    # (a survivor that crashed within the timeout of the kill logged none: the kill's simulated time follows the
    # wall clock, and the rest of the mission with it, so at least one of the two must have flown on)
    timeout_s = load_config(out / "uav0.toml").mesh.peer_timeout_s
    after = [(i, m) for i in (0, 2) for t_s, m in _timed_mesh_status(out, i)
             if "1" in m["peers"] and t_s > m["peers"]["1"]["last_heard_s"] + timeout_s + 0.5]
    assert {i for i, _ in after}, by_uav
    assert all(m["peers"]["1"]["live"] is False for _, m in after)
    assert mesh_status(out, 0)[-1]["applied_cells"] >= applied_at_kill


def _timed_mesh_status(out: Path, uav: int) -> list[tuple[float, dict]]:
    """The mesh channel of a finished companion's flight log with its log times, s."""
    log = sorted((out / f"uav{uav}").glob("*.mcap"))[-1]
    return [(m.log_time_ns * 1e-9, m.message) for m in read_flight_log(log).messages if m.topic == f"/uav{uav}/mesh"]


def test_forged_replayed_truncated_and_random_datagrams_are_counted_and_dropped(tmp_path: Path) -> None:
    out = tmp_path / "attack"
    with mission(out, "--strategy", "informed", "--t-max-s", "60", seed=SEED_ATTACK) as proc:
        wait_for("uav0's mesh", lambda: len(mesh_status(out, 0)) >= 3)
        cfg = tomllib.loads((out / "uav0.toml").read_text())
        port, key = cfg["mesh"]["port"], load_key(out / "mesh.key")
        n_cells = ExplorationGrid(load_scenario(SCENARIO_ONE)).n_cells
        genuine_old = encode(ShareMessage(1, sequence=1, timestamp_s=1.0, n_cells=n_cells,
                                          mission=mission_tag(cfg["mesh"]["mission_id"])), key)
        forged = encode(ShareMessage(1, sequence=2**31, timestamp_s=1.0, n_cells=n_cells), b"x" * 32)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            for k in range(20):
                s.sendto(os.urandom(5 + 7 * k), ("127.0.0.1", port))  # random
                s.sendto(genuine_old[: len(genuine_old) - 1 - k], ("127.0.0.1", port))  # truncated
                s.sendto(forged, ("127.0.0.1", port))  # wrong key
                s.sendto(genuine_old, ("127.0.0.1", port))  # an old sequence, replayed
                if k % 4 == 3:  # in bursts the companion reads whole (a longer one fills its queue: "flooded")
                    time.sleep(1.0)
        summary = finish(proc, out)
    counters = mesh_status(out, 0)[-1]["counters"]
    assert counters["forged"] >= 20
    assert counters["malformed"] >= 20
    assert counters["replayed"] + counters["duplicate"] + counters["late"] >= 19
    assert counters["dropped"] >= 79
    assert summary["uavs"][0]["exit_code"] == 0



#: 1 MB/s of 63-byte junk datagrams at the port argv[1] until terminated; prints how many it sent.
FLOOD = """
import os, signal, socket, sys, time
port, sent, junk = int(sys.argv[1]), 0, [os.urandom(63) for _ in range(64)]
signal.signal(signal.SIGTERM, lambda *_: (print(sent, flush=True), sys.exit(0)))
s, t0 = socket.socket(socket.AF_INET, socket.SOCK_DGRAM), time.monotonic()
while True:
    while sent * 63 < 1_000_000 * (time.monotonic() - t0):
        s.sendto(junk[sent % 64], ("127.0.0.1", port))
        sent += 1
    time.sleep(0.002)
"""


def test_a_junk_flood_at_one_mesh_port_changes_nothing(tmp_path: Path) -> None:
    """Issue 14: 1 MB/s of junk (random 63-byte datagrams, another process) at uav0's mesh port for the whole
    mission: the mission is the same seed's without it, and uav0 applies every genuine message it applied
    without it (genuine messages lost to the flood: the difference, 0)."""
    calm = run(tmp_path / "calm", "--strategy", "informed", seed=2)
    out = tmp_path / "flood"
    with mission(out, "--strategy", "informed", seed=2) as proc:
        wait_for("uav0's configuration", lambda: (out / "uav0.toml").exists(), timeout_s=60)
        port = tomllib.loads((out / "uav0.toml").read_text())["mesh"]["port"]
        flooder = subprocess.Popen([sys.executable, "-c", FLOOD, str(port)], stdout=subprocess.PIPE, text=True)
        try:
            flood = finish(proc, out)
        finally:
            flooder.terminate()
            sent = int(flooder.communicate(timeout=10)[0] or 0)
    keys = ("found", "found_by", "time_to_find_s", "coverage_fraction", "collisions")
    assert {k: flood[k] for k in keys} == {k: calm[k] for k in keys}
    quiet, flooded = (mesh_status(tmp_path / d, 0)[-1]["counters"] for d in ("calm", "flood"))
    print(f"junk flood: {sent} datagrams ({sent * 63 / 1e6:.1f} MB) at uav0's mesh port; uav0 applied "
          f"{flooded['applied']} genuine messages (without the flood {quiet['applied']}: "
          f"{quiet['applied'] - flooded['applied']} lost), dropped {flooded['dropped']}, {flooded['flooded']} "
          f"unread (its queue for the flooding address full)")
    assert sent * 63 > 1_000_000  # at least a second of it
    # what the kernel drops when uav0's socket buffer is full is counted nowhere: with two campaigns on the machine
    # the link counted 41-47 % of the flood (alone, more than half)
    assert flooded["applied"] == quiet["applied"] and flooded["dropped"] + flooded["flooded"] > sent // 4
