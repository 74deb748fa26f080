"""subsearch-env: reinforcement-learning environments for the search for a lost submersible.

``import subsearch_env`` registers the Gymnasium id ``subsearch/SubSearch-v0`` (with a native
``vector_entry_point``). The library's public names:

- :class:`Scenario`, :func:`load_scenario`, :func:`list_scenarios`: model parameters.
- :class:`SubSearchEnv`: the Gymnasium single-sonar environment.
- :class:`SubSearchVectorEnv`: its native batched vector environment.
- ``subsearch_env.sb3.SB3VecEnv``: a Stable-Baselines3 ``VecEnv`` (imports torch; not loaded
  here).
"""

from gymnasium.envs.registration import register, registry

from .env import SubSearchEnv
from .scenario import Scenario, list_scenarios, load_scenario
from .vector import SubSearchVectorEnv

__version__ = "0.1.0"

__all__ = [
    "Scenario",
    "SubSearchEnv",
    "SubSearchVectorEnv",
    "list_scenarios",
    "load_scenario",
]

ENV_ID = "subsearch/SubSearch-v0"

if ENV_ID not in registry:
    register(
        id=ENV_ID,
        entry_point="subsearch_env.env:SubSearchEnv",
        vector_entry_point="subsearch_env.vector:SubSearchVectorEnv",
        # The benchmark's horizon n; every step lasts at least t_i, so an episode of the
        # default scenario never reaches it before the env truncates itself at the horizon.
        max_episode_steps=load_scenario("benchmark").horizon_steps,
    )
