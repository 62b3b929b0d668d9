"""Localisation in closed loop: scripted lawnmower flights in the simulator, the localiser vs ground truth.

Run::

    .venv/bin/python -m benchmarks.bench_ekf                       # 20 seeds x 300 s, both scenarios
    .venv/bin/python -m benchmarks.bench_ekf --quick               # 3 seeds x 60 s
    .venv/bin/python -m benchmarks.bench_ekf --seeds 5 --duration-s 120 --scenario one --workers 2
    .venv/bin/python -m benchmarks.bench_ekf --first-seed 20        # held-out seeds 20-39
    .venv/bin/python -m benchmarks.bench_ekf --set localiser=ekf    # the EKF instead of the particles (default mcl)

Each flight (one UAV, JSBSim physics, the paper's noise: the harness spawns the vehicle N(0, 0.5 m) per
axis off the scenario's start while its autopilot boots at local (0, 0, 0); odometry random walk
0.2 m/sqrt(s) and 5 deg/sqrt(s) in flight; rangers 0.01 m noise, 4 m range) does what the companion does:

1. the EKF starts at the scenario's start pose with sigma 0.5 m (x, y) and 3 deg (the only prior the
   companion has; the truth is the spawn draw, so the initial error is exactly the paper's);
2. arm, take off to ``altitude_m``, switch to offboard and hover ``hover_s`` (5 s) at the scenario's
   start (clear of obstacles, where the path begins) while yawing ``init_sweep_deg`` (90 deg) so the beams
   sweep the walls and the filter locks on before moving;
3. fly the lawnmower path (``route='structure'``, default: the boustrophedon cut to where the rangers fix x and y,
   see :func:`benchmarks.ekf_route.route`; ``--set route=hall`` for ``companion.planner.lawnmower`` over the
   whole hall; 0.8 m clearance, as the mission) for ``duration_s`` *on the EKF's estimate*:
   every ``refresh_s`` (0.1 s) the carrot on the path advances ``speed_m_s``
   (the paper's v_x = 0.8 m/s) unless that puts it more than ``lookahead_m`` from the estimate, and
   becomes the offboard position setpoint with the path velocity as feed-forward (braking into corners at
   ``decel_m_s2``), through ``target_local = odom_now + R(odom_yaw - ekf_yaw) (target_world - ekf_world)``
   (local NED); at the path's end it is flown back to its first waypoint after the start pose and holds
   there (see :class:`benchmarks.ekf_route.Carrot`).

Policy choices of the benchmark (each a :class:`FlightConfig` field, ``--set FIELD=VALUE`` on the command
line; ``--ekf FIELD=VALUE`` for the filter):

* heading: ``yaw_mode='spin'`` (default): the companion turns at the paper's v_psi = 30 deg/s while it
  flies, so that the four horizontal beams scan every direction each 3 s (a slow 4-beam lidar). Measured
  (10 seeds x 300 s, scenario one / two): spin 0.29 / 0.69 m RMSE, 4.3 / 3.9 deg; fixed 45 deg off the walls
  0.82 / 1.75 m, 18 / 33 deg; fixed along the walls 1.11 / 1.37 m; active (``heading_score``) 0.76 / 0.81 m.
* the avoidance reflex (``reflex``, default on): :func:`companion.planner.avoidance.avoidance_action` with
  d_c = 0.3 m overrides the path for one t_f with the DESIGN's back-off (Backward -v_x t_f / 2, Go-left /
  Go-right v_y t_f), so that collisions measure localisation, not the absence of the reflex.
* ``relocalise`` (default off; measured worse): when the filter's sigma exceeds ``lost_sigma_m`` detour to
  the nearest :func:`anchor_points` point. With 4 m rangers the anchors that rest on pillars do not
  re-localise a filter that is already 0.4 m off (the pillar beams are rejected as edge / unmodelled), so the
  vehicle hovers there and drifts: 1.9 / 2.5 m RMSE.
* ``slow_sigma_m`` / ``slow_speed_m_s`` (default off): the odometry drifts per second of flight, not per
  metre, so slowing down in the open makes the error per metre of path larger.
* the structure route's connections may cross open space: in scenario two the 8.9 m diagonal from the
  west entry zone (-8.1, -1.7) to the main door (0, 2.3), 6 m of it with nothing fixing x within 4 m,
  is where most of its runs above 1 m start (t = 42-56 s). Restricting the connections' search to
  localisable cells (even with one 0.2 m cell of slack) does not connect those two places, so the
  diagonal stays (not measured further).
* the way back ends at the route's first waypoint after the start pose, not at the start pose: scenario
  two's start has no structure within 4 m in x, and the vehicle held there at the end of the flight while
  x drifted freely at 0.2 m/sqrt(s) (with the Gauss-Markov filter 6 of the 20 runs had their largest error
  at t = 300-306 s). With this and ``localised_sigma_m`` below (filter of the time, 20 seeds x 300 s):
  scenario two 0.205 -> 0.186 m RMSE, 13 -> 10 runs above 1 m; scenario one 0.145 -> 0.135 m, 5 -> 4
  runs (its start is near a wall). Flying the route back and forth for the whole flight instead measured
  0.172 m in scenario one (the hold at the end of its 46 m route is easy).
* ``localised_sigma_m`` (0.2 m): the errors are sampled from the first ranger update on the path at
  which the filter's own largest position sigma is at most 0.2 m; before that (scenario two only: up to 3.8 s
  on the first leg, flying to structure from the start, where the spawn error N(0, 0.5 m) plus the hover's
  drift is not observable in x) the error is the initialisation's, reported apart as
  ``max error before localised`` (up to 1.52 m, 20 seeds) and not counted as divergence. Scenario one is localised at
  the first update of the path.

The EKF is fed as the MAVLink streams would: LOCAL_POSITION_NED + ATTITUDE at 30 Hz, the six
DISTANCE_SENSOR readings at 10 Hz. Errors are sampled at every ranger update during step 3 once the
filter is localised.

Figures per scenario (all samples of all seeds pooled):

* position RMSE (2-D) and yaw RMSE of the EKF, and of dead reckoning (the odometry mapped from the
  nominal start, no ranger correction) in the same runs;
* ``in 2-sigma``: fraction of samples with the 2-D position error inside the filter's own 2-sigma
  region, i.e. the squared Mahalanobis distance e^T P_xy^-1 e <= 6.18 (the chi-square(2) quantile
  of 95.45 %, the 2-D equivalent of 2 sigma); per-axis and yaw figures beside it;
* max position error over all runs (> 1 m counts as divergence), collisions;
* throughput: horizontal ranger readings per second of wall time spent in ``update_rangers``
  (each reading with its 7-ray Jacobian stencil; the up/down beams are extra).
"""

from __future__ import annotations

import argparse
import math
import multiprocessing as mp
import os
import time
from dataclasses import fields, replace

import numpy as np

from benchmarks.ekf_flight import CHI2_2D_2SIGMA, FlightConfig, FlightResult, fly, world
from benchmarks.ekf_route import cached_anchors
from companion.frames import wrap_pi
from companion.localisation import EkfConfig

GOALS = {"one": 0.15, "two": 0.25}

# ------------------------------------------------------------------------------------------------
# statistics
# ------------------------------------------------------------------------------------------------


def _stats(all_results: list[FlightResult]) -> dict[str, float]:
    results = [r for r in all_results if len(r.t_s)] or all_results
    t = np.concatenate([r.truth for r in results])
    e = np.concatenate([r.ekf for r in results])
    d = np.concatenate([r.dr for r in results])
    p = np.concatenate([r.cov for r in results])
    err = e[:, :2] - t[:, :2]
    yaw_err = wrap_pi(e[:, 2] - t[:, 2])
    dr_err = d[:, :2] - t[:, :2]
    dr_yaw = wrap_pi(d[:, 2] - t[:, 2])
    pxy = p[:, :2, :2]
    m2 = np.einsum("ni,nij,nj->n", err, np.linalg.inv(pxy), err)
    sx, sy, syaw = np.sqrt(p[:, 0, 0]), np.sqrt(p[:, 1, 1]), np.sqrt(p[:, 2, 2])
    wall = sum(r.update_wall_s for r in results)
    n_read = sum(r.horizontal_readings for r in results)
    norm = np.linalg.norm(err, axis=1)
    return {
        "runs": len(all_results),
        "samples": len(t),
        "rmse_m": float(np.sqrt(np.mean(np.sum(err**2, axis=1)))),
        "yaw_rmse_deg": math.degrees(float(np.sqrt(np.mean(yaw_err**2)))),
        "in2sigma": float(np.mean(m2 <= CHI2_2D_2SIGMA)),
        "in2sigma_axes": float(np.mean((np.abs(err[:, 0]) <= 2 * sx) & (np.abs(err[:, 1]) <= 2 * sy))),
        "in2sigma_yaw": float(np.mean(np.abs(yaw_err) <= 2 * syaw)),
        "p95_m": float(np.percentile(norm, 95)),
        "max_m": float(norm.max()),
        "runs_over_1m": sum(1 for r in all_results if not len(r.t_s)
                            or np.max(np.linalg.norm(r.ekf[:, :2] - r.truth[:, :2], axis=1)) > 1),
        "collisions": sum(1 for r in all_results if r.crashed_by is not None),
        "dr_rmse_m": float(np.sqrt(np.mean(np.sum(dr_err**2, axis=1)))),
        "dr_yaw_rmse_deg": math.degrees(float(np.sqrt(np.mean(dr_yaw**2)))),
        "dr_max_m": float(np.linalg.norm(dr_err, axis=1).max()),
        "updates_per_s": n_read / wall if wall > 0 else math.nan,
        "gated_frac": sum(r.gated for r in results) / max(n_read, 1),
        "path_m": float(np.mean([r.path_done_m for r in results])),
        "reflexes": float(np.mean([r.reflexes for r in results])),
        "detours": float(np.mean([r.detours for r in results])),
        "skipped_m": float(np.mean([r.skipped_m for r in results])),
        "t_localised_s": float(np.nanmax([r.t_localised_s for r in all_results])),
        "init_max_m": float(max(r.init_max_m for r in all_results)),
    }


def _run_one(cfg: FlightConfig) -> FlightResult:
    try:
        import numba

        numba.set_num_threads(1)  # one process per core; the 30-ray casts gain nothing from threads
    except (ImportError, ValueError):
        pass
    return fly(cfg)


def _overrides(name: str, defaults: dict[str, object], items: list[str]) -> dict[str, object]:
    """Parse FIELD=VALUE overrides of the fields ``defaults`` names, the value converted to the default's type."""
    out: dict[str, object] = {}
    for item in items:
        key, _, text = item.partition("=")
        if key not in defaults:
            raise SystemExit(f"{name} has no field {key!r}")
        cur = defaults[key]
        if isinstance(cur, bool):
            out[key] = text.lower() in ("1", "true", "yes", "on")
        elif isinstance(cur, (int, float, str)):
            out[key] = type(cur)(text)
        elif isinstance(cur, tuple):
            out[key] = tuple(float(x) for x in text.split(","))
        else:
            raise SystemExit(f"cannot override {key!r} from the command line")
    return out


def _ekf_config(ranger_sigma_m: float, items: list[str]) -> EkfConfig:
    """The filter's configuration from ``--ranger-sigma-m`` and the ``--ekf FIELD=VALUE`` overrides, the fields by
    their flat names (the relocaliser's as ``reloc``, ``reloc_*`` and ``lockout_*``: EkfConfig.from_flat)."""
    return EkfConfig.from_flat(**{"ranger_sigma_m": ranger_sigma_m,
                                  **_overrides("EkfConfig", EkfConfig().flat(), items)})


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--first-seed", type=int, default=0, help="fly seeds first-seed .. first-seed + seeds - 1")
    ap.add_argument("--duration-s", type=float, default=300.0)
    ap.add_argument("--scenario", choices=("one", "two", "both"), default="both")
    ap.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--quick", action="store_true", help="3 seeds x 60 s")
    ap.add_argument("--heading-deg", type=float, default=FlightConfig.heading_deg,
                    help="world yaw flown (ENU); off-axis headings keep the yaw observable on axis-aligned walls")
    ap.add_argument("--yaw-mode", choices=("fixed", "spin", "active"), default=FlightConfig.yaw_mode,
                    help="heading while flying: fixed, constant spin, or active (most informative for the EKF)")
    ap.add_argument("--altitude-m", type=float, default=FlightConfig.altitude_m)
    ap.add_argument("--initial-sigma-m", type=float, default=FlightConfig.initial_sigma_m)
    ap.add_argument("--ranger-sigma-m", type=float, default=EkfConfig.ranger_sigma_m)
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="override any FlightConfig field (repeatable), e.g. --set reflex=False")
    ap.add_argument("--ekf", action="append", default=[], metavar="FIELD=VALUE",
                    help="override any EkfConfig field (repeatable; the relocaliser's by their flat names "
                         "reloc, reloc_* and lockout_*), e.g. --ekf reloc_window=5")
    args = ap.parse_args(argv)
    seeds, duration = (3, 60.0) if args.quick else (args.seeds, args.duration_s)
    names = ("one", "two") if args.scenario == "both" else (args.scenario,)
    ekf_cfg = _ekf_config(args.ranger_sigma_m, args.ekf)
    base = replace(FlightConfig(duration_s=duration, heading_deg=args.heading_deg, yaw_mode=args.yaw_mode,
                                altitude_m=args.altitude_m, initial_sigma_m=args.initial_sigma_m, ekf=ekf_cfg),
                   **_overrides("FlightConfig", {f.name: getattr(FlightConfig(), f.name) for f in fields(FlightConfig)},
                                args.set))
    cfgs = [replace(base, scenario=n, seed=s) for n in names
            for s in range(args.first_seed, args.first_seed + seeds)]
    w0 = time.perf_counter()
    if base.relocalise:  # before the workers fork, so that they share the anchor maps
        for n in names:
            cached_anchors(n, world(n)[1], base.altitude_m + 0.1, base.clearance_m, base.anchor_min_info)
    if args.workers > 1:
        with mp.get_context("fork").Pool(args.workers) as pool:
            results = pool.map(_run_one, cfgs, chunksize=1)
    else:
        results = [_run_one(c) for c in cfgs]
    wall = time.perf_counter() - w0
    print(f"bench_ekf: localiser {base.localiser}, {seeds} seeds from {args.first_seed} x {duration:.0f} s per "
          f"scenario, yaw mode {base.yaw_mode} "
          f"(heading {base.heading_deg:.0f} deg), cruise {base.speed_m_s} m/s, "
          f"reflex {'on' if base.reflex else 'off'}, relocalise {'on' if base.relocalise else 'off'}, "
          f"{args.workers} workers, {wall:.0f} s wall")
    if args.set or args.ekf:
        print("overrides: " + " ".join(args.set + [f"ekf.{e}" for e in args.ekf]))
    rows = [
        ("position RMSE [m]", "rmse_m", "{:.3f}", "<= {goal}"),
        ("yaw RMSE [deg]", "yaw_rmse_deg", "{:.2f}", "<= 3"),
        ("in 2-sigma (2-D chi2) [%]", "in2sigma", "{:.1%}", ">= 95%"),
        ("in 2-sigma (per axis) [%]", "in2sigma_axes", "{:.1%}", ""),
        ("yaw in 2-sigma [%]", "in2sigma_yaw", "{:.1%}", ""),
        ("p95 position error [m]", "p95_m", "{:.3f}", ""),
        ("max position error [m]", "max_m", "{:.3f}", "< 1"),
        ("runs with error > 1 m", "runs_over_1m", "{:d}", "0"),
        ("collisions", "collisions", "{:d}", "0"),
        ("dead reckoning RMSE [m]", "dr_rmse_m", "{:.3f}", ""),
        ("dead reckoning yaw RMSE [deg]", "dr_yaw_rmse_deg", "{:.1f}", ""),
        ("dead reckoning max [m]", "dr_max_m", "{:.2f}", ""),
        ("ranger updates / s", "updates_per_s", "{:,.0f}", ">= 2,000"),
        ("gated readings [%]", "gated_frac", "{:.1%}", ""),
        ("path flown per run [m]", "path_m", "{:.0f}", ""),
        ("reflex actions per run", "reflexes", "{:.1f}", ""),
        ("relocalisation detours per run", "detours", "{:.1f}", ""),
        ("path skipped per run [m]", "skipped_m", "{:.1f}", ""),
        ("longest time to localise [s]", "t_localised_s", "{:.1f}", ""),
        ("max error before localised [m]", "init_max_m", "{:.2f}", ""),
    ]
    stats = {n: _stats([r for r in results if r.scenario == n]) for n in names}
    head = f"{'':32s}" + "".join(f"{'scenario ' + n:>16s}" for n in names) + f"{'goal':>22s}"
    print(head)
    print("-" * len(head))
    for label, key, fmt, goal in rows:
        vals = "".join(f"{fmt.format(stats[n][key]):>16s}" for n in names)
        g = goal.format(goal="/".join(f"{GOALS[n]:.2f}" for n in names)) if goal else ""
        print(f"{label:32s}{vals}{g:>22s}")
    for r in results:
        if r.crashed_by is not None:
            t_last = r.t_s[-1] if len(r.t_s) else 0.0
            print(f"  scenario {r.scenario} seed {r.seed}: {r.crashed_by} at t = {t_last:.1f} s")


if __name__ == "__main__":
    main()
