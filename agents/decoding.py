"""How a team policy turns its network's per-sonar scores into the team's moves.

A parameter-shared network scores each sonar's 9 moves from that sonar's observation, and
the usual deterministic play takes each sonar's best move on its own (``"independent"``).
Sonars that share a cell see nearly the same observation and then choose the same move, so
they stay stacked and sweep the same water twice (``docs/training.md``, session 19: the
shipped team policy has two sonars in one cell at about a quarter of its late steps, the
team planner it imitates almost never).

``"distinct"`` takes the sonars in index order, each its best allowed move among those whose
destination no earlier sonar of its team has taken this step: the most probable joint move
under the network's factorised policy among those that send no two sonars to one cell,
found greedily in sonar order. It reads only the scores and each sonar's own cell (from its
observation); no model, no look-ahead.
"""

from __future__ import annotations

import numpy as np

from subsearch_env.grid import MOVES

#: the decodings a team policy accepts (module docstring)
DECODINGS = ("independent", "distinct")


def check_decoding(decoding: str) -> str:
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
