"""Search policies for subsearch-env: the paper's greedy baseline, its travel-discounted
variant, the IAMSAR patterns (parallel sweep, expanding square, sector), random.

``make_policy(name, env=env, **kw)`` builds one; every policy has ``reset(seed=None)`` and
``act(observation, info)`` and sees only what a learned policy sees (the observation; static
facts of the env in an :class:`EnvSpec`). The same policy plays the Gymnasium env
(``act(obs, info) -> int``) and the PettingZoo multi-sonar env (``act(observations, infos)
-> {agent: action}``, the K sonars planned jointly); see :mod:`agents.base`.

| name                | policy                                                               |
|---------------------|----------------------------------------------------------------------|
| `greedy`            | paper §3.1: most probable cell (K sonars: distinct cells, assignment) |
| `greedy-discounted` | greedy on probability x discount ** travel steps, horizon-aware      |
| `sweep`             | IAMSAR parallel-track sweep of the effort-limited area about datum   |
| `expanding-square`  | IAMSAR expanding square from the datum                               |
| `sector`            | IAMSAR sector search about the datum                                 |
| `random`            | uniformly random on-grid moves / cells                               |
| `ppo`               | a trained network (:mod:`agents.ppo`): the shipped policy, or        |
|                     | ``path=`` a weights file (``.pt`` + ``.json`` card, safe) or an SB3  |
|                     | ``.zip`` (unpickled: trusted files only)                             |
| `planner`           | beam search for the best whole path on the belief's own particle     |
|                     | cloud: what a belief-based policy can reach (reads the env's model)  |
| `oracle`            | HIDDEN INFORMATION, evaluation only: the perfect-information bound   |

``oracle`` is the one exception to "sees only what a learned policy sees": it reads the
episode's true target trajectory from the env (``make_policy("oracle", env=env)``; in a vector
env ``index=b`` names the sub-environment) and is shown everywhere as
"oracle (perfect information, bound)" (:data:`agents.oracle.LABEL`).

``planner`` (:mod:`agents.planner`) sees no hidden information but reads the belief's
particle cloud from the env's core, so it is built with ``env=`` (and ``index=``) too.

``ppo`` imports torch when it is built, not when ``agents`` is imported.

Policies loaded from a file are named ``PREFIX:PATH`` (:data:`LOADERS`): ``ppo:PATH``
is ``ppo`` with ``path=PATH`` (so one evaluation can compare several checkpoints on the same
episodes); ``rllib:PATH`` restores an RLlib checkpoint of ``subsearch train --backend
rllib`` and acts greedily (:mod:`agents.rllib_policy`; needs the ``[rllib]`` extra).
"""

from __future__ import annotations

from typing import Any

from .base import EnvSpec, Policy, SearchPolicy, TeamView
from .greedy import DiscountedGreedyPolicy, GreedyPolicy, RandomPolicy
from .oracle import OraclePolicy
from .patterns import ExpandingSquarePolicy, SectorPolicy, SweepPolicy
from .planner import PlannerPolicy


def _ppo(spec: EnvSpec, **kwargs: Any) -> Policy:
    """``make_policy("ppo", path=None)``: :class:`agents.ppo.PPOPolicy` (imported lazily)."""
    from .ppo import PPOPolicy

    return PPOPolicy(spec, **kwargs)


POLICIES: dict[str, Any] = {
    "greedy": GreedyPolicy,
    "greedy-discounted": DiscountedGreedyPolicy,
    "sweep": SweepPolicy,
    "expanding-square": ExpandingSquarePolicy,
    "sector": SectorPolicy,
    "random": RandomPolicy,
    "ppo": _ppo,
    "planner": PlannerPolicy,
    "oracle": OraclePolicy,
}
"""Policy classes (or factories) by name; each is built as ``cls(spec, **kwargs)``."""

LOADERS: dict[str, str] = {
    "ppo": "agents.ppo:PPOPolicy",
    "rllib": "agents.rllib_policy:RLlibPolicy",
}
"""Policies loaded from a file, by prefix: ``"PREFIX:PATH"`` builds ``cls(spec, PATH,
**kwargs)`` with ``cls`` named ``"module:Class"`` here (imported only when used)."""


def is_policy_name(name: str) -> bool:
    """True for a name of :data:`POLICIES` or a ``PREFIX:PATH`` of :data:`LOADERS` (the
    path is checked when the policy is built)."""
    prefix, sep, rest = str(name).partition(":")
    return name in POLICIES or bool(sep and prefix in LOADERS and rest)

__all__ = [
    "LOADERS",
    "POLICIES",
    "DiscountedGreedyPolicy",
    "EnvSpec",
    "ExpandingSquarePolicy",
    "GreedyPolicy",
    "OraclePolicy",
    "PlannerPolicy",
    "Policy",
    "RandomPolicy",
    "SearchPolicy",
    "SectorPolicy",
    "SweepPolicy",
    "TeamView",
    "is_policy_name",
    "make_policy",
]


def make_policy(
    name: str, env=None, spec: EnvSpec | None = None, index: int = 0, **kwargs: Any
) -> Policy:
    """A policy by name for ``env`` (a SubSearch Gymnasium, vector or PettingZoo env), or for
    an explicit :class:`EnvSpec`; ``kwargs`` go to the policy's constructor. ``name`` may
    also be ``PREFIX:PATH`` (:data:`LOADERS`), e.g. ``"rllib:runs/rllib/checkpoint"``.

    A policy that reads the env (``oracle``: hidden information; ``planner``: the belief's
    model) also gets ``env`` and ``index`` (the sub-environment of a vector env it plays);
    the others get neither."""
    if not is_policy_name(name):
        raise ValueError(
            f"policy={name!r} is not one of {sorted(POLICIES)} nor PREFIX:PATH with a "
            f"prefix of {sorted(LOADERS)}"
        )
    if spec is None:
        if env is None:
            raise ValueError("make_policy needs env= or spec=")
        spec = EnvSpec.of(env)
    if name in POLICIES:
        cls = POLICIES[name]
        if getattr(cls, "hidden_information", False) or getattr(cls, "needs_env", False):
            return cls(spec, env=env, index=index, **kwargs)
        return cls(spec, **kwargs)
    prefix, _, path = name.partition(":")
    module_name, _, cls_name = LOADERS[prefix].partition(":")
    import importlib

    cls = getattr(importlib.import_module(module_name), cls_name)
    return cls(spec, path, **kwargs)
