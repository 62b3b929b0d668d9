"""Campaign throughput: real `sitl-harness run` missions of scenario one, 3 UAVs, lockstep, on 2 workers.

Run::

    .venv/bin/python -m benchmarks.bench_campaign              # 4 missions (two rounds of 2 workers)
    .venv/bin/python -m benchmarks.bench_campaign --runs 40    # the goal's whole configuration

The missions are one configuration (default informed, reward option B, target P1, ``t_max = 600 s``) of
``sitl-harness campaign``, run through :func:`sitl_harness.campaign.run_campaign` into a temporary folder
(or ``--out``, which then resumes: only the missions run this time are timed). A mission ends when its
companions land, so one that finds the target early is shorter than a 600 s one.

Printed: each mission's wall time (median, min, max, start-up included), missions per hour of campaign wall
time, the projected wall time of 40 runs against the goal of 30 minutes on 2 cores, how many missions touched
something, how far from the truth the found target was placed, and the companions' peak resident memory
(each one's planner statistics in its flight log) against the goal of 300 MB.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

from sitl_harness.campaign import CampaignConfig, Grid, format_summary, run_campaign

ROOT = Path(__file__).resolve().parents[1]
GOAL_RUNS = 40
GOAL_MIN = 30.0
GOAL_RSS_MB = 300.0


def main(argv: list[str] | None = None) -> None:
    """Run the benchmark (see the module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=4, help=f"missions (default 4; {GOAL_RUNS} for the whole goal)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--uavs", type=int, default=3)
    ap.add_argument("--strategy", default="informed")
    ap.add_argument("--reward", default="B")
    ap.add_argument("--target", default="P1")
    ap.add_argument("--t-max-s", type=float, default=600.0)
    ap.add_argument("--seed", type=int, default=0, help="base seed (run k flies seed + k)")
    ap.add_argument("--out", default=None, help="campaign folder (default: a temporary one)")
    args = ap.parse_args(argv)
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="bench_campaign-"))
    grid = Grid(scenarios=(ROOT / "scenarios" / "scenario_one.toml",), uavs=(args.uavs,), strategies=(args.strategy,),
                rewards=(args.reward,), targets=(args.target,), runs=args.runs, base_seed=args.seed)
    config = CampaignConfig(grid=grid, out=out, workers=args.workers, clock="lockstep", t_max_s=args.t_max_s)
    print(f"bench_campaign: {args.runs} missions of scenario one, {args.uavs} UAVs, {args.strategy}, reward "
          f"{args.reward}, target {args.target}, lockstep, t_max {args.t_max_s:g} s, {args.workers} workers; "
          f"campaign folder {out}")
    t0 = time.monotonic()
    result = run_campaign(config)
    wall = time.monotonic() - t0
    print(format_summary(result.summary))
    if not result.ran:
        print("no mission ran this time (the folder already holds them all): nothing to time")
        return
    times = [r.wall_time_s for r in result.new if r.wall_time_s is not None]
    per_hour = result.ran / wall * 3600.0
    projected_min = GOAL_RUNS / per_hour * 60.0
    faults = sum(1 for r in result.new if r.status != "ok")
    print(f"missions: {result.ran} in {wall:.0f} s of wall time ({faults} failed or timed out)")
    print(f"wall time per mission: median {statistics.median(times):.0f} s (min {min(times):.0f}, "
          f"max {max(times):.0f}), start-up included")
    print(f"throughput: {per_hour:.1f} missions per hour on {args.workers} workers")
    collisions = [r.collisions for r in result.new if r.collisions is not None]
    if collisions:
        print(f"safety: {sum(1 for c in collisions if c)} of {len(collisions)} missions touched something "
              f"({sum(collisions)} collisions in all; the truth log's /events say where)")
    errors = sorted(r.target_error_m for r in result.new if r.found and r.target_error_m is not None)
    if errors:
        print(f"target placed: median {statistics.median(errors):.2f} m from the truth, worst {errors[-1]:.2f} m "
              f"(found means within 0.5 m)")
    rss = sorted(v for r in result.new if (f := out / "runs" / r.run_id / "summary.json").is_file()
                 for v in json.loads(f.read_text()).get("companion_peak_rss_mb", ()) if v is not None)
    if rss:
        print(f"companion peak RSS: median {statistics.median(rss):.0f} MB, largest {rss[-1]:.0f} MB over "
              f"{len(rss)} companions (goal <= {GOAL_RSS_MB:.0f} MB)")
    verdict = "meets" if projected_min <= GOAL_MIN else "misses"
    print(f"projected {GOAL_RUNS} runs: {projected_min:.1f} min (goal <= {GOAL_MIN:.0f} min on 2 cores: {verdict})")


if __name__ == "__main__":
    main()
