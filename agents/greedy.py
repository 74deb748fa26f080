"""Belief-driven baselines: the paper's greedy rule, its travel-discounted variant, random.

``greedy`` (paper §3.1): search the cell of maximum current probability (times the sweep's
detection probability q, the rule Blackwell proved optimal for a stationary target when looks
cost the same). K sonars take K distinct cells: a linear assignment
(:func:`scipy.optimize.linear_sum_assignment`) maximises the summed value of the cells, and,
among the assignments of equal value, minimises the travel.

``greedy-discounted``: the same with each cell's value discounted by the time it takes to
get there, ``p * q * discount ** delay`` (``delay`` in steps of t_i beyond the first: the
moves before the sweep in ``move`` mode, the transit at platform speed in ``cell`` mode with
travel cost), and cells that cannot be swept before the horizon worth nothing. Less myopic:
a slightly less probable cell next door beats a far one that costs many steps of travel.

Getting there in ``move`` mode: among the shortest 8-connected paths to the goal, the one
that sweeps the most belief on the way (every cell entered is swept), by dynamic programming
over the cells on shortest paths; ``path="straight"`` takes the plain diagonal-first step.

Deterministic tie-breaks: cells whose values agree within a relative 1e-6 (the belief is
float32) are tied; among tied goal cells the one with the least travel, then the lowest flat
label N_g (southernmost row, then westernmost column); among tied moves the lowest move index
(stay, N, NE, E, SE, S, SW, W, NW). With K > 1 sonars the assignment is lexicographic
(value, then travel) and otherwise scipy's deterministic choice.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from subsearch_env.grid import MOVES

from .base import TIE_RTOL, EnvSpec, SearchPolicy, TeamView

__all__ = ["DiscountedGreedyPolicy", "GreedyPolicy", "RandomPolicy", "max_mass_move"]

PATHS = ("max-mass", "straight")


def max_mass_move(spec: EnvSpec, belief: np.ndarray, here: int, goal: int) -> int:
    """The first move of the shortest 8-connected path from ``here`` to ``goal`` that sweeps
    the most belief on the way (the goal included); 0 when already there.

    Dynamic programming on the cells that lie on some shortest path (Chebyshev distances
    from ``here`` and to ``goal`` summing to the total), by distance from the goal. Ties: the
    lowest move index.
    """
    hx, hy = spec.xy(here)
    gx, gy = spec.xy(goal)
    d = max(abs(hx - gx), abs(hy - gy))
    if d <= 1:
        return spec.step_towards((hx, hy), (gx, gy))
    # Window of the cells within distance d of both ends (clipped to the grid).
    x0, x1 = max(max(hx, gx) - d, 0), min(min(hx, gx) + d, spec.nx - 1)
    y0, y1 = max(max(hy, gy) - d, 0), min(min(hy, gy) + d, spec.ny - 1)
    xs = np.arange(x0, x1 + 1)
    ys = np.arange(y0, y1 + 1)
    X, Y = np.meshgrid(xs, ys)  # (h, w), rows = y
    to_goal = np.maximum(np.abs(X - gx), np.abs(Y - gy))
    from_here = np.maximum(np.abs(X - hx), np.abs(Y - hy))
    on_path = (to_goal + from_here) == d
    p = belief.reshape(spec.ny, spec.nx)[y0 : y1 + 1, x0 : x1 + 1]
    h, w = p.shape
    V = np.full((h + 2, w + 2), -np.inf)
    inner = V[1:-1, 1:-1]
    level0 = on_path & (to_goal == 0)
    inner[level0] = p[level0]
    for lev in range(1, d):
        best = np.full((h, w), -np.inf)
        for dx, dy in MOVES[1:]:
            np.maximum(best, V[1 + dy : 1 + dy + h, 1 + dx : 1 + dx + w], out=best)
        sel = on_path & (to_goal == lev)
        inner[sel] = p[sel] + best[sel]
    best_move, best_val = 0, -np.inf
    for m, (dx, dy) in enumerate(MOVES):
        mx, my = hx + dx, hy + dy
        if m == 0 or not (x0 <= mx <= x1 and y0 <= my <= y1):
            continue
        if max(abs(mx - gx), abs(my - gy)) != d - 1:
            continue
        val = inner[my - y0, mx - x0]
        if best_move == 0 or val > best_val + abs(best_val) * TIE_RTOL:
            best_move, best_val = m, val
    return best_move


def _tied_best(values: np.ndarray) -> np.ndarray:
    """Boolean mask of the entries tied (within TIE_RTOL) with the maximum."""
    vmax = values.max()
    return values >= vmax - abs(vmax) * TIE_RTOL


class GreedyPolicy(SearchPolicy):
    """The paper's baseline (§3.1): go to and search the most probable cell under the
    current belief (value p * q). See the module docstring for the K-sonar assignment, the
    path in ``move`` mode (``path``) and the deterministic tie-breaks.

    Args:
        spec: the environment's static facts.
        path: ``"max-mass"`` (default) or ``"straight"``: how to walk to the goal in ``move``
            mode (both are shortest paths).
    """

    discount: float = 1.0
    horizon_aware = False

    def __init__(self, spec: EnvSpec, path: str = "max-mass") -> None:
        super().__init__(spec)
        if path not in PATHS:
            raise ValueError(f"path={path!r} is not one of {list(PATHS)}")
        self.path = path
        self._q = np.asarray(spec.q, dtype=np.float64)

    # ------------------------------------------------------------------ values
    def _delay_and_value(self, view: TeamView, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(C,) travel of sonar k to each cell (steps) and the value of sweeping it next."""
        spec = self.spec
        tau = spec.travel_steps(k, int(view.cells[k]))
        value = view.belief * self._q[k]
        if self.discount != 1.0 or self.horizon_aware:
            if spec.action_mode == "move":
                needed = np.maximum(tau, 1.0)  # moves until the sweep (staying: one step)
            else:
                needed = 1.0 + tau  # transit, then the sweep
            delay = needed - 1.0
            value = value * self.discount**delay
            if self.horizon_aware:
                value = np.where(needed <= self.remaining_steps(view) + 1e-6, value, 0.0)
        return tau, value

    def goals(self, view: TeamView) -> np.ndarray:
        """(K,) goal cell of each sonar."""
        K = len(view.cells)
        taus, values = zip(*(self._delay_and_value(view, k) for k in range(K)), strict=True)
        if K == 1:
            tau, value = taus[0], values[0]
            tied = np.flatnonzero(_tied_best(value))
            order = np.lexsort((tied, tau[tied]))  # least travel, then lowest label
            return np.array([tied[order[0]]])
        V = np.stack(values)  # (K, C)
        T = np.stack(taus)
        vmax = V.max()
        unit = vmax * TIE_RTOL if vmax > 0 else 1.0
        q_value = np.floor(V / unit)  # tied values become equal integers
        t_q = np.round(T * 1000.0)  # travel in 1/1000 steps
        weight = K * t_q.max() + 1.0
        _, cols = linear_sum_assignment(-q_value * weight + t_q)
        return cols.astype(np.int64)

    # ------------------------------------------------------------------ decision
    def plan(self, view: TeamView) -> np.ndarray:
        goals = self.goals(view)
        out = np.empty(len(goals), dtype=np.int64)
        for k, (here, goal) in enumerate(zip(view.cells, goals, strict=True)):
            if self.spec.action_mode == "move" and self.path == "max-mass":
                out[k] = max_mass_move(self.spec, view.belief, int(here), int(goal))
            else:
                out[k] = self.to_action(k, int(here), int(goal))
        return out


class DiscountedGreedyPolicy(GreedyPolicy):
    """Greedy on ``p * q * discount ** delay``: each cell's value discounted by the steps
    of travel needed before its sweep, zero for cells that cannot be swept before the
    horizon (module docstring).

    Args:
        spec: the environment's static facts.
        discount: per-step factor in (0, 1]; 1 is the plain greedy rule plus the horizon
            cut-off. Default 0.7, tuned on ``benchmark`` with evaluation seeds 777, 901 and 902
            (300 episodes each, ``move`` mode: 0.6-0.7 gain 1-2 points of success over greedy,
            0.9 nothing, 0.5 can lose). In ``cell`` mode a transit costs under 0.2 t_i per cell
            at the catalog speeds, and the discount changed no episode there. (Scoring a goal
            by the belief swept on the whole path, discounted, did no better.)
        path: as :class:`GreedyPolicy`.
    """

    horizon_aware = True

    def __init__(self, spec: EnvSpec, discount: float = 0.7, path: str = "max-mass") -> None:
        super().__init__(spec, path=path)
        discount = float(discount)
        if not 0.0 < discount <= 1.0:
            raise ValueError(f"discount={discount!r} is outside the allowed range (0, 1]")
        self.discount = discount


class RandomPolicy(SearchPolicy):
    """Uniformly random actions from its own seeded stream: ``move`` mode one of the moves
    that stay on the grid, ``cell`` mode any cell; each sonar independently.

    ``reset(seed)`` restarts the stream (the evaluator seeds it per episode, so random plays
    the same on an episode however the episodes are batched); ``reset()`` continues it.
    """

    def __init__(self, spec: EnvSpec, seed: int | None = None) -> None:
        super().__init__(spec)
        self.rng = np.random.default_rng(seed)

    def _start_episode(self, seed: int | None = None) -> None:
        if seed is not None:
            self.rng = np.random.default_rng(seed)

    def plan(self, view: TeamView) -> np.ndarray:
        K = len(view.cells)
        if self.spec.action_mode == "cell":
            return self.rng.integers(self.spec.n_cells, size=K)
        out = np.empty(K, dtype=np.int64)
        for k in range(K):
            allowed = np.flatnonzero(view.masks[k])
            out[k] = allowed[self.rng.integers(len(allowed))]
        return out
