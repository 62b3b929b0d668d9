"""How honest the avoidance reflex's stop model was in a campaign's missions: how far the airframe really closed on
what a ranger saw after the reflex fired, against the distance the reflex counted on.

Run::

    .venv/bin/python -m benchmarks.reflex_stops DIR [DIR ...]     # campaign folders (DIR/runs/<run>/)

The reflex fires when a ranger's range less its stopping distance at the closing speed v,

.. math::  s_{model} = v\\,t_l + v^2 / (2 a),

is inside d_c (``mission.reflex_latency_s`` t_l and ``mission.brake_m_s2`` a; :mod:`companion.reflex`). For every
ranger firing of a horizontal beam in every completed, valid run (its avoidance move names the beam: Backward for
the forward ranger, Go-right for the left one, ...), the truth gives the closing speed v along that beam's true
direction at the firing and the distance ``s`` the airframe still closed before the closing stopped (within 3 s).
Printed for firings closing faster than ``--min-closing-m-s``: the share with ``s > s_model`` and the 90th and 99th
percentiles of ``s / s_model``, for the configured model (the baseline) and for other latencies and decelerations,
so that a calibration is chosen on measured missions; and the firings that closed farthest beyond the model, with
a collision within 3 s marked. A firing followed by a collision within 3 s is left out of the shares (its closing
ended in the wall).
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

from companion.config import CompanionConfig
from sitl_harness.report import read_flight_track
from sitl_harness.truthlog import read_truth

#: The avoidance move a ranger's firing calls for -> that ranger and its beam's yaw in the body frame, rad.
FIRED_BEAM = {"backward": ("forward", 0.0), "forward": ("back", math.pi), "go-right": ("left", math.pi / 2),
              "go-left": ("right", -math.pi / 2)}
WINDOW_S = 3.0
LATENCIES_S = (0.3, 0.4, 0.5)
DECELERATIONS_M_S2 = (1.5, 1.2, 1.0)


@dataclass(frozen=True)
class Firing:
    """One ranger firing: where, the true closing speed v (m/s) and the distance closed after it (m), and whether a
    collision followed within :data:`WINDOW_S`."""

    run: str
    uav: int
    t_s: float
    action: str
    closing_m_s: float
    closed_m: float
    collided: bool


def firings(run: Path) -> list[Firing]:
    """The ranger firings of one completed, valid run (empty otherwise)."""
    summary_path, truth_logs = run / "summary.json", sorted(run.glob("harness-*.mcap"))
    if not summary_path.exists() or not truth_logs:
        return []
    summary = json.loads(summary_path.read_text())
    if not summary.get("valid", True):
        return []
    hits = {int(d["uav"]): float(d["t_s"]) for d in summary.get("collision_details", [])}
    truth, _ = read_truth(truth_logs[-1])
    out: dict[tuple[int, float, str], Firing] = {}  # one per UAV, time and move (a step may log it twice)
    for uav in range(int(summary["config"]["uavs"])):
        track, poses = read_flight_track(run / f"uav{uav}"), np.array(truth.get(uav, []))
        if track is None or len(poses) < 10:
            continue
        t = poses[:, 0]
        v = np.column_stack([np.gradient(poses[:, 1], t), np.gradient(poses[:, 2], t)])  # true ENU velocity
        for t_s, action, source, reason in track.actions:
            i = int(np.searchsorted(t, t_s))
            if source != "reflex" or not reason.startswith("ranges") or action not in FIRED_BEAM or i >= len(t) - 1:
                continue
            yaw = poses[i, 4] + FIRED_BEAM[action][1]
            beam = np.array([math.cos(yaw), math.sin(yaw)])
            closed_m, k = 0.0, i
            while k < len(t) - 1 and t[k] < t_s + WINDOW_S and float(v[k] @ beam) > 0.0:
                closed_m += float(v[k] @ beam) * (t[k + 1] - t[k])
                k += 1
            out[(uav, round(t_s, 3), action)] = Firing(run.name, uav, t_s, action, float(v[i] @ beam), closed_m,
                                                       uav in hits and t_s <= hits[uav] <= t_s + WINDOW_S)
    return list(out.values())


def model_m(closing_m_s: np.ndarray, latency_s: float, brake_m_s2: float) -> np.ndarray:
    """The reflex's stopping distance :math:`v t_l + v^2 / (2 a)`, m."""
    return closing_m_s * latency_s + closing_m_s ** 2 / (2.0 * brake_m_s2)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("campaigns", nargs="+", type=Path, help="campaign folders (their runs/ hold the missions)")
    ap.add_argument("--min-closing-m-s", type=float, default=0.3, help="firings closing at least this fast, m/s")
    a = ap.parse_args(argv)
    found = [f for c in a.campaigns for run in sorted(Path(c, "runs").glob("*")) for f in firings(run)]
    fast = [f for f in found if f.closing_m_s >= a.min_closing_m_s]
    kept = [f for f in fast if not f.collided]
    if not kept:
        print("no ranger firings in", ", ".join(map(str, a.campaigns)), file=sys.stderr)
        return 1
    m = CompanionConfig().mission
    v, s = np.array([f.closing_m_s for f in kept]), np.array([f.closed_m for f in kept])
    print(f"{len(found)} ranger firings, {len(fast)} closing at >= {a.min_closing_m_s:g} m/s "
          f"({len(fast) - len(kept)} followed by a collision within {WINDOW_S:g} s, left out); true closing speed "
          f"median {np.median(v):.2f} m/s, largest {v.max():.2f} m/s")
    print(f"{'t_l s':>6} {'a m/s2':>7} {'closed beyond the model':>24} {'p90 ratio':>10} {'p99 ratio':>10} "
          f"{'median model m':>15}")
    configured = (m.reflex_latency_s, m.brake_m_s2)
    for tl, acc in dict.fromkeys([configured, *((x, y) for x in LATENCIES_S for y in DECELERATIONS_M_S2)]):
        mod = model_m(v, tl, acc)
        r = s / mod
        mark = "  (configured: the baseline)" if (tl, acc) == configured else ""
        print(f"{tl:>6.2f} {acc:>7.2f} {100 * np.mean(r > 1):>22.1f} % {np.percentile(r, 90):>10.2f} "
              f"{np.percentile(r, 99):>10.2f} {np.median(mod):>15.2f}{mark}")
    worst = sorted(fast, key=lambda f: -(f.closed_m - float(model_m(np.array(f.closing_m_s), *configured))))[:10]
    print("closed farthest beyond the configured model:")
    for f in worst:
        extra = f.closed_m - float(model_m(np.array(f.closing_m_s), *configured))
        print(f"  {f.run} uav{f.uav} t={f.t_s:.2f} s {f.action}: closing {f.closing_m_s:.2f} m/s, closed "
              f"{f.closed_m:.2f} m ({extra:+.2f} m){', collided' if f.collided else ''}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
