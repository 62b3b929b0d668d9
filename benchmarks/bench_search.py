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

Printed: ABT episodes/s and ms per decision (whole ``decide``), process peak RSS, and per target the
success rate within 600 s and the median (IQR) time to find.
"""

from __future__ import annotations

import argparse
import resource
import statistics
import time
from pathlib import Path

import numpy as np

from companion.actions import ActionSpeeds, Pose
from companion.planner.lawnmower import lawnmower_path
from companion.planner.search import AbstractSearchSim, AbtPolicy, run_episode
from companion.policy import LawnmowerPolicy
from companion.world import ExplorationGrid, KnownMap, load_scenario

ROOT = Path(__file__).resolve().parents[1]
CASES = (("scenario_one", ("P1", "P2")), ("scenario_two", ("P3", "P4")))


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
    ap.add_argument("--ucb-c", type=float, default=10.0)
    ap.add_argument("--altitude", type=float, default=1.5)
    ap.add_argument("--t-max", type=float, default=600.0)
    ap.add_argument("--scenarios", nargs="*", default=[c[0] for c in CASES])
    args = ap.parse_args(argv)
    speeds = ActionSpeeds()
    print(f"bench_search: seeds {args.seeds}, {args.episodes} episodes/decision, option {args.reward}, "
          f"ucb_c {args.ucb_c}, altitude {args.altitude} m, t_max {args.t_max:.0f} s")
    for name, targets in CASES:
        if name not in args.scenarios:
            continue
        sc = load_scenario(ROOT / "scenarios" / f"{name}.toml")
        km, grid = KnownMap(sc), ExplorationGrid(sc)
        st = sc.starts[len(sc.starts) // 2]
        start = Pose(st.x_m, st.y_m, args.altitude, st.yaw_rad)
        plan = lawnmower_path(km, args.altitude, start_xy_m=(st.x_m, st.y_m))
        print(f"\n{name}: {grid.n_searchable} searchable cells, start ({st.x_m}, {st.y_m}), "
              f"lawnmower path {plan.length_m:.0f} m")
        for tname in targets:
            tg = sc.targets[tname]
            rows: dict[str, tuple[list[float], list[bool]]] = {"abt": ([], []), "lawnmower": ([], [])}
            dec_s, dec_n, eps = 0.0, 0, []
            for seed in range(args.seeds):
                pol = AbtPolicy(km, grid, speeds, reward_option=args.reward, episodes_per_step=args.episodes,
                                ucb_c=args.ucb_c, seed=seed, search_altitude_m=args.altitude)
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
            rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
            print(f"  {tname} ({tg.x_m}, {tg.y_m}):  ABT {1e3 * dec_s / max(dec_n, 1):.1f} ms/decision, "
                  f"{statistics.median(eps):,.0f} episodes/s, peak RSS {rss:.0f} MB")
            for k, (times, found) in rows.items():
                print(f"    {k:10s} {_fmt_times(times, found)}")


if __name__ == "__main__":
    main()
