"""The perfect-information bound: a searcher that knows the target's true path.

**FOR EVALUATION ONLY. THIS POLICY USES HIDDEN INFORMATION.** Every other policy sees only
the observation; ``oracle`` reads the episode's true target trajectory from the env's core
(``core.episodes[index].targets_xy`` at the step times ``episode.times_s``), which no searcher
has. Its success rate is the bound a policy could reach with perfect information about the
target and the same move model and sensor: every evaluation table and plot labels it
"oracle (perfect information, bound)" (:data:`LABEL`) and it is never the reference of a
comparison.

The objective. A look at the target's cell succeeds with probability q, independently per
look (the env's detection uniforms are drawn per step and per sonar), so with N(t) looks on
the target's cell by time t the probability of detection by t is 1 - (1 - q)^N(t). The
oracle maximises the probability of success by the horizon, 1 - (1 - q)^N(H), and among
the plans that do, takes the earliest first interception:

* q < 1: maximise N(H), the number of steps that end with the sonar on the target's cell,
  then minimise the step of the first such look;
* q = 1: every plan with N(H) >= 1 succeeds surely, so minimise the first interception.

In ``move`` mode (9 moves, one cell per step; a move off the grid stays) this is exact by
dynamic programming over (step, cell) on the 9-move graph (:func:`intercept_table`:
C cells x H steps x 9; the value (min(N, cap), -first look) is lexicographic, which the
backward recursion respects because the first look of a path with a hit now is now). Ties:
the lowest move index (stay, N, NE, E, SE, S, SW, W, NW).

``cell`` mode without travel cost: any cell each step, so the oracle sweeps the target's
cell of every step (exact). ``cell`` mode with travel cost: the step's duration depends on
the cell chosen; the oracle takes the target's cell at the end of the step it would take to
get there (a fixed-point iteration), a heuristic, not a proven bound.

K sonars (one target): the looks of different sonars are independent, so the team's
success probability 1 - prod_k (1 - q_k)^N_k is maximised by each sonar maximising its own
N_k, and the team's first interception is the earliest of the sonars' own: each sonar plans
alone (exact). With several targets, sonar k chases target k mod T (a heuristic).

What the bound means per episode (the detection uniforms are shared: a look of any policy at
step i of an episode succeeds when that episode's ``u[i, k] < q``): with q = 1 the oracle's
detection step is at most that of every other policy on every episode; with q < 1 the
oracle's N(H) is at least that of every other policy's path, so its success probability by
the horizon (over the detection draws) is at least theirs on every episode; a lucky look of
another policy can still find a target the oracle misses on one draw.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from subsearch_env.grid import MOVES

from .base import EnvSpec, SearchPolicy, TeamView, env_core

__all__ = ["LABEL", "OraclePolicy", "intercept_table", "plan_value", "target_cells"]

LABEL = "oracle (perfect information, bound)"
"""How every evaluation table and plot names the oracle."""


def move_destinations(nx: int, ny: int) -> np.ndarray:
    """(C, 9) the cell each move leads to (a move off the grid stays)."""
    iy, ix = np.divmod(np.arange(nx * ny), nx)
    x, y = ix[:, None] + MOVES[:, 0], iy[:, None] + MOVES[:, 1]
    off = (x < 0) | (y < 0) | (x >= nx) | (y >= ny)
    return np.where(off, np.arange(nx * ny)[:, None], x + nx * y)


def intercept_table(cells: np.ndarray, nx: int, ny: int, q: float) -> np.ndarray:
    """Backward dynamic programme of the interception (module docstring).

    Args:
        cells: (H + 1,) int the target's cell at the end of step i (index 0: at t0, before
            the first step), -1 off the grid.
        q: the sonar's detection probability per look.

    Returns:
        W: (H + 2, C) int64; ``W[i, c]`` encodes the best value of a plan whose sonar sweeps
        cell c at step i (1..H) and moves optimally after, as
        ``min(N, cap) * (H + 2) + (H + 1 - first)`` (N: looks on the target from step i on,
        first: the step of the first of them; 0 when there is none), cap = 1 if q >= 1
        else H. Row H + 1 is zeros. The best first move from cell c before step i is the
        argmax over the moves m of ``W[i, dest(c, m)]``.
    """
    cells = np.asarray(cells, dtype=np.int64)
    H = len(cells) - 1
    C = nx * ny
    base = H + 2
    cap = 1 if q >= 1.0 else H
    dest = move_destinations(nx, ny)
    W = np.zeros((H + 2, C), dtype=np.int64)
    for i in range(H, 0, -1):
        nxt = W[i + 1][dest].max(axis=1)  # (C,) best continuation from each cell
        W[i] = nxt
        c = int(cells[i])
        if c >= 0 and q > 0.0:
            count = min(int(nxt[c]) // base + 1, cap)
            W[i, c] = count * base + (H + 1 - i)
    return W


def plan_value(value: int, horizon: int) -> tuple[int, int | None]:
    """Decode a :func:`intercept_table` value: (looks on target (capped), first look step)."""
    base = horizon + 2
    n, rest = divmod(int(value), base)
    return n, (horizon + 1 - rest) if n else None


def target_cells(core: Any, b: int = 0, target: int = 0) -> np.ndarray:
    """(H + 1,) the true cell of target ``target`` of environment ``b`` at t0 and at the end
    of each step of t_i (index i: time t0 + i t_i), -1 off the grid. HIDDEN INFORMATION."""
    ep = core.episodes[b]
    xy = np.asarray(ep.targets_xy[target], dtype=np.float64)  # (n_times, 2): 0, t0, ...
    return np.asarray(core.grid.label(xy[1:, 0], xy[1:, 1]), dtype=np.int64)


def _target_cell_at(core: Any, b: int, target: int, t: float) -> int:
    """The target's cell at time t (linear between the trajectory samples, as the core)."""
    ep = core.episodes[b]
    times = np.asarray(ep.times_s, dtype=np.float64)
    xy = np.asarray(ep.targets_xy[target], dtype=np.float64)
    t = min(max(t, times[0]), times[-1])
    x = np.interp(t, times, xy[:, 0])
    y = np.interp(t, times, xy[:, 1])
    return int(core.grid.label(x, y))


class OraclePolicy(SearchPolicy):
    """Perfect-information bound (module docstring). **Uses hidden information: for
    evaluation only; label it "oracle (perfect information, bound)" wherever it is shown.**

    Args:
        spec: the env's static facts.
        env: the SubSearch env it plays (Gymnasium, vector or PettingZoo); the oracle reads
            the true target path of the current episode from ``env.unwrapped.core``.
        index: which sub-environment of a vector env (0 otherwise).
    """

    hidden_information = True
    label = LABEL

    def __init__(self, spec: EnvSpec, env: Any = None, index: int = 0) -> None:
        super().__init__(spec)
        self.core, self.index = env_core(env, index, "policy 'oracle' reads the target's "
                                         "true path")
        self._tables: list[np.ndarray] | None = None
        self._dest = move_destinations(spec.nx, spec.ny)

    def _start_episode(self, seed: int | None = None) -> None:
        self._tables = None

    def _plan_episode(self) -> list[np.ndarray]:
        core, b = self.core, self.index
        T = core.n_targets
        tables = []
        for k in range(self.spec.n_sonars):
            cells = target_cells(core, b, k % T)
            tables.append(intercept_table(cells, self.spec.nx, self.spec.ny, self.spec.q[k]))
        return tables

    def plan(self, view: TeamView) -> np.ndarray:
        K = len(view.cells)
        spec = self.spec
        out = np.zeros(K, dtype=np.int64)
        if spec.action_mode == "cell":
            return self._plan_cells(view)
        if self._tables is None:
            self._tables = self._plan_episode()
        step = int(round(view.time * spec.horizon_steps)) + 1  # the step about to be taken
        if step > spec.horizon_steps:
            return out
        for k in range(K):
            here = int(view.cells[k])
            values = self._tables[k][step][self._dest[here]]
            out[k] = int(np.argmax(values))  # first maximum: the lowest move index
        return out

    def _plan_cells(self, view: TeamView) -> np.ndarray:
        core, b, spec = self.core, self.index, self.spec
        t = float(core.time_s[b])
        out = np.empty(len(view.cells), dtype=np.int64)
        for k, here in enumerate(view.cells.tolist()):
            target = k % core.n_targets
            cell = _target_cell_at(core, b, target, t + spec.step_s)
            if spec.travel_cost:
                for _ in range(8):  # fixed point: the cell at the end of the step it costs
                    if cell < 0:
                        break
                    travel = spec.travel_steps(k, here, np.array([cell]))[0] * spec.step_s
                    again = _target_cell_at(core, b, target, t + spec.step_s + travel)
                    if again == cell:
                        break
                    cell = again
            out[k] = cell if cell >= 0 else here
        return out
