"""Native batched Gymnasium vector environment over the shared search core."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from .core import check_count
from .gym_env import build_core, info_arrays
from .render import render_frame
from .scenario import Scenario
from .spaces import (
    action_space,
    check_actions,
    check_render_mode,
    elapsed_fraction,
    normalised_positions,
    observation_space,
)


def env_entropy(seed: int | None) -> int:
    """Episode-stream entropy of an env seeded with ``seed``, exactly as SubSearchEnv does."""
    rng, _ = seeding.np_random(seed)
    return int(rng.integers(2**63))


class SubSearchVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` copies of :class:`~subsearch_env.SubSearchEnv` stepped as one batch.

    Spaces, rewards, observations and episode ends are those of ``SubSearchEnv`` (see its
    docstring) with a leading batch axis. Sub-environment ``i`` reset with ``seed=s`` plays
    exactly the episodes of ``SubSearchEnv`` reset with ``seed=s + i``.

    Autoreset: ``autoreset_mode=AutoresetMode.NEXT_STEP`` (default, declared in
    ``metadata``): the step after a sub-environment ends resets it, ignores its action and
    returns its first observation with reward 0 and terminated = truncated = False.
    ``AutoresetMode.SAME_STEP``: it is reset within the step that ended it; the ending
    observation and info are in ``info["final_obs"]`` and ``info["final_info"]``.

    Info: a dict of arrays with Gymnasium's ``_key`` masks; the keys of ``SubSearchEnv``.

    Arguments: ``num_envs``, ``max_episode_steps`` (an extra cap on top of the horizon),
    ``autoreset_mode``, ``render_mode`` (``"rgb_array"``: one frame per sub-environment) and
    every argument of ``SubSearchEnv``.
    """

    metadata = {
        "render_modes": ["rgb_array"],
        "render_fps": 4,
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

    def __init__(
        self,
        num_envs: int = 1,
        scenario: str | Scenario | None = None,
        *,
        max_episode_steps: int | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        render_mode: str | None = None,
        **kwargs: Any,
    ) -> None:
        check_render_mode(render_mode, self.metadata["render_modes"])
        try:
            self.autoreset_mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ValueError(
                f"autoreset_mode={autoreset_mode!r} is not one of "
                f"{[AutoresetMode.NEXT_STEP.value, AutoresetMode.SAME_STEP.value]}"
            ) from None
        if self.autoreset_mode == AutoresetMode.DISABLED:
            raise ValueError("autoreset_mode='Disabled' is not supported")
        self.metadata = {**self.metadata, "autoreset_mode": self.autoreset_mode}
        if max_episode_steps is not None and (
            isinstance(max_episode_steps, bool)
            or not isinstance(max_episode_steps, (int, np.integer))
            or max_episode_steps < 1
        ):
            raise ValueError(f"max_episode_steps={max_episode_steps!r}: expected an integer >= 1")
        self.max_episode_steps = max_episode_steps
        self.num_envs = check_count("num_envs", num_envs, 1, 1_000_000)
        self.core = build_core(scenario, self.num_envs, 1, dict(kwargs))
        self.scenario = self.core.scenario
        self.render_mode = render_mode
        self.single_observation_space = observation_space(self.core)
        self.single_action_space = action_space(self.core)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._done = np.zeros(self.num_envs, dtype=bool)
        self._seeded = False

    # ---------------------------------------------------------------- helpers
    def _obs(self, final: dict[str, np.ndarray] | None = None,
             restarted: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """The batch's observation. ``final``: the observation just before the envs
        ``restarted`` were reset, whose forecast rows of the other envs are still theirs
        (nothing of those envs changed), so only the restarted envs' forecasts are made."""
        c = self.core
        obs = {
            "belief": c.observed_belief(),
            "position": normalised_positions(c)[:, 0],
            "time": elapsed_fraction(c),
            "outside": c.observed_outside(),
        }
        if c.forecast_steps:
            obs["forecast"] = c.observed_forecast_after_reset(
                None if final is None else final["forecast"], restarted)
        return obs

    def _infos(self) -> dict[str, Any]:
        """Per-env infos batched as Gymnasium does (arrays plus ``_key`` masks)."""
        out: dict[str, Any] = info_arrays(self.core)
        mask = np.ones(self.num_envs, dtype=bool)
        for key in list(out):
            out["_" + key] = mask
        return out

    def _reset_envs(self, envs: np.ndarray) -> None:
        if len(envs):
            self.core.reset(envs)

    # ---------------------------------------------------------------- API
    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None):
        super().reset(seed=seed if isinstance(seed, int) else None)
        if seed is None:
            seeds = [None] * self.num_envs
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"seed={seed!r}: expected {self.num_envs} seeds")
        for b, s in enumerate(seeds):
            if s is not None or not self._seeded:
                self.core.seed(b, env_entropy(s))
        self._seeded = True
        self.core.reset(np.arange(self.num_envs))
        self._done[:] = False
        return self._obs(), self._infos()

    def step(self, actions):
        if self.core.episodes[0] is None:
            raise RuntimeError("call reset() before step()")
        a = check_actions(actions, self.core.n_actions, (self.num_envs,))
        restart = np.flatnonzero(self._done) if self.autoreset_mode == AutoresetMode.NEXT_STEP \
            else np.zeros(0, dtype=np.int64)
        rewards, terminated, truncated, _ = self.core.step(a[:, None])
        rewards = rewards[:, 0].astype(np.float64)
        if self.max_episode_steps is not None:
            truncated |= ~terminated & (self.core.steps >= self.max_episode_steps)
        if len(restart):
            self._reset_envs(restart)
            rewards[restart] = 0.0
            terminated[restart] = False
            truncated[restart] = False
        done = terminated | truncated
        final_obs = None
        if self.autoreset_mode == AutoresetMode.SAME_STEP and done.any():
            final_obs, final_info = self._obs(), self._infos()
            self._reset_envs(np.flatnonzero(done))
            infos = self._infos()
            infos["final_obs"], infos["_final_obs"] = final_obs, done.copy()
            infos["final_info"], infos["_final_info"] = final_info, done.copy()
        else:
            infos = self._infos()
        self._done = done
        return self._obs(final_obs, np.flatnonzero(done)), rewards, terminated, truncated, infos

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode=...")
            return None
        return tuple(render_frame(self.core, b) for b in range(self.num_envs))

    def close_extras(self, **kwargs: Any) -> None:
        pass
