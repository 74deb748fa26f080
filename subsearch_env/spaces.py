"""Observation and action spaces shared by the three environment faces, and their checks."""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from .core import SearchCore


def observation_space(core: SearchCore, n_positions: int | None = None) -> spaces.Dict:
    """The observation of one environment (one agent in the multi-sonar case).

    ``belief``: (ny * nx,) probability of each cell under the belief, indexed by the flat
    label N_g = ix + nx * iy of eq 1 (``reshape(ny, nx)`` gives rows from the south; flat,
    because SB3's policies take 1-D vectors or images);
    ``position``: the sonar's cell centre, normalised to [0, 1] as (x, y); with
    ``n_positions`` the (n, 2) positions of all sonars, the observer's first;
    ``time``: fraction of the search window elapsed, (t - t0) / (horizon - t0);
    ``outside``: the belief's probability that the target is off the grid (``belief``
    sums to 1 - outside); with the core's ``forecast_steps`` k > 0, ``forecast``: (ny * nx,)
    the belief k search intervals ahead if no look finds the target in between
    (:meth:`~subsearch_env.core.SearchCore.forecast_belief`); with a sequence of n such k,
    (n, ny * nx), one map per k.
    """
    shape = (2,) if n_positions is None else (n_positions, 2)
    keys = {
        "belief": spaces.Box(0.0, 1.0, (core.n_cells,), np.float32),
        "position": spaces.Box(0.0, 1.0, shape, np.float32),
        "time": spaces.Box(0.0, 1.0, (1,), np.float32),
        "outside": spaces.Box(0.0, 1.0, (1,), np.float32),
    }
    if core.forecast_steps:
        keys["forecast"] = spaces.Box(0.0, 1.0, core.forecast_shape, np.float32)
    return spaces.Dict(keys)


def action_space(core: SearchCore) -> spaces.Discrete:
    return spaces.Discrete(core.n_actions)


def normalised_positions(core: SearchCore) -> np.ndarray:
    """(B, K, 2) float32 cell-centre positions in [0, 1]."""
    return core.cell_xy[core.sonar_cell]


def elapsed_fraction(core: SearchCore) -> np.ndarray:
    """(B, 1) float32 fraction of the search window elapsed, (t - t0) / (horizon - t0)
    clipped to [0, 1] (kept by the core's step kernel)."""
    return core.elapsed.copy()


def check_render_mode(render_mode: str | None, allowed) -> str | None:
    """``render_mode`` if it is None or one of ``allowed``; a ValueError naming it otherwise."""
    if render_mode is not None and render_mode not in allowed:
        raise ValueError(f"render_mode={render_mode!r} is not one of {list(allowed)}")
    return render_mode


def check_actions(actions, n_actions: int, shape: tuple[int, ...]) -> np.ndarray:
    """Validate a batch of discrete actions; a clear ValueError instead of a wrong index."""
    if not shape and type(actions) is int and 0 <= actions < n_actions:  # the common cases
        return np.array(actions, dtype=np.int64)
    if (type(actions) is list and len(shape) == 1 and len(actions) == shape[0]
            and all(type(a) is int and 0 <= a < n_actions for a in actions)):
        return np.array(actions, dtype=np.int64)
    arr = np.asarray(actions)
    if arr.dtype.kind not in "iu":
        raise ValueError(
            f"action={actions!r}: expected integer action(s), got dtype {arr.dtype}"
        )
    if arr.shape != shape:
        raise ValueError(f"action={actions!r}: expected shape {shape}, got {arr.shape}")
    if arr.size and (arr.min() < 0 or arr.max() >= n_actions):
        raise ValueError(f"action={actions!r} is outside the allowed range [0, {n_actions - 1}]")
    return arr.astype(np.int64, copy=False)
