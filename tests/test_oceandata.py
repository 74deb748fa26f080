"""Tests of subsearch_env.oceandata: CMEMS currents, GEBCO bathymetry and T/S profile files."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import xarray as xr
from scipy.interpolate import RegularGridInterpolator

from subsearch_env.drift import DriftModel, simulate
from subsearch_env.ocean import BathymetrySeabed, density_profile
from subsearch_env.oceandata import (
    GriddedCurrent,
    LocalFrame,
    current_from_scenario,
    netcdf_engine,
    read_current,
    read_profile,
)
from subsearch_env.scenario import Scenario, load_scenario, parse_utc

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "subsearch_env" / "data"
LAT0, LON0 = 38.0, 19.0
LOC = "2024-06-01T06:00:00Z"
CALM = dict(perturbation_speed_ms=(0.0, 0.0))


def _m_per_deg(lat: float) -> tuple[float, float]:
    """Metres per degree of latitude and longitude on WGS84 (written out independently)."""
    a, f = 6378137.0, 1 / 298.257223563
    e2 = f * (2 - f)
    s2 = math.sin(math.radians(lat)) ** 2
    m = a * (1 - e2) / (1 - e2 * s2) ** 1.5
    n = a / math.sqrt(1 - e2 * s2)
    return m * math.pi / 180, n * math.cos(math.radians(lat)) * math.pi / 180


M_LAT, M_LON = _m_per_deg(LAT0)


def base_scenario(**kw) -> Scenario:
    """A 3 km x 3 km grid anchored at 38N 19E, start at its centre 1 km deep, 1.5 h."""
    s = dict(
        grid_shape=(10, 10),
        cell_size_m=300.0,
        horizon_steps=2,
        t0_s=1200.0,
        step_s=1800.0,
        initial_position_m=(1500.0, 1500.0, -1000.0),
        latitude_deg=LAT0,
        longitude_deg=LON0,
        drift_dt_s=60.0,
    )
    s.update(kw)
    return Scenario(**s)


def write_currents(path, u, v, lon, lat, depth=None, time=None, units="m s-1", **encode):
    dims = (("time",) if time is not None else ()) + (("depth",) if depth is not None else ())
    dims += ("latitude", "longitude")
    coords = {"latitude": ("latitude", np.asarray(lat), {"units": "degrees_north"}),
              "longitude": ("longitude", np.asarray(lon), {"units": "degrees_east"})}
    if depth is not None:
        coords["depth"] = ("depth", np.asarray(depth, dtype=float),
                           {"units": "m", "positive": "down"})
    if time is not None:
        coords["time"] = ("time", pd.DatetimeIndex(time))
    data = {}
    for name, val in (("uo", u), ("vo", v)):
        if val is not None:
            data[name] = (dims, np.asarray(val, dtype=float), {"units": units})
    ds = xr.Dataset(data, coords=coords)
    if time is not None:
        ds["time"].encoding.update(units="hours since 1950-01-01", dtype="float64")
    ds.to_netcdf(path, engine=encode.get("engine", "scipy"), format=encode.get("format"))
    return str(path)


def write_gebco(path, elevation, lon, lat):
    ds = xr.Dataset(
        {"elevation": (("lat", "lon"), np.asarray(elevation), {"units": "m"})},
        coords={"lat": ("lat", np.asarray(lat)), "lon": ("lon", np.asarray(lon))},
    )
    ds.to_netcdf(path, engine="scipy")
    return str(path)


LON = np.linspace(18.98, 19.06, 9)  # covers the 3 km grid (0.034 deg of longitude)
LAT = np.linspace(37.98, 38.05, 8)
HOURS = pd.date_range("2024-06-01T05:00", periods=9, freq="1h")  # t = -3600 .. 25200 s


# ---------------------------------------------------------------------------------------
# the local frame
# ---------------------------------------------------------------------------------------
def test_local_frame_scales_round_trip_and_longitude_wrap():
    # the published series for the length of a degree on WGS84 (good to ~0.1 m)
    for phi in (30.0, 45.0, 60.0):
        r = math.radians(phi)
        lat_m = 111132.92 - 559.82 * math.cos(2 * r) + 1.175 * math.cos(4 * r)
        lon_m = 111412.84 * math.cos(r) - 93.5 * math.cos(3 * r) + 0.118 * math.cos(5 * r)
        fr = LocalFrame(phi, 10.0)
        assert fr.m_per_deg_lat == pytest.approx(lat_m, abs=0.1)
        assert fr.m_per_deg_lon == pytest.approx(lon_m, abs=0.1)
    fr = LocalFrame(45.0, 10.0)
    x, y = fr.to_xy(np.array([10.0, 10.5]), np.array([45.0, 44.9]))
    np.testing.assert_allclose(x, [0.0, 0.5 * fr.m_per_deg_lon])
    np.testing.assert_allclose(y, [0.0, -0.1 * fr.m_per_deg_lat])
    lon, lat = fr.to_lonlat(x, y)
    np.testing.assert_allclose(lon, [10.0, 10.5])
    np.testing.assert_allclose(lat, [45.0, 44.9])
    # 0..360 longitudes and -180..180 ones are the same place
    assert LocalFrame(45.0, -1.0).x_of_lon(359.5) == pytest.approx(0.5 * fr.m_per_deg_lon, 1e-3)
    with pytest.raises(ValueError, match="latitude_deg"):
        LocalFrame(90.0, 0.0)


def test_parse_utc_and_zone_offsets():
    assert parse_utc("2024-06-01T06:00:00Z") == parse_utc("2024-06-01T08:00:00+02:00")
    assert parse_utc("2024-06-01T06:00") == np.datetime64("2024-06-01T06:00:00")
    with pytest.raises(ValueError, match="loss_of_contact_time.*ISO 8601"):
        Scenario(loss_of_contact_time="1 June")


# ---------------------------------------------------------------------------------------
# currents
# ---------------------------------------------------------------------------------------
def test_interpolation_matches_scipy_in_4d_and_on_one_time():
    rng = np.random.default_rng(0)
    x = np.linspace(0.0, 1000.0, 5)
    y = np.linspace(-200.0, 800.0, 4)
    z = np.array([1.0, 5.0, 30.0, 100.0, 400.0])  # irregular, like CMEMS levels
    t = np.array([0.0, 100.0, 350.0])
    u, v = rng.normal(size=(2, 3, 5, 4, 5))
    g = GriddedCurrent(u, v, x, y, z, t)
    assert not g.is_uniform
    n = 500
    pos = np.column_stack(
        [rng.uniform(0, 1000, n), rng.uniform(-200, 800, n), -rng.uniform(1, 400, n)]
    )
    tt = rng.uniform(0, 350, n)
    q = np.column_stack([tt, -pos[:, 2], pos[:, 1], pos[:, 0]])
    ref = [RegularGridInterpolator((t, z, y, x), f)(q) for f in (u, v)]
    got = g.velocity(pos, tt)
    np.testing.assert_allclose(got, np.column_stack(ref), rtol=0, atol=1e-12)
    q[:, 0] = 123.0  # one time for all: the blended-slab path
    ref = [RegularGridInterpolator((t, z, y, x), f)(q) for f in (u, v)]
    np.testing.assert_allclose(g.velocity(pos, 123.0), np.column_stack(ref), atol=1e-12)
    np.testing.assert_allclose(g.velocity(pos, np.full(n, 123.0)), np.column_stack(ref),
                               atol=1e-12)
    # beyond the grid: the nearest edge; above the first level: the first level
    edge = g.velocity(np.array([[-500.0, 2000.0, 0.0]]), 0.0)
    np.testing.assert_allclose(edge, [[u[0, 0, -1, 0], v[0, 0, -1, 0]]])
    with pytest.raises(ValueError, match=r"covers t in \[0, 350\]"):
        g.velocity(pos, 351.0)


@pytest.mark.parametrize(
    "levels",
    [
        [1.0182, 3.1657, 5.4649, 10.5, 29.9, 100.0, 500.0, 1000.0, 3000.0],  # CMEMS-like
        [0.0, 1e-4, 1000.0],  # a table would be too big: np.interp fallback
    ],
)
def test_irregular_axis_lookup_matches_np_interp(levels):
    from subsearch_env.oceandata import _Axis

    c = np.array(levels)
    ax = _Axis("depth", c, 1)
    assert ax.uniform is False and (ax.table is None) == (len(levels) == 3)
    rng = np.random.default_rng(1)
    probe = np.concatenate([c, np.nextafter(c, -np.inf), np.nextafter(c, np.inf),
                            rng.uniform(-10.0, 3200.0, 2000), [-1e9, 1e9]])
    i, w = ax.locate(probe)
    assert i.min() >= 0 and i.max() <= c.size - 2 and w.min() >= 0.0 and w.max() <= 1.0
    np.testing.assert_allclose(i + w, np.interp(probe, c, np.arange(c.size)), rtol=0,
                               atol=1e-9)


def _axes_cases():
    """(label, x, y, depth, time) grids exercising every kind of axis of the compiled
    interpolation: uniform, irregular with a look-up table, irregular by bisection (a
    table would be too big), a single node (off), absent."""
    x = np.linspace(0.0, 1000.0, 5)
    y = np.linspace(-200.0, 800.0, 4)
    table_z = np.array([1.0, 5.0, 30.0, 100.0, 400.0])
    search_z = np.array([0.0, 1e-4, 30.0, 400.0])
    table_t = np.array([0.0, 100.0, 350.0])
    search_t = np.array([0.0, 1e-4, 200.0, 350.0])
    return [
        ("4d irregular", x, y, table_z, table_t),
        ("4d uniform", x, y, np.linspace(0.0, 400.0, 5), np.linspace(0.0, 350.0, 8)),
        ("4d bisection", x, y, search_z, search_t),
        ("depth only", x, y, table_z, None),
        ("time only", x, y, None, table_t),
        ("2d", x, y, None, None),
        ("one x node", np.array([500.0]), y, search_z, table_t),
        ("one y node", x, np.array([0.0]), table_z, None),
    ]


@pytest.mark.parametrize("n", [1, 37, 6000])  # one thread, and shared among the cores
@pytest.mark.parametrize("case", _axes_cases(), ids=lambda c: c[0])
def test_compiled_interpolation_equals_the_numpy_code_bit_for_bit(case, n):
    _, x, y, z, t = case
    rng = np.random.default_rng(len(x) + n)
    shape = (() if t is None else (t.size,)) + (() if z is None else (z.size,))
    u, v = rng.normal(size=(2, *shape, y.size, x.size))
    u[..., 0, 0] = -0.0  # signed zeros survive an axis that is off
    g = GriddedCurrent(u, v, x, y, z, t)
    zs = np.array([1.0, 400.0]) if z is None else z
    pos = np.column_stack([rng.uniform(-300.0, 1300.0, n), rng.uniform(-400.0, 1000.0, n),
                           -rng.uniform(-20.0, 500.0, n)])
    k = max(1, n // 4)  # exactly on nodes, and just beside them
    pos[:k, 0] = rng.choice(x, k)
    pos[:k, 1] = rng.choice(y, k)
    pos[:k, 2] = -np.nextafter(rng.choice(zs, k), rng.choice([-np.inf, np.inf], k))
    pos[0] = x[0], y[0], -zs[0]
    t_span = (0.0, 350.0) if t is None else (t[0], t[-1])
    tt = rng.uniform(*t_span, n)
    if t is not None:
        tt[:k] = rng.choice(t, k)
    for when in (tt, float(tt[-1]), np.full(n, tt[-1]), t_span[0], t_span[1]):
        got = g.velocity(pos, when)
        np.testing.assert_array_equal(got, g._velocity_numpy(pos, when), strict=True)
        assert np.array_equal(np.signbit(got), np.signbit(g._velocity_numpy(pos, when)))
    # other layouts and dtypes of the positions
    np.testing.assert_array_equal(g.velocity(pos[::-1], tt[::-1]), g.velocity(pos, tt)[::-1])
    wide = np.column_stack([pos, np.zeros(n)])
    np.testing.assert_array_equal(g.velocity(wide, tt), g.velocity(pos, tt))
    ints = np.rint(pos).astype(np.int64)
    np.testing.assert_array_equal(g.velocity(ints, tt), g._velocity_numpy(ints, tt))
    assert g.velocity(pos[:0], tt[:0]).shape == (0, 2)
    if t is not None:
        for when in (*t, *tt[:5], np.nextafter(t[1], -np.inf)):  # the blended time slice
            slab = g._slab_at(float(when))
            np.testing.assert_array_equal(slab, g._slab_numpy(float(when)), strict=True)
            assert np.array_equal(np.signbit(slab.view(float)),
                                  np.signbit(g._slab_numpy(float(when)).view(float)))
        with pytest.raises(ValueError, match=r"covers t in \[0, 350\] s.*asked for t in"):
            g.velocity(pos, np.full(n, 351.0))
        with pytest.raises(ValueError, match=r"asked for t in \[-1, "):
            g.velocity(pos, np.concatenate([[-1.0], tt[1:]]))


def test_compiled_interpolation_of_the_ionian_sample_equals_the_numpy_code():
    model = DriftModel(load_scenario("ionian-sample"))
    cur = model.current
    st = model.initial_state(5000, np.random.default_rng(3))
    model.advance(st, 3600.0, np.random.default_rng(4))
    spread = st.time_s + np.random.default_rng(5).uniform(0.0, 3600.0, len(st))
    for t in (st.time_s, spread, 1800.0):
        np.testing.assert_array_equal(cur.velocity(st.position, t),
                                      cur._velocity_numpy(st.position, t))
    bed = model.seabed
    for x, y in ((st.position[:, 0], st.position[:, 1]), (st.position[0, 0], st.position[:, 1])):
        np.testing.assert_array_equal(bed.depth_at(x, y), bed._depth_at_numpy(x, y))


@pytest.mark.parametrize("force_interpolation", [False, True])
def test_uniform_file_reproduces_the_constant_current_run_exactly(tmp_path, force_interpolation):
    u0, v0 = 0.125, -0.0625  # exact in float32 and float64
    shape = (HOURS.size, 3, LAT.size, LON.size)
    path = write_currents(tmp_path / "uniform.nc", np.full(shape, u0), np.full(shape, v0),
                          LON, LAT, depth=[1.0, 500.0, 3000.0], time=HOURS)
    noisy = dict(perturbation_correlation_s=1800.0, diffusivity_m2s=0.5)
    const = base_scenario(mean_current_ms=(u0, v0), **noisy)
    fromfile = base_scenario(current_file=path, loss_of_contact_time=LOC, **noisy)
    cur = current_from_scenario(fromfile)
    assert cur.is_uniform
    if force_interpolation:  # the general multilinear path must be exact too
        cur = read_current(path, LocalFrame(LAT0, LON0), LOC)
        cur.is_uniform = False
        model = DriftModel(fromfile, current=cur)
        a = DriftModel(const)
        sa, sb = (m.initial_state(300, np.random.default_rng(5)) for m in (a, model))
        a.advance(sa, 4800.0, np.random.default_rng(6))
        model.advance(sb, 4800.0, np.random.default_rng(6))
        np.testing.assert_array_equal(sb.position, sa.position)
        np.testing.assert_array_equal(sb.velocity, sa.velocity)
    else:
        ta = simulate(const, n_particles=300, seed=4)
        tb = simulate(fromfile, n_particles=300, seed=4)
        np.testing.assert_array_equal(tb.positions, ta.positions)
        assert np.ptp(tb.positions[-1, :, 0]) > 100.0  # it did move and spread


def test_known_gradient_gives_the_analytic_drift(tmp_path):
    # u = S y + A t (shear in y, steady acceleration), v = v0 + C depth (sheared in depth):
    # a particle that follows the water at a fixed depth d has v = v0 + C d =: w and
    # x(T) = x0 + S (y0 T + w T^2 / 2) + A T^2 / 2.
    S, A, v0, C = 1e-4, 1e-6, 0.05, 5e-5
    t_s = (HOURS - pd.Timestamp("2024-06-01T06:00")).total_seconds().to_numpy()
    depth = np.array([0.5, 200.0, 800.0, 1300.0, 3000.0])  # irregular; 1000 m lies between
    T, D, Y, X = np.meshgrid(t_s, depth, (LAT - LAT0) * M_LAT, (LON - LON0) * M_LON,
                             indexing="ij")
    path = write_currents(tmp_path / "gradient.nc", S * Y + A * T, v0 + C * D + 0 * X,
                          LON, LAT, depth=depth, time=HOURS)
    # a very large drag area makes the vehicle follow the water (slip ~ 2e-6 m/s)
    s = base_scenario(current_file=path, loss_of_contact_time=LOC, drift_dt_s=2.0,
                      drag_coefficient=100.0, frontal_area_m2=1e6, **CALM)
    model = DriftModel(s)
    rng = np.random.default_rng(0)
    st = model.initial_state(2, rng)
    dur = 4800.0
    model.advance(st, dur, rng)
    x0, y0, z0 = s.initial_position_m
    w = v0 + C * 1000.0
    x_exact = x0 + S * (y0 * dur + w * dur**2 / 2) + A * dur**2 / 2
    assert st.position[0, 2] == pytest.approx(z0, abs=1e-6)
    assert st.position[0, 1] == pytest.approx(y0 + w * dur, abs=0.05)
    # first order in dt: the water is taken at the start of each 2 s step (~0.05 m here)
    assert st.position[0, 0] == pytest.approx(x_exact, abs=0.1)
    assert x_exact - x0 > 800.0


def test_land_and_below_seafloor_cells(tmp_path):
    shape = (2, LAT.size, LON.size)  # depth levels 10 m, 2000 m; no time axis
    u = np.full(shape, 0.2)
    v = np.full(shape, 0.1)
    u[1] = 0.05  # deep water slower
    u[:, :, -3:] = np.nan  # land to the east: every depth
    v[:, :, -3:] = np.nan
    u[1, 0, 0] = v[1, 0, 0] = np.nan  # below the model's sea floor in the SW corner
    path = write_currents(tmp_path / "coast.nc", u, v, LON, LAT, depth=[10.0, 2000.0])
    cur = read_current(path, LocalFrame(LAT0, LON0))
    assert cur.time_s is None and cur.land[:, -3:].all() and not cur.land[:, :-3].any()
    land_x = (LON[-2] - LON0) * M_LON
    water_x = (LON[2] - LON0) * M_LON
    sw = np.array([(LON[0] - LON0) * M_LON, (LAT[0] - LAT0) * M_LAT])
    pos = np.array([[land_x, 0.0, -10.0], [water_x, 0.0, -2000.0], [*sw, -2000.0]])
    got = cur.velocity(pos, 0.0)
    np.testing.assert_array_equal(got[0], [0.0, 0.0])  # land: no current
    np.testing.assert_allclose(got[1], [0.05, 0.1])
    np.testing.assert_allclose(got[2], [0.2, 0.1])  # filled from the level above
    # halfway between the last wet node and the first land node: half the current
    mid = (0.5 * (LON[-4] + LON[-3]) - LON0) * M_LON
    np.testing.assert_allclose(cur.velocity(np.array([[mid, 0.0, -10.0]]), 0.0), [[0.1, 0.05]])
    # a start on land is an error
    s = base_scenario(current_file=path, initial_position_m=(land_x - 5.0, 1500.0, -100.0),
                      grid_shape=(16, 10))
    with pytest.raises(ValueError, match="on land"):
        DriftModel(s)


def test_coverage_errors(tmp_path):
    ok_shape = (HOURS.size, 2, LAT.size, LON.size)
    ones = np.full(ok_shape, 0.1)
    small = write_currents(tmp_path / "small.nc", ones[:, :, :, :3], ones[:, :, :, :3],
                           LON[:3], LAT, depth=[1.0, 3000.0], time=HOURS)
    with pytest.raises(ValueError, match="current_file=.*small.nc.*does not cover the search "
                                         "grid.*east"):
        DriftModel(base_scenario(current_file=small, loss_of_contact_time=LOC))
    good = write_currents(tmp_path / "good.nc", ones, ones, LON, LAT, depth=[1.0, 3000.0],
                          time=HOURS)
    with pytest.raises(ValueError, match="has 9 time steps.*set loss_of_contact_time"):
        DriftModel(base_scenario(current_file=good))
    late = "2024-06-01T11:00:00Z"  # the file ends 2 h later, the search needs 1.8 h + ...
    with pytest.raises(ValueError, match="does not cover the time span.*needs \\[0, 4800\\]"):
        DriftModel(base_scenario(current_file=good, loss_of_contact_time="2024-06-01T04:00Z"))
    DriftModel(base_scenario(current_file=good, loss_of_contact_time=late))  # 7200 s > 4800 s
    shallow = write_currents(tmp_path / "shallow.nc", ones, ones, LON, LAT, depth=[1.0, 500.0],
                             time=HOURS)
    with pytest.raises(ValueError, match="does not reach the last known depth 1000 m"):
        DriftModel(base_scenario(current_file=shallow, loss_of_contact_time=LOC))
    # a longer run than the file holds fails loudly instead of extrapolating
    ramp = ones * np.arange(HOURS.size)[:, None, None, None]  # not uniform: varies in time
    good = write_currents(tmp_path / "ramp.nc", ramp / 10, ones, LON, LAT, depth=[1.0, 3000.0],
                          time=HOURS)
    s = base_scenario(current_file=good, loss_of_contact_time=late, **CALM)
    with pytest.raises(ValueError, match="covers t in \\[-21600, 7200\\] s"):
        simulate(s, n_particles=5, duration_s=9000.0)


def test_file_format_errors(tmp_path):
    shape = (2, LAT.size, LON.size)
    only_u = write_currents(tmp_path / "only_u.nc", np.zeros(shape), None, LON, LAT,
                            depth=[1.0, 3000.0])
    with pytest.raises(ValueError, match="no variable 'vo'.*the file has \\['uo'\\]"):
        DriftModel(base_scenario(current_file=only_u))
    cms = write_currents(tmp_path / "cms.nc", np.zeros(shape), np.zeros(shape), LON, LAT,
                         depth=[1.0, 3000.0], units="cm s-1")
    with pytest.raises(ValueError, match="units 'cm s-1'; expected m/s"):
        DriftModel(base_scenario(current_file=cms))
    gap = np.zeros((3, 2, LAT.size, LON.size))
    gap[1] = np.nan
    holes = write_currents(tmp_path / "holes.nc", gap, gap, LON, LAT, depth=[1.0, 3000.0],
                           time=HOURS[:3])
    with pytest.raises(ValueError, match="time step 1 .*2024-06-01T06:00.* no valid"):
        read_current(holes, LocalFrame(LAT0, LON0), LOC)
    text = tmp_path / "notes.nc"
    text.write_text("not netcdf\n")
    with pytest.raises(ValueError, match="notes.nc.*not a NetCDF file"):
        DriftModel(base_scenario(current_file=str(text)))
    with pytest.raises(ValueError, match="current_file=.*no such file"):
        base_scenario(current_file=str(tmp_path / "missing.nc"))


def test_netcdf4_needs_h5py_and_says_so(tmp_path, monkeypatch):
    fake = tmp_path / "cmems.nc"
    fake.write_bytes(b"\x89HDF\r\n\x1a\n" + bytes(100))
    monkeypatch.setitem(sys.modules, "h5py", None)  # import h5py -> ImportError
    with pytest.raises(ValueError, match="NetCDF4/HDF5 file; reading it needs h5py"):
        netcdf_engine(fake, "current_file")


@pytest.mark.skipif(importlib.util.find_spec("h5py") is None, reason="h5py not installed")
def test_netcdf4_file_reads_like_netcdf3(tmp_path):
    rng = np.random.default_rng(1)
    u, v = rng.normal(0, 0.1, (2, HOURS.size, 2, LAT.size, LON.size))
    a = write_currents(tmp_path / "a.nc", u, v, LON, LAT, depth=[1.0, 3000.0], time=HOURS)
    b = write_currents(tmp_path / "b.nc", u, v, LON, LAT, depth=[1.0, 3000.0], time=HOURS,
                       engine="h5netcdf", format="NETCDF4")
    assert netcdf_engine(b) == "h5netcdf" and netcdf_engine(a) == "scipy"
    fr = LocalFrame(LAT0, LON0)
    pos = np.array([[100.0, 200.0, -50.0], [2500.0, 2900.0, -1500.0]])
    np.testing.assert_array_equal(read_current(a, fr, LOC).velocity(pos, 10.0),
                                  read_current(b, fr, LOC).velocity(pos, 10.0))


def test_longitudes_0_360_and_descending_latitudes(tmp_path):
    rng = np.random.default_rng(2)
    u, v = rng.normal(0, 0.1, (2, LAT.size, LON.size))
    a = write_currents(tmp_path / "a.nc", u, v, LON - 20.0, LAT)  # around -1 deg E
    b = write_currents(tmp_path / "b.nc", u[::-1], v[::-1], LON + 340.0, LAT[::-1])
    fr = LocalFrame(LAT0, LON0 - 20.0)
    pos = np.column_stack([rng.uniform(0, 3000, 20), rng.uniform(0, 3000, 20), np.zeros(20)])
    np.testing.assert_allclose(read_current(a, fr).velocity(pos, 0.0),
                               read_current(b, fr).velocity(pos, 0.0), atol=1e-15)


# ---------------------------------------------------------------------------------------
# bathymetry
# ---------------------------------------------------------------------------------------
def test_bathymetry_file_sinking_particles_rest_at_its_depth(tmp_path):
    lon = np.linspace(18.97, 19.07, 25)
    lat = np.linspace(37.97, 38.06, 22)
    # a plane in lon/lat is a plane in the local frame: 2500 m + 40 m/km east - 30 m/km north
    plane = lambda x, y: 2500.0 + 0.04 * x - 0.03 * y  # noqa: E731
    lon2, lat2 = np.meshgrid(lon, lat)
    elev = -plane((lon2 - LON0) * M_LON, (lat2 - LAT0) * M_LAT)
    path = write_gebco(tmp_path / "gebco.nc", elev, lon, lat)
    s = base_scenario(bathymetry_file=path, mass_excess=0.03, seabed_depth_m=1000.0,
                      perturbation_speed_ms=(0.1, 0.3))  # seabed_depth_m is not used
    model = DriftModel(s)
    assert isinstance(model.seabed, BathymetrySeabed)
    rng = np.random.default_rng(3)
    st = model.initial_state(200, rng)
    model.advance(st, 3 * 3600.0, rng)
    assert st.resting.all()
    expected = -plane(st.position[:, 0], st.position[:, 1])
    np.testing.assert_allclose(st.position[:, 2], expected, rtol=0, atol=1e-6)
    assert np.ptp(expected) > 50.0  # they rest at different depths of the slope
    with pytest.raises(ValueError, match="bathymetry_file=.*does not cover the search grid"):
        DriftModel(base_scenario(bathymetry_file=path, grid_shape=(40, 10)))


def test_particles_strand_at_the_coast(tmp_path):
    lon = np.linspace(18.97, 19.07, 11)
    lat = np.linspace(37.97, 38.06, 10)
    x_coast = 2000.0  # elevation rises eastwards through 0 m at x = 2 km
    lon2, lat2 = np.meshgrid(lon, lat)
    elev = -0.5 * (x_coast - (lon2 - LON0) * M_LON)  # 1 m per 2 m: -1000 m .. +2.4 km
    path = write_gebco(tmp_path / "coast.nc", elev, lon, lat)
    s = base_scenario(bathymetry_file=path, initial_position_m=(1000.0, 1500.0, -1.0),
                      mass_excess=-0.01, mean_current_ms=(0.2, 0.0), **CALM)
    tr = simulate(s, n_particles=3, duration_s=3 * 3600.0, output_times_s=[0.0, 10800.0])
    assert tr.resting[-1].all()
    np.testing.assert_array_equal(tr.positions[-1, :, 2], 0.0)
    x_end = tr.positions[-1, :, 0]
    assert np.all(x_end >= x_coast) and np.all(x_end <= x_coast + 0.2 * 60.0 + 1e-6)


def test_gebco_nan_is_an_error(tmp_path):
    elev = np.full((LAT.size, LON.size), -3000.0)
    elev[2, 3] = np.nan
    path = write_gebco(tmp_path / "nan.nc", elev, LON, LAT)
    with pytest.raises(ValueError, match="bathymetry_file=.*1 NaN"):
        DriftModel(base_scenario(bathymetry_file=path))


# ---------------------------------------------------------------------------------------
# profiles
# ---------------------------------------------------------------------------------------
def test_csv_profile_equals_the_builtin_profile_and_netcdf_is_potential_temperature(tmp_path):
    builtin = density_profile(base_scenario())
    csv_prof = read_profile(DATA / "ionian-sample-ts.csv", LAT0, LON0)
    np.testing.assert_array_equal(csv_prof.rho_table, builtin.rho_table)
    nc_prof = density_profile(base_scenario(profile_file=str(DATA / "ionian-sample-ts.nc")))
    # thetao (potential temperature) converted back to in-situ: the same water to ~1e-3
    # kg/m^3 (the sample's levels differ from the profile's rows; float32 storage)
    z = -np.array([0.0, 100.0, 500.0, 1000.0, 2000.0, 3500.0])
    np.testing.assert_allclose(nc_prof(z), builtin(z), rtol=0, atol=0.02)
    # reading thetao as if it were in-situ would be ~0.1 kg/m^3 off at 3.5 km
    pt_as_insitu = tmp_path / "wrong.csv"
    ds = xr.open_dataset(DATA / "ionian-sample-ts.nc", engine="scipy")
    d = ds.depth.values
    t = ds.thetao.mean(("time", "latitude", "longitude")).values
    sp = ds.so.mean(("time", "latitude", "longitude")).values
    rows = "\n".join(f"{a},{b},{c}" for a, b, c in zip(d, t, sp, strict=True))
    pt_as_insitu.write_text("depth_m,temperature_c,salinity_psu\n" + rows + "\n")
    wrong = read_profile(pt_as_insitu, LAT0, LON0)
    assert abs(float(wrong(-3500.0)) - float(builtin(-3500.0))) > 0.05


def test_profile_errors(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("depth,temp,salt\n0,15,38\n10,14,38\n")
    with pytest.raises(ValueError, match="profile_file=.*missing column.*depth_m"):
        DriftModel(base_scenario(profile_file=str(bad)))
    shape = (2, LAT.size, LON.size)
    nc = write_currents(tmp_path / "uv.nc", np.zeros(shape), np.zeros(shape), LON, LAT,
                        depth=[1.0, 10.0])
    with pytest.raises(ValueError, match="no variable 'thetao'"):
        read_profile(nc, LAT0, LON0)


# ---------------------------------------------------------------------------------------
# preset, paths and the sample files
# ---------------------------------------------------------------------------------------
def test_ionian_sample_preset_uses_the_bundled_files():
    s = load_scenario("ionian-sample")
    for name in ("current_file", "bathymetry_file", "profile_file"):
        p = Path(getattr(s, name))
        assert p.is_absolute() and p.is_file() and p.parent == DATA
    model = DriftModel(s)
    assert isinstance(model.current, GriddedCurrent) and model.current.time_s is not None
    assert isinstance(model.seabed, BathymetrySeabed)
    tr = simulate(s, n_particles=50, seed=1)
    calm = simulate(s.replace(current_file=None), n_particles=50, seed=1)
    shift = tr.positions[-1, :, :2].mean(0) - calm.positions[-1, :, :2].mean(0)
    assert np.hypot(*shift) > 50.0  # the file's current moved the cloud
    assert np.all(np.isfinite(tr.positions))


def test_relative_paths_resolve_against_the_toml_file(tmp_path):
    sub = tmp_path / "case"
    sub.mkdir()
    shape = (2, LAT.size, LON.size)
    write_currents(sub / "cur.nc", np.full(shape, 0.1), np.zeros(shape), LON, LAT,
                   depth=[1.0, 3000.0])
    toml = sub / "case.toml"
    toml.write_text(
        'base = "ionian-sample"\nname = "mine"\ncurrent_file = "cur.nc"\n'
        "grid_shape = [10, 10]\ninitial_position_m = [1500.0, 1500.0, -1000.0]\n"
    )
    s = load_scenario(str(toml))
    assert s.current_file == str(sub / "cur.nc")
    assert Path(s.bathymetry_file).parent == DATA  # from the preset: package data
    assert current_from_scenario(s).is_uniform
    toml.write_text('base = "ionian-sample"\ncurrent_file = "nope.nc"\n')
    with pytest.raises(ValueError, match="case.toml.*current_file='.*nope.nc'.*no such file"):
        load_scenario(toml)


def test_sample_files_are_small_synthetic_and_reproducible(tmp_path):
    spec = importlib.util.spec_from_file_location("make_sample_data",
                                                  ROOT / "scripts" / "make_sample_data.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    written = mod.write_all(tmp_path)
    assert len(written) == 4
    for p in written:
        shipped = DATA / p.name
        assert shipped.stat().st_size < 200_000
        assert shipped.read_bytes() == p.read_bytes(), f"{p.name}: rerun the script"
        if p.suffix == ".nc":
            with xr.open_dataset(shipped, engine="scipy") as ds:
                assert "SYNTHETIC" in ds.attrs["comment"]
        else:
            assert "SYNTHETIC" in shipped.read_text()
