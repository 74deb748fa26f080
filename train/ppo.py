"""``subsearch train``: PPO (Stable-Baselines3) on the native batched search environment.

Read it top to bottom, like CleanRL's ``ppo.py``: the :class:`Args` (one docstring per field,
each a command-line flag), the saving of models and cards, the callbacks (progress,
checkpoints, validation), then :func:`train`, which wires them together. The seeds and the
environments are in :mod:`train.play`, the behaviour-cloning warm start in
:mod:`train.cloning`.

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
(:func:`train.play.train_seeds`) and the held-out validation episodes of the evaluation
callback are the first episodes of seeds in [2**33, 2**34)
(:func:`train.play.validation_seeds`): the three sets are disjoint by construction.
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
from typing import Any

from train.args import (
    Subcommand,
    add_dataclass_arguments,
    dataclass_from_namespace,
    dedent,
    positive_float,
    positive_int,
)
from train.cloning import PLANNER_SETTINGS, behaviour_clone, init_from
from train.play import (
    make_train_env,
    overrides_of,
    train_seeds,
    use_threads,
    validate,
    validation_seeds,
)

__all__ = ["TRAIN", "Args", "TrainResult", "train"]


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
    decoding: str = "independent"
    """K > 1: how the team's moves are taken from the network's scores where it plays
    deterministically (DAgger's roll-ins, the validations) and in the card of the exported
    policy: "independent", each sonar's own argmax; "distinct", no two sonars sent to one
    cell (agents.decoding; session 19). PPO's rollouts sample each sonar's move on its own
    either way."""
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
    (train.cloning.init_from). Empty: a fresh network."""
    bc_steps: int = 0
    """Behaviour cloning warm start: before PPO, play this many agent steps of the teacher
    (--bc-policy) on training episodes and fit the policy to its actions (cross-entropy) and
    the value to the discounted returns it got (MSE); 0: none. K > 1: the team teacher's
    joint actions, every sonar a sample. PPO is the last stage either way
    (train.cloning.behaviour_clone)."""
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
    are the same for any count; train.cloning.teacher_rollouts). 2 on a 2-core machine halves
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
    (train.cloning.dagger_rollouts). 0: none."""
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
    from agents.decoding import DECODINGS  # here: the package is slow to import

    if a.decoding not in DECODINGS:
        raise ValueError(f"decoding={a.decoding!r} is not one of {list(DECODINGS)}")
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
        "decoding": a.decoding,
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
