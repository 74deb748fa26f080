"""The search grid (paper eq 1-3).

The search area is the rectangle [0, nx G_s] x [0, ny G_s] of the local frame (x east,
y north, origin at the south-west corner), cut into square cells of side G_s.

Array convention: a per-cell array (belief, distance map, ...) has shape ``(ny, nx)``:
row = y index ``iy`` (north), column = x index ``ix`` (east), so ``a[iy, ix]``. The paper's
flat label (eq 1), with M_g = nx::

    N_g = INT(x / G_s) + M_g * INT(y / G_s) = ix + nx * iy

is exactly the row-major flat index of such an array: ``a.reshape(-1)[N_g] == a[iy, ix]``.
Batched arrays carry a leading environment axis, ``(B, ny, nx)``.

Cell centres (eq 2)::

    x_G = (N_g mod M_g) * G_s + G_s / 2
    y_G = INT(N_g / M_g) * G_s + G_s / 2

The paper prints ``y_G = INT(N_g / M_g) + G_s / 2``, dropping the factor G_s: an erratum
(the row index must be scaled to metres like the column index). We use the corrected form.

Cell size from a parallel sweep (eq 3): a cell swept in ``turns`` parallel legs of swath
width W_s with fractional overlap O_l between adjacent legs is
``G_s = W_s * turns - W_s * O_l * (turns - 1)`` wide, and sweeping it (``turns`` legs of
length G_s at speed v) takes ``turns * G_s / v`` (the paper's G_s = v t / turns).

Points: a point belongs to the grid when 0 <= x <= nx G_s and 0 <= y <= ny G_s. Cells are
half-open ``[i G_s, (i + 1) G_s)`` except that the far edges (x = nx G_s, y = ny G_s) belong
to the last column/row, so the closed rectangle is covered. Off-grid points (and NaN) get
label -1.

Moves: an agent on the grid moves to one of the 8 neighbouring cells or stays
(:data:`MOVES`, 9 actions). With diagonal moves allowed, the number of moves between two
cells is their Chebyshev distance max(|dx|, |dy|) (:func:`chebyshev`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

__all__ = [
    "MOVES",
    "NEIGHBOURS",
    "Grid",
    "cell_size_from_sweep",
    "chebyshev",
    "manhattan",
    "sweep_time_s",
]

MOVES: np.ndarray = np.array(
    [(0, 0), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1), (-1, 0), (-1, 1)],
    dtype=np.int64,
)
"""(9, 2) int64 move offsets (dx, dy): index 0 = stay, then N, NE, E, SE, S, SW, W, NW
(clockwise from north, the compass order; the same table as ``core.MOVES``). Read-only."""
MOVES.setflags(write=False)

NEIGHBOURS: np.ndarray = MOVES[1:]
"""(8, 2) int64 offsets of the 8-connected neighbourhood (``MOVES`` without 'stay')."""

_MAX_CELLS_PER_AXIS = 1 << 16


def _check_int(name: str, value: Any, lo: int, hi: int) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name}={value!r}: expected an integer in [{lo}, {hi}]")
    if not lo <= int(value) <= hi:
        raise ValueError(f"{name}={value!r} is outside the allowed range [{lo}, {hi}]")
    return int(value)


def _check_float(
    name: str, value: Any, lo: float, hi: float, *, lo_open: bool = False, hi_open: bool = False
) -> float:
    if isinstance(value, (bool, np.bool_)) or not isinstance(
        value, (int, float, np.integer, np.floating)
    ):
        raise ValueError(f"{name}={value!r}: expected a number")
    v = float(value)
    ok = math.isfinite(v) and (v > lo if lo_open else v >= lo) and (v < hi if hi_open else v <= hi)
    if not ok:
        lb, rb = "(" if lo_open else "[", ")" if hi_open else "]"
        raise ValueError(f"{name}={value!r} is outside the allowed range {lb}{lo}, {hi}{rb}")
    return v


def manhattan(ix0: Any, iy0: Any, ix1: Any, iy1: Any) -> np.ndarray:
    """Manhattan (L1) distance |ix1 - ix0| + |iy1 - iy0| in cells, elementwise (int)."""
    return np.abs(np.subtract(ix1, ix0)) + np.abs(np.subtract(iy1, iy0))


def chebyshev(ix0: Any, iy0: Any, ix1: Any, iy1: Any) -> np.ndarray:
    """Chebyshev distance max(|dx|, |dy|) in cells, elementwise (int).

    The number of 8-connected moves needed to travel from one cell to the other.
    """
    return np.maximum(np.abs(np.subtract(ix1, ix0)), np.abs(np.subtract(iy1, iy0)))


def cell_size_from_sweep(swath_width_m: float, turns: int, overlap: float) -> float:
    """Eq 3: side of a cell swept in ``turns`` parallel legs, G_s = W_s T - W_s O_l (T - 1).

    Args:
        swath_width_m: W_s, swath width of the sonar in m, > 0.
        turns: T, number of parallel legs (integer >= 1).
        overlap: O_l, overlap fraction between adjacent legs, in [0, 1).
    """
    w = _check_float("swath_width_m", swath_width_m, 0.0, 1e7, lo_open=True)
    t = _check_int("turns", turns, 1, 1_000_000)
    o = _check_float("overlap", overlap, 0.0, 1.0, hi_open=True)
    return w * t - w * o * (t - 1)


def sweep_time_s(cell_size_m: float, turns: int, speed_ms: float) -> float:
    """Eq 3 read for time: sweeping a cell in ``turns`` legs of length G_s at speed v takes
    ``turns * G_s / v`` seconds.

    Args:
        cell_size_m: G_s in m, > 0.
        turns: number of legs (integer >= 1).
        speed_ms: platform speed v in m/s, > 0.
    """
    g = _check_float("cell_size_m", cell_size_m, 0.0, 1e7, lo_open=True)
    t = _check_int("turns", turns, 1, 1_000_000)
    v = _check_float("speed_ms", speed_ms, 0.0, 1e4, lo_open=True)
    return t * g / v


@dataclass(frozen=True)
class Grid:
    """A regular grid of ``nx`` x ``ny`` square cells of side ``cell_size_m`` (G_s).

    Per-cell arrays have shape :attr:`shape` = ``(ny, nx)``; the flat label of eq 1 is the
    row-major flat index ``ix + nx * iy``. All index methods accept scalars or arrays
    (any shape, broadcast together) and return int64 arrays (0-d for scalar input).
    """

    nx: int
    ny: int
    cell_size_m: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "nx", _check_int("nx", self.nx, 1, _MAX_CELLS_PER_AXIS))
        object.__setattr__(self, "ny", _check_int("ny", self.ny, 1, _MAX_CELLS_PER_AXIS))
        object.__setattr__(
            self,
            "cell_size_m",
            _check_float("cell_size_m", self.cell_size_m, 0.0, 1e7, lo_open=True),
        )

    @classmethod
    def from_scenario(cls, scenario: Any) -> Grid:
        """The grid of a :class:`~subsearch_env.scenario.Scenario` (``grid_shape = (nx, ny)``)."""
        nx, ny = scenario.grid_shape
        return cls(int(nx), int(ny), float(scenario.cell_size_m))

    # --- sizes ---------------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        """``(ny, nx)``: the shape of a per-cell array."""
        return (self.ny, self.nx)

    @property
    def n_cells(self) -> int:
        """Number of cells nx * ny (labels are 0 .. n_cells - 1)."""
        return self.nx * self.ny

    @property
    def m_g(self) -> int:
        """M_g = x_max / G_s = nx, the label stride of eq 1."""
        return self.nx

    @property
    def extent_m(self) -> tuple[float, float]:
        """Width and height (x_max, y_max) of the grid in m."""
        return self.nx * self.cell_size_m, self.ny * self.cell_size_m

    @property
    def max_manhattan(self) -> int:
        """Largest Manhattan distance between two cells, (nx - 1) + (ny - 1)."""
        return self.nx + self.ny - 2

    # --- points -> cells (eq 1) ----------------------------------------------------------
    def cell_index(self, x: Any, y: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Cell indices ``(ix, iy, inside)`` of points (x, y) in m.

        ``ix = INT(x / G_s)``, ``iy = INT(y / G_s)`` (the far edges belong to the last
        column/row). Off-grid or non-finite points get ``ix = iy = -1`` and
        ``inside = False``. Returns int64, int64, bool arrays of the broadcast shape.
        """
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        w, h = self.extent_m
        inside = (x >= 0.0) & (x <= w) & (y >= 0.0) & (y <= h)
        g = self.cell_size_m
        fx = np.where(inside, np.minimum(np.floor(x / g), self.nx - 1), -1.0)
        fy = np.where(inside, np.minimum(np.floor(y / g), self.ny - 1), -1.0)
        return fx.astype(np.int64), fy.astype(np.int64), inside

    def label(self, x: Any, y: Any) -> np.ndarray:
        """Eq 1: label N_g = INT(x / G_s) + M_g INT(y / G_s) of points in m; -1 off the grid."""
        ix, iy, inside = self.cell_index(x, y)
        return np.where(inside, ix + self.nx * iy, -1)

    def nearest_cell(self, x: Any, y: Any) -> tuple[np.ndarray, np.ndarray]:
        """Indices ``(ix, iy)`` of the cell containing (x, y), clipped to the grid edge.

        For points off the grid this is the nearest edge cell; non-finite coordinates raise
        ``ValueError``. Used to place a predicted centre (which may drift off) on the grid.
        """
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
            raise ValueError(f"nearest_cell: x={x!r}, y={y!r} must be finite")
        g = self.cell_size_m
        ix = np.clip(np.floor(x / g), 0, self.nx - 1).astype(np.int64)
        iy = np.clip(np.floor(y / g), 0, self.ny - 1).astype(np.int64)
        return ix, iy

    # --- indices <-> labels --------------------------------------------------------------
    def label_of(self, ix: Any, iy: Any) -> np.ndarray:
        """Flat label ``ix + nx * iy`` of cell indices (no bounds check; see :meth:`contains`)."""
        return np.asarray(ix, dtype=np.int64) + self.nx * np.asarray(iy, dtype=np.int64)

    def unravel(self, label: Any) -> tuple[np.ndarray, np.ndarray]:
        """``(ix, iy) = (N_g mod M_g, INT(N_g / M_g))`` of flat labels."""
        label = np.asarray(label, dtype=np.int64)
        return label % self.nx, label // self.nx

    def contains(self, ix: Any, iy: Any) -> np.ndarray:
        """Bool mask: cell indices on the grid (0 <= ix < nx and 0 <= iy < ny)."""
        ix = np.asarray(ix)
        iy = np.asarray(iy)
        return (ix >= 0) & (ix < self.nx) & (iy >= 0) & (iy < self.ny)

    # --- cells -> points (eq 2) ----------------------------------------------------------
    def centre(self, label: Any) -> tuple[np.ndarray, np.ndarray]:
        """Eq 2 (corrected): centre ``(x_G, y_G)`` in m of cells given by flat label.

        x_G = (N_g mod M_g) G_s + G_s / 2 and y_G = INT(N_g / M_g) G_s + G_s / 2. The paper
        prints y_G without the factor G_s (an erratum): the row index is in cells and must be
        scaled to metres. Labels outside ``[0, n_cells)`` raise ``ValueError``.
        """
        label = np.asarray(label, dtype=np.int64)
        if label.size and (label.min() < 0 or label.max() >= self.n_cells):
            raise ValueError(
                f"label={label!r} is outside the allowed range [0, {self.n_cells - 1}]"
            )
        ix, iy = self.unravel(label)
        return self.cell_centre(ix, iy)

    def cell_centre(self, ix: Any, iy: Any) -> tuple[np.ndarray, np.ndarray]:
        """Centre ``(x, y)`` in m of cells given by indices (eq 2 without the label)."""
        g = self.cell_size_m
        return (
            np.asarray(ix, dtype=np.float64) * g + 0.5 * g,
            np.asarray(iy, dtype=np.float64) * g + 0.5 * g,
        )

    # --- distance maps -------------------------------------------------------------------
    @cached_property
    def _iy_col(self) -> np.ndarray:
        return np.arange(self.ny, dtype=np.int64)[:, None]

    @cached_property
    def _ix_row(self) -> np.ndarray:
        return np.arange(self.nx, dtype=np.int64)[None, :]

    def _centre_arrays(self, ix: Any, iy: Any) -> tuple[np.ndarray, np.ndarray]:
        ix = np.asarray(ix, dtype=np.int64)
        iy = np.asarray(iy, dtype=np.int64)
        ix, iy = np.broadcast_arrays(ix, iy)
        return ix[..., None, None], iy[..., None, None]

    def manhattan_from(self, ix: Any, iy: Any) -> np.ndarray:
        """Manhattan distance (cells) of every cell from cell (ix, iy): int64 ``(ny, nx)``.

        With arrays of centres of shape ``S`` the result has shape ``S + (ny, nx)``, e.g.
        ``(B, ny, nx)`` for B centres. Centres may lie off the grid (distances still hold).
        """
        cx, cy = self._centre_arrays(ix, iy)
        return np.abs(self._iy_col - cy) + np.abs(self._ix_row - cx)

    def chebyshev_from(self, ix: Any, iy: Any) -> np.ndarray:
        """Chebyshev distance (= number of 8-connected moves) of every cell from (ix, iy).

        int64 ``(ny, nx)``, or ``S + (ny, nx)`` for centre arrays of shape ``S``.
        """
        cx, cy = self._centre_arrays(ix, iy)
        return np.maximum(np.abs(self._iy_col - cy), np.abs(self._ix_row - cx))

    # --- moves ---------------------------------------------------------------------------
    def move(self, ix: Any, iy: Any, action: Any) -> tuple[np.ndarray, np.ndarray]:
        """Apply move ``action`` (index into :data:`MOVES`, 0..8) to cells (ix, iy).

        A move that would leave the grid is clipped to the edge (the agent stays on the
        border). Elementwise over broadcast arrays; returns int64 ``(ix, iy)``.
        """
        off = MOVES[np.asarray(action, dtype=np.int64)]
        nix = np.clip(np.asarray(ix, dtype=np.int64) + off[..., 0], 0, self.nx - 1)
        niy = np.clip(np.asarray(iy, dtype=np.int64) + off[..., 1], 0, self.ny - 1)
        return nix, niy

    def neighbour_labels(self, ix: Any, iy: Any) -> np.ndarray:
        """Labels of the 8 neighbours (order of :data:`NEIGHBOURS`) of cells (ix, iy).

        int64 of shape ``S + (8,)`` for inputs of shape ``S``; -1 where the neighbour is off
        the grid.
        """
        ix = np.asarray(ix, dtype=np.int64)[..., None] + NEIGHBOURS[:, 0]
        iy = np.asarray(iy, dtype=np.int64)[..., None] + NEIGHBOURS[:, 1]
        return np.where(self.contains(ix, iy), ix + self.nx * iy, -1)
