"""The drift ensemble behind the calibrated ring prior (``poisson_form="ensemble"``).

The paper's prior (eq 4-5) spreads the probability over Manhattan rings around the
forecast cell with a Poisson law whose mean grows as ln(t / t0): a spread that knows
nothing of the drift. Its calibrated form keeps the ring shape but takes the spread from
the episode's own drift model: an ensemble of :data:`ENSEMBLE_SIZE` particles, run with the
forecast (the same model, the same information; its current perturbations a lattice of
the model's distribution, so the ensemble is an even, deterministic sample of it). At each
search-interval boundary:

* ``ring_pmf``: the fraction of the ensemble in each Euclidean ring
  ``k = round(|cell - centre|)`` (in cells) around the forecast cell; the kernel spreads it
  evenly over the ring's cells in the whole plane, so the part of a ring off the grid is
  the belief's mass outside the grid, and particles farther than any grid cell count as
  outside too;
* ``relax``: how much of a cell's record of past looks still holds when the next interval
  begins, ``exp(-(4 / pi) d)`` with d the ensemble's mean displacement over the interval
  in cells (4 / pi: the mean of |cos| + |sin|, the rate at which a uniform drift of d
  cells in a random direction carries mass across a cell's edges). A resting target
  (on the seabed) keeps every look; a drifting one refills the searched cells.

Shapes: ``ring_pmf`` (E, n_times, n_k) float64 and ``relax`` (E, n_times) float64 for E
episodes, n_k = nx + ny - 1 rings (the same length as the paper's table).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from .belief import lattice_uniforms

#: Particles of the ensemble of one episode.
ENSEMBLE_SIZE = 128

__all__ = ["ENSEMBLE_SIZE", "ensemble_uniforms", "euclidean_rings", "relax_factors", "ring_pmf"]


def ensemble_uniforms(n_episodes: int) -> np.ndarray:
    """(E, 2 M) the ensemble's perturbation uniforms (speeds, then headings) for every
    episode: the lattice of :func:`~subsearch_env.belief.lattice_uniforms` with a fixed
    shift, so that no episode stream is drawn from."""
    speeds, headings = lattice_uniforms(ENSEMBLE_SIZE, np.array([0.5, 0.5]))
    return np.tile(np.concatenate([speeds, headings]), (n_episodes, 1))


@lru_cache(maxsize=16)
def euclidean_rings(nx: int, ny: int) -> tuple[np.ndarray, np.ndarray]:
    """The Euclidean ring table of a grid: ``ring_of`` (ny, nx) int64, the ring
    ``round(hypot(dy, dx))`` of each offset (|dy|, |dx|) from a centre, and ``inv_counts``
    (ny, nx, n_k): 1 / (the number of cells of ring k in the whole plane), the same for
    every centre (read-only, cached)."""
    n_k = nx + ny - 1
    dy, dx = np.meshgrid(np.arange(ny), np.arange(nx), indexing="ij")
    ring_of = np.rint(np.hypot(dy, dx)).astype(np.int64)
    r = np.arange(-n_k, n_k + 1)
    plane = np.rint(np.hypot(r[:, None], r[None, :])).astype(np.int64).reshape(-1)
    counts = np.bincount(plane[plane < n_k], minlength=n_k).astype(np.float64)
    inv = np.broadcast_to(1.0 / counts, (ny, nx, n_k)).copy()
    ring_of.setflags(write=False)
    inv.setflags(write=False)
    return ring_of, inv


def ring_pmf(
    ens_xy: np.ndarray, centres: np.ndarray, cell_size: float, n_k: int
) -> np.ndarray:
    """(E, n_times, n_k) the fraction of each episode's ensemble in each Euclidean ring
    around its forecast cell.

    ens_xy: (E, M, n_times, 2) ensemble positions [m]; centres: (E, n_times, 2) int64
    forecast cells (ix, iy). Particles in rings beyond n_k - 1 are left out (outside)."""
    E, M, n_times, _ = ens_xy.shape
    ix = np.floor(ens_xy[..., 0] / cell_size) - centres[:, None, :, 0]
    iy = np.floor(ens_xy[..., 1] / cell_size) - centres[:, None, :, 1]
    k = np.rint(np.hypot(ix, iy))  # (E, M, n_times)
    ok = k < n_k
    rows = np.arange(E * n_times).reshape(E, 1, n_times) * n_k
    flat = np.where(ok, rows + k.astype(np.int64, copy=False), -1)
    counts = np.bincount(flat[ok], minlength=E * n_times * n_k)
    return counts.reshape(E, n_times, n_k) / M


def relax_factors(ens_xy: np.ndarray, cell_size: float) -> np.ndarray:
    """(E, n_times) the share of a cell's look record kept from one sample time to the
    next, ``exp(-(4 / pi) d)`` (module docstring); 1 at the first sample."""
    step = np.hypot(*np.moveaxis(np.diff(ens_xy, axis=2), -1, 0)).mean(axis=1)  # (E, n - 1)
    out = np.ones((ens_xy.shape[0], ens_xy.shape[2]))
    out[:, 1:] = np.exp(-(4.0 / math.pi) * step / cell_size)
    return out
