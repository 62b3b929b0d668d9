"""Observation-sharing message: bytes per datagram and codec speed, against the goal of 128 bytes.

Run: ``.venv/bin/python -m benchmarks.bench_mesh [--repeat K]``

For scenario one's and scenario two's exploration grids, messages with every field set (a detection
and a latest cell) and four explored sets: none, half explored as one sweep (the first half of the
cells, what a lawnmower leaves: run-length coded), half explored at random (worst case: raw bitset)
and all. Reported per set: datagram bytes (header 39 + cell set + tag 16), the cell coding picked,
and ``encode`` / ``decode`` (with the grid check) time per message, median of K runs, microseconds.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from companion.mesh_link import MAX_DATAGRAM_BYTES, ShareMessage, decode, encode
from companion.mesh_link.codec import HEADER_BYTES, TAG_BYTES
from companion.world import ExplorationGrid, load_scenario

GOAL_BYTES = 128
ROOT = Path(__file__).resolve().parents[1]
KEY = bytes(range(32))


def explored_sets(n_cells: int, seed: int = 0) -> dict[str, frozenset[int]]:
    """The four explored sets of the benchmark over ``n_cells`` cells."""
    rng = np.random.default_rng(seed)
    return {
        "empty": frozenset(),
        "half (sweep)": frozenset(range(n_cells // 2)),
        "half (random)": frozenset(np.flatnonzero(rng.random(n_cells) < 0.5).tolist()),
        "full": frozenset(range(n_cells)),
    }


def per_call_us(fn: object, arg: object, repeat: int, number: int) -> float:
    """Median over ``repeat`` runs of the time of one call, microseconds."""
    runs = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn(*arg)  # type: ignore[operator]
        runs.append((time.perf_counter() - t0) / number * 1e6)
    return statistics.median(runs)


def bench(name: str, repeat: int, number: int) -> int:
    """Print the figures of one scenario; return its largest datagram, bytes."""
    grid = ExplorationGrid(load_scenario(ROOT / "scenarios" / f"scenario_{name}.toml"))
    n = grid.n_cells
    raw_max = HEADER_BYTES + (n + 7) // 8 + TAG_BYTES
    print(f"scenario {name}: {grid.n_cols} x {grid.n_rows} = {n} cells ({grid.n_searchable} searchable); "
          f"largest possible datagram {raw_max} B")
    print(f"  {'explored set':<15} {'cells':>5} {'bytes':>5} {'coding':<8} {'encode us':>9} {'decode us':>9}")
    largest = 0
    for label, cells in explored_sets(n).items():
        m = ShareMessage(sender_id=1, sequence=123456, timestamp_s=42.5, n_cells=n, explored=cells,
                         target_detected=True, target_x_m=3.25, target_y_m=-1.5, detector_id=2,
                         latest_cell=n - 1, explorer_id=1, x_m=1.0, y_m=2.0, altitude_m=1.5)
        data = encode(m, KEY)
        assert decode(data, KEY, grid_cells=n) == m
        coding = "rle" if data[1] & 0x04 else "bitset"
        enc = per_call_us(encode, (m, KEY), repeat, number)
        dec = per_call_us(lambda d: decode(d, KEY, grid_cells=n), (data,), repeat, number)
        largest = max(largest, len(data))
        print(f"  {label:<15} {len(cells):>5} {len(data):>5} {coding:<8} {enc:>9.1f} {dec:>9.1f}")
    return max(largest, raw_max)


def main() -> None:
    """Run the benchmark and print the verdict against the goal."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=5, help="runs per figure (median), default 5")
    ap.add_argument("--number", type=int, default=2000, help="calls per run, default 2000")
    args = ap.parse_args()
    print(f"goal: <= {GOAL_BYTES} B per message on scenario two (one datagram <= {MAX_DATAGRAM_BYTES} B)")
    bench("one", args.repeat, args.number)
    worst_two = bench("two", args.repeat, args.number)
    verdict = "meets" if worst_two <= GOAL_BYTES else "MISSES"
    print(f"scenario two: at most {worst_two} B per message whatever the explored set: {verdict} the goal "
          f"of {GOAL_BYTES} B")


if __name__ == "__main__":
    main()
