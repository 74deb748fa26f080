"""Belief over the target's cell: the paper's Poisson prior (eq 4-6), Bayes updates after
unsuccessful searches, and a particle filter (paper §3.1, "Bayesian filtering").

Shapes: a grid belief is float64 ``(ny, nx)`` (row = ``iy`` north, column = ``ix`` east,
flat index = label N_g of eq 1, see :mod:`subsearch_env.grid`); a batch of beliefs is
``(B, ny, nx)``. Searched cells are given as flat labels (int), ``(K,)`` for one belief or
``(B, K)`` for a batch; a negative label is padding ("no look") and is ignored, so a batch
may carry a different number of looks per environment. A label that appears twice is two
looks.

Poisson prior (eq 4-5). With k the Manhattan distance (in cells) from the predicted centre
cell and N_k the number of grid cells at distance k::

    P(cell) = Poisson(k; lambda) / N_k,  renormalised over the grid,
    lambda(t) = m_p + ln(t / t0).

The renormalisation divides by sum_{k : N_k > 0} Poisson(k; lambda): mass at distances that
do not fit in the grid is dropped. The pmf comes from ``scipy.stats.poisson`` (as logpmf,
shifted by its maximum before exponentiating, which cancels in the renormalisation and
keeps large lambda from underflowing). The paper's values: t0 = 20 min, m_p = 0.2, so at the
first search (t = t0) lambda = m_p.

Search intervals (eq 6): ``[t0 + n t_i, t0 + (n + 1) t_i]``, :func:`search_interval`.

Bayes (one look at cell i with detection probability q, target not found)::

    p_i <- p_i (1 - q) / (1 - p_i q),    p_j <- p_j / (1 - p_i q)  (j != i)

i.e. multiply the searched cells by (1 - q) and renormalise; repeated looks multiply
repeatedly, (1 - q)^2 for two. With q = 1 the cell drops to 0 (the paper's case).

Empty posterior. If no mass is left (every cell holding mass was searched with q = 1, or
the input was all zero) the posterior is undefined. The ``empty`` argument says what to
return, per environment of a batch: ``"uniform"`` (default: the observations contradict the
model, fall back to maximum ignorance, 1 / n_cells everywhere), ``"zeros"`` (all zero), or
``"raise"`` (``ValueError``). No function here ever returns NaN.

Particle filter (:class:`ParticleBelief`): particles move with a motion model (the drift
model) in ``predict``; ``update`` multiplies the weight of each particle in a searched cell
by (1 - q); systematic resampling when ESS / N falls below a threshold; the grid belief is
the weighted particle histogram.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import lru_cache
from typing import Any, Protocol

import numpy as np
from scipy import stats

from .grid import Grid
from .kernels import cell_sums

__all__ = [
    "EMPTY_POLICIES",
    "MotionModel",
    "ParticleBelief",
    "PoissonBelief",
    "bayes_update",
    "detection_probability",
    "poisson_lambda",
    "lattice_uniforms",
    "poisson_prior",
    "sample_positions",
    "search_interval",
    "systematic_resample",
    "weighted_histogram",
]

EMPTY_POLICIES = ("uniform", "zeros", "raise")

# Largest (ny * nx * (nx + ny - 1)) for which 1 / N_k is tabulated for every centre
# (8 bytes each: 16 MB); larger grids count N_k per call with np.bincount.
_MAX_COUNT_TABLE = 2_000_000


# ---------------------------------------------------------------------------------------
# small helpers
# ---------------------------------------------------------------------------------------
def _check_empty(empty: str) -> None:
    if empty not in EMPTY_POLICIES:
        raise ValueError(f"empty={empty!r} is not one of {list(EMPTY_POLICIES)}")


def _normalise_rows(a: np.ndarray, empty: str, what: str) -> np.ndarray:
    """Normalise the rows of a 2-d non-negative array in place; empty rows per ``empty``."""
    tot = a.sum(axis=1)
    bad = tot <= 0.0
    if bad.any():
        if empty == "raise":
            rows = np.flatnonzero(bad).tolist()
            raise ValueError(f"{what}: no probability mass left (batch rows {rows})")
        tot[bad] = 1.0
        a *= (1.0 / tot)[:, None]
        a[bad] = 1.0 / a.shape[1] if empty == "uniform" else 0.0
    else:
        a *= (1.0 / tot)[:, None]
    return a


def _check_batch_size(batch_size: Any) -> None:
    if batch_size is not None and (
        isinstance(batch_size, bool)
        or not isinstance(batch_size, (int, np.integer))
        or batch_size < 1
    ):
        raise ValueError(f"batch_size={batch_size!r} is outside the allowed range [1, inf)")


def _check_q(q: Any) -> np.ndarray:
    qa = np.asarray(q, dtype=np.float64)
    if qa.size and not (np.isfinite(qa).all() and qa.min() >= 0.0 and qa.max() <= 1.0):
        raise ValueError(f"q={q!r} is outside the allowed range [0, 1]")
    return qa


def _look_factors(
    cells: Any, q: Any, batch: int, n_cells: int, check: bool
) -> tuple[np.ndarray, np.ndarray]:
    """Flat indices into a (batch * n_cells) array and the factors (1 - q) of each look.

    ``cells``: (K,) for batch 1 (or a scalar), else (B, K) (a (K,) array is broadcast to
    every row). Negative cells are padding: index 0 with factor 1.
    """
    c = np.asarray(cells)
    if c.dtype.kind not in "iu":
        if c.size == 0:
            c = c.astype(np.int64)
        else:
            raise ValueError(f"cells={cells!r}: expected integer cell labels")
    if batch == 1 and c.ndim <= 1:
        c = c.reshape(1, -1)
    elif c.ndim == 1:
        c = np.broadcast_to(c, (batch, c.shape[0]))
    if c.ndim != 2 or c.shape[0] != batch:
        raise ValueError(
            f"cells has shape {np.shape(cells)}: expected (K,) or ({batch}, K) for a batch "
            f"of {batch}"
        )
    if isinstance(q, (float, int, np.floating, np.integer)) and not isinstance(q, bool):
        if check and not 0.0 <= q <= 1.0:
            raise ValueError(f"q={q!r} is outside the allowed range [0, 1]")
        f = np.full(c.shape, 1.0 - float(q))
    else:
        qa = _check_q(q) if check else np.asarray(q, dtype=np.float64)
        try:
            f = np.array(np.broadcast_to(1.0 - qa, c.shape), dtype=np.float64)
        except ValueError:
            raise ValueError(
                f"q has shape {qa.shape}: expected a scalar or an array broadcastable to the "
                f"cells' shape {c.shape}"
            ) from None
    if c.size:
        if check and c.max() >= n_cells:
            raise ValueError(
                f"cells={cells!r}: labels must be in [0, {n_cells - 1}] (negative = no look)"
            )
        if c.min() < 0:
            pad = c < 0
            f[pad] = 1.0
            c = np.where(pad, 0, c)
    if batch == 1:
        return c.reshape(-1), f.reshape(-1)
    flat = c + n_cells * np.arange(batch, dtype=np.int64)[:, None]
    return flat.reshape(-1), f.reshape(-1)


def _as_centres(grid: Grid, centre_ix: Any, centre_iy: Any, clip: bool):
    cx = np.asarray(centre_ix)
    cy = np.asarray(centre_iy)
    for name, v in (("centre_ix", cx), ("centre_iy", cy)):
        if v.dtype.kind not in "iu":
            if v.dtype.kind == "f" and np.all(np.isfinite(v)) and np.all(v == np.round(v)):
                continue
            raise ValueError(f"{name}={v!r}: expected integer cell indices")
    cx, cy = np.broadcast_arrays(cx.astype(np.int64), cy.astype(np.int64))
    if clip:
        cx = np.clip(cx, 0, grid.nx - 1)
        cy = np.clip(cy, 0, grid.ny - 1)
    elif not grid.contains(cx, cy).all():
        raise ValueError(
            f"centre (ix={cx!r}, iy={cy!r}) is off the grid: ix must be in [0, {grid.nx - 1}] "
            f"and iy in [0, {grid.ny - 1}]"
        )
    return cx, cy


# ---------------------------------------------------------------------------------------
# eq 5-6
# ---------------------------------------------------------------------------------------
def poisson_lambda(t_s: Any, t0_s: float, mp: float) -> Any:
    """Eq 5: lambda(t) = m_p + ln(t / t0).

    ``t_s`` may be a scalar (returns a float) or an array. lambda must be positive, so t must
    exceed t0 exp(-m_p); otherwise ``ValueError`` names the allowed range.
    """
    if not (isinstance(t0_s, (int, float, np.integer, np.floating)) and t0_s > 0):
        raise ValueError(f"t0_s={t0_s!r} is outside the allowed range (0, inf)")
    if not (isinstance(mp, (int, float, np.integer, np.floating)) and math.isfinite(mp)):
        raise ValueError(f"mp={mp!r}: expected a finite number")
    t_min = float(t0_s) * math.exp(-float(mp))
    if isinstance(t_s, (float, int, np.floating, np.integer)) and t_min < t_s < math.inf:
        return float(mp) + math.log(float(t_s) / float(t0_s))  # fast path for a scalar
    t = np.asarray(t_s, dtype=np.float64)
    if not (np.isfinite(t).all() and (t > t_min).all()):
        raise ValueError(
            f"t_s={t_s!r} is outside the allowed range ({t_min!r}, inf): lambda = m_p + "
            f"ln(t / t0) must be positive (t0_s={t0_s!r}, mp={mp!r})"
        )
    lam = float(mp) + np.log(t / float(t0_s))
    return float(lam) if lam.ndim == 0 else lam


def search_interval(n: int, t0_s: float, step_s: float) -> tuple[float, float]:
    """Eq 6: the n-th search interval ``[t0 + n t_i, t0 + (n + 1) t_i]`` in s (n >= 0)."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise ValueError(f"n={n!r} is outside the allowed range [0, inf) (an integer)")
    if not t0_s >= 0 or not step_s > 0:
        raise ValueError(f"t0_s={t0_s!r} must be >= 0 and step_s={step_s!r} > 0")
    return t0_s + n * step_s, t0_s + (n + 1) * step_s


# ---------------------------------------------------------------------------------------
# eq 4: the Poisson prior
# ---------------------------------------------------------------------------------------
@lru_cache(maxsize=4096)
def _pmf_row(lam: float, kmax: int) -> np.ndarray:
    """Poisson(k; lam) for k = 0..kmax up to a constant factor (read-only, cached)."""
    logp = stats.poisson.logpmf(np.arange(kmax + 1), lam)
    row = np.exp(logp - logp.max())
    row.setflags(write=False)
    return row


def _pmf_rows(lam: np.ndarray, kmax: int) -> np.ndarray:
    """(B, kmax + 1) relative pmf rows for a (B,) array of lambdas."""
    if lam.shape[0] == 1 or (lam == lam[0]).all():
        return _pmf_row(float(lam[0]), kmax)[None, :]
    uniq, inv = np.unique(lam, return_inverse=True)
    table = np.stack([_pmf_row(float(v), kmax) for v in uniq])
    return table[inv.reshape(-1)]


@lru_cache(maxsize=16)
def _inverse_counts(nx: int, ny: int, limit: int = _MAX_COUNT_TABLE) -> np.ndarray | None:
    """1 / N_k for every centre: (ny, nx, nx + ny - 1), 0 where N_k = 0; None if too big.

    N_k(cx, cy) = sum_m a_m(cx) b_{k-m}(cy), with a_m the number of columns at |dx| = m
    (1 for m = 0, else [m <= cx] + [m <= nx - 1 - cx]) and b likewise for rows.
    """
    n_k = nx + ny - 1
    if nx * ny * n_k > limit:
        return None

    def side(n: int) -> np.ndarray:
        m = np.arange(n)
        c = np.arange(n)[:, None]
        a = (m <= c).astype(np.int64) + (m <= n - 1 - c)
        a[:, 0] = 1
        return a  # (centre, m)

    a, b = side(nx), side(ny)
    counts = np.zeros((ny, nx, n_k), dtype=np.int64)
    for m in range(nx):
        counts[:, :, m : m + ny] += a[None, :, m, None] * b[:, None, :]
    inv = np.zeros(counts.shape, dtype=np.float64)
    np.divide(1.0, counts, out=inv, where=counts > 0)
    inv.setflags(write=False)
    return inv


def _prior_flat(grid: Grid, cx: np.ndarray, cy: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """Normalised priors (B, ny, nx) for validated (B,) centres on the grid and lambdas."""
    nx, ny = grid.nx, grid.ny
    n_k = nx + ny - 1
    batch = cx.shape[0]
    pmf = _pmf_rows(lam, n_k - 1)
    dy = np.abs(np.arange(ny)[None, :] - cy[:, None])  # (B, ny)
    dx = np.abs(np.arange(nx)[None, :] - cx[:, None])  # (B, nx)
    table = _inverse_counts(nx, ny)
    if table is not None:
        inv = table[cy, cx]  # (B, n_k)
    else:
        d = dy[:, :, None] + dx[:, None, :]
        rows = (d + n_k * np.arange(batch)[:, None, None]).reshape(-1)
        counts = np.bincount(rows, minlength=batch * n_k).reshape(batch, n_k)
        inv = np.zeros(counts.shape)
        np.divide(1.0, counts, out=inv, where=counts > 0)
    w = pmf * inv
    w /= (pmf * (inv > 0.0)).sum(axis=1, keepdims=True)
    idx = (dy + (n_k * np.arange(batch))[:, None])[:, :, None] + dx[:, None, :]
    return w.reshape(-1).take(idx)


def poisson_prior(
    grid: Grid, centre_ix: Any, centre_iy: Any, lam: Any, *, clip: bool = True
) -> np.ndarray:
    """Eq 4: the Poisson grid prior around the predicted centre cell.

    P(cell) = Poisson(k; lam) / N_k with k the Manhattan distance (cells) from the centre
    cell and N_k the number of grid cells at distance k, renormalised to sum to 1 over the
    grid.

    Args:
        grid: the grid.
        centre_ix, centre_iy: centre cell indices; ints give one prior ``(ny, nx)``; (B,)
            arrays give a batch ``(B, ny, nx)``.
        lam: lambda > 0 (eq 5), scalar or (B,).
        clip: the prior lives on the grid, so a centre off the grid (a prediction that
            drifted out) is clipped to the nearest edge cell (``clip=True``, default); with
            ``clip=False`` such a centre raises ``ValueError``. For a centre given in metres
            use ``grid.nearest_cell(x, y)``.

    Returns: float64 ``(ny, nx)`` or ``(B, ny, nx)``, each summing to 1.
    """
    if (
        isinstance(centre_ix, (int, np.integer))
        and isinstance(centre_iy, (int, np.integer))
        and isinstance(lam, (float, int, np.floating, np.integer))
        and not isinstance(centre_ix, bool)
        and not isinstance(centre_iy, bool)
        and 0.0 < lam < math.inf
    ):  # fast path for one prior
        ix, iy = int(centre_ix), int(centre_iy)
        if not clip and not (0 <= ix < grid.nx and 0 <= iy < grid.ny):
            _as_centres(grid, ix, iy, clip)  # raises
        cx = np.array([min(max(ix, 0), grid.nx - 1)])
        cy = np.array([min(max(iy, 0), grid.ny - 1)])
        return _prior_flat(grid, cx, cy, np.array([float(lam)]))[0]
    batched = np.ndim(centre_ix) > 0 or np.ndim(centre_iy) > 0 or np.ndim(lam) > 0
    cx, cy = _as_centres(grid, centre_ix, centre_iy, clip)
    la = np.asarray(lam, dtype=np.float64)
    if not (np.isfinite(la).all() and (la > 0).all()):
        raise ValueError(f"lam={lam!r} is outside the allowed range (0, inf)")
    cx, cy, la = (np.atleast_1d(v).reshape(-1) for v in np.broadcast_arrays(cx, cy, la))
    out = _prior_flat(grid, cx, cy, la)
    return out if batched else out[0]


# ---------------------------------------------------------------------------------------
# Bayes update of a grid belief
# ---------------------------------------------------------------------------------------
def bayes_update(
    belief: np.ndarray,
    cells: Any,
    q: Any,
    *,
    out: np.ndarray | None = None,
    empty: str = "uniform",
    return_detection: bool = False,
    check: bool = True,
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Posterior after unsuccessful searches of ``cells`` with detection probability ``q``.

    p_i <- p_i (1 - q)^(looks at i) / Z, every other cell p_j / Z, Z the remaining mass;
    for one look this is p_i (1 - q) / (1 - p_i q) and p_j / (1 - p_i q).

    Args:
        belief: float ``(ny, nx)`` or a batch ``(B, ny, nx)``, non-negative (need not be
            normalised: it is normalised first).
        cells: flat labels of the looks, ``(K,)`` (or an int) for one belief, ``(B, K)`` for
            a batch (a (K,) array is applied to every row). Negative labels are padding.
        q: detection probability in [0, 1] per look: scalar or broadcastable to the cells'
            shape (e.g. ``(K,)``, ``(B, 1)``, ``(B, K)``).
        out: optional output array of the belief's shape (may be ``belief`` itself).
        empty: what an environment with no mass left gets (module docstring):
            ``"uniform"``, ``"zeros"`` or ``"raise"``.
        return_detection: also return the probability, under the input belief, that these
            looks would have detected the target: 1 - Z / (input mass); float or (B,)
            (1 when all mass was removed, 0 for an all-zero input).
        check: validate ``q`` and the labels (the batched core may switch this off).

    Returns: the normalised posterior (same shape as ``belief``), and the detection
    probability if requested.
    """
    b = np.asarray(belief, dtype=np.float64)
    if b.ndim not in (2, 3):
        raise ValueError(f"belief has shape {b.shape}: expected (ny, nx) or (B, ny, nx)")
    if check:
        _check_empty(empty)
    batched = b.ndim == 3
    batch = b.shape[0] if batched else 1
    n_cells = b.shape[-1] * b.shape[-2]
    flat, fac = _look_factors(cells, q, batch, n_cells, check)
    if out is None:
        res = b.reshape(batch, n_cells).copy()
    else:
        if out.shape != b.shape or out.dtype != np.float64 or not out.flags.c_contiguous:
            raise ValueError(f"out must be a C-contiguous float64 array of shape {b.shape}")
        if out is not belief:
            out[...] = b
        res = out.reshape(batch, n_cells)
    before = res.sum(axis=1) if return_detection else None
    np.multiply.at(res.reshape(-1), flat, fac)
    if return_detection:
        after = res.sum(axis=1)
        pd = np.zeros(batch)
        np.divide(after, before, out=pd, where=before > 0)
        pd = np.where(before > 0, 1.0 - pd, 0.0)
    _normalise_rows(res, empty, "bayes_update")
    post = res.reshape(b.shape) if out is None else out
    if return_detection:
        return post, (pd if batched else float(pd[0]))
    return post


def detection_probability(belief: np.ndarray, cells: Any, q: Any) -> Any:
    """Probability that the looks (cells, q) detect the target under ``belief``.

    ``1 - sum(belief * prod(1 - q)) / sum(belief)``; float or (B,). Same conventions as
    :func:`bayes_update` (repeated cells are repeated looks, negative labels are padding).
    """
    return bayes_update(belief, cells, q, empty="zeros", return_detection=True)[1]


# ---------------------------------------------------------------------------------------
# the paper's time-varying prior with searches
# ---------------------------------------------------------------------------------------
class PoissonBelief:
    """The paper's belief: a time-varying Poisson prior times the non-detection likelihood.

    ``belief_t ∝ prior_t × S`` with ``prior_t`` the Poisson prior (eq 4) around the centre
    predicted for time t with lambda(t) (eq 5), and the survival map
    ``S_i = prod over looks at cell i of (1 - q)``. ``record_search`` multiplies S; ``at``
    returns the normalised product. S does not move with the prior: a cell searched with
    q = 1 stays excluded at all later times (the paper's model; the particle filter is the
    treatment that lets probability drift back into searched cells).

    Batched: with ``batch_size=B`` every array carries a leading axis of B environments.

    Args:
        grid: the grid.
        t0_s, mp: t0 and m_p of eq 5.
        batch_size: None (one belief, ``(ny, nx)``) or B (``(B, ny, nx)``).
        empty: the empty-posterior policy (module docstring).
    """

    def __init__(
        self,
        grid: Grid,
        t0_s: float,
        mp: float,
        *,
        batch_size: int | None = None,
        empty: str = "uniform",
    ) -> None:
        poisson_lambda(t0_s, t0_s, mp)  # validates t0_s and mp (and lambda(t0) > 0)
        _check_batch_size(batch_size)
        _check_empty(empty)
        self.grid = grid
        self.t0_s = float(t0_s)
        self.mp = float(mp)
        self.batched = batch_size is not None
        self.batch_size = int(batch_size) if batch_size is not None else 1
        self.empty = empty
        self._t_min = self.t0_s * math.exp(-self.mp)
        self._s = np.ones((self.batch_size, grid.n_cells))

    @classmethod
    def from_scenario(cls, scenario: Any, *, batch_size: int | None = None) -> PoissonBelief:
        """Grid, t0 and m_p from a :class:`~subsearch_env.scenario.Scenario`."""
        return cls(
            Grid.from_scenario(scenario), scenario.t0_s, scenario.poisson_mp, batch_size=batch_size
        )

    def _shape(self, a: np.ndarray) -> np.ndarray:
        a = a.reshape(self.batch_size, self.grid.ny, self.grid.nx)
        return a if self.batched else a[0]

    @property
    def survival(self) -> np.ndarray:
        """A read-only view of S, ``(ny, nx)`` or ``(B, ny, nx)``."""
        v = self._shape(self._s.view())
        v.flags.writeable = False
        return v

    def reset(self, envs: Any = None) -> None:
        """Forget all searches (S = 1): of every environment, or of ``envs`` (a (B,) bool
        mask or indices) in a batch."""
        if envs is None:
            self._s.fill(1.0)
        else:
            self._s[np.asarray(envs)] = 1.0

    def record_search(self, cells: Any, q: Any, *, check: bool = True) -> None:
        """Unsuccessful looks: S_i *= (1 - q) per look. ``cells``/``q`` as in
        :func:`bayes_update` ((K,) or (B, K) flat labels, -1 = no look)."""
        flat, fac = _look_factors(cells, q, self.batch_size, self.grid.n_cells, check)
        np.multiply.at(self._s.reshape(-1), flat, fac)

    def lam(self, t_s: Any) -> Any:
        """lambda(t) of eq 5 (t must exceed t0 exp(-m_p))."""
        return poisson_lambda(t_s, self.t0_s, self.mp)

    def _centre_lam(self, t_s: Any, centre: Sequence[Any]):
        if len(centre) != 2:
            raise ValueError(f"centre={centre!r}: expected (ix, iy)")
        ix, iy = centre
        if (
            isinstance(ix, (int, np.integer))
            and isinstance(iy, (int, np.integer))
            and not isinstance(ix, bool)
            and not isinstance(iy, bool)
            and isinstance(t_s, (float, int, np.floating, np.integer))
        ):  # fast path: one centre and time for the whole batch
            shape = (self.batch_size,)
            return (
                np.full(shape, min(max(int(ix), 0), self.grid.nx - 1)),
                np.full(shape, min(max(int(iy), 0), self.grid.ny - 1)),
                np.full(shape, self.lam(t_s)),
            )
        cx, cy = _as_centres(self.grid, centre[0], centre[1], clip=True)
        lam = np.asarray(self.lam(t_s), dtype=np.float64)
        try:
            cx, cy, lam = np.broadcast_arrays(cx, cy, lam)
            shape = (self.batch_size,)
            return tuple(np.broadcast_to(v.reshape(-1), shape) for v in (cx, cy, lam))
        except ValueError:
            raise ValueError(
                f"centre and t_s must be scalars or have {self.batch_size} values (one per "
                f"environment); got shapes {np.shape(centre[0])}, {np.shape(centre[1])}, "
                f"{np.shape(t_s)}"
            ) from None

    def prior(self, t_s: Any, centre: Sequence[Any]) -> np.ndarray:
        """The Poisson prior at time ``t_s`` (scalar or (B,)) around ``centre = (ix, iy)``
        (ints or (B,) arrays; off-grid centres are clipped to the edge)."""
        return self._shape(_prior_flat(self.grid, *self._centre_lam(t_s, centre)))

    def at(self, t_s: Any, centre: Sequence[Any]) -> np.ndarray:
        """The belief at time ``t_s`` given the searches so far: prior_t · S / sum.

        ``(ny, nx)`` or ``(B, ny, nx)`` float64, normalised (empty rows per ``empty``).
        """
        p = _prior_flat(self.grid, *self._centre_lam(t_s, centre))
        p = p.reshape(self.batch_size, -1)
        p *= self._s
        return self._shape(_normalise_rows(p, self.empty, "PoissonBelief.at"))


# ---------------------------------------------------------------------------------------
# particle filter
# ---------------------------------------------------------------------------------------
class MotionModel(Protocol):
    """What :class:`ParticleBelief` needs of a motion model (e.g. ``drift.DriftModel``)."""

    def advance(self, state: Any, duration_s: float, rng: np.random.Generator) -> Any:
        """Move the particles of ``state`` by ``duration_s``; return the new state (or None
        after moving ``state`` in place)."""
        ...


def _positions(state: Any) -> np.ndarray:
    pos = state.position if hasattr(state, "position") else state
    return np.asarray(pos)


def systematic_resample(weights: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Systematic resampling: indices of the particles to keep, one uniform draw per row.

    The standard algorithm: pointers (u + j) / N, j = 0..N-1, with one u ~ U[0, 1) per row;
    pointer j selects the particle i with c_{i-1} <= (u + j) / N < c_i (c the normalised
    cumulative weights). Particle i is drawn ``ceil(N c_i - u) - ceil(N c_{i-1} - u)``
    times, so every count is within 1 of N w_i and zero-weight particles are never drawn.

    Args:
        weights: non-negative finite ``(N,)`` or ``(B, N)`` (each row with positive sum;
            need not be normalised).
        rng: the generator; the result is a function of its state.

    Returns: int64 indices of the weights' shape, sorted ascending per row (into the row).
    """
    w = np.asarray(weights, dtype=np.float64)
    if w.ndim not in (1, 2) or w.shape[-1] == 0:
        raise ValueError(f"weights has shape {w.shape}: expected (N,) or (B, N) with N >= 1")
    w2 = w.reshape(-1, w.shape[-1])
    if not (np.isfinite(w2).all() and (w2 >= 0).all()):
        raise ValueError("weights must be non-negative and finite")
    tot = w2.sum(axis=1, keepdims=True)
    if (tot <= 0).any():
        raise ValueError("weights: every row needs a positive sum to resample")
    batch, n = w2.shape
    # e_i = ceil(N c_i - u): the number of pointers (u + j) / N below c_i; pointer j lands
    # on particle #{i : e_i <= j}.
    # Scaled by the row maximum first, so that tiny (even subnormal) weights cannot
    # overflow n / total.
    c = np.cumsum(w2 / w2.max(axis=1, keepdims=True), axis=1)
    c *= n / c[:, -1:]
    c[:, -1] = n
    np.minimum(c, n, out=c)  # rounding must not push a pointer count past N
    c -= rng.random(batch)[:, None]
    e = np.ceil(c).astype(np.int64)
    e += (n + 1) * np.arange(batch, dtype=np.int64)[:, None]
    marks = np.bincount(e.reshape(-1), minlength=batch * (n + 1)).reshape(batch, n + 1)
    idx = np.cumsum(marks[:, :n], axis=1)
    return idx.reshape(w.shape)


#: The golden ratio's fractional part: the Kronecker sequence i * phi mod 1 spreads points
#: most evenly (its continued fraction is all ones).
_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


def lattice_uniforms(n: int, shift: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A randomised rank-1 lattice of ``n`` points in [0, 1)^2 (Cranley-Patterson
    rotation of the Fibonacci-Kronecker lattice ``(i / n, i phi) mod 1``): each coordinate
    is uniform, so the points are an unbiased sample of the unit square, but they cover it
    far more evenly than ``n`` independent draws (quasi-Monte Carlo). ``shift``: two
    uniforms, or (..., 2) for many lattices at once (the results are then (..., n)).
    A particle filter whose cloud is built from such points has no chance holes where
    independent draws leave some, for the same number of particles."""
    a, b = _lattice(n)
    shift = np.asarray(shift, dtype=np.float64)
    return _frac(a + shift[..., 0, None]), _frac(b + shift[..., 1, None])


def _frac(u: np.ndarray) -> np.ndarray:
    """``u % 1.0`` in place, to the bit (``u - floor(u)`` is exact for every finite u and
    rounds like numpy's remainder), at a fraction of its cost."""
    u -= np.floor(u)
    return u


@lru_cache(maxsize=16)
def _lattice(n: int) -> tuple[np.ndarray, np.ndarray]:
    """The unshifted lattice ``(i / n, i phi mod 1)`` (read-only, cached)."""
    i = np.arange(n, dtype=np.float64)
    a, b = i / n, (i * _GOLDEN) % 1.0
    a.setflags(write=False)
    b.setflags(write=False)
    return a, b


def weighted_histogram(
    grid: Grid, positions: np.ndarray, weights: np.ndarray | None = None
) -> tuple[np.ndarray, Any]:
    """Sum of particle weights per cell, and the weight of the particles off the grid.

    Args:
        positions: ``(n, d)`` or ``(B, n, d)`` with d >= 2 (x, y in m; other columns
            ignored).
        weights: ``(n,)`` / ``(B, n)``, or None for weight 1 each.

    Returns: ``(hist, outside)``: unnormalised float64 ``(ny, nx)`` / ``(B, ny, nx)`` and a
    float / ``(B,)``. ``hist.sum() + outside`` is the total weight.
    """
    pos = np.asarray(positions, dtype=np.float64)
    if pos.ndim not in (2, 3) or pos.shape[-1] < 2:
        raise ValueError(f"positions has shape {pos.shape}: expected (n, d) or (B, n, d), d>=2")
    batched = pos.ndim == 3
    p3 = pos if batched else pos[None]
    batch, n = p3.shape[:2]
    w = np.ones((batch, n)) if weights is None else np.asarray(weights, dtype=np.float64)
    if w.size != batch * n:
        raise ValueError(f"weights must have shape {(batch, n) if batched else (n,)}")
    w = w.reshape(batch, n)
    h = cell_sums(p3, w, float(grid.cell_size_m), grid.nx, grid.ny)  # (batch, C + 1), compiled
    hist = h[:, :-1].reshape(batch, grid.ny, grid.nx)
    outside = h[:, -1]
    return (hist, outside) if batched else (hist[0], float(outside[0]))


def sample_positions(
    grid: Grid, belief: np.ndarray, n: int, rng: np.random.Generator, z: float = 0.0
) -> np.ndarray:
    """Draw ``n`` positions ``(n, 3)`` from a grid belief: a cell with probability
    belief / sum, then a uniform point in the cell; the third column is ``z``."""
    p = np.asarray(belief, dtype=np.float64).reshape(-1)
    if p.shape[0] != grid.n_cells or not (np.isfinite(p).all() and (p >= 0).all()):
        raise ValueError(f"belief must be non-negative finite of shape {grid.shape}")
    if p.sum() <= 0:
        raise ValueError("belief has no mass to sample from")
    cells = rng.choice(grid.n_cells, size=n, p=p / p.sum())
    ix, iy = grid.unravel(cells)
    g = grid.cell_size_m
    out = np.empty((n, 3))
    out[:, 0] = (ix + rng.random(n)) * g
    out[:, 1] = (iy + rng.random(n)) * g
    out[:, 2] = z
    return out


class ParticleBelief:
    """Particle filter over the target's position (paper §3.1 "Bayesian filtering").

    State: ``state`` is either a plain array of positions ``(n_total, d)`` (d >= 2; x, y in
    m) or an object with a ``.position`` array of that shape and ``.take(idx)`` returning
    the state restricted/reordered to rows ``idx`` (the drift model's ``DriftState``).
    With ``batch_size=B`` the state holds B environments of n particles each, env-major
    (row ``b * n + j`` is particle j of environment b), so one motion-model call moves the
    whole batch; weights are then ``(B, n)``.

    Steps:
        * ``predict(duration_s, rng)``: ``motion.advance(state, duration_s, rng)``;
          ``motion=None`` is a stationary target (predict does nothing).
        * ``update(cells, q)``: weights of particles in searched cells times (1 - q) per look,
          renormalised; particles off the grid are never searched.
        * ``maybe_resample(rng)``: systematic resampling of the environments whose
          ESS / n < ``resample_threshold`` (weights reset to 1 / n).
        * ``grid()``: the weighted histogram on the grid, **normalised over the grid**
          (the belief conditional on the target being on the grid); ``outside_mass`` is the
          weight fraction of the particles off the grid.

    Weights are kept normalised per environment, non-negative and finite. Depletion: if an
    update leaves an environment with zero total weight (every particle was in a cell
    searched with q = 1), its weights stay all zero and ``depleted`` is true for it:
    ``ess()`` is 0, ``outside_mass`` is 0, it is never resampled, and ``grid()`` applies
    the ``empty`` policy (default uniform). Replace the state with :meth:`set_state` to
    recover.
    """

    def __init__(
        self,
        grid: Grid,
        state: Any,
        weights: np.ndarray | None = None,
        *,
        motion: MotionModel | None = None,
        batch_size: int | None = None,
        resample_threshold: float = 0.5,
        jitter: float = 0.0,
        empty: str = "uniform",
    ) -> None:
        if not (
            isinstance(resample_threshold, (int, float, np.integer, np.floating))
            and 0.0 <= resample_threshold <= 1.0
        ):
            raise ValueError(
                f"resample_threshold={resample_threshold!r} is outside the allowed range [0, 1]"
            )
        if not (isinstance(jitter, (int, float, np.integer, np.floating)) and 0.0 <= jitter < 1.0):
            raise ValueError(f"jitter={jitter!r} is outside the allowed range [0, 1)")
        _check_batch_size(batch_size)
        _check_empty(empty)
        self.jitter = float(jitter)
        self._grid = grid
        self.motion = motion
        self.batched = batch_size is not None
        self.batch_size = int(batch_size) if batch_size is not None else 1
        self.resample_threshold = float(resample_threshold)
        self.empty = empty
        self.set_state(state, weights)

    # --- state ---------------------------------------------------------------------------
    def set_state(self, state: Any, weights: np.ndarray | None = None) -> None:
        """Replace the particles (and weights: None = uniform)."""
        pos = _positions(state)
        if pos.ndim != 2 or pos.shape[1] < 2 or pos.shape[0] % self.batch_size:
            raise ValueError(
                f"state positions have shape {pos.shape}: expected (B * n, d), d >= 2, "
                f"B = {self.batch_size}"
            )
        n = pos.shape[0] // self.batch_size
        if n < 1:
            raise ValueError("the state holds no particles")
        if weights is None:
            w = np.full((self.batch_size, n), 1.0 / n)
        else:
            w = np.array(weights, dtype=np.float64)
            if w.size != self.batch_size * n:
                raise ValueError(
                    f"weights has shape {w.shape}: expected "
                    f"{(self.batch_size, n) if self.batched else (n,)}"
                )
            w = w.reshape(self.batch_size, n)
            if not (np.isfinite(w).all() and (w >= 0).all()):
                raise ValueError("weights must be non-negative and finite")
            _normalise_rows(w, "zeros", "weights")
        self.state = state
        self.n_particles = n
        self._w = w
        self._flat_labels: np.ndarray | None = None

    @property
    def search_grid(self) -> Grid:
        """The grid on which searches (``update``) are made."""
        return self._grid

    @property
    def position(self) -> np.ndarray:
        """Particle positions ``(n, d)`` or ``(B * n, d)`` (env-major)."""
        return _positions(self.state)

    @property
    def weights(self) -> np.ndarray:
        """A read-only view of the normalised weights, ``(n,)`` or ``(B, n)``."""
        v = self._w.view() if self.batched else self._w[0].view()
        v.flags.writeable = False
        return v

    @property
    def depleted(self) -> Any:
        """True where an environment has no weight left (bool, or (B,) bool)."""
        d = self._w.sum(axis=1) <= 0.0
        return d if self.batched else bool(d[0])

    def _labels(self) -> np.ndarray:
        """Flat (B * n,) indices into a (B, n_cells + 1) array; column n_cells = off-grid."""
        if self._flat_labels is None:
            pos = self.position
            lab = self._grid.label(pos[:, 0], pos[:, 1])
            m = self._grid.n_cells + 1
            lab = np.where(lab < 0, self._grid.n_cells, lab).reshape(self.batch_size, -1)
            self._flat_labels = (lab + m * np.arange(self.batch_size)[:, None]).reshape(-1)
        return self._flat_labels

    # --- filter steps ---------------------------------------------------------------------
    def predict(self, duration_s: float, rng: np.random.Generator) -> None:
        """Move the particles with the motion model (no-op for ``motion=None``)."""
        if self.motion is None:
            return
        new = self.motion.advance(self.state, duration_s, rng)
        if new is not None:
            self.state = new
        self._flat_labels = None

    def update(
        self, cells: Any, q: Any, rng: np.random.Generator | None = None, *, check: bool = True
    ) -> None:
        """Unsuccessful looks at ``cells`` (flat labels, (K,) or (B, K), -1 = no look) with
        detection probability ``q``: weights of particles in those cells times (1 - q) per
        look, renormalised. With ``rng`` given, :meth:`maybe_resample` follows."""
        m = self._grid.n_cells + 1
        flat, fac = _look_factors(cells, q, self.batch_size, self._grid.n_cells, check)
        # looks index a (B, n_cells + 1) factor table: shift labels from stride n_cells to m
        flat = flat + (flat // self._grid.n_cells)
        table = np.ones(self.batch_size * m)
        np.multiply.at(table, flat, fac)
        w = self._w.reshape(-1)
        w *= table.take(self._labels())
        _normalise_rows(self._w, "zeros", "ParticleBelief.update")
        if rng is not None:
            self.maybe_resample(rng)

    def positions_changed(self) -> None:
        """Tell the filter that the state's positions were moved in place from outside
        (e.g. by a caller that drifts sub-batches for different durations)."""
        self._flat_labels = None

    def ess(self) -> Any:
        """Effective sample size 1 / sum(w^2) (0 if depleted): float, or (B,)."""
        s2 = np.einsum("bn,bn->b", self._w, self._w)
        e = np.zeros(self.batch_size)
        np.divide(1.0, s2, out=e, where=s2 > 0)
        return e if self.batched else float(e[0])

    def maybe_resample(self, rng: np.random.Generator | Sequence[np.random.Generator]) -> Any:
        """Systematic resampling of every environment with ESS / n < resample_threshold
        (depleted ones excluded). Returns which were resampled (bool, or (B,) bool).

        ``rng``: one generator, or one per batch row (so that each environment's draws come
        from its own stream whatever the batch around it)."""
        ess = np.atleast_1d(self.ess())
        rows = np.flatnonzero((ess > 0) & (ess < self.resample_threshold * self.n_particles))
        if rows.size:
            n = self.n_particles
            if isinstance(rng, np.random.Generator):
                idx = systematic_resample(self._w[rows], rng)
            else:
                idx = np.stack([systematic_resample(self._w[r], rng[r]) for r in rows])
            full = np.arange(self.batch_size * n, dtype=np.int64).reshape(self.batch_size, n)
            full[rows] = idx + (rows * n)[:, None]
            self._take(full.reshape(-1))
            self._w[rows] = 1.0 / n
            if self.jitter > 0.0:
                self._regularise(rows, rng)
        done = np.zeros(self.batch_size, dtype=bool)
        done[rows] = True
        return done if self.batched else bool(done[0])

    def _regularise(self, rows: np.ndarray, rng) -> None:
        """Kernel jitter of freshly resampled environments (the regularised particle filter,
        with Liu & West's shrinkage so that each row's mean and variance are kept):
        x <- a x + (1 - a) mean + h std N(0, 1), a = sqrt(1 - h^2), per column, for the
        horizontal positions and, for a drift state, the current perturbations (what drives
        each particle's future path). Duplicates drawn by the resampling separate again, so
        the filter keeps support where the target can be."""
        h = self.jitter
        a = math.sqrt(1.0 - h * h)
        n = self.n_particles
        columns = [self.position[:, :2]]
        pert = getattr(self.state, "perturbation", None)
        if pert is not None:
            columns.append(pert)
        for r in rows.tolist():
            gen = rng if isinstance(rng, np.random.Generator) else rng[r]
            for col in columns:
                block = col[r * n : (r + 1) * n]
                mean, std = block.mean(axis=0), block.std(axis=0)
                noise = gen.standard_normal(block.shape)
                block *= a
                block += (1.0 - a) * mean + (h * std) * noise
        self._flat_labels = None

    def _take(self, idx: np.ndarray) -> None:
        if hasattr(self.state, "take") and not isinstance(self.state, np.ndarray):
            new = self.state.take(idx)
            if new is not None:
                self.state = new
        else:
            self.state = np.asarray(self.state)[idx]
        self._flat_labels = None

    # --- outputs ---------------------------------------------------------------------------
    def _hist(self) -> np.ndarray:
        m = self._grid.n_cells + 1
        h = np.bincount(self._labels(), weights=self._w.reshape(-1), minlength=self.batch_size * m)
        return h.reshape(self.batch_size, m)

    @property
    def outside_mass(self) -> Any:
        """Weight fraction of the particles off the grid (0 if depleted): float or (B,)."""
        out = self._hist()[:, -1]
        return out if self.batched else float(out[0])

    def grid(self, grid: Grid | None = None) -> np.ndarray:
        """The belief grid: weighted particle histogram normalised over the grid.

        ``grid`` defaults to the filter's own grid (another grid, e.g. a finer one for
        rendering, also works). Returns float64 ``(ny, nx)`` or ``(B, ny, nx)`` summing to 1
        (an environment with no weight on the grid gets the ``empty`` policy).
        """
        if grid is None or grid == self._grid:
            g = self._grid
            h = self._hist()[:, :-1].copy()
        else:
            g = grid
            pos = self.position.reshape(self.batch_size, self.n_particles, -1)
            h, _ = weighted_histogram(g, pos, self._w)
            h = h.reshape(self.batch_size, -1)
        _normalise_rows(h, self.empty, "ParticleBelief.grid")
        h = h.reshape(self.batch_size, g.ny, g.nx)
        return h if self.batched else h[0]
