"""One lockstep mission's wall and CPU time against issue 13's goal (a 600 s 3-UAV mission in at most 20 s of wall).

Run::

    .venv/bin/python -m benchmarks.bench_mission                           # scenario two, P3, seed 5001, 600 s
    .venv/bin/python -m benchmarks.bench_mission --baseline /path/to/old/checkout   # and the same mission on it
    .venv/bin/python -m benchmarks.bench_mission --t-max-s 120 --seed 5003 --target P4

The mission is ``sitl-harness run --clock lockstep`` in a subprocess (this checkout's code first on
``PYTHONPATH``), its start-up and warm-up included (a 1 s mission on each checkout before, untimed, fills
numba's cache, so that neither timed run compiles); its CPU time is the user + system time of the harness and
every companion (the children's resource usage once the run has ended), which other load on the machine changes
much less than the wall time. ``--baseline DIR`` flies the same mission on another checkout of the project (e.g.
one at the commit before a speed-up, with this interpreter: its dependencies must match) right after, prints
both and checks that the two summaries are the same apart from wall time, paths and memory (the lockstep's
promise: a seed gives the same mission), with the values of the fields that differ. Without it, the figure the
issue was filed with is printed as such. ``--out DIR`` keeps both missions' folders (``DIR/this``,
``DIR/baseline``: their summaries and logs).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: Issue 13's goal for a 600 s 3-UAV lockstep mission with one mission on the machine, wall s.
GOAL_WALL_S = 20.0
#: The figure the issue was filed with (a 3-UAV mission to t_max, alone on this 2-core machine), wall s.
ISSUE_WALL_S = 100.0
#: Summary fields that may differ between two flights of one seed: timing, where files went, measured memory.
VOLATILE = ("wall_time_s", "truth_log", "companion_peak_rss_mb")


def fly(code: Path, args: argparse.Namespace, out: Path, t_max_s: float | None = None) -> tuple[float, float, dict]:
    """One mission on the checkout ``code``: (wall s, CPU s of all its processes, summary)."""
    t_max_s = args.t_max_s if t_max_s is None else t_max_s
    cmd = [sys.executable, "-m", "sitl_harness.cli", "run", "--scenario", str(code / "scenarios" / args.scenario),
           "--uavs", str(args.uavs), "--target", args.target, "--strategy", args.strategy, "--reward", args.reward,
           "--seed", str(args.seed), "--t-max-s", f"{t_max_s:g}", "--clock", "lockstep",
           "--base-port", "0", "--camera-base-port", "0", "--gcs-port", "0", "--out", str(out)]
    env = dict(os.environ, PYTHONPATH=str(code))
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.monotonic()
    proc = subprocess.run(cmd, cwd=code, env=env, stdin=subprocess.DEVNULL, capture_output=True, text=True)
    wall = time.monotonic() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        tail = (proc.stdout + proc.stderr).strip().splitlines()[-5:]
        raise SystemExit(f"the mission on {code} failed (exit {proc.returncode}):\n" + "\n".join(tail))
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, json.loads((out / "summary.json").read_text())


def _outcome(s: dict) -> str:
    t_end = max((u.get("t_s") or 0.0 for u in s.get("uavs", [])), default=0.0)
    found = f"found at {s['time_to_find_s']} s" if s.get("found") else "not found"
    return f"{found}, coverage {s.get('coverage_fraction')}, flown to {t_end:g} s, valid {s.get('valid')}"


def main(argv: list[str] | None = None) -> None:
    """Run the benchmark (see the module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="scenario_two.toml", help="a file of scenarios/")
    ap.add_argument("--target", default="P3")
    ap.add_argument("--seed", type=int, default=5001)
    ap.add_argument("--uavs", type=int, default=3)
    ap.add_argument("--strategy", default="informed")
    ap.add_argument("--reward", default="B")
    ap.add_argument("--t-max-s", type=float, default=600.0)
    ap.add_argument("--baseline", type=Path, default=None, help="another checkout to fly the same mission on")
    ap.add_argument("--out", type=Path, default=None,
                    help="keep the missions' folders here (this/, baseline/: summary.json and the logs, to see how two "
                         "summaries differ); default a temporary folder")
    args = ap.parse_args(argv)
    print(f"bench_mission: {args.scenario} {args.target}, {args.uavs} UAVs, {args.strategy}, reward {args.reward}, "
          f"seed {args.seed}, t_max {args.t_max_s:g} s, lockstep; load average {os.getloadavg()[0]:.1f} "
          f"on {os.cpu_count()} cores (other load inflates the wall time, much less the CPU time)")
    with tempfile.TemporaryDirectory(prefix="bench_mission-") as scratch:
        tmp = args.out or Path(scratch)
        # untimed: a 1 s mission per checkout, so that neither timed one compiles (numba's cache is per checkout)
        for code in (ROOT, args.baseline) if args.baseline is not None else (ROOT,):
            fly(code.resolve(), args, Path(tmp) / f"prime-{len(code.parts)}-{code.name}", t_max_s=1.0)
        wall, cpu, summary = fly(ROOT, args, Path(tmp) / "this")
        goal = "meets" if wall <= GOAL_WALL_S else "misses"
        print(f"this checkout: wall {wall:.1f} s, CPU {cpu:.1f} s (goal for 600 s: wall <= {GOAL_WALL_S:.0f} s: "
              f"{goal}); {_outcome(summary)}")
        if args.baseline is None:
            print(f"today, as filed in issue 13: about {ISSUE_WALL_S:.0f} s wall for a 600 s mission (not measured "
                  "here: --baseline DIR measures a checkout)")
            return
        b_wall, b_cpu, b_summary = fly(args.baseline.resolve(), args, Path(tmp) / "baseline")
        print(f"baseline {args.baseline}: wall {b_wall:.1f} s, CPU {b_cpu:.1f} s; {_outcome(b_summary)}")
        print(f"speed-up: wall x{b_wall / wall:.2f}, CPU x{b_cpu / cpu:.2f}")
        a = {k: v for k, v in summary.items() if k not in VOLATILE}
        b = {k: v for k, v in b_summary.items() if k not in VOLATILE}
        a["config"] = {k: v for k, v in a["config"].items() if k != "scenario"}
        b["config"] = {k: v for k, v in b["config"].items() if k != "scenario"}
        differ = [k for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
        print("summaries DIFFER: " + ", ".join(differ) if differ else
              "summaries: identical apart from " + ", ".join(VOLATILE))
        for k in differ:
            print(f"  {k}: this {str(a.get(k))[:300]}\n  {' ' * len(k)}  baseline {str(b.get(k))[:300]}")
        if differ and args.out is None:  # the folders say why: keep them
            kept = Path(tempfile.mkdtemp(prefix="bench_mission-differ-"))
            for name in ("this", "baseline"):
                shutil.copytree(Path(tmp) / name, kept / name)
            print(f"both missions' folders kept in {kept}")


if __name__ == "__main__":
    main()
