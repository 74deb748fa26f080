"""The episodes of a training run and their play in one batch: the seeds of the training
streams and of the held-out validation episodes (disjoint from each other and from
``subsearch evaluate``'s, :mod:`train.ppo`), the env PPO trains on (as an SB3 ``VecEnv`` and
as one batch of seeded episodes) and the deterministic play of a network on the first
episode of each seed. ``a`` is always the run's :class:`train.ppo.Args`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from train.args import parse_override

RunArgs = Any
"""A run's :class:`train.ppo.Args`, by name only: :mod:`train.ppo` imports this module, so
this one does not import it."""

__all__ = ["TRAIN_SEED_BASE", "VALIDATION_SEED_BASE", "batch_env", "env_kwargs",
           "first_episodes", "make_train_env", "network_moves", "overrides_of",
           "train_seeds", "use_threads", "validate", "validation_seeds"]


def overrides_of(items: list[Any]) -> dict[str, Any]:
    """KEY=VALUE strings (or parsed pairs) to a dict, TOML values."""
    pairs = [parse_override(i) if isinstance(i, str) else tuple(i) for i in items]
    return dict(pairs)


# ---------------------------------------------------------------------------------------
# seeds (train.ppo's docstring: the training, validation and evaluation episodes are disjoint)
# ---------------------------------------------------------------------------------------
TRAIN_SEED_BASE = 2**32
VALIDATION_SEED_BASE = 2**33


def train_seeds(seed: int, start_step: int = 0) -> int:
    """First seed of the training env streams of a run seeded ``seed`` resumed at
    ``start_step`` (SB3 seeds slot i with this + i): in [2**32, 2**33), above every
    evaluation seed; a resumed run draws new streams (it does not replay its episodes)."""
    word = np.random.SeedSequence([int(seed), int(start_step), 0x7EA1]).generate_state(1)[0]
    return TRAIN_SEED_BASE + (int(word) & 0x7FFFFFFF)


def validation_seeds(seed: int, n: int) -> list[int]:
    """Seeds of the ``n`` held-out validation episodes: in [2**33, 2**34)."""
    words = np.random.SeedSequence([int(seed), 0x7A11D]).generate_state(n, dtype=np.uint32)
    return [VALIDATION_SEED_BASE + int(w) for w in words]


# ---------------------------------------------------------------------------------------
# environments
# ---------------------------------------------------------------------------------------
def env_kwargs(a: RunArgs) -> dict[str, Any]:
    return {"scenario": a.scenario, "reward_mode": a.reward_mode, **overrides_of(a.set)}


def make_train_env(a: RunArgs):
    """SB3 ``VecEnv``: :class:`~subsearch_env.sb3.SB3VecEnv` (K = 1) or the
    parameter-sharing adapter (K > 1, ``num_envs`` teams of K slots); and the same in a
    ``VecMonitor`` (episode returns and lengths in the logs)."""
    from stable_baselines3.common.vec_env import VecMonitor

    if a.sonars == 1:
        from subsearch_env.sb3 import SB3VecEnv

        venv = SB3VecEnv(num_envs=a.num_envs, **env_kwargs(a))
    else:
        from subsearch_env.sb3_multi import ParameterSharingVecEnv

        venv = ParameterSharingVecEnv(n_teams=a.num_envs, n_sonars=a.sonars, **env_kwargs(a))
    return venv, VecMonitor(venv)


def use_threads(threads: int) -> None:
    """Run torch and the env's numba kernels in this process on ``threads`` threads (numba:
    at most its own count); 0 leaves both libraries' defaults."""
    if threads:
        import numba
        import torch

        torch.set_num_threads(threads)
        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))


def batch_env(a: RunArgs, seeds: list[int]):
    """The env PPO trains on as one batch of ``len(seeds)`` environments (teams of K slots
    when K > 1), environment (team) b reset with ``seeds[b]``; later episodes continue its
    stream (same-step autoreset). Returns ``(env, obs, mask, step)``: ``step(actions)`` of
    one action per slot gives ``(obs, mask, reward, done, detected)`` per slot, ``detected``
    of the episode that the step ended or continued."""
    n, K = len(seeds), a.sonars
    if K == 1:
        from subsearch_env import SubSearchVectorEnv
        from subsearch_env.vector import AutoresetMode

        env = SubSearchVectorEnv(n, autoreset_mode=AutoresetMode.SAME_STEP, **env_kwargs(a))
        obs, info = env.reset(seed=list(seeds))
        every = np.ones((n, env.single_action_space.n), dtype=bool)

        def step(actions):
            obs, r, term, trunc, info = env.step(actions)
            done = term | trunc
            det = info["detected"]
            if done.any():
                det = np.where(done, info["final_info"]["detected"], det)
            return obs, info.get("action_mask", every), r, done, det

        return env, obs, info.get("action_mask", every), step

    from subsearch_env.sb3_multi import ParameterSharingVecEnv

    env = ParameterSharingVecEnv(n_teams=n, n_sonars=K, **env_kwargs(a))
    env._seeds = [s for s in seeds for _ in range(K)]  # team b: seeds[b] (see the adapter)
    obs = env.reset()

    def step(actions):
        obs, r, done, infos = env.step(actions)
        det = np.array([i.get("detected", False) for i in infos])
        return obs, env.action_masks(), r, done, det

    return env, obs, env.action_masks(), step


def first_episodes(act, a: RunArgs, seeds: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """Play the first episode of each seed, all in one batch (:func:`batch_env`):
    ``act(obs, mask)`` gives one action per slot. Returns (n,) bool success and (n,) return
    (each team's mean over its slots)."""
    n, K = len(seeds), a.sonars
    env, obs, mask, step = batch_env(a, seeds)
    live = np.ones(n, dtype=bool)
    success = np.zeros(n, dtype=bool)
    ret = np.zeros(n)
    while live.any():
        obs, mask, r, done, det = step(act(obs, mask))
        r, done, det = r.reshape(n, K).mean(1), done[::K], det[::K]
        ret[live] += r[live]
        ended = live & done
        success[ended] = det[ended]
        live &= ~done
    env.close()
    return success, ret


def network_moves(net, decoding: str = "independent", n_sonars: int = 1):
    """``act(obs, mask)`` for :func:`first_episodes`: the deterministic masked moves of
    ``net`` (a :class:`~agents.networks.SearchActorCritic`) on a batch of whole teams of
    ``n_sonars``, decoded by ``decoding`` (:mod:`agents.decoding`)."""
    import torch

    from agents.decoding import check_decoding, decode
    from agents.ppo import masked_scores, observation_tensors

    check_decoding(decoding)
    s = net.settings

    def act(obs, mask):
        scores = masked_scores(net, observation_tensors(obs, batch=True),
                               torch.as_tensor(np.asarray(mask, dtype=bool)))
        return decode(scores, obs["position"], s.nx, s.ny, n_sonars, decoding)

    return act


def validate(net, a: RunArgs, seeds: list[int]) -> dict[str, float]:
    """Deterministic play of ``net`` (a :class:`~agents.networks.SearchActorCritic`) on the
    first episode of each seed, all in one batch; success rate and mean return."""
    import torch

    with torch.no_grad():
        success, ret = first_episodes(network_moves(net, a.decoding, a.sonars), a, seeds)
    return {"success_rate": float(success.mean()), "mean_return": float(ret.mean())}
