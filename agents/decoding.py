"""How a team policy turns its network's per-sonar scores into the team's moves.

A parameter-shared network scores each sonar's 9 moves from that sonar's observation, and
the usual deterministic play takes each sonar's best move on its own (``"independent"``).
Sonars that share a cell see nearly the same observation and then choose the same move, so
they stay stacked and sweep the same water twice (``docs/training.md``, session 19: the
shipped team network's own argmax has two sonars in one cell at a quarter to a third of
its late steps, the team planner it imitates seldom).

``"distinct"`` takes the sonars in index order, each its best allowed move among those
whose destination no earlier sonar of its team has taken this step: a greedy
approximation, in sonar order, of the most probable joint move under the network's
factorised policy among those that send no two sonars to one cell (not always that move:
sonar 0 never gives way). It reads only the scores and each sonar's own cell (from its
observation); no model, no look-ahead. It needs the whole team at once: a policy asked for
one agent's move (the AEC env, agent by agent) plays that sonar's own argmax.
"""

from __future__ import annotations

import numpy as np

from subsearch_env.grid import MOVES

from .base import cells_of_positions

#: the decodings a team policy accepts (module docstring)
DECODINGS = ("independent", "distinct")


def check_decoding(decoding: str) -> str:
    """``decoding`` if it is one of :data:`DECODINGS`, else a ValueError naming it."""
    if decoding not in DECODINGS:
        raise ValueError(f"decoding={decoding!r}: allowed {list(DECODINGS)}")
    return decoding


def distinct_destinations(scores: np.ndarray, cells: np.ndarray, nx: int,
                          n_sonars: int) -> np.ndarray:
    """(N,) int64 moves of ``N = teams * n_sonars`` sonars, rows team-major (a team's
    sonars contiguous, in index order): each sonar's highest-scoring move whose destination
    no earlier sonar of its team has taken this step.

    ``scores`` (N, 9): the network's move scores with disallowed moves at ``-inf`` (a
    disallowed move is never chosen); ``cells`` (N,): each sonar's cell (``ix + nx * iy``).
    A sonar whose allowed moves all lead to taken cells (impossible with at most 4 sonars:
    every cell has at least 4 allowed moves, stay included) takes its best allowed move."""
    scores = np.asarray(scores, dtype=np.float64)
    cells = np.asarray(cells, dtype=np.int64)
    N, n_moves = scores.shape
    if n_moves != len(MOVES) or cells.shape != (N,) or N % n_sonars:
        raise ValueError(f"distinct_destinations: scores {scores.shape}, cells {cells.shape} "
                         f"for {n_sonars} sonars a team (allowed: (N, {len(MOVES)}) and (N,), "
                         "N a multiple of the team size)")
    s = scores.reshape(-1, n_sonars, n_moves)
    c = cells.reshape(-1, n_sonars)
    dest = (c % nx)[..., None] + MOVES[:, 0] + nx * ((c // nx)[..., None] + MOVES[:, 1])
    moves = np.empty(c.shape, dtype=np.int64)
    for k in range(n_sonars):
        taken = (dest[:, k, :, None] == np.take_along_axis(
            dest[:, :k], moves[:, :k, None], axis=2)[:, None, :, 0]).any(-1)
        free = np.where(taken, -np.inf, s[:, k])
        best = free.argmax(1)
        stuck = ~np.isfinite(free.max(1))
        moves[:, k] = np.where(stuck, s[:, k].argmax(1), best)
    return moves.reshape(N)


def own_cells(position: np.ndarray, nx: int, ny: int) -> np.ndarray:
    """(N,) int64 each agent's own cell (``ix + nx * iy``) from its observed ``position``
    ((N, K, 2) team rows, own first, or (N, 2); cell centres as fractions of the grid)."""
    pos = np.asarray(position)
    return cells_of_positions(pos[:, 0] if pos.ndim == 3 else pos, nx, ny)


def decode(scores: np.ndarray, position: np.ndarray, nx: int, ny: int, n_sonars: int,
           decoding: str) -> np.ndarray:
    """(N,) int64 moves from masked ``scores`` (N, 9) (disallowed moves at ``-inf``) of whole
    teams (rows team-major), by ``decoding``: each row's argmax, or
    :func:`distinct_destinations` of the cells in ``position``."""
    if check_decoding(decoding) == "independent" or n_sonars == 1:
        return np.asarray(scores).argmax(1).astype(np.int64)
    return distinct_destinations(scores, own_cells(position, nx, ny), nx, n_sonars)
