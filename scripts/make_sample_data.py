"""Write the small SYNTHETIC ocean-data samples bundled in ``subsearch_env/data/``.

    python scripts/make_sample_data.py [--out subsearch_env/data] [--format NETCDF3_64BIT]

The files have the real formats and variable names (so the readers in
``subsearch_env.oceandata`` are exercised exactly as on downloaded data) but their values are
made up here: they are not observations or model output. They cover 18.85-19.35 degE,
37.90-38.25 degN, around the package's default anchor (38 degN, 19 degE, a point in the
Ionian Sea), and are used by the tests and by the ``ionian-sample`` preset.

* ``ionian-sample-currents.nc`` — in the layout of a Copernicus Marine subset of
  MEDSEA_ANALYSISFORECAST_PHY_006_013 (``uo``, ``vo`` [m s-1] on ``time``, ``depth``,
  ``latitude``, ``longitude``; the product's 1/24 degree grid; 3-hourly for 36 h from
  2024-06-01T00:00Z). Values: a mean flow with weak horizontal shear plus an inertial
  oscillation (period 12 h / sin(lat)), decaying with depth; NaN below a synthetic model sea
  floor, as CMEMS masks cells under its bathymetry.
* ``ionian-sample-gebco.nc`` — in the layout of a GEBCO grid subset (``elevation`` [m, int16,
  negative below sea level] on ``lat``, ``lon`` at 15 arc-seconds). Values: a plain deepening
  to the south (about 2.9-3.4 km) with a seamount rising to about 2.3 km.
* ``ionian-sample-ts.nc`` — in the layout of CMEMS temperature/salinity (``thetao``
  potential temperature [degC], ``so`` practical salinity [1e-3]) on ``time``, ``depth``,
  ``latitude``, ``longitude``: the package's representative Ionian profile
  (``ocean.IONIAN_PROFILE``) as potential temperature, with small synthetic differences
  between the four columns and the deepest level missing in one of them.
* ``ionian-sample-ts.csv`` — the same representative profile as a CTD-style CSV (in-situ
  temperature).

NetCDF3 (``NETCDF3_64BIT``, written by xarray's ``scipy`` engine) by default, so the samples
read on an install without h5py; ``--format NETCDF4`` writes NetCDF4/HDF5 like the real
downloads (needs h5py). The output is deterministic (no time stamps): running the script again
reproduces the files byte for byte.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import gsw
import numpy as np
import pandas as pd
import xarray as xr

from subsearch_env.ocean import IONIAN_PROFILE

DEFAULT_OUT = Path(__file__).resolve().parents[1] / "subsearch_env" / "data"

LON_RANGE = (18.85, 19.35)
LAT_RANGE = (37.90, 38.25)
START = "2024-06-01T00:00:00"
HOURS = 36
EVERY_H = 3
DEPTHS = (1.0182, 10.5364, 29.8857, 100.0, 250.0, 500.0, 1000.0, 2000.0, 3000.0, 4000.0)
TS_DEPTHS = (1.0182, 10.5364, 29.8857, 51.3, 100.0, 150.0, 200.0, 300.0, 500.0, 700.0,
             1000.0, 1500.0, 2000.0, 2500.0, 3000.0, 3500.0, 4000.0)
SYNTHETIC = (
    "SYNTHETIC sample written by scripts/make_sample_data.py (subsearch-env): made-up values "
    "in the file layout of {what}; not observations or model output."
)


def _nodes(lo: float, hi: float, origin: float, step: float) -> np.ndarray:
    """Nodes origin + k step inside [lo, hi] (the product's own grid)."""
    k0 = math.ceil((lo - origin) / step - 1e-9)
    k1 = math.floor((hi - origin) / step + 1e-9)
    return origin + step * np.arange(k0, k1 + 1)


def seabed_depth(lon: np.ndarray, lat: np.ndarray) -> np.ndarray:
    """The synthetic seabed depth [m]: deepening to the south, with a seamount."""
    plain = 2900.0 + 1400.0 * (LAT_RANGE[1] - lat)
    mount = 1000.0 * np.exp(-(((lon - 19.10) / 0.035) ** 2 + ((lat - 38.08) / 0.03) ** 2))
    return plain - mount


def currents() -> xr.Dataset:
    lon = _nodes(*LON_RANGE, -18.125, 1.0 / 24.0)  # MEDSEA 4.2 km grid nodes
    lat = _nodes(*LAT_RANGE, 30.1875, 1.0 / 24.0)
    depth = np.array(DEPTHS)
    time = pd.date_range(START, periods=HOURS // EVERY_H + 1, freq=f"{EVERY_H}h")
    hours = np.arange(time.size) * float(EVERY_H)
    f = 2.0 * 7.2921e-5 * math.sin(math.radians(38.0))  # inertial frequency [1/s]
    phase = f * hours * 3600.0
    dkm_x = (lon - 19.0) * 87.8  # km east / north of 19E, 38N (only shapes the field)
    dkm_y = (lat - 38.0) * 111.0
    T, D, Y, X = np.meshgrid(phase, depth, dkm_y, dkm_x, indexing="ij")
    decay = 0.3 + 0.7 * np.exp(-D / 400.0)
    u = decay * (0.06 + 0.02 * Y / 10.0 + 0.05 * np.cos(T))
    v = decay * (-0.04 + 0.015 * X / 10.0 - 0.05 * np.sin(T))
    lon2, lat2 = np.meshgrid(lon, lat)
    # the model's own (coarser, shallower) sea floor: below it, CMEMS writes NaN
    below = D > (seabed_depth(lon2, lat2) - 150.0)[None, None]
    u[below] = np.nan
    v[below] = np.nan
    dims = ("time", "depth", "latitude", "longitude")
    ds = xr.Dataset(
        {
            "uo": (dims, u.astype(np.float32), {
                "standard_name": "eastward_sea_water_velocity",
                "long_name": "Eastward velocity", "units": "m s-1", "valid_min": -5.0,
                "valid_max": 5.0}),
            "vo": (dims, v.astype(np.float32), {
                "standard_name": "northward_sea_water_velocity",
                "long_name": "Northward velocity", "units": "m s-1", "valid_min": -5.0,
                "valid_max": 5.0}),
        },
        coords={
            "time": ("time", time, {"standard_name": "time", "axis": "T"}),
            "depth": ("depth", depth.astype(np.float32), {
                "standard_name": "depth", "units": "m", "positive": "down", "axis": "Z"}),
            "latitude": ("latitude", lat.astype(np.float32), {
                "standard_name": "latitude", "units": "degrees_north", "axis": "Y"}),
            "longitude": ("longitude", lon.astype(np.float32), {
                "standard_name": "longitude", "units": "degrees_east", "axis": "X"}),
        },
        attrs={
            "title": "Synthetic Ionian Sea currents (sample)",
            "comment": SYNTHETIC.format(
                what="a Copernicus Marine subset of MEDSEA_ANALYSISFORECAST_PHY_006_013 "
                "(dataset cmems_mod_med_phy-cur_anfc_4.2km-3D_PT1H-m)"),
            "Conventions": "CF-1.8",
        },
    )
    ds["time"].encoding.update(units="hours since 1950-01-01 00:00:00", calendar="gregorian",
                               dtype="float64")
    return ds


def bathymetry() -> xr.Dataset:
    step = 1.0 / 240.0  # 15 arc-seconds, GEBCO cell centres
    lon = _nodes(*LON_RANGE, -180.0 + step / 2, step)
    lat = _nodes(*LAT_RANGE, -90.0 + step / 2, step)
    lon2, lat2 = np.meshgrid(lon, lat)
    elevation = -np.rint(seabed_depth(lon2, lat2)).astype(np.int16)
    return xr.Dataset(
        {"elevation": (("lat", "lon"), elevation, {
            "standard_name": "height_above_mean_sea_level",
            "long_name": "Elevation relative to sea level", "units": "m"})},
        coords={
            "lat": ("lat", lat, {"standard_name": "latitude", "long_name": "latitude",
                                 "units": "degrees_north"}),
            "lon": ("lon", lon, {"standard_name": "longitude", "long_name": "longitude",
                                 "units": "degrees_east"}),
        },
        attrs={
            "title": "Synthetic Ionian Sea bathymetry (sample)",
            "comment": SYNTHETIC.format(what="a GEBCO grid subset (15 arc-second)"),
            "Conventions": "CF-1.6",
        },
    )


def _profile_rows() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rows = np.array(IONIAN_PROFILE)
    d = np.array(TS_DEPTHS)
    return d, np.interp(d, rows[:, 0], rows[:, 1]), np.interp(d, rows[:, 0], rows[:, 2])


def profile_netcdf() -> xr.Dataset:
    d, t, sp = _profile_rows()
    p = gsw.p_from_z(-d, 38.0)
    sa = gsw.SA_from_SP(sp, p, 19.0, 38.0)
    pt = gsw.pt0_from_t(sa, t, p)
    lat = np.array([37.9792, 38.0208])
    lon = np.array([19.0000, 19.0417])
    offs = np.array([[-0.04, 0.02], [0.03, -0.01]])  # synthetic column differences [degC]
    thetao = pt[None, :, None, None] + offs[None, None] * np.exp(-d / 500.0)[None, :, None, None]
    so = sp[None, :, None, None] + 0.5 * offs[None, None] * np.exp(-d / 500.0)[
        None, :, None, None
    ]
    thetao[0, -1, 1, 1] = np.nan  # below that column's model sea floor
    so[0, -1, 1, 1] = np.nan
    dims = ("time", "depth", "latitude", "longitude")
    ds = xr.Dataset(
        {
            "thetao": (dims, thetao.astype(np.float32), {
                "standard_name": "sea_water_potential_temperature",
                "long_name": "Potential temperature", "units": "degrees_C"}),
            "so": (dims, so.astype(np.float32), {
                "standard_name": "sea_water_salinity", "long_name": "Salinity",
                "units": "1e-3"}),
        },
        coords={
            "time": ("time", pd.DatetimeIndex([START]), {"standard_name": "time"}),
            "depth": ("depth", d.astype(np.float32), {
                "standard_name": "depth", "units": "m", "positive": "down"}),
            "latitude": ("latitude", lat.astype(np.float32), {"units": "degrees_north"}),
            "longitude": ("longitude", lon.astype(np.float32), {"units": "degrees_east"}),
        },
        attrs={
            "title": "Synthetic Ionian Sea temperature/salinity profile (sample)",
            "comment": SYNTHETIC.format(
                what="Copernicus Marine MEDSEA_ANALYSISFORECAST_PHY_006_013 thetao/so subsets"),
            "Conventions": "CF-1.8",
        },
    )
    ds["time"].encoding.update(units="hours since 1950-01-01 00:00:00", dtype="float64")
    return ds


def profile_csv() -> str:
    rows = np.array(IONIAN_PROFILE)
    lines = [
        "# " + SYNTHETIC.format(what="a CTD cast (depth, in-situ temperature, practical "
                                 "salinity)"),
        "# Values: the package's representative Ionian Sea profile (ocean.IONIAN_PROFILE).",
        "depth_m,temperature_c,salinity_psu",
    ]
    lines += [f"{d:g},{t:.2f},{s:.2f}" for d, t, s in rows]
    return "\n".join(lines) + "\n"


def write_all(out: Path, fmt: str = "NETCDF3_64BIT") -> list[Path]:
    """Write the four samples into ``out``; return their paths."""
    out.mkdir(parents=True, exist_ok=True)
    engine = "scipy" if fmt.startswith("NETCDF3") else "h5netcdf"
    paths = []
    for name, ds in (
        ("ionian-sample-currents.nc", currents()),
        ("ionian-sample-gebco.nc", bathymetry()),
        ("ionian-sample-ts.nc", profile_netcdf()),
    ):
        path = out / name
        ds.to_netcdf(path, engine=engine, format=fmt)
        paths.append(path)
    path = out / "ionian-sample-ts.csv"
    path.write_text(profile_csv())
    paths.append(path)
    return paths


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT)
    ap.add_argument("--format", default="NETCDF3_64BIT",
                    choices=["NETCDF3_64BIT", "NETCDF3_CLASSIC", "NETCDF4"])
    args = ap.parse_args()
    for path in write_all(args.out, args.format):
        print(f"{path}  {path.stat().st_size / 1024:.1f} kB")


if __name__ == "__main__":
    main()
