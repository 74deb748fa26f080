"""subsearch-env: reinforcement-learning environments for the search for a lost submersible.

``import subsearch_env`` registers the Gymnasium id ``subsearch/SubSearch-v1`` (with a native
``vector_entry_point``) and the PettingZoo id ``subsearch/MultiSonar-v1`` in PettingZoo's
registry (``pettingzoo.make("parallel", "subsearch/MultiSonar-v1")``, or ``"aec"``; PettingZoo
has no ``"module:id"`` auto-import, so import ``subsearch_env`` first). The library's public
names:

- :class:`Scenario`, :func:`load_scenario`, :func:`list_scenarios`: model parameters.
- :class:`SubSearchEnv`: the Gymnasium single-sonar environment.
- :class:`SubSearchVectorEnv`: its native batched vector environment.
- :func:`simulate`, :class:`Trajectories`: the Monte Carlo drift in one call
  (:mod:`subsearch_env.drift`).
- :func:`parallel_env`, :func:`env`: the PettingZoo multi-sonar environment (parallel and
  AEC), :class:`~subsearch_env.multi.MultiSonarEnv`. (The Gymnasium environment's module
  is ``subsearch_env.gym_env``, so that ``subsearch_env.env`` is the AEC factory alone.)
- ``subsearch_env.sb3.SB3VecEnv``: a Stable-Baselines3 ``VecEnv`` (imports torch; not loaded
  here); ``subsearch_env.sb3_multi.ParameterSharingVecEnv``: the K sonars as SB3 sub-envs
  (one shared policy; also not loaded here).

Threads: importing the package makes numba prefer its TBB threading layer (then
``workqueue``) unless the user chose one, and ``SUBSEARCH_THREADS`` caps the kernels'
threads; see :mod:`subsearch_env.threads`.
"""

from . import threads as _threads

_threads.configure()  # before any parallel kernel runs: numba's threading layer (threads.py)

import pettingzoo  # noqa: E402
from gymnasium.envs.registration import register, registry  # noqa: E402

from .drift import Trajectories, simulate  # noqa: E402
from .gym_env import SubSearchEnv  # noqa: E402
from .multi import ENV_ID as MULTI_ENV_ID  # noqa: E402
from .multi import env, parallel_env  # noqa: E402
from .scenario import Scenario, list_scenarios, load_scenario  # noqa: E402
from .vector import SubSearchVectorEnv  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "Scenario",
    "SubSearchEnv",
    "SubSearchVectorEnv",
    "Trajectories",
    "env",
    "list_scenarios",
    "load_scenario",
    "parallel_env",
    "simulate",
]

ENV_ID = "subsearch/SubSearch-v1"

if ENV_ID not in registry:
    register(
        id=ENV_ID,
        entry_point="subsearch_env.gym_env:SubSearchEnv",
        vector_entry_point="subsearch_env.vector:SubSearchVectorEnv",
        # The benchmark's horizon n; every step lasts at least t_i, so an episode of the
        # default scenario never reaches it before the env truncates itself at the horizon.
        max_episode_steps=load_scenario("benchmark").horizon_steps,
    )

# PettingZoo's registry (recent versions: `pettingzoo.register`; older ones have none: skip).
if hasattr(pettingzoo, "register"):
    if MULTI_ENV_ID not in pettingzoo.parallel_registry:
        pettingzoo.register(
            "parallel", MULTI_ENV_ID, entry_point="subsearch_env.multi:parallel_env"
        )
    if MULTI_ENV_ID not in pettingzoo.aec_registry:
        pettingzoo.register("aec", MULTI_ENV_ID, entry_point="subsearch_env.multi:env")
