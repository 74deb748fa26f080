"""The named structures the search core hands to its compiled kernels.

Numba takes NamedTuples of arrays and scalars as arguments, so the state of a batch, the
constants of its episodes, the ring prior of a Poisson step and the belief outputs travel
as four named values instead of some thirty positional arrays: a field cannot land in the
wrong slot. Leading axes: B environments, K sonars, T targets, C cells, H the horizon in
steps. Every array is owned by the :class:`~subsearch_env.core.SearchCore` and updated in
place; the tuples are views that are built once (``SearchState``, ``EpisodeConstants``) or
per step (``RingPrior``, ``BeliefOut``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["BeliefOut", "EpisodeConstants", "RingPrior", "SearchState"]


class SearchState(NamedTuple):
    """What changes from step to step, per environment (written by the kernels)."""

    clock: np.ndarray
    """(B,) float64 time since the loss of contact [s]."""
    steps: np.ndarray
    """(B,) int64 steps taken in the episode."""
    sonar_cell: np.ndarray
    """(B, K) int64 cell of each sonar."""
    track: np.ndarray
    """(B, H + 1, K) int64 cells of each sonar, step by step."""
    target_cell: np.ndarray
    """(B, T) int64 true cell of each target (-1 off the grid)."""
    found: np.ndarray
    """(B, T) bool targets found."""
    n_found: np.ndarray
    """(B,) int64 targets found so far."""
    elapsed: np.ndarray
    """(B, 1) float32 observed fraction of the search window."""
    cost: np.ndarray
    """(B, K) float64 cost charged to each sonar so far."""
    prob_success: np.ndarray
    """(B,) float64 cumulative probability of detection under the belief."""
    off_grid: np.ndarray
    """(B, K) bool: the sonar's last move left the grid (it stayed)."""


class EpisodeConstants(NamedTuple):
    """What no action changes: the episodes' draws (rows rewritten at each reset) and the
    scenario's constants."""

    targets_xy: np.ndarray
    """(B, T, n_times, 2) true target positions at the sample ``times``."""
    times: np.ndarray
    """(n_times,) sample times: 0, then t0 + k t_i."""
    draws: np.ndarray
    """(B, H + 1, T, K) detection uniforms (a look succeeds when below its q)."""
    q: np.ndarray
    """(K,) detection probability of one sweep of each sonar."""
    cost_per_step: np.ndarray
    """(K,) cost of a step of t_i for each sonar."""
    cell_size: float
    nx: int
    ny: int
    t0: float
    horizon_s: float
    step_s: float
    detection_reward: float
    detection_decay: float
    """A find at elapsed fraction f pays detection_reward * (1 - detection_decay * f)."""
    expected: bool
    """Pay the detection probability instead of the event (``reward_mode="expected"``)."""


class RingPrior(NamedTuple):
    """The Poisson belief's prior of one step and its survival map
    (:func:`~subsearch_env.kernels.poisson_step` documents each field)."""

    pmf: np.ndarray
    pmf_index: np.ndarray
    centres: np.ndarray
    centre_index: np.ndarray
    inv_counts: np.ndarray
    ring_of: np.ndarray
    renormalise: bool
    relax: np.ndarray
    survival: np.ndarray


class BeliefOut(NamedTuple):
    """Where a step's belief is written."""

    belief: np.ndarray
    """(R, C) float64 probability of each cell."""
    obs: np.ndarray
    """(R, C) float32 the same, the observation's dtype."""
    outside: np.ndarray
    """(R,) float64 probability that the target is off the grid."""
