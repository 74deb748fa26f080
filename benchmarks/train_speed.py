"""Training throughput of ``subsearch train``'s PPO against SB3 PPO on CartPole, one run.

Prints env-steps/s of whole PPO iterations (rollout + update, SB3's own loop) for:

* ours: the PPO stage of a model card's run (``--card``; default: the shipped single-sonar
  policy's, ``agents/pretrained/ppo-benchmark.json``): its env options, network and PPO
  settings (its ``training.args``), built by ``train.play.make_train_env`` and
  ``train.ppo.new_model`` as ``subsearch train`` builds them; ``--card default``: the
  defaults of :class:`train.ppo.Args` (MaskablePPO, the default network, 64 envs, n_steps
  64, batch 1024, 4 epochs);
* reference: SB3 PPO ``MlpPolicy`` (64x64) on 64 ``CartPole-v1`` in a ``DummyVecEnv``, same
  PPO settings;
* the env alone (random actions), to show what share of the time training takes;

and the ratio ours / reference. Target (issue 12): at least 3,000 env-steps/s for ours on the
2-core machine. One torch thread and one numba thread, as ``subsearch train`` uses by default
(``--threads 2`` to compare). The rounds alternate ours and the reference; the best round of
each is reported (the machine is shared and its speed varies).

Usage: ``python benchmarks/train_speed.py [--steps 32768] [--rounds 2] [--threads 1]
[--card PATH|default]``
(from a source tree that is not the installed one: ``PYTHONPATH=.``).
Not a test: nothing here asserts on time.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np


def ppo_rate(make_model, steps: int) -> float:
    """Env-steps/s of ``model.learn(steps)`` after one warm-up iteration."""
    model = make_model()
    model.learn(model.n_steps * model.n_envs)  # warm-up: first rollout, first update
    start = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    return steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=32_768, help="env steps timed per round")
    parser.add_argument("--rounds", type=int, default=2, help="alternating rounds")
    parser.add_argument("--threads", type=int, default=1, help="torch and numba threads")
    parser.add_argument("--card", default=None,
                        help="model card whose PPO stage is timed (default: the shipped "
                        "single-sonar policy's); 'default' for train.ppo.Args()")
    args = parser.parse_args()

    import numba
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    from agents.ppo import pretrained_path
    from train.play import make_train_env
    from train.ppo import Args, new_model

    torch.set_num_threads(args.threads)
    numba.set_num_threads(min(args.threads, numba.config.NUMBA_NUM_THREADS))
    if args.card == "default":
        a, what = Args(), "train.ppo.Args() (default network)"
    else:
        card = Path(args.card) if args.card else pretrained_path(1).with_suffix(".json")
        given = json.loads(card.read_text(encoding="utf-8"))["training"]["args"]
        known = {f.name for f in dataclasses.fields(Args)}
        a, what = Args(**{k: v for k, v in given.items() if k in known}), f"the PPO stage of {card}"
    ppo_kw = dict(n_steps=a.n_steps, batch_size=a.batch_size, n_epochs=a.n_epochs,
                  gamma=a.gamma, device="cpu", verbose=0)

    def ours():
        raw, venv = make_train_env(a)
        return new_model(a, raw, venv)

    def cartpole():
        return PPO("MlpPolicy", make_vec_env("CartPole-v1", n_envs=a.num_envs), **ppo_kw)

    venv = make_train_env(a)[0]
    venv.reset()
    rng = np.random.default_rng(0)
    acts = rng.integers(9, size=(400, venv.num_envs))
    for x in acts[:40]:
        venv.step(x)
    start = time.perf_counter()
    for x in acts:
        venv.step(x)
    env_rate = acts.size / (time.perf_counter() - start)

    best_ours, best_ref = 0.0, 0.0
    for r in range(args.rounds):
        o = ppo_rate(ours, args.steps)
        c = ppo_rate(cartpole, args.steps)
        print(f"round {r + 1}: ours {o:,.0f} env-steps/s, CartPole PPO {c:,.0f}")
        best_ours, best_ref = max(best_ours, o), max(best_ref, c)
    print(f"timed: {what}; {a.num_envs} envs, {a.sonars} sonar(s), n_steps {a.n_steps}, "
          f"batch {a.batch_size}, {a.n_epochs} epochs, {a.algo}, env {a.set}, net {a.net}")
    print(f"env alone ({type(venv).__name__}, random moves): {env_rate:,.0f} env-steps/s")
    print(f"PPO training: {best_ours:,.0f} env-steps/s "
          f"(target >= 3,000; the env takes {best_ours / env_rate:.0%} of the time)")
    print(f"SB3 PPO MlpPolicy on CartPole-v1, same PPO settings: {best_ref:,.0f} env-steps/s")
    print(f"ratio ours / CartPole PPO: {best_ours / best_ref:.3f}x")


if __name__ == "__main__":
    main()
