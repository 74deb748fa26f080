"""How a team's sonars share the search: do they spread over the mass or stack in one cell?

    python scripts/team_spread.py --episodes 300 --seed 0 --policies greedy,ppo,planner \\
        --policy-set 'ppo.decoding="independent"'

Plays each policy on the first ``--episodes`` evaluation episodes of ``--seed``
(``train.evaluate.episode_seeds``; the PettingZoo team env of ``--sonars`` sonars with the
shipped team card's observation options, which no policy here is hurt by) and records every
sonar's cell after every step. Printed per policy: the success rate, the share of steps
with two or more sonars in one cell, the mean number of distinct cells the team occupies
at each step, and the mean distance (in cells, Chebyshev) from each sonar to its nearest
teammate. ``--policy-set NAME.KEY=VALUE`` as in ``subsearch evaluate``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's packages


def spread(cells: np.ndarray, nx: int) -> tuple[np.ndarray, np.ndarray]:
    """(T,) distinct cells and (T,) mean nearest-teammate distance of a (T, K) cell track."""
    distinct = np.array([len(set(row.tolist())) for row in cells])
    x, y = cells % nx, cells // nx
    d = np.maximum(abs(x[:, :, None] - x[:, None]), abs(y[:, :, None] - y[:, None]))
    K = cells.shape[1]
    d = d + np.eye(K, dtype=d.dtype)[None] * (10 * nx)  # a sonar is not its own teammate
    return distinct, d.min(2).mean(1)


def play(name: str, seeds: list[int], sonars: int, kwargs: dict) -> dict:
    """One policy's figures (module docstring) on the episodes ``seeds``."""
    from agents import make_policy
    from agents.ppo import PRETRAINED_DIR
    from subsearch_env import parallel_env
    from train.evaluate import team_episode

    card = json.loads((PRETRAINED_DIR / "ppo-benchmark-k4.json").read_text())
    env = parallel_env(n_sonars=sonars, scenario="benchmark", **card["env"]["overrides"])
    core = env.unwrapped.core
    policy = make_policy(name, env=env, **kwargs)
    found, distinct, nearest, by_step = [], [], [], {}
    for s in seeds:
        track = []
        for _, infos in team_episode(env, policy, s):
            track.append(core.sonar_cell[0].copy())
            last = infos
        n, d = spread(np.array(track), core.nx)
        distinct.append(n)
        nearest.append(d)
        for t, v in enumerate(n):
            by_step.setdefault(t, []).append(v)
        found.append(bool(next(iter(last.values()))["detected"]))
    env.close()
    n = np.concatenate(distinct)
    return {"success": float(np.mean(found)), "stacked_steps": float(np.mean(n < sonars)),
            "nearest_teammate_cells": float(np.concatenate(nearest).mean()),
            "distinct_cells_by_step": [round(float(np.mean(by_step[t])), 2)
                                       for t in sorted(by_step)]}


def main(argv: list[str] | None = None) -> int:
    from train.evaluate import episode_seeds, parse_policy_option

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--episodes", type=int, default=300)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--sonars", type=int, default=4)
    p.add_argument("--policies", default="greedy,ppo,planner")
    p.add_argument("--policy-set", action="append", default=[], type=parse_policy_option,
                   metavar="NAME.KEY=VALUE")
    o = p.parse_args(argv)
    if o.episodes < 1 or o.sonars < 2:
        raise ValueError(f"--episodes={o.episodes} (allowed >= 1), --sonars={o.sonars} "
                         "(allowed >= 2)")
    names = [n.strip() for n in o.policies.split(",") if n.strip()]
    kwargs: dict[str, dict] = {n: {} for n in names}
    for name, key, value in o.policy_set:
        if name not in kwargs:
            raise ValueError(f"--policy-set {name}.{key}: {name!r} is not one of {names}")
        kwargs[name][key] = value
    seeds = episode_seeds(o.seed, o.episodes)
    for name in names:
        r = play(name, seeds, o.sonars, kwargs[name])
        print(f"{name}: success {r['success']:.1%}, steps with sonars stacked "
              f"{r['stacked_steps']:.1%}, nearest teammate {r['nearest_teammate_cells']:.2f} "
              f"cells; distinct cells by step: "
              + " ".join(f"{v:.2f}" for v in r["distinct_cells_by_step"]), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
