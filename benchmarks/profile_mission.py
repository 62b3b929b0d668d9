"""Where a mission's wall time goes: one `sitl-harness run` with every process under cProfile.

Run::

    .venv/bin/python -m benchmarks.profile_mission                          # scenario two, P3, seed 5001, 120 s
    .venv/bin/python -m benchmarks.profile_mission --t-max-s 600 --out /tmp/prof -- --net-loss 0.1

Every Python process of the mission (the harness, the warm-up and each companion) is profiled through a
``sitecustomize`` module put first on ``PYTHONPATH`` (the product code is not touched); each writes
``OUT/profiles/<package>-<command>-<pid>.prof`` at exit (``sitl_harness-run-...``, ``companion-run-...``; open
them with ``python -m pstats`` or snakeviz). Printed per process: its profiled time, the share spent waiting for
the others (``select`` / ``epoll`` / ``poll``: in lockstep the harness and the companions hand the step to each
other, so the wall time is the sum of their work per step, not the largest), and its most expensive functions
(own time). cProfile roughly doubles the cost of pure-Python code, so the wall time printed is not the mission's;
the shares are what to act on (issue 13, item 2). ``--cpu`` times with each process's CPU clock instead of the
wall clock: waiting then costs nothing, nor does being preempted by the other processes on a loaded machine (a
woken receiver often preempts the sender inside its ``sendto``), so the figures are each function's CPU time,
its threads' included.
"""

from __future__ import annotations

import argparse
import os
import pstats
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_SITECUSTOMIZE = '''
import atexit, cProfile, os, sys, time
_out = os.environ.get("UAV_PROFILE_DIR")
if _out:
    _profile = cProfile.Profile(time.process_time) if os.environ.get("UAV_PROFILE_CPU") else cProfile.Profile()
    _profile.enable()

    def _dump():
        _profile.disable()
        words = [w for w in sys.argv[1:3] if not w.startswith("-") and "/" not in w]
        package = os.path.basename(os.path.dirname(os.path.abspath(sys.argv[0])))  # python -m pkg.cli: "pkg"
        name = "-".join([package, *words]) or "python"
        _profile.dump_stats(os.path.join(_out, f"{name}-{os.getpid()}.prof"))

    atexit.register(_dump)
'''
_WAITS = ("select.select", "'poll' of 'select.epoll'", "'poll' of 'select.poll'", "select.epoll")


def _waiting_s(stats: pstats.Stats) -> float:
    """Own time of the functions that block on sockets (select, poll, epoll), s."""
    return sum(tt for (_, _, name), (_, _, tt, _, _) in stats.stats.items() if any(w in name for w in _WAITS))


def _report(path: Path, top: int) -> None:
    stats = pstats.Stats(str(path))
    wait = _waiting_s(stats)
    share = 100.0 * wait / max(stats.total_tt, 1e-9)
    print(f"\n{path.name}: {stats.total_tt:.1f} s profiled, {wait:.1f} s ({share:.0f} %) waiting for the others")
    rows = sorted(stats.stats.items(), key=lambda kv: -kv[1][2])
    shown = 0
    for (file, line, name), (_, calls, tt, ct, _) in rows:
        if any(w in name for w in _WAITS):
            continue
        where = f"{Path(file).name}:{line}({name})" if file != "~" else name
        print(f"  {tt:7.2f} s own  {ct:7.2f} s with callees  {calls:8d} calls  {where}")
        shown += 1
        if shown == top:
            break


def main(argv: list[str] | None = None) -> None:
    """Run the profiled mission and print the breakdown (see the module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "scenario_two.toml"))
    ap.add_argument("--target", default="P3")
    ap.add_argument("--uavs", type=int, default=3)
    ap.add_argument("--seed", type=int, default=5001)
    ap.add_argument("--t-max-s", type=float, default=120.0)
    ap.add_argument("--top", type=int, default=12, help="functions shown per process")
    ap.add_argument("--cpu", action="store_true", help="time with the process's CPU clock, not the wall clock")
    ap.add_argument("--out", default=None, help="folder of the run and its profiles (default: a temporary one)")
    ap.add_argument("mission_args", nargs="*", help="-- then further `sitl-harness run` options")
    args = ap.parse_args(argv)
    out = Path(args.out) if args.out else Path(f"/tmp/profile_mission-{os.getpid()}")
    site, profiles = out / "site", out / "profiles"
    for d in (site, profiles):
        d.mkdir(parents=True, exist_ok=True)
    (site / "sitecustomize.py").write_text(_SITECUSTOMIZE)
    env = {**os.environ, "UAV_PROFILE_DIR": str(profiles), **({"UAV_PROFILE_CPU": "1"} if args.cpu else {}),
           "PYTHONPATH": os.pathsep.join(p for p in (str(site), os.environ.get("PYTHONPATH", "")) if p)}
    cmd = [sys.executable, "-m", "sitl_harness.cli", "run", "--scenario", args.scenario, "--uavs", str(args.uavs),
           "--target", args.target, "--seed", str(args.seed), "--t-max-s", str(args.t_max_s), "--out", str(out / "run"),
           *args.mission_args]
    print("profile_mission:", " ".join(cmd[2:]))
    t0 = time.monotonic()
    proc = subprocess.run(cmd, env=env, cwd=ROOT, capture_output=True, text=True)
    wall_s = time.monotonic() - t0
    print(proc.stdout.strip().splitlines()[-2] if proc.stdout.strip() else proc.stderr[-2000:])
    print(f"wall time under the profiler {wall_s:.1f} s; profiles in {profiles}")
    for path in sorted(profiles.glob("*.prof")):
        _report(path, args.top)


if __name__ == "__main__":
    main()
