"""A fake `sitl-harness run` for the tests of campaigns and experiments: a small script that writes a summary.json,
crashes, hangs or is invalid as told, in a fraction of a second."""

from __future__ import annotations

import sys

# The fake `sitl-harness run`: takes the mission's options, and before them its own: --crash-seed, --hang-seed,
# --silent-seed (exit 0 without summary.json), --collide-seed (three collision events: uav0 with a wall, uav1 and
# uav2 with each other), --invalid-seed (a summary with valid false and exit 3, as `run` does for an invalid
# mission; --invalid-no-report: exit 1 instead, a companion without a report), --commit (the summary's commit),
# --sleep-s, --journal (a file where it appends start/end times). Options it does not know (the network
# emulator's) are printed, not refused.
FAKE_MISSION = r"""
import argparse, json, os, subprocess, sys, time
p = argparse.ArgumentParser()
for name in ("--crash-seed", "--hang-seed", "--silent-seed", "--collide-seed", "--invalid-seed"):
    p.add_argument(name, type=int, default=-1)
p.add_argument("--invalid-no-report", action="store_true")
p.add_argument("--commit", default=None)
p.add_argument("--sleep-s", type=float, default=0.0)
p.add_argument("--journal", default=None)
for name in ("--scenario", "--strategy", "--reward", "--target", "--out", "--clock"):
    p.add_argument(name)
p.add_argument("--uavs", type=int)
p.add_argument("--seed", type=int)
p.add_argument("--t-max-s", type=float)
a, extra = p.parse_known_args()
start = time.time()
print("fake mission", a.strategy, a.reward, a.target, "seed", a.seed, "parent", os.getppid(), "extra", *extra,
      flush=True)
if a.seed in (a.crash_seed, a.hang_seed):  # leave a child behind that ignores SIGTERM
    child = subprocess.Popen([sys.executable, "-c", "import signal, time; signal.signal(signal.SIGTERM, "
                              "signal.SIG_IGN); time.sleep(120)"])
    with open(os.path.join(a.out, "child.pid"), "w") as f:
        f.write(str(child.pid))
if a.seed == a.crash_seed:
    print("boom: the harness fell over", flush=True)
    sys.exit(3)
if a.seed == a.hang_seed:
    time.sleep(120)
time.sleep(a.sleep_s)
if a.seed != a.silent_seed:
    t = 10.0 * (a.seed + 1) + (5.0 if a.strategy == "informed" else 0.0)
    found = a.seed % 4 != 3
    hits = [(0, "hall wall"), (1, "uav2"), (2, "uav1")] if a.seed == a.collide_seed else []
    details = [{"uav": u, "t_s": 5.0, "phase": "search", "object": o} for u, o in hits]
    summary = {"found": found, "found_by": a.seed % a.uavs if found else None, "time_to_find_s": t if found else None,
               "target_error_m": 0.25 if found else None, "coverage_fraction": 0.5, "collisions": len(hits),
               "collision_details": details,
               "messages_sent": 100, "messages_lost": 7, "localisation_rmse_m": [0.1, 0.3, None],
               "localisation_max_error_m": [0.4, 2.6 if a.seed == a.collide_seed else 1.9, None],
               "wall_time_s": a.sleep_s, "seed": a.seed, "config": {"t_max_s": a.t_max_s, "clock": a.clock},
               "valid": a.seed != a.invalid_seed, "invalid_reasons": []}
    if a.commit:
        summary["commit"] = a.commit
    if a.seed == a.invalid_seed:
        summary["invalid_reasons"] = ["uav1 dropped from the lockstep at t=3.2 s (back at t=41.0 s)",
                                      "uav0: step ending at t=12.00 s ran past its telemetry wait (5 s)"]
    with open(os.path.join(a.out, "summary.json"), "w") as f:
        json.dump(summary, f)
if a.journal:
    with open(a.journal, "a") as f:
        f.write(f"{a.seed} {a.strategy} {a.reward} {start} {time.time()}\n")
if a.seed == a.invalid_seed:
    sys.exit(1 if a.invalid_no_report else 3)
"""


def fake(*options: str) -> tuple[str, ...]:
    """The fake mission command with its own options."""
    return (sys.executable, "-c", FAKE_MISSION, *options)
