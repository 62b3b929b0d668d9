"""Physics and controller throughput: lockstep ticks/s, real-time factor, us per vehicle-step.

Run::

    .venv/bin/python -m benchmarks.bench_physics            # 60 s of simulated flight per case
    .venv/bin/python -m benchmarks.bench_physics --sim-s 20 --repeat 3

Cases, each for 1 and 3 vehicles stepped in lockstep at the 250 Hz base rate:

* ``jsbsim run() raw``  bare ``FGFDMExec.run()`` of the generated model (no property I/O);
* ``jsbsim``            JSBSim backend alone, open-loop constant hover commands;
* ``python``            pure-Python backend alone, same commands;
* ``jsbsim+ctl``        JSBSim + the PX4-like controller (numba kernels), hovering on a setpoint;
* ``python+ctl``        pure-Python backend + controller;
* ``jsbsim+ctl(py)``    JSBSim + controller with the kernels interpreted (no numba).

The real-time factor is simulated time over wall time for the whole fleet (``ticks/s * dt``).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

from sitl_harness.control import HAVE_NUMBA, Controller, Setpoint
from sitl_harness.physics import QuadParams, make_physics

DT_S = 1.0 / 250.0


def _fleet(backend: str, n: int, with_ctl: bool, use_numba: bool) -> Callable[[int], None]:
    """Build ``n`` airborne vehicles and return ``run(ticks)`` stepping them in lockstep."""
    params = QuadParams()
    hover = (params.hover_cmd,) * 4
    vehicles = []
    for i in range(n):
        phys = make_physics("jsbsim" if backend == "jsbsim-raw" else backend, params, DT_S)
        phys.reset((0.0, 3.0 * i, 0.0), 0.0)
        ctl = Controller(quad=params, use_numba=use_numba) if with_ctl else None
        sp = Setpoint(pos_ned_m=(0.5, 3.0 * i, -1.5), yaw_rad=0.3)
        vehicles.append((phys, ctl, sp))
    # get everybody off the floor first (the benchmark measures flight, not standing)
    for phys, ctl, sp in vehicles:
        s = phys.state
        for k in range(750):
            if ctl is not None:
                s = phys.step(ctl.update(s, sp))
                continue
            s = phys.step((0.8,) * 4 if k < 75 else hover)

    if backend == "jsbsim-raw":
        runs = [phys._run for phys, _, _ in vehicles]  # the bound FGFDMExec.run

        def run(ticks: int) -> None:
            for _ in range(ticks):
                for r in runs:
                    r()

    elif with_ctl:
        steppers = [(phys.step, ctl.update, sp, phys) for phys, ctl, sp in vehicles]

        def run(ticks: int) -> None:
            states = [p.state for _, _, _, p in steppers]
            for _ in range(ticks):
                for j, (step, update, sp, _p) in enumerate(steppers):
                    states[j] = step(update(states[j], sp))

    else:
        steps = [phys.step for phys, _, _ in vehicles]

        def run(ticks: int) -> None:
            for _ in range(ticks):
                for step in steps:
                    step(hover)

    return run


def bench(backend: str, n: int, with_ctl: bool, use_numba: bool, sim_s: float, repeat: int) -> float:
    """Best wall time [s] over ``repeat`` runs of ``sim_s`` simulated seconds for ``n`` vehicles."""
    ticks = round(sim_s / DT_S)
    best = float("inf")
    for _ in range(repeat):
        run = _fleet(backend, n, with_ctl, use_numba)
        t0 = time.perf_counter()
        run(ticks)
        best = min(best, time.perf_counter() - t0)
    return best


def main(argv: list[str] | None = None) -> None:
    """Print a throughput table."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sim-s", type=float, default=60.0, help="simulated seconds per case (default 60)")
    ap.add_argument("--repeat", type=int, default=2, help="runs per case, best kept (default 2)")
    args = ap.parse_args(argv)
    cases = [
        ("jsbsim run() raw", "jsbsim-raw", False, HAVE_NUMBA),
        ("jsbsim", "jsbsim", False, HAVE_NUMBA),
        ("python", "python", False, HAVE_NUMBA),
        ("jsbsim+ctl", "jsbsim", True, HAVE_NUMBA),
        ("python+ctl", "python", True, HAVE_NUMBA),
    ]
    if HAVE_NUMBA:
        cases.append(("jsbsim+ctl(py)", "jsbsim", True, False))
    ticks = round(args.sim_s / DT_S)
    print(f"dt = {DT_S * 1e3:.1f} ms, {args.sim_s:.0f} s simulated per case, best of {args.repeat}")
    print(f"controller kernels: {'numba' if HAVE_NUMBA else 'interpreted'}")
    print(f"{'case':<17}{'UAVs':>5}{'ticks/s':>12}{'veh-steps/s':>14}{'RT factor':>11}{'us/veh-step':>13}")
    for label, backend, with_ctl, use_numba in cases:
        for n in (1, 3):
            wall = bench(backend, n, with_ctl, use_numba, args.sim_s, args.repeat)
            tps = ticks / wall
            print(
                f"{label:<17}{n:>5}{tps:>12,.0f}{tps * n:>14,.0f}{tps * DT_S:>10.0f}x{wall / (ticks * n) * 1e6:>13.2f}"
            )


if __name__ == "__main__":
    main()
