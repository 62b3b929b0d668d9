"""Where a landing flies to: the path from the end of a search to the landing spot, beside the nearest-spot rule.

Run: ``.venv/bin/python -m benchmarks.bench_landing [--points N] [--seed S] [--sigma-m S]``

Points are drawn uniformly over each scenario's hall at the search's altitudes (1.0-2.5 m) where the horizontal
clearance is at least d_c (0.3 m: the reflex keeps a UAV there), as a search may end anywhere. For each, the spot
:func:`companion.landing.reachable_spot` chooses is compared with the baseline, the nearest landing column of
:meth:`KnownMap.landing_spots` flown to in a straight line (the rule before it). Reported per scenario:

- the points whose straight path to the spot meets the map (clearance 0: through a wall or a box) and those that
  come closer than the path's clearance (half the landing's 0.7 m plus sigma, or closer than the start);
- how much farther the chosen spot is than the nearest (median and largest, over the points where they differ);
- the time to choose a spot.

Goal: no path through the map and none closer than the path's clearance, for every point with a reachable spot.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from companion.actions import Pose
from companion.landing import LANDING_CLEARANCE_M, path_clear, reachable_spot
from companion.world import HORIZONTAL_SLAB_M, KnownMap, LevelClearance, load_scenario

ROOT = Path(__file__).resolve().parents[1]
D_C_M = 0.3


def search_points(known_map: KnownMap, horizontal: LevelClearance, n: int, seed: int) -> np.ndarray:
    """``n`` points (n, 3), m, uniform over the hall at 1.0-2.5 m with a horizontal clearance of at least d_c."""
    rng = np.random.default_rng(seed)
    out: list[np.ndarray] = []
    while sum(len(c) for c in out) < n:
        p = np.column_stack([rng.uniform(known_map.origin_m[0], known_map.upper_m[0], 4 * n),
                             rng.uniform(known_map.origin_m[1], known_map.upper_m[1], 4 * n),
                             rng.uniform(1.0, 2.5, 4 * n)])
        out.append(p[horizontal.at(p) >= D_C_M])
    return np.concatenate(out)[:n]


def bench(scenario: str, n: int, seed: int, sigma_m: float) -> bool:
    """Print one scenario's figures; True when the goal is met."""
    known_map = KnownMap(load_scenario(ROOT / "scenarios" / f"{scenario}.toml"))
    horizontal = LevelClearance(known_map, cap_m=1.5, slab_m=HORIZONTAL_SLAB_M)
    radius_m = LANDING_CLEARANCE_M / 2.0 + sigma_m
    counts = {"nearest": [0, 0], "reachable": [0, 0]}
    extra_m, times_s, here = [], [], 0
    for x, y, z in search_points(known_map, horizontal, n, seed):
        pose = Pose(float(x), float(y), float(z), 0.0)
        spots = known_map.landing_spots(pose.x_m, pose.y_m, pose.z_m + 0.1, min(LANDING_CLEARANCE_M + 2 * sigma_m, 1.5))
        nearest = pose if len(spots) == 0 else Pose(float(spots[0, 0]), float(spots[0, 1]), pose.z_m, 0.0)
        t0 = time.perf_counter()
        chosen = reachable_spot(known_map, horizontal, pose, sigma_m)
        times_s.append(time.perf_counter() - t0)
        if chosen == pose and nearest != pose:
            here += 1  # no spot reachable: lands where it is (the floor check probes around)
        for name, spot in (("nearest", nearest), ("reachable", chosen)):
            seg = horizontal.segment_min((x, y, z), (spot.x_m, spot.y_m, z))
            counts[name][0] += seg <= 0.0
            counts[name][1] += not path_clear(horizontal, pose, spot, sigma_m)
        d = np.hypot(chosen.x_m - x, chosen.y_m - y) - np.hypot(nearest.x_m - x, nearest.y_m - y)
        if chosen != nearest:
            extra_m.append(d)
    print(f"{scenario}: {n} points at 1.0-2.5 m, clearance >= {D_C_M} m, sigma {sigma_m} m "
          f"(path clearance {radius_m:.2f} m)")
    for name, label in (("nearest", "nearest spot, straight (baseline)"), ("reachable", "reachable spot (landing)")):
        through, close = counts[name]
        print(f"  {label:36s} paths through the map {through:4d} ({100 * through / n:.1f} %), "
              f"closer than the path clearance {close:4d} ({100 * close / n:.1f} %)")
    if extra_m:
        print(f"  a farther spot at {len(extra_m)} points: median {np.median(extra_m):+.2f} m, largest "
              f"{np.max(extra_m):+.2f} m; no spot reachable (lands where it is) at {here}")
    print(f"  choosing a spot: median {1e3 * np.median(times_s):.1f} ms, largest {1e3 * np.max(times_s):.1f} ms")
    ok = counts["reachable"] == [0, 0]
    print(f"  goal (no path through the map or closer than its clearance): {'met' if ok else 'NOT met'}")
    return ok


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=500, help="points per scenario")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--sigma-m", type=float, default=0.15, help="the estimate's largest position sigma, m")
    args = ap.parse_args(argv)
    results = [bench(s, args.points, args.seed, args.sigma_m) for s in ("scenario_one", "scenario_two")]
    return 0 if all(results) else 1


if __name__ == "__main__":
    raise SystemExit(main())
