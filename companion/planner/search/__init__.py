"""The search model (the paper's Ob-Dec-POMDP) for the generic ABT solver, and its policy.

* :class:`SearchModel`: states, search actions, observations, rewards (options A / B), heuristic, as a
  compiled model of :class:`companion.planner.abt.ABTSolver`.
* :class:`AbtPolicy`: :class:`companion.policy.Policy` over the model (decide / observe / peer cells).
* :class:`SearchParams`: the model's and the policy's parameters, built once from the configuration.
* :class:`AbstractSearchSim`: the model's own abstract world (truth pose with the paper's noise, a
  fixed target), for tests and benchmarks.
"""

from .model import REWARDS, SearchModel, divided_zone
from .params import SearchParams
from .policy import STRATEGIES, UNCERTAIN_REACH_MAX_M, AbtPolicy
from .sim import AbstractSearchSim, SimResult, run_episode

__all__ = ["REWARDS", "STRATEGIES", "UNCERTAIN_REACH_MAX_M", "AbstractSearchSim", "AbtPolicy", "SearchModel",
           "SearchParams", "SimResult", "divided_zone", "run_episode"]
