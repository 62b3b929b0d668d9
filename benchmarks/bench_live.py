"""What the live view costs a lockstep mission: the same seed without ``--live``, with it and nobody watching,
and with one client subscribed to every channel (issue 16: at most 10 % slower with one client, nothing without).

Run: ``.venv/bin/python -m benchmarks.bench_live [--rounds 3] [--seed 2]``

Each round flies scenario one, target P1, 3 UAVs, lockstep, once per variant (interleaved, so a busy machine
weighs on all three alike; the order rotates from round to round), without the warm-up (the numba cache is built
by the first mission). The figures: the mission's ``wall_time_s`` from its summary (the companions' start
included), and its CPU time (the harness and the companions, user + system: less sensitive to a busy machine
than the wall time; the client's is not counted, it stands for Foxglove). Every variant must give the same
outcome.
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

from sitl_harness.ports import free_tcp_base
from tests.harness.foxglove_client import FoxgloveClient

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "scenario_one.toml"
VARIANTS = ("no --live", "--live, no client", "--live, one client")
SAME = ("found", "found_by", "time_to_find_s", "collisions", "coverage_fraction")


def _mission(out: Path, seed: int, variant: str) -> dict:
    cmd = [sys.executable, "-m", "sitl_harness.cli", "run", "--scenario", str(SCENARIO), "--uavs", "3",
           "--target", "P1", "--seed", str(seed), "--clock", "lockstep", "--out", str(out), "--skip-warm-up"]
    port = free_tcp_base(1)
    if variant != VARIANTS[0]:
        cmd += ["--live", str(port)]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    received: list[int] = []
    if variant == VARIANTS[2]:
        def watch() -> None:
            with FoxgloveClient(f"ws://127.0.0.1:{port}") as client:
                seen = client.run(until_s=900)
            received.append(sum(len(m) for m in seen.messages.values()))

        watcher = threading.Thread(target=watch, daemon=True)
        watcher.start()
    proc.wait(timeout=900)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if variant == VARIANTS[2]:
        watcher.join(timeout=30)
    summary = json.loads((out / "summary.json").read_text())
    summary["received"] = received[0] if received else 0
    summary["cpu_s"] = round(after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime, 2)
    return summary


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--seed", type=int, default=2)
    args = p.parse_args()
    walls: dict[str, list[float]] = {v: [] for v in VARIANTS}
    cpus: dict[str, list[float]] = {v: [] for v in VARIANTS}
    with tempfile.TemporaryDirectory(prefix="bench-live-") as tmp:
        _mission(Path(tmp) / "cache", args.seed, VARIANTS[0])  # builds the numba cache if it is cold
        reference = None
        for r in range(args.rounds):
            for k in range(len(VARIANTS)):
                variant = VARIANTS[(k + r) % len(VARIANTS)]
                s = _mission(Path(tmp) / f"r{r}v{k}", args.seed, variant)
                outcome = {key: s[key] for key in SAME}
                reference = reference or outcome
                assert outcome == reference, (variant, outcome, reference)
                walls[variant].append(s["wall_time_s"])
                cpus[variant].append(s["cpu_s"])
                extra = f", {s['received']} messages received" if variant == VARIANTS[2] else ""
                print(f"round {r + 1} {variant:20s} wall {s['wall_time_s']:6.1f} s, CPU {s['cpu_s']:6.1f} s{extra}",
                      flush=True)
    print(f"outcome of every mission: {reference}")
    for name, figures in (("wall", walls), ("CPU", cpus)):
        base = statistics.median(figures[VARIANTS[0]])
        for variant in VARIANTS:
            m = statistics.median(figures[variant])
            print(f"{name:4s} {variant:20s} median {m:6.1f} s ({100 * (m / base - 1):+.1f} %), all {figures[variant]}")


if __name__ == "__main__":
    main()
