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
from numba import njit, prange

from .belief import lattice_uniforms

#: Particles of the ensemble of one episode.
ENSEMBLE_SIZE = 128

__all__ = ["ENSEMBLE_SIZE", "ensemble_rings", "ensemble_rings_threads", "ensemble_uniforms",
           "euclidean_rings"]


def ensemble_uniforms() -> np.ndarray:
    """(1, 2 M) the ensemble's perturbation uniforms (speeds, then headings), one row shared
    by every episode (``DriftModel.states_from_rows`` takes it so): the lattice of
    :func:`~subsearch_env.belief.lattice_uniforms` with a fixed shift, so that no episode
    stream is drawn from."""
    speeds, headings = lattice_uniforms(ENSEMBLE_SIZE, np.array([0.5, 0.5]))
    return np.concatenate([speeds, headings])[None, :]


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


@njit(cache=True, nogil=True)
def ensemble_rings(xy, shift, centres, cell_size, rings, relax):  # pragma: no cover
    """The ring prior and the relax factors of E episodes from their ensembles, in place.

    xy: (n_times, 2, E * M) ensemble positions [m] (x row, y row) at the search-interval
    boundaries (episode e owns particles e M .. e M + M - 1), before the episode's
    placement ``shift`` (E, 2) [m]; centres: (E, n_times, 2) int64 forecast cells (ix, iy).

    Writes ``rings`` (E, n_times, n_k): the fraction of each ensemble in each Euclidean
    ring ``round(|cell - centre|)`` (particles in rings beyond n_k - 1 are left out: they
    are outside), and ``relax`` (E, n_times): ``exp(-(4 / pi) d)``, d the ensemble's mean
    displacement since the previous time in cells (1 at the first). The sums run over
    the particles in order (rings, displacements); the per-particle work is done first in
    passes LLVM vectorises, on contiguous rows."""
    M = xy.shape[2] // shift.shape[0]
    scratch = np.empty((4, M))
    for e in range(shift.shape[0]):
        _episode_rings(e, xy, shift, centres, cell_size, rings, relax, scratch)


@njit(cache=True, nogil=True, parallel=True)
def ensemble_rings_threads(xy, shift, centres, cell_size, rings, relax):  # pragma: no cover
    """:func:`ensemble_rings` with the episodes shared among the cores (each episode's
    sums run as in the serial kernel, so the values are the same)."""
    M = xy.shape[2] // shift.shape[0]
    for e in prange(shift.shape[0]):
        scratch = np.empty((4, M))
        _episode_rings(e, xy, shift, centres, cell_size, rings, relax, scratch)


@njit(cache=True, nogil=True, error_model="numpy")
def _episode_rings(e, xy, shift, centres, cell_size, rings, relax, scratch):  # pragma: no cover
    """Episode e of :func:`ensemble_rings`; scratch: (4, M) work rows."""
    n_times = xy.shape[0]
    n_k = rings.shape[2]
    M = scratch.shape[1]
    w = 1.0 / M
    rate = 4.0 / math.pi / cell_size
    ring, dx, dy, step = scratch[0], scratch[1], scratch[2], scratch[3]
    sx, sy = shift[e, 0], shift[e, 1]
    lo = e * M
    for t in range(n_times):
        rings[e, t, :] = 0.0
        x, y = xy[t, 0, lo:lo + M], xy[t, 1, lo:lo + M]
        cx, cy = centres[e, t, 0], centres[e, t, 1]
        for m in range(M):  # rint(|cell of (x, y) + shift - centre|), in cells
            ddx = np.floor((x[m] + sx) / cell_size) - cx
            ddy = np.floor((y[m] + sy) / cell_size) - cy
            ring[m] = np.rint(math.sqrt(ddx * ddx + ddy * ddy))
        for m in range(M):
            if ring[m] < n_k:
                rings[e, t, int(ring[m])] += w
        if t == 0:
            relax[e, t] = 1.0
            continue
        px, py = xy[t - 1, 0, lo:lo + M], xy[t - 1, 1, lo:lo + M]
        for m in range(M):
            dx[m] = x[m] - px[m]
            dy[m] = y[m] - py[m]
        hypot_into(dx, dy, step)
        moved = 0.0
        for m in range(M):
            moved += step[m]
        relax[e, t] = math.exp(-rate * moved / M)


_HYPOT_LARGE, _HYPOT_TINY, _HYPOT_EPS = 2.0**511, 2.0**-511, 2.0**-54


@njit(cache=True, nogil=True, error_model="numpy")
def hypot_into(x, y, out):  # pragma: no cover
    """out <- ``math.hypot(x, y)`` elementwise (in compiled code: libm's ``hypot``, a call
    per element, ~25 ns here), in a loop LLVM vectorises.

    The common case (no input huge, tiny, infinite or NaN) is the algorithm of glibc's
    hypot since 2.35 (C. F. Borges, "An improved algorithm for hypot(a, b)", 2019; its
    form without FMA, that of the x86-64 build), so on such a libm the values are libm's
    to the bit (tests/test_ensemble.py); with another libm they are this algorithm's, within
    an ulp of it, the same on every platform. The rare inputs (:func:`_rare`) are passed to
    libm itself."""
    rare = 0
    for i in range(x.shape[0]):
        a, b = abs(x[i]), abs(y[i])
        ax, ay = max(a, b), min(a, b)
        h = math.sqrt(ax * ax + ay * ay)
        near = h <= 2.0 * ay  # the correction of h, as glibc's kernel()
        delta = h - (ay if near else ax)
        t1 = ax * (2.0 * delta - ax) if near else 2.0 * delta * (ax - 2.0 * ay)
        t2 = (delta - 2.0 * (ax - ay)) * delta if near else (4.0 * delta - ay) * ay + delta * delta
        h -= (t1 + t2) / (2.0 * h)
        out[i] = ax + ay if ay <= ax * _HYPOT_EPS else h
        rare += 1 if _rare(a, b) else 0
    if rare:
        for i in range(x.shape[0]):
            if _rare(abs(x[i]), abs(y[i])):
                out[i] = math.hypot(x[i], y[i])


@njit(cache=True, nogil=True, inline="always")
def _rare(a, b):  # pragma: no cover
    """|x|, |y| outside :func:`hypot_into`'s common case: one huge, infinite or NaN, or the
    smaller tiny but not zero (a zero gives the larger one, in both)."""
    lo = min(a, b)
    return (max(a, b) > _HYPOT_LARGE) | ((lo < _HYPOT_TINY) & (lo != 0.0)) | (a != a) | (b != b)
