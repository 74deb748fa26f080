"""PettingZoo multi-sonar environment (parallel and AEC) over the shared search core.

The parallel environment is the core with a batch of one, K sonars and T targets: one
``core.step`` per team step, whatever K and T. :class:`TeamObserver` builds every agent's
observation of B teams at once; the parallel environment (B = 1) and
the parameter-sharing SB3 adapter (:mod:`subsearch_env.sb3_multi`, B teams) both use it.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec

from .core import SearchCore
from .gym_env import build_core
from .render import render_env
from .scenario import Scenario
from .spaces import (
    action_space,
    check_actions,
    check_render_mode,
    elapsed_fraction,
    normalised_positions,
    observation_space,
)

ENV_ID = "subsearch/MultiSonar-v1"
AGENT_PREFIX = "sonar"


def agent_names(n_sonars: int) -> list[str]:
    """``["sonar_0", ..., "sonar_{K-1}"]``."""
    return [f"{AGENT_PREFIX}_{k}" for k in range(n_sonars)]


def position_order(n_sonars: int) -> np.ndarray:
    """(K, K) int64: row k lists the sonars in agent k's ``position`` rows (itself first,
    then the others in index order)."""
    return np.array([[k] + [j for j in range(n_sonars) if j != k] for k in range(n_sonars)])


def check_flag(name: str, value: object) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name}={value!r}: expected true or false")
    return bool(value)


def agent_observation_space(core: SearchCore, target_channels: bool = False,
                            agent_index: bool = False, last_moves: bool = False) -> spaces.Dict:
    """One agent's observation space: the shared spaces with K positions, plus the optional
    (T, nx*ny) ``target_belief``, (K,) ``agent`` and (K, 2) ``last_move``."""
    space = observation_space(core, n_positions=core.n_sonars)
    extra = {}
    if target_channels:
        extra["target_belief"] = spaces.Box(0.0, 1.0, (core.n_targets, core.n_cells), np.float32)
    if agent_index:
        extra["agent"] = spaces.Box(0.0, 1.0, (core.n_sonars,), np.float32)
    if last_moves:
        reach = np.array([core.nx - 1, core.ny - 1], dtype=np.float32)
        extra["last_move"] = spaces.Box(np.tile(-reach, (core.n_sonars, 1)),
                                        np.tile(reach, (core.n_sonars, 1)), dtype=np.float32)
    return spaces.Dict({**space.spaces, **extra}) if extra else space


class TeamObserver:
    """Every agent's observation of every team, float32 arrays with leading axes (B, K).

    Calling it returns ``belief`` (B, K, C): the combined belief (the same for every agent of
    a team); ``position`` (B, K, K, 2): row 0 the agent's own cell centre, then the others'
    by index (normalised as :func:`~subsearch_env.spaces.normalised_positions`); ``time``
    (B, K, 1): as :func:`~subsearch_env.spaces.elapsed_fraction`; with ``target_channels``,
    ``target_belief`` (B, K, T, C): each target's belief, zero once it is found; with
    ``agent_index``, ``agent`` (B, K, K): one-hot of the agent's own index (what lets one
    shared policy give sonars that start in one cell different roles); with ``last_moves``,
    ``last_move`` (B, K, K, 2): each sonar's displacement in the last step, in cells (x
    east, y north; 0 at an episode's start), rows in ``position``'s order (what a memoryless
    policy otherwise has to infer: where each sonar, itself included, is heading).
    Fresh arrays every call; each agent's rows are its own memory.
    """

    def __init__(self, core: SearchCore, target_channels: bool = False,
                 agent_index: bool = False, last_moves: bool = False) -> None:
        self.core = core
        self.target_channels = target_channels
        self.agent_index = agent_index
        self.last_moves = last_moves
        self.order = position_order(core.n_sonars)
        iy, ix = np.divmod(np.arange(core.n_cells), core.nx)
        self._cell_xy = np.stack([(ix + 0.5) / core.nx, (iy + 0.5) / core.ny], axis=1).astype(
            np.float32
        )

    def __call__(self, final: dict[str, np.ndarray] | None = None,
                 restarted: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """``final``: the observation just before the teams ``restarted`` were reset; the
        other teams' forecasts are taken from it (nothing of theirs changed)."""
        c = self.core
        B, K = c.n_envs, c.n_sonars
        belief = np.empty((B, K, c.n_cells), dtype=np.float32)
        belief[:] = c.observed_belief()[:, None, :]  # (the kernel's float32 copy)
        time = np.empty((B, K, 1), dtype=np.float32)
        time[:] = c.elapsed[:, None, :]  # (the step kernel's float32 elapsed fraction)
        outside = np.empty((B, K, 1), dtype=np.float32)
        outside[:] = c.observed_outside()[:, None, :]
        obs = {
            "belief": belief,
            "position": self._cell_xy[c.sonar_cell[:, self.order]],
            "time": time,
            "outside": outside,
        }
        if c.forecast_steps:
            forecast = np.empty((B, K, *c.forecast_shape), dtype=np.float32)
            forecast[:] = c.observed_forecast_after_reset(
                None if final is None else final["forecast"][:, 0], restarted)[:, None]
            obs["forecast"] = forecast
        if self.target_channels:
            per = np.empty((B, K, c.n_targets, c.n_cells), dtype=np.float32)
            per[:] = (c.target_belief * ~c.found[..., None])[:, None]
            obs["target_belief"] = per
        if self.agent_index:
            obs["agent"] = np.broadcast_to(np.eye(K, dtype=np.float32), (B, K, K)).copy()
        if self.last_moves:
            obs["last_move"] = self._last_move()
        return obs

    def _last_move(self) -> np.ndarray:
        """(B, K, K, 2) float32: the cell displacement of each sonar over the last step, from
        the track the step kernel records (row ``steps`` the current cell)."""
        c = self.core
        rows = np.clip(c.steps - 1, 0, c.track.shape[1] - 1)
        prev = c.track[np.arange(c.n_envs), rows]  # (B, K)
        py, px = np.divmod(prev, c.nx)
        cy, cx = np.divmod(c.sonar_cell, c.nx)
        move = np.stack([cx - px, cy - py], axis=-1).astype(np.float32)  # (B, K, 2)
        return move[:, self.order]


def build_team_core(
    n_teams: int,
    n_sonars: int,
    n_targets: int,
    scenario: str | Scenario | None,
    equipment: str | list[str] | tuple[str, ...] | None,
    kwargs: dict[str, Any],
) -> SearchCore:
    """The core of ``n_teams`` multi-sonar environments; ``equipment`` may be one catalog key
    for every sonar; ``kwargs``: core options and scenario overrides (as ``build_core``)."""
    if isinstance(equipment, str) and isinstance(n_sonars, (int, np.integer)) and n_sonars >= 1:
        equipment = [equipment] * int(n_sonars)
    kw = dict(kwargs, n_targets=n_targets)
    if equipment is not None:
        kw["equipment"] = equipment
    return build_core(scenario, n_teams, n_sonars, kw)


def check_max_cycles(value: object) -> int | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"max_cycles={value!r}: expected None or an integer >= 1")
    return int(value)


class MultiSonarEnv(ParallelEnv):
    """
    # MultiSonar

    | Import             | `from subsearch_env import parallel_env` (AEC: `env`)       |
    |--------------------|--------------------------------------------------------------|
    | Registry id        | `subsearch/MultiSonar-v1` (`pettingzoo.make("parallel", id)`) |
    | Actions            | Discrete                                                     |
    | Parallel API       | Yes                                                          |
    | Manual Control     | No                                                           |
    | Agents             | `agents= ['sonar_0', 'sonar_1', ..., 'sonar_{K-1}']`          |
    | Agents             | K = `n_sonars` (default 2)                                   |
    | Action Shape       | () (one integer per agent)                                   |
    | Action Values      | Discrete(9) (`move`) or Discrete(nx*ny) (`cell`)             |
    | Observation Shape  | Dict: `belief` (nx*ny,), `position` (K, 2), `time`, `outside` |
    | Observation Values | [0, 1], float32                                              |
    | State Shape        | (nx*ny + 2K + 1,)                                            |
    | State Values       | [0, 1], float32                                              |

    K sonar platforms search one grid for T lost, unpowered submersibles. It is the
    single-sonar environment (:class:`~subsearch_env.SubSearchEnv`, see its docstring for the
    drift model, the belief and the detection model) with a team: the same core, a batch of
    one environment with K sonars and T targets. With K = 1 and T = 1 it plays exactly the
    episodes of ``SubSearchEnv`` for the same seed.

    Every step all agents act at once (one search interval t_i, eq 6): each sonar moves and
    sweeps a cell. There is one shared belief, updated jointly with every look of the step
    (Bayes with the factor (1 - q_k) of each look; two sonars on one cell are two looks,
    (1 - q)^2). All sonars start in the cell of the last known position.

    ## Agents and equipment

    ``equipment`` gives each sonar its catalog platform (a list of K catalog keys, or one key
    for all); by default every sonar carries the scenario's first equipment entry. Its
    platform sets the sonar's detection probability q (sweep width and speed), its cost and,
    in ``cell`` mode with ``travel_cost``, its transit speed (the step lasts as long as the
    slowest transit of the team).

    ## Action Space

    Per agent, as in ``SubSearchEnv``: ``action_mode="move"`` (default), ``Discrete(9)``:
    0 stay, 1 north (+y), 2 north-east, 3 east (+x), 4 south-east, 5 south, 6 south-west,
    7 west, 8 north-west; a move off the grid leaves the sonar where it is (it searches its
    cell again) and sets ``info["off_grid"]``; ``info["action_mask"]`` (int8, 9) marks the
    moves that stay on the grid. ``action_mode="cell"``: ``Discrete(nx * ny)``, the flat label
    N_g = ix + nx * iy (eq 1) of the next cell to search.

    ## Observation Space

    Per agent, a ``Dict`` of float32 arrays:

    | Key             | Shape      | Min | Max | Meaning                                        |
    |-----------------|------------|-----|-----|------------------------------------------------|
    | `belief`        | (nx*ny,)   | 0   | 1   | combined belief (mean over undetected targets) |
    | `position`      | (K, 2)     | 0   | 1   | cell centres (x/width, y/height), own first    |
    | `time`          | (1,)       | 0   | 1   | fraction of the search window elapsed          |
    | `outside`       | (1,)       | 0   | 1   | belief's probability the target is off the grid|
    | `forecast`      | (nx*ny,)   | 0   | 1   | belief k steps ahead, no detection (optional;  |
    |                 |            |     |     | (n, nx*ny) for a sequence of n k)              |
    | `target_belief` | (T, nx*ny) | 0   | 1   | each target's belief, 0 once found (optional)  |
    | `agent`         | (K,)       | 0   | 1   | one-hot of the agent's own index (optional)    |
    | `last_move`     | (K, 2)     | 1-nx| nx-1| each sonar's last step in cells, own first     |

    ``position`` row 0 is the agent's own sonar, rows 1..K-1 the others in index order.
    ``target_belief`` is present only with ``target_channels=True``, ``agent`` only with
    ``agent_index=True`` (all sonars start in one cell, so without it one shared
    deterministic policy moves them as one), ``last_move`` only with ``last_moves=True``
    (x, y displacement of each sonar over the last step, in cells, 0 at the start; in
    ``move`` mode each is -1, 0 or 1; y is bounded by ny - 1).
    ``belief`` is indexed by N_g = ix + nx * iy; ``reshape(ny, nx)`` gives rows from the
    south. Each target has its own Monte Carlo trajectory and its own filtered belief. With
    the Poisson belief the targets share the prior and the looks, so their beliefs coincide;
    with ``belief_mode="particle"`` each target has its own particle cloud and they differ.
    ``state()`` is the global view: ``belief``, the K positions in index order, ``time``.

    ## Rewards

    Team reward, shared: each target found in the step pays
    ``detection_reward * (1 - d (t - t0) / (horizon - t0))`` to every agent (the earlier the
    more; d is the scenario's ``detection_decay``, 1 by default; ``reward_mode="expected"``
    pays the probability of detection under the belief instead). Individual cost: each
    agent is charged its own platform's ``cost_weight * C_i * duration / t_i`` (eq 11's
    normalised cost).

    ## Starting State

    t = t0; every sonar in the cell of the last known position; the belief is the prior at t0.
    Randomised scenarios (``benchmark``) draw the scenario of each episode.

    ## Episode End

    The episode ends for all agents at once: terminated when every target is found;
    truncated at the horizon t0 + n t_i, or after ``max_cycles`` steps if given. The agents
    then leave ``agents`` (it is empty after the last step).

    ## Info

    Per agent, the keys of ``SubSearchEnv``: ``elapsed_s``, ``step``, ``prob_success``,
    ``cost`` (this agent's, so far), ``detected`` (all targets found), ``n_found``,
    ``off_grid`` (this agent's), ``action_mask`` (``move`` mode, this agent's) and
    ``target_cell`` (true cell(s), -1 off the grid: for evaluation only); plus ``found``,
    (T,) bool, which targets are found.

    ## Arguments

    ```python
    from subsearch_env import parallel_env, env
    par = parallel_env(n_sonars=4, n_targets=2, scenario="benchmark")
    aec = env(n_sonars=4)
    ```

    | Argument          | Default       | Meaning                                               |
    |-------------------|---------------|-------------------------------------------------------|
    | `n_sonars`        | `2`           | K, number of agents                                   |
    | `n_targets`       | `1`           | T, number of lost submersibles                        |
    | `scenario`        | `"benchmark"` | preset name, path to a TOML file, or a `Scenario`     |
    | `equipment`       | scenario's    | catalog key per sonar (list of K), or one key for all |
    | `action_mode`     | `"move"`      | `"move"` or `"cell"`                                  |
    | `reward_mode`     | `"sparse"`    | `"sparse"` or `"expected"`                            |
    | `travel_cost`     | `True`        | charge transit time in `cell` mode                    |
    | `target_channels` | `False`       | add the per-target `target_belief` observation        |
    | `agent_index`     | `False`       | add the one-hot `agent` observation                   |
    | `last_moves`      | `False`       | add the `last_move` observation (every sonar's step)  |
    | `max_cycles`      | `None`        | truncate after this many steps (None: the horizon)    |
    | `render_mode`     | `None`        | `"rgb_array"` or `"human"`                            |
    | `threads`         | `None`        | most threads of the kernels (`SUBSEARCH_THREADS`)     |
    | `**overrides`     |               | any `Scenario` field, e.g. `belief_mode="particle"`   |

    ## Version History

    * v1: the calibrated benchmark of ``SubSearchEnv`` v1 (its version history): a
      forecast-placed search area, a particle-filter belief, the ``outside`` key.
    * v0: initial version.
    """

    metadata = {
        "name": "multisonar_v0",
        "render_modes": ["rgb_array", "human"],
        "render_fps": 4,
        "is_parallelizable": True,
    }

    def __init__(
        self,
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
        self.target_channels = check_flag("target_channels", target_channels)
        self.agent_index = check_flag("agent_index", agent_index)
        self.last_moves = check_flag("last_moves", last_moves)
        self.max_cycles = check_max_cycles(max_cycles)
        self.core = build_team_core(1, n_sonars, n_targets, scenario, equipment, kwargs)
        self.scenario = self.core.scenario
        self.n_sonars = K = self.core.n_sonars
        self.n_targets = self.core.n_targets
        self.render_mode = render_mode
        self.possible_agents = agent_names(K)
        self.agents: list[str] = []
        self._observe = TeamObserver(self.core, self.target_channels, self.agent_index,
                                     self.last_moves)
        self._move = self.core.action_mode == "move"
        self.observation_spaces = {
            a: agent_observation_space(self.core, self.target_channels, self.agent_index,
                                       self.last_moves)
            for a in self.possible_agents
        }
        self.action_spaces = {a: action_space(self.core) for a in self.possible_agents}
        c = self.core
        self.state_space = spaces.Box(0.0, 1.0, (c.n_cells + 2 * K + 1,), np.float32)
        self._np_random: np.random.Generator | None = None
        self._np_random_seed: int | None = None
        self._shown = False

    # ---------------------------------------------------------------- spaces
    def observation_space(self, agent: str) -> spaces.Dict:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Discrete:
        return self.action_spaces[agent]

    @property
    def np_random(self) -> np.random.Generator:
        """The generator seeded by ``reset(seed=...)`` (the episode stream's entropy)."""
        if self._np_random is None:
            self._np_random, self._np_random_seed = seeding.np_random()
        return self._np_random

    # ---------------------------------------------------------------- helpers
    def _observations(self) -> dict[str, dict[str, np.ndarray]]:
        obs = self._observe()
        per_agent = [list(v[0]) for v in obs.values()]  # (iterating makes the views in C)
        keys = list(obs)
        rows = zip(*per_agent, strict=True)
        return {agent: dict(zip(keys, row, strict=True))
                for agent, row in zip(self.possible_agents, rows, strict=True)}

    def _infos(self) -> dict[str, dict[str, Any]]:
        c = self.core
        found = c.found[0]
        flags = found.tolist()
        shared = {
            "elapsed_s": float(c.time_s[0]),
            "step": int(c.steps[0]),
            "prob_success": float(c.prob_success[0]),
            "detected": all(flags),
            "n_found": sum(flags),
            "target_cell": (
                int(c.target_cell[0, 0]) if c.n_targets == 1 else c.target_cell[0].copy()
            ),
            "found": found.copy(),
        }
        cost, off = c.cost[0].tolist(), c.off_grid[0].tolist()
        masks = c.move_masks[c.sonar_cell[0]] if self._move else None
        infos = {}
        for k, agent in enumerate(self.possible_agents):
            info = shared.copy()
            info["cost"], info["off_grid"] = cost[k], off[k]
            if masks is not None:
                info["action_mask"] = masks[k]
            infos[agent] = info
        return infos

    # ---------------------------------------------------------------- API
    def reset(self, seed: int | None = None, options: dict | None = None):
        """Start an episode. ``seed`` restarts the episode stream exactly as
        ``SubSearchEnv.reset(seed=seed)`` does; without it the stream continues."""
        if seed is not None or self._np_random is None:
            self._np_random, self._np_random_seed = seeding.np_random(seed)
            self.core.seed(0, int(self._np_random.integers(2**63)))
        self.core.reset([0])
        self.agents = self.possible_agents[:]
        if self.render_mode == "human":
            self.render()
        return self._observations(), self._infos()

    def step(self, actions: dict[str, Any]):
        if not self.agents:
            raise RuntimeError(
                "no live agents: call reset() before step() (the episode is over or not started)"
            )
        agents = self.possible_agents
        try:
            a = [actions[agent] for agent in agents]
        except KeyError as err:
            raise ValueError(
                f"actions={actions!r}: no action for {err.args[0]!r}; every live agent acts"
            ) from None
        except TypeError:
            raise ValueError(f"actions={actions!r}: expected a dict agent -> action") from None
        if len(actions) != len(agents):
            extra = sorted(set(actions) - set(agents), key=str)
            raise ValueError(f"actions: unknown agents {extra}; agents are {agents}")
        arr = check_actions(a, self.core.n_actions, (self.n_sonars,))
        rewards, terminated, truncated, _ = self.core.step(arr[None])
        term = bool(terminated[0])
        trunc = bool(truncated[0]) or (
            not term and self.max_cycles is not None and self.core.steps[0] >= self.max_cycles
        )
        observations, infos = self._observations(), self._infos()
        rew = dict(zip(agents, rewards[0].tolist(), strict=True))
        terminations = dict.fromkeys(agents, term)
        truncations = dict.fromkeys(agents, trunc)
        if term or trunc:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return observations, rew, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """Global state, float32 (nx*ny + 2K + 1,): belief, positions by index, time."""
        c = self.core
        return np.concatenate(
            [
                c.belief[0].astype(np.float32),
                normalised_positions(c)[0].ravel(),
                elapsed_fraction(c)[0],
            ]
        )

    def render(self):
        frame = render_env(self.core, self.render_mode, self.metadata["render_fps"])
        self._shown |= self.render_mode == "human"
        return frame

    def close(self) -> None:
        if self._shown:
            import matplotlib.pyplot as plt

            plt.close("subsearch-env")
            self._shown = False


def parallel_env(**kwargs: Any) -> MultiSonarEnv:
    """The multi-sonar PettingZoo ``ParallelEnv`` (arguments: see :class:`MultiSonarEnv`)."""
    return MultiSonarEnv(**kwargs)


def env(**kwargs: Any):
    """The AEC version: :func:`parallel_env` under PettingZoo's ``parallel_to_aec`` (agents act
    in turn ``sonar_0`` ... ``sonar_{K-1}``; the team step runs when the last one has acted)."""
    return parallel_to_aec(parallel_env(**kwargs))
