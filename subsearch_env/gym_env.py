"""Gymnasium environment: one sonar searching for a lost submersible."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from .core import SearchCore
from .render import render_env
from .scenario import Scenario, load_scenario
from .spaces import (
    action_space,
    check_actions,
    check_render_mode,
    elapsed_fraction,
    observation_space,
)

#: Env keyword arguments that are options of the core, not scenario fields.
CORE_OPTIONS = ("action_mode", "reward_mode", "travel_cost", "equipment", "n_targets",
                "forecast_steps", "threads")


def build_core(scenario, n_envs: int, n_sonars: int, kwargs: dict[str, Any]) -> SearchCore:
    """Split env keyword arguments into core options and scenario overrides."""
    core_kw = {k: kwargs.pop(k) for k in CORE_OPTIONS if k in kwargs}
    scn = load_scenario(scenario, **kwargs)
    return SearchCore(scn, n_envs=n_envs, n_sonars=n_sonars, **core_kw)


def _info_fields(core: SearchCore, sonar: int) -> dict[str, np.ndarray]:
    """The documented ``info`` keys as (B, ...) arrays, some of them views of the state."""
    cells = core.target_cell
    n_found = core.n_found
    info = {
        "elapsed_s": core.time_s,
        "step": core.steps,
        "prob_success": core.prob_success,
        "cost": core.cost[:, sonar],
        "detected": n_found == core.n_targets,
        "n_found": n_found,
        "off_grid": core.off_grid[:, sonar],
        "target_cell": cells if core.n_targets > 1 else cells[:, 0],
    }
    if core.action_mode == "move":
        info["action_mask"] = core.action_masks(sonar)
    return info


def info_arrays(core: SearchCore, sonar: int = 0) -> dict[str, np.ndarray]:
    """The documented ``info`` of every environment (leading axis B), seen from ``sonar``;
    fresh arrays (a later reset must not change an info already returned)."""
    return {k: v.copy() for k, v in _info_fields(core, sonar).items()}


def env_info(core: SearchCore, b: int, sonar: int = 0) -> dict[str, Any]:
    """``info`` of environment ``b`` with Python scalars (the single-environment form):
    the values and key order of :func:`info_arrays` row ``b``, read element by element
    (building the (B,) arrays first cost a third of a single env's step)."""
    n_found = core.n_found.item(b)
    info = {
        "elapsed_s": core.time_s.item(b),
        "step": core.steps.item(b),
        "prob_success": core.prob_success.item(b),
        "cost": core.cost.item(b, sonar),
        "detected": n_found == core.n_targets,
        "n_found": n_found,
        "off_grid": core.off_grid.item(b, sonar),
        "target_cell": (
            core.target_cell[b].copy() if core.n_targets > 1 else core.target_cell.item(b, 0)
        ),
    }
    if core.action_mode == "move":
        info["action_mask"] = core.move_masks[core.sonar_cell.item(b, sonar)].copy()
    return info


class SubSearchEnv(gym.Env):
    """
    ## Description

    A lost, unpowered submersible drifts in the sea; one sonar platform searches a grid of
    cells for it. The target's path is one Monte Carlo draw of the drift model (gravity,
    buoyancy with rho(z) from TEOS-10, quadratic drag, added mass, current and its random
    perturbation), placed before any action; the searcher sees only a Bayesian belief over
    the grid: the paper's time-varying Poisson prior (eq 4-5) with Bayes updates, or a
    particle filter driven by the same drift model (``belief_mode`` of the scenario). Each
    step is one search interval t_i (eq 6): the sonar moves and sweeps a cell; the target is
    found if it is in that cell with the sweep's detection probability q.

    ## Action Space

    ``action_mode="move"`` (default): ``Discrete(9)``.

    | Num | Action                       |
    |-----|------------------------------|
    | 0   | stay and search this cell    |
    | 1   | move north (+y) and search   |
    | 2   | move north-east              |
    | 3   | move east (+x)               |
    | 4   | move south-east              |
    | 5   | move south (-y)              |
    | 6   | move south-west              |
    | 7   | move west (-x)               |
    | 8   | move north-west              |

    A move off the grid leaves the sonar in its cell, which it searches again;
    ``info["off_grid"]`` is then true and ``info["action_mask"]`` marks the moves that stay
    on the grid (for masked policies).

    ``action_mode="cell"``: ``Discrete(nx * ny)``, the flat cell label N_g = ix + nx * iy
    (eq 1) to search next. With ``travel_cost=True`` (default) the transit from the current
    cell at the platform's catalog speed is added to the step's duration.

    ## Observation Space

    ``Dict`` of float32 arrays:

    | Key        | Shape    | Min | Max | Meaning                                             |
    |------------|----------|-----|-----|-----------------------------------------------------|
    | `belief`   | (nx*ny,) | 0   | 1   | probability of the target in each cell              |
    | `position` | (2,)     | 0   | 1   | sonar cell centre (x / width, y / height)           |
    | `time`     | (1,)     | 0   | 1   | fraction of the search window elapsed               |
    | `outside`  | (1,)     | 0   | 1   | probability that the target is off the grid         |
    | `forecast` | (nx*ny,) | 0   | 1   | the belief k steps ahead if no look finds the target |

    ``belief`` and ``outside`` sum to 1: the belief is a probability over the grid and the
    sea around it (the paper's Poisson form, renormalised over the grid, has ``outside``
    0). Its predicted chance of each look, ``belief[cell] * q``, matches the observed
    frequency on the benchmark (``subsearch calibration``). ``forecast`` is present only
    with ``forecast_steps=k > 0``: where the belief will be after k more search intervals
    without a detection, by the searcher's own model (a copy of the filter's particles
    drifted on by the drift model; the Poisson belief's ring prior of that time times its
    relaxed survival map), never the true target. With a strictly increasing sequence of
    n such k (``forecast_steps=(4, 8, 16)``) it is (n, nx*ny), one map per k, each the map
    ``forecast_steps=k`` alone gives. ``time`` tells the time left.

    ``belief`` is indexed by the flat cell label N_g = ix + nx * iy (eq 1), the same labels
    as ``cell`` actions; ``belief.reshape(ny, nx)[iy, ix]`` is cell (ix, iy), rows from the
    south. (Flat because SB3's policies take 1-D vectors or images.)

    ## Rewards

    Finding the target pays ``detection_reward * (1 - d (t - t0) / (horizon - t0))``: more
    the earlier (d, the scenario's ``detection_decay``, is 1; with 0 every find pays alike
    and, with ``cost_weight=0``, the return is the success). Every step costs
    ``cost_weight * C_i * duration / t_i`` with C_i the platform's normalised cost (eq 11).
    ``reward_mode="expected"`` replaces the detection indicator by its probability under
    the belief (belief mass swept times q): the same expectation for a calibrated belief,
    with far less variance. Evaluation should score the true event (``info["detected"]``).

    ## Starting State

    At t = t0 (the first search, eq 6) the sonar is in the cell of ``sonar_start_m``, or of
    the last known position when that is unset; the belief is the prior at t0. Randomised
    scenarios (``benchmark``) draw the last known position, current, initial velocity,
    buoyancy case and the sonar's start (2-4 km from the last known position) per episode.

    ## Episode End

    Terminated when the target is found. Truncated when the time reaches the horizon
    t0 + n t_i (a sweep that would end after it finds nothing); the registered
    ``max_episode_steps`` is the benchmark's n and acts as an extra cap.

    ## Info

    ``elapsed_s`` (time since loss of contact), ``step``, ``prob_success`` (cumulative
    probability of detection under the belief), ``cost`` (so far), ``detected``,
    ``n_found``, ``off_grid``, ``action_mask`` (``move`` mode), and ``target_cell``, the
    true cell of the target (-1 when off the grid): for evaluation only, never observed.

    ## Arguments

    | Argument       | Default       | Meaning                                              |
    |----------------|---------------|------------------------------------------------------|
    | `scenario`     | `"benchmark"` | preset name, path to a TOML file, or a `Scenario`    |
    | `action_mode`  | `"move"`      | `"move"` or `"cell"`                                 |
    | `reward_mode`  | `"sparse"`    | `"sparse"` or `"expected"`                           |
    | `travel_cost`  | `True`        | charge transit time in `cell` mode                   |
    | `forecast_steps` | `0`         | k > 0 adds the `forecast` observation, k steps ahead |
    |                |               | (a sequence of k: one map each, shape (n, nx*ny))    |
    | `equipment`    | scenario's    | catalog key of the sonar's platform (list of one)    |
    | `render_mode`  | `None`        | `"rgb_array"` or `"human"`                           |
    | `threads`      | `None`        | most threads of the kernels (`SUBSEARCH_THREADS`)    |
    | `**overrides`  |               | any `Scenario` field, e.g. `belief_mode="particle"`  |

    ```python
    import gymnasium as gym
    env = gym.make("subsearch_env:subsearch/SubSearch-v1", scenario="paper-drift")
    ```

    ## Version History

    * v1: a calibrated benchmark. The ``benchmark`` preset places each episode's search
      area on the drift forecast (``grid_placement="forecast"``), integrates the drift at
      the search interval for the targets and the filter alike, covers 12 h (24 steps)
      with weaker deep currents, and observes a particle-filter belief
      (``belief_mode="particle"``, lattice-sampled clouds). ``belief`` is now the
      probability of each cell (it sums to 1 - ``outside``) and the new ``outside`` key
      is the belief's probability that the target is off the grid. The Poisson belief
      gains ``poisson_form="ensemble"`` (calibrated by the episode's drift ensemble).
    * v0: initial version.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 4}

    def __init__(
        self,
        scenario: str | Scenario | None = None,
        *,
        render_mode: str | None = None,
        **kwargs: Any,
    ) -> None:
        self.render_mode = check_render_mode(render_mode, self.metadata["render_modes"])
        self.core = build_core(scenario, 1, 1, dict(kwargs))
        self.scenario = self.core.scenario
        self.observation_space = observation_space(self.core)
        self.action_space = action_space(self.core)
        self._seeded = False

    def _obs(self) -> dict[str, np.ndarray]:
        c = self.core
        obs = {
            "belief": c.observed_belief()[0],
            "position": c.cell_xy[c.sonar_cell[0, 0]].copy(),
            "time": elapsed_fraction(c)[0],
            "outside": c.observed_outside()[0],
        }
        if c.forecast_steps:
            obs["forecast"] = c.observed_forecast()[0]
        return obs

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None or not self._seeded:
            self.core.seed(0, int(self.np_random.integers(2**63)))
            self._seeded = True
        self.core.reset([0])
        if self.render_mode == "human":
            self.render()
        return self._obs(), env_info(self.core, 0)

    def step(self, action):
        if self.core.episodes[0] is None:
            raise RuntimeError("call reset() before step()")
        a = check_actions(action, self.core.n_actions, ())
        rewards, terminated, truncated, _ = self.core.step(a.reshape(1, 1))
        if self.render_mode == "human":
            self.render()
        return (
            self._obs(),
            float(rewards[0, 0]),
            bool(terminated[0]),
            bool(truncated[0]),
            env_info(self.core, 0),
        )

    def render(self):
        return render_env(self.core, self.render_mode, self.metadata["render_fps"])

    def close(self) -> None:
        pass
