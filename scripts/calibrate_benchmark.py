"""How hard is the ``benchmark`` preset, and does its search area hold the target?

The preset is set up so that the paper's greedy baseline finds the target in roughly 30-70%
of episodes (neither trivial nor hopeless), the forecast-placed grid holds the target in at
least 95% of looks, and the drift, integrated at the search interval, stays close to a
fine integration. This script prints, for N seeded episodes (seed s: the same target for
every policy), in each belief mode:

* the success rate of greedy, random and the perfect-information bound ``oracle`` (marked
  as such: it reads the target's true path) with Wilson 95% intervals;
* the fraction of greedy's looks with the target off the grid;

and, once, the difference between the targets' paths integrated at the preset's
``drift_dt_s`` and at 300 s (same draws): median and 95th percentile in metres.

Usage: ``python scripts/calibrate_benchmark.py [--episodes 200]``. The belief's own
reliability is measured by ``subsearch calibration``.
"""

from __future__ import annotations

import argparse

import numpy as np

from agents import make_policy
from agents.oracle import LABEL as ORACLE_LABEL
from subsearch_env import SubSearchEnv, load_scenario
from subsearch_env.drift import DriftModel
from subsearch_env.episodes import EpisodeBank
from train.calibration import wilson_interval

BELIEFS = {
    "particle (default)": {},
    "poisson, ensemble form": {"belief_mode": "poisson"},
    "poisson, paper form": {"belief_mode": "poisson", "poisson_form": "paper"},
}


def play(env: SubSearchEnv, policy_name: str, episodes: int) -> tuple[np.ndarray, float]:
    """Success per episode and the fraction of looks with the target off the grid."""
    policy = make_policy(policy_name, env=env)
    found = np.zeros(episodes, dtype=bool)
    looks = off = 0
    for seed in range(episodes):
        obs, info = env.reset(seed=seed)
        policy.reset(seed=seed)
        done = False
        while not done:
            obs, _, terminated, truncated, info = env.step(policy.act(obs, info))
            done = terminated or truncated
            looks += 1
            off += info["target_cell"] < 0
        found[seed] = info["detected"]
    return found, off / max(looks, 1)


def integration_error(episodes: int) -> np.ndarray:
    """Distances [m] between the targets' positions at the search-interval boundaries
    integrated at the preset's drift_dt_s and at 300 s, same episodes."""
    paths = []
    for dt in (None, 300.0):
        s = load_scenario("benchmark") if dt is None else load_scenario("benchmark",
                                                                        drift_dt_s=dt)
        bank = EpisodeBank(s, DriftModel(s), 1)
        bank.seed(0, 0)
        paths.append(np.stack([bank.next(0).targets_xy[0] for _ in range(episodes)]))
    return np.hypot(*np.moveaxis(paths[0] - paths[1], -1, 0)).ravel()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=200)
    args = parser.parse_args()
    n = args.episodes
    print(f"benchmark preset, {n} seeded episodes per row")
    for label, overrides in BELIEFS.items():
        env = SubSearchEnv("benchmark", **overrides)
        for name in ("greedy", "random", "oracle"):
            found, off = play(env, name, n)
            lo, hi = wilson_interval(int(found.sum()), n)
            shown = ORACLE_LABEL if name == "oracle" else name
            extra = f"  target off the grid in {off:.1%} of looks" if name == "greedy" else ""
            print(f"  belief={label:24s} {shown:38s} success {found.mean():6.1%}"
                  f"  95% CI [{lo:.1%}, {hi:.1%}]{extra}")
    d = integration_error(n)
    dt = load_scenario("benchmark").drift_dt_s
    print(f"targets integrated at {dt:.0f} s vs 300 s: median {np.median(d):.0f} m, "
          f"95th percentile {np.percentile(d, 95):.0f} m, max {d.max():.0f} m "
          f"(cell {load_scenario('benchmark').cell_size_m:.0f} m)")


if __name__ == "__main__":
    main()
