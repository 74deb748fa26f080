"""The ensemble's ring prior against a numpy reference, and its vectorised hypot against
libm's (``np.hypot``; numba's ``math.hypot`` calls it too, while CPython's ``math.hypot`` is
its own)."""

from __future__ import annotations

import platform

import numpy as np
import pytest

from subsearch_env.ensemble import ensemble_rings, ensemble_rings_threads, hypot_into


def _glibc_at_least(major: int, minor: int) -> bool:
    lib, version = platform.libc_ver()
    if lib != "glibc":
        return False
    parts = tuple(int(p) for p in version.split(".")[:2])
    return parts >= (major, minor)


def _cases() -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    xs, ys = [], []
    for _ in range(20):
        xs.append(rng.normal(0, 1, 50_000) * 10.0 ** rng.uniform(-8, 8))
        ys.append(rng.normal(0, 1, 50_000) * 10.0 ** rng.uniform(-8, 8))
    x, y = np.concatenate(xs), np.concatenate(ys)
    special = [0.0, -0.0, 1.0, 3.0, np.inf, -np.inf, np.nan, 1e-310, 5e-324, 1e300,
               2.0**511, 2.0**-511, 1e-160]
    sx, sy = np.meshgrid(special, special)
    return np.concatenate([x, sx.ravel(), [0.0] * 100]), np.concatenate([y, sy.ravel(), x[:100]])


def test_hypot_into_is_within_an_ulp_of_libm():
    x, y = _cases()
    out = np.empty_like(x)
    hypot_into(x, y, out)
    ref = np.hypot(x, y)
    finite = np.isfinite(ref)
    assert np.array_equal(np.isnan(out), np.isnan(ref))
    assert np.array_equal(out[np.isinf(ref)], ref[np.isinf(ref)])
    assert (np.abs(out[finite] - ref[finite]) <= np.spacing(ref[finite])).all()


@pytest.mark.skipif(not _glibc_at_least(2, 35), reason="the algorithm of glibc >= 2.35")
def test_hypot_into_is_glibcs_hypot_to_the_bit():
    x, y = _cases()
    out = np.empty_like(x)
    hypot_into(x, y, out)
    ref = np.hypot(x, y)
    assert np.array_equal(out.view(np.int64), ref.view(np.int64))


def _ring_inputs(E=9, M=128, n_times=6, seed=0):
    rng = np.random.default_rng(seed)
    xy = rng.normal(4800.0, 2500.0, (n_times, 2, E * M))
    shift = rng.normal(0.0, 400.0, (E, 2))
    centres = rng.integers(0, 32, (E, n_times, 2))
    return xy, shift, centres


@pytest.mark.parametrize("kernel", [ensemble_rings, ensemble_rings_threads])
def test_ensemble_rings_match_a_numpy_reference(kernel):
    xy, shift, centres = _ring_inputs()
    n_times, _, total = xy.shape
    E, n_k, c = len(shift), 40, 300.0
    M = total // E
    rings = np.full((E, n_times, n_k), np.nan)  # every entry must be written
    relax = np.full((E, n_times), np.nan)
    kernel(xy, shift, centres, c, rings, relax)
    for e in range(E):
        x = xy[:, 0, e * M:(e + 1) * M] + shift[e, 0]
        y = xy[:, 1, e * M:(e + 1) * M] + shift[e, 1]
        ring = np.rint(np.hypot(np.floor(x / c) - centres[e, :, :1],
                                np.floor(y / c) - centres[e, :, 1:]))
        for t in range(n_times):
            inside = ring[t] < n_k  # beyond the last ring: outside, left out
            ref = np.bincount(ring[t][inside].astype(int), minlength=n_k) / M
            np.testing.assert_allclose(rings[e, t], ref, rtol=1e-12, atol=1e-15)
        moved = np.hypot(np.diff(xy[:, 0, e * M:(e + 1) * M], axis=0),
                         np.diff(xy[:, 1, e * M:(e + 1) * M], axis=0)).mean(axis=1)
        np.testing.assert_allclose(relax[e], np.r_[1.0, np.exp(-4 / np.pi * moved / c)],
                                   rtol=1e-12)
    assert 0 < rings.sum() < E * n_times  # some particles fell outside, most did not


def test_threaded_rings_equal_the_serial_ones_to_the_bit():
    xy, shift, centres = _ring_inputs(E=33, seed=1)
    out = [(np.empty((33, 6, 63)), np.empty((33, 6))) for _ in range(2)]
    ensemble_rings(xy, shift, centres, 300.0, *out[0])
    ensemble_rings_threads(xy, shift, centres, 300.0, *out[1])
    for a, b in zip(out[0], out[1], strict=True):
        assert np.array_equal(a, b)
