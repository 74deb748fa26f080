"""The grid's symmetries: flip and transpose a batch of samples (numpy) or observations
(torch), for behaviour cloning's augmentation and for the dihedral-invariant network.

A square grid has eight symmetries (the dihedral group of the square): the identity, three
rotations, two mirror images and two diagonal ones. Each is a transpose (x and y swapped)
or not, then a flip of x or not, then a flip of y or not. Applied to a sample, one of them
moves every map cell, position and displacement, and relabels the moves and their masks:

| key           | shape        | how it is transformed                                   |
|---------------|--------------|---------------------------------------------------------|
| ``belief``,   | (N, C)       | cells permuted (``reshape(ny, nx)`` transposed/flipped) |
| ``forecast``  | (N, C)       |                                                         |
| ``position``  | (N, ..., 2)  | (x, y) in [0, 1]: swapped, then x -> 1 - x, y -> 1 - y   |
| ``last_move`` | (N, ..., 2)  | (dx, dy) cells: swapped, then dx -> -dx, dy -> -dy      |
| ``time``, ``outside``, ``agent`` | | unchanged                                      |
| actions       | (N,)         | the move relabelled (``MOVES``)                         |
| masks         | (N, 9)       | columns relabelled                                      |
| returns       | (N,)         | unchanged                                               |

Why it is sound: the searchers' model has no preferred direction that the observation does
not show. The currents and drift that move the belief are seen only through the maps
(the belief and its forecast), and they move with them; the grid's edges map onto
themselves. So a planner's move in a state is, up to how it breaks ties, the transformed
move in the transformed state. It is exact for that pair of states; what it adds is
approximate when the scenario draws some directions more often than others (a prevailing
current): the transformed samples then come from worlds the benchmark draws less often,
and the fit learns the symmetric mapping. Any other key is refused (it might carry a
direction).
"""

from __future__ import annotations

from collections.abc import Mapping
from functools import cached_property

import numpy as np

from subsearch_env.grid import MOVES

__all__ = ["KNOWN_KEYS", "MAP_KEYS", "Symmetry", "dihedral"]

MAP_KEYS = ("belief", "forecast")
POINT_KEYS = ("position",)
VECTOR_KEYS = ("last_move",)
FIXED_KEYS = ("time", "outside", "agent")
KNOWN_KEYS = MAP_KEYS + POINT_KEYS + VECTOR_KEYS + FIXED_KEYS
"""The observation keys whose transform is known; any other is refused."""


def _unknown(key: str) -> ValueError:
    return ValueError(f"observation key {key!r}: no known symmetry (maps {MAP_KEYS}, points "
                      f"{POINT_KEYS}, displacements {VECTOR_KEYS}, unchanged {FIXED_KEYS})")


class Symmetry:
    """One of the eight: ``swap`` x and y, then flip x (``flip_x``), then flip y, on an
    ``n`` x ``n`` grid (flat cell index ``ix + n * iy``)."""

    def __init__(self, n: int, swap: bool, flip_x: bool, flip_y: bool) -> None:
        self.n, self.swap, self.flip_x, self.flip_y = n, swap, flip_x, flip_y
        iy, ix = np.divmod(np.arange(n * n), n)
        tx, ty = self.cell_xy(ix, iy)
        self.cell = tx + n * ty  # cell c goes to self.cell[c]
        self.source = np.argsort(self.cell)  # the new cell c' holds the old source[c']
        d = self.vector(MOVES.astype(np.float64))
        moves = {tuple(m): i for i, m in enumerate(MOVES.tolist())}
        self.move = np.array([moves[(int(x), int(y))] for x, y in d])  # move m -> move[m]
        self.move_source = np.argsort(self.move)

    def cell_xy(self, ix: np.ndarray, iy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Integer cell coordinates, transformed."""
        if self.swap:
            ix, iy = iy, ix
        return (self.n - 1 - ix if self.flip_x else ix), (self.n - 1 - iy if self.flip_y else iy)

    def vector(self, v: np.ndarray) -> np.ndarray:
        """Displacements (..., 2), transformed."""
        v = v[..., ::-1] if self.swap else v
        return v * np.array([-1.0 if self.flip_x else 1.0, -1.0 if self.flip_y else 1.0],
                            dtype=v.dtype)

    def point(self, p: np.ndarray) -> np.ndarray:
        """Normalised positions (..., 2) in [0, 1], transformed."""
        p = p[..., ::-1] if self.swap else p
        out = p.copy()
        if self.flip_x:
            out[..., 0] = 1.0 - out[..., 0]
        if self.flip_y:
            out[..., 1] = 1.0 - out[..., 1]
        return out

    def observations(self, obs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """A batch of observations (leading axis N), transformed: new arrays."""
        out = {}
        for k, v in obs.items():
            if k in MAP_KEYS:
                out[k] = np.take(v, self.source, axis=-1)
            elif k in POINT_KEYS:
                out[k] = self.point(v)
            elif k in VECTOR_KEYS:
                out[k] = self.vector(v)
            elif k in FIXED_KEYS:
                out[k] = v
            else:
                raise _unknown(k)
        return out

    @cached_property
    def _torch_tables(self):
        import torch

        sign = [-1.0 if self.flip_x else 1.0, -1.0 if self.flip_y else 1.0]
        return (torch.as_tensor(self.source), torch.tensor(sign),
                torch.tensor([float(self.flip_x), float(self.flip_y)]))

    def tensors(self, obs: Mapping) -> dict:
        """The same transform of a batch of observations as torch tensors (leading axis N;
        the values equal :meth:`observations`'s to the bit)."""
        source, sign, offset = self._torch_tables
        out = {}
        for k, v in obs.items():
            if k in MAP_KEYS:
                out[k] = v.index_select(-1, source)
            elif k in POINT_KEYS or k in VECTOR_KEYS:
                v = v.flip(-1) if self.swap else v
                # a point's flipped coordinate is 1 - x (= -x + 1, one rounding), a
                # displacement's -d
                out[k] = v * sign.to(v.dtype) + (offset.to(v.dtype) if k in POINT_KEYS else 0.0)
            elif k in FIXED_KEYS:
                out[k] = v
            else:
                raise _unknown(k)
        return out

    def actions(self, actions: np.ndarray) -> np.ndarray:
        return self.move[actions]

    def masks(self, masks: np.ndarray) -> np.ndarray:
        return masks[..., self.move_source]


def dihedral(n_cells: int) -> list[Symmetry]:
    """The eight symmetries of a square grid of ``n_cells`` cells, the identity first."""
    n = int(round(np.sqrt(n_cells)))
    if n * n != n_cells:
        raise ValueError(f"n_cells={n_cells}: the grid's symmetries need a square grid "
                         "(nx == ny)")
    return [Symmetry(n, s, fx, fy) for s in (False, True) for fx in (False, True)
            for fy in (False, True)]
