"""Does the team planner play better when it plans again every R steps? Its own success and
play time for each ``replan_every`` (``agents.planner``), on the same episodes.

    python scripts/replan_probe.py --episodes 1000 --seed 777 --replan none 4 1

The team ``planner`` plays the PettingZoo parallel env of ``benchmark`` with ``--sonars``
sonars: episode i is ``reset(seed=SEED * 100000 + i)`` and the planner's own drift seed is
i (``reset(seed=i)``), the same for every R. Printed: each R's success rate, wall time and
team steps, then each R's paired difference from the first R's [95% bootstrap CI]. ``none``
is the default: one plan an episode.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's packages


def replan_value(text: str) -> int | None:
    """``none`` or an int >= 1 (the planner checks the range)."""
    return None if text == "none" else int(text)


def play(replan_every: int | None, episodes: int, seed: int, sonars: int):
    """(episodes,) bool success of the team planner, its wall time and team steps."""
    from agents import make_policy
    from subsearch_env import parallel_env

    env = parallel_env(n_sonars=sonars)
    planner = make_policy("planner", env=env, replan_every=replan_every)
    success = np.zeros(episodes, dtype=bool)
    steps, t0 = 0, time.perf_counter()
    for i in range(episodes):
        obs, infos = env.reset(seed=seed * 100000 + i)
        planner.reset(seed=i)
        while env.agents:
            obs, _, _, _, infos = env.step(planner.act(obs, infos))
            steps += 1
        success[i] = next(iter(infos.values()))["detected"]
    return success, time.perf_counter() - t0, steps


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--seed", type=int, default=777)
    p.add_argument("--sonars", type=int, default=4)
    p.add_argument("--replan", type=replan_value, nargs="+", default=[None, 4])
    o = p.parse_args(argv)
    if o.episodes < 1:
        raise ValueError(f"--episodes={o.episodes} is outside the allowed range [1, inf)")
    from train.evaluate import paired_text

    results = {}
    for R in o.replan:
        success, wall, steps = play(R, o.episodes, o.seed, o.sonars)
        results[R] = success
        print(f"replan_every={R}: success {success.mean():.1%}, {wall:.0f} s, {steps} team "
              "steps", flush=True)
    first = o.replan[0]
    for R in o.replan[1:]:
        print(f"{R} - {first}: {paired_text(results[R], results[first])}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
