"""Parameter sharing for Stable-Baselines3: every sonar of every team is one ``VecEnv`` slot.

SuperSuit's ``pettingzoo_env_to_vec_env_v1`` used to do this; it is unmaintained. This
adapter runs ``n_teams`` multi-sonar environments (:class:`~subsearch_env.multi.MultiSonarEnv`)
as one batched core (B = ``n_teams`` teams of K sonars) and presents them to SB3 as
``n_teams * K`` sub-environments, slot ``i = b * K + k`` being sonar ``k`` of team ``b``. One
SB3 policy then drives all sonars: each slot's observation is that agent's observation (own
position first), its reward that agent's reward (shared detection reward minus its own cost).

A team's episode ends for all its sonars at once; SB3 gets the first observation of the
team's next episode, with the last one in ``infos[i]["terminal_observation"]`` and
``infos[i]["TimeLimit.truncated"]`` on truncation, as SB3 expects.

Seeding: ``venv.seed(s)`` (SB3 gives slot ``i`` the seed ``s + i``) seeds team ``b`` with the
seed of its first slot, ``s + b * K``; team ``b`` then plays exactly the episodes of
``parallel_env(...).reset(seed=s + b * K)``.

```python
from stable_baselines3 import PPO
from subsearch_env.sb3_multi import ParameterSharingVecEnv
venv = ParameterSharingVecEnv(n_teams=4, n_sonars=4, reward_mode="expected")
PPO("MultiInputPolicy", venv).learn(10_000)
```

This module imports stable-baselines3 (and torch); ``import subsearch_env`` does not load it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from .multi import (
    TeamObserver,
    agent_observation_space,
    build_team_core,
    check_flag,
    check_max_cycles,
)
from .render import render_frame
from .scenario import Scenario
from .spaces import action_space, check_actions, check_render_mode
from .vector import env_entropy

#: Info keys copied into the SB3 info dicts of the slots whose team's episode ended.
INFO_KEYS = ("elapsed_s", "prob_success", "cost", "detected", "n_found")


class ParameterSharingVecEnv(VecEnv):
    """SB3 ``VecEnv`` of ``n_teams * n_sonars`` slots, one per sonar of each team.

    Args:
        n_teams: number of multi-sonar environments stepped as one batch.
        n_sonars: K, sonars per team.
        n_targets: T, targets per team.
        scenario, equipment, target_channels, agent_index, last_moves, max_cycles,
            **kwargs: as :class:`~subsearch_env.multi.MultiSonarEnv` (core options, scenario
            overrides).
        render_mode: ``None`` or ``"rgb_array"`` (``get_images``: slot i shows its team).
    """

    metadata = {"render_modes": ["rgb_array"]}

    def __init__(
        self,
        n_teams: int = 1,
        n_sonars: int = 2,
        n_targets: int = 1,
        scenario: str | Scenario | None = None,
        *,
        equipment: str | list[str] | tuple[str, ...] | None = None,
        target_channels: bool = False,
        agent_index: bool = False,
        last_moves: bool = False,
        max_cycles: int | None = None,
        render_mode: str | None = None,
        **kwargs: Any,
    ) -> None:
        check_render_mode(render_mode, self.metadata["render_modes"])
        target_channels = check_flag("target_channels", target_channels)
        agent_index = check_flag("agent_index", agent_index)
        last_moves = check_flag("last_moves", last_moves)
        self.max_cycles = check_max_cycles(max_cycles)
        self.core = build_team_core(n_teams, n_sonars, n_targets, scenario, equipment, kwargs)
        c = self.core
        self.n_teams, self.n_sonars = c.n_envs, c.n_sonars
        self.render_mode = render_mode
        self._observe = TeamObserver(c, target_channels, agent_index, last_moves)
        self._actions: np.ndarray | None = None
        self._seeded = False
        super().__init__(
            c.n_envs * c.n_sonars,
            agent_observation_space(c, target_channels, agent_index, last_moves),
            action_space(c),
        )

    # ------------------------------------------------------------------ helpers
    def _flat(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        n = self.num_envs
        return {k: v.reshape((n,) + v.shape[2:]) for k, v in obs.items()}

    def _team_info(self, b: int, k: int) -> dict[str, Any]:
        c = self.core
        found = c.found[b]
        return {
            "elapsed_s": float(c.time_s[b]),
            "prob_success": float(c.prob_success[b]),
            "cost": float(c.cost[b, k]),
            "detected": bool(found.all()),
            "n_found": int(found.sum()),
        }

    # ------------------------------------------------------------------ core API
    def reset(self):
        K = self.n_sonars
        for b in range(self.n_teams):
            seed = self._seeds[b * K]
            if seed is not None or not self._seeded:
                self.core.seed(b, env_entropy(seed))
        self._seeded = True
        self.core.reset(np.arange(self.n_teams))
        self.reset_infos = [
            self._team_info(b, k) for b in range(self.n_teams) for k in range(K)
        ]
        self._reset_seeds()
        self._reset_options()
        return self._flat(self._observe())

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions).reshape(self.num_envs)

    def step_wait(self):
        if self.core.episodes[0] is None:
            raise RuntimeError("call reset() before step()")
        c, K = self.core, self.n_sonars
        a = check_actions(self._actions, c.n_actions, (self.num_envs,))
        rewards, terminated, truncated, _ = c.step(a.reshape(self.n_teams, K))
        if self.max_cycles is not None:
            truncated = truncated | (~terminated & (c.steps >= self.max_cycles))
        done = terminated | truncated
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        ended = np.flatnonzero(done)
        final = None
        if len(ended):
            final = self._observe()
            for b in ended:
                time_limit = bool(truncated[b] and not terminated[b])
                for k in range(K):
                    info = self._team_info(b, k)
                    info["terminal_observation"] = {key: v[b, k] for key, v in final.items()}
                    info["TimeLimit.truncated"] = time_limit
                    infos[b * K + k] = info
            c.reset(ended)
        obs = self._flat(self._observe(final, ended))
        return obs, rewards.ravel().astype(np.float32), np.repeat(done, K), infos

    def action_masks(self) -> np.ndarray:
        """(n_teams * K, 9) bool: the moves of each slot's sonar that stay on the grid."""
        if self.core.action_mode != "move":
            return np.ones((self.num_envs, self.core.n_actions), dtype=bool)
        return self.core.move_masks[self.core.sonar_cell.ravel()].astype(bool)

    def close(self) -> None:
        pass

    # ------------------------------------------------------------------ attributes
    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        value = getattr(self, attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        setattr(self, attr_name, value)

    def env_method(
        self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs
    ) -> list[Any]:
        idx = list(self._get_indices(indices))
        if method_name == "action_masks":  # per slot, as sb3-contrib's MaskablePPO expects
            masks = self.action_masks()
            return [masks[i] for i in idx]
        result = getattr(self, method_name)(*method_args, **method_kwargs)
        return [result for _ in idx]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        frames = [render_frame(self.core, b) for b in range(self.n_teams)]
        return [frames[i // self.n_sonars] for i in range(self.num_envs)]
