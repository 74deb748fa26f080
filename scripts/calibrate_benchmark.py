"""How hard is the ``benchmark`` preset? Success rates of the paper's greedy and of random.

The preset is calibrated so that the greedy baseline finds the target in roughly 30-70% of
episodes (neither trivial nor hopeless). This script plays N seeded episodes (seed s: the
same target for both policies) in both belief modes and prints each success rate with a
95% bootstrap confidence interval.

Usage: ``python scripts/calibrate_benchmark.py [--episodes 200]``.
"""

from __future__ import annotations

import argparse

import numpy as np
from scipy import stats

from agents import make_policy
from subsearch_env import SubSearchEnv


def success_rate(env: SubSearchEnv, policy_name: str, episodes: int) -> np.ndarray:
    policy = make_policy(policy_name, env=env)
    found = np.zeros(episodes, dtype=bool)
    for seed in range(episodes):
        obs, info = env.reset(seed=seed)
        policy.reset(seed=seed)
        done = False
        while not done:
            obs, _, terminated, truncated, info = env.step(policy.act(obs, info))
            done = terminated or truncated
        found[seed] = info["detected"]
    return found


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=200)
    args = parser.parse_args()
    print(f"benchmark preset, {args.episodes} seeded episodes per row")
    for mode in ("poisson", "particle"):
        env = SubSearchEnv("benchmark", belief_mode=mode)
        for name in ("greedy", "random"):
            found = success_rate(env, name, args.episodes).astype(float)
            ci = stats.bootstrap((found,), np.mean, random_state=0).confidence_interval
            print(f"  belief={mode:8s} {name:7s} success {found.mean():6.1%}"
                  f"  95% CI [{ci.low:.1%}, {ci.high:.1%}]")


if __name__ == "__main__":
    main()
