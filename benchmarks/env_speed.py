"""Environment speed on ``benchmark`` against Gymnasium's CartPole, measured in the same run.

Prints steps per second (random actions, resets included) and the ratios the Gymnasium
environment issue asks for:

* Poisson belief: single env vs unwrapped CartPole-v1; native vector env (64 envs) vs
  CartPole's native vector env (64 envs).
* Particle belief (1,000 particles): the same two ratios.
* Native vector env vs Gymnasium's SyncVectorEnv over 64 single envs.

Usage: ``python benchmarks/env_speed.py [--steps N] [--envs 64]``. Not a test: nothing here
asserts on time.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np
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
    args = parser.parse_args()
    n, steps = args.envs, args.steps
    vsteps = max(steps // 20, 200)

    cart = single_rate(CartPoleEnv(), steps)
    cart_vec = vector_rate(CartPoleVectorEnv(num_envs=n), n, vsteps * 4)
    rows = []
    for mode, extra in (("poisson", {}), ("particle", {"n_particles": 1000})):
        kw = {"belief_mode": mode, **extra}
        n_single = steps if mode == "poisson" else steps // 2
        single = single_rate(SubSearchEnv("benchmark", **kw), n_single)
        vec = vector_rate(SubSearchVectorEnv(n, "benchmark", **kw), n, vsteps // 2)
        rows.append((mode, single, vec))
    sync = gym.vector.SyncVectorEnv([lambda: SubSearchEnv("benchmark") for _ in range(n)])
    sync_rate = vector_rate(sync, n, max(vsteps // 10, 50))

    print(f"CartPole-v1 unwrapped:            {cart:12,.0f} steps/s")
    print(f"CartPoleVectorEnv({n}):            {cart_vec:12,.0f} env-steps/s")
    targets = {"poisson": (0.25, 0.3), "particle": (0.1, 0.05)}
    for mode, single, vec in rows:
        ts, tv = targets[mode]
        print(f"SubSearch {mode:8s} single:        {single:12,.0f} steps/s"
              f"   ratio {single / cart:.3f} (target >= {ts})")
        print(f"SubSearch {mode:8s} vector({n}):    {vec:12,.0f} env-steps/s"
              f"   ratio {vec / cart_vec:.3f} (target >= {tv})")
    native = rows[0][2]
    print(f"SyncVectorEnv({n}) of SubSearchEnv: {sync_rate:12,.0f} env-steps/s")
    print(f"native vector / SyncVectorEnv:    {native / sync_rate:12.1f}x (target >= 10)")


if __name__ == "__main__":
    main()
