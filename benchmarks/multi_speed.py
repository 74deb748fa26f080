"""Multi-sonar PettingZoo env speed on ``benchmark`` against CartPole, measured in the same run.

Prints, for random actions with resets included:

* CartPole-v1 (unwrapped) steps/s: the reference;
* the parallel env (``subsearch_env.parallel_env``) with 4 sonars (1 and 2 targets): team
  steps/s, agent-steps/s and the ratio of team steps/s to CartPole's; the issue's target is
  15,000 team steps/s (60,000 agent-steps/s);
* the shares of that time spent in the search core (``core.step``, ``core.reset``: timed
  around each call in the same run) and the rest per step: what the PettingZoo face adds;
* the AEC env (``subsearch_env.env``): agent-steps/s;
* with ``--sb3``, the parameter-sharing SB3 ``VecEnv`` (16 teams of 4): agent-steps/s;
* with ``--policy``, the shipped 4-sonar PPO policy playing the parallel env: team steps/s
  through ``PPOPolicy`` (its forward passes on one torch thread) and, for comparison, the
  same calls with that guard lifted, on torch's own thread pool (the caller's thread count:
  the default under the "default" conditions, 1 under "1 thread");
* with ``--planner``, the team ``planner`` (``agents/planner.py``: a beam search per sonar
  at each episode's start, its step compiled) playing the parallel env: team steps/s, the
  rate at which it plays a clone's training data.

At the end, the rates side by side under each condition of ``_load.py``: quiet machine
with the default threads and with one thread (``threads=1``), and with ``--busy N`` N
spinning background processes (default threads, one thread), interleaved in each round.

Usage: ``python benchmarks/multi_speed.py [--steps N] [--sonars 4] [--repeats 3] [--sb3]
[--policy] [--planner] [--busy N]``. Each figure is the best of ``--repeats`` runs. Not a
test: nothing here asserts on time.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _load import header, measure, table
from gymnasium.envs.classic_control.cartpole import CartPoleEnv

from subsearch_env import env, parallel_env

TARGET_STEPS = 15_000


def best(fn, repeats: int) -> float:
    return max(fn() for _ in range(repeats))


def cartpole_rate(steps: int, seed: int = 0) -> float:
    e = CartPoleEnv()
    actions = np.random.default_rng(seed).integers(2, size=steps).tolist()
    e.reset(seed=seed)
    start = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = e.step(a)
        if term or trunc:
            e.reset()
    return steps / (time.perf_counter() - start)


def parallel_rate(steps: int, n_sonars: int, n_targets: int, seed: int = 0, threads=None):
    """Team steps per second of the parallel env (resets included), and the shares of that
    time spent inside ``core.step`` and ``core.reset`` (timed around each call)."""
    e = parallel_env(n_sonars=n_sonars, n_targets=n_targets, threads=threads)
    rng = np.random.default_rng(seed)
    agents = e.possible_agents
    rows = rng.integers(9, size=(steps, n_sonars)).tolist()
    actions = [dict(zip(agents, row, strict=True)) for row in rows]
    e.reset(seed=seed)
    for a in actions[: steps // 10]:  # warm-up
        e.step(a)
        if not e.agents:
            e.reset()
    spent = {"step": 0.0, "reset": 0.0}

    def timed(name, fn):
        def call(*args):
            t = time.perf_counter()
            out = fn(*args)
            spent[name] += time.perf_counter() - t
            return out

        return call

    e.core.step = timed("step", e.core.step)
    e.core.reset = timed("reset", e.core.reset)
    start = time.perf_counter()
    for a in actions:
        e.step(a)
        if not e.agents:
            e.reset()
    total = time.perf_counter() - start
    return steps / total, spent["step"] / total, spent["reset"] / total


def aec_rate(steps: int, n_sonars: int, seed: int = 0, threads=None) -> float:
    """Agent-steps per second of the AEC env."""
    e = env(n_sonars=n_sonars, threads=threads)
    actions = np.random.default_rng(seed).integers(9, size=steps).tolist()
    e.reset(seed=seed)
    start = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = e.last()
        e.step(None if term or trunc else a)
        if not e.agents:
            e.reset()
    return steps / (time.perf_counter() - start)


def sb3_rate(steps: int, n_teams: int, n_sonars: int, seed: int = 0, threads=None) -> float:
    """Agent-steps per second of the parameter-sharing SB3 VecEnv."""
    from subsearch_env.sb3_multi import ParameterSharingVecEnv

    venv = ParameterSharingVecEnv(n_teams=n_teams, n_sonars=n_sonars, threads=threads)
    venv.seed(seed)
    venv.reset()
    actions = np.random.default_rng(seed).integers(9, size=(steps, venv.num_envs))
    start = time.perf_counter()
    for a in actions:
        venv.step(a)
    return steps * venv.num_envs / (time.perf_counter() - start)


def play_rate(e, policy, steps: int, seed: int = 0) -> float:
    """Team steps per second of ``policy`` playing the parallel env ``e`` (resets included)."""
    obs, _ = e.reset(seed=seed)
    start = time.perf_counter()
    for _ in range(steps):
        obs, *_ = e.step(policy.act(obs, None))
        if not e.agents:
            obs, _ = e.reset()
    return steps / (time.perf_counter() - start)


def policy_rate(steps: int, threads=None, pool: bool = False, seed: int = 0) -> float:
    """Team steps per second of the shipped 4-sonar PPO policy on the parallel env (its
    observation options, resets included): through ``PPOPolicy.act`` or, with ``pool``,
    the same calls without its one-thread guard (torch's own thread pool). ``threads=1``
    also sets torch's thread count of this process to 1 for the run."""
    import contextlib

    import torch

    import agents.ppo
    from agents import make_policy

    e = parallel_env(n_sonars=4, threads=threads, **agents.ppo.observation_options(None, 4))
    policy = make_policy("ppo", env=e)
    before, guard = torch.get_num_threads(), agents.ppo.one_thread
    if threads == 1:
        torch.set_num_threads(1)
    if pool:  # the same code path without the one-thread guard
        agents.ppo.one_thread = contextlib.nullcontext
    try:
        return play_rate(e, policy, steps, seed)
    finally:
        torch.set_num_threads(before)
        agents.ppo.one_thread = guard


def planner_rate(steps: int, threads=None, seed: int = 0) -> float:
    """Team steps per second of the team planner on the 4-sonar parallel env (resets, and so
    its plans, included)."""
    from agents import make_policy

    e = parallel_env(n_sonars=4, threads=threads)
    return play_rate(e, make_policy("planner", env=e), steps, seed)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000, help="team steps per run")
    parser.add_argument("--sonars", type=int, default=4, help="K")
    parser.add_argument("--repeats", type=int, default=3, help="runs per figure (best kept)")
    parser.add_argument("--sb3", action="store_true", help="also time the SB3 adapter")
    parser.add_argument("--policy", action="store_true",
                        help="also time the shipped 4-sonar PPO policy playing the env")
    parser.add_argument("--planner", action="store_true",
                        help="also time the team planner playing the env")
    parser.add_argument("--busy", type=int, default=0,
                        help="also measure with N background processes spinning")
    args = parser.parse_args()
    n, K, r = args.steps, args.sonars, args.repeats

    cart = best(lambda: cartpole_rate(5 * n), r)
    print(f"CartPole-v1 unwrapped:               {cart:12,.0f} steps/s")
    for T in (1, 2):
        runs = [parallel_rate(n, K, T) for _ in range(r)]
        par, in_step, in_reset = max(runs)
        verdict = "meets" if par >= TARGET_STEPS else "BELOW"
        print(
            f"parallel_env K={K} T={T}:              {par:12,.0f} team steps/s"
            f" = {par * K:10,.0f} agent-steps/s   ratio to CartPole {par / cart:.3f}"
            f"   ({verdict} the {TARGET_STEPS:,} target)"
        )
        face = 1e6 * (1 - in_step - in_reset) / par
        print(
            f"  time in core.step {100 * in_step:4.1f}%, core.reset {100 * in_reset:4.1f}%,"
            f" PettingZoo face {face:5.1f} us/step"
        )
    aec = best(lambda: aec_rate(n * K, K), r)
    print(f"AEC env K={K}:                        {aec:12,.0f} agent-steps/s"
          f"   ratio to CartPole {aec / cart:.3f}")
    if args.sb3:
        teams = 16
        sb3 = best(lambda: sb3_rate(max(n // teams, 100), teams, K), r)
        print(f"ParameterSharingVecEnv {teams}x{K}:        {sb3:12,.0f} agent-steps/s"
              f"   ratio to CartPole {sb3 / cart:.3f}")

    cases = {
        "CartPole-v1 steps/s": lambda th: cartpole_rate(5 * n),
        f"parallel_env K={K} T=1 team steps/s": lambda th: parallel_rate(n, K, 1, threads=th)[0],
        f"parallel_env K={K} T=2 team steps/s": lambda th: parallel_rate(n, K, 2, threads=th)[0],
        f"AEC env K={K} agent-steps/s": lambda th: aec_rate(n * K, K, threads=th),
    }
    if args.sb3:
        cases[f"ParameterSharingVecEnv 16x{K} agent-steps/s"] = (
            lambda th: sb3_rate(max(n // 16, 100), 16, K, threads=th)
        )
    if args.policy:
        m = max(n // 20, 100)
        cases["shipped K=4 PPO policy, team steps/s"] = lambda th: policy_rate(m, th)
        cases["  its network on torch's pool"] = lambda th: policy_rate(m, th, pool=True)
    if args.planner:
        cases["team planner, team steps/s"] = lambda th: planner_rate(max(n // 20, 100), th)
    fig, loads = measure(cases, args.busy, r)
    print(f"\nunder each condition, best of {r} interleaved rounds; {header(args.busy, loads)}")
    print(table([(k, {c: fig[c][k] for c in fig}, "/s") for k in cases], args.busy))


if __name__ == "__main__":
    main()
