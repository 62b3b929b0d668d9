"""RockSample(7,8) benchmark of the generic ABT solver against the TAPIR anchor.

Run::

    .venv/bin/python -m benchmarks.bench_rocksample [--runs 20 --episodes 10000 --seed 0]

Each run samples the true rocks, then repeats: ``improve(episodes=E)``, execute ``best_action()`` in the
true environment (the model's Python ``step`` with its own generator), ``update(a, o)`` (re-root, prune,
particle-filter top-up to 1000). A run stops at the exit or after ``--max-steps`` steps (TAPIR's
``nSteps = 150``). Solver settings follow TAPIR's config: ``ucb(5.0)``, exact-MDP heuristic,
``maximumDepth = 90``, ``minParticleCount = 1000``, discount 0.95.

Reported: mean discounted return +- SEM over runs, search episodes/s (episodes divided by the time inside
``improve``), the time per step including the re-root, the solver's tree memory (bytes in its used rows at
peak), the process peak RSS with its breakdown (after imports, after warm-up, peak anonymous memory), and,
as an in-run baseline, the episodes/s of the same solver driving the plain-Python version of the model
(through the interpreter bridge) for a few steps.

Memory. Every numba function of the solver and of the model is cached on disk (``NUMBA_CACHE_DIR`` when
set). The first run on a machine compiles (cold: LLVM adds about 90 MB of transient memory and about
10-25 s); later runs load the object code (warm). The benchmark prints which case it was. The process
floor after loading numba and the cached code is about 160 MB (``import numba`` alone is about 90 MB, the
first cached call about 60 MB more: LLVM's code pages and numba's typing modules; of the floor about 90 MB
are clean file-backed pages, 69 MB of them ``libllvmlite.so``, measured from /proc/self/smaps). The tree
adds its used rows on top and nothing else: it is re-rooted in place, its spare capacity is never backed
by memory, and at the default capacity it does not grow (a growth would hold it twice while copying).

Where scipy is installed, numba loads its BLAS when its CPU target starts (``numba.np.arraymath`` checks for
it): about 12 MB more. Nothing of this project needs scipy, so neither a companion's install nor the development
venv has it unless something else brought it; the benchmark prints whether it was loaded. To measure the
planner process exactly as a board installs it::

    python3 -m venv /tmp/board && /tmp/board/bin/pip install . && /tmp/board/bin/python -m benchmarks.bench_rocksample

The file-backed part depends on the page cache: in the first runs after ``pip install`` wrote
``libllvmlite.so`` the kernel maps more of its cached pages per fault (measured: 116 MB of file pages, peak
195 MB) than once those pages have been evicted and read back (87 MB, peak 167 MB), as after a reboot.
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np

from companion.planner.abt import ABTSolver, core, peak_rss_bytes
from companion.planner.problems.rocksample import RockSample

TAPIR = {"return": 17.67, "sem": 1.30, "eps_per_s": 75_500.0, "memory_mb": 1700.0}


def rss_mb() -> float:
    """Peak resident set size of this process in MB."""
    return peak_rss_bytes() / 2**20


def rss_split_mb() -> tuple[float, float]:
    """Resident memory now, MB: (anonymous, file-backed). The file-backed part is mostly LLVM's code pages
    (``libllvmlite.so``), clean pages the kernel can drop and re-read; the anonymous part is what the
    process really holds (heap, numba's objects and compiled code, the tree). 0 where /proc is missing."""
    try:
        with open("/proc/self/status") as f:
            kb = {k: float(v.split()[0]) for k, v in (ln.split(":", 1) for ln in f) if k in ("RssAnon", "RssFile")}
    except OSError:
        return 0.0, 0.0
    return kb.get("RssAnon", 0.0) / 1024.0, kb.get("RssFile", 0.0) / 1024.0


def run_once(model: RockSample, seed: int, episodes: int, max_steps: int, compiled: bool = True,
             steps_limit: int | None = None, ucb_c: float = 5.0, estimator: str = "max") -> dict[str, float]:
    """One episode of the real problem.

    Returns
    -------
    dict
        ``return`` (discounted), ``steps``, ``search_episodes``, ``search_s``, ``wall_s``,
        ``tree_mb`` (peak MB in the tree's used rows), ``anon_mb`` (peak anonymous resident MB, sampled
        after each search).
    """
    rng = np.random.default_rng([seed, 99])
    state = model.sample_initial(rng)
    solver = ABTSolver(model, seed=seed, ucb_c=ucb_c, max_depth=90, min_particles=1000, compiled=compiled,
                       estimator=estimator)
    ret, disc = 0.0, 1.0
    eps, search_s, tree_peak, anon_peak = 0, 0.0, 0, 0.0
    t0 = time.perf_counter()
    steps = 0
    limit = max_steps if steps_limit is None else min(max_steps, steps_limit)
    for _ in range(limit):
        ts = time.perf_counter()
        eps += solver.improve(episodes=episodes)
        search_s += time.perf_counter() - ts
        tree_peak = max(tree_peak, solver.memory_bytes())
        anon_peak = max(anon_peak, rss_split_mb()[0])
        a = solver.best_action()
        state, obs, r, term = model.step(state, a, rng)
        ret += disc * r
        disc *= model.discount
        steps += 1
        if term:
            break
        solver.update(a, obs)
    return {
        "return": ret,
        "steps": steps,
        "search_episodes": eps,
        "search_s": search_s,
        "wall_s": time.perf_counter() - t0,
        "tree_mb": tree_peak / 2**20,
        "anon_mb": anon_peak,
    }


def main(argv: list[str] | None = None) -> None:
    """Command-line entry point."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--episodes", type=int, default=10_000)
    ap.add_argument("--max-steps", type=int, default=150)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--ucb", type=float, default=5.0, help="UCB constant (TAPIR: 5)")
    ap.add_argument("--estimator", choices=["mean", "max"], default="mean")
    ap.add_argument("--python-steps", type=int, default=3, help="steps of the plain-Python baseline")
    args = ap.parse_args(argv)

    rss_imports = rss_mb()
    model = RockSample()
    t0 = time.perf_counter()
    run_once(model, seed=10_000, episodes=200, max_steps=2)  # compile, or load the numba cache
    compile_s = time.perf_counter() - t0
    rss_after_compile = rss_mb()
    cache = "cold: compiled" if core.run_episodes.stats.cache_misses else "warm: loaded from the numba cache"

    results = []
    for i in range(args.runs):
        res = run_once(model, seed=args.seed + i, episodes=args.episodes, max_steps=args.max_steps,
                       ucb_c=args.ucb, estimator=args.estimator)
        results.append(res)
        print(f"run {i:3d}: return {res['return']:7.2f}  steps {res['steps']:3d}  "
              f"{res['search_episodes'] / res['search_s']:9.0f} ep/s  tree {res['tree_mb']:.1f} MB", flush=True)
    rets = np.array([r["return"] for r in results])
    sem = rets.std(ddof=1) / math.sqrt(len(rets)) if len(rets) > 1 else float("nan")
    eps = sum(r["search_episodes"] for r in results)
    search_s = sum(r["search_s"] for r in results)
    wall_s = sum(r["wall_s"] for r in results)
    steps = sum(r["steps"] for r in results)
    tree_mb = max(r["tree_mb"] for r in results)
    peak = rss_mb()
    anon_peak = max(r["anon_mb"] for r in results)
    _, file_mb = rss_split_mb()

    py_model = RockSample()
    run_once(py_model, seed=20_000, episodes=50, max_steps=1, compiled=False)  # compile the bridge
    py = run_once(py_model, seed=1, episodes=min(args.episodes, 2000), max_steps=args.max_steps,
                  compiled=False, steps_limit=args.python_steps)

    rate = eps / search_s
    print()
    print(f"RockSample(7,8), {args.runs} runs, {args.episodes} episodes/step, warm-up {compile_s:.1f} s ({cache})")
    print(f"{'':28s}{'this solver':>18s}{'TAPIR (ABT.md)':>18s}")
    print(f"{'mean discounted return':28s}{rets.mean():9.2f} +- {sem:5.2f}"
          f"{TAPIR['return']:10.2f} +- {TAPIR['sem']:4.2f}")
    print(f"{'episodes/s (search)':28s}{rate:18,.0f}{TAPIR['eps_per_s']:18,.0f}   "
          f"({100 * rate / TAPIR['eps_per_s']:.0f} % of TAPIR)")
    print(f"{'episodes/s (incl. re-root)':28s}{eps / wall_s:18,.0f}")
    print(f"{'tree used rows peak (MB)':28s}{tree_mb:18.1f}")
    print(f"{'process peak RSS (MB)':28s}{peak:18.1f}{TAPIR['memory_mb']:18,.0f}   "
          f"(after imports {rss_imports:.0f} MB, after warm-up {rss_after_compile:.0f} MB)")
    print(f"{'  of it anonymous (MB)':28s}{anon_peak:18.1f}   (file-backed now {file_mb:.0f} MB: LLVM's and the "
          "libraries' code pages)")
    print(f"{'  scipy':28s}{'loaded' if 'scipy.linalg' in sys.modules else 'not installed':>18s}   "
          "(numba loads its BLAS when it is installed, about 12 MB; nothing here needs it)")
    print(f"{'mean steps per run':28s}{steps / len(results):18.1f}")
    print(f"{'pure-Python model path':28s}{py['search_episodes'] / py['search_s']:18,.0f}   "
          f"episodes/s ({py['steps']} steps, {py['search_episodes']} episodes, same core via the bridge)")


if __name__ == "__main__":
    main()
