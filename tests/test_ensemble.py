"""The ensemble's vectorised hypot against libm's (``np.hypot``; numba's ``math.hypot`` calls
it too, while CPython's ``math.hypot`` is its own)."""

from __future__ import annotations

import platform

import numpy as np
import pytest

from subsearch_env.ensemble import hypot_into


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
