"""Plan in the Tiger POMDP with the generic ABT solver: a plain-Python model, nothing compiled by you.

Run::

    .venv/bin/python examples/abt_tiger.py [--seed 1] [--episodes 2000]

Each step: improve the belief tree, take the best action in the (simulated) world, and update the tree
with the action and the observation received. See docs/PLANNER.md.
"""

import argparse

import numpy as np

from companion.planner.abt import ABTSolver
from companion.planner.problems.tiger import Tiger

ACTION_NAMES = ("listen", "open-left", "open-right")

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--seed", type=int, default=1)
parser.add_argument("--episodes", type=int, default=2000, help="ABT episodes per decision")
args = parser.parse_args()

model = Tiger()
rng = np.random.default_rng(args.seed)
state = model.sample_initial(rng)
print(f"the world: {state}")

solver = ABTSolver(model, seed=args.seed, ucb_c=30.0, min_particles=300)
total = 0.0
for step in range(20):
    solver.improve(episodes=args.episodes)
    action = solver.best_action()
    q = ", ".join(f"{n} {v:6.1f}" for n, v in zip(ACTION_NAMES, solver.action_values(), strict=True))
    state, observation, reward, done = model.step(state, action, rng)
    total += reward
    print(f"step {step}: Q = [{q}] -> {ACTION_NAMES[action]}: {observation}, reward {reward:+.0f}")
    if done:
        break
    solver.update(action, observation)
print(f"return {total:+.0f}")
