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

A dihedral network (``symmetries="dihedral"``) needs heads that average its 8 frames:
:func:`policy_class` gives the SB3 policy class for the settings (``"MultiInputPolicy"``,
or :class:`SymmetricPolicy` / :class:`SymmetricMaskablePolicy`, whose parameters are named
as SB3's own).
"""

from __future__ import annotations

from typing import Any

import torch
from gymnasium import spaces
from sb3_contrib.common.maskable.policies import MaskableMultiInputActorCriticPolicy
from stable_baselines3.common.policies import MultiInputActorCriticPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

from .networks import ACTIVATIONS, NetworkSettings, SearchFeatures, symmetric_heads

__all__ = ["SearchFeaturesExtractor", "SymmetricMaskablePolicy", "SymmetricPolicy",
           "policy_class", "policy_kwargs", "settings_for"]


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


class _SymmetricHeads:
    """Mixin for an SB3 actor-critic policy over a dihedral :class:`SearchFeaturesExtractor`:
    after SB3 builds (and initialises) the heads, they become
    :class:`~agents.networks.ViewMean` heads with the same parameters, and the optimizer is
    made again over them."""

    def _build(self, lr_schedule) -> None:
        super()._build(lr_schedule)
        settings = self.features_extractor.net.settings
        self.action_net, self.value_net = symmetric_heads(settings, self.action_net,
                                                          self.value_net)
        self.optimizer = self.optimizer_class(self.parameters(), lr=lr_schedule(1),
                                              **self.optimizer_kwargs)


class SymmetricPolicy(_SymmetricHeads, MultiInputActorCriticPolicy):
    """SB3 PPO's ``MultiInputPolicy`` for a dihedral network."""


class SymmetricMaskablePolicy(_SymmetricHeads, MaskableMultiInputActorCriticPolicy):
    """sb3-contrib MaskablePPO's ``MultiInputPolicy`` for a dihedral network."""


def policy_class(settings: NetworkSettings, maskable: bool):
    """The SB3 policy (class or name) for a network of ``settings``."""
    if settings.symmetries == "none":
        return "MultiInputPolicy"
    return SymmetricMaskablePolicy if maskable else SymmetricPolicy
