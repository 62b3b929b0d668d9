#!/usr/bin/env python3
"""HIL check of the planner on the board: decisions per second of the configured policy.

Builds the policy exactly as the mission does (``planner.policy``: the ABT planner on the search model,
or the lawnmower) from the configuration's scenario and start pose, and times ``--decisions``
decisions from that pose with the realtime budget (``planner.time_budget_s``), or with the lockstep one
(``planner.episodes_per_step``) given ``--episodes``. The first decision is timed on its own: it
compiles the planner's numba kernels, or loads them from the cache (``NUMBA_CACHE_DIR``). Exit status
0 and a last line ``PASS`` when every later decision fits in a step (``mission.t_f_s``) and plans at
least ``--min-episodes`` episodes, else 1 and ``FAIL: <what>``.

    check_planner.py --config /etc/uav-search/uav0.toml
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from companion.actions import Pose
from companion.config import load_config
from companion.mission import Mission

from _common import config_parser, exit_status, verdict


def check(config_path: Path, decisions: int, episodes: bool, min_episodes: int) -> bool:
    """The whole check; True when it passed."""
    cfg = load_config(config_path)
    mission = Mission(cfg)
    mission.clock.lockstep = episodes  # the ABT budget: episodes per step in lockstep, wall time in realtime
    t = time.perf_counter()
    policy = mission.make_policy()
    built_s = time.perf_counter() - t
    pl = cfg.planner
    if pl.policy == "abt":
        budget = f"{pl.episodes_per_step} episodes" if episodes else f"{pl.time_budget_s:g} s"
        print(f"planner: abt ({pl.strategy}, reward option {pl.reward_option}), budget {budget} per decision; "
              f"built in {built_s:.2f} s")
    else:
        print(f"planner: {pl.policy}; built in {built_s:.2f} s")
    s = mission.world.start
    pose = Pose(s.x_m, s.y_m, cfg.mission.search_altitude_m, s.yaw_rad)
    times_s, planned = [], []
    for _ in range(decisions + 1):
        t = time.perf_counter()
        action = policy.decide(pose)
        times_s.append(time.perf_counter() - t)
        planned.append(int(policy.statistics().get("episodes", 0)))
    print(f"  first decision {times_s[0]:.2f} s" + (" (compiling or loading the numba cache)" if pl.policy == "abt"
                                                   else "") + f", action {action.value}")
    later, eps = np.asarray(times_s[1:]), np.asarray(planned[1:])
    print(f"  {decisions} decisions in {later.sum():.2f} s: {decisions / later.sum():.1f} decisions/s, "
          f"mean {later.mean():.3f} s, max {later.max():.3f} s")
    if pl.policy == "abt":
        print(f"  episodes per decision: mean {eps.mean():.0f}, min {eps.min()}; "
              f"{eps.sum() / later.sum():.0f} episodes/s")
    problems = []
    if later.max() > cfg.mission.t_f_s:
        problems.append(f"a decision took {later.max():.2f} s > mission.t_f_s = {cfg.mission.t_f_s:g} s")
    if pl.policy == "abt" and eps.min() < min_episodes:
        problems.append(f"a decision planned {eps.min()} episodes < {min_episodes}")
    return verdict(problems)


def main(argv: list[str] | None = None) -> int:
    """Command line; exit status 0 on PASS, 1 on FAIL, 2 for a bad configuration."""
    p = config_parser(__doc__)
    p.add_argument("--decisions", type=int, default=10, help="decisions timed after the first (default 10)")
    p.add_argument("--episodes", action="store_true", help="plan planner.episodes_per_step episodes per decision "
                   "(the lockstep budget) instead of planner.time_budget_s")
    p.add_argument("--min-episodes", type=int, default=100, help="fewest acceptable ABT episodes per decision "
                   "(default 100)")
    args = p.parse_args(argv)
    return exit_status(lambda: check(args.config, max(1, args.decisions), args.episodes, args.min_episodes))


if __name__ == "__main__":
    sys.exit(main())
