"""Env-steps/s sampled by RLlib (1 and 2 env runners) against SB3 on the native vector env.

Same network (:mod:`agents.networks`, default settings: SB3 through
:func:`agents.sb3_features.policy_kwargs`, RLlib through
:class:`agents.rllib_module.SearchPPOModule`), same env (``benchmark``, Poisson belief,
``reward_mode="expected"``), same number of env steps per measurement (``--steps``),
``--envs`` environments per sampler (SB3: one ``SB3VecEnv``; RLlib: one native vector env
per env runner), stochastic actions from the untrained policy. Two figures per backend:

* **sample**: env-steps/s while collecting a rollout of ``--steps`` steps (policy forward
  pass, env step, bookkeeping): SB3's ``collect_rollouts``; RLlib's ``sample()`` on every
  remote env runner at once (``--steps / runners`` each), timed from the driver;
* **iteration**: env-steps/s of one whole PPO iteration of ``--steps`` steps, sampling plus
  the update (``--epochs`` epochs of ``--minibatch`` minibatches): SB3's ``learn``, RLlib's
  ``Algorithm.train()``.

Ratios are against SB3 measured in the same run (best of ``--repeats`` rounds each).
Threads: every process runs the envs' kernels and torch on one thread (``NUMBA_NUM_THREADS=1``
here and in the runners; torch one thread in this process, Ray's ``OMP_NUM_THREADS=1`` in the
runners), so the comparison is one of processes, not of thread pools. The script prints the
machine's load average before and after: on a shared machine other jobs take cores.

Usage: ``python benchmarks/rllib_speed.py [--steps 8192] [--envs 16] [--repeats 3]``
(needs the ``[rllib]`` extra). Not a test: nothing here asserts on time.
"""

from __future__ import annotations

import os

os.environ.setdefault("NUMBA_NUM_THREADS", "1")  # before numba is imported

import argparse  # noqa: E402
import time  # noqa: E402


def _load() -> str:
    one, five, fifteen = os.getloadavg()
    return f"load average {one:.2f} / {five:.2f} / {fifteen:.2f} (1 / 5 / 15 min)"


def sb3_rates(steps: int, envs: int, minibatch: int, epochs: int, repeats: int):
    """(sample, iteration) env-steps/s of SB3 PPO on ``SB3VecEnv``, best of ``repeats``."""
    from stable_baselines3 import PPO

    from agents.sb3_features import policy_kwargs
    from subsearch_env.sb3 import SB3VecEnv

    venv = SB3VecEnv(num_envs=envs, reward_mode="expected")
    model = PPO("MultiInputPolicy", venv, policy_kwargs=policy_kwargs(venv),
                n_steps=steps // envs, batch_size=minibatch, n_epochs=epochs, seed=0,
                device="cpu", verbose=0)
    n = model.n_steps * envs
    model.learn(n)  # warm-up: compile, first resets
    sample, iteration = [], []
    for _ in range(repeats):
        _, callback = model._setup_learn(n, reset_num_timesteps=False)
        callback.on_training_start(locals(), globals())
        t = time.perf_counter()
        model.collect_rollouts(model.env, callback, model.rollout_buffer, model.n_steps)
        sample.append(n / (time.perf_counter() - t))
        t = time.perf_counter()
        model.learn(n, reset_num_timesteps=False)
        iteration.append(n / (time.perf_counter() - t))
    venv.close()
    return max(sample), max(iteration)


def rllib_rates(runners: int, steps: int, envs: int, minibatch: int, epochs: int,
                repeats: int):
    """(sample, iteration) env-steps/s of RLlib PPO with ``runners`` env runners."""
    from train.rllib_ppo import Args, build_config, register_envs

    register_envs()
    args = Args(env_runners=runners, envs_per_runner=envs, train_batch_size=steps,
                minibatch_size=minibatch, epochs=epochs, verbose=False)
    algo = build_config(args).build_algo()
    per_runner = steps // runners
    group = algo.env_runner_group

    def sample_all() -> int:
        batches = group.foreach_env_runner(
            lambda r: sum(len(e) for e in r.sample(num_timesteps=per_runner)),
            local_env_runner=False,
        )
        return int(sum(batches))

    try:
        sample_all()  # warm-up: compile, first resets
        algo.train()
        sample, iteration = [], []
        for _ in range(repeats):
            t = time.perf_counter()
            n = sample_all()
            sample.append(n / (time.perf_counter() - t))
            t = time.perf_counter()
            result = algo.train()
            dt = time.perf_counter() - t
            iteration.append(float(result["env_runners"]["num_env_steps_sampled"]) / dt)
        return max(sample), max(iteration)
    finally:
        algo.stop()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=8192, help="env steps per measurement")
    parser.add_argument("--envs", type=int, default=16, help="envs per sampler (per runner)")
    parser.add_argument("--minibatch", type=int, default=256)
    parser.add_argument("--epochs", type=int, default=4)
    parser.add_argument("--repeats", type=int, default=3)
    a = parser.parse_args()

    import ray
    import torch

    torch.set_num_threads(1)
    print(f"{os.cpu_count()} cores; {_load()}")
    print(f"benchmark, Poisson belief, {a.steps} env steps per measurement, {a.envs} envs "
          f"per sampler, PPO update {a.epochs} epochs x minibatch {a.minibatch}; "
          f"ray {ray.__version__}, torch {torch.__version__}")
    rows = [("SB3, native vector env", *sb3_rates(a.steps, a.envs, a.minibatch, a.epochs,
                                                  a.repeats))]
    for runners in (1, 2):
        ray.init(num_cpus=runners + 1, include_dashboard=False, log_to_driver=False,
                 runtime_env={"env_vars": {"NUMBA_NUM_THREADS": "1"}})
        try:
            rows.append((f"RLlib, {runners} env runner{'s' if runners > 1 else ''}",
                         *rllib_rates(runners, a.steps, a.envs, a.minibatch, a.epochs,
                                      a.repeats)))
        finally:
            ray.shutdown()
    ref_s, ref_i = rows[0][1], rows[0][2]
    print(f"after: {_load()}")
    print()
    print("| sampler | sample env-steps/s | vs SB3 | PPO iteration env-steps/s | vs SB3 |")
    print("|---|---|---|---|---|")
    for name, s, i in rows:
        print(f"| {name} | {s:,.0f} | {s / ref_s:.2f}x | {i:,.0f} | {i / ref_i:.2f}x |")


if __name__ == "__main__":
    main()
