"""Search policies for subsearch-env: the paper's greedy baseline, patterns, random, PPO.

``make_policy(name, env=env, **kw)`` builds one; every policy has ``reset(seed=None)`` and
``act(observation, info)`` and sees only what a learned policy sees.
"""

from __future__ import annotations

from typing import Any

from .base import EnvSpec, Policy
from .greedy import GreedyPolicy, RandomPolicy

POLICIES = {"greedy": GreedyPolicy, "random": RandomPolicy}

__all__ = ["POLICIES", "EnvSpec", "GreedyPolicy", "Policy", "RandomPolicy", "make_policy"]


def make_policy(name: str, env=None, spec: EnvSpec | None = None, **kwargs: Any) -> Policy:
    """A policy by name for ``env`` (or for an explicit :class:`EnvSpec`)."""
    if name not in POLICIES:
        raise ValueError(f"policy={name!r} is not one of {sorted(POLICIES)}")
    if spec is None:
        if env is None:
            raise ValueError("make_policy needs env= or spec=")
        spec = EnvSpec.of(env)
    return POLICIES[name](spec, **kwargs)
