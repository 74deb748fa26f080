"""Stable-Baselines3 wrapper of :class:`agents.networks.SearchFeatures`.

```python
from stable_baselines3 import PPO
from agents.sb3_features import SearchFeaturesExtractor, policy_kwargs
model = PPO("MultiInputPolicy", venv, policy_kwargs=policy_kwargs(venv, crop=15))
```

The features module is held as ``.net``, so an SB3 policy's parameters are named
``features_extractor.net.*`` (with ``share_features_extractor=True``, SB3's default for PPO) and
load into :class:`agents.networks.SearchActorCritic` unchanged. This module imports SB3;
:mod:`agents.networks` does not.
"""

from __future__ import annotations

from typing import Any

import torch
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

from .networks import ACTIVATIONS, NetworkSettings, SearchFeatures

__all__ = ["SearchFeaturesExtractor", "policy_kwargs", "settings_for"]


class SearchFeaturesExtractor(BaseFeaturesExtractor):
    """``features_extractor_class`` for SB3: ``features_extractor_kwargs={"settings":
    settings.to_dict()}`` (a dict, so SB3's saved ``policy_kwargs`` stay plain data)."""

    def __init__(self, observation_space: spaces.Dict, settings: dict[str, Any]) -> None:
        s = NetworkSettings.from_dict(settings)
        super().__init__(observation_space, features_dim=s.features_dim)
        self.net = SearchFeatures(s)

    def forward(self, observations: dict[str, torch.Tensor]) -> torch.Tensor:
        return self.net(observations)


def settings_for(venv, **overrides: Any) -> NetworkSettings:
    """:class:`NetworkSettings` for an SB3 ``VecEnv`` of ours (grid shape read from its
    core: ``venv.venv.core`` for :class:`~subsearch_env.sb3.SB3VecEnv`, ``venv.core`` for the
    parameter-sharing adapter)."""
    core = getattr(venv, "core", None) or venv.venv.core
    return NetworkSettings.from_space(
        venv.observation_space, n_actions=int(venv.action_space.n),
        nx=int(core.nx), ny=int(core.ny), **overrides,
    )


def policy_kwargs(venv=None, settings: NetworkSettings | None = None,
                  **overrides: Any) -> dict[str, Any]:
    """SB3 ``policy_kwargs`` for our network: the extractor, its settings, and heads
    (``net_arch``, ``activation_fn``) from the same settings."""
    s = settings if settings is not None else settings_for(venv, **overrides)
    return {
        "features_extractor_class": SearchFeaturesExtractor,
        "features_extractor_kwargs": {"settings": s.to_dict()},
        "net_arch": {"pi": list(s.pi_hidden), "vf": list(s.vf_hidden)},
        "activation_fn": ACTIVATIONS[s.activation],
        "share_features_extractor": True,
    }
