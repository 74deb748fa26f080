"""Environment speed on ``benchmark`` against Gymnasium's CartPole, measured in the same run.

Prints steps per second (random actions, resets included) and the ratios the Gymnasium
environment issue asks for:

* Poisson belief, the benchmark's (ensemble) form and the paper's eq 4-5: single env vs
  unwrapped CartPole-v1; native vector env (64 envs) vs CartPole's native vector env.
* Particle belief (1,000 particles): the same two ratios.
* Native vector env vs Gymnasium's SyncVectorEnv over 64 single envs.

Each figure under each condition (``_load.py``): quiet machine with the default threads and
with one thread (``threads=1``), and with ``--busy N`` also with N spinning background
processes (default threads, one thread), side by side; the ratios to CartPole are of the
quiet default figures.

Usage: ``python benchmarks/env_speed.py [--steps N] [--envs 64] [--repeats 3] [--busy N]``.
Not a test: nothing here asserts on time.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np
from _load import header, measure, table
from gymnasium.envs.classic_control.cartpole import CartPoleEnv, CartPoleVectorEnv

from subsearch_env import SubSearchEnv, SubSearchVectorEnv


def single_rate(env: gym.Env, steps: int, seed: int = 0) -> float:
    """Steps per second of a single env under random actions (resets included)."""
    rng = np.random.default_rng(seed)
    actions = rng.integers(env.action_space.n, size=steps)
    env.reset(seed=seed)
    for a in actions[: steps // 10]:  # warm-up
        _, _, term, trunc, _ = env.step(int(a))
        if term or trunc:
            env.reset()
    start = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = env.step(int(a))
        if term or trunc:
            env.reset()
    return steps / (time.perf_counter() - start)


def vector_rate(env, n_envs: int, steps: int, seed: int = 0) -> float:
    """Environment-steps per second of a vector env (autoreset inside)."""
    rng = np.random.default_rng(seed)
    n_actions = env.single_action_space.n
    actions = rng.integers(n_actions, size=(steps, n_envs))
    env.reset(seed=seed)
    for a in actions[: steps // 10]:
        env.step(a)
    start = time.perf_counter()
    for a in actions:
        env.step(a)
    return steps * n_envs / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000, help="single-env steps per run")
    parser.add_argument("--envs", type=int, default=64, help="vector env size")
    parser.add_argument("--repeats", type=int, default=3,
                        help="rounds; each figure is its best round (rounds interleave the "
                             "references and the environments, so load hits both alike)")
    parser.add_argument("--busy", type=int, default=0,
                        help="also measure with N background processes spinning")
    args = parser.parse_args()
    n, steps = args.envs, args.steps
    vsteps = max(steps // 20, 200)
    pk = {"belief_mode": "particle", "n_particles": 1000}
    po = {"belief_mode": "poisson"}  # the benchmark's Poisson belief (its ensemble form)
    pp = {"belief_mode": "poisson", "poisson_form": "paper"}  # the paper's eq 4-5
    cases = {
        "cart": lambda th: single_rate(CartPoleEnv(), steps),
        "cart_vec": lambda th: vector_rate(CartPoleVectorEnv(num_envs=n), n, vsteps * 4),
        "poisson": lambda th: single_rate(SubSearchEnv("benchmark", threads=th, **po), steps),
        "poisson_vec": lambda th: vector_rate(
            SubSearchVectorEnv(n, "benchmark", threads=th, **po), n, vsteps // 2
        ),
        "paper": lambda th: single_rate(SubSearchEnv("benchmark", threads=th, **pp), steps),
        "paper_vec": lambda th: vector_rate(
            SubSearchVectorEnv(n, "benchmark", threads=th, **pp), n, vsteps // 2
        ),
        "particle": lambda th: single_rate(
            SubSearchEnv("benchmark", threads=th, **pk), steps // 2
        ),
        "particle_vec": lambda th: vector_rate(
            SubSearchVectorEnv(n, "benchmark", threads=th, **pk), n, vsteps // 2
        ),
        "sync": lambda th: vector_rate(
            gym.vector.SyncVectorEnv(
                [lambda: SubSearchEnv("benchmark", threads=th, **po) for _ in range(n)]
            ),
            n, max(vsteps // 10, 50),
        ),
    }
    fig, loads = measure(cases, args.busy, args.repeats)
    best = fig["quiet"]

    print(f"best of {args.repeats} rounds; {header(args.busy, loads)}")
    print(f"CartPole-v1 unwrapped:            {best['cart']:12,.0f} steps/s")
    print(f"CartPoleVectorEnv({n}):            {best['cart_vec']:12,.0f} env-steps/s")
    # (the Poisson targets were set for the paper's form; the ensemble form also drifts
    # 128 particles per episode to build its rings)
    targets = {"poisson": (0.25, 0.3), "paper": (0.25, 0.3), "particle": (0.1, 0.05)}
    for mode, (ts, tv) in targets.items():
        single, vec = best[mode], best[mode + "_vec"]
        print(f"SubSearch {mode:8s} single:        {single:12,.0f} steps/s"
              f"   ratio {single / best['cart']:.3f} (target >= {ts})")
        print(f"SubSearch {mode:8s} vector({n}):    {vec:12,.0f} env-steps/s"
              f"   ratio {vec / best['cart_vec']:.3f} (target >= {tv})")
    print(f"SyncVectorEnv({n}) of SubSearchEnv: {best['sync']:12,.0f} env-steps/s")
    print(f"native vector / SyncVectorEnv:    {best['poisson_vec'] / best['sync']:12.1f}x"
          " (target >= 10)")
    print()
    labels = {
        "cart": "CartPole-v1", "cart_vec": f"CartPoleVectorEnv({n})",
        "poisson": "Poisson single", "poisson_vec": f"Poisson vector({n})",
        "paper": "Poisson paper single", "paper_vec": f"Poisson paper vector({n})",
        "particle": "particle single", "particle_vec": f"particle vector({n})",
        "sync": f"SyncVectorEnv({n})",
    }
    rows = [(labels[k], {c: fig[c][k] for c in fig}, "/s") for k in cases]
    print(table(rows, args.busy))

if __name__ == "__main__":
    main()
