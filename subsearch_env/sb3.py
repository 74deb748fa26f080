"""Stable-Baselines3 ``VecEnv`` over the native batched environment.

SB3 does not accept a Gymnasium ``VectorEnv``; this adapter presents
:class:`~subsearch_env.SubSearchVectorEnv` (run with same-step autoreset) as an SB3
``VecEnv``: ``step_wait`` returns the first observation of the new episode for every
sub-environment that ended, with the last one in ``infos[i]["terminal_observation"]`` and
``infos[i]["TimeLimit.truncated"]`` set on truncation, as SB3 expects.

```python
from stable_baselines3 import PPO
from subsearch_env.sb3 import SB3VecEnv
venv = SB3VecEnv(num_envs=16, scenario="benchmark", reward_mode="expected")
PPO("MultiInputPolicy", venv).learn(10_000)
```
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from .vector import SubSearchVectorEnv

#: Info keys copied into SB3's per-environment info dicts.
INFO_KEYS = ("elapsed_s", "prob_success", "cost", "detected", "n_found")


class SB3VecEnv(VecEnv):
    """SB3 ``VecEnv`` of ``num_envs`` search environments stepped as one batch.

    Args:
        num_envs: number of sub-environments.
        **kwargs: every argument of :class:`~subsearch_env.SubSearchEnv` (scenario, modes,
            scenario overrides).
    """

    def __init__(self, num_envs: int = 8, **kwargs: Any) -> None:
        self.venv = SubSearchVectorEnv(
            num_envs=num_envs, autoreset_mode=AutoresetMode.SAME_STEP, **kwargs
        )
        super().__init__(
            num_envs, self.venv.single_observation_space, self.venv.single_action_space
        )
        self._actions: np.ndarray | None = None

    # ------------------------------------------------------------------ core API
    def reset(self):
        seeds = self._seeds if any(s is not None for s in self._seeds) else None
        obs, infos = self.venv.reset(seed=seeds)
        self.reset_infos = self._split(infos, np.ones(self.num_envs, dtype=bool))
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions).reshape(self.num_envs)

    def step_wait(self):
        obs, rewards, terminated, truncated, info = self.venv.step(self._actions)
        dones = terminated | truncated
        infos = self._split(info.get("final_info", info), dones)
        if dones.any():
            final = info["final_obs"]
            for i in np.flatnonzero(dones):
                infos[i]["terminal_observation"] = {k: v[i] for k, v in final.items()}
                infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        return obs, rewards.astype(np.float32), dones, infos

    def _split(self, info: dict[str, Any], rows: np.ndarray) -> list[dict[str, Any]]:
        """Per-environment info dicts; the documented keys for the rows that ended."""
        out: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        for i in np.flatnonzero(rows):
            out[i] = {k: info[k][i].item() for k in INFO_KEYS}
        return out

    def action_masks(self) -> np.ndarray:
        """(num_envs, n_actions) bool: the allowed actions of each sub-environment (``move``
        mode: the moves that stay on the grid; ``cell`` mode: all), for sb3-contrib's
        ``MaskablePPO``."""
        core = self.venv.core
        if core.action_mode != "move":
            return np.ones((self.num_envs, core.n_actions), dtype=bool)
        return core.action_masks(0).astype(bool)

    def close(self) -> None:
        self.venv.close()

    # ------------------------------------------------------------------ attributes
    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        # Called by VecEnv.__init__ for render_mode before our own state exists.
        # action_masks: ours (sb3-contrib asks get_attr whether masking is supported).
        value = self.action_masks if attr_name == "action_masks" else getattr(self.venv,
                                                                               attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        setattr(self.venv, attr_name, value)

    def env_method(
        self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs
    ) -> list[Any]:
        idx = list(self._get_indices(indices))
        if method_name == "action_masks":  # per sub-environment, as MaskablePPO expects
            masks = self.action_masks()
            return [masks[i] for i in idx]
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [result for _ in idx]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        frames = self.venv.render()
        return list(frames) if frames is not None else [None] * self.num_envs
