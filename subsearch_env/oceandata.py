"""Real ocean data on the local frame: Copernicus currents, GEBCO bathymetry, T/S profiles.

Also the tabulated models the readers fill, which :mod:`subsearch_env.ocean` re-exports:
:class:`DensityProfile` (rho(z) by TEOS-10, tabulated), :class:`Seabed` (flat) and
:class:`BathymetrySeabed` (bilinear depths, compiled). This module does not import
:mod:`subsearch_env.ocean`.

Search planners bring gridded data; this module reads it with xarray, checks it, and maps it
once onto the package's local frame so the drift kernel only does index arithmetic.

**Local frame.** x east, y north [m] from the grid's south-west corner, which sits at
(``Scenario.latitude_deg``, ``Scenario.longitude_deg``). Longitude/latitude map to x/y by a
local equirectangular projection with the WGS84 radii of curvature at the anchor latitude
phi0 (:class:`LocalFrame`):

    x = N(phi0) cos(phi0) (lon - lon0) pi/180,    y = M(phi0) (lat - lat0) pi/180

(M meridional, N prime-vertical radius). It is linear in lon and in lat, so a regular lon/lat
grid is a regular x/y grid. Its error grows as the lon scale changes with latitude: about
(x y / R) tan(phi0) at (x, y), i.e. ~12 m at 10 km x 10 km and ~110 m at 30 km x 30 km
at 38 degN. Fine for the tens of km of a search area; not for a basin.

**Currents** (:func:`read_current`, :class:`GriddedCurrent`): a Copernicus Marine (CMEMS)
NetCDF file with ``uo``, ``vo`` [m/s] on ``longitude``/``latitude`` and optionally ``depth``
[m, positive down] and ``time`` (CF datetimes; mapped to seconds since
``Scenario.loss_of_contact_time``). Multilinear interpolation in x, y, depth and time.
Behaviour at the edges of the data, chosen so nothing is silently invented:

* NaN cells below the model's sea floor take the value of the deepest valid level above
  them (OpenDrift's "fill towards the sea floor"): the bathymetry, not the current file's
  mask, decides where the bottom is.
* Land (a water column with no valid value at any depth and time) carries zero current: the
  current falls linearly to 0 across the last grid cell before the coast, so advected
  particles slow to a stop at the coast. (The per-particle perturbation and diffusion are
  not stopped by it: give a bathymetry file to strand particles that reach land.) A last
  known position on land is an error.
* A time step with no valid value anywhere is an error.
* The file must cover the search grid horizontally (else an error); particles that drift
  beyond the file's extent see the current at its nearest edge. Above the shallowest level
  the shallowest value is used, below the deepest level the deepest; the deepest level must
  reach the last known depth (else an error).
* A time-dependent file must cover [0, horizon_s] after the loss of contact (else an error
  when the model is built); asking for a time outside the file's span later (a longer
  simulation) raises :class:`ValueError` rather than extrapolating. A file with a single time
  step is used as a steady field.
* ``units`` other than m/s are an error (none given: m/s is assumed).

**Bathymetry** (:func:`read_bathymetry`): a GEBCO NetCDF grid, ``elevation`` [m, negative
below sea level] on ``lat``/``lon``, becomes a :class:`~subsearch_env.ocean.BathymetrySeabed`
(depth = -elevation, bilinear). Land (elevation >= 0) is a seabed at the surface: a particle
that drifts onto it strands there (rests at z = 0). NaN elevations are an error; the grid
must cover the search grid.

**Density** (:func:`read_profile`): a temperature/salinity profile gives rho(z) through gsw
(:class:`~subsearch_env.ocean.DensityProfile`). CSV: columns ``depth_m``, ``salinity_psu``
(practical salinity) and either ``temperature_c`` (in-situ, as a CTD records it) or
``potential_temperature_c``; lines starting with ``#`` are comments. NetCDF: the CMEMS
variables ``thetao`` (potential temperature, degC) and ``so`` (practical salinity) on
``depth`` (any ``time``/``latitude``/``longitude`` axes are averaged, ignoring NaN; levels
without data are dropped). The shallowest values are held up to the surface, the deepest
below the last level.

**Engines.** The reader picks the xarray engine from the file's signature: NetCDF3 classic
files (``CDF``) with ``scipy`` (a core dependency), NetCDF4/HDF5 files (what CMEMS and GEBCO
deliver) with ``h5netcdf``, which needs ``h5py`` (``pip install "h5netcdf[h5py]"``); a
missing h5py is reported as such. The bundled samples are NetCDF3 so they read on any
install.

**Fetching the paper's Ionian Sea data.** Currents, with the Copernicus Marine toolbox
(``pip install copernicusmarine``; free account): the Mediterranean analysis/forecast
product MEDSEA_ANALYSISFORECAST_PHY_006_013, its hourly 3-D currents (the surface-only
``..._4.2km_PT1H-m`` would not reach a submersible at depth; ``..._4.2km_P1D-m`` are daily
3-D means). It keeps about the last two years; for older dates use the reanalysis
MEDSEA_MULTIYEAR_PHY_006_004::

    copernicusmarine subset --dataset-id cmems_mod_med_phy-cur_anfc_4.2km-3D_PT1H-m \\
        --variable uo --variable vo \\
        --minimum-longitude 18.85 --maximum-longitude 19.35 \\
        --minimum-latitude 37.90 --maximum-latitude 38.25 \\
        --minimum-depth 0 --maximum-depth 4000 \\
        --start-datetime 2024-06-01T00:00:00 --end-datetime 2024-06-02T12:00:00 \\
        --output-filename ionian-currents.nc

(the box holds the 14.4 km grid of ``paper-neutral`` anchored at 38 degN, 19 degE with a
margin for the drift; the window holds loss of contact + the search horizon; pass the
file as ``current_file`` and the loss of contact as ``loss_of_contact_time``).
Temperature and salinity for a profile: the same product's
``cmems_mod_med_phy-tem_anfc_4.2km_P1D-m`` (``thetao``) and
``cmems_mod_med_phy-sal_anfc_4.2km_P1D-m`` (``so``) over the same box and a day, merged into
one file (``xarray.merge``), or a CTD cast (e.g. from NCEI) as CSV. Bathymetry: a GEBCO grid
subset as NetCDF from the GEBCO download app (download.gebco.net) over the same box.
"""

from __future__ import annotations

import csv
import functools
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, ClassVar

import gsw
import numpy as np
from numba import njit, prange
from scipy.optimize import brentq

from .scenario import parse_utc

if TYPE_CHECKING:
    import xarray as xr

    from .scenario import Scenario

# ---------------------------------------------------------------------------------------
# density of the water column (re-exported by subsearch_env.ocean)
# ---------------------------------------------------------------------------------------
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
        :class:`BathymetrySeabed` (:func:`read_bathymetry`), else the flat seabed
        at ``scenario.seabed_depth_m``."""
        if getattr(scenario, "bathymetry_file", None) is not None:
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



# WGS84 ellipsoid
_WGS84_A = 6_378_137.0
_WGS84_F = 1.0 / 298.257223563
_WGS84_E2 = _WGS84_F * (2.0 - _WGS84_F)

_LON_NAMES = ("longitude", "lon")
_LAT_NAMES = ("latitude", "lat")
_DEPTH_NAMES = ("depth",)
_TIME_NAMES = ("time",)
_VELOCITY_UNITS = {"m s-1", "m/s", "m.s-1", "m s**-1", "m.s**-1", "meter second-1",
                   "meters per second", "m s^-1", "ms-1"}
_UNIFORM_RTOL = 1e-3  # coordinate spacing this close to constant counts as regular


# ---------------------------------------------------------------------------------------
# local frame
# ---------------------------------------------------------------------------------------
class LocalFrame:
    """Local equirectangular projection anchored at the grid's south-west corner.

    ``x = (lon - lon0) * m_per_deg_lon``, ``y = (lat - lat0) * m_per_deg_lat`` with the WGS84
    meridional and prime-vertical radii of curvature at the anchor latitude (see the module
    docstring for the error). Longitudes are compared modulo 360, so a file in [0, 360)
    and an anchor in [-180, 180) agree.
    """

    def __init__(self, latitude_deg: float, longitude_deg: float) -> None:
        if not (math.isfinite(latitude_deg) and -89.0 <= latitude_deg <= 89.0):
            raise ValueError(
                f"latitude_deg={latitude_deg!r} is outside the allowed range [-89, 89] "
                "for a local frame"
            )
        if not (math.isfinite(longitude_deg) and -180.0 <= longitude_deg <= 360.0):
            raise ValueError(
                f"longitude_deg={longitude_deg!r} is outside the allowed range [-180, 360]"
            )
        self.latitude_deg = float(latitude_deg)
        self.longitude_deg = float(longitude_deg)
        phi = math.radians(self.latitude_deg)
        w = math.sqrt(1.0 - _WGS84_E2 * math.sin(phi) ** 2)
        meridional = _WGS84_A * (1.0 - _WGS84_E2) / w**3
        prime_vertical = _WGS84_A / w
        self.m_per_deg_lat = meridional * math.pi / 180.0
        """Metres per degree of latitude at the anchor."""
        self.m_per_deg_lon = prime_vertical * math.cos(phi) * math.pi / 180.0
        """Metres per degree of longitude at the anchor."""

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> LocalFrame:
        """The frame anchored at ``scenario.latitude_deg``, ``scenario.longitude_deg``."""
        return cls(scenario.latitude_deg, scenario.longitude_deg)

    def x_of_lon(self, lon: float | np.ndarray) -> np.ndarray:
        """x [m] east of the anchor of longitudes [deg] (wrapped to within 180 deg of it)."""
        d = (np.asarray(lon, dtype=float) - self.longitude_deg + 180.0) % 360.0 - 180.0
        return d * self.m_per_deg_lon

    def y_of_lat(self, lat: float | np.ndarray) -> np.ndarray:
        """y [m] north of the anchor of latitudes [deg]."""
        return (np.asarray(lat, dtype=float) - self.latitude_deg) * self.m_per_deg_lat

    def to_xy(self, lon, lat) -> tuple[np.ndarray, np.ndarray]:
        """(x, y) [m] of (lon, lat) [deg]."""
        return self.x_of_lon(lon), self.y_of_lat(lat)

    def to_lonlat(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """(lon, lat) [deg] of local (x, y) [m]; lon in the anchor's convention."""
        lon = self.longitude_deg + np.asarray(x, dtype=float) / self.m_per_deg_lon
        lat = self.latitude_deg + np.asarray(y, dtype=float) / self.m_per_deg_lat
        return lon, lat

    def __repr__(self) -> str:
        return f"LocalFrame(latitude_deg={self.latitude_deg}, longitude_deg={self.longitude_deg})"


# ---------------------------------------------------------------------------------------
# gridded current
# ---------------------------------------------------------------------------------------
def _regular(c: np.ndarray) -> bool:
    if c.size < 2:
        return True
    step = np.diff(c)
    mean = (c[-1] - c[0]) / (c.size - 1)
    return bool(mean > 0 and np.all(np.abs(step - mean) <= _UNIFORM_RTOL * mean))


class _Axis:
    """Lower node and weight along one coordinate axis, by index arithmetic.

    Uniform axes: f = (c - c0) / step. Irregular axes (CMEMS depth levels): a look-up table
    on a fine uniform grid of half the smallest spacing gives the node at or below the start
    of the fine cell, and one comparison with the next node corrects it (a fine cell holds
    at most one node); ``np.interp`` only for axes whose table would be huge.
    """

    _MAX_TABLE = 2_000_000

    def __init__(self, name: str, coords: np.ndarray, stride: int) -> None:
        self.name = name
        self.coords = coords
        self.n = coords.size
        self.stride = stride
        self.uniform = _regular(coords)
        self.c0 = float(coords[0])
        self.inv_step = (self.n - 1) / float(coords[-1] - coords[0]) if self.n > 1 else 0.0
        self.table = None
        if not self.uniform:
            spacing = np.diff(coords)
            h = float(spacing.min()) / 2.0
            m = int(math.ceil((coords[-1] - coords[0]) / h)) + 1
            if m <= self._MAX_TABLE:
                fine = self.c0 + h * np.arange(m)
                self.table = np.clip(
                    np.searchsorted(coords, fine, side="right") - 1, 0, self.n - 2
                ).astype(np.intp)
                self.inv_h = 1.0 / h
                self.m = m
                self.lower = np.ascontiguousarray(coords[:-1])
                self.upper = np.ascontiguousarray(coords[1:])
                self.inv_spacing = 1.0 / spacing

    def locate(self, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Lower node index i (<= n - 2) and weight w in [0, 1] of coordinates c: the value
        there is (1 - w) f[i] + w f[i + 1]; constant beyond the ends."""
        if self.uniform:
            f = np.subtract(c, self.c0)
            f *= self.inv_step
            np.clip(f, 0.0, self.n - 1.0, out=f)
            i = f.astype(np.intp)
            np.minimum(i, self.n - 2, out=i)
            f -= i
            return i, f
        if self.table is None:
            f = np.interp(c, self.coords, np.arange(self.n, dtype=float))
            i = np.minimum(f.astype(np.intp), self.n - 2)
            return i, f - i
        q = np.subtract(c, self.c0)
        q *= self.inv_h
        np.clip(q, 0.0, self.m - 1.0, out=q)
        i = self.table.take(q.astype(np.intp))
        i += c >= self.upper.take(i)
        np.minimum(i, self.n - 2, out=i)
        w = np.subtract(c, self.lower.take(i))
        w *= self.inv_spacing.take(i)
        np.clip(w, 0.0, 1.0, out=w)
        return i, w


# ---------------------------------------------------------------------------------------
# compiled interpolation (the same arithmetic as _Axis.locate and GriddedCurrent._blend)
# ---------------------------------------------------------------------------------------
# Blocks of particles in short loops over scratch rows: the coordinates copied out of the
# (n, 3) positions, then per axis one loop (its kind decided once per block, so uniform
# axes vectorise) for the lower node and weight, then one loop blends the corners pairwise.
# (Against one loop doing everything per particle: 1.3x (3-D) to 1.7x (4-D) faster on one
# core; the out-of-order core overlaps more particles and the locating vectorises.) An
# axis that is off (a single node, or time in the blended-slab case) has node 0 and weight
# -0.0: a + (a - a) (-0.0) is exactly a (signed zeros included), so skipping it, as
# GriddedCurrent._blend does, needs no branch in the blend. (Arrays handed to an inlined
# helper per particle, inside branches, would cost numba reference-count updates, ~50 ns a
# particle: helpers with arrays are called once per block and axis.)
_OFF, _UNIFORM, _TABLE, _SEARCH = 0, 1, 2, 3  # axis kinds
_KIND, _N, _M, _STRIDE = 0, 1, 2, 3  # int64 columns of the axis rows (x, y, depth, time)
_C0, _INV = 0, 1  # float64 columns: first node, 1 / step (uniform) or 1 / h (table)
_IBLOCK = 256
"""Particles per block of the interpolation (its scratch rows stay in the L1 cache)."""
_ITASK = 4 * _IBLOCK
"""Particles per parallel task."""
_PARALLEL_MIN = 4 * _ITASK
"""Particles from which the tasks are shared among the cores (fewer: one thread)."""
_u = np.uint64


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _locate_rows(src, cnt, kind, c0, inv, n, m, table, lower, upper, inv_spacing, coords,
                 nodes, weights):  # pragma: no cover
    """nodes[j], weights[j] <- the lower node i and weight w (as _Axis.locate) of the
    coordinates src[j], j < cnt, on an axis of the given kind:

    * uniform: f = (c - c0) / step clipped to [0, n - 1], i = min(floor f, n - 2),
      w = f - i;
    * irregular, look-up table (inv = 1 / h): the node at or below the start of the fine
      cell, one comparison with the next node, w = (c - c_i) / (c_i+1 - c_i) clipped to
      [0, 1];
    * irregular, bisection (a table would be too big), with np.interp(c, coords,
      arange(n))'s arithmetic: f = (1 / (c_j+1 - c_j)) (c - c_j) + j, then as uniform;
    * off: i = 0, w = -0.0.

    NaN coordinates give node 0 and a NaN weight (a NaN result)."""
    if kind == _UNIFORM:
        top = n - 1.0
        for j in range(cnt):
            f = (src[j] - c0) * inv
            f = 0.0 if f < 0.0 else f
            f = top if f > top else f
            i = min(int(f), n - 2) if f >= 0.0 else 0  # (f >= 0 is false for NaN)
            nodes[j] = i
            weights[j] = f - i
    elif kind == _TABLE:
        top = m - 1.0
        for j in range(cnt):
            c = src[j]
            q = (c - c0) * inv
            q = 0.0 if q < 0.0 else q
            q = top if q > top else q
            i = table[_u(int(q)) if q >= 0.0 else _u(0)]
            i += 1 if c >= upper[_u(i)] else 0
            i = min(i, n - 2)
            w = (c - lower[_u(i)]) * inv_spacing[_u(i)]
            w = 0.0 if w < 0.0 else w
            nodes[j] = i
            weights[j] = 1.0 if w > 1.0 else w
    elif kind == _SEARCH:
        for j in range(cnt):
            c = src[j]
            if c != c:
                f = c
            elif c <= coords[0]:
                f = 0.0
            elif c >= coords[n - 1]:
                f = n - 1.0
            else:
                below = 0  # coords[below] < c < coords[above]
                above = n - 1
                while above - below > 1:
                    mid = (below + above) >> 1
                    if coords[mid] <= c:
                        below = mid
                    else:
                        above = mid
                if coords[below] == c:
                    f = float(below)
                else:
                    slope = (float(below + 1) - float(below)) / (coords[below + 1]
                                                                  - coords[below])
                    f = slope * (c - coords[below]) + float(below)
            i = min(int(f), n - 2) if f >= 0.0 else 0
            nodes[j] = i
            weights[j] = f - i
    else:
        for j in range(cnt):
            nodes[j] = 0
            weights[j] = -0.0


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _bilinear(F, b, dx, dy, wx, wy):  # pragma: no cover
    """(u, v) blended from the 4 nodes F[b + {0, dx} + {0, dy}] (interleaved u, v; uint64
    offsets), pairwise a + (b - a) w: x first, then y."""
    o = _u(1)
    u0 = F[b]
    u0 += (F[b + dx] - u0) * wx
    v0 = F[b + o]
    v0 += (F[b + dx + o] - v0) * wx
    u1 = F[b + dy]
    u1 += (F[b + dy + dx] - u1) * wx
    v1 = F[b + dy + o]
    v1 += (F[b + dy + dx + o] - v1) * wx
    return u0 + (u1 - u0) * wy, v0 + (v1 - v0) * wy


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _trilinear(F, b, dx, dy, dz, wx, wy, wz):  # pragma: no cover
    """(u, v) blended from the 8 nodes F[b + {0, dx} + {0, dy} + {0, dz}]: the two
    :func:`_bilinear` layers, then depth."""
    u0, v0 = _bilinear(F, b, dx, dy, wx, wy)
    u2, v2 = _bilinear(F, b + dz, dx, dy, wx, wy)
    return u0 + (u2 - u0) * wz, v0 + (v2 - v0) * wz


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _velocity_rows(lo, hi, pos, times, F, AI, AF, z_table, z_lower, z_upper, z_inv,
                   z_coords, t_table, t_lower, t_upper, t_inv, t_coords, with_time,
                   out):  # pragma: no cover
    """out[p] <- the field at the particles p in [lo, hi), by blocks of _IBLOCK: the nodes
    and weights along x, y, depth and, if ``with_time``, time (times[p]), then the blends
    in the order of GriddedCurrent._blend (x first, time last)."""
    kt = AI[3, _KIND] if with_time else _OFF
    sy, sz, st = AI[1, _STRIDE], AI[2, _STRIDE], AI[3, _STRIDE]
    dx = _u(2 if AI[0, _KIND] != _OFF else 0)  # offsets of the upper node (interleaved)
    dy = _u(2 * sy if AI[1, _KIND] != _OFF else 0)
    dz = _u(2 * sz if AI[2, _KIND] != _OFF else 0)
    dt = _u(2 * st)
    coord = np.empty((3, _IBLOCK))  # x, y, depth
    nodes = np.empty((4, _IBLOCK), dtype=np.int64)  # x, y, depth, time
    weights = np.empty((4, _IBLOCK))
    corner = np.empty(_IBLOCK, dtype=np.uint64)  # flat index of the lower corner
    for start in range(lo, hi, _IBLOCK):
        cnt = min(_IBLOCK, hi - start)
        for j in range(cnt):
            coord[0, j] = pos[start + j, 0]
            coord[1, j] = pos[start + j, 1]
            coord[2, j] = -pos[start + j, 2]
        _locate_rows(coord[0], cnt, AI[0, _KIND], AF[0, _C0], AF[0, _INV], AI[0, _N],
                     AI[0, _M], z_table, z_lower, z_upper, z_inv, z_coords, nodes[0],
                     weights[0])  # (x, y: uniform or off; the depth arrays are unused)
        _locate_rows(coord[1], cnt, AI[1, _KIND], AF[1, _C0], AF[1, _INV], AI[1, _N],
                     AI[1, _M], z_table, z_lower, z_upper, z_inv, z_coords, nodes[1],
                     weights[1])
        _locate_rows(coord[2], cnt, AI[2, _KIND], AF[2, _C0], AF[2, _INV], AI[2, _N],
                     AI[2, _M], z_table, z_lower, z_upper, z_inv, z_coords, nodes[2],
                     weights[2])
        _locate_rows(times[start if with_time else 0:], cnt, kt, AF[3, _C0], AF[3, _INV],
                     AI[3, _N], AI[3, _M], t_table, t_lower, t_upper, t_inv, t_coords,
                     nodes[3], weights[3])
        for j in range(cnt):
            corner[j] = _u(2 * (nodes[0, j] + nodes[1, j] * sy + nodes[2, j] * sz
                                + nodes[3, j] * st))
        if with_time:
            for j in range(cnt):
                b = corner[j]
                wx, wy, wz = weights[0, j], weights[1, j], weights[2, j]
                u, v = _trilinear(F, b, dx, dy, dz, wx, wy, wz)
                u1, v1 = _trilinear(F, b + dt, dx, dy, dz, wx, wy, wz)
                out[start + j, 0] = u + (u1 - u) * weights[3, j]
                out[start + j, 1] = v + (v1 - v) * weights[3, j]
        else:
            for j in range(cnt):
                out[start + j, 0], out[start + j, 1] = _trilinear(
                    F, corner[j], dx, dy, dz, weights[0, j], weights[1, j], weights[2, j]
                )


@njit(cache=True, nogil=True, error_model="numpy")
def _velocity_serial(pos, times, F, AI, AF, z_table, z_lower, z_upper, z_inv, z_coords,
                     t_table, t_lower, t_upper, t_inv, t_coords, with_time,
                     out):  # pragma: no cover
    """The interpolated field at every particle (_velocity_rows), on one thread."""
    _velocity_rows(0, pos.shape[0], pos, times, F, AI, AF, z_table, z_lower, z_upper, z_inv,
                   z_coords, t_table, t_lower, t_upper, t_inv, t_coords, with_time, out)


@njit(cache=True, nogil=True, parallel=True, error_model="numpy")
def _velocity_parallel(pos, times, F, AI, AF, z_table, z_lower, z_upper, z_inv, z_coords,
                       t_table, t_lower, t_upper, t_inv, t_coords, with_time,
                       out):  # pragma: no cover
    """The interpolated field at every particle, tasks of _ITASK particles shared among
    the cores (each particle is independent: the result does not depend on the split)."""
    n = pos.shape[0]
    for task in prange((n + _ITASK - 1) // _ITASK):
        lo = task * _ITASK
        _velocity_rows(lo, min(lo + _ITASK, n), pos, times, F, AI, AF, z_table, z_lower,
                       z_upper, z_inv, z_coords, t_table, t_lower, t_upper, t_inv, t_coords,
                       with_time, out)


@njit(cache=True, nogil=True, error_model="numpy")
def _slab_kernel(t, AI, AF, z_table, z_lower, z_upper, z_inv, z_coords, t_table, t_lower,
                 t_upper, t_inv, t_coords, G, out):  # pragma: no cover
    """out <- the field at time t blended from the two time slices of G (nt, 2 size) that
    bracket it, as GriddedCurrent._slab_numpy does: lo + (hi - lo) w, the product of the
    complex numpy code (hi - lo) * (w + 0j) written out ((re w - im 0), (re 0 + im w))."""
    nodes = np.empty(1, dtype=np.int64)
    weights = np.empty(1)
    _locate_rows(np.full(1, t), 1, AI[3, _KIND], AF[3, _C0], AF[3, _INV], AI[3, _N],
                 AI[3, _M], t_table, t_lower, t_upper, t_inv, t_coords, nodes, weights)
    q, w = nodes[0], weights[0]
    lo = G[q]
    hi = G[q + 1]
    for k in range(out.size // 2):
        re = hi[2 * k] - lo[2 * k]
        im = hi[2 * k + 1] - lo[2 * k + 1]
        out[2 * k] = (re * w - im * 0.0) + lo[2 * k]
        out[2 * k + 1] = (re * 0.0 + im * w) + lo[2 * k + 1]


_NO_TIMES = np.zeros(1)  # stand-ins for unused kernel arguments
_NO_TABLE = np.zeros(1, dtype=np.intp)
_NO_ROW = np.zeros(1)


def _kernel_axes(axes: list[_Axis | None]) -> tuple[np.ndarray, ...]:
    """The compiled interpolation's description of the axes x, y, depth, time (None: off):
    int64 rows (kind, n, m, stride), float64 rows (c0, 1/step or 1/h), and for depth and
    time the look-up table, the rows (lower, upper, 1/spacing) and the node coordinates."""
    ai = np.zeros((4, 4), dtype=np.int64)
    af = np.zeros((4, 2))
    extra: list[np.ndarray] = []
    for r, a in enumerate(axes):
        table, coords = _NO_TABLE, _NO_ROW
        rows = [_NO_ROW, _NO_ROW, _NO_ROW]
        if a is not None and a.n > 1:
            ai[r, _N], ai[r, _STRIDE] = a.n, a.stride
            coords = np.ascontiguousarray(a.coords, dtype=np.float64)
            if a.uniform:
                ai[r, _KIND] = _UNIFORM
                af[r] = a.c0, a.inv_step
            elif a.table is not None:
                ai[r, _KIND], ai[r, _M] = _TABLE, a.m
                af[r] = a.c0, a.inv_h
                table = np.ascontiguousarray(a.table, dtype=np.intp)
                rows = [np.ascontiguousarray(v, dtype=np.float64)
                        for v in (a.lower, a.upper, a.inv_spacing)]
            else:
                ai[r, _KIND] = _SEARCH
        if r >= 2:
            extra += [table, *rows, coords]
    assert ai[0, _KIND] != _TABLE and ai[0, _KIND] != _SEARCH  # x, y: uniform (checked)
    assert ai[1, _KIND] != _TABLE and ai[1, _KIND] != _SEARCH
    return (ai, af, *extra)


class _Buffers:
    """Scratch arrays of one particle count, reused across calls (kept small in cache)."""

    def __init__(self, n: int, depth: int) -> None:
        self.n = n
        self.idx = np.empty(n, dtype=np.intp)
        self.ib = np.empty(n, dtype=np.intp)
        self.vals = [np.empty(n, dtype=np.complex128) for _ in range(depth + 1)]
        self.w = [np.empty((n, 2)) for _ in range(depth)]


class GriddedCurrent:
    """A current field on a regular local x/y grid, optionally with depth and time axes.

    Parameters
    ----------
    u, v:
        East and north velocity [m/s], shape ``(nt,)?(nz,)? (ny, nx)``: the time axis first
        if ``time_s`` is given, then the depth axis if ``depth_m`` is given, then y (north)
        and x (east). Must be finite (the file reader fills NaN before, see the module
        docstring).
    x_m, y_m:
        Increasing, uniformly spaced node coordinates [m] of the local frame.
    depth_m:
        Increasing node depths [m, positive down] (any spacing), or None: the field is the
        same at every depth.
    time_s:
        Increasing node times [s since loss of contact] (any spacing), or None: steady.
    source:
        Name used in error messages (the file).
    land:
        Optional (ny, nx) boolean mask of land nodes (informational; the reader sets it).

    ``velocity(positions, t)`` interpolates multilinearly, compiled (numba; shared among
    the cores from a few thousand particles): the lower node and weight along each axis
    come from index arithmetic (a look-up table for irregular depth/time axes), the 2^k
    corner values (stored as interleaved u, v pairs) are blended pairwise (``a + w (b - a)``,
    x first, time last, so a uniform field is reproduced exactly). The result is
    bit-for-bit that of the numpy formulation kept as ``_velocity_numpy`` (the tests
    compare them). Positions beyond the horizontal grid or the depth range see the
    nearest edge value; a time outside ``time_s`` raises ``ValueError``. When every
    particle has the same time (the usual case), the two bracketing time slices are blended
    once on the grid and the interpolation is spatial only. ``is_uniform`` is true when
    every node holds the same velocity, which lets the drift kernel fold the field into the
    mean current once (nothing depends on time then, so no time is checked). The blended
    slice is cached on the instance: one instance must not be called from several threads
    at once (processes are fine).
    """

    def __init__(
        self,
        u: np.ndarray,
        v: np.ndarray,
        x_m: Sequence[float] | np.ndarray,
        y_m: Sequence[float] | np.ndarray,
        depth_m: Sequence[float] | np.ndarray | None = None,
        time_s: Sequence[float] | np.ndarray | None = None,
        *,
        source: str = "current",
        land: np.ndarray | None = None,
    ) -> None:
        self.source = str(source)
        xs = np.asarray(x_m, dtype=float)
        ys = np.asarray(y_m, dtype=float)
        zs = None if depth_m is None else np.asarray(depth_m, dtype=float)
        ts = None if time_s is None else np.asarray(time_s, dtype=float)
        for name, c, regular in (("x_m", xs, True), ("y_m", ys, True), ("depth_m", zs, False),
                                 ("time_s", ts, False)):
            if c is None:
                continue
            if c.ndim != 1 or c.size < 1 or not np.all(np.isfinite(c)):
                raise ValueError(f"{self.source}: {name} must be a non-empty 1-D finite array")
            if c.size > 1 and np.any(np.diff(c) <= 0):
                raise ValueError(f"{self.source}: {name} must increase strictly")
            if regular and not _regular(c):
                raise ValueError(f"{self.source}: {name} must be uniformly spaced")
        shape = (() if ts is None else (ts.size,)) + (() if zs is None else (zs.size,))
        shape += (ys.size, xs.size)
        uu = np.asarray(u, dtype=float)
        vv = np.asarray(v, dtype=float)
        if uu.shape != shape or vv.shape != shape:
            raise ValueError(
                f"{self.source}: u, v must have shape {shape} ((time,) (depth,) y, x), got "
                f"{uu.shape}, {vv.shape}"
            )
        if not (np.all(np.isfinite(uu)) and np.all(np.isfinite(vv))):
            raise ValueError(f"{self.source}: u, v must be finite (fill NaN cells first)")
        if max(np.abs(uu).max(), np.abs(vv).max()) > 10.0:
            raise ValueError(
                f"{self.source}: |u|, |v| up to {max(np.abs(uu).max(), np.abs(vv).max()):.3g}"
                " m/s, outside the allowed range [-10, 10] m/s (wrong units?)"
            )
        nt = 1 if ts is None else ts.size
        nz = 1 if zs is None else zs.size
        ny, nx = ys.size, xs.size
        self.x_m, self.y_m, self.depth_m, self.time_s = xs, ys, zs, ts
        self.shape4 = (nt, nz, ny, nx)
        # u + i v: one gather fetches both components; viewed as float64 the values are
        # interleaved (u, v) pairs, blended with weights repeated pairwise
        self._cgrid = np.ascontiguousarray(uu.reshape(self.shape4) + 1j * vv.reshape(self.shape4))
        self._cgrid.flags.writeable = False
        self._cflat = self._cgrid.reshape(-1)
        self._buffers: dict[int, _Buffers] = {}
        self.is_uniform = bool(np.ptp(uu) == 0.0 and np.ptp(vv) == 0.0)
        """True when the field is the same at every node (then constant everywhere)."""
        self.land = None if land is None else np.asarray(land, dtype=bool)
        # axes: (name, axis, stride in the flat (t, z, y, x) array)
        s_y, s_z, s_t = nx, nx * ny, nx * ny * nz
        self._x = _Axis("x", xs, 1)
        self._y = _Axis("y", ys, s_y)
        self._z = None if nz == 1 else _Axis("depth", zs, s_z)
        self._t = None if nt == 1 else _Axis("time", ts, s_t)
        self._space = [a for a in (self._x, self._y, self._z) if a is not None and a.n > 1]
        self._slab_size = nz * ny * nx
        self._slab_key: float | None = None
        self._slab: np.ndarray | None = None
        # the compiled interpolation's view of the same grid and axes
        self._fgrid = self._cflat.view(np.float64)  # interleaved (u, v)
        self._tgrid = self._fgrid.reshape(nt, -1)  # (time, interleaved slice)
        self._kernel_axes = _kernel_axes([a if a in self._space else None
                                          for a in (self._x, self._y, self._z)] + [self._t])

    # ------------------------------------------------------------------------------------
    @property
    def time_span_s(self) -> tuple[float, float] | None:
        """First and last node time [s since loss of contact], None for a steady field."""
        return None if self.time_s is None else (float(self.time_s[0]), float(self.time_s[-1]))

    def velocity(self, positions: np.ndarray, t: float | np.ndarray) -> np.ndarray:
        """(n, 2) velocities (u east, v north) [m/s] at positions (n, 3) and time(s) t [s]."""
        pos = np.asarray(positions)
        # odd shapes, a uniform field or no particle: the numpy code (cheap or its rules)
        if pos.ndim != 2 or pos.shape[1] < 3 or self.is_uniform or pos.shape[0] == 0:
            return self._velocity_numpy(pos, t)
        n = pos.shape[0]
        out = np.empty((n, 2))
        if pos.dtype != np.float64:
            pos = pos.astype(np.float64)
        grid = self._fgrid
        times = _NO_TIMES
        with_time = False
        if self._t is not None:
            tt = np.asarray(t, dtype=float)
            if tt.ndim == 0:
                t_lo = t_hi = float(tt)
            elif tt.shape == (n,):
                t_lo, t_hi = tt.min(), tt.max()
            else:  # (a time array of another shape: broadcast by the numpy code)
                return self._velocity_numpy(pos, t)
            self._check_time(t_lo, t_hi)
            if t_lo == t_hi and self._slab_size <= 20 * n:
                grid = self._slab_at(t_lo).view(np.float64)
            else:
                times = tt if tt.ndim == 1 else np.full(n, t_lo)
                with_time = True
        kernel = _velocity_parallel if n >= _PARALLEL_MIN else _velocity_serial
        kernel(pos, times, grid, *self._kernel_axes, with_time, out)
        return out

    def _velocity_numpy(self, positions: np.ndarray, t: float | np.ndarray) -> np.ndarray:
        """:meth:`velocity` in numpy: the reference the compiled code reproduces exactly
        (same weights, same blends in the same order; tests compare the two)."""
        pos = np.asarray(positions)
        n = pos.shape[0]
        out = np.empty((n, 2))
        if self.is_uniform or n == 0:
            out[:, 0] = self._cflat[0].real
            out[:, 1] = self._cflat[0].imag
            return out
        pool = self._pool(n)
        idx = pool.idx
        idx[:] = 0
        axes: list[tuple[int, np.ndarray]] = []  # (stride, interleaved weights), x first
        for k, a in enumerate(self._space):
            c = pos[:, 0] if a is self._x else pos[:, 1] if a is self._y else -pos[:, 2]
            i, w = a.locate(c)
            if a.stride != 1:
                i *= a.stride
            idx += i
            pool.w[k][:, 0] = w  # weights repeated pairwise, for interleaved (u, v)
            pool.w[k][:, 1] = w
            axes.append((a.stride, pool.w[k].reshape(-1)))
        flat = self._cflat
        if self._t is not None:
            tt = np.asarray(t, dtype=float)
            t_lo, t_hi = (float(tt), float(tt)) if tt.ndim == 0 else (tt.min(), tt.max())
            self._check_time(t_lo, t_hi)
            if t_lo == t_hi and self._slab_size <= 20 * n:
                flat = self._slab_numpy(t_lo)
            else:
                i, w = self._t.locate(np.broadcast_to(tt, (n,)))
                i *= self._t.stride
                idx += i
                k = len(axes)
                pool.w[k][:, 0] = w
                pool.w[k][:, 1] = w
                axes.append((self._t.stride, pool.w[k].reshape(-1)))
        self._blend(flat, idx, axes, len(axes) - 1, 0, 0, pool)
        np.copyto(out, pool.vals[0].view(np.float64).reshape(n, 2))
        return out

    def _blend(self, flat, idx, axes, level, offset, slot, pool) -> None:
        """Multilinear blend, depth first: pool.vals[slot] <- the field at the corner block
        ``offset`` interpolated along axes[0..level] (pairwise a + w (b - a))."""
        if level < 0:
            if offset:
                np.add(idx, offset, out=pool.ib)
                np.take(flat, pool.ib, out=pool.vals[slot], mode="clip")
            else:
                np.take(flat, idx, out=pool.vals[slot], mode="clip")
            return
        stride, w2 = axes[level]
        self._blend(flat, idx, axes, level - 1, offset, slot, pool)
        self._blend(flat, idx, axes, level - 1, offset + stride, slot + 1, pool)
        a = pool.vals[slot].view(np.float64)  # interleaved (u, v) pairs
        b = pool.vals[slot + 1].view(np.float64)
        b -= a
        b *= w2
        a += b

    def _pool(self, n: int) -> _Buffers:
        pool = self._buffers.get(n)
        if pool is None:
            if len(self._buffers) >= 4:  # a few particle counts (e.g. belief and targets)
                self._buffers.pop(next(iter(self._buffers)))
            pool = self._buffers[n] = _Buffers(n, 5)
        return pool

    def _check_time(self, t_lo: float, t_hi: float) -> None:
        a, b = self.time_s[0], self.time_s[-1]
        tol = 1e-6 * max(1.0, b - a)
        if t_lo < a - tol or t_hi > b + tol:
            raise ValueError(
                f"{self.source}: covers t in [{a:g}, {b:g}] s after the loss of contact; "
                f"asked for t in [{t_lo:g}, {t_hi:g}] s (fetch a longer time span)"
            )

    def _slab_at(self, t: float) -> np.ndarray:
        """The (nz*ny*nx,) complex field at time t, blended from its two time slices
        (compiled; cached for the last t)."""
        if self._slab_key != t:
            slab = np.empty(self._slab_size, dtype=np.complex128)
            _slab_kernel(float(t), *self._kernel_axes, self._tgrid, slab.view(np.float64))
            slab.flags.writeable = False
            self._slab = slab
            self._slab_key = t
        return self._slab

    def _slab_numpy(self, t: float) -> np.ndarray:
        """:meth:`_slab_at` in numpy, not cached (the reference of ``_velocity_numpy``)."""
        i, w = self._t.locate(np.array([t]))
        lo, hi = self._cgrid[int(i[0])], self._cgrid[int(i[0]) + 1]  # (nz, ny, nx)
        slab = hi - lo
        slab *= float(w[0])
        slab += lo
        return slab.reshape(-1)

    # ------------------------------------------------------------------------------------
    def check_covers(self, scenario: Scenario, label: str = "current_file") -> None:
        """Raise ValueError unless the field covers the scenario's grid, last known depth and
        (time-dependent fields) the span [0, horizon_s]; or if the start is on land."""
        width, height = scenario.extent_m
        where = f"{label}={self.source!r}"
        for name, c, lo, hi in (("east", self.x_m, 0.0, width), ("north", self.y_m, 0.0, height)):
            tol = 1e-3 * (c[1] - c[0]) if c.size > 1 else 0.0
            if c[0] > lo + tol or c[-1] < hi - tol:
                raise ValueError(
                    f"{where} does not cover the search grid: it spans {c[0]:.0f}..{c[-1]:.0f} m"
                    f" {name} of the grid's south-west corner, the grid {lo:.0f}..{hi:.0f} m "
                    f"(anchor {scenario.latitude_deg} degN, {scenario.longitude_deg} degE)"
                )
        x0, y0, z0 = scenario.initial_position_m
        if self.depth_m is not None and -z0 > self.depth_m[-1] + 1e-6:
            raise ValueError(
                f"{where} does not reach the last known depth {-z0:g} m: its deepest level "
                f"is {self.depth_m[-1]:g} m (fetch deeper levels)"
            )
        if self.time_s is not None:
            a, b = self.time_span_s
            end = scenario.horizon_s
            tol = 1e-6 * max(1.0, b - a)
            if a > tol or b < end - tol:
                raise ValueError(
                    f"{where} does not cover the time span of the search: it holds t in "
                    f"[{a:g}, {b:g}] s after loss_of_contact_time="
                    f"{scenario.loss_of_contact_time!r}, the search needs [0, {end:g}] s"
                )
        if self.land is not None and self.land.any():
            i = int(np.clip(np.rint((x0 - self.x_m[0]) / (self.x_m[1] - self.x_m[0])), 0,
                            self.x_m.size - 1)) if self.x_m.size > 1 else 0
            j = int(np.clip(np.rint((y0 - self.y_m[0]) / (self.y_m[1] - self.y_m[0])), 0,
                            self.y_m.size - 1)) if self.y_m.size > 1 else 0
            if self.land[j, i]:
                raise ValueError(
                    f"initial_position_m={scenario.initial_position_m!r} is on land in {where}"
                    " (no valid current at any depth or time in its column)"
                )

    def __repr__(self) -> str:
        return f"GriddedCurrent(shape={self.shape4}, source={self.source!r})"


# ---------------------------------------------------------------------------------------
# NetCDF plumbing
# ---------------------------------------------------------------------------------------
_HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def netcdf_engine(path: str | os.PathLike, label: str = "file") -> str:
    """The xarray engine for a NetCDF file, from its signature (see the module docstring)."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            head = fh.read(8)
            if head[:3] == b"CDF":
                return "scipy"
            for offset in (0, 512, 1024, 2048, 4096):  # HDF5 may sit after a user block
                fh.seek(offset)
                if fh.read(8) == _HDF5_SIGNATURE:
                    break
            else:
                raise ValueError(
                    f"{label}={str(p)!r}: not a NetCDF file (neither NetCDF3 'CDF' nor "
                    "NetCDF4/HDF5 signature)"
                )
    except OSError as exc:
        raise ValueError(f"{label}={str(p)!r}: cannot read the file: {exc}") from None
    try:
        import h5py  # noqa: F401
    except ImportError:
        raise ValueError(
            f"{label}={str(p)!r} is a NetCDF4/HDF5 file; reading it needs h5py, which is not "
            "installed: pip install 'h5netcdf[h5py]' (or convert the file to NetCDF3)"
        ) from None
    return "h5netcdf"


def open_netcdf(path: str | os.PathLike, label: str = "file") -> xr.Dataset:
    """Read a NetCDF file fully into memory with the right engine (CF decoding on)."""
    import xarray as xr

    engine = netcdf_engine(path, label)
    try:
        with xr.open_dataset(path, engine=engine) as ds:
            return ds.load()
    except Exception as exc:  # noqa: BLE001 - any backend failure becomes a clear ValueError
        raise ValueError(f"{label}={str(path)!r}: cannot read NetCDF ({engine}): {exc}") from None


def _variable(ds: xr.Dataset, names: Sequence[str], label: str, path: str) -> xr.DataArray:
    for name in names:
        if name in ds.data_vars:
            return ds[name]
    raise ValueError(
        f"{label}={path!r}: no variable {' or '.join(repr(n) for n in names)}; the file has "
        f"{sorted(map(str, ds.data_vars))}"
    )


def _dim(da: xr.DataArray, names: Sequence[str]) -> str | None:
    for name in names:
        if name in da.dims:
            return name
    return None


def _standardise(
    da: xr.DataArray, label: str, path: str, *, need_depth_time: bool
) -> tuple[xr.DataArray, dict[str, str | None]]:
    """Squeeze unknown size-1 dims, find lon/lat(/depth/time), order (time, depth, lat, lon)."""
    dims = {
        "lon": _dim(da, _LON_NAMES),
        "lat": _dim(da, _LAT_NAMES),
        "depth": _dim(da, _DEPTH_NAMES) if need_depth_time else None,
        "time": _dim(da, _TIME_NAMES) if need_depth_time else None,
    }
    for key, names in (("lon", _LON_NAMES), ("lat", _LAT_NAMES)):
        if dims[key] is None:
            raise ValueError(
                f"{label}={path!r}: variable {da.name!r} has no {' or '.join(names)} dimension "
                f"(its dimensions are {list(da.dims)})"
            )
    known = {d for d in dims.values() if d is not None}
    for d in list(da.dims):
        if d not in known:
            if da.sizes[d] != 1:
                raise ValueError(
                    f"{label}={path!r}: variable {da.name!r} has an unexpected dimension "
                    f"{d!r} of size {da.sizes[d]}; expected {sorted(known)}"
                )
            da = da.isel({d: 0}, drop=True)
    order = [dims[k] for k in ("time", "depth", "lat", "lon") if dims[k] is not None]
    return da.transpose(*order), dims


def _coords_ascending(
    da: xr.DataArray, dim: str, label: str, path: str
) -> tuple[xr.DataArray, np.ndarray]:
    c = np.asarray(da[dim].values)
    if c.dtype.kind not in "fiu":
        raise ValueError(f"{label}={path!r}: coordinate {dim!r} is not numeric")
    c = c.astype(float)
    if not np.all(np.isfinite(c)):
        raise ValueError(f"{label}={path!r}: coordinate {dim!r} has non-finite values")
    if c.size > 1 and np.all(np.diff(c) < 0):
        da = da.isel({dim: slice(None, None, -1)})
        c = c[::-1]
    if c.size > 1 and np.any(np.diff(c) <= 0):
        raise ValueError(f"{label}={path!r}: coordinate {dim!r} is not strictly monotonic")
    return da, c


def _regularise(values: np.ndarray, axis: int, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Resample ``values`` along ``axis`` from nodes ``c`` onto a uniform grid of the finest
    spacing (linear interpolation); a no-op for (nearly) regular nodes, whose spacing is made
    exact."""
    if c.size < 2:
        return values, c
    new = np.linspace(c[0], c[-1], c.size)
    if _regular(c):
        return values, new
    step = float(np.diff(c).min())
    m = int(math.floor((c[-1] - c[0]) / step + 1e-9)) + 1
    new = c[0] + step * np.arange(m)
    f = np.interp(new, c, np.arange(c.size, dtype=float))
    i = np.minimum(f.astype(np.intp), c.size - 2)
    w = f - i
    shape = [1] * values.ndim
    shape[axis] = m
    w = w.reshape(shape)
    lo = np.take(values, i, axis=axis)
    hi = np.take(values, i + 1, axis=axis)
    return lo + w * (hi - lo), new


def _check_units(da: xr.DataArray, allowed: set[str], what: str, label: str, path: str) -> None:
    units = da.attrs.get("units")
    if units is not None and str(units).strip() not in allowed:
        raise ValueError(
            f"{label}={path!r}: variable {da.name!r} has units {units!r}; expected {what} "
            f"({sorted(allowed)[0]!r})"
        )


def _file_key(path: str) -> tuple[str, int, int]:
    st = os.stat(path)
    return str(path), st.st_mtime_ns, st.st_size


def _scenario_file_key(scenario: Scenario, field: str) -> tuple[str, int, int]:
    """Cache key (path, mtime, size) of the scenario's data file ``field``; a clear
    ValueError when the field is unset or the file cannot be read."""
    path = getattr(scenario, field)
    if path is None:
        raise ValueError(f"{field}=None: the scenario has no {field.replace('_', ' ')}")
    try:
        return _file_key(path)
    except OSError as exc:
        raise ValueError(f"{field}={path!r}: cannot read the file: {exc}") from None


# ---------------------------------------------------------------------------------------
# currents
# ---------------------------------------------------------------------------------------
def read_current(
    path: str | os.PathLike,
    frame: LocalFrame,
    loss_of_contact_time: str | None = None,
    *,
    label: str = "current_file",
) -> GriddedCurrent:
    """A :class:`GriddedCurrent` from a CMEMS-style NetCDF file (``uo``, ``vo``).

    ``frame`` maps lon/lat to x/y; ``loss_of_contact_time`` (ISO 8601, UTC if no zone) is
    t = 0 and is required when the file has more than one time step. NaN cells are filled
    as the module docstring says. Does not check coverage of a scenario
    (:meth:`GriddedCurrent.check_covers` does).
    """
    path = str(path)
    ds = open_netcdf(path, label)
    u = _variable(ds, ("uo",), label, path)
    v = _variable(ds, ("vo",), label, path)
    if u.dims != v.dims or u.shape != v.shape:
        raise ValueError(
            f"{label}={path!r}: uo and vo differ in dimensions: {u.dims} {u.shape} vs "
            f"{v.dims} {v.shape}"
        )
    for da in (u, v):
        _check_units(da, _VELOCITY_UNITS, "m/s", label, path)
    u, dims = _standardise(u, label, path, need_depth_time=True)
    v, _ = _standardise(v, label, path, need_depth_time=True)

    depth = times = None
    if dims["time"] is not None:
        tvals = np.asarray(u[dims["time"]].values)
        if tvals.dtype.kind != "M":
            raise ValueError(
                f"{label}={path!r}: coordinate 'time' is not a CF date-time (units like "
                f"'hours since 1950-01-01'); got dtype {tvals.dtype}"
            )
        if tvals.size > 1 and np.any(np.diff(tvals) <= np.timedelta64(0, "ns")):
            raise ValueError(f"{label}={path!r}: coordinate 'time' is not strictly increasing")
        if tvals.size > 1:
            if loss_of_contact_time is None:
                raise ValueError(
                    f"{label}={path!r} has {tvals.size} time steps ({tvals[0]} .. {tvals[-1]})"
                    ": set loss_of_contact_time (ISO 8601, e.g. '2024-06-01T06:00:00Z') to "
                    "place the loss of contact in it"
                )
            t_loc = parse_utc(loss_of_contact_time)
            times = (tvals - t_loc) / np.timedelta64(1, "s")
    if dims["depth"] is not None:
        ddim = dims["depth"]
        u, depth = _coords_ascending(u, ddim, label, path)
        v, _ = _coords_ascending(v, ddim, label, path)
        if str(u[ddim].attrs.get("positive", "down")).lower() == "up":
            raise ValueError(
                f"{label}={path!r}: depth is positive up; expected positive down (CMEMS)"
            )
        if depth[0] < -1e-6:
            raise ValueError(f"{label}={path!r}: depth {depth[0]} < 0; expected positive down")
    u, lat = _coords_ascending(u, dims["lat"], label, path)
    v, _ = _coords_ascending(v, dims["lat"], label, path)
    u, lon = _coords_ascending(u, dims["lon"], label, path)
    v, _ = _coords_ascending(v, dims["lon"], label, path)
    lon_rel = (lon - frame.longitude_deg + 180.0) % 360.0 - 180.0
    if lon_rel.size > 1 and np.any(np.diff(lon_rel) <= 0):
        raise ValueError(
            f"{label}={path!r}: longitudes wrap around the anti-meridian of the anchor"
        )
    x = lon_rel * frame.m_per_deg_lon
    y = frame.y_of_lat(lat)

    nt = u.sizes[dims["time"]] if dims["time"] is not None else 1
    nz = 1 if depth is None else depth.size
    shape4 = (nt, nz, lat.size, lon.size)
    uu = np.array(u.values, dtype=float).reshape(shape4)
    vv = np.array(v.values, dtype=float).reshape(shape4)
    tvals = None if dims["time"] is None else np.asarray(u[dims["time"]].values)
    uu, vv, land = _fill_current(uu, vv, label, path, tvals)
    # a regular horizontal grid (CMEMS grids are regular already: then only exact spacing)
    uu, x_new = _regularise(uu, 3, x)
    vv, _ = _regularise(vv, 3, x)
    land_f, _ = _regularise(land.astype(float), 1, x)
    uu, y_new = _regularise(uu, 2, y)
    vv, _ = _regularise(vv, 2, y)
    land_f, _ = _regularise(land_f, 0, y)
    keep = (nt,) if times is not None else ()
    keep += (nz,) if depth is not None else ()
    shape = keep + (y_new.size, x_new.size)
    return GriddedCurrent(
        uu.reshape(shape), vv.reshape(shape), x_new, y_new, depth, times, source=path,
        land=land_f > 0.5,
    )


def _fill_current(uu, vv, label, path, tvals):
    """Fill NaN below the sea floor from above, zero on land; error on empty time steps."""
    valid = np.isfinite(uu) & np.isfinite(vv)
    if not valid.any():
        raise ValueError(f"{label}={path!r}: uo/vo hold no valid (non-NaN) values")
    empty = ~valid.any(axis=(1, 2, 3))
    if empty.any():
        k = int(np.argmax(empty))
        when = f" ({tvals[k]})" if tvals is not None else ""
        raise ValueError(
            f"{label}={path!r}: time step {k}{when} holds no valid uo/vo values (missing data)"
        )
    uu = np.where(valid, uu, np.nan)
    vv = np.where(valid, vv, np.nan)
    nz = uu.shape[1]
    for k in range(1, nz):  # downwards: from the level above
        hole = np.isnan(uu[:, k]) & ~np.isnan(uu[:, k - 1])
        uu[:, k][hole] = uu[:, k - 1][hole]
        vv[:, k][hole] = vv[:, k - 1][hole]
    for k in range(nz - 2, -1, -1):  # upwards, for a column whose top levels are missing
        hole = np.isnan(uu[:, k]) & ~np.isnan(uu[:, k + 1])
        uu[:, k][hole] = uu[:, k + 1][hole]
        vv[:, k][hole] = vv[:, k + 1][hole]
    land = ~valid.any(axis=(0, 1))  # (ny, nx): no valid value at any depth or time
    uu = np.nan_to_num(uu, nan=0.0)
    vv = np.nan_to_num(vv, nan=0.0)
    return uu, vv, land


@functools.lru_cache(maxsize=16)
def _cached_current(key, lat0: float, lon0: float, loc: str | None) -> GriddedCurrent:
    return read_current(key[0], LocalFrame(lat0, lon0), loc)


def current_from_scenario(scenario: Scenario) -> GriddedCurrent | None:
    """The scenario's file current (cached per file, anchor and loss-of-contact time), checked
    to cover its grid, start depth and time span; None without ``current_file``."""
    if scenario.current_file is None:
        return None
    key = _scenario_file_key(scenario, "current_file")
    cur = _cached_current(key, scenario.latitude_deg, scenario.longitude_deg,
                          scenario.loss_of_contact_time)
    cur.check_covers(scenario)
    return cur


# ---------------------------------------------------------------------------------------
# bathymetry
# ---------------------------------------------------------------------------------------
def read_bathymetry(
    path: str | os.PathLike, frame: LocalFrame, *, label: str = "bathymetry_file"
) -> BathymetrySeabed:
    """A :class:`~subsearch_env.ocean.BathymetrySeabed` from a GEBCO NetCDF grid.

    ``elevation`` [m, negative below sea level] on ``lat``/``lon`` (or ``latitude`` /
    ``longitude``); depth = -elevation; land (elevation >= 0) strands particles at the
    surface; NaN is an error.
    """
    path = str(path)
    ds = open_netcdf(path, label)
    da = _variable(ds, ("elevation",), label, path)
    _check_units(da, {"m", "meters", "metres", "meter", "metre"}, "metres", label, path)
    da, dims = _standardise(da, label, path, need_depth_time=False)
    da, lat = _coords_ascending(da, dims["lat"], label, path)
    da, lon = _coords_ascending(da, dims["lon"], label, path)
    if lat.size < 2 or lon.size < 2:
        raise ValueError(f"{label}={path!r}: needs at least 2 x 2 grid nodes, got {da.shape}")
    elev = np.array(da.values, dtype=float)
    if not np.all(np.isfinite(elev)):
        bad = int((~np.isfinite(elev)).sum())
        raise ValueError(
            f"{label}={path!r}: elevation has {bad} NaN/missing cells (GEBCO grids have none;"
            " is this the right file?)"
        )
    depth = -elev
    if depth.max() > MAX_TABLE_DEPTH_M:
        raise ValueError(
            f"{label}={path!r}: depths up to {depth.max():g} m exceed {MAX_TABLE_DEPTH_M:g} m"
        )
    if depth.max() <= 0.0:
        raise ValueError(f"{label}={path!r}: the grid is all land (elevation >= 0)")
    lon_rel = (lon - frame.longitude_deg + 180.0) % 360.0 - 180.0
    x = lon_rel * frame.m_per_deg_lon
    y = frame.y_of_lat(lat)
    depth, x = _regularise(depth, 1, x)
    depth, y = _regularise(depth, 0, y)
    return BathymetrySeabed(depth, x, y, allow_land=True)


@functools.lru_cache(maxsize=16)
def _cached_bathymetry(key, lat0: float, lon0: float) -> BathymetrySeabed:
    return read_bathymetry(key[0], LocalFrame(lat0, lon0))


def bathymetry_from_scenario(scenario: Scenario) -> BathymetrySeabed:
    """The scenario's ``bathymetry_file`` as a seabed (cached), checked to cover the grid."""
    key = _scenario_file_key(scenario, "bathymetry_file")
    path = key[0]
    bed = _cached_bathymetry(key, scenario.latitude_deg, scenario.longitude_deg)
    width, height = scenario.extent_m
    for name, c, hi in (("east", bed.x_m, width), ("north", bed.y_m, height)):
        tol = 1e-3 * (c[1] - c[0])
        if c[0] > tol or c[-1] < hi - tol:
            raise ValueError(
                f"bathymetry_file={path!r} does not cover the search grid: it spans "
                f"{c[0]:.0f}..{c[-1]:.0f} m {name} of the grid's south-west corner, the grid "
                f"0..{hi:.0f} m (anchor {scenario.latitude_deg} degN, "
                f"{scenario.longitude_deg} degE)"
            )
    return bed


# ---------------------------------------------------------------------------------------
# temperature / salinity profiles
# ---------------------------------------------------------------------------------------
def read_profile(
    path: str | os.PathLike,
    latitude_deg: float,
    longitude_deg: float,
    *,
    label: str = "profile_file",
) -> DensityProfile:
    """A :class:`~subsearch_env.ocean.DensityProfile` from a CSV or NetCDF T/S profile
    (formats in the module docstring), by TEOS-10 at the given location."""
    path = str(path)
    depth, temp, salt, potential = (
        _profile_csv(path, label) if path.lower().endswith(".csv") else _profile_nc(path, label)
    )
    order = np.argsort(depth)
    depth, temp, salt = depth[order], temp[order], salt[order]
    if depth.size < 1 or np.any(np.diff(depth) <= 0):
        raise ValueError(f"{label}={path!r}: depths must be distinct, got {depth.tolist()}")
    if depth[0] < 0:
        raise ValueError(f"{label}={path!r}: depth {depth[0]} < 0; expected positive down")
    if depth[0] > 0:  # hold the shallowest values up to the surface
        depth = np.concatenate([[0.0], depth])
        temp = np.concatenate([[temp[0]], temp])
        salt = np.concatenate([[salt[0]], salt])
    if depth.size < 2:
        raise ValueError(f"{label}={path!r}: needs at least 2 depth levels")
    if potential:
        import gsw

        p = gsw.p_from_z(-depth, latitude_deg)
        sa = gsw.SA_from_SP(salt, p, longitude_deg, latitude_deg)
        ct = gsw.CT_from_pt(sa, temp)
        temp = np.asarray(gsw.t_from_CT(sa, ct, p), dtype=float)
    try:
        return DensityProfile(depth, temp, salt, latitude_deg, longitude_deg)
    except ValueError as exc:
        raise ValueError(f"{label}={path!r}: {exc}") from None


def _profile_csv(path: str, label: str):
    try:
        with open(path, newline="") as fh:
            lines = [ln for ln in fh if ln.strip() and not ln.lstrip().startswith("#")]
    except OSError as exc:
        raise ValueError(f"{label}={path!r}: cannot read the file: {exc}") from None
    rows = list(csv.reader(lines))
    if not rows:
        raise ValueError(f"{label}={path!r}: empty CSV")
    header = [h.strip() for h in rows[0]]
    temp_col = "temperature_c" if "temperature_c" in header else "potential_temperature_c"
    need = ("depth_m", temp_col, "salinity_psu")
    missing = [c for c in need if c not in header]
    if missing:
        raise ValueError(
            f"{label}={path!r}: missing column(s) {missing}; expected depth_m, salinity_psu and"
            f" temperature_c (in-situ) or potential_temperature_c; the header is {header}"
        )
    cols = [header.index(c) for c in need]
    data = []
    for k, row in enumerate(rows[1:], start=2):
        try:
            data.append([float(row[c]) for c in cols])
        except (ValueError, IndexError):
            raise ValueError(f"{label}={path!r}: data row {k}: {row} is not numeric") from None
    a = np.array(data, dtype=float).reshape(-1, 3)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{label}={path!r}: non-finite values in the profile")
    return a[:, 0], a[:, 1], a[:, 2], temp_col == "potential_temperature_c"


def _profile_nc(path: str, label: str):
    ds = open_netcdf(path, label)
    t = _variable(ds, ("thetao",), label, path)
    s = _variable(ds, ("so",), label, path)
    out = []
    for da in (t, s):
        ddim = _dim(da, _DEPTH_NAMES)
        if ddim is None:
            raise ValueError(
                f"{label}={path!r}: variable {da.name!r} has no 'depth' dimension "
                f"(its dimensions are {list(da.dims)})"
            )
        other = [d for d in da.dims if d != ddim]
        vals = np.array(da.transpose(ddim, *other).values, dtype=float).reshape(da.sizes[ddim], -1)
        with np.errstate(invalid="ignore"):
            n_ok = np.isfinite(vals).sum(axis=1)
            mean = np.where(n_ok > 0, np.nansum(vals, axis=1) / np.maximum(n_ok, 1), np.nan)
        out.append((np.asarray(da[ddim].values, dtype=float), mean))
    (dt, tm), (ds_, sm) = out
    if dt.shape != ds_.shape or not np.array_equal(dt, ds_):
        raise ValueError(f"{label}={path!r}: thetao and so are on different depth levels")
    ok = np.isfinite(tm) & np.isfinite(sm)
    if not ok.any():
        raise ValueError(f"{label}={path!r}: thetao/so hold no valid values")
    return dt[ok], tm[ok], sm[ok], True


@functools.lru_cache(maxsize=16)
def _cached_profile(key, lat: float, lon: float) -> DensityProfile:
    return read_profile(key[0], lat, lon)


def profile_from_scenario(scenario: Scenario) -> DensityProfile:
    """The density profile of ``scenario.profile_file`` at the scenario's anchor (cached)."""
    key = _scenario_file_key(scenario, "profile_file")
    return _cached_profile(key, scenario.latitude_deg, scenario.longitude_deg)


__all__ = [
    "BathymetrySeabed",
    "DensityProfile",
    "GriddedCurrent",
    "LocalFrame",
    "MAX_TABLE_DEPTH_M",
    "Seabed",
    "bathymetry_from_scenario",
    "current_from_scenario",
    "in_situ_density",
    "netcdf_engine",
    "open_netcdf",
    "profile_from_scenario",
    "read_bathymetry",
    "read_current",
    "read_profile",
]

