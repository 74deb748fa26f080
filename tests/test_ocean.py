"""Tests of subsearch_env.ocean: density profile, seabeds, currents, vehicle mass."""

from __future__ import annotations

import gsw
import numpy as np
import pytest

from subsearch_env.ocean import (
    IONIAN_PROFILE,
    BathymetrySeabed,
    Current,
    DensityProfile,
    Seabed,
    UniformCurrent,
    density_profile,
    resolved_mass_kg,
)
from subsearch_env.scenario import load_scenario

ROWS = np.array(IONIAN_PROFILE)


@pytest.fixture(scope="module")
def profile() -> DensityProfile:
    return density_profile(load_scenario("paper-neutral"))


def _gsw_rho(depth: np.ndarray, lat: float = 38.0, lon: float = 19.0) -> np.ndarray:
    """gsw called directly on the profile linearly interpolated to ``depth``."""
    t = np.interp(depth, ROWS[:, 0], ROWS[:, 1])
    sp = np.interp(depth, ROWS[:, 0], ROWS[:, 2])
    p = gsw.p_from_z(-depth, lat)
    sa = gsw.SA_from_SP(sp, p, lon, lat)
    return gsw.rho(sa, gsw.CT_from_t(sa, t, p), p)


def test_profile_matches_gsw(profile):
    # at table rows, between rows, and at profile rows; the table is 1 m, so the linear
    # interpolation error is ~ rho'' dz^2 / 8, far below 1e-4 kg/m^3
    depth = np.array([0.0, 37.3, 250.0, 555.5, 1000.0, 2222.2, 2999.9, 4000.0])
    np.testing.assert_allclose(profile(-depth), _gsw_rho(depth), rtol=0, atol=1e-4)


def test_profile_other_location_uses_lat_lon():
    s = load_scenario("paper-neutral", latitude_deg=36.0, longitude_deg=21.0)
    depth = np.array([100.0, 1500.0])
    got = density_profile(s)(-depth)
    np.testing.assert_allclose(got, _gsw_rho(depth, 36.0, 21.0), rtol=0, atol=1e-4)
    assert np.all(np.abs(got - density_profile(load_scenario("paper-neutral"))(-depth)) > 1e-4)


def test_profile_increases_with_depth_and_is_plausible(profile):
    assert np.all(np.diff(profile.rho_table) > 0.0)
    assert np.all(profile.gradient(-np.arange(0.0, 5000.0, 7.0)) > 0.0)
    # in-situ density of the Ionian: ~1027.5 at the surface, ~1033.6 at 1 km, ~1042 at 3 km
    assert 1027.0 < float(profile(0.0)) < 1028.5
    assert 1033.0 < float(profile(-1000.0)) < 1034.2
    assert 1041.5 < float(profile(-3000.0)) < 1043.0
    # above the surface: the surface value; below the table: the bottom value
    assert float(profile(5.0)) == float(profile(0.0))
    assert float(profile(-20_000.0)) == profile.rho_table[-1]


def test_profile_is_cached():
    a = density_profile(load_scenario("paper-neutral"))
    b = density_profile(load_scenario("paper-sinking"))
    assert a is b


def test_neutral_depth(profile):
    for depth in (0.5, 123.456, 1000.0, 2999.25):
        target = float(profile(-depth))
        z = profile.neutral_depth(target)
        assert z == pytest.approx(-depth, abs=1e-6)
    assert profile.neutral_depth(float(profile(0.0))) == 0.0
    assert profile.neutral_depth(1000.0) is None  # lighter than surface water: floats
    assert profile.neutral_depth(1100.0) is None  # denser than any water: sinks


def test_resolved_mass():
    s = load_scenario("paper-neutral")
    rho0 = float(density_profile(s)(-1000.0))
    assert resolved_mass_kg(s) == pytest.approx(rho0 * s.volume_m3, rel=1e-12)
    s2 = s.replace(mass_excess=0.01)
    assert resolved_mass_kg(s2) == pytest.approx(1.01 * rho0 * s.volume_m3, rel=1e-12)
    assert resolved_mass_kg(s.replace(mass_kg=12_345.0)) == 12_345.0


def test_flat_seabed():
    sb = Seabed.from_scenario(load_scenario("paper-sinking"))
    assert sb.is_flat and sb.depth_m == 3000.0
    np.testing.assert_array_equal(sb.depth_at(np.zeros(4), np.ones(4)), np.full(4, 3000.0))


def test_bathymetry_bilinear():
    x = np.array([0.0, 100.0, 200.0])
    y = np.array([0.0, 50.0])
    dep = np.array([[1000.0, 1100.0, 1300.0], [2000.0, 2100.0, 2500.0]])
    sb = BathymetrySeabed(dep, x, y)
    assert not sb.is_flat and sb.max_depth_m == 2500.0
    # nodes
    np.testing.assert_allclose(
        sb.depth_at(np.array([0.0, 200.0]), np.array([0.0, 50.0])), [1000.0, 2500.0]
    )
    # cell centre = mean of the four corners; edge midpoint
    got = sb.depth_at(np.array([150.0, 50.0]), np.array([25.0, 0.0]))
    np.testing.assert_allclose(got, [(1100 + 1300 + 2100 + 2500) / 4, 1050.0])
    # outside: the nearest edge value
    np.testing.assert_allclose(
        sb.depth_at(np.array([-50.0, 900.0]), np.array([-9.0, 99.0])), [1000.0, 2500.0]
    )
    # a plane is reproduced exactly
    xx, yy = np.meshgrid(np.linspace(0, 1000, 6), np.linspace(0, 500, 4))
    plane = BathymetrySeabed(2000.0 + 0.3 * xx - 0.7 * yy, xx[0], yy[:, 0])
    px, py = np.random.default_rng(0).uniform(0, 500, (2, 50))
    np.testing.assert_allclose(plane.depth_at(px, py), 2000.0 + 0.3 * px - 0.7 * py)


@pytest.mark.parametrize("n", [1, 50, 20_000])  # one thread, and shared among the cores
@pytest.mark.parametrize("land", [False, True])
def test_compiled_bathymetry_equals_the_numpy_code_bit_for_bit(n, land):
    rng = np.random.default_rng(n)
    x = np.linspace(-100.0, 1100.0, 13)
    y = np.linspace(0.0, 500.0, 6)
    dep = rng.uniform(-300.0 if land else 10.0, 3000.0, (y.size, x.size))
    dep[0, 0] = 10.0
    sb = BathymetrySeabed(dep, x, y, allow_land=land)
    px = rng.uniform(-500.0, 1500.0, n)
    py = rng.uniform(-100.0, 600.0, n)
    k = max(1, n // 4)  # on the nodes
    px[:k] = rng.choice(x, k)
    py[:k] = rng.choice(y, k)
    cols = np.column_stack([px, np.zeros(n), py])  # strided columns, as the drift passes
    for a, b in ((px, py), (cols[:, 0], cols[:, 2]), (px[:1], py), (px[0], py[0]),
                 (px.reshape(-1, 1), py[:3]), (list(px[:3]), py[:3].astype(np.float32))):
        got = sb.depth_at(a, b)
        ref = sb._depth_at_numpy(a, b)
        assert got.shape == ref.shape
        np.testing.assert_array_equal(got, ref)
    assert sb.depth_at(px[:0], py[:0]).shape == (0,)


def test_uniform_current():
    c = UniformCurrent(0.1, -0.2)
    assert isinstance(c, Current) and c.is_uniform
    v = c.velocity(np.zeros((5, 3)), 100.0)
    assert v.shape == (5, 2)
    np.testing.assert_array_equal(v, np.tile([0.1, -0.2], (5, 1)))


@pytest.mark.parametrize(
    "build, name",
    [
        (lambda: Seabed(-5.0), "depth_m"),
        (lambda: Seabed(float("nan")), "depth_m"),
        (lambda: UniformCurrent(9.0, 0.0), "u"),
        (lambda: UniformCurrent(0.0, float("inf")), "v"),
        (lambda: BathymetrySeabed(np.ones((2, 2)) * 100, [0, 1, 2], [0, 1]), "depth_m"),
        (lambda: BathymetrySeabed(-np.ones((2, 2)), [0, 1], [0, 1]), "depth_m"),
        (lambda: BathymetrySeabed(np.ones((3, 2)) * 100, [0, 1], [0, 1, 5]), "y_m"),
        (lambda: DensityProfile([0, 10], [15, 14], [38, 38.5], 95.0, 19.0), "latitude_deg"),
        (lambda: DensityProfile([5, 10], [15, 14], [38, 38.5], 38.0, 19.0), "depth_m"),
        (lambda: DensityProfile([0, 10], [15, 14], [38], 38.0, 19.0), "salinity_psu"),
        (lambda: DensityProfile([0, 10], [15, 14], [38, 38], 38.0, 19.0, dz_m=0.0), "dz_m"),
    ],
)
def test_bad_arguments(build, name):
    with pytest.raises(ValueError, match=name):
        build()
