"""The policy protocol, what every policy may know about the environment, and the shared
machinery of the hand-made policies.

What a policy sees. A learned policy gets the observation (``belief``, ``position``, ``time``)
and the documented ``info`` keys. The policies here act on the observation alone: ``info`` is
accepted for the protocol but never read (the on-grid moves of ``info["action_mask"]`` follow
from the sonar's cell and the grid and are recomputed), so ``info["target_cell"]`` (the true
cell, for evaluation only) cannot leak into a decision.
Static facts of the environment (grid shape, cell size, action mode, step duration, horizon,
each sonar's catalog sweep width and speed and the detection probability q of one sweep that
follows from them) come in an :class:`EnvSpec` built from the env once, before any episode.

Calling conventions (both handled by :meth:`SearchPolicy.act`):

* Gymnasium (:class:`~subsearch_env.SubSearchEnv`): ``act(observation, info) -> int``.
* PettingZoo (:func:`~subsearch_env.parallel_env`): ``act(observations, infos) -> actions``,
  the three being dicts keyed by agent name; the team is planned jointly (every agent's
  observation holds every sonar's position, so a decentralised team computing the same plan
  from its own observation would act the same).

A single-agent observation whose ``position`` is (K, 2) (one PettingZoo agent's view, its own
row first) is planned for the whole team and answered with the observer's own action.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, Protocol, runtime_checkable

import numpy as np

from subsearch_env.grid import MOVES

__all__ = ["EnvSpec", "Policy", "SearchPolicy", "TeamView"]

#: Relative tolerance under which two cell values count as tied (the belief is float32).
TIE_RTOL = 1e-6


@runtime_checkable
class Policy(Protocol):
    """A searcher: ``reset`` at the start of an episode, then ``act`` on each observation.

    Policies see only what a learned policy sees: the observation and the documented
    ``info`` keys, never ``info["target_cell"]``.
    """

    def reset(self, seed: int | None = None) -> None: ...

    def act(self, observation: dict[str, Any], info: dict[str, Any]) -> Any: ...


@dataclass(frozen=True)
class EnvSpec:
    """Static facts of the environment a policy plays (never the state, never the target).

    Attributes:
        nx, ny: grid shape (cells east, north); flat label N_g = ix + nx * iy (eq 1).
        action_mode: ``"move"`` (9 moves, :data:`~subsearch_env.grid.MOVES`) or ``"cell"``.
        n_sonars: K.
        cell_size_m: G_s.
        step_s: t_i, the duration of one search interval (one step without transit).
        t0_s: time of the first search.
        horizon_steps: n; the search window is [t0, t0 + n t_i].
        travel_cost: ``cell`` mode: transit at platform speed adds to a step's duration.
        sweep_width_m: (K,) catalog sweep width W of each sonar's sensor.
        speed_ms: (K,) catalog survey/transit speed of each sonar's platform.
        q: (K,) detection probability of one sweep of a cell (from W, speed, t_i, G_s and the
            scenario's detection model: static, as the sensor is).
        agents: PettingZoo agent names in sonar-index order (empty for Gymnasium envs).
    """

    nx: int
    ny: int
    action_mode: str = "move"
    n_sonars: int = 1
    cell_size_m: float = 300.0
    step_s: float = 1800.0
    t0_s: float = 1200.0
    horizon_steps: int = 10
    travel_cost: bool = True
    sweep_width_m: tuple[float, ...] = (400.0,)
    speed_ms: tuple[float, ...] = (2.0,)
    q: tuple[float, ...] = (1.0,)
    agents: tuple[str, ...] = field(default=())

    @classmethod
    def of(cls, env) -> EnvSpec:
        """Read the static facts from a SubSearch env: Gymnasium (wrapped or not), the native
        vector env, or the PettingZoo parallel env."""
        core = getattr(env, "unwrapped", env).core
        from subsearch_env.sensors import load_catalog

        catalog = load_catalog()
        s = core.scenario
        return cls(
            nx=int(core.nx),
            ny=int(core.ny),
            action_mode=core.action_mode,
            n_sonars=int(core.n_sonars),
            cell_size_m=float(s.cell_size_m),
            step_s=float(s.step_s),
            t0_s=float(s.t0_s),
            horizon_steps=int(s.horizon_steps),
            travel_cost=bool(core.travel_cost),
            sweep_width_m=tuple(float(catalog[k].sweep_width_m) for k in core.equipment),
            speed_ms=tuple(float(v) for v in core.speed_ms),
            q=tuple(float(v) for v in core.q),
            agents=tuple(getattr(getattr(env, "unwrapped", env), "possible_agents", ())),
        )

    # ------------------------------------------------------------------ geometry
    @property
    def n_cells(self) -> int:
        return self.nx * self.ny

    @property
    def horizon_s(self) -> float:
        return self.t0_s + self.horizon_steps * self.step_s

    @cached_property
    def cell_ix(self) -> np.ndarray:
        """(C,) column ix of every flat label."""
        return np.arange(self.n_cells) % self.nx

    @cached_property
    def cell_iy(self) -> np.ndarray:
        """(C,) row iy of every flat label."""
        return np.arange(self.n_cells) // self.nx

    def label(self, ix: int, iy: int) -> int:
        return int(ix) + self.nx * int(iy)

    def xy(self, label: int) -> tuple[int, int]:
        return int(label) % self.nx, int(label) // self.nx

    def on_grid(self, ix, iy):
        return (ix >= 0) & (iy >= 0) & (ix < self.nx) & (iy < self.ny)

    def spacing_cells(self, k: int = 0) -> int:
        """IAMSAR track spacing S of sonar ``k`` in cells: S = W (coverage C = W / S = 1),
        rounded down to whole cells (no gap between tracks), at least 1."""
        return max(1, int(math.floor(self.sweep_width_m[k] / self.cell_size_m + 1e-9)))

    def cell_of(self, position: np.ndarray) -> tuple[int, int]:
        """(ix, iy) of a normalised sonar position (cell centre) from the observation."""
        ix = min(max(int(position[0] * self.nx), 0), self.nx - 1)
        iy = min(max(int(position[1] * self.ny), 0), self.ny - 1)
        return ix, iy

    def travel_steps(self, k: int, here: int, cells: np.ndarray | None = None) -> np.ndarray:
        """Travel time of sonar ``k`` from cell ``here`` to each cell, in steps of t_i, before
        its sweep starts: ``move`` mode the Chebyshev distance (moves, one per step, every cell
        on the way swept too); ``cell`` mode with travel cost the straight transit at the
        platform's speed over t_i; ``cell`` mode without it 0."""
        ix = self.cell_ix if cells is None else self.cell_ix[cells]
        iy = self.cell_iy if cells is None else self.cell_iy[cells]
        hx, hy = self.xy(here)
        dx, dy = np.abs(ix - hx), np.abs(iy - hy)
        if self.action_mode == "move":
            return np.maximum(dx, dy).astype(np.float64)
        if not self.travel_cost:
            return np.zeros(dx.shape)
        return np.hypot(dx, dy) * self.cell_size_m / self.speed_ms[k] / self.step_s

    def step_towards(self, here: tuple[int, int], goal: tuple[int, int]) -> int:
        """The ``move`` action of the straight shortest (8-connected) path from ``here`` to
        ``goal`` (diagonal first); 0 (stay and search) when already there."""
        dx = int(np.sign(goal[0] - here[0]))
        dy = int(np.sign(goal[1] - here[1]))
        return int(np.flatnonzero((MOVES[:, 0] == dx) & (MOVES[:, 1] == dy))[0])

    def action_for(self, here: tuple[int, int], goal: tuple[int, int]) -> int:
        """The action that heads for (``move``) or picks (``cell``) the goal cell."""
        if self.action_mode == "cell":
            return goal[0] + self.nx * goal[1]
        return self.step_towards(here, goal)

    def move_mask(self, here: int) -> np.ndarray:
        """(9,) int8: the moves from cell ``here`` that stay on the grid."""
        hx, hy = self.xy(here)
        return self.on_grid(hx + MOVES[:, 0], hy + MOVES[:, 1]).astype(np.int8)


@dataclass
class TeamView:
    """What one decision sees, for the whole team, in sonar-index order.

    Attributes:
        belief: (C,) float64 belief, flat labels.
        cells: (K,) int64 current cell label of each sonar.
        time: elapsed fraction of the search window, in [0, 1].
        masks: (K, 9) int8 on-grid moves (``move`` mode) or ``None``.
    """

    belief: np.ndarray
    cells: np.ndarray
    time: float
    masks: np.ndarray | None


def _cells_from_positions(spec: EnvSpec, positions: np.ndarray) -> np.ndarray:
    """(K,) flat labels of normalised cell-centre positions ((2,) or (K, 2))."""
    pos = np.asarray(positions, dtype=np.float64)
    if pos.shape == (2,):  # the common single-sonar case, without array overhead
        ix = min(max(int(pos[0] * spec.nx), 0), spec.nx - 1)
        iy = min(max(int(pos[1] * spec.ny), 0), spec.ny - 1)
        return np.array([ix + spec.nx * iy], dtype=np.int64)
    return cells_of_positions(pos.reshape(-1, 2), spec.nx, spec.ny)


def cells_of_positions(positions: np.ndarray, nx: int, ny: int) -> np.ndarray:
    """(N,) int64 flat labels (``ix + nx * iy``) of (N, 2) normalised cell-centre positions
    on an ``nx`` x ``ny`` grid."""
    pos = np.asarray(positions, dtype=np.float64)
    ix = np.clip(np.floor(pos[:, 0] * nx), 0, nx - 1).astype(np.int64)
    iy = np.clip(np.floor(pos[:, 1] * ny), 0, ny - 1).astype(np.int64)
    return ix + nx * iy


def env_core(env: Any, index: int, why: str) -> tuple[Any, int]:
    """The core of the SubSearch env (Gymnasium, vector or PettingZoo) a policy that reads
    the env plays, and the checked sub-environment ``index``; ``why`` says what the policy
    reads, for the error when ``env`` is missing."""
    if env is None:
        raise ValueError(f"{why}: pass env=")
    core = getattr(env, "unwrapped", env).core
    if not 0 <= int(index) < core.n_envs:
        raise ValueError(f"index={index!r} is outside [0, {core.n_envs - 1}]")
    return core, int(index)


class SearchPolicy:
    """Base of the hand-made policies: turns observations into a :class:`TeamView`, asks
    :meth:`plan` for the team's K actions, and returns them in the caller's form.

    Subclasses implement :meth:`plan` (and :meth:`_start_episode` if they keep a plan). A new
    episode starts at :meth:`reset`, and also when the observed time falls back to 0 (so a
    caller that forgets ``reset`` between episodes is still served correctly).
    """

    def __init__(self, spec: EnvSpec) -> None:
        self.spec = spec
        self._last_time = -1.0

    # ---------------------------------------------------------------- protocol
    def reset(self, seed: int | None = None) -> None:
        self._last_time = -1.0
        self._start_episode(seed)

    def act(self, observation: dict[str, Any], info: dict[str, Any] | None = None) -> Any:
        """The action (Gymnasium: an int) or the team's actions (PettingZoo: a dict agent ->
        int) for this observation; ``info`` is not read (module docstring)."""
        if "belief" in observation:  # one agent's observation
            pos = np.asarray(observation["position"])
            view = self._view(observation, _cells_from_positions(self.spec, pos))
            return int(self._decide(view)[0])
        agents = self._agent_order(observation)
        first = observation[agents[0]]
        cells = np.concatenate(
            [_cells_from_positions(self.spec, np.asarray(observation[a]["position"]))[:1]
             for a in agents]
        )
        view = self._view(first, cells)
        actions = self._decide(view)
        return {a: int(actions[k]) for k, a in enumerate(agents) if a in observation}

    # ---------------------------------------------------------------- to implement
    def plan(self, view: TeamView) -> np.ndarray:
        """(K,) int64 actions of the team, in sonar-index order."""
        raise NotImplementedError

    def _start_episode(self, seed: int | None = None) -> None:
        pass

    # ---------------------------------------------------------------- helpers
    def _agent_order(self, observation: dict[str, Any]) -> list[str]:
        if self.spec.agents and set(observation) <= set(self.spec.agents):
            return [a for a in self.spec.agents if a in observation]
        return list(observation)

    def _view(self, obs: dict[str, Any], cells: np.ndarray) -> TeamView:
        time = float(np.asarray(obs["time"]).reshape(-1)[0])
        # The moves that stay on the grid follow from the cells and the (static) grid: the
        # values of info["action_mask"], recomputed so that every sonar of a team has them.
        mask_arr = (
            np.stack([self.spec.move_mask(int(c)) for c in cells])
            if self.spec.action_mode == "move"
            else None
        )
        return TeamView(
            belief=np.asarray(obs["belief"], dtype=np.float64).reshape(-1),
            cells=cells.astype(np.int64),
            time=time,
            masks=mask_arr,
        )

    def _decide(self, view: TeamView) -> np.ndarray:
        if view.time <= 0.0 and self._last_time > 0.0:
            self._start_episode(None)
        self._last_time = view.time
        return np.asarray(self.plan(view), dtype=np.int64).reshape(-1)

    def remaining_steps(self, view: TeamView) -> float:
        """Steps of t_i left in the search window (from the observed time fraction)."""
        return max(0.0, (1.0 - view.time) * self.spec.horizon_steps)

    def to_action(self, k: int, here: int, goal: int) -> int:
        """Sonar ``k``'s action towards ``goal``: the straight step (``move``) or the cell."""
        if self.spec.action_mode == "cell":
            return int(goal)
        return self.spec.step_towards(self.spec.xy(here), self.spec.xy(goal))
