"""``subsearch train``: PPO (Stable-Baselines3) on the native batched search environment.

Read it top to bottom, like CleanRL's ``ppo.py``: the :class:`Args` (one docstring per field,
each a command-line flag), the seeds, the environments, the network, the callbacks
(progress, checkpoints, validation), then :func:`train`, which wires them together.

What a run writes in ``--out DIR``:

| file                        | what                                                        |
|-----------------------------|-------------------------------------------------------------|
| ``checkpoint.zip``          | the latest SB3 model (every ``--checkpoint-every`` steps, at |
|                             | the end and on Ctrl-C), written atomically; ``--resume``     |
|                             | continues from it with its step count                       |
| ``best.zip``                | the model of the best validation so far                     |
| ``policy.pt``/``policy.json`` | the safe export of ``best.zip`` (or of the last model      |
|                             | without validation) and its model card (:mod:`agents.ppo`)   |
| ``final.pt``/``final.json`` | the safe export of the last model                           |
| ``tb/``                     | TensorBoard scalars (``tensorboard --logdir DIR/tb``)       |
| ``args.json``               | the arguments of the run                                    |

Seeds, and why training never sees an evaluation episode. An episode is fixed by the seed
its env stream was seeded with and its index in the stream (:mod:`subsearch_env.episodes`).
``subsearch evaluate --seed s`` plays the first episode of seeds drawn in [0, 2**32)
(:func:`train.evaluate.episode_seeds`). Training streams are seeded in [2**32, 2**33)
(:func:`train_seeds`) and the held-out validation episodes of the evaluation callback are the
first episodes of seeds in [2**33, 2**34) (:func:`validation_seeds`): the three sets are
disjoint by construction.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shlex
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from train.args import (
    Subcommand,
    add_dataclass_arguments,
    dataclass_from_namespace,
    dedent,
    parse_override,
    positive_float,
    positive_int,
)

__all__ = ["TRAIN", "Args", "TrainResult", "train", "train_seeds", "validation_seeds"]


# ---------------------------------------------------------------------------------------
# arguments
# ---------------------------------------------------------------------------------------
@dataclass
class Args:
    """Settings of one training run (each field is the flag ``--field-name``)."""

    out: str = "runs/ppo"
    """Output directory (checkpoints, exported policy, TensorBoard logs)."""
    scenario: str = "benchmark"
    """Scenario preset name or TOML file."""
    set: list[str] = field(default_factory=list)
    """Scenario override KEY=VALUE (TOML value), as in 'subsearch simulate --set'."""
    sonars: int = 1
    """K; K > 1 trains one policy shared by the K sonars (parameter-sharing adapter)."""
    reward_mode: str = "expected"
    """Env reward mode: 'expected' (the belief's detection probability, low variance) or
    'event' (the true detection)."""
    seed: int = 0
    """Seed of torch, numpy and the training env streams."""
    total_timesteps: int = 500_000
    """Agent steps to train for (K sonars: K agent steps per team step), counting resumed
    steps."""
    algo: str = "maskable"
    """'maskable' (sb3-contrib MaskablePPO with the on-grid move masks: learns faster here,
    docs/training.md) or 'ppo' (SB3 PPO)."""
    num_envs: int = 64
    """Parallel environments (teams when K > 1), stepped as one batch."""
    n_steps: int = 64
    """Rollout length per environment; a rollout is num_envs * K * n_steps agent steps."""
    batch_size: int = 1024
    """Minibatch size of the PPO update."""
    n_epochs: int = 4
    """Passes over each rollout."""
    learning_rate: float = 1e-3
    """Adam learning rate (linearly annealed to 0 with --anneal-lr)."""
    anneal_lr: bool = False
    """Anneal the learning rate linearly to 0 over total_timesteps."""
    gamma: float = 0.995
    """Discount factor (close to 1: an episode is 48 steps)."""
    gae_lambda: float = 0.95
    """GAE lambda."""
    clip_range: float = 0.2
    """PPO clip range."""
    ent_coef: float = 0.003
    """Entropy bonus coefficient."""
    vf_coef: float = 0.5
    """Value loss coefficient."""
    max_grad_norm: float = 0.5
    """Gradient clipping norm."""
    net: list[str] = field(default_factory=list)
    """Network setting KEY=VALUE of agents.networks.NetworkSettings (e.g. crop=15,
    encoder=mlp, coarse=8, features_dim=256, pi_hidden=[128])."""
    ortho_init: bool = True
    """Initialise a new network as SB3 does (orthogonal weights: gain sqrt(2) in the body,
    0.01 on the policy head, 1 on the value head); --no-ortho-init: PyTorch's default
    initialisation of each layer, from which a fit to a teacher (--bc-steps) gets closer to
    it (session 16: 73.0% against 72.4% agreement with the team planner on the same
    samples; docs/training.md)."""
    checkpoint_every: int = 100_000
    """Write checkpoint.zip every this many agent steps."""
    eval_every: int = 50_000
    """Validate on held-out episodes every this many agent steps (0: never)."""
    eval_episodes: int = 200
    """Held-out validation episodes (deterministic policy)."""
    resume: bool = False
    """Continue from OUT/checkpoint.zip with its step count (same arguments otherwise)."""
    init_policy: str = ""
    """Start from the safe weights (.pt + .json card) of a trained policy: every parameter of
    the same shape is copied; a K-sonar policy started from a single-sonar one gets zero
    weights on the other sonars' offsets, so it starts as K copies of that policy
    (train.ppo.init_from). Empty: a fresh network."""
    bc_steps: int = 0
    """Behaviour cloning warm start: before PPO, play this many agent steps of the teacher
    (--bc-policy) on training episodes and fit the policy to its actions (cross-entropy) and
    the value to the discounted returns it got (MSE); 0: none. K > 1: the team teacher's
    joint actions, every sonar a sample. PPO is the last stage either way
    (train.ppo.behaviour_clone)."""
    bc_policy: str = "greedy"
    """Teacher of the behaviour cloning stage, one of train.ppo.BC_TEACHERS: greedy,
    greedy-discounted, planner (beam search on the belief's own particle cloud: it reads
    the env's model, never the target; agents.planner), or an IAMSAR pattern. Never the
    oracle."""
    bc_planner_rounds: int = 0
    """With --bc-policy planner and K > 1: rounds of coordinate descent on the team's plan
    after the sequential one (each sonar replanned on what the others leave; agents.planner,
    its ``rounds``); 0: the sequential plan, the planner's default."""
    bc_planner_replan: int = 0
    """With --bc-policy planner: R >= 1 makes the planner plan again from the belief every R
    steps (agents.planner, its ``replan_every``), so that each sample's move is the plan
    made from that state or at most R - 1 steps before; 0: one plan an episode, the
    planner's default. Costs about H / (2 R) times the planner's play."""
    bc_soft_labels: float = 0.0
    """Temperature T > 0 of soft labels (needs --bc-policy planner --bc-planner-replan 1):
    the clone fits, for each sample, the softmax over the moves of v / T, v the planner's
    value of each first move in the plan made from that state (the probability that the
    best path its beam kept starting with that move finds the target; moves the beam
    dropped get 0), instead of the one move it played. Moves of equal value then share the
    label, which the beam's order of moves otherwise decides. 0: the move (hard labels)."""
    bc_epochs: int = 8
    """Passes over the greedy data in the behaviour cloning stage."""
    bc_learning_rate: float = 1e-3
    """Adam learning rate of the behaviour cloning stage."""
    bc_schedule: str = "constant"
    """Learning rate over each fit of the behaviour cloning stage (the first fit, and each
    DAgger round's): 'constant', or 'cosine' (from --bc-learning-rate down to 0 over the
    fit's minibatches, so the last passes settle instead of jittering)."""
    bc_augment: str = "none"
    """Symmetries of the clone's fit, one of train.ppo.BC_AUGMENTS: 'none', or 'dihedral'
    (each minibatch flipped, transposed or rotated by one of the square grid's eight
    symmetries, drawn at random: maps, positions, last moves, the teacher's moves and their
    masks; agents.symmetry). Needs a square grid and move actions."""
    bc_threads: int = 0
    """Threads of torch while fitting the clone (the teacher does not play then); 0: the
    same as --threads. 2 on a 2-core machine fits about twice as fast."""
    bc_workers: int = 1
    """Processes that play the teacher for --bc-steps, each a contiguous share of the
    num_envs streams (every stream is the same whatever is played beside it, so the data
    are the same for any count; train.ppo.teacher_rollouts). 2 on a 2-core machine halves
    the planner's play."""
    bc_data: str = ""
    """A .npz file of the teacher's data: read when it exists (it must be for the same
    teacher settings), else written after the teacher plays (a slow teacher, e.g. the
    planner, then plays once for several trainings). Empty: play every time."""
    dagger_rounds: int = 0
    """DAgger after behaviour cloning (needs --bc-steps): rounds of data aggregation. In
    each, the clone plays --dagger-episodes new training episodes up to a switch step drawn
    uniformly over the episode (or its end: --dagger-switch-from), the teacher takes over
    from the state the clone left (the planner replans from it) and plays to the end; its
    steps join the data and the clone is fitted again for --dagger-epochs
    (train.ppo.dagger_rollouts). 0: none."""
    dagger_episodes: int = 256
    """Episodes (teams when K > 1) of each DAgger round, played a.num_envs at a time."""
    dagger_epochs: int = 10
    """Passes over the whole data after each DAgger round."""
    dagger_switch_from: float = 0.0
    """Earliest DAgger switch step, as a fraction of the horizon: the switch is drawn
    uniformly from [dagger_switch_from * horizon, horizon). 0: over the whole episode; 0.5:
    the second half only, where the clone's moves generalise worst and the teacher's
    samples are rarest (the episodes that reach it have not found the target yet)."""
    dagger_learning_rate: float = 0.0
    """Adam learning rate of each DAgger round's fit (where --bc-schedule starts); 0: the
    same as --bc-learning-rate. A lower one refits the clone without first undoing part
    of the fit before it."""
    threads: int = 1
    """Threads of torch and of the env's numba kernels (0: their defaults). 1 is fastest
    here: a batch of 64 envs is too small for threads to pay off, and two thread pools
    spinning on a shared 2-core machine slow each other down by 10x."""
    progress: bool = True
    """Show a progress bar with the env-steps/s (stderr)."""
    tensorboard: bool = True
    """Write TensorBoard logs to OUT/tb."""


BC_SCHEDULES = ("constant", "cosine")
"""Learning-rate schedules of ``--bc-schedule``."""
BC_AUGMENTS = ("none", "dihedral")
"""Symmetries of ``--bc-augment`` (:mod:`agents.symmetry`)."""
BC_TEACHERS = ("greedy", "greedy-discounted", "planner", "sweep", "expanding-square", "sector")
"""Teachers of ``--bc-policy``: never the oracle, which knows the target's path."""


def overrides_of(items: list[Any]) -> dict[str, Any]:
    """KEY=VALUE strings (or parsed pairs) to a dict, TOML values."""
    pairs = [parse_override(i) if isinstance(i, str) else tuple(i) for i in items]
    return dict(pairs)


PLANNER_SETTINGS = {"bc_planner_rounds": "rounds", "bc_planner_replan": "replan_every"}
"""The planner's own settings among the :class:`Args` fields (0: the planner's default) and
the ``PlannerPolicy`` argument each one sets."""


def check_args(a: Args) -> None:
    """ValueError naming a bad field."""
    for name in ("sonars", "total_timesteps", "num_envs", "n_steps", "batch_size", "n_epochs",
                 "checkpoint_every", "eval_episodes"):
        if getattr(a, name) < 1:
            raise ValueError(f"{name}={getattr(a, name)!r}: expected an integer >= 1")
    if a.algo not in ("ppo", "maskable"):
        raise ValueError(f"algo={a.algo!r} is not one of ['ppo', 'maskable']")
    if a.eval_every < 0 or a.threads < 0:
        raise ValueError("eval_every and threads must be >= 0")
    if a.bc_steps < 0 or a.bc_epochs < 1:
        raise ValueError("bc_steps must be >= 0 and bc_epochs >= 1")
    if not (math.isfinite(a.bc_learning_rate) and a.bc_learning_rate > 0):
        raise ValueError(f"bc_learning_rate={a.bc_learning_rate!r}: expected a finite number "
                         "> 0")
    if not (math.isfinite(a.dagger_learning_rate) and a.dagger_learning_rate >= 0):
        raise ValueError(f"dagger_learning_rate={a.dagger_learning_rate!r}: expected a finite "
                         "number >= 0 (0: as bc_learning_rate)")
    if a.bc_schedule not in BC_SCHEDULES:
        raise ValueError(f"bc_schedule={a.bc_schedule!r} is not one of {list(BC_SCHEDULES)}")
    if a.bc_augment not in BC_AUGMENTS:
        raise ValueError(f"bc_augment={a.bc_augment!r} is not one of {list(BC_AUGMENTS)}")
    symmetric = overrides_of(a.net).get("symmetries", "none") != "none"
    if symmetric and a.bc_steps and a.bc_augment != "dihedral":
        # the clone's fit trains the one frame the 8 are averaged over
        raise ValueError("net symmetries='dihedral' is fitted one frame at a time, each "
                         f"minibatch under a symmetry: bc_augment={a.bc_augment!r} must be "
                         "'dihedral'")
    if a.bc_threads < 0:
        raise ValueError(f"bc_threads={a.bc_threads!r}: expected an integer >= 0 (0: as "
                         "threads)")
    if not 1 <= a.bc_workers <= a.num_envs:
        raise ValueError(f"bc_workers={a.bc_workers!r}: expected an integer in [1, num_envs="
                         f"{a.num_envs}] (each worker plays at least one stream)")
    if not (isinstance(a.dagger_switch_from, (int, float)) and 0 <= a.dagger_switch_from < 1):
        raise ValueError(f"dagger_switch_from={a.dagger_switch_from!r} is outside the allowed "
                         "range [0, 1) (a fraction of the horizon)")
    for name in ("dagger_rounds", "dagger_episodes", "dagger_epochs"):
        if getattr(a, name) < (0 if name == "dagger_rounds" else 1):
            raise ValueError(f"{name}={getattr(a, name)!r}: expected an integer >= "
                             f"{0 if name == 'dagger_rounds' else 1}")
    if a.dagger_rounds and not a.bc_steps:
        raise ValueError(f"dagger_rounds={a.dagger_rounds!r} needs bc_steps >= 1 (DAgger "
                         "starts from the behaviour-cloned policy)")
    if a.bc_policy not in BC_TEACHERS:
        raise ValueError(f"bc_policy={a.bc_policy!r} is not one of {list(BC_TEACHERS)} (the "
                         "policies that see no hidden information)")
    if not 0.0 < a.gamma <= 1.0:
        raise ValueError(f"gamma={a.gamma!r}: expected a number in (0, 1]")
    for name in PLANNER_SETTINGS:
        v = getattr(a, name)
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise ValueError(f"{name}={v!r} is outside the allowed range [0, inf)")
        if v and a.bc_policy != "planner":
            raise ValueError(f"{name}={v!r} needs bc_policy='planner', not {a.bc_policy!r}")
    t = a.bc_soft_labels
    if isinstance(t, bool) or not isinstance(t, (int, float)) or not (math.isfinite(t)
                                                                       and t >= 0):
        raise ValueError(f"bc_soft_labels={t!r} is outside the allowed range [0, inf) (0: "
                         "hard labels)")
    if t and (a.bc_policy != "planner" or a.bc_planner_replan != 1):
        raise ValueError(f"bc_soft_labels={t!r} clones the values of the plan made at each "
                         "state: it needs bc_policy='planner' and bc_planner_replan=1, not "
                         f"{a.bc_policy!r} and {a.bc_planner_replan!r}")


# ---------------------------------------------------------------------------------------
# seeds (module docstring: the training, validation and evaluation episodes are disjoint)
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
def env_kwargs(a: Args) -> dict[str, Any]:
    return {"scenario": a.scenario, "reward_mode": a.reward_mode, **overrides_of(a.set)}


def make_train_env(a: Args):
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


def batch_env(a: Args, seeds: list[int]):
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


def first_episodes(act, a: Args, seeds: list[int]) -> tuple[np.ndarray, np.ndarray]:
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


def validate(net, a: Args, seeds: list[int]) -> dict[str, float]:
    """Deterministic play of ``net`` (a :class:`~agents.networks.SearchActorCritic`) on the
    first episode of each seed, all in one batch; success rate and mean return."""
    import torch

    from agents.ppo import observation_tensors

    def act(obs, mask):
        return net.act(observation_tensors(obs, batch=True),
                       torch.as_tensor(np.asarray(mask, dtype=bool))).numpy()

    with torch.no_grad():
        success, ret = first_episodes(act, a, seeds)
    return {"success_rate": float(success.mean()), "mean_return": float(ret.mean())}


# ---------------------------------------------------------------------------------------
# behaviour cloning warm start (--bc-steps)
# ---------------------------------------------------------------------------------------
BC_SEED_TAG = 0xBC


def bc_seed(seed: int) -> int:
    """The seed of the first behaviour-cloning stream (training range, a stream of its own)."""
    return TRAIN_SEED_BASE + int(np.random.SeedSequence([int(seed), BC_SEED_TAG])
                                 .generate_state(1)[0] & 0x7FFFFFFF)


def discounted_returns(R: np.ndarray, D: np.ndarray, gamma: float) -> np.ndarray:
    """(T, slots) discounted returns-to-go of rewards ``R`` with episode ends ``D`` (a
    return stops at its episode's end; one cut by the end of the data is bootstrapped
    with 0)."""
    G = np.zeros(R.shape)
    acc = np.zeros(R.shape[1:])
    for t in range(len(R) - 1, -1, -1):
        acc = R[t] + gamma * acc * ~D[t]
        G[t] = acc
    return G


def teacher_actions(policy, obs: dict[str, np.ndarray], b: int, K: int) -> list[int]:
    """The K actions of ``policy`` for environment (team) ``b`` of a batch's ``obs``, one
    per slot: K = 1 its Gymnasium observation, K > 1 the team's (the joint plan)."""
    if K == 1:
        return [policy.act({k: v[b] for k, v in obs.items()}, None)]
    names = [f"sonar_{k}" for k in range(K)]
    acts = policy.act({n: {k: v[b * K + j] for k, v in obs.items()}
                       for j, n in enumerate(names)}, None)
    return [acts[n] for n in names]


class TeacherData(NamedTuple):
    """The teacher's samples, one row per agent step."""

    obs: dict[str, np.ndarray]
    """Every agent's observation."""
    actions: np.ndarray
    """(n,) the teacher's actions (K > 1: the team's joint plan)."""
    masks: np.ndarray
    """(n, n_actions) the action masks."""
    returns: np.ndarray
    """(n,) float32 discounted returns of the teacher's play."""
    move_values: np.ndarray | None = None
    """(n, n_actions) float32 the planner's value of each first move
    (``PlannerPolicy.move_values``), recorded for ``--bc-soft-labels``; None otherwise."""


def teacher_rollouts(a: Args, n_steps: int) -> TeacherData:
    """Play the teacher ``a.bc_policy`` (default greedy, :mod:`agents.greedy`) for about
    ``n_steps`` agent steps on ``a.num_envs`` training streams (teams when K > 1; seeds in
    the training range, a stream of their own), in the env PPO trains on: the observations
    of every agent, the teacher's actions (K > 1: the team's joint plan, e.g. greedy's
    assignment), the action masks and the discounted returns (``a.gamma``; an episode cut by
    the end of the data is bootstrapped with 0), and with ``a.bc_soft_labels`` the
    planner's values of every move. With ``a.bc_workers`` > 1 the streams are
    played in that many processes, a contiguous share each, and joined in stream order:
    the same data as one process. A worker hands its share over in ``.npy`` files that this
    process maps, not through the pipe (a pickled share would be held twice on each side:
    GBs for the team planner's data)."""
    T = max(1, math.ceil(n_steps / (a.num_envs * a.sonars)))
    shares = [s.tolist() for s in np.array_split(np.arange(a.num_envs), a.bc_workers)]
    if len(shares) == 1:
        Obs, play = _teacher_play(a, T, shares[0])
    else:
        import multiprocessing
        import tempfile
        from concurrent.futures import ProcessPoolExecutor

        n = len(shares)
        with tempfile.TemporaryDirectory(prefix="subsearch-teacher-") as tmp:
            # spawn: a fresh interpreter, no copy of this process's torch and numba pools
            with ProcessPoolExecutor(n, mp_context=multiprocessing.get_context("spawn")) as pool:
                dirs = [os.path.join(tmp, str(i)) for i in range(n)]
                dirs = list(pool.map(_teacher_play, [a] * n, [T] * n, shares, dirs))
            Obs, play = _join_shares(dirs)
    G = discounted_returns(play["rewards"], play["ends"], a.gamma)
    n = play["actions"].size  # T x slots
    flat = {k: v.reshape(n, *v.shape[2:]) for k, v in Obs.items()}
    values = play.get("move_values")
    return TeacherData(flat, play["actions"].reshape(n), play["masks"].reshape(n, -1),
                       G.reshape(n).astype(np.float32),
                       None if values is None else values.reshape(n, -1))


def _grown(v: np.ndarray, extra: np.ndarray) -> np.ndarray:
    """``v`` with the rows of ``extra`` appended. In place where ``v`` is all of an array
    that owns its buffer, or a contiguous view of all of one (``np.load``'s arrays are):
    that buffer is resized (``ndarray.resize``; for GBs the C library remaps the pages
    instead of copying them), so the teacher's data is not held twice while a DAgger round
    joins it. ``v`` and any other view of that buffer are invalid afterwards: use only the
    array returned. Otherwise a new array (``np.concatenate``)."""
    root = v
    while isinstance(root.base, np.ndarray):
        root = root.base
    if (root.base is None and root.flags.owndata and root.flags.c_contiguous
            and v.flags.c_contiguous and root.size == v.size and root.dtype == v.dtype
            and v.dtype == extra.dtype and root.ctypes.data == v.ctypes.data):
        n, row = len(v), v.shape[1:]
        root.resize(((n + len(extra)) * math.prod(row),), refcheck=False)
        out = root.reshape(n + len(extra), *row)
        out[n:] = extra
        return out
    return np.concatenate([v, extra])


def _save_share(out: str, Obs: dict[str, np.ndarray], play: dict[str, np.ndarray]) -> str:
    """A worker's share of the teacher's play (observations, and the other arrays by name)
    as ``.npy`` files in the new folder ``out``."""
    os.makedirs(out)
    for k, v in Obs.items():
        np.save(os.path.join(out, f"obs.{k}.npy"), v)
    for name, v in play.items():
        np.save(os.path.join(out, f"play.{name}.npy"), v)
    return out


def _join_shares(dirs: list[str]) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """:func:`_save_share`'s folders joined along the slot axis (axis 1), in their order:
    the observations and the other arrays, by name. Each file is memory-mapped and copied into the
    joined array, then unmapped, one at a time: the shares' pages are never all mapped
    beside the joined arrays."""
    def join(name: str) -> np.ndarray:
        parts = [np.load(os.path.join(d, name), mmap_mode="r") for d in dirs]  # nothing read
        out = np.empty((parts[0].shape[0], sum(p.shape[1] for p in parts), *parts[0].shape[2:]),
                       dtype=parts[0].dtype)
        start = 0
        for i in range(len(parts)):
            share, parts[i] = parts[i], None
            out[:, start : start + share.shape[1]] = share
            start += share.shape[1]
            del share  # unmapped
        return out

    files = sorted(os.listdir(dirs[0]))
    return tuple({f[len(prefix):-4]: join(f) for f in files if f.startswith(prefix)}
                 for prefix in ("obs.", "play."))


def _teacher_play(a: Args, T: int, streams: list[int], out: str | None = None):
    """``T`` steps of the teacher on the training streams ``streams`` (indices among
    ``a.num_envs``): observations (T, slots, ...), and by name the actions, masks, rewards
    and episode ends (T, slots), slots in stream order, and with ``a.bc_soft_labels`` the
    planner's ``move_values`` (T, slots, n_actions). ``out``: in a worker process of its
    own, which first takes ``a.threads`` and writes the arrays to that folder
    (:func:`_save_share`), returning its path."""
    from agents import EnvSpec, make_policy

    if out is not None:  # a new process starts with the libraries' defaults
        use_threads(a.threads)
    base = bc_seed(a.seed)
    K = a.sonars
    # stream b: seed base + b K, as the adapter's own seed(base) numbers them
    env, obs, mask, step = batch_env(a, [base + b * K for b in streams])
    n_actions = mask.shape[1]
    spec = EnvSpec.of(env)
    teams = len(streams)
    policies = [make_policy(a.bc_policy, env=env, spec=spec, index=b, **teacher_kwargs(a))
                for b in range(teams)]
    slots = teams * K
    Obs = {k: np.empty((T, *v.shape), dtype=np.float32) for k, v in obs.items()}
    A = np.empty((T, slots), dtype=np.int64)
    M = np.empty((T, slots, n_actions), dtype=bool)
    R = np.empty((T, slots))
    D = np.empty((T, slots), dtype=bool)
    play = {"actions": A, "masks": M, "rewards": R, "ends": D}
    if a.bc_soft_labels:
        V = play["move_values"] = np.empty((T, slots, n_actions), dtype=np.float32)
    for t in range(T):
        for k in Obs:
            Obs[k][t] = obs[k]
        M[t] = mask
        for b in range(teams):
            A[t, b * K : (b + 1) * K] = teacher_actions(policies[b], obs, b, K)
            if a.bc_soft_labels:
                V[t, b * K : (b + 1) * K] = policies[b].move_values
        obs, mask, R[t], D[t], _ = step(A[t])
        for b in np.flatnonzero(D[t][::K]):
            policies[b].reset()
    env.close()
    if out is not None:
        return _save_share(out, Obs, play)
    return Obs, play


def _planner_settings(a: Args) -> dict[str, int]:
    """The :data:`PLANNER_SETTINGS` fields of ``a`` that differ from the default (0)."""
    return {name: getattr(a, name) for name in PLANNER_SETTINGS if getattr(a, name)}


def teacher_kwargs(a: Args) -> dict[str, Any]:
    """The teacher's own settings beyond its name (``make_policy``'s kwargs)."""
    return {PLANNER_SETTINGS[name]: v for name, v in _planner_settings(a).items()}


def _teacher_key(a: Args) -> dict[str, Any]:
    """What the teacher's data depends on (a cache written for other settings is refused),
    and for the planner its version (:data:`agents.planner.PLANNER_VERSION`)."""
    keys = ("scenario", "set", "sonars", "reward_mode", "seed", "num_envs", "gamma",
            "bc_steps", "bc_policy")
    key = {k: getattr(a, k) for k in keys}
    if a.bc_policy == "planner":
        from agents.planner import PLANNER_VERSION

        key["planner_version"] = PLANNER_VERSION
    key.update(_planner_settings(a))  # (absent at the default: older caches keep their key)
    return key


def teacher_data(a: Args):
    """:func:`teacher_rollouts` of ``a.bc_steps`` steps, or, with ``a.bc_data``, the same
    data read from that ``.npz`` file (written atomically the first time). The file is
    plain arrays, loaded without pickle, and must have been written for the same
    :func:`_teacher_key` settings (and hold the planner's values for ``--bc-soft-labels``,
    which a cache written without them does not)."""
    path = Path(a.bc_data) if a.bc_data else None
    key = json.dumps(_teacher_key(a), sort_keys=True)
    if path is not None and path.is_file():
        with np.load(path, allow_pickle=False) as z:
            if str(z["key"]) != key:
                raise ValueError(f"bc_data={str(path)!r} was written for other settings: "
                                 f"{z['key']} (these: {key})")
            if a.bc_soft_labels and "move_values" not in z.files:
                raise ValueError(f"bc_data={str(path)!r} holds no planner values: it was "
                                 "written without bc_soft_labels, which is "
                                 f"{a.bc_soft_labels!r} here (use another file)")
            obs = {k[4:]: z[k] for k in z.files if k.startswith("obs/")}
            return TeacherData(obs, z["actions"], z["masks"], z["returns"],
                               z["move_values"] if a.bc_soft_labels else None)
    data = teacher_rollouts(a, a.bc_steps)
    if path is not None:
        tmp = path.with_name(f".{path.name}.tmp.npz")
        extra = {} if data.move_values is None else {"move_values": data.move_values}
        np.savez(tmp, key=np.array(key), actions=data.actions, masks=data.masks,
                 returns=data.returns, **extra, **{f"obs/{k}": v for k, v in data.obs.items()})
        os.replace(tmp, path)
    return data


DAGGER_SEED_TAG = 0xDA66E


def dagger_starts(a: Args, round_: int, horizon: int) -> tuple[list[int], np.ndarray]:
    """The seeds (training range, a stream of their own per round) and the switch steps
    (uniform in [f * horizon, horizon), f = ``a.dagger_switch_from``) of the
    ``a.dagger_episodes`` episodes of DAgger round ``round_``."""
    ss = np.random.SeedSequence([int(a.seed), DAGGER_SEED_TAG, int(round_)])
    base = TRAIN_SEED_BASE + int(ss.generate_state(1)[0] & 0x7FFFFFFF)
    u = np.random.default_rng(ss).random(a.dagger_episodes)
    f = float(a.dagger_switch_from)  # f = 0 gives u * horizon to the bit, as before
    return ([base + i for i in range(a.dagger_episodes)],
            np.minimum(f * horizon + u * (1.0 - f) * horizon, horizon - 1).astype(np.int64))


def dagger_rollouts(net, a: Args, round_: int) -> TeacherData:
    """DAgger's data for round ``round_`` (a student roll-in, a teacher roll-out): the first
    episode of each of ``a.dagger_episodes`` new training streams (a stream of their own per
    round), ``a.num_envs`` at a time. In each, ``net`` (a
    :class:`~agents.networks.SearchActorCritic`, deterministic) plays up to a switch step
    drawn uniformly from [``a.dagger_switch_from`` * horizon, horizon); there the teacher
    ``a.bc_policy`` takes over (its ``reset()``: a policy that keeps a plan, the planner,
    plans again from the state the student left) and plays to the episode's end. The
    teacher's steps are the samples, as in :func:`teacher_rollouts` (observations, actions,
    masks, discounted returns, and with ``a.bc_soft_labels`` the planner's values)."""
    import torch

    from agents import EnvSpec, make_policy
    from agents.ppo import observation_tensors

    K = a.sonars
    seeds, _ = dagger_starts(a, round_, 1)
    switches = None  # every round's switch steps, once the env gives the horizon
    parts: list[tuple] = []
    for first in range(0, a.dagger_episodes, a.num_envs):
        n = min(a.num_envs, a.dagger_episodes - first)
        env, obs, mask, step = batch_env(a, seeds[first : first + n])
        spec = EnvSpec.of(env)
        if switches is None:
            switches = dagger_starts(a, round_, spec.horizon_steps)[1]
        switch = switches[first : first + n]
        teachers = [make_policy(a.bc_policy, env=env, spec=spec, index=b, **teacher_kwargs(a))
                    for b in range(n)]
        live = np.ones(n, dtype=bool)
        rows: list[tuple] = []
        t = 0
        values = np.zeros((n * K, mask.shape[1]), dtype=np.float32)
        while live.any():
            with torch.no_grad():
                acts = net.act(observation_tensors(obs, batch=True),
                               torch.as_tensor(np.asarray(mask, dtype=bool))).numpy()
            teach = live & (t >= switch)
            for b in np.flatnonzero(teach):
                if t == switch[b]:
                    teachers[b].reset()  # take over from here
                acts[b * K : (b + 1) * K] = teacher_actions(teachers[b], obs, b, K)
                if a.bc_soft_labels:
                    values[b * K : (b + 1) * K] = teachers[b].move_values
            sel = np.repeat(teach, K)
            rows.append(({k: v[sel] for k, v in obs.items()}, acts[sel], mask[sel], sel,
                         values[sel]))
            obs, mask, r, done, _ = step(acts)
            rows[-1] += (r, done)
            live &= ~done[::K]
            t += 1
        env.close()
        G = discounted_returns(np.stack([row[5] for row in rows]),
                               np.stack([row[6] for row in rows]), a.gamma)
        parts += [(row[0], row[1], row[2], G[i][row[3]], row[4]) for i, row in enumerate(rows)]
    obs = {k: np.concatenate([p[0][k] for p in parts]).astype(np.float32) for k in parts[0][0]}
    return TeacherData(obs, np.concatenate([p[1] for p in parts]).astype(np.int64),
                       np.concatenate([p[2] for p in parts]).astype(bool),
                       np.concatenate([p[3] for p in parts]).astype(np.float32),
                       np.concatenate([p[4] for p in parts]) if a.bc_soft_labels else None)


def behaviour_clone(model, a: Args, log=None) -> dict[str, Any]:
    """Warm start: fit ``model``'s policy to the teacher's actions (cross-entropy) and its
    value to the teacher's discounted returns (MSE, weight ``a.vf_coef``) on
    :func:`teacher_data` (``a.bc_steps`` steps), ``a.bc_epochs`` passes in minibatches of
    ``a.batch_size``, with the model's own Adam at ``a.bc_learning_rate``; then
    ``a.dagger_rounds`` rounds of DAgger (:func:`dagger_rollouts` added to the data, then
    ``a.dagger_epochs`` passes over all of it). PPO then starts from this policy (an actor
    that acts like the teacher and a critic that knows what the teacher's states are worth,
    so the first PPO updates do not wreck the actor). Returns the last epoch's losses and
    the agreement with the teacher."""
    from agents.ppo import _sb3_network

    data = teacher_data(a)
    rng = np.random.default_rng(a.seed)
    stats = _fit_to_teacher(model, a, data, a.bc_epochs, a.bc_learning_rate, rng, log,
                            "behaviour cloning")
    stats["bc/samples"] = float(len(data.actions))
    history = []
    for r in range(a.dagger_rounds):
        if a.eval_every:  # the clone before this round (PPO's start validates the last)
            res = validate(_sb3_network(model), a, validation_seeds(a.seed, a.eval_episodes))
            history.append(res["success_rate"])
            if log is not None:
                log(f"validation before DAgger round {r + 1}: {res}")
        new = dagger_rollouts(_sb3_network(model), a, r)
        if log is not None:
            log(f"DAgger round {r + 1}/{a.dagger_rounds}: {len(new.actions)} teacher samples "
                "from the clone's states")
        data = TeacherData({k: _grown(v, new.obs[k]) for k, v in data.obs.items()},
                           *(None if x is None else _grown(x, y)
                             for x, y in zip(data[1:], new[1:], strict=True)))
        stats = {**_fit_to_teacher(model, a, data, a.dagger_epochs,
                                   a.dagger_learning_rate or a.bc_learning_rate, rng, log,
                                   f"DAgger round {r + 1}"),
                 "bc/samples": stats["bc/samples"],
                 "bc/dagger_samples": float(len(data.actions)) - stats["bc/samples"]}
    if history:
        stats["bc/validation_before_rounds"] = history
    return stats


def augmentations(a: Args, obs: dict[str, np.ndarray], masks: np.ndarray) -> list:
    """The symmetries the clone's fit draws from (``a.bc_augment``): [] for 'none'; the
    eight of the square grid for 'dihedral' (ValueError if the grid is not square or the
    actions are not the 9 moves)."""
    if a.bc_augment == "none":
        return []
    from agents.symmetry import dihedral
    from subsearch_env.grid import MOVES

    if masks.shape[-1] != len(MOVES):
        raise ValueError(f"bc_augment={a.bc_augment!r} relabels the {len(MOVES)} moves; "
                         f"these samples have {masks.shape[-1]} actions (action_mode='cell'?)")
    return dihedral(obs["belief"].shape[-1])


def _fit_to_teacher(model, a: Args, data, epochs: int, lr: float, rng, log,
                    what: str) -> dict[str, float]:
    """``epochs`` passes of the cross-entropy + value fit over ``data``
    (:class:`TeacherData`; with ``a.bc_soft_labels`` the cross-entropy to the
    :func:`soft_labels` of its planner values, else to its actions) in shuffled
    minibatches, the learning rate starting at ``lr`` and following
    ``a.bc_schedule`` (left at ``lr`` after), each minibatch under a random symmetry of
    the grid with ``a.bc_augment`` (:mod:`agents.symmetry`), torch on ``a.bc_threads``
    threads; the last epoch's mean losses and agreement (of each minibatch before its
    update)."""
    import torch

    from agents.networks import set_symmetrise

    obs, actions, masks, returns, values = data
    # the soft labels of every sample, once for the whole fit (each row is its own softmax)
    targets = soft_labels(values, masks, a.bc_soft_labels) if a.bc_soft_labels else None
    n = len(actions)
    symmetries = augmentations(a, obs, masks)
    policy = model.policy
    maskable = a.algo == "maskable"
    stats: dict[str, float] = {}
    per_epoch = -(-n // a.batch_size)
    total = epochs * per_epoch
    threads = torch.get_num_threads()
    if a.bc_threads:
        torch.set_num_threads(a.bc_threads)
    for g in policy.optimizer.param_groups:
        g["lr"] = lr
    policy.set_training_mode(True)
    set_symmetrise(policy, False)  # a dihedral network: its one frame, under the symmetries
    try:
        for epoch in range(epochs):
            order = rng.permutation(n)
            tot = {"bc/policy_loss": 0.0, "bc/value_loss": 0.0, "bc/agreement": 0.0}
            for b, start in enumerate(range(0, n, a.batch_size)):
                if a.bc_schedule == "cosine":
                    done = (epoch * per_epoch + b) / total
                    for g in policy.optimizer.param_groups:
                        g["lr"] = lr * 0.5 * (1.0 + math.cos(math.pi * done))
                idx = order[start : start + a.batch_size]
                ob, act, mask = {k: v[idx] for k, v in obs.items()}, actions[idx], masks[idx]
                target = None if targets is None else targets[idx]
                if symmetries:
                    sym = symmetries[int(rng.integers(len(symmetries)))]
                    ob, act, mask = sym.observations(ob), sym.actions(act), sym.masks(mask)
                    target = None if target is None else sym.masks(target)
                ob = {k: torch.as_tensor(v) for k, v in ob.items()}
                act = torch.as_tensor(act)
                value, log_lik, choice = _policy_outputs(
                    policy, ob, act if target is None else torch.as_tensor(target),
                    mask if maskable else None)
                pi_loss = -log_lik.mean()
                v_loss = torch.nn.functional.mse_loss(value.flatten(),
                                                      torch.as_tensor(returns[idx]))
                loss = pi_loss + a.vf_coef * v_loss
                policy.optimizer.zero_grad()
                loss.backward()
                torch.nn.utils.clip_grad_norm_(policy.parameters(), a.max_grad_norm)
                policy.optimizer.step()
                w = len(idx) / n
                tot["bc/policy_loss"] += w * float(pi_loss.detach())
                tot["bc/value_loss"] += w * float(v_loss.detach())
                tot["bc/agreement"] += w * float((choice == act).float().mean())
            stats = tot
            if log is not None:
                log(f"{what} epoch {epoch + 1}/{epochs}: "
                    + ", ".join(f"{k[3:]} {v:.4f}" for k, v in tot.items()))
    finally:
        policy.set_training_mode(False)
        set_symmetrise(policy, True)
        for g in policy.optimizer.param_groups:
            g["lr"] = lr
        torch.set_num_threads(threads)
    return stats


def _policy_outputs(policy, ob, label, masks):
    """One forward pass of an SB3 (Maskable)ActorCriticPolicy: the values, the log-likelihood
    of ``label`` and the most likely action (what ``evaluate_actions`` and a second
    ``get_distribution`` pass would give; ``masks`` None for plain PPO). ``label``: (N,)
    actions, or (N, n_actions) soft labels, whose log-likelihood is the sum of each
    action's log-probability weighted by its label (minus the cross-entropy)."""
    import torch

    features = policy.extract_features(ob)
    if policy.share_features_extractor:
        latent_pi, latent_vf = policy.mlp_extractor(features)
    else:
        latent_pi = policy.mlp_extractor.forward_actor(features[0])
        latent_vf = policy.mlp_extractor.forward_critic(features[1])
    dist = policy._get_action_dist_from_latent(latent_pi)
    if masks is not None:
        dist.apply_masking(masks)
    log_probs = dist.distribution.logits  # normalised (a masked move: about -1e8)
    with torch.no_grad():
        choice = log_probs.argmax(-1)
    log_lik = (label * log_probs).sum(-1) if label.dim() == 2 else dist.log_prob(label)
    return policy.value_net(latent_vf), log_lik, choice


def soft_labels(values: np.ndarray, masks: np.ndarray, temperature: float) -> np.ndarray:
    """(n, n_actions) float32 targets of ``--bc-soft-labels``: each row the softmax of the
    planner's ``values`` / ``temperature`` over the allowed moves with a value (a move its
    beam dropped, -inf, or masked gets 0). Moves of equal value share the row equally; as
    the temperature falls, the row tends to them alone."""
    v = np.where(masks & np.isfinite(values), values.astype(np.float64), -np.inf)
    top = v.max(1, keepdims=True)
    if not np.isfinite(top).all():
        bad = int(np.flatnonzero(~np.isfinite(top[:, 0]))[0])
        raise ValueError(f"move_values row {bad} has no allowed move with a value "
                         f"(values {values[bad].tolist()}, mask {masks[bad].tolist()})")
    z = np.exp((v - top) / temperature)
    return (z / z.sum(1, keepdims=True)).astype(np.float32)


def init_from(model, path: str) -> list[str]:
    """Copy the parameters of the safe policy at ``path`` into ``model``'s SB3 policy (see
    ``Args.init_policy``); returns the names copied with a widened input (the first feature
    layer of a team policy started from a single-sonar one). Other shape mismatches raise
    ValueError."""
    import torch

    from agents.ppo import load_network

    src_net, _ = load_network(path)
    src = src_net.state_dict()
    s_old, s_new = src_net.settings, model.policy.features_extractor.net.settings
    widened = []
    with torch.no_grad():
        for name, t in model.policy.state_dict(keep_vars=True).items():
            key = name[3:] if name.startswith(("pi_features_extractor.",
                                               "vf_features_extractor.")) else name
            if key not in src:
                raise ValueError(f"--init-policy {path!r}: no parameter {key!r}")
            v = src[key]
            if v.shape == t.shape:
                t.copy_(v)
                continue
            extra = 2 * (s_new.n_positions - s_old.n_positions)
            if key != "features_extractor.net.head.0.weight" or v.shape[0] != t.shape[0] \
                    or t.shape[1] - v.shape[1] != extra or extra <= 0:
                raise ValueError(f"--init-policy {path!r}: {key!r} has shape "
                                 f"{tuple(v.shape)}, this network {tuple(t.shape)}")
            # columns: local view, coarse view, own position (2), then the offsets of the
            # other sonars (the new ones: zero), then the vector keys
            n_vec = 2 + sum(s_old.vector_dims)
            cut = v.shape[1] - n_vec + 2
            t.zero_()
            t[:, :cut] = v[:, :cut]
            t[:, cut + extra :] = v[:, cut:]
            widened.append(name)
    return widened


# ---------------------------------------------------------------------------------------
# saving
# ---------------------------------------------------------------------------------------
def save_atomic(model, path: Path) -> None:
    """``model.save`` to a temporary file, then ``os.replace`` (a reader never sees half a
    file; an interrupted save leaves the previous checkpoint)."""
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as fh:
        model.save(fh)
    os.replace(tmp, path)


def model_card(a: Args, model, wall_s: float, validation: dict | None,
               bc: dict | None = None, total_s: float | None = None) -> dict[str, Any]:
    """The JSON card of an exported policy. ``training.wall_time_s`` is the PPO stage
    (``wall_s``); ``training.total_wall_time_s`` the whole run in this process (``total_s``:
    the teacher's play, unless read from --bc-data, the clone's fit and PPO), ``training.bc``
    the warm start's figures."""
    venv = model.get_env()
    return {
        "env": {
            "scenario": a.scenario,
            "overrides": overrides_of(a.set),
            "n_sonars": a.sonars,
            "reward_mode": a.reward_mode,
            "action_mode": overrides_of(a.set).get("action_mode", "move"),
        },
        "observation_space": {k: list(s.shape) for k, s in venv.observation_space.spaces.items()},
        "training": {
            "command": shlex.join(["subsearch", "train", *_argv_of(a)]),
            "args": asdict(a),
            "algo": a.algo,
            "num_timesteps": int(model.num_timesteps),
            "wall_time_s": round(wall_s, 1),
            **({"total_wall_time_s": round(total_s, 1)} if total_s is not None else {}),
            **({"bc": bc} if bc is not None else {}),
            "seed": a.seed,
            "sb3_version": _version("stable_baselines3"),
            "torch_version": _version("torch"),
        },
        "validation": validation,
    }


def _version(module: str) -> str:
    mod = sys.modules.get(module)
    return str(getattr(mod, "__version__", "unknown"))


def _argv_of(a: Args) -> list[str]:
    out = []
    defaults = Args()
    for k, v in asdict(a).items():
        if v == getattr(defaults, k) or k == "resume":
            continue
        flag = "--" + k.replace("_", "-")
        if isinstance(v, bool):
            out.append(flag if v else "--no-" + k.replace("_", "-"))
        elif isinstance(v, list):
            out += [x for item in v for x in (flag, str(item))]
        else:
            out += [flag, str(v)]
    return out


# ---------------------------------------------------------------------------------------
# callbacks
# ---------------------------------------------------------------------------------------
def _callbacks():
    """The callback classes (defined here so that importing this module needs no SB3)."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Progress(BaseCallback):
        """tqdm bar over the agent steps, with env-steps/s (team steps when K > 1)."""

        def __init__(self, total: int, sonars: int, enabled: bool) -> None:
            super().__init__()
            self.total, self.sonars, self.enabled = total, sonars, enabled
            self.bar = None

        def _on_training_start(self) -> None:
            from tqdm.auto import tqdm

            self.t0, self.n0 = time.perf_counter(), self.model.num_timesteps
            self.bar = tqdm(total=self.total, initial=self.n0, unit="step", desc="train",
                            disable=not self.enabled, dynamic_ncols=True)

        def _on_step(self) -> bool:
            n = self.model.num_timesteps
            self.bar.update(n - self.bar.n)
            return True

        def _on_rollout_end(self) -> None:
            rate = self.rate()
            self.bar.set_postfix_str(f"{rate:,.0f} env-steps/s")
            self.logger.record("time/env_steps_per_s", rate)

        def rate(self) -> float:
            dt = time.perf_counter() - self.t0
            return (self.model.num_timesteps - self.n0) / self.sonars / max(dt, 1e-9)

        def _on_training_end(self) -> None:
            self.bar.close()

    class Checkpoint(BaseCallback):
        """checkpoint.zip every ``every`` agent steps, atomically."""

        def __init__(self, path: Path, every: int) -> None:
            super().__init__()
            self.path, self.every = path, every

        def _on_training_start(self) -> None:
            self.next = (self.model.num_timesteps // self.every + 1) * self.every

        def _on_step(self) -> bool:
            if self.model.num_timesteps >= self.next:
                save_atomic(self.model, self.path)
                self.next += self.every
            return True

    class Validation(BaseCallback):
        """Deterministic play on the held-out validation episodes every ``every`` agent
        steps (at rollout ends); saves best.zip when the success rate (then the mean
        return) improves."""

        def __init__(self, a: Args, out: Path, best: tuple | None) -> None:
            super().__init__()
            self.a, self.out, self.every = a, out, a.eval_every
            self.seeds = validation_seeds(a.seed, a.eval_episodes)
            self.best = best
            self.history: list[dict] = []

        def _on_training_start(self) -> None:
            self.next = (self.model.num_timesteps // self.every + 1) * self.every
            if self.model.num_timesteps == 0 and self.a.bc_steps:
                self.run(eligible=False)  # the warm start's own score, for the record

        def _on_step(self) -> bool:
            return True

        def _on_rollout_end(self) -> None:
            if self.model.num_timesteps >= self.next:
                self.run()
                self.next = (self.model.num_timesteps // self.every + 1) * self.every

        def run(self, eligible: bool = True) -> dict:
            """Validate now; ``eligible=False`` (the behaviour-cloned start) only records
            the score: the exported policy always had PPO as its last stage."""
            from agents.ppo import _sb3_network

            res = validate(_sb3_network(self.model), self.a, self.seeds)
            res["num_timesteps"] = int(self.model.num_timesteps)
            self.history.append(res)
            self.logger.record("eval/success_rate", res["success_rate"])
            self.logger.record("eval/mean_return", res["mean_return"])
            if not eligible:
                self.logger.dump(0)
                return res
            key = (res["success_rate"], res["mean_return"])
            if self.best is None or key > tuple(self.best):
                self.best = key
                save_atomic(self.model, self.out / "best.zip")
                (self.out / "best.json").write_text(json.dumps(res) + "\n")
            return res

    return Progress, Checkpoint, Validation


# ---------------------------------------------------------------------------------------
# training
# ---------------------------------------------------------------------------------------
@dataclass
class TrainResult:
    """What :func:`train` leaves: the paths and the final step count."""

    out: Path
    checkpoint: Path
    policy: Path
    num_timesteps: int
    env_steps_per_s: float
    validation: list[dict]


def algorithm(a: Args):
    """The SB3 algorithm class of ``a.algo``: sb3-contrib's MaskablePPO or SB3's PPO."""
    if a.algo == "maskable":
        from sb3_contrib import MaskablePPO

        return MaskablePPO
    from stable_baselines3 import PPO

    return PPO


def new_model(a: Args, raw_env, venv, tensorboard_log: str | None = None):
    """An untrained model of ``a``'s algorithm, PPO settings and network (``a.net``) on
    ``venv`` (:func:`make_train_env`'s pair); seed torch first for a given start."""
    from agents.sb3_features import policy_class, policy_kwargs, settings_for

    settings = settings_for(raw_env, **overrides_of(a.net))
    lr: Any = a.learning_rate
    if a.anneal_lr:
        def lr(progress_remaining: float, lr0: float = a.learning_rate) -> float:
            return lr0 * progress_remaining
    return algorithm(a)(
        policy_class(settings, maskable=a.algo == "maskable"),
        venv,
        learning_rate=lr,
        n_steps=a.n_steps,
        batch_size=a.batch_size,
        n_epochs=a.n_epochs,
        gamma=a.gamma,
        gae_lambda=a.gae_lambda,
        clip_range=a.clip_range,
        ent_coef=a.ent_coef,
        vf_coef=a.vf_coef,
        max_grad_norm=a.max_grad_norm,
        policy_kwargs={**policy_kwargs(settings=settings), "ortho_init": a.ortho_init},
        tensorboard_log=tensorboard_log,
        device="cpu",
        verbose=0,
    )


def train(a: Args, extra_callbacks: list | None = None) -> TrainResult:
    """Train (or, with ``a.resume``, continue) a PPO policy; see the module docstring.

    A ``KeyboardInterrupt`` (Ctrl-C) saves checkpoint.zip and the exports, then is raised
    again. ``extra_callbacks``: more SB3 callbacks (tests use one that interrupts).
    """
    check_args(a)
    from stable_baselines3.common.logger import Logger
    from stable_baselines3.common.utils import set_random_seed

    from agents.ppo import export_sb3

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    ckpt = out / "checkpoint.zip"
    t_run = time.perf_counter()
    use_threads(a.threads)

    # seeding: torch, numpy, random here; the env streams from train_seeds (not SB3's seed)
    set_random_seed(a.seed)
    raw_env, venv = make_train_env(a)

    best = None
    if a.resume:
        if not ckpt.is_file():
            raise ValueError(f"--resume: no checkpoint at {os.fspath(ckpt)!r}")
        # our own file (pickled)
        model = algorithm(a).load(ckpt, env=venv, device="cpu")
        if (out / "best.json").is_file():
            b = json.loads((out / "best.json").read_text())
            best = (b["success_rate"], b["mean_return"])
    else:
        model = new_model(a, raw_env, venv,
                          tensorboard_log=os.fspath(out / "tb") if a.tensorboard else None)
    if not a.tensorboard:  # else SB3's learn() makes an empty log folder in the temp dir
        model.set_logger(Logger(None, []))
    (out / "args.json").write_text(json.dumps(asdict(a), indent=2) + "\n")
    if a.init_policy and not a.resume:
        init_from(model, a.init_policy)
    bc_stats = None
    if a.bc_steps and not a.resume:
        t_bc = time.perf_counter()
        bc_stats = behaviour_clone(model, a, log=lambda m: print(m, file=sys.stderr))
        bc_stats["bc/wall_s"] = round(time.perf_counter() - t_bc, 1)
        (out / "bc.json").write_text(json.dumps(bc_stats, indent=2) + "\n")
        # the warm start alone, in the safe format: a later run can start PPO from it
        # (--init-policy OUT/warm-start.pt) without playing the teacher again; never a
        # shipped policy
        card = model_card(a, model, bc_stats["bc/wall_s"], None, bc_stats,
                          time.perf_counter() - t_run)
        card["training"]["stage"] = "warm start only (before PPO)"
        export_sb3(model, out / "warm-start.pt", card)
    venv.seed(train_seeds(a.seed, model.num_timesteps))
    model._last_obs = None  # reset the env with the new seeds at learn()

    Progress, Checkpoint, Validation = _callbacks()
    progress = Progress(a.total_timesteps, a.sonars, a.progress)
    callbacks = [progress, Checkpoint(ckpt, a.checkpoint_every)]
    validation = Validation(a, out, best) if a.eval_every else None
    if validation is not None:
        callbacks.append(validation)
    callbacks += list(extra_callbacks or [])

    start = time.perf_counter()
    remaining = max(0, a.total_timesteps - model.num_timesteps)
    interrupted = False
    try:
        if remaining:
            model.learn(remaining, callback=callbacks, reset_num_timesteps=not a.resume,
                        tb_log_name="ppo")
    except KeyboardInterrupt:
        interrupted = True
    wall = time.perf_counter() - start
    save_atomic(model, ckpt)
    if validation is not None and not interrupted and (
        not validation.history or validation.history[-1]["num_timesteps"] != model.num_timesteps
    ):
        validation.run()
    rate = progress.rate() if remaining and hasattr(progress, "t0") else math.nan
    best_res = json.loads((out / "best.json").read_text()) if (out / "best.json").is_file() \
        else None
    total = time.perf_counter() - t_run
    export_sb3(model, out / "final.pt", model_card(a, model, wall, None, bc_stats, total))
    src = algorithm(a).load(out / "best.zip", device="cpu") if (out / "best.zip").is_file() \
        else model
    card = model_card(a, model, wall, best_res, bc_stats, total)
    card["training"]["exported"] = "best.zip" if src is not model else "last model"
    policy = export_sb3(src, out / "policy.pt", card)
    print(f"{model.num_timesteps:,} agent steps; {rate:,.0f} env-steps/s; wrote {ckpt}, "
          f"{policy} (+ .json card)" + (f"; best validation {best_res}" if best_res else ""),
          file=sys.stderr)
    if interrupted:
        raise KeyboardInterrupt
    return TrainResult(out, ckpt, policy, int(model.num_timesteps), rate,
                       validation.history if validation is not None else [])


# ---------------------------------------------------------------------------------------
# the subcommand
# ---------------------------------------------------------------------------------------
TRAIN_BACKENDS = ("sb3", "rllib")


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options of ``subsearch train``: ``--backend``, the fields of :class:`Args` (the SB3
    backend), then the RLlib backend's own options (:func:`train.rllib_ppo.add_arguments`:
    the options of the same name and meaning are shared)."""
    p.add_argument("--backend", choices=TRAIN_BACKENDS, default="sb3",
                   help="training engine: 'sb3' (Stable-Baselines3 on the native vector env) "
                   "or 'rllib' (Ray RLlib, one machine or a cluster) (default: %(default)s)")
    add_dataclass_arguments(p, Args, types={
        "total_timesteps": positive_int, "num_envs": positive_int, "n_steps": positive_int,
        "batch_size": positive_int, "n_epochs": positive_int, "sonars": positive_int,
        "checkpoint_every": positive_int, "eval_episodes": positive_int,
        "learning_rate": positive_float, "bc_learning_rate": positive_float,
    })
    from train.rllib_ppo import add_arguments as add_rllib_arguments

    add_rllib_arguments(p)


def run(args: argparse.Namespace) -> int:
    """``subsearch train`` (``--backend rllib``: :func:`train.rllib_ppo.run`)."""
    if getattr(args, "backend", "sb3") == "rllib":
        from train.rllib_ppo import run as run_rllib

        return run_rllib(args)
    train(dataclass_from_namespace(Args, args))
    return 0


TRAIN = Subcommand(
    name="train",
    help="train a PPO search policy (SB3) on the batched environment",
    description=dedent(
        """
        Train PPO (Stable-Baselines3, or sb3-contrib MaskablePPO) with the agent-centred
        search network of agents/networks.py on the native vector env (--sonars K: one policy
        shared by the K sonars of each team). Writes checkpoints atomically, validates on
        held-out episodes (never the training or 'subsearch evaluate' episodes) and keeps the
        best model, logs to TensorBoard, and exports the policy in the safe format
        (OUT/policy.pt + policy.json) that make_policy("ppo", path=...) loads.
        """
    ),
    epilog=dedent(
        """
        examples:
          subsearch train --out runs/k1 --total-timesteps 500000
          subsearch train --out runs/k1 --total-timesteps 1000000 --resume
          subsearch train --out runs/k4 --sonars 4 --num-envs 16 --net crop=13
          subsearch train --out runs/plain --algo ppo --net coarse_frame=grid
          subsearch train --out runs/k1-bc --set forecast_steps=2 --bc-steps 49152
          subsearch train --out runs/k4 --sonars 4 --set forecast_steps=2 --init-policy P.pt
          subsearch evaluate --policies greedy,ppo --ppo-path runs/k1/policy.pt
          subsearch train --backend rllib --iterations 50 --env-runners 2 --out runs/rllib
        """
    ),
    add_arguments=add_arguments,
    run=run,
)
