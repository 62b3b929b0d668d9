"""Ray-casting throughput of the known map against the goal of 1,000,000 rays/s (batched).

Run: ``.venv/bin/python -m benchmarks.bench_raycast [--rays N] [--repeat K] [--range-m R]``

Rays start at uniformly random free points of the hall with uniformly random directions (4 m
maximum range, 0.05 m voxels by default), like a ranger array sweeping the map. Reported:

- batched numba traversal (``KnownMap.raycast_batch``, parallel over rays), median of K runs;
- single rays through the Python API (``KnownMap.raycast``), the per-call rate;
- the analytic numpy slab test (``KnownMap.raycast_analytic``), the exact baseline;
- the largest difference between voxel and analytic ranges on the same rays.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numba
import numpy as np

from companion.world import KnownMap, load_scenario

GOAL_RAYS_PER_S = 1_000_000
ROOT = Path(__file__).resolve().parents[1]


def random_free_rays(known_map: KnownMap, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` rays from random free points: origins (n, 3) metres, unit directions (n, 3)."""
    rng = np.random.default_rng(seed)
    chunks = []
    have = 0
    while have < n:
        o = rng.uniform(known_map.origin_m + 1e-3, known_map.upper_m - 1e-3, size=(2 * n, 3))
        o = o[~known_map.is_occupied(o)]
        chunks.append(o)
        have += o.shape[0]
    origins = np.concatenate(chunks)[:n]
    d = rng.normal(size=(n, 3))
    return origins, d / np.linalg.norm(d, axis=1, keepdims=True)


def bench(scenario_path: Path, n_rays: int, repeat: int, range_m: float, voxel_m: float) -> float:
    """Print the figures for one scenario and return the batched rate (rays/s)."""
    scenario = load_scenario(scenario_path)
    t0 = time.perf_counter()
    known_map = KnownMap(scenario, voxel_m=voxel_m)
    build_s = time.perf_counter() - t0
    o, d = random_free_rays(known_map, n_rays, seed=0)

    t0 = time.perf_counter()
    known_map.raycast_batch(o[:10], d[:10], range_m)  # compile or load the cached kernel
    known_map.raycast(o[0], d[0], range_m)
    warm_s = time.perf_counter() - t0

    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        ranges = known_map.raycast_batch(o, d, range_m)
        times.append(time.perf_counter() - t0)
    batched = n_rays / float(np.median(times))

    # long traversals: horizontal rays at 1.5 m (no floor / ceiling hits)
    oh = o.copy()
    oh[:, 2] = 1.5
    keep = ~known_map.is_occupied(oh)
    dh = d[keep].copy()
    dh[:, 2] = 0.0
    dh /= np.linalg.norm(dh, axis=1, keepdims=True)
    oh = oh[keep]
    known_map.raycast_batch(oh, dh, range_m)
    t0 = time.perf_counter()
    ranges_h = known_map.raycast_batch(oh, dh, range_m)
    horizontal = oh.shape[0] / (time.perf_counter() - t0)

    n_single = min(n_rays, 20_000)
    t0 = time.perf_counter()
    for i in range(n_single):
        known_map.raycast(o[i], d[i], range_m)
    single = n_single / (time.perf_counter() - t0)

    n_ana = min(n_rays, 100_000)
    t0 = time.perf_counter()
    exact = known_map.raycast_analytic(o[:n_ana], d[:n_ana], range_m)
    analytic = n_ana / (time.perf_counter() - t0)
    err = np.abs(ranges[:n_ana] - exact)

    print(f"{scenario.name}: grid {known_map.shape} at {known_map.voxel_m:g} m ({build_s * 1e3:.0f} ms),")
    print(
        f"  {len(scenario.boxes)} boxes, {n_rays:,} rays of {range_m:g} m, {repeat} runs, "
        f"warm-up {warm_s:.2f} s"
    )
    print(f"  mean range {ranges.mean():.2f} m, {np.mean(ranges >= range_m) * 100:.0f} % reach max range")
    print(f"  batched numba DDA   {batched:14,.0f} rays/s  ({batched / GOAL_RAYS_PER_S:5.1f} x goal)")
    print(
        f"  horizontal rays     {horizontal:14,.0f} rays/s  (mean range {ranges_h.mean():.2f} m, "
        f"{np.mean(ranges_h >= range_m) * 100:.0f} % reach max range)"
    )
    print(f"  single-ray Python   {single:14,.0f} rays/s")
    print(f"  analytic numpy slab {analytic:14,.0f} rays/s  (exact baseline)")
    print(f"  voxel vs analytic   max |diff| {err.max():.2e} m, mean {err.mean():.2e} m")
    return batched


def main(argv: list[str] | None = None) -> int:
    """Entry point; exit status 1 when the batched rate misses the goal."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rays", type=int, default=1_000_000)
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--range-m", type=float, default=4.0)
    p.add_argument("--voxel-m", type=float, default=0.05)
    p.add_argument(
        "--scenario",
        action="append",
        default=None,
        help="scenario file (repeatable; default both shipped scenarios)",
    )
    args = p.parse_args(argv)
    paths = [Path(s) for s in args.scenario] if args.scenario else sorted((ROOT / "scenarios").glob("*.toml"))
    threads = numba.get_num_threads()
    print(f"numba {numba.__version__}, {threads} threads; goal {GOAL_RAYS_PER_S:,} rays/s batched")
    rates = [bench(path, args.rays, args.repeat, args.range_m, args.voxel_m) for path in paths]
    ok = min(rates) >= GOAL_RAYS_PER_S
    print(f"goal {'met' if ok else 'MISSED'}: slowest batched rate {min(rates):,.0f} rays/s")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
