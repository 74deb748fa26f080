"""Tests of the belief: Poisson prior (eq 4-6), Bayes updates, particle filter."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from subsearch_env.belief import (
    ParticleBelief,
    PoissonBelief,
    bayes_update,
    detection_probability,
    poisson_lambda,
    poisson_prior,
    sample_positions,
    search_interval,
    systematic_resample,
    weighted_histogram,
)
from subsearch_env.grid import Grid
from subsearch_env.scenario import Scenario

FAST = settings(max_examples=40, deadline=None)


def reference_prior(grid: Grid, cx: int, cy: int, lam: float) -> np.ndarray:
    """Eq 4 by loops: pmf(k) / N_k, renormalised over the grid."""
    dist = {}
    for iy in range(grid.ny):
        for ix in range(grid.nx):
            dist[(ix, iy)] = abs(ix - cx) + abs(iy - cy)
    n_k: dict[int, int] = {}
    for k in dist.values():
        n_k[k] = n_k.get(k, 0) + 1
    p = np.zeros(grid.shape)
    for (ix, iy), k in dist.items():
        p[iy, ix] = stats.poisson.pmf(k, lam) / n_k[k]
    return p / p.sum()


def tv(a: np.ndarray, b: np.ndarray) -> float:
    return 0.5 * float(np.abs(np.asarray(a) - np.asarray(b)).sum())


# --- eq 5 and 6 --------------------------------------------------------------------------
def test_poisson_lambda_values():
    assert poisson_lambda(1200.0, 1200.0, 0.2) == pytest.approx(0.2)
    assert poisson_lambda(3000.0, 1200.0, 0.2) == pytest.approx(0.2 + math.log(2.5))
    np.testing.assert_allclose(
        poisson_lambda(np.array([1200.0, 2400.0]), 1200.0, 0.2), [0.2, 0.2 + math.log(2)]
    )


@pytest.mark.parametrize("t", [1200.0 * math.exp(-0.2), 100.0, 0.0, -5.0, float("nan")])
def test_poisson_lambda_nonpositive_raises_with_range(t):
    with pytest.raises(ValueError, match=r"allowed range \(982\.4"):
        poisson_lambda(t, 1200.0, 0.2)


def test_poisson_lambda_bad_t0():
    with pytest.raises(ValueError, match="t0_s"):
        poisson_lambda(10.0, 0.0, 0.2)


def test_search_interval_eq6():
    assert search_interval(0, 1200.0, 1800.0) == (1200.0, 3000.0)
    assert search_interval(10, 1200.0, 1800.0) == (1200.0 + 18000.0, 1200.0 + 19800.0)
    with pytest.raises(ValueError, match="n="):
        search_interval(-1, 1200.0, 1800.0)


# --- eq 4 --------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "nx, ny, cx, cy, lam",
    [
        (7, 5, 3, 2, 1.5),  # interior
        (7, 5, 0, 0, 0.2),  # corner, the paper's m_p
        (7, 5, 6, 4, 3.0),  # opposite corner
        (7, 5, 0, 2, 2.0),  # west edge
        (7, 5, 3, 4, 0.7),  # north edge
        (1, 1, 0, 0, 1.0),  # a single cell
        (1, 9, 0, 4, 2.5),  # a single column
        (32, 32, 5, 30, 4.0),
    ],
)
def test_poisson_prior_matches_scipy_pmf_over_nk(nx, ny, cx, cy, lam):
    g = Grid(nx, ny, 300.0)
    p = poisson_prior(g, cx, cy, lam)
    assert p.shape == (ny, nx) and p.dtype == np.float64
    np.testing.assert_allclose(p, reference_prior(g, cx, cy, lam), rtol=1e-12, atol=1e-300)
    assert p.sum() == pytest.approx(1.0, abs=1e-12)


def test_poisson_prior_eq4_ratio_for_distance_4():
    """The paper's example: P_f = P(chi = 4) / N_4 (up to the grid renormalisation)."""
    g = Grid(11, 11, 300.0)
    lam = 1.3
    p = poisson_prior(g, 5, 5, lam)
    n4 = 16  # the diamond |dx| + |dy| = 4 fits in the 11x11 grid around its centre
    z = stats.poisson.cdf(10, lam)  # all distances 0..10 are on the grid
    assert p[5, 9] == pytest.approx(stats.poisson.pmf(4, lam) / n4 / z, rel=1e-12)


@FAST
@given(
    st.integers(1, 9),
    st.integers(1, 9),
    st.data(),
    st.floats(0.01, 30.0),
)
def test_poisson_prior_property(nx, ny, data, lam):
    g = Grid(nx, ny, 10.0)
    cx = data.draw(st.integers(0, nx - 1))
    cy = data.draw(st.integers(0, ny - 1))
    p = poisson_prior(g, cx, cy, lam)
    np.testing.assert_allclose(p, reference_prior(g, cx, cy, lam), rtol=1e-9, atol=1e-300)
    assert np.isfinite(p).all() and (p >= 0).all()
    assert p.sum() == pytest.approx(1.0)
    assert p[cy, cx] == p.max() or lam > 1.0  # the mode is at the centre for lam <= 1


def test_poisson_prior_batched_equals_single():
    g = Grid(9, 6, 100.0)
    cx = np.array([0, 8, 4, 2])
    cy = np.array([0, 5, 3, 5])
    lam = np.array([0.2, 1.0, 2.5, 1.0])
    pb = poisson_prior(g, cx, cy, lam)
    assert pb.shape == (4, 6, 9)
    for b in range(4):
        np.testing.assert_allclose(pb[b], reference_prior(g, cx[b], cy[b], lam[b]), rtol=1e-12)
    # scalar lambda broadcast over centres
    pb2 = poisson_prior(g, cx, cy, 1.0)
    np.testing.assert_allclose(pb2[1], pb[1])


def test_poisson_prior_large_grid_fallback_matches():
    g = Grid(150, 140, 10.0)  # too big for the N_k table: counts per call
    p = poisson_prior(g, np.array([3, 149]), np.array([70, 0]), 6.0)
    assert p.shape == (2, 140, 150)
    small = Grid(20, 15, 10.0)
    ref = reference_prior(small, 3, 7, 6.0)
    np.testing.assert_allclose(poisson_prior(small, 3, 7, 6.0), ref, rtol=1e-12)
    # the fallback against loops at a corner of the big grid, on the reachable part
    d = g.manhattan_from(149, 0)
    expected = stats.poisson.pmf(d, 6.0) / np.bincount(d.ravel())[d]
    np.testing.assert_allclose(p[1], expected / expected.sum(), rtol=1e-9, atol=1e-300)


def test_poisson_prior_off_grid_centre_is_clipped_or_raises():
    g = Grid(6, 4, 100.0)
    np.testing.assert_array_equal(poisson_prior(g, -3, 10, 1.0), poisson_prior(g, 0, 3, 1.0))
    with pytest.raises(ValueError, match="off the grid"):
        poisson_prior(g, -3, 10, 1.0, clip=False)


@pytest.mark.parametrize("lam", [0.0, -1.0, float("inf"), float("nan")])
def test_poisson_prior_bad_lambda(lam):
    with pytest.raises(ValueError, match="lam"):
        poisson_prior(Grid(3, 3, 1.0), 1, 1, lam)


def test_poisson_prior_huge_lambda_stays_finite():
    p = poisson_prior(Grid(3, 2, 1.0), 0, 0, 900.0)  # pmf(k <= 3; 900) underflows to 0
    assert np.isfinite(p).all() and p.sum() == pytest.approx(1.0)
    assert p[1, 2] == p.max()  # the farthest cell


# --- Bayes update ------------------------------------------------------------------------
def test_bayes_update_closed_form():
    rng = np.random.default_rng(1)
    p = rng.random((4, 5))
    p /= p.sum()
    i, q = 7, 0.6
    post = bayes_update(p, [i], q)
    flat = p.reshape(-1)
    expected = flat / (1 - flat[i] * q)
    expected[i] = flat[i] * (1 - q) / (1 - flat[i] * q)
    np.testing.assert_allclose(post.reshape(-1), expected, rtol=1e-12)
    assert post.shape == p.shape
    assert p.reshape(-1)[i] == flat[i]  # input untouched


def test_two_looks_give_one_minus_q_squared():
    p = np.full((3, 3), 1 / 9)
    q = 0.5
    twice = bayes_update(p, [4, 4], q)
    seq = bayes_update(bayes_update(p, [4], q), [4], q)
    np.testing.assert_allclose(twice, seq, rtol=1e-12)
    # the searched cell's odds against an unsearched one fall by (1 - q)^2
    assert twice.reshape(-1)[4] / twice.reshape(-1)[0] == pytest.approx((1 - q) ** 2)
    # per-look q
    mixed = bayes_update(p, np.array([4, 4]), np.array([0.5, 0.2]))
    assert mixed.reshape(-1)[4] / mixed.reshape(-1)[0] == pytest.approx(0.5 * 0.8)


def test_q_one_zeros_the_cell_and_q_zero_does_nothing():
    p = np.full((2, 3), 1 / 6)
    post = bayes_update(p, [2], 1.0)
    assert post.reshape(-1)[2] == 0.0
    np.testing.assert_allclose(post.reshape(-1)[[0, 1, 3, 4, 5]], 0.2)
    np.testing.assert_allclose(bayes_update(p, [2], 0.0), p)


def test_padding_and_batch():
    rng = np.random.default_rng(2)
    p = rng.random((3, 4, 4))
    cells = np.array([[0, 5, -1], [3, 3, 3], [-1, -1, -1]])
    q = np.array([[0.5], [0.9], [1.0]])
    post = bayes_update(p, cells, q)
    assert post.shape == (3, 4, 4)
    np.testing.assert_allclose(post[0], bayes_update(p[0], [0, 5], 0.5))
    np.testing.assert_allclose(post[1], bayes_update(p[1], [3, 3, 3], 0.9))
    np.testing.assert_allclose(post[2], p[2] / p[2].sum())  # no looks: only normalised


def test_detection_probability_and_out():
    p = np.full((2, 2), 0.25)
    post, pd = bayes_update(p, [0, 1], 0.5, return_detection=True)
    assert pd == pytest.approx(0.25)
    assert detection_probability(p, [0, 0], 1.0) == pytest.approx(0.25)
    buf = p.copy()
    res = bayes_update(buf, [0], 1.0, out=buf)
    assert res is buf and buf[0, 0] == 0.0 and buf.sum() == pytest.approx(1.0)


def test_empty_posterior_policies():
    p = np.zeros((2, 3))
    p[0, 1] = 1.0
    post, pd = bayes_update(p, [1], 1.0, return_detection=True)
    np.testing.assert_allclose(post, 1 / 6)  # default: uniform, never NaN
    assert pd == 1.0
    np.testing.assert_array_equal(bayes_update(p, [1], 1.0, empty="zeros"), 0.0)
    with pytest.raises(ValueError, match="no probability mass"):
        bayes_update(p, [1], 1.0, empty="raise")
    with pytest.raises(ValueError, match="empty"):
        bayes_update(p, [1], 1.0, empty="nan")
    # an all-zero batch row does not disturb the others
    pb = np.stack([p, np.full((2, 3), 1 / 6)])
    out = bayes_update(pb, np.array([[1], [1]]), 1.0)
    np.testing.assert_allclose(out[0], 1 / 6)
    assert out[1, 0, 1] == 0.0


@pytest.mark.parametrize(
    "cells, q, match",
    [([0], 1.5, "q="), ([0], -0.1, "q="), ([0], float("nan"), "q="), ([6], 0.5, "cells")],
)
def test_bayes_update_validation(cells, q, match):
    with pytest.raises(ValueError, match=match):
        bayes_update(np.full((2, 3), 1 / 6), cells, q)


looks = st.lists(st.tuples(st.integers(-1, 35), st.floats(0.0, 1.0)), min_size=0, max_size=30)


@FAST
@given(
    st.integers(1, 6),
    st.integers(1, 6),
    st.lists(st.floats(0.0, 1.0), min_size=36, max_size=36),
    looks,
)
def test_bayes_update_property(nx, ny, raw, seq):
    g = Grid(nx, ny, 1.0)
    p = bayes_update(np.array(raw[: g.n_cells]).reshape(g.shape), [-1], 0.0)  # normalise
    survival = np.ones(g.n_cells)
    for c, q in seq:
        c = c % (g.n_cells + 1) - 1  # -1 = padding
        p = bayes_update(p, [c], q)
        assert np.isfinite(p).all() and (p >= 0).all()
        assert p.sum() == pytest.approx(1.0)
        if c >= 0:
            survival[c] *= 1 - q
    # the sequence of single looks equals one update with all looks at once
    flat0 = np.array(raw[: g.n_cells]) * survival
    if flat0.sum() > 0:
        np.testing.assert_allclose(p.reshape(-1), flat0 / flat0.sum(), rtol=1e-8, atol=1e-12)


# --- PoissonBelief --------------------------------------------------------------------------
def test_poisson_belief_equals_prior_times_survival():
    g = Grid(8, 6, 300.0)
    pb = PoissonBelief(g, 1200.0, 0.2)
    t = 5000.0
    centre = (2, 3)
    np.testing.assert_allclose(pb.at(t, centre), poisson_prior(g, 2, 3, pb.lam(t)))
    pb.record_search([g.label_of(2, 3), 10, 10], 0.7)
    prior = poisson_prior(g, 2, 3, 0.2 + math.log(t / 1200.0))
    s = np.ones(g.n_cells)
    s[int(g.label_of(2, 3))] *= 0.3
    s[10] *= 0.3**2
    expected = prior.reshape(-1) * s
    np.testing.assert_allclose(pb.at(t, centre).reshape(-1), expected / expected.sum())
    np.testing.assert_allclose(pb.survival.reshape(-1), s)
    # with a fixed prior, the product form equals sequential Bayes updates
    seq = bayes_update(bayes_update(prior, [int(g.label_of(2, 3)), 10], 0.7), [10], 0.7)
    np.testing.assert_allclose(pb.at(t, centre), seq, rtol=1e-12)
    pb.reset()
    np.testing.assert_allclose(pb.at(t, centre), prior)


def test_poisson_belief_batched_and_partial_reset():
    s = Scenario(grid_shape=(10, 8), cell_size_m=300.0, initial_position_m=(100.0, 100.0, -10))
    pb = PoissonBelief.from_scenario(s, batch_size=3)
    g = pb.grid
    cx, cy = np.array([0, 5, 9]), np.array([0, 4, 7])
    t = np.array([1200.0, 3000.0, 4800.0])
    pb.record_search(np.array([[0, 1], [45, -1], [79, 79]]), np.array([[1.0], [0.5], [0.2]]))
    b = pb.at(t, (cx, cy))
    assert b.shape == (3, 8, 10)
    for i in range(3):
        single = PoissonBelief(g, s.t0_s, s.poisson_mp)
        cells = [[0, 1], [45], [79, 79]][i]
        single.record_search(cells, [1.0, 0.5, 0.2][i])
        np.testing.assert_allclose(b[i], single.at(t[i], (cx[i], cy[i])), rtol=1e-12)
    pb.reset(np.array([True, False, False]))
    np.testing.assert_allclose(pb.survival[0], 1.0)
    assert pb.survival[2].reshape(-1)[79] == pytest.approx(0.64)
    # a scalar time and centre broadcast over the batch
    assert pb.at(3000.0, (1, 1)).shape == (3, 8, 10)
    with pytest.raises(ValueError, match="one per"):
        pb.at(np.array([3000.0, 3000.0]), (1, 1))


def test_poisson_belief_time_validation_and_empty():
    g = Grid(2, 1, 1.0)
    pb = PoissonBelief(g, 1200.0, 0.2)
    with pytest.raises(ValueError, match="allowed range"):
        pb.at(500.0, (0, 0))
    pb.record_search([0, 1], 1.0)
    np.testing.assert_allclose(pb.at(2000.0, (0, 0)), 0.5)  # everything searched: uniform
    with pytest.raises(ValueError, match="batch_size"):
        PoissonBelief(g, 1200.0, 0.2, batch_size=0)


@FAST
@given(
    st.integers(1, 7),
    st.integers(1, 7),
    st.floats(1200.0, 1e5),
    st.lists(st.tuples(st.integers(-1, 48), st.floats(0.0, 1.0)), max_size=25),
    st.integers(-2, 9),
    st.integers(-2, 9),
)
def test_poisson_belief_property(nx, ny, t, seq, cx, cy):
    g = Grid(nx, ny, 50.0)
    pb = PoissonBelief(g, 1200.0, 0.2)
    for c, q in seq:
        pb.record_search([c % (g.n_cells + 1) - 1], q)
        b = pb.at(t, (cx, cy))
        assert b.shape == g.shape
        assert np.isfinite(b).all() and (b >= 0).all()
        assert b.sum() == pytest.approx(1.0)


# --- systematic resampling ------------------------------------------------------------------
@FAST
@given(
    st.lists(st.floats(0.0, 1.0), min_size=1, max_size=60).filter(lambda w: sum(w) > 0),
    st.integers(0, 2**32 - 1),
)
def test_systematic_resample_counts_within_one(w, seed):
    w = np.array(w)
    idx = systematic_resample(w, np.random.default_rng(seed))
    n = w.size
    assert idx.shape == (n,) and idx.dtype == np.int64
    counts = np.bincount(idx, minlength=n)
    expected = n * w / w.sum()
    assert (np.abs(counts - expected) < 1 + 1e-9).all()
    assert (counts[w == 0] == 0).all()
    assert (np.diff(idx) >= 0).all()


def test_systematic_resample_reproducible_and_batched():
    rng = np.random.default_rng(0)
    w = rng.random((4, 50))
    a = systematic_resample(w, np.random.default_rng(42))
    b = systematic_resample(w, np.random.default_rng(42))
    np.testing.assert_array_equal(a, b)
    assert a.shape == (4, 50)
    c = systematic_resample(w, np.random.default_rng(43))
    assert not np.array_equal(a, c)
    for row in range(4):
        counts = np.bincount(a[row], minlength=50)
        assert (np.abs(counts - 50 * w[row] / w[row].sum()) < 1 + 1e-9).all()
    # one uniform per row: row r uses the r-th draw of the stream
    u = np.random.default_rng(42).random(4)
    for row in range(4):

        class Fixed:
            def random(self, size, _u=u[row]):
                return np.full(size, _u)

        np.testing.assert_array_equal(systematic_resample(w[row], Fixed()), a[row])


def test_systematic_resample_rejects_bad_weights():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="positive sum"):
        systematic_resample(np.zeros(3), rng)
    with pytest.raises(ValueError, match="non-negative"):
        systematic_resample(np.array([0.5, -0.1]), rng)


# --- particle filter ------------------------------------------------------------------------
def test_weighted_histogram_matches_loop():
    g = Grid(4, 3, 10.0)
    rng = np.random.default_rng(3)
    pos = rng.uniform(-5, 45, size=(200, 3))
    w = rng.random(200)
    h, out = weighted_histogram(g, pos, w)
    ref = np.zeros(g.shape)
    ref_out = 0.0
    for (x, y, _), wi in zip(pos, w, strict=True):
        if 0 <= x <= 40 and 0 <= y <= 30:
            ref[min(int(y // 10), 2), min(int(x // 10), 3)] += wi
        else:
            ref_out += wi
    np.testing.assert_allclose(h, ref)
    assert out == pytest.approx(ref_out)
    hb, outb = weighted_histogram(g, np.stack([pos, pos]), np.stack([w, 2 * w]))
    np.testing.assert_allclose(hb[1], 2 * ref)
    np.testing.assert_allclose(outb, [ref_out, 2 * ref_out])


def test_weighted_histogram_is_bincount_to_the_bit():
    """The compiled sums are ``np.bincount``'s over the eq-1 labels, bit for bit: points on
    the far edges (last column/row), off the grid, NaN, batched, strided views."""
    g = Grid(7, 5, 13.0)
    rng = np.random.default_rng(8)
    pos = rng.uniform(-10, 101, size=(3, 4000, 3))
    pos[0, :4, :2] = [[91.0, 65.0], [0.0, 0.0], [np.nan, 3.0], [91.0 + 1e-9, 1.0]]
    w = rng.random((3, 4000)) * 10.0 ** rng.integers(-8, 3, size=(3, 4000))

    def reference(p, wt):
        lab = g.label(p[..., 0], p[..., 1])
        m = g.n_cells + 1
        flat = np.where(lab < 0, g.n_cells, lab) + m * np.arange(p.shape[0])[:, None]
        h = np.bincount(flat.reshape(-1), weights=wt.reshape(-1), minlength=p.shape[0] * m)
        h = h.reshape(p.shape[0], m)
        return h[:, :-1].reshape(-1, g.ny, g.nx), h[:, -1]

    for p, wt in ((pos, w), (pos[:, ::3], w[:, ::3])):
        h, out = weighted_histogram(g, p, wt)
        ref_h, ref_out = reference(p, wt)
        assert np.array_equal(h, ref_h) and np.array_equal(out, ref_out)
    assert weighted_histogram(g, pos[0], w[0])[1] == reference(pos[:1], w[:1])[1][0]
    assert weighted_histogram(g, pos[0, :4])[1] == 2.0  # NaN and the point past the edge


def mc_tolerance(weights: np.ndarray, n_support: int) -> float:
    """TV tolerance of a weighted empirical histogram against its target distribution.

    For M iid samples from pi on C cells, E TV <= 0.5 sum_i sqrt(pi_i (1 - pi_i) / M)
    <= 0.5 sqrt(C / M) (Cauchy-Schwarz), and TV moves by at most 1/M when one sample
    changes, so P(TV > E TV + 3 / sqrt(M)) <= exp(-18) (McDiarmid). With q = 1 the
    surviving particles are exactly M iid draws from the posterior; with q < 1 the
    self-normalised weighted histogram is treated as M = Kish ESS = (sum w)^2 / sum w^2
    draws (the standard approximation).
    """
    ess = weights.sum() ** 2 / (weights**2).sum()
    return 0.5 * math.sqrt(n_support / ess) + 3.0 / math.sqrt(ess)


@pytest.mark.parametrize("q", [1.0, 0.6])
def test_particle_filter_matches_grid_bayes_for_stationary_target(q):
    g = Grid(8, 8, 100.0)
    rng = np.random.default_rng(7)
    prior = poisson_prior(g, 3, 4, 1.8)
    n = 20_000
    pf = ParticleBelief(g, sample_positions(g, prior, n, rng, z=-100.0), resample_threshold=0.0)
    exact = prior.copy()
    order = np.argsort(prior.reshape(-1))[::-1]
    searches = [order[0], order[1], order[0], order[2], order[5], order[3], order[1]]
    for c in searches:
        pf.update([int(c)], q)
        exact = bayes_update(exact, [int(c)], q)
    hist = pf.grid()
    assert pf.outside_mass == 0.0
    tol = mc_tolerance(pf.weights, int((exact > 0).sum()))
    assert tv(hist, exact) < tol
    # the comparison can fail: the prior is far from the posterior at this tolerance
    assert tv(prior, exact) > 3 * tol


def test_particle_filter_batched_matches_grid_bayes():
    g = Grid(6, 5, 100.0)
    rng = np.random.default_rng(11)
    priors = poisson_prior(g, np.array([0, 3, 5]), np.array([0, 2, 4]), np.array([1.0, 2.0, 0.5]))
    n = 10_000
    pos = np.concatenate([sample_positions(g, p, n, rng) for p in priors])
    pf = ParticleBelief(g, pos, batch_size=3, resample_threshold=0.0)
    cells = np.array([[0, 1, 6], [15, 15, -1], [29, 23, 28]])
    q = np.array([[1.0], [0.7], [0.9]])
    pf.update(cells, q)
    exact = bayes_update(priors, cells, q)
    hist = pf.grid()
    assert hist.shape == (3, 5, 6)
    for b in range(3):
        assert tv(hist[b], exact[b]) < mc_tolerance(pf.weights[b], g.n_cells)


def test_particle_outside_mass_and_normalisation():
    g = Grid(2, 2, 10.0)
    pos = np.array([[5.0, 5.0, 0], [15.0, 5.0, 0], [50.0, 5.0, 0], [-1.0, 5.0, 0]])
    pf = ParticleBelief(g, pos)
    assert pf.outside_mass == pytest.approx(0.5)
    np.testing.assert_allclose(pf.grid(), [[0.5, 0.5], [0, 0]])
    pf.update([0, 1], 1.0)  # off-grid particles are never searched
    assert pf.outside_mass == pytest.approx(1.0)
    np.testing.assert_allclose(pf.grid(), 0.25)  # no mass on the grid: uniform policy
    assert not pf.depleted
    # a different (finer) grid for rendering
    fine = Grid(4, 4, 5.0)
    pf2 = ParticleBelief(g, pos)
    assert pf2.grid(fine).shape == (4, 4) and pf2.grid(fine).sum() == pytest.approx(1.0)


def test_particle_depletion_is_explicit():
    g = Grid(2, 1, 10.0)
    pos = np.array([[5.0, 5.0], [6.0, 5.0]])
    pf = ParticleBelief(g, pos)
    pf.update([0], 1.0, rng=np.random.default_rng(0))
    assert pf.depleted
    assert pf.ess() == 0.0 and pf.outside_mass == 0.0
    np.testing.assert_array_equal(pf.weights, 0.0)
    np.testing.assert_allclose(pf.grid(), 0.5)
    assert pf.maybe_resample(np.random.default_rng(0)) is False
    pf.set_state(pos)
    assert not pf.depleted and pf.ess() == pytest.approx(2.0)


@dataclass
class FakeState:
    position: np.ndarray
    tag: np.ndarray

    def take(self, idx):
        return FakeState(self.position[idx], self.tag[idx])


class ShiftEast:
    """A motion model: every particle moves east at 1 m/s."""

    def __init__(self):
        self.calls = 0

    def advance(self, state, duration_s, rng):
        self.calls += 1
        pos = state.position.copy()
        pos[:, 0] += duration_s
        return FakeState(pos, state.tag)


def test_particle_predict_uses_motion_model_and_resample_uses_take():
    g = Grid(4, 1, 10.0)
    n = 8
    pos = np.column_stack([np.full(n, 5.0), np.full(n, 5.0), np.zeros(n)])
    state = FakeState(pos, np.arange(n))
    motion = ShiftEast()
    pf = ParticleBelief(g, state, motion=motion, resample_threshold=0.9)
    pf.predict(10.0, np.random.default_rng(0))
    assert motion.calls == 1
    np.testing.assert_allclose(pf.grid(), [[0, 1, 0, 0]])  # labels recomputed after moving
    w = np.r_[np.full(4, 0.01), np.full(4, 1.0)]
    pf.set_state(pf.state, w)
    assert pf.ess() < 0.9 * n
    assert pf.maybe_resample(np.random.default_rng(1)) is True
    assert isinstance(pf.state, FakeState)
    assert set(pf.state.tag.tolist()) <= {4, 5, 6, 7}  # only the heavy particles survive
    np.testing.assert_allclose(pf.weights, 1 / n)
    # a stationary target: motion=None leaves the particles in place
    still = ParticleBelief(g, pos.copy())
    still.predict(1e6, np.random.default_rng(0))
    np.testing.assert_array_equal(still.position, pos)


def test_particle_batched_resampling_only_low_ess_rows():
    g = Grid(3, 1, 10.0)
    n = 6
    rng = np.random.default_rng(5)
    pos = np.column_stack([rng.uniform(0, 30, 2 * n), np.full(2 * n, 5.0)])
    pf = ParticleBelief(g, pos, batch_size=2, resample_threshold=0.5)
    w = np.array([[1, 0, 0, 0, 0, 0], [1, 1, 1, 1, 1, 1]], dtype=float)
    pf.set_state(pos, w)
    done = pf.maybe_resample(rng)
    np.testing.assert_array_equal(done, [True, False])
    np.testing.assert_array_equal(pf.position[:n], np.repeat(pos[:1], n, axis=0))
    np.testing.assert_array_equal(pf.position[n:], pos[n:])


@FAST
@given(
    st.integers(1, 6),
    st.integers(1, 6),
    st.integers(1, 60),
    st.lists(st.tuples(st.integers(-1, 36), st.floats(0.0, 1.0)), max_size=20),
    st.floats(0.0, 1.0),
    st.integers(0, 2**31),
)
def test_particle_belief_property(nx, ny, n, seq, threshold, seed):
    g = Grid(nx, ny, 10.0)
    rng = np.random.default_rng(seed)
    w, h = g.extent_m
    pos = np.column_stack([rng.uniform(-5, w + 5, n), rng.uniform(-5, h + 5, n)])
    pf = ParticleBelief(g, pos, resample_threshold=threshold)
    for c, q in seq:
        pf.update([c % (g.n_cells + 1) - 1], q, rng)
        wts = pf.weights
        assert np.isfinite(wts).all() and (wts >= 0).all()
        assert wts.sum() == pytest.approx(1.0) or (pf.depleted and wts.sum() == 0.0)
        b = pf.grid()
        assert b.shape == g.shape
        assert np.isfinite(b).all() and (b >= 0).all() and b.sum() == pytest.approx(1.0)
        assert 0.0 <= pf.outside_mass <= 1.0 + 1e-12
        assert 0.0 <= pf.ess() <= n + 1e-9


def test_particle_belief_validation():
    g = Grid(2, 2, 1.0)
    with pytest.raises(ValueError, match="resample_threshold"):
        ParticleBelief(g, np.zeros((3, 2)), resample_threshold=1.5)
    with pytest.raises(ValueError, match="positions"):
        ParticleBelief(g, np.zeros((3, 2)), batch_size=2)
    with pytest.raises(ValueError, match="non-negative"):
        ParticleBelief(g, np.zeros((2, 2)), weights=np.array([1.0, np.nan]))


def test_lattice_uniforms_are_the_shifted_lattice_mod_1_to_the_bit():
    """``(i / n + s0, i phi + s1) mod 1`` as numpy's remainder computes it, one shift or
    a (..., 2) batch of them."""
    from subsearch_env.belief import _lattice, lattice_uniforms

    rng = np.random.default_rng(4)
    shifts = rng.random((3, 2, 2))
    a, b = _lattice(1000)
    speeds, headings = lattice_uniforms(1000, shifts)
    assert speeds.shape == headings.shape == (3, 2, 1000)
    for idx in np.ndindex(3, 2):
        one = lattice_uniforms(1000, shifts[idx])
        for got, ref, col in ((one[0], speeds[idx], a), (one[1], headings[idx], b)):
            want = (col + shifts[idx][0 if col is a else 1]) % 1.0
            assert np.array_equal(got.view(np.int64), want.view(np.int64))
            assert np.array_equal(ref.view(np.int64), want.view(np.int64))
