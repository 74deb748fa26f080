"""The search network as an RLlib ``RLModule`` (new API stack): the SB3 backend's network.

:class:`SearchPPOModule` is a ``TorchRLModule`` with RLlib's ``ValueFunctionAPI`` (what PPO
needs) that holds :class:`agents.networks.SearchActorCritic` as ``self.net``: the same
features (agent-centred crop of the belief map through a small CNN, a coarse re-centred
global view, position and time beside them) and the same policy and value heads as the
SB3 policy built by :func:`agents.sb3_features.policy_kwargs`. The results of the two
backends can then be compared layer for layer, and the module's parameters carry SB3's
names under ``net.`` (``net.features_extractor.net.*``, ``net.action_net.*``, ...).

It takes our observation as it is: RLlib's default connectors batch the ``Dict``
observation into a dict of tensors (``belief`` (N, nx*ny), ``position`` (N, 2) or, for a
multi-sonar agent, (N, K, 2), ``time`` (N, 1)), which is what the network reads. No
flattening connector is used. (Fallback, should a future RLlib flatten observations
before the module: ``gymnasium.wrappers.FlattenObservation`` on the env and RLlib's default
MLP encoder train too, but then the belief is no longer a map; we do not do that.)

``model_config`` (plain data, stored in RLlib checkpoints):

| key       | meaning                                                                     |
|-----------|-----------------------------------------------------------------------------|
| `nx`      | grid cells east (the belief is flat, so the shape cannot be read from it)   |
| `ny`      | grid cells north                                                            |
| `network` | overrides of :class:`~agents.networks.NetworkSettings` (e.g. `{"crop": 11}`)|

```python
from ray.rllib.core.rl_module.rl_module import RLModuleSpec
spec = RLModuleSpec(module_class=SearchPPOModule, model_config={"nx": 40, "ny": 40})
```

This module imports ray and torch; ``import agents`` does not load it.
"""

from __future__ import annotations

from typing import Any

import torch
from ray.rllib.core.columns import Columns
from ray.rllib.core.rl_module.apis import ValueFunctionAPI
from ray.rllib.core.rl_module.torch import TorchRLModule

from .networks import NetworkSettings, SearchActorCritic

__all__ = ["SearchPPOModule", "network_settings"]


def network_settings(observation_space, action_space, model_config: dict[str, Any]
                     ) -> NetworkSettings:
    """The :class:`NetworkSettings` of a module from its spaces and ``model_config``."""
    overrides = dict(model_config.get("network") or {})
    for key in ("nx", "ny"):
        if model_config.get(key) is not None:
            overrides[key] = int(model_config[key])
    return NetworkSettings.from_space(
        observation_space, n_actions=int(action_space.n), **overrides
    )


class SearchPPOModule(TorchRLModule, ValueFunctionAPI):
    """Actor-critic ``RLModule`` over :class:`agents.networks.SearchActorCritic` (module
    docstring). Outputs the categorical logits as ``action_dist_inputs``; in training, the
    shared features as ``embeddings`` so that the value head does not recompute them (one
    row per sample, also for a dihedral network's 8 frames)."""

    def setup(self) -> None:
        self.settings = network_settings(
            self.observation_space, self.action_space, dict(self.model_config or {})
        )
        self.net = SearchActorCritic(self.settings)
        self.views = len(self.net.features_extractor.net.views)  # 0: no symmetries

    # ------------------------------------------------- embeddings, one row per sample
    # A dihedral network's features have V rows per sample (its V frames, frame-major); the
    # heads average over them. RLlib slices embeddings by sample, so each sample's V rows
    # travel as one row of V times the width, and are unfolded back for the value head.
    def _fold(self, features: torch.Tensor) -> torch.Tensor:
        if not self.views:
            return features
        v = self.views
        return features.reshape(v, -1, features.shape[-1]).transpose(0, 1).reshape(
            features.shape[0] // v, -1)

    def _unfold(self, embeddings: torch.Tensor) -> torch.Tensor:
        if not self.views:
            return embeddings
        v = self.views
        n = embeddings.shape[0]
        return embeddings.reshape(n, v, -1).transpose(0, 1).reshape(v * n, -1)

    # ---------------------------------------------------------------- forward passes
    def _features(self, batch: dict[str, Any]) -> torch.Tensor:
        return self.net.features_extractor(batch[Columns.OBS])

    def _logits(self, features: torch.Tensor) -> torch.Tensor:
        return self.net.action_net(self.net.mlp_extractor.policy_net(features))

    def _forward(self, batch: dict[str, Any], **kwargs: Any) -> dict[str, Any]:
        return {Columns.ACTION_DIST_INPUTS: self._logits(self._features(batch))}

    def _forward_train(self, batch: dict[str, Any], **kwargs: Any) -> dict[str, Any]:
        features = self._features(batch)
        return {
            Columns.ACTION_DIST_INPUTS: self._logits(features),
            Columns.EMBEDDINGS: self._fold(features),
        }

    def compute_values(self, batch: dict[str, Any], embeddings: Any | None = None
                       ) -> torch.Tensor:
        features = self._features(batch) if embeddings is None else self._unfold(embeddings)
        return self.net.value_net(self.net.mlp_extractor.value_net(features)).squeeze(-1)
