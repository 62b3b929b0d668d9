"""How honest the estimate's sigma was in a campaign's missions: its error against the truth in sigmas, in the search.

Run::

    .venv/bin/python -m benchmarks.mission_consistency DIR [DIR ...]     # campaign folders (DIR/runs/<run>/)

``bench_ekf`` measures the localiser on lawnmower flights; this reads real missions, where the planner's turns,
holds and doors decide what the rangers see. For every UAV of every completed run, the search phase is sampled
every ``--step-s`` (the estimate from its flight log, the truth from the harness's log at the same time); the
error ``e`` (horizontal, m) is compared with the estimate's own ``sigma`` (the square root of the largest
eigenvalue of its x, y covariance, the one the planner's and the reflex's margins read). Printed beside the
baseline of a circular Gaussian of that sigma, ``P(e > k sigma) = exp(-k^2 / 2)`` (an elongated covariance is
below it): the share of samples beyond k sigma for k = 1..5, over all samples and over those with ``e`` below
``--lost-m`` (the lost estimates set apart), and the UAVs whose error ever exceeded ``--lost-m``, with how many of
them had a collision.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sitl_harness.report import estimate_errors_m, read_flight_track
from sitl_harness.truthlog import read_truth

SIGMAS = (1, 2, 3, 4, 5)


@dataclass
class Consistency:
    """Search-phase samples of a campaign's UAVs: error and sigma (m), and the UAVs ever more than ``lost_m`` off."""

    error_m: np.ndarray
    sigma_m: np.ndarray
    flights: int
    lost: list[tuple[str, int, float, bool]]  # run, UAV, largest error (m), had a collision

    def beyond(self, k: float, below_m: float = math.inf) -> float:
        """Share of the samples with an error below ``below_m`` whose error exceeds ``k`` sigma."""
        keep = self.error_m < below_m
        return float(np.mean(self.error_m[keep] > k * self.sigma_m[keep])) if keep.any() else math.nan


def measure(campaigns: Sequence[Path], step_s: float = 0.5, lost_m: float = 2.0) -> Consistency:
    """Sample every completed run of ``campaigns`` (see the module docstring)."""
    errors: list[np.ndarray] = []
    sigmas: list[np.ndarray] = []
    lost: list[tuple[str, int, float, bool]] = []
    flights = 0
    for run in sorted(r for c in campaigns for r in Path(c, "runs").glob("*")):
        summary_path, truth_logs = run / "summary.json", sorted(run.glob("harness-*.mcap"))
        if not summary_path.exists() or not truth_logs:
            continue
        summary = json.loads(summary_path.read_text())
        if not summary.get("valid", True):
            continue
        hit = {int(d["uav"]) for d in summary.get("collision_details", [])}
        truth, _ = read_truth(truth_logs[-1])
        for uav in range(int(summary["config"]["uavs"])):
            track = read_flight_track(run / f"uav{uav}")
            if track is None or len(truth.get(uav, [])) < 2 or not len(track.ekf):
                continue
            flights += 1
            inside, ex, ey = estimate_errors_m(track, truth[uav])
            keep = np.isfinite(track.ekf[inside, 5])
            ekf, err = track.ekf[inside][keep], np.hypot(ex, ey)[keep]
            if not len(ekf):
                continue
            t = ekf[:, 0]
            if err.max() > lost_m:
                lost.append((run.name, uav, float(err.max()), uav in hit))
            starts = [s for s, phase in track.phases if phase == "search"]
            if not starts:
                continue
            end = next((s for s, phase in track.phases if s > starts[0] and phase != "search"), math.inf)
            grid = np.arange(starts[0], min(end, t[-1]), step_s)
            k = np.clip(np.searchsorted(t, grid), 0, len(t) - 1)
            errors.append(err[k])
            sigmas.append(ekf[k, 5])
    return Consistency(np.concatenate(errors) if errors else np.empty(0),
                       np.concatenate(sigmas) if sigmas else np.empty(0), flights, lost)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("campaigns", nargs="+", type=Path, help="campaign folders (their runs/ hold the missions)")
    ap.add_argument("--step-s", type=float, default=0.5, help="sampling period in the search, s")
    ap.add_argument("--lost-m", type=float, default=2.0, help="an error above this is a lost estimate, m")
    a = ap.parse_args(argv)
    c = measure(a.campaigns, a.step_s, a.lost_m)
    if not len(c.error_m):
        print("no search-phase samples in", ", ".join(map(str, a.campaigns)), file=sys.stderr)
        return 1
    kept = int(np.sum(c.error_m < a.lost_m))
    print(f"{len(c.error_m)} search samples of {c.flights} UAV flights ({kept} with the error below {a.lost_m:g} m)")
    print(f"{'k':>3} {'all: e > k sigma':>18} {'e < lost: e > k sigma':>22} {'circular Gaussian':>18}")
    for k in SIGMAS:
        print(f"{k:>3} {100 * c.beyond(k):>16.2f} % {100 * c.beyond(k, a.lost_m):>20.2f} % "
              f"{100 * math.exp(-k * k / 2):>16.2f} %")
    hits = sum(1 for *_, h in c.lost if h)
    print(f"UAVs more than {a.lost_m:g} m off at some time: {len(c.lost)} of {c.flights}, {hits} of them with a "
          "collision")
    for run, uav, worst, h in c.lost:
        print(f"  {run} uav{uav}: up to {worst:.2f} m{', collided' if h else ''}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
