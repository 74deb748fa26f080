"""Does the ``distinct`` decoding gain more if it starts later? The team planner that the
shipped K = 4 network imitates keeps two or more sonars in one cell at every team step of
its first four steps and at under half of its steps from step 7 on
(``docs/selection/session-20.md``); ``distinct`` forbids that from step 0. This probe plays
one shipped network decoded ``distinct`` from each of ``--starts`` (the network's own
argmax before the start step), on the same episodes, and prints each one's success rate
and its paired difference with the first start [95% bootstrap CI].

    python scripts/late_distinct_probe.py agents/pretrained/ppo-benchmark-k4.json \\
        --episodes 4000 --eval-seed 21 --starts 0,7

The episodes: the first episode of each of ``--episodes`` validation seeds of
``--eval-seed`` (``train.play.validation_seeds``: never training episodes, never
``subsearch evaluate``'s), deterministic and masked. The step is read from the
observation's ``time`` (the elapsed fraction of the horizon).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's packages
sys.path.insert(0, str(Path(__file__).resolve().parent))


def late_distinct_moves(net, n_sonars: int, horizon_steps: int, start: int):
    """``act(obs, mask)`` for :func:`train.play.first_episodes`: each sonar's own argmax
    before team step ``start``, the ``distinct`` decoding from it on (one forward pass)."""
    import torch

    from agents.decoding import decode
    from agents.ppo import masked_scores, observation_tensors

    s = net.settings

    def act(obs, mask):
        scores = masked_scores(net, observation_tensors(obs, batch=True),
                               torch.as_tensor(np.asarray(mask, dtype=bool)))
        distinct = decode(scores, obs["position"], s.nx, s.ny, n_sonars, "distinct")
        step = np.rint(np.asarray(obs["time"])[:, 0] * horizon_steps).astype(int)
        return np.where(step >= start, distinct, scores.argmax(1))

    return act


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("card", help="a shipped policy's card (.json beside its .pt)")
    p.add_argument("--episodes", type=int, default=4000)
    p.add_argument("--eval-seed", type=int, required=True)
    p.add_argument("--starts", default="0,7",
                   help="comma-separated team steps at which the distinct decoding starts")
    o = p.parse_args(argv)
    starts = [int(s) for s in o.starts.split(",")]
    if o.episodes < 1 or any(s < 0 for s in starts):
        raise ValueError(f"--episodes {o.episodes}, --starts {starts} (allowed: >= 1, >= 0)")
    import torch
    from clone_probe import probe_args

    from agents.ppo import load_network
    from subsearch_env.scenario import load_scenario
    from train.evaluate import paired_text
    from train.play import first_episodes, validation_seeds

    torch.set_num_threads(2)
    a = probe_args(o.card)
    net, _ = load_network(Path(o.card).with_suffix(".pt"))
    net.eval()
    horizon = load_scenario(a.scenario).horizon_steps
    seeds = validation_seeds(o.eval_seed, o.episodes)
    success = {}
    for s in starts:
        t0 = time.perf_counter()
        with torch.no_grad():
            success[s], _ = first_episodes(late_distinct_moves(net, a.sonars, horizon, s),
                                           a, seeds)
        print(f"distinct from step {s}: success {success[s].mean():.2%} "
              f"({time.perf_counter() - t0:.0f} s)", flush=True)
    for s in starts[1:]:
        print(f"from step {s} - from step {starts[0]}: "
              f"{paired_text(success[s], success[starts[0]])} "
              f"({o.episodes} episodes of validation seed {o.eval_seed})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
