"""PPO on Ray RLlib: the same search training on one laptop or on a Ray cluster.

Read top to bottom: :class:`Args` (every setting, one docstring each), the two env creators
that RLlib's env runners call, :func:`build_config` (the ``PPOConfig``), and :func:`train`
(Ray start, build or resume, the loop, checkpoints). ``subsearch train --backend rllib``
is :func:`run` on the command-line options of :func:`add_arguments`.

Environments (registered with ``ray.tune.register_env`` in every process that builds them):

* ``subsearch-single`` (``sonars=1``): each env runner holds one native
  :class:`~subsearch_env.SubSearchVectorEnv` of ``envs_per_runner`` environments (RLlib's
  ``gym_env_vectorize_mode="vector_entry_point"``), not a Python loop of single envs.
* ``subsearch-multi`` (``sonars=K >= 2``): the PettingZoo multi-sonar env through RLlib's
  ``ParallelPettingZooEnv``; every sonar is mapped to one shared policy, ``"shared"``
  (parameter sharing: each agent acts on its own observation, own position first).

The network is :class:`agents.rllib_module.SearchPPOModule`, the SB3 backend's network
(:mod:`agents.networks`) as an RLlib ``RLModule``, on the ``Dict`` observation as it is.

Checkpoints (``Algorithm.save_to_path``) go to ``<run_dir>/checkpoint`` (``--out``) every
``checkpoint_every`` iterations and at the end; ``<run_dir>/args.json`` records the
settings. ``resume=True`` restores the checkpoint (weights, optimiser, connector state,
iteration count and metrics) and trains on to the same ``iterations``/``timesteps`` target:
rerun the same command with ``--resume``. The module of a checkpoint is scored by
``subsearch evaluate --policies greedy,rllib:<run_dir>/checkpoint``.

Threads: each env runner process gets ``NUMBA_NUM_THREADS=runner_threads`` (default 1)
through Ray's ``runtime_env``, so that many runners on one node do not oversubscribe its
cores with the envs' compiled kernels (Ray already gives each 1-CPU actor
``OMP_NUM_THREADS=1`` for torch).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = [
    "MULTI_ENV",
    "SHARED_POLICY",
    "SINGLE_ENV",
    "Args",
    "add_arguments",
    "build_config",
    "make_multi_env",
    "make_single_env",
    "register_envs",
    "run",
    "train",
]

SINGLE_ENV = "subsearch-single"
MULTI_ENV = "subsearch-multi"
SHARED_POLICY = "shared"
"""Module id of the one policy every sonar of the multi-sonar env shares."""
SINGLE_POLICY = "default_policy"
"""RLlib's module id of a single-agent run."""
CHECKPOINT = "checkpoint"


@dataclass
class Args:
    """Settings of one RLlib PPO run (the defaults of ``subsearch train --backend rllib``)."""

    scenario: str = "benchmark"
    """Preset name or scenario TOML file."""
    sonars: int = 1
    """K: 1 trains the Gymnasium env; K >= 2 the PettingZoo multi-sonar env, one shared
    policy for all sonars."""
    action_mode: str = "move"
    """``"move"`` (9 moves) or ``"cell"``."""
    reward_mode: str = "expected"
    """Training reward: ``"expected"`` (probability of detection under the belief, low
    variance) or ``"sparse"`` (the true detection). Evaluation always scores the true event."""
    overrides: dict[str, Any] = field(default_factory=dict)
    """Scenario fields and env options (``--set KEY=VALUE``)."""
    network: dict[str, Any] = field(default_factory=dict)
    """Overrides of :class:`agents.networks.NetworkSettings` (e.g. ``{"crop": 11}``)."""
    iterations: int = 100
    """Stop after this many PPO iterations (counted across resumes)."""
    timesteps: int | None = None
    """Also stop once this many agent steps have been sampled (K sonars: K agent steps per
    team step, as the SB3 backend counts)."""
    env_runners: int = 1
    """Remote env runner processes (0: sample in the driver process)."""
    envs_per_runner: int = 16
    """Environments per env runner (one native vector env / one vector of team envs)."""
    train_batch_size: int = 4096
    """Env steps per PPO iteration (RLlib's ``train_batch_size_per_learner``)."""
    minibatch_size: int = 256
    """SGD minibatch size."""
    epochs: int = 4
    """SGD passes over each iteration's batch."""
    lr: float = 3e-4
    """Adam learning rate."""
    gamma: float = 0.99
    """Discount factor."""
    gae_lambda: float = 0.95
    """GAE lambda."""
    clip: float = 0.2
    """PPO clip range."""
    entropy_coeff: float = 0.0
    """Entropy bonus."""
    vf_coeff: float = 0.5
    """Value loss weight."""
    grad_clip: float = 0.5
    """Global gradient-norm clip (SB3's ``max_grad_norm``)."""
    seed: int = 0
    """Seed of RLlib (torch, the env runners' env seeds)."""
    run_dir: Path = Path("runs/rllib")
    """Where ``checkpoint/`` and ``args.json`` go."""
    checkpoint_every: int = 10
    """Write a checkpoint every this many iterations (and always at the end)."""
    resume: bool = False
    """Restore ``<run_dir>/checkpoint`` (``--out``) and train on to the same target."""
    address: str | None = None
    """Ray cluster address (``"auto"``: the cluster this node joined with ``ray start``);
    ``None`` starts a local Ray."""
    num_cpus: int | None = None
    """CPUs of a local Ray (``None``: every core of the machine), raised to env_runners + 1
    (each runner and the driver's learner take one); ignored with ``address``."""
    runner_threads: int = 1
    """``NUMBA_NUM_THREADS`` of every env runner (0: leave numba's default, every core)."""
    verbose: bool = True
    """Print one line per iteration."""

    def env_config(self) -> dict[str, Any]:
        """The ``env_config`` the env creators receive."""
        cfg = dict(self.overrides)
        cfg.update(scenario=self.scenario, action_mode=self.action_mode,
                   reward_mode=self.reward_mode)
        if self.sonars > 1:
            cfg["n_sonars"] = int(self.sonars)
        return cfg

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["run_dir"] = os.fspath(self.run_dir)
        return d


# ---------------------------------------------------------------------------------------
# environments: called by RLlib in each env runner process
# ---------------------------------------------------------------------------------------
def make_single_env(config: dict[str, Any]):
    """``subsearch-single``: a native vector env when RLlib asks for ``num_envs`` (the
    ``vector_entry_point`` mode), a single env otherwise."""
    from subsearch_env import SubSearchEnv, SubSearchVectorEnv

    kw = dict(config)
    num_envs = kw.pop("num_envs", None)
    if num_envs is not None:
        return SubSearchVectorEnv(num_envs=int(num_envs), **kw)
    return SubSearchEnv(**kw)


def make_multi_env(config: dict[str, Any]):
    """``subsearch-multi``: the PettingZoo multi-sonar env as an RLlib ``MultiAgentEnv``."""
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    from subsearch_env import parallel_env

    return ParallelPettingZooEnv(parallel_env(**dict(config)))


def register_envs() -> None:
    """Register both env names with Ray Tune's registry (idempotent)."""
    from ray.tune.registry import register_env

    register_env(SINGLE_ENV, make_single_env)
    register_env(MULTI_ENV, make_multi_env)


def shared_policy(agent_id: Any, episode: Any = None, **kwargs: Any) -> str:
    """Policy mapping of the multi-sonar env: every sonar plays :data:`SHARED_POLICY`."""
    return SHARED_POLICY


def _grid_shape(args: Args) -> tuple[int, int]:
    """(nx, ny) of the scenario (the belief is flat, so the module is told the shape)."""
    from subsearch_env.gym_env import build_core

    kw = {k: v for k, v in args.env_config().items() if k not in ("scenario", "n_sonars")}
    core = build_core(args.scenario, 1, max(1, args.sonars), kw)
    return int(core.nx), int(core.ny)


# ---------------------------------------------------------------------------------------
# the algorithm
# ---------------------------------------------------------------------------------------
def build_config(args: Args):
    """The RLlib ``PPOConfig`` of ``args`` (new API stack)."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec

    from agents.rllib_module import SearchPPOModule

    nx, ny = _grid_shape(args)
    module = RLModuleSpec(
        module_class=SearchPPOModule,
        model_config={"nx": nx, "ny": ny, "network": dict(args.network)},
    )
    multi = args.sonars > 1
    fragment = max(1, math.ceil(
        args.train_batch_size / (max(1, args.env_runners) * args.envs_per_runner)
    ))
    config = (
        PPOConfig()
        .environment(env=MULTI_ENV if multi else SINGLE_ENV, env_config=args.env_config())
        .framework("torch")
        .env_runners(
            num_env_runners=int(args.env_runners),
            num_envs_per_env_runner=int(args.envs_per_runner),
            rollout_fragment_length=fragment,
            num_cpus_per_env_runner=1,
            **({} if multi else {"gym_env_vectorize_mode": "vector_entry_point"}),
        )
        .learners(num_learners=0)
        .training(
            train_batch_size_per_learner=int(args.train_batch_size),
            minibatch_size=int(args.minibatch_size),
            num_epochs=int(args.epochs),
            lr=float(args.lr),
            gamma=float(args.gamma),
            lambda_=float(args.gae_lambda),
            clip_param=float(args.clip),
            entropy_coeff=float(args.entropy_coeff),
            vf_loss_coeff=float(args.vf_coeff),
            grad_clip=float(args.grad_clip),
            grad_clip_by="global_norm",
        )
        .debugging(seed=int(args.seed))
    )
    if multi:
        config = config.multi_agent(
            policies={SHARED_POLICY}, policy_mapping_fn=shared_policy
        ).rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs={SHARED_POLICY: module}))
    else:
        config = config.rl_module(rl_module_spec=module)
    return config


def _runtime_env(args: Args) -> dict[str, Any]:
    env_vars = {}
    if args.runner_threads:
        env_vars["NUMBA_NUM_THREADS"] = str(int(args.runner_threads))
    return {"env_vars": env_vars} if env_vars else {}


def init_ray(args: Args) -> bool:
    """Start or join Ray unless it is already up; True if this call started it."""
    import ray

    if ray.is_initialized():
        return False
    kw: dict[str, Any] = {"runtime_env": _runtime_env(args), "include_dashboard": False,
                          "log_to_driver": bool(args.verbose)}
    if args.address:
        ray.init(address=args.address, **kw)
    else:
        ray.init(num_cpus=local_cpus(args), **kw)
    return True


def local_cpus(args: Args) -> int:
    """Logical CPUs of a local Ray: ``num_cpus``, else every core, but at least one per env
    runner plus one for the driver (its learner), or PPO would wait for CPUs forever."""
    need = int(args.env_runners) + 1
    if args.num_cpus is not None:
        return max(int(args.num_cpus), need)
    return max(os.cpu_count() or 1, need)


def _metric(result: dict[str, Any], *path: str, default: float = math.nan) -> float:
    node: Any = result
    for key in path:
        if not isinstance(node, dict) or key not in node:
            return default
        node = node[key]
    try:
        return float(node)
    except (TypeError, ValueError):
        return default


def check_args(args: Args) -> None:
    """ValueError naming a bad setting."""
    def need(name: str, ok: bool, allowed: str) -> None:
        if not ok:
            raise ValueError(f"{name}={getattr(args, name)!r}: expected {allowed}")

    need("sonars", int(args.sonars) >= 1, "an integer >= 1")
    need("iterations", int(args.iterations) >= 1, "an integer >= 1")
    need("env_runners", int(args.env_runners) >= 0, "an integer >= 0")
    need("envs_per_runner", int(args.envs_per_runner) >= 1, "an integer >= 1")
    need("train_batch_size", int(args.train_batch_size) >= 1, "an integer >= 1")
    need("minibatch_size", 1 <= int(args.minibatch_size) <= int(args.train_batch_size),
         "an integer in [1, train_batch_size]")
    need("checkpoint_every", int(args.checkpoint_every) >= 1, "an integer >= 1")
    need("runner_threads", int(args.runner_threads) >= 0, "an integer >= 0")


def train(args: Args) -> dict[str, Any]:
    """Run PPO (module docstring); returns ``{"iterations", "env_steps", "checkpoint",
    "episode_return_mean", "history"}`` (one dict of headline metrics per iteration)."""
    check_args(args)
    run_dir = Path(args.run_dir)
    ckpt = run_dir / CHECKPOINT
    if args.resume and not ckpt.is_dir():
        raise ValueError(f"--resume: no checkpoint in {os.fspath(ckpt)!r}")
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "args.json").write_text(json.dumps(args.to_dict(), indent=2, sort_keys=True)
                                       + "\n", encoding="utf-8")
    started = init_ray(args)
    register_envs()
    algo = None
    try:
        algo = build_config(args).build_algo()
        if args.resume:
            algo.restore_from_path(ckpt.resolve())
            if args.verbose:
                print(f"resumed {ckpt} at iteration {algo.iteration}")
        history: list[dict[str, float]] = []
        env_steps = 0.0
        while algo.iteration < args.iterations:
            t = time.perf_counter()
            result = algo.train()
            row = {
                "iteration": float(algo.iteration),
                "env_steps": _metric(result, "env_runners", "num_env_steps_sampled_lifetime"),
                "episode_return_mean": _metric(result, "env_runners", "episode_return_mean"),
                "episode_len_mean": _metric(result, "env_runners", "episode_len_mean"),
                "seconds": time.perf_counter() - t,
            }
            history.append(row)
            env_steps = row["env_steps"]
            if args.verbose:
                print(f"iter {algo.iteration:4d}  env steps {env_steps:>10,.0f}  "
                      f"return {row['episode_return_mean']:+.3f}  "
                      f"len {row['episode_len_mean']:.1f}  {row['seconds']:.1f} s",
                      flush=True)
            done = args.timesteps is not None and env_steps * args.sonars >= args.timesteps
            if algo.iteration % args.checkpoint_every == 0 or done \
                    or algo.iteration >= args.iterations:
                algo.save_to_path(ckpt.resolve())
            if done:
                break
        if not history:  # nothing left to do (resumed at the target): keep the checkpoint
            algo.save_to_path(ckpt.resolve())
        return {
            "iterations": int(algo.iteration),
            "env_steps": env_steps,
            "checkpoint": os.fspath(ckpt),
            "episode_return_mean": history[-1]["episode_return_mean"] if history else math.nan,
            "history": history,
        }
    finally:
        if algo is not None:
            algo.stop()
        if started:
            import ray

            ray.shutdown()


# ---------------------------------------------------------------------------------------
# command line: subsearch train --backend rllib
# ---------------------------------------------------------------------------------------
EPILOG = """
RLlib backend: checkpoints in OUT/checkpoint (every --checkpoint-iterations iterations and at
the end); rerun the same command with --resume to continue. Score a checkpoint with
  subsearch evaluate --policies greedy,rllib:OUT/checkpoint --episodes 200

examples:
  subsearch train --backend rllib --iterations 50 --env-runners 2 --envs-per-runner 16
  subsearch train --backend rllib --sonars 2 --out runs/team2 --iterations 50
  subsearch train --backend rllib --out runs/team2 --sonars 2 --iterations 80 --resume
  ray start --head  (then on the other nodes: ray start --address=HEAD_IP:6379)
  subsearch train --backend rllib --address auto --env-runners 32 --envs-per-runner 16
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options of ``subsearch train --backend rllib`` (the ``--backend`` flag itself is
    declared by the ``train`` subcommand). Options of the same name and meaning as the SB3
    backend's (``--out``, ``--scenario``, ``--set``, ``--sonars``, ``--reward-mode``,
    ``--seed``, ``--total-timesteps``, ``--batch-size``, ``--n-epochs``,
    ``--learning-rate``, ``--gamma``, ``--ent-coef``, ``--net``, ``--resume``) are shared:
    one already declared on the parser is not declared again."""
    from train.args import integer as _int
    from train.args import positive_int as _positive_int

    d = Args()
    group = p.add_argument_group("RLlib backend (--backend rllib)")

    class _Group:
        def add_argument(self, *flags: str, **kw: Any) -> None:
            if any(f in p._option_string_actions for f in flags):
                return
            group.add_argument(*flags, **kw)

    g = _Group()
    g.add_argument("--out", type=Path, default=d.run_dir, metavar="DIR",
                   help="run directory: checkpoint/ and args.json (default: %(default)s)")
    g.add_argument("--scenario", default=d.scenario, metavar="NAME|FILE.toml",
                   help="preset name or scenario TOML file (default: %(default)s)")
    g.add_argument("--sonars", type=_positive_int, default=d.sonars, metavar="K",
                   help="K >= 2 trains the multi-sonar env, one shared policy (default: 1)")
    g.add_argument("--action-mode", choices=("move", "cell"), default=d.action_mode)
    g.add_argument("--reward-mode", default=d.reward_mode,
                   help="training reward, 'expected' or 'sparse' (default: %(default)s)")
    g.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario field (TOML value); repeatable")
    g.add_argument("--net", action="append", default=[], metavar="KEY=VALUE",
                   help="network setting (agents.networks.NetworkSettings), e.g. crop=11")
    g.add_argument("--seed", type=_int, default=d.seed, help="seed (default: %(default)s)")
    g.add_argument("--total-timesteps", type=_positive_int, metavar="T",
                   help="also stop after T sampled agent steps (K sonars: K per team step)")
    g.add_argument("--batch-size", type=_positive_int, default=d.minibatch_size,
                   metavar="N", help="SGD minibatch (default: %(default)s)")
    g.add_argument("--n-epochs", type=_positive_int, default=d.epochs, metavar="N",
                   help="SGD epochs per iteration (default: %(default)s)")
    g.add_argument("--learning-rate", type=float, default=d.lr,
                   help="learning rate (default: %(default)g)")
    g.add_argument("--gamma", type=float, default=d.gamma,
                   help="discount (default: %(default)g)")
    g.add_argument("--ent-coef", type=float, default=d.entropy_coeff,
                   help="entropy bonus (default: %(default)g)")
    g.add_argument("--resume", action="store_true",
                   help="restore OUT/checkpoint and train on to the same target")
    g.add_argument("--iterations", type=_positive_int, default=d.iterations, metavar="N",
                   help="RLlib: PPO iterations, counted across resumes (default: %(default)s)")
    g.add_argument("--env-runners", type=_int, default=d.env_runners, metavar="R",
                   help="RLlib: env runner processes; 0 samples in the driver "
                   "(default: %(default)s)")
    g.add_argument("--envs-per-runner", type=_positive_int, default=d.envs_per_runner,
                   metavar="E", help="RLlib: environments per runner (default: %(default)s)")
    g.add_argument("--train-batch-size", type=_positive_int, default=d.train_batch_size,
                   metavar="N", help="RLlib: env steps per iteration (default: %(default)s)")
    g.add_argument("--checkpoint-iterations", type=_positive_int, default=d.checkpoint_every,
                   metavar="N", help="RLlib: iterations between checkpoints "
                   "(default: %(default)s)")
    g.add_argument("--address", metavar="ADDR",
                   help="RLlib: join a Ray cluster ('auto' after `ray start`); default: a "
                   "local Ray")
    g.add_argument("--num-cpus", type=_positive_int, metavar="N",
                   help="RLlib: CPUs of the local Ray (default: all, at least runners + 1)")
    g.add_argument("--runner-threads", type=_int, default=d.runner_threads, metavar="N",
                   help="RLlib: NUMBA_NUM_THREADS of each env runner; 0 = numba's default "
                   "(default: %(default)s)")


def _pairs(items: Any) -> dict[str, Any]:
    """``KEY=VALUE`` strings (or already parsed pairs) as a dict (TOML values)."""
    from train.args import parse_override

    out = {}
    for item in items or []:
        key, value = parse_override(item) if isinstance(item, str) else item
        out[key] = value
    return out


def args_from_namespace(ns: argparse.Namespace) -> Args:
    """:class:`Args` from the options of :func:`add_arguments`."""
    return Args(
        scenario=ns.scenario, sonars=ns.sonars, action_mode=ns.action_mode,
        reward_mode=ns.reward_mode, overrides=_pairs(ns.set), network=_pairs(ns.net),
        iterations=ns.iterations, timesteps=ns.total_timesteps, env_runners=ns.env_runners,
        envs_per_runner=ns.envs_per_runner, train_batch_size=ns.train_batch_size,
        minibatch_size=ns.batch_size, epochs=ns.n_epochs, lr=ns.learning_rate,
        gamma=ns.gamma, entropy_coeff=ns.ent_coef, seed=ns.seed, run_dir=Path(ns.out),
        checkpoint_every=ns.checkpoint_iterations, resume=ns.resume, address=ns.address,
        num_cpus=ns.num_cpus, runner_threads=ns.runner_threads,
    )


def run(ns: argparse.Namespace) -> int:
    """``subsearch train --backend rllib``."""
    try:
        import ray  # noqa: F401
    except ImportError:
        raise ValueError(
            "--backend rllib needs Ray RLlib: pip install -e '.[rllib]' "
            "(or pip install 'subsearch-env[rllib]')"
        ) from None
    out = train(args_from_namespace(ns))
    print(f"{out['iterations']} iterations, {out['env_steps']:,.0f} env steps; "
          f"checkpoint {out['checkpoint']}")
    return 0
