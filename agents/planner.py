"""A non-myopic searcher on the searchers' own model: beam search over whole paths.

In this search problem the only observation that lets an episode go on is "not found yet".
A policy that sees only the belief therefore follows, in every episode that continues, one
path fixed in advance: the best such policy is the best **open-loop path** under the
searchers' own prior, and its success rate is the most a belief-based policy can reach on
a calibrated belief (``subsearch calibration``). ``planner`` approximates that path, so it
measures how much room there is above greedy for any policy that sees what PPO sees; the
``oracle`` (perfect information) measures something else.

The objective. With the particle filter's cloud x_j (weights w_j) drifted on by the drift
model to the end of each step i (cells c_j(i)), a path of cells s(1..H) succeeds with
probability ``sum_j w_j (1 - prod_i (1 - q [c_j(i) = s(i)]))``: exact for this cloud,
stationary or drifting, any q. Looks by several sonars multiply in the same way, so K sonars
are planned one after another, sonar k on the weights the paths of sonars 0..k-1 leave
(sequential, a heuristic for the joint plan). With ``rounds`` R > 0, R rounds of coordinate
descent follow: each sonar in turn is planned again on the weights all the others' paths
leave, and its new path kept if the team's value rises (session 13: +1.2 [+0.1, +2.3] pp of
success with R = 2 on 1,000 episodes of seed 777, K = 4, at three beam searches a sonar).

The search. A beam of ``width`` partial paths, expanded by the 9 moves each step (a move
off the grid stays) and kept by value plus a look-ahead ``alpha * q * potential``, the
belief left by the path blurred at 1, 3 and 9 cells (so that paths heading for the mass
are kept while no look has found any yet); at most ``per_cell`` paths per end cell keep
the beam spread. The best path by value (the look-ahead only orders the beam) is played
from the first step; it is replanned only at a new episode (open-loop: module docstring),
or with ``replan_every`` R every R steps, from the belief's cloud then. That changes little
of the planner's own play (session 15, ``scripts/replan_probe.py``: 1,000 episodes of seed
777, K = 4: 78.6% open-loop, 78.5% with R = 4 at 2.6x the time, 79.2% with R = 1 at 8.5x)
but gives each state the move of a plan made there, which a clone of it (``subsearch train
--bc-planner-replan R``) sees.
Each beam search also gives the value of every first move (``beam_search``: the best path
its final beam holds that starts with it), and ``move_values`` those of the plan made at
the current step, which ``subsearch train --bc-soft-labels`` clones instead of the move.
The settings were chosen on seeds 777 (40 episodes, 2026-12-17): width 64 gives the same
value as 256 and 1,024 within 0.05 pp. A step's sums are compiled (numba, plain IEEE sums in a
fixed order, so the same on every machine; session 11): 2.2x faster than the numpy they
replaced, whose look-ahead (``einsum``) summed in another order. Paths of equal value to
1e-16 can then rank the other way: of the 1,000 evaluation episodes, 3 changed with one sonar
and 1 with four (each found 1-5 steps earlier; the success rates are unchanged).

The cloud read at reset is the belief's own state (``env.unwrapped.core``), not the
target: this policy sees no hidden information, but it needs the env (``env=``) to read the
model, and ``belief_mode="particle"``, ``move`` actions and one target.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any, NamedTuple

import numpy as np
from numba import njit
from scipy.ndimage import gaussian_filter1d

from .base import EnvSpec, SearchPolicy, TeamView, env_core
from .oracle import move_destinations

__all__ = ["PLANNER_VERSION", "BeamResult", "PlannerPolicy", "beam_path", "beam_search",
           "path_value"]

PLANNER_VERSION = 2
"""Bumped whenever the plans can change: 1, the numpy beam step; 2, the compiled one
(session 11), which can rank paths of values equal to 1e-16 the other way. Cached teacher
data (``subsearch train --bc-data``) records it and is refused by another version."""

SIGMAS = (1.0, 3.0, 9.0)


def path_value(cells: np.ndarray, weights: np.ndarray, path: np.ndarray, q: float) -> float:
    """Probability that the path finds the target: ``cells`` (H, N) each particle's cell at
    the end of each step (``n_cells`` off the grid), ``weights`` (N,), ``path`` (H,) the
    swept cell of each step."""
    miss = np.ones(len(weights))
    for i, s in enumerate(np.asarray(path).tolist()):
        miss[cells[i] == s] *= 1.0 - q
    return float(np.dot(weights, 1.0 - miss))


@lru_cache(maxsize=8)
def look_ahead_kernel(ny: int, nx: int) -> np.ndarray:
    """(C, C) read-only: row c weighs every cell's mass for the look-ahead of a path ending
    in c, the sum over the :data:`SIGMAS` s of a Gaussian blur of scale s cells (zero off
    the grid, truncated at 4 s) times 2 pi s^2 (so a cell's own mass counts about once at
    every scale). One matrix per grid shape, shared by every planner."""
    k = sum(2 * np.pi * s * s * np.kron(gaussian_filter1d(np.eye(ny), s, axis=0, mode="constant"),
                                        gaussian_filter1d(np.eye(nx), s, axis=0, mode="constant"))
            for s in SIGMAS)
    k.flags.writeable = False
    return k  # symmetric (each blur is): _beam_potential reads its rows as columns


@njit(cache=True, nogil=True)
def _beam_mass(cells_i: np.ndarray, W: np.ndarray, n_cells: int) -> np.ndarray:  # pragma: no cover
    """(B, n_cells + 1): each path's particle weight in each cell (the last: off the grid),
    summed in particle order (``np.bincount``'s order, so the same sums to the bit)."""
    B, N = W.shape
    mass = np.zeros((B, n_cells + 1))
    for b in range(B):
        for j in range(N):
            mass[b, cells_i[j]] += W[b, j]
    return mass


@njit(cache=True, nogil=True)
def _beam_potential(kernel: np.ndarray, d: np.ndarray, mass: np.ndarray,
                    occupied: np.ndarray) -> np.ndarray:  # pragma: no cover
    """(B, 9): ``kernel[d[b, m]] @ mass[b]``, summed over the ``occupied`` cells only (the
    others hold no mass) in their order, reading the symmetric kernel by rows. A fixed order
    of plain IEEE sums: the same on every machine."""
    B, M = d.shape
    out = np.zeros((B, M))
    for b in range(B):
        for c in occupied:
            mb = mass[b, c]
            row = kernel[c]
            for m in range(M):
                out[b, m] += row[d[b, m]] * mb
    return out


@njit(cache=True, nogil=True)
def _beam_miss(W: np.ndarray, parent: np.ndarray, pos: np.ndarray, cells_i: np.ndarray,
               keep: float) -> np.ndarray:  # pragma: no cover
    """The kept paths' particle weights: their parent's, times ``keep`` (1 - q) where the
    particle is in the cell the path sweeps."""
    K, N = len(parent), W.shape[1]
    out = np.empty((K, N))
    for k in range(K):
        p, c = parent[k], pos[k]
        for j in range(N):
            out[k, j] = W[p, j] * keep if cells_i[j] == c else W[p, j]
    return out


def _rank_in_group(groups: np.ndarray) -> np.ndarray:
    """For entries already in priority order: each one's rank among those of its group."""
    order = np.lexsort((np.arange(len(groups)), groups))
    g = groups[order]
    start = np.r_[0, np.flatnonzero(g[1:] != g[:-1]) + 1]
    rank_sorted = np.arange(len(g)) - np.repeat(start, np.diff(np.r_[start, len(g)]))
    rank = np.empty_like(rank_sorted)
    rank[order] = rank_sorted
    return rank


class BeamResult(NamedTuple):
    """What :func:`beam_search` found."""

    moves: np.ndarray
    """(H,) the best path's moves."""
    value: float
    """Its probability of finding the target."""
    first_move_values: np.ndarray
    """(9,) for each first move, the best value among the final beam's paths that start
    with it; -inf for a move whose every path the beam dropped. Its maximum is ``value``
    (H >= 1)."""


def beam_search(
    cells: np.ndarray,
    weights: np.ndarray,
    here: int,
    dest: np.ndarray,
    shape: tuple[int, int],
    q: float,
    width: int = 64,
    per_cell: int = 4,
    alpha: float = 0.1,
) -> BeamResult:
    """Beam search for the path of moves from cell ``here`` that finds the most weight
    (module docstring). ``dest`` (C, 9): the cell each move leads to; ``shape`` (ny, nx).
    Returns the (H,) moves, the path's probability of finding the target and each first
    move's value (:class:`BeamResult`)."""
    ny, nx = shape
    C = ny * nx
    kernel = look_ahead_kernel(ny, nx)
    H, N = cells.shape
    pos = np.array([here], dtype=np.int64)
    W = weights[None, :].astype(np.float64)
    value = np.zeros(1)
    moves = np.zeros((1, 0), dtype=np.int64)
    for i in range(H):
        cells_i = cells[i]
        mass = _beam_mass(cells_i, W, C)  # (B, C + 1)
        d = dest[pos]  # (B, 9)
        total = value[:, None] + q * np.take_along_axis(mass, d, axis=1)
        occupied = np.unique(cells_i)
        potential = _beam_potential(kernel, d, mass, occupied[occupied < C])  # 9 ends only
        key = total + alpha * q * potential
        order = np.argsort(-key, axis=None, kind="stable")
        end = d.ravel()[order]
        order = order[_rank_in_group(end) < per_cell][:width]
        parent, move = np.divmod(order, 9)
        pos = d[parent, move]
        W = _beam_miss(W, parent, pos, cells_i, 1.0 - q)
        value = total.ravel()[order]
        moves = np.concatenate([moves[parent], move[:, None]], axis=1)
    best = int(np.argmax(value))  # first maximum: the beam's order breaks ties
    first = np.full(dest.shape[1], -np.inf)
    if H:
        np.maximum.at(first, moves[:, 0], value)
    return BeamResult(moves[best], float(value[best]), first)


def beam_path(*args: Any, **kwargs: Any) -> tuple[np.ndarray, float]:
    """:func:`beam_search`'s path and its value alone (the same arguments)."""
    found = beam_search(*args, **kwargs)
    return found.moves, found.value


class PlannerPolicy(SearchPolicy):
    """Open-loop beam search on the belief's own particle cloud (module docstring).

    Args:
        spec: the env's static facts.
        env: the SubSearch env it plays (Gymnasium, vector or PettingZoo), whose
            ``unwrapped.core`` holds the belief's particle cloud.
        index: which sub-environment of a vector env (0 otherwise).
        width: paths kept in the beam (>= 1).
        per_cell: most paths kept that end in one cell (>= 1).
        alpha: weight of the look-ahead that orders the beam (>= 0).
        rounds: rounds of coordinate descent on the team's plan after the sequential one
            (>= 0; module docstring); no effect with one sonar.
        replan_every: None (default): the open-loop plan of the episode's start, played to
            the end; R >= 1: a new plan from the belief's cloud every R steps (the remaining
            steps only), so that the move of each state is the plan made from that state
            (the beam search is approximate: a plan made later need not continue the
            first). Costs about H / (2 R) times the planning of one plan an episode.
    """

    needs_env = True

    def __init__(self, spec: EnvSpec, env: Any = None, index: int = 0, width: int = 64,
                 per_cell: int = 4, alpha: float = 0.1, rounds: int = 0,
                 replan_every: int | None = None) -> None:
        super().__init__(spec)
        self.core, index = env_core(env, index, "policy 'planner' reads the belief's "
                                    "particle cloud")
        if not self.core.particle:
            raise ValueError("policy 'planner' needs belief_mode='particle' (the model it "
                             f"plans on); this env has {self.core.scenario.belief_mode!r}")
        if spec.action_mode != "move":
            raise ValueError(f"policy 'planner' plays action_mode='move', not "
                             f"{spec.action_mode!r}")
        if self.core.n_targets != 1:
            raise ValueError(f"policy 'planner' plans for one target, not "
                             f"n_targets={self.core.n_targets}")
        counts = [("width", width, 1), ("per_cell", per_cell, 1), ("rounds", rounds, 0)]
        if replan_every is not None:  # (None: plan once an episode)
            counts.append(("replan_every", replan_every, 1))
        for name, v, lo in counts:
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
                raise ValueError(f"{name}={v!r} is outside the allowed range [{lo}, inf)")
        if not (isinstance(alpha, (int, float)) and np.isfinite(alpha) and alpha >= 0):
            raise ValueError(f"alpha={alpha!r} is outside the allowed range [0, inf)")
        self.index, self.width, self.per_cell, self.alpha = int(index), width, per_cell, alpha
        self.rounds = int(rounds)
        self.replan_every = None if replan_every is None else int(replan_every)
        self._dest = move_destinations(spec.nx, spec.ny)
        self._seed = 0
        self._moves: np.ndarray | None = None
        self.planned_value: float | None = None  # the plan's probability of success
        self.move_values: np.ndarray | None = None
        """(K, 9) after a step whose move began a new plan: each sonar's beam value of every
        first move (:attr:`BeamResult.first_move_values`, on the weight the sonars before it
        leave, or with ``rounds`` the others), -inf where its beam kept no path; None when
        the step played a move of an earlier plan. With ``replan_every=1``, every step's.
        ``subsearch train --bc-soft-labels`` clones these values rather than the moves."""

    def _start_episode(self, seed: int | None = None) -> None:
        self._moves = None
        if seed is not None:
            self._seed = int(seed)

    def cloud(self) -> tuple[Any, np.ndarray]:
        """The cloud the plan is made on: a copy of the belief's particles (a DriftState)
        and their (N,) weights."""
        core, b = self.core, self.index
        N = core.n_particles
        return core.pf.state.rows(b * N, (b + 1) * N).copy(), core.pf._w[b].copy()

    def forecast_cells(self, steps: int) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`cloud` drifted on through ``steps`` steps of t_i: (steps, N) cells
        (``n_cells`` off the grid) and the (N,) weights. The drift's noise comes from the
        policy's seed (``reset(seed)``)."""
        core = self.core
        cloud, weights = self.cloud()
        rng = np.random.default_rng(self._seed)
        cells = np.empty((steps, len(weights)), dtype=np.int64)
        for i in range(steps):
            core.drift.advance(cloud, core.scenario.step_s, rng)
            lab = core.grid.label(cloud.position[:, 0], cloud.position[:, 1])
            cells[i] = np.where(lab < 0, self.spec.n_cells, lab)
        return cells, weights

    def _sweep(self, left: np.ndarray, cells: np.ndarray, here: int, moves: np.ndarray,
               q: float) -> None:
        """``left`` (N,) times (1 - q) for every look of the path ``moves`` from ``here``."""
        pos = here
        for i in range(len(moves)):
            pos = int(self._dest[pos, moves[i]])
            left[cells[i] == pos] *= 1.0 - q

    def _left(self, w: np.ndarray, cells: np.ndarray, here: np.ndarray, moves: np.ndarray,
              skip: int = -1) -> np.ndarray:
        """The weight the paths of every sonar but ``skip`` leave, in sonar order."""
        left = w.copy()
        for k in range(len(here)):
            if k != skip:
                self._sweep(left, cells, int(here[k]), moves[k], float(self.spec.q[k]))
        return left

    def _best_path(self, cells: np.ndarray, left: np.ndarray, here: int, k: int) -> BeamResult:
        return beam_search(cells, left, here, self._dest, (self.spec.ny, self.spec.nx),
                           float(self.spec.q[k]), self.width, self.per_cell, self.alpha)

    def _plan_team(self, here: np.ndarray, steps: int) -> np.ndarray:
        cells, w = self.forecast_cells(steps)
        K = len(here)
        moves = np.zeros((K, steps), dtype=np.int64)
        first = np.empty((K, self._dest.shape[1]))
        left = w.copy()
        for k in range(K):  # sonar k on the weight the others' paths leave
            found = self._best_path(cells, left, int(here[k]), k)
            moves[k], first[k] = found.moves, found.first_move_values
            self._sweep(left, cells, int(here[k]), moves[k], float(self.spec.q[k]))
        value = float(w.sum() - left.sum())
        for _ in range(self.rounds if K > 1 else 0):  # coordinate descent (module docstring)
            for k in range(K):
                found = self._best_path(cells, self._left(w, cells, here, moves, skip=k),
                                        int(here[k]), k)
                trial = moves.copy()
                trial[k] = found.moves
                v = float(w.sum() - self._left(w, cells, here, trial).sum())
                if v > value:
                    moves, value = trial, v
                    first[k] = found.first_move_values
        self.planned_value = value
        self.move_values = first
        return moves

    def plan(self, view: TeamView) -> np.ndarray:
        step = int(round(view.time * self.spec.horizon_steps))  # steps already taken
        left = self.spec.horizon_steps - step
        K = len(view.cells)
        self.move_values = None
        if left <= 0:
            return np.zeros(K, dtype=np.int64)
        if self._moves is None or (self.replan_every is not None
                                   and step - self._first >= self.replan_every):
            self._moves = self._plan_team(view.cells, left)
            self._first = step
        i = step - self._first
        if i >= self._moves.shape[1]:
            return np.zeros(K, dtype=np.int64)
        return self._moves[:, i].copy()
