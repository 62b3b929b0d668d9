"""Campaign throughput: real `sitl-harness run` missions of scenario one, 3 UAVs, lockstep, on 2 workers.

Run::

    .venv/bin/python -m benchmarks.bench_campaign              # 4 missions (two rounds of 2 workers)
    .venv/bin/python -m benchmarks.bench_campaign --runs 40    # the goal's whole configuration
    .venv/bin/python -m benchmarks.bench_campaign --safety     # the safety figures (hours: 80 missions)
    .venv/bin/python -m benchmarks.bench_campaign --safety --runs 1 --t-max-s 60   # a quick check of it

The missions are one configuration (default informed, reward option B, target P1, ``t_max = 600 s``) of
``sitl-harness campaign``, run through :func:`sitl_harness.campaign.run_campaign` into a temporary folder
(or ``--out``, which then resumes: only the missions run this time are timed). A mission ends when its
companions land, so one that finds the target early is shorter than a 600 s one.

Printed: each mission's wall time (median, min, max, start-up included), missions per hour of campaign wall
time, the projected wall time of 40 runs against the goal of 30 minutes on 2 cores, how many missions touched
something, how far from the truth the found target was placed, and the companions' peak resident memory
(each one's planner statistics in its flight log) against the goal of 300 MB.

``--safety`` runs the safety configuration instead (issue 12, item 5): informed, reward B, 3 UAVs, scenario
two's P3 and P4 (:data:`SAFETY_RUNS_S2` runs each, base seed :data:`SAFETY_SEED_S2` = 5000, which no test
or other benchmark uses, so these missions are their own sample) and scenario one's P1 (:data:`GOAL_RUNS`
runs from seed 0, the throughput benchmark's own missions), as two campaigns in ``OUT/s2`` and ``OUT/s1``
(``--out`` resumes them). ``--runs`` scales both down, ``--t-max-s`` shortens the missions, ``--uavs`` and
``--workers`` apply; ``--strategy``, ``--reward``, ``--target`` and ``--seed`` are the configuration's own. Printed per
target: found / completed runs and the success rate beside the paper's Informed figure
(:data:`PAPER_INFORMED`), UAVs lost / UAV flights beside the goal (none in scenario one, at most 1 in
120 in scenario two), missions with a collision, the median time to find, and the collisions by flight
phase and by object hit (each run's ``summary.json`` ``collision_details``).
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from collections import Counter
from pathlib import Path

from sitl_harness.campaign import CampaignConfig, CampaignResult, Grid, format_summary, run_campaign
from sitl_harness.experiment_report import PAPER

ROOT = Path(__file__).resolve().parents[1]
GOAL_RUNS = 40
GOAL_MIN = 30.0
GOAL_RSS_MB = 300.0
#: --safety: runs per target of scenario two, and their base seed (used by no test or other benchmark).
SAFETY_RUNS_S2 = 20
SAFETY_SEED_S2 = 5000
#: The paper's success rates of the informed strategy (reward B, 3 UAVs), % (its Table II, in PAPER).
PAPER_INFORMED = {t: 100.0 * PAPER.success_rate[t, "informed"] for t in ("P1", "P3", "P4")}
#: Safety goals: UAVs lost per UAV flight, at most (scenario one: none; scenario two: 1 in 120).
GOAL_LOST = {"s1": (0, 1), "s2": (1, 120)}


def _details_by_target(out: Path, result: CampaignResult) -> dict[str, list[dict]]:
    """Every collision detail of the campaign's completed runs (their summary.json), per target."""
    found: dict[str, list[dict]] = {}
    for r in result.rows:
        f = out / "runs" / r.run_id / "summary.json"
        if r.status == "ok" and f.is_file():
            found.setdefault(r.target, []).extend(json.loads(f.read_text()).get("collision_details", []))
    return found


def _breakdown(counts: Counter[str]) -> str:
    return ", ".join(f"{k} {n}" for k, n in counts.most_common()) or "none"


def safety(args: argparse.Namespace, out: Path) -> None:
    """The safety configuration (see the module docstring): two campaigns, then the figures per target."""
    plans = [("s2", ROOT / "scenarios" / "scenario_two.toml", ("P3", "P4"), args.runs or SAFETY_RUNS_S2,
              SAFETY_SEED_S2),
             ("s1", ROOT / "scenarios" / "scenario_one.toml", ("P1",), args.runs or GOAL_RUNS, 0)]
    print(f"bench_campaign --safety: informed, reward B, {args.uavs} UAVs, lockstep, t_max {args.t_max_s:g} s, "
          f"{args.workers} workers; " + "; ".join(f"{label} {', '.join(t)}: {n} runs each from seed {seed}"
                                                  for label, _, t, n, seed in plans) + f"; folder {out}")
    for label, scenario, targets, runs, seed in plans:
        grid = Grid(scenarios=(scenario,), uavs=(args.uavs,), strategies=("informed",), rewards=("B",),
                    targets=targets, runs=runs, base_seed=seed)
        folder = out / label
        t0 = time.monotonic()
        result = run_campaign(CampaignConfig(grid=grid, out=folder, workers=args.workers, clock="lockstep",
                                             t_max_s=args.t_max_s))
        print(format_summary(result.summary))
        print(f"{label}: {result.ran} missions run in {time.monotonic() - t0:.0f} s ({result.skipped} already done)")
        details = _details_by_target(folder, result)
        for s in result.summary:
            t = s.config.target
            completed = s.runs - s.failed
            rate = "-" if s.success_rate is None else f"{100 * s.success_rate:.1f} %"
            median = "-" if s.median_s is None else f"{s.median_s:.1f} s"
            goal_n, goal_d = GOAL_LOST[label]
            goal = "none" if goal_n == 0 else f"at most {goal_n} in {goal_d}"
            verdict = ("no UAV flight" if not s.uav_flights else
                       "meets" if s.uavs_lost * goal_d <= goal_n * s.uav_flights else "misses")
            print(f"  {label} {t}: found {s.found} / {completed} runs ({rate}; paper, informed: "
                  f"{PAPER_INFORMED.get(t, float('nan')):.1f} %), {s.failed} failed; UAVs lost {s.uavs_lost} / "
                  f"{s.uav_flights} UAV flights (goal {goal}: {verdict}); missions with a collision "
                  f"{s.collided} / {completed}; median time to find {median}")
            ds = details.get(t, [])
            print(f"    {len(ds)} collisions; by phase: {_breakdown(Counter(d['phase'] for d in ds))}; "
                  f"by object: {_breakdown(Counter(d['object'] for d in ds))}")


def main(argv: list[str] | None = None) -> None:
    """Run the benchmark (see the module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=None,
                    help=f"missions (default 4; {GOAL_RUNS} for the whole goal); with --safety, runs per target "
                         f"(default {SAFETY_RUNS_S2} in scenario two, {GOAL_RUNS} in scenario one)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--uavs", type=int, default=3)
    ap.add_argument("--strategy", default="informed")
    ap.add_argument("--reward", default="B")
    ap.add_argument("--target", default="P1")
    ap.add_argument("--t-max-s", type=float, default=600.0)
    ap.add_argument("--seed", type=int, default=0, help="base seed (run k flies seed + k)")
    ap.add_argument("--out", default=None, help="campaign folder (default: a temporary one)")
    ap.add_argument("--safety", action="store_true",
                    help="the safety configuration: scenario two P3, P4 and scenario one P1 (see above)")
    args = ap.parse_args(argv)
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="bench_campaign-"))
    if args.safety:
        safety(args, out)
        return
    args.runs = args.runs or 4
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
