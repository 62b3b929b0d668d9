"""Single-UAV search in the search model's abstract simulator: ABT planner against the lawnmower baseline.

Run::

    .venv/bin/python -m benchmarks.bench_search                 # 20 seeds, both scenarios, option A
    .venv/bin/python -m benchmarks.bench_search --seeds 5 --episodes 1000 --reward B

For each scenario (one: P1, P2; two: P3, P4) and each seed, one UAV starts at the scenario's middle start
pose, at the search altitude, and searches until it detects the target or ``t_max = 600 s``
(:class:`companion.planner.search.AbstractSearchSim`: the truth pose is flown with the paper's noise,
N(0, 0.2 m) in x, y and N(0, 5 deg) in yaw per manoeuvre; detection 0.95 in the footprint). The same
seeds fly the lawnmower baseline (:func:`companion.planner.lawnmower.lawnmower_path` +
:class:`companion.policy.LawnmowerPolicy`) in the same simulator.

Printed: ABT episodes/s and ms per decision (whole ``decide``), this process's peak RSS, and per target the
success rate within 600 s and the median (IQR) time to find. Then, per scenario, the peak RSS of a real
companion process (goal <= 300 MB): one ``sitl-harness run`` mission, 1 UAV, realtime clock (the planner's
wall-time budget, 0.5 s a step: its largest trees), ``--companion-s`` seconds (default 60; 0 skips it).

Measurements (option A, 2000 episodes/decision; success within 600 s, median time to find; the machine
was shared with another benchmark, so the ms/decision are upper bounds)
-------------------------------------------------------------------------------------------------------
20 seeds before this search model's heuristic rework (mean estimator, ucb_c 10): P1 100 %, 31.5 s;
P2 95 %, 165 s; scenario two (10 seeds) P3 40 %, 216 s; P4 80 %, 235 s. Lawnmower: 63.5, 277, 390, 102 s.
Diagnosis: the leaf heuristic promised ``|c_F|`` more per step than any history could keep (``h = H``,
no step costs), so the deepest subtree looked the worst and the root values sat within ~10 of each other;
and in the open-loop tree the pose noise spread a history by ``0.2 m sqrt(depth)``, so three turns and three
Forwards through a 1.4 m door hit in 36 % of the histories.

Scenario two, 10 seeds, ABT only (each change on top of the previous row):

=============================================================  ===============  ===============
change                                                         P3               P4
=============================================================  ===============  ===============
before                                                         40 %, 216 s      80 %, 235 s
max estimator instead of the mean (alone)                      70 %, 354 s      80 %, 272 s
8000 episodes/decision instead of 2000 (alone, 6 seeds)        33 %, 426 s      83 %, 213 s
ucb_c 50 / 150 instead of 10 (alone)                           60 / 50 %        60 / 70 %
legal mask: no nominal-hit Forward / Go-up / Go-down           50 %, 384 s      60 %, 234 s
+ consistent heuristic (``K = c_F / (1 - gamma)``)             70 %, 239 s      70 %, 278 s
+ the four horizontal rangers in the observation               70 %, 351 s      90 %, 210 s
+ max estimator                                                90 %, 290 s      90 %, 102 s
+ hit risk ``rho`` in the field (ucb_c 10)                     100 %, 240 s     100 %, 385 s
  same with the mean estimator                                 80 %, 363 s      100 %, 254 s
  same with ucb_c 30 (the default)                             90 %, 303 s      100 %, 232 s
=============================================================  ===============  ===============

Scenario one, P1, 10 seeds, everything above: max estimator with ucb_c 10 took a median 68 s (100 %)
against 34 s with the mean and 36 s with max and ucb_c 30, the default (the max with ucb_c 10 locks onto an
action after two visits of the others; at c 30 the others get their share).

20 seeds, the defaults (``python -m benchmarks.bench_search --seeds 20``): P1 100 %, 34.0 s (IQR 22-41);
P2 100 %, 118.5 s (98-162); P3 90 %, 313 s (167-462); P4 95 %, 151 s (63-286). Lawnmower 63.5, 277, 378,
105.5 s. 20-41 ms/decision; peak RSS of this process 313 MB with a warm numba cache (as before the change;
about 355 MB in the first run after an edit, which recompiles), 233 MB for one policy flying scenario two.
Later, with the clearance computed layer by layer on first use (never the whole 3-D field) and shared by the
policies and the lawnmower: the same figures to the second, this process 188 / 208 MB (was 349 / 472 MB), and
a real companion in a 60 s realtime mission 233 MB in scenario one and 253 MB in scenario two (goal 300 MB;
366 MB at the start of that session, then also counting the harness it was forked from).
Left: near a wall (clearance 0.25-0.3 m) every search action hits in ~40 % of the model's histories (the
pose noise), and this simulator's reflex only refuses moves, so a UAV that drifted there can stay for
minutes (P3, seed 8: 200 s beside the office wall); P4 is found later than by the lawnmower, whose fixed
path happens to pass it early.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from companion.actions import ActionSpeeds, Pose
from companion.planner.abt import peak_rss_bytes
from companion.planner.lawnmower import lawnmower_path
from companion.planner.search import AbstractSearchSim, AbtPolicy, SearchParams, run_episode
from companion.policy import LawnmowerPolicy
from companion.world import ExplorationGrid, KnownMap, LevelClearance, load_scenario

ROOT = Path(__file__).resolve().parents[1]
CASES = (("scenario_one", ("P1", "P2")), ("scenario_two", ("P3", "P4")))
GOAL_RSS_MB = 300.0


def _fmt_times(times: list[float], found: list[bool]) -> str:
    ok = [t for t, f in zip(times, found, strict=True) if f]
    rate = 100.0 * sum(found) / max(1, len(found))
    if not ok:
        return f"success {rate:5.1f} %   median    -- s"
    q = np.percentile(ok, [25, 50, 75])
    return f"success {rate:5.1f} %   median {q[1]:6.1f} s (IQR {q[0]:.0f}-{q[2]:.0f})"


def main(argv: list[str] | None = None) -> None:
    """Run the benchmark (see the module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--episodes", type=int, default=2000, help="ABT episodes per decision")
    ap.add_argument("--reward", choices=("A", "B"), default="A")
    ap.add_argument("--ucb-c", type=float, default=30.0)
    ap.add_argument("--altitude", type=float, default=1.5)
    ap.add_argument("--t-max", type=float, default=600.0)
    ap.add_argument("--scenarios", nargs="*", default=[c[0] for c in CASES])
    ap.add_argument("--companion-s", type=float, default=60.0,
                    help="length of the real companion mission measured per scenario, s (0: none)")
    args = ap.parse_args(argv)
    speeds = ActionSpeeds()
    print(f"bench_search: seeds {args.seeds}, {args.episodes} episodes/decision, option {args.reward}, "
          f"ucb_c {args.ucb_c}, altitude {args.altitude} m, t_max {args.t_max:.0f} s")
    for name, targets in CASES:
        if name not in args.scenarios:
            continue
        sc = load_scenario(ROOT / "scenarios" / f"{name}.toml")
        km, grid = KnownMap(sc), ExplorationGrid(sc)
        clearance = LevelClearance(km, cap_m=1.0)  # shared by every policy and the lawnmower, as in a companion
        st = sc.starts[len(sc.starts) // 2]
        start = Pose(st.x_m, st.y_m, args.altitude, st.yaw_rad)
        plan = lawnmower_path(km, args.altitude, start_xy_m=(st.x_m, st.y_m), clearance=clearance)
        print(f"\n{name}: {grid.n_searchable} searchable cells, start ({st.x_m}, {st.y_m}), "
              f"lawnmower path {plan.length_m:.0f} m")
        for tname in targets:
            tg = sc.targets[tname]
            rows: dict[str, tuple[list[float], list[bool]]] = {"abt": ([], []), "lawnmower": ([], [])}
            dec_s, dec_n, eps = 0.0, 0, []
            for seed in range(args.seeds):
                params = SearchParams(reward_option=args.reward, episodes_per_step=args.episodes, ucb_c=args.ucb_c,
                                      seed=seed, search_altitude_m=args.altitude)
                pol = AbtPolicy(km, grid, speeds, params, clearance=clearance)
                sim = AbstractSearchSim(pol.model, start, (tg.x_m, tg.y_m), seed=seed)
                t0 = time.perf_counter()
                r = run_episode(pol, sim, args.t_max)
                dec_s += time.perf_counter() - t0
                dec_n += r.steps
                eps.append(pol.last_stats.get("episodes_per_s", 0.0))
                rows["abt"][0].append(r.time_s)
                rows["abt"][1].append(r.found)
                lm = LawnmowerPolicy(plan.waypoints_m, speeds)
                sim = AbstractSearchSim(pol.model, start, (tg.x_m, tg.y_m), seed=seed)
                r = run_episode(lm, sim, args.t_max)
                rows["lawnmower"][0].append(r.time_s)
                rows["lawnmower"][1].append(r.found)
            rss = peak_rss_bytes() / 2**20
            print(f"  {tname} ({tg.x_m}, {tg.y_m}):  ABT {1e3 * dec_s / max(dec_n, 1):.1f} ms/decision, "
                  f"{statistics.median(eps):,.0f} episodes/s, peak RSS {rss:.0f} MB")
            for k, (times, found) in rows.items():
                print(f"    {k:10s} {_fmt_times(times, found)}")
        if args.companion_s > 0:
            rss = companion_peak_rss_mb(ROOT / "scenarios" / f"{name}.toml", targets[0], args.companion_s)
            print(f"  companion process: peak RSS {rss:.0f} MB (goal <= {GOAL_RSS_MB:.0f} MB; a real "
                  f"{args.companion_s:g} s realtime mission, 1 UAV)" if rss is not None
                  else "  companion process: no figure (its mission left no summary)")


def companion_peak_rss_mb(scenario: Path, target: str, t_max_s: float) -> float | None:
    """Peak RSS of a real companion, MB: one ``sitl-harness run`` mission (1 UAV, realtime, seed 0), from its
    summary (the companion's planner statistics in its flight log); None when the mission left none."""
    with tempfile.TemporaryDirectory(prefix="bench_search-") as out:
        subprocess.run([sys.executable, "-m", "sitl_harness.cli", "run", "--scenario", str(scenario), "--uavs", "1",
                        "--target", target, "--seed", "0", "--clock", "realtime", "--t-max-s", f"{t_max_s:g}",
                        "--out", out], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False)
        summary = Path(out) / "summary.json"
        if not summary.is_file():
            return None
        return json.loads(summary.read_text())["companion_peak_rss_mb"][0]


if __name__ == "__main__":
    main()
