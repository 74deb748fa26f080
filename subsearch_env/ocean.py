"""The ocean the submersible drifts in: density rho(z), seabed and currents.

Frame and units as everywhere in the package (see :mod:`subsearch_env.scenario`): SI, x
east, y north, z up with z = 0 at the sea surface, so depths are negative z; seabed depths
are given as positive metres below the surface.

* :class:`DensityProfile` — in-situ density rho(z) from a temperature/salinity profile
  through TEOS-10 (``gsw``), tabulated once on a fine uniform grid so that evaluating it at
  particle depths is a vectorised table look-up;
  :func:`density_profile` builds (and caches) the one a :class:`Scenario` names.
* :class:`Seabed` (flat) and :class:`BathymetrySeabed` (bilinear on a regular x/y grid).
* :class:`Current` protocol and :class:`UniformCurrent`.
* :func:`resolved_mass_kg` — the vehicle mass a scenario implies.

Real data (Copernicus currents, GEBCO bathymetry, T/S profile files) is read by
:mod:`subsearch_env.oceandata`; :meth:`Seabed.from_scenario` and :func:`density_profile` use
it when the scenario names files.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import TYPE_CHECKING, ClassVar, Protocol, runtime_checkable

import gsw
import numpy as np
from numba import njit, prange
from scipy.optimize import brentq

if TYPE_CHECKING:
    from .scenario import Scenario

# ---------------------------------------------------------------------------------------
# temperature / salinity profiles
# ---------------------------------------------------------------------------------------
#: Representative Ionian Sea profile: (depth m, in-situ temperature degC, practical
#: salinity). Written by us, not data: the values are typical of published CTD casts in the
#: central Ionian Sea (annual-mean conditions). Layers: a warm mixed surface layer
#: (~20 degC) over a seasonal thermocline; the fresher Modified Atlantic Water core near
#: 50 m (S ~38.55); Levantine Intermediate Water at 200-600 m (14-15 degC, S ~38.85-38.95);
#: Eastern Mediterranean Deep Water below ~1,500 m (S ~38.72, potential temperature
#: ~13.3-13.2 degC; the in-situ temperature, tabulated here, is 13.6-13.9 degC because of
#: adiabatic heating). Potential density increases monotonically with depth (statically
#: stable). Below the last row, temperature and salinity are held constant.
IONIAN_PROFILE: tuple[tuple[float, float, float], ...] = (
    (0.0, 20.50, 38.70),
    (10.0, 20.30, 38.70),
    (20.0, 19.60, 38.68),
    (30.0, 18.60, 38.62),
    (50.0, 16.80, 38.55),
    (75.0, 15.90, 38.58),
    (100.0, 15.50, 38.68),
    (150.0, 15.10, 38.82),
    (200.0, 14.90, 38.90),
    (300.0, 14.75, 38.95),
    (400.0, 14.55, 38.93),
    (500.0, 14.35, 38.90),
    (600.0, 14.15, 38.86),
    (700.0, 14.00, 38.83),
    (800.0, 13.90, 38.80),
    (1000.0, 13.78, 38.77),
    (1200.0, 13.70, 38.75),
    (1500.0, 13.65, 38.74),
    (2000.0, 13.62, 38.73),
    (2500.0, 13.66, 38.72),
    (3000.0, 13.72, 38.72),
    (3500.0, 13.80, 38.72),
    (4000.0, 13.88, 38.72),
)

PROFILES: dict[str, tuple[tuple[float, float, float], ...]] = {"ionian": IONIAN_PROFILE}
"""Named T/S profiles; the keys are the allowed values of ``Scenario.profile``."""

#: Deepest tabulated depth: the deepest seabed a Scenario allows.
MAX_TABLE_DEPTH_M = 11_000.0


class DensityProfile:
    """In-situ density rho(z) [kg/m^3] of a horizontally uniform water column.

    Built from a temperature/salinity profile with TEOS-10: at depth d (z = -d),
    ``p = gsw.p_from_z(z, lat)`` [dbar], ``SA = gsw.SA_from_SP(SP, p, lon, lat)`` [g/kg],
    ``CT = gsw.CT_from_t(SA, t, p)`` [degC], ``rho = gsw.rho(SA, CT, p)``. Temperature and
    salinity are interpolated linearly in depth between the profile's rows (held constant
    below the last one), and rho is tabulated once on a uniform grid of spacing ``dz_m``
    from the surface down to ``max_depth_m``. ``profile(z)`` then interpolates the table
    linearly: rho(z) = table[i] + (d/dz - i) (table[i+1] - table[i]), i = floor(d/dz), with
    d = -z clipped to the table (above the surface: the surface value).

    The drift kernel uses the same table and the same linear interpolation, so
    :meth:`neutral_depth` is exactly the depth where a neutral particle settles.
    """

    def __init__(
        self,
        depth_m: Sequence[float] | np.ndarray,
        temperature_c: Sequence[float] | np.ndarray,
        salinity_psu: Sequence[float] | np.ndarray,
        latitude_deg: float,
        longitude_deg: float,
        *,
        dz_m: float = 1.0,
        max_depth_m: float = MAX_TABLE_DEPTH_M,
    ) -> None:
        d = np.asarray(depth_m, dtype=float)
        t = np.asarray(temperature_c, dtype=float)
        sp = np.asarray(salinity_psu, dtype=float)
        if d.ndim != 1 or d.size < 2 or t.shape != d.shape or sp.shape != d.shape:
            raise ValueError(
                f"depth_m, temperature_c, salinity_psu: expected 1-D arrays of one length >= 2,"
                f" got shapes {d.shape}, {t.shape}, {sp.shape}"
            )
        if not (np.all(np.isfinite(d)) and np.all(np.isfinite(t)) and np.all(np.isfinite(sp))):
            raise ValueError("depth_m, temperature_c, salinity_psu: values must be finite")
        if d[0] != 0.0 or np.any(np.diff(d) <= 0.0):
            raise ValueError(f"depth_m={d.tolist()}: must start at 0 and increase strictly")
        if not (-2.0 <= t.min() and t.max() <= 40.0):
            raise ValueError("temperature_c: values outside the allowed range [-2, 40] degC")
        if not (2.0 <= sp.min() and sp.max() <= 42.0):
            raise ValueError("salinity_psu: values outside the allowed range [2, 42]")
        if not (-90.0 <= latitude_deg <= 90.0):
            raise ValueError(
                f"latitude_deg={latitude_deg!r} is outside the allowed range [-90, 90]"
            )
        if not (0.0 < dz_m <= 100.0):
            raise ValueError(f"dz_m={dz_m!r} is outside the allowed range (0, 100]")
        if not (dz_m <= max_depth_m <= 12_000.0):
            raise ValueError(
                f"max_depth_m={max_depth_m!r} is outside the allowed range [{dz_m}, 12000]"
            )
        self.latitude_deg = float(latitude_deg)
        self.longitude_deg = float(longitude_deg)
        self.dz_m = float(dz_m)
        n = int(round(max_depth_m / dz_m)) + 1
        depth = np.arange(n) * self.dz_m
        self.rho_table = in_situ_density(
            depth, np.interp(depth, d, t), np.interp(depth, d, sp), latitude_deg, longitude_deg
        )
        # increment to the next (deeper) row; the last row repeats the previous slope
        self.drho_table = np.empty_like(self.rho_table)
        self.drho_table[:-1] = np.diff(self.rho_table)
        self.drho_table[-1] = self.drho_table[-2]
        for a in (self.rho_table, self.drho_table):
            a.flags.writeable = False
        self.max_depth_m = float(depth[-1])

    @property
    def depth_table_m(self) -> np.ndarray:
        """Depths (positive metres) of the table rows."""
        return np.arange(self.rho_table.size) * self.dz_m

    def __call__(self, z: float | np.ndarray) -> np.ndarray:
        """rho(z) [kg/m^3] at heights z [m] (negative below the surface), vectorised."""
        f = np.clip(-np.asarray(z, dtype=float) / self.dz_m, 0.0, self.rho_table.size - 1)
        i = np.floor(f)
        ii = i.astype(np.intp)
        return self.rho_table[ii] + (f - i) * self.drho_table[ii]

    def gradient(self, z: float | np.ndarray) -> np.ndarray:
        """d rho / d depth [kg/m^4] (positive when density increases downwards) at z."""
        f = np.clip(-np.asarray(z, dtype=float) / self.dz_m, 0.0, self.rho_table.size - 1)
        return self.drho_table[np.floor(f).astype(np.intp)] / self.dz_m

    def neutral_depth(self, rho_target: float) -> float | None:
        """The height z [m] (<= 0) where rho(z) = ``rho_target``, or None outside the column.

        None when the target is lighter than the surface water (the body floats) or denser
        than the deepest tabulated water (the body sinks to any seabed). When rho(z) is
        not monotonic the shallowest crossing is returned. Root of the tabulated linear
        interpolant by ``scipy.optimize.brentq``.
        """
        target = float(rho_target)
        tab = self.rho_table
        if not np.isfinite(target) or target < tab[0] or target > tab[-1]:
            return None
        if target == tab[0]:
            return 0.0
        above = np.nonzero(tab >= target)[0]
        i = int(above[0])  # first row at least as dense as the target, i >= 1
        lo, hi = -(i - 1) * self.dz_m, -i * self.dz_m  # bracket [hi, lo] in z
        if tab[i] == target:
            return hi
        return float(brentq(lambda z: float(self(z)) - target, hi, lo, xtol=1e-9, rtol=1e-14))


def in_situ_density(
    depth_m: np.ndarray,
    temperature_c: np.ndarray,
    salinity_psu: np.ndarray,
    latitude_deg: float,
    longitude_deg: float,
) -> np.ndarray:
    """In-situ density [kg/m^3] by TEOS-10 from in-situ temperature and practical salinity."""
    p = gsw.p_from_z(-np.asarray(depth_m, dtype=float), latitude_deg)
    sa = gsw.SA_from_SP(salinity_psu, p, longitude_deg, latitude_deg)
    ct = gsw.CT_from_t(sa, temperature_c, p)
    return np.asarray(gsw.rho(sa, ct, p), dtype=float)


@functools.lru_cache(maxsize=32)
def _cached_profile(profile: str, latitude_deg: float, longitude_deg: float) -> DensityProfile:
    rows = np.array(PROFILES[profile], dtype=float)
    return DensityProfile(rows[:, 0], rows[:, 1], rows[:, 2], latitude_deg, longitude_deg)


def density_profile(scenario: Scenario) -> DensityProfile:
    """The density profile of ``scenario.profile_file`` if given (see
    :func:`subsearch_env.oceandata.read_profile`), else of the named ``scenario.profile``, at
    its latitude/longitude (cached)."""
    if getattr(scenario, "profile_file", None) is not None:
        from .oceandata import profile_from_scenario

        return profile_from_scenario(scenario)
    if scenario.profile not in PROFILES:
        raise ValueError(f"profile={scenario.profile!r} is not one of {sorted(PROFILES)}")
    return _cached_profile(scenario.profile, scenario.latitude_deg, scenario.longitude_deg)


def resolved_mass_kg(scenario: Scenario) -> float:
    """Vehicle mass m [kg]: ``scenario.mass_kg`` if set, else (1 + f) rho(z0) V.

    f is ``scenario.mass_excess``, z0 the start depth, V ``scenario.volume_m3``.
    """
    if scenario.mass_kg is not None:
        return float(scenario.mass_kg)
    rho0 = float(density_profile(scenario)(scenario.initial_position_m[2]))
    return (1.0 + scenario.mass_excess) * rho0 * scenario.volume_m3


# ---------------------------------------------------------------------------------------
# seabed
# ---------------------------------------------------------------------------------------
class Seabed:
    """A flat seabed at ``depth_m`` metres below the surface (the plane z = -depth_m).

    Subclasses describe uneven ground by overriding :meth:`depth_at` and setting
    ``is_flat = False``; the drift kernel takes a scalar fast path when ``is_flat``.
    """

    is_flat: ClassVar[bool] = True

    def __init__(self, depth_m: float) -> None:
        if not (np.isfinite(depth_m) and 0.0 < depth_m <= MAX_TABLE_DEPTH_M):
            raise ValueError(
                f"depth_m={depth_m!r} is outside the allowed range (0, {MAX_TABLE_DEPTH_M}]"
            )
        self.depth_m = float(depth_m)

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> Seabed:
        """The scenario's seabed: its ``bathymetry_file`` read as a
        :class:`BathymetrySeabed` (see :mod:`subsearch_env.oceandata`), else the flat seabed
        at ``scenario.seabed_depth_m``."""
        if getattr(scenario, "bathymetry_file", None) is not None:
            from .oceandata import bathymetry_from_scenario

            return bathymetry_from_scenario(scenario)
        return cls(scenario.seabed_depth_m)

    @property
    def max_depth_m(self) -> float:
        """Deepest point [m]."""
        return self.depth_m

    def depth_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Seabed depth [m, positive] below the points (x, y) [m]."""
        return np.full(np.broadcast(np.asarray(x), np.asarray(y)).shape, self.depth_m)

    def __repr__(self) -> str:
        return f"Seabed(depth_m={self.depth_m})"


class BathymetrySeabed(Seabed):
    """Uneven ground: depths on a regular x/y grid, bilinear in between.

    ``depth_m[j, i]`` is the depth (positive metres) at ``(x_m[i], y_m[j])``: rows run
    north along y, columns east along x (the layout of GEBCO lat/lon grids). ``x_m`` and
    ``y_m`` must be uniformly spaced and increasing. Outside the grid the nearest edge value
    is used.

    ``allow_land=True`` admits negative depths (land: height above sea level, as read from
    GEBCO): the bilinear depth is then clipped at 0, so the coastline is the zero crossing
    and a particle that drifts onto land strands at the surface.

    :meth:`depth_at` is compiled (numba; shared among the cores for many points) and gives
    bit-for-bit the result of the numpy formulation kept as ``_depth_at_numpy``.
    """

    is_flat: ClassVar[bool] = False

    def __init__(
        self,
        depth_m: np.ndarray,
        x_m: Sequence[float] | np.ndarray,
        y_m: Sequence[float] | np.ndarray,
        *,
        allow_land: bool = False,
    ) -> None:
        dep = np.array(depth_m, dtype=float)
        xs = np.asarray(x_m, dtype=float)
        ys = np.asarray(y_m, dtype=float)
        if dep.ndim != 2 or dep.shape != (ys.size, xs.size) or min(dep.shape) < 2:
            raise ValueError(
                f"depth_m: expected shape (len(y_m), len(x_m)) = ({ys.size}, {xs.size}) with "
                f"both >= 2, got {dep.shape}"
            )
        lowest_ok = dep.min() > 0.0 or (allow_land and dep.max() > 0.0)
        if not np.all(np.isfinite(dep)) or not lowest_ok or dep.max() > MAX_TABLE_DEPTH_M:
            allowed = "[-inf" if allow_land else "(0"
            raise ValueError(
                f"depth_m: values must lie in the allowed range {allowed}, {MAX_TABLE_DEPTH_M}]"
                + (" with some water (> 0)" if allow_land else "")
            )
        self._has_land = bool(dep.min() <= 0.0)
        for name, c in (("x_m", xs), ("y_m", ys)):
            step = np.diff(c)
            if (
                c.ndim != 1
                or not np.all(np.isfinite(c))
                or np.any(step <= 0)
                or not np.allclose(step, step[0], rtol=1e-9, atol=0.0)
            ):
                raise ValueError(f"{name}: must be finite, increasing and uniformly spaced")
        self.depth_grid_m = dep
        self.depth_grid_m.flags.writeable = False
        self._flat_depth = dep.reshape(-1)
        self.x_m, self.y_m = xs, ys
        self._x0, self._dx = float(xs[0]), float(xs[1] - xs[0])
        self._y0, self._dy = float(ys[0]), float(ys[1] - ys[0])
        self.depth_m = float(dep.max())  # the deepest point; not a flat depth

    @property
    def max_depth_m(self) -> float:
        return float(self.depth_grid_m.max())

    def depth_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        xb = np.asarray(x, dtype=float)
        yb = np.asarray(y, dtype=float)
        shape = xb.shape
        xf, yf = xb, yb
        if xb.ndim != 1 or xb.shape != yb.shape:  # (the drift kernel's call: two columns)
            xb, yb = np.broadcast_arrays(xb, yb)
            shape = xb.shape
            xf, yf = xb.flatten(), yb.flatten()  # (copies: no broadcast views to numba)
        out = np.empty(xf.size)
        ny, nx = self.depth_grid_m.shape
        kernel = _bilinear_parallel if xf.size >= _BILINEAR_PARALLEL_MIN else _bilinear_serial
        kernel(xf, yf, self._flat_depth, nx, ny, self._x0, self._dx, self._y0, self._dy,
               self._has_land, out)
        return out.reshape(shape)

    def _depth_at_numpy(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """:meth:`depth_at` in numpy: the reference the compiled code reproduces exactly
        (tests compare the two)."""
        ny, nx = self.depth_grid_m.shape
        xb, yb = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        shape = xb.shape
        fx = np.subtract(xb.reshape(-1), self._x0)
        fx /= self._dx
        np.clip(fx, 0.0, nx - 1, out=fx)
        fy = np.subtract(yb.reshape(-1), self._y0)
        fy /= self._dy
        np.clip(fy, 0.0, ny - 1, out=fy)
        i = np.minimum(fx.astype(np.intp), nx - 2)
        j = np.minimum(fy.astype(np.intp), ny - 2)
        fx -= i  # weights in [0, 1]
        fy -= j
        k = j * nx
        k += i
        d = self._flat_depth
        south = d.take(k)  # (i, j), then (i + 1, j), (i, j + 1), (i + 1, j + 1)
        k += 1
        se = d.take(k)
        k += nx
        ne = d.take(k)
        k -= 1
        north = d.take(k)
        se -= south  # bilinear as two lerps in x, then one in y
        se *= fx
        south += se
        ne -= north
        ne *= fx
        north += ne
        north -= south
        north *= fy
        south += north
        if self._has_land:
            np.maximum(south, 0.0, out=south)
        return south.reshape(shape)

    def __repr__(self) -> str:
        return f"BathymetrySeabed(shape={self.depth_grid_m.shape}, max_depth_m={self.max_depth_m})"


# bilinear seabed depth, compiled (the arithmetic of BathymetrySeabed._depth_at_numpy), by
# blocks of points in two loops: cell and weights into scratch rows, then the blend (~15%
# faster than one loop: the out-of-order core overlaps more points)
_BILINEAR_BLOCK = 512
_BILINEAR_TASK = 2 * _BILINEAR_BLOCK
"""Points per parallel task."""
_BILINEAR_PARALLEL_MIN = 4 * _BILINEAR_TASK
"""Points from which the bilinear look-up is shared among the cores (fewer: one thread)."""
_u = np.uint64


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _bilinear_rows(lo, hi, x, y, d, nx, ny, x0, dx, y0, dy, has_land, out):  # pragma: no cover
    """out[p] <- the depth at (x[p], y[p]), p in [lo, hi): fractional node f = (c - c0) / step
    clipped to the grid, lower node min(floor f, n - 2), two lerps in x then one in y
    (a + w (b - a)); clipped at 0 if ``has_land``. NaN coordinates give NaN."""
    cell = np.empty(_BILINEAR_BLOCK, dtype=np.uint64)
    wx = np.empty(_BILINEAR_BLOCK)
    wy = np.empty(_BILINEAR_BLOCK)
    row = _u(nx)
    one = _u(1)
    for start in range(lo, hi, _BILINEAR_BLOCK):
        cnt = min(_BILINEAR_BLOCK, hi - start)
        for j in range(cnt):
            fx = (x[start + j] - x0) / dx
            fx = 0.0 if fx < 0.0 else fx  # (NaN stays NaN)
            fx = nx - 1.0 if fx > nx - 1.0 else fx
            fy = (y[start + j] - y0) / dy
            fy = 0.0 if fy < 0.0 else fy
            fy = ny - 1.0 if fy > ny - 1.0 else fy
            i = min(int(fx), nx - 2) if fx >= 0.0 else 0
            k = min(int(fy), ny - 2) if fy >= 0.0 else 0
            wx[j] = fx - i
            wy[j] = fy - k
            cell[j] = _u(k * nx + i)
        for j in range(cnt):
            k = cell[j]
            south = d[k]
            south += (d[k + one] - south) * wx[j]
            north = d[k + row]
            north += (d[k + row + one] - north) * wx[j]
            south += (north - south) * wy[j]
            if has_land and south < 0.0:
                south = 0.0
            out[start + j] = south


@njit(cache=True, nogil=True, error_model="numpy")
def _bilinear_serial(x, y, d, nx, ny, x0, dx, y0, dy, has_land, out):  # pragma: no cover
    """Bilinear depth at every point (_bilinear_rows), on one thread."""
    _bilinear_rows(0, x.size, x, y, d, nx, ny, x0, dx, y0, dy, has_land, out)


@njit(cache=True, nogil=True, parallel=True, error_model="numpy")
def _bilinear_parallel(x, y, d, nx, ny, x0, dx, y0, dy, has_land, out):  # pragma: no cover
    """Bilinear depth at every point, tasks of points shared among the cores (each point
    is independent: the result does not depend on the split)."""
    n = x.size
    for task in prange((n + _BILINEAR_TASK - 1) // _BILINEAR_TASK):
        lo = task * _BILINEAR_TASK
        _bilinear_rows(lo, min(lo + _BILINEAR_TASK, n), x, y, d, nx, ny, x0, dx, y0, dy,
                       has_land, out)


# ---------------------------------------------------------------------------------------
# currents
# ---------------------------------------------------------------------------------------
@runtime_checkable
class Current(Protocol):
    """A horizontal water-velocity field.

    ``velocity(positions, t)`` takes positions (n, 3) [m] and the time(s) t [s] (a float or
    an (n,) array, seconds since loss of contact) and returns (n, 2) velocities (u east,
    v north) [m/s]. ``is_uniform`` promises the field is the same everywhere and always,
    so the drift kernel evaluates it once per call instead of every sub-step.
    """

    is_uniform: bool

    def velocity(self, positions: np.ndarray, t: float | np.ndarray) -> np.ndarray: ...


class UniformCurrent:
    """The same current (u east, v north) [m/s] everywhere and at all times."""

    is_uniform: ClassVar[bool] = True

    def __init__(self, u: float, v: float) -> None:
        for name, val in (("u", u), ("v", v)):
            if not (np.isfinite(val) and -5.0 <= val <= 5.0):
                raise ValueError(f"{name}={val!r} is outside the allowed range [-5.0, 5.0] m/s")
        self.u, self.v = float(u), float(v)

    def velocity(self, positions: np.ndarray, t: float | np.ndarray) -> np.ndarray:
        out = np.empty((np.shape(positions)[0], 2))
        out[:, 0] = self.u
        out[:, 1] = self.v
        return out

    def __repr__(self) -> str:
        return f"UniformCurrent(u={self.u}, v={self.v})"
