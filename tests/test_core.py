"""Tests of the batched search core against closed forms: the Bayes-updated Poisson belief
(eq 4-5 at each step time times the survival of past looks), the particle histogram with
searched cells removed, several looks per cell, detection frequency, time paths."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import STATIONARY, cost_ref, koopman_q, prior_ref

from subsearch_env import SubSearchEnv, SubSearchVectorEnv, load_scenario
from subsearch_env.core import SearchCore
from subsearch_env.sensors import load_catalog

BELIEF_TOL = dict(rtol=2e-6, atol=1e-8)  # observations are float32


def lkp(scn):
    x, y, _ = scn.initial_position_m
    g = scn.cell_size_m
    return int(x // g), int(y // g)


def neighbourhood(scn, radius=2):
    """Cells within a Chebyshev radius of the last known position, nearest first."""
    nx, ny = scn.grid_shape
    cx, cy = lkp(scn)
    cells = [
        (max(abs(dx), abs(dy)), (cx + dx) + nx * (cy + dy))
        for dy in range(-radius, radius + 1)
        for dx in range(-radius, radius + 1)
        if 0 <= cx + dx < nx and 0 <= cy + dy < ny
    ]
    return [c for _, c in sorted(cells)]


def closed_form_poisson(scn, searches, q):
    """Beliefs after reset and after each search: prior(t0 + k t_i) x prod (1 - q), renorm."""
    nx, ny = scn.grid_shape
    cx, cy = lkp(scn)
    surv = np.ones(nx * ny)
    out = []
    for k in range(len(searches) + 1):
        if k:
            for c in np.atleast_1d(searches[k - 1]):
                surv[c] *= 1.0 - q
        b = prior_ref(nx, ny, cx, cy, scn.t0_s + k * scn.step_s, scn.t0_s, scn.poisson_mp)
        b = b * surv
        out.append(b / b.sum())
    return out


def test_reference_prior_matches_the_package():
    """prior_ref (this file's eq 4) agrees with belief.poisson_prior."""
    from subsearch_env.belief import poisson_lambda, poisson_prior
    from subsearch_env.grid import Grid

    g = Grid(9, 7, 300.0)
    for t in (1200.0, 5000.0, 30000.0):
        lam = poisson_lambda(t, 1200.0, 0.2)
        np.testing.assert_allclose(
            poisson_prior(g, 2, 5, lam).ravel(), prior_ref(9, 7, 2, 5, t, 1200.0, 0.2),
            rtol=1e-12,
        )


# --------------------------------------------------------------------------- Poisson, closed form
def test_poisson_belief_is_the_closed_form_bayes_update_q1():
    env = SubSearchEnv(**STATIONARY, action_mode="cell", travel_cost=False)
    scn = env.scenario
    obs, info = env.reset(seed=0)
    target = info["target_cell"]
    nx, ny = scn.grid_shape
    assert target == lkp(scn)[0] + nx * lkp(scn)[1]  # the target really stands still
    near = [c for c in neighbourhood(scn) if c != target]
    # high-mass cells, one searched twice, then cells far out
    searches = near[:6] + [near[0]] + [0, nx * ny - 1]
    searches = searches[: scn.horizon_steps]
    want = closed_form_poisson(scn, searches, q=1.0)
    np.testing.assert_allclose(obs["belief"], want[0], **BELIEF_TOL)
    for k, c in enumerate(searches, start=1):
        obs, r, te, tr, info = env.step(c)
        assert not te and info["target_cell"] == target
        np.testing.assert_allclose(obs["belief"], want[k], **BELIEF_TOL, err_msg=f"step {k}")
        assert obs["belief"][searches[:k]].max() == 0.0  # q = 1: searched cells drop to 0


@pytest.mark.parametrize("n_sonars", [1, 2])
def test_poisson_belief_closed_form_with_q_below_one(n_sonars):
    """Koopman q < 1 (FIFISH V6, 300 m cells): repeated looks compound as (1 - q)^n; with
    two sonars on one cell, one step is two looks."""
    scn = load_scenario(**STATIONARY, detection_model="exponential")
    e = load_catalog()["fifish-v6"]
    q = koopman_q(e.sweep_width_m, e.speed_ms, scn.step_s, scn.cell_size_m)
    assert 0.1 < q < 0.5
    core = SearchCore(scn, n_envs=1, n_sonars=n_sonars, equipment=["fifish-v6"] * n_sonars,
                      action_mode="cell", travel_cost=False)
    core.seed(0, 123)
    core.reset([0])
    target = int(core.target_cell[0, 0])
    near = [c for c in neighbourhood(scn) if c != target]
    plan = [near[0], near[0], near[1], near[0], near[2]]
    looks = [[c] * n_sonars for c in plan]
    want = closed_form_poisson(scn, looks, q=q)
    np.testing.assert_allclose(core.belief[0], want[0], **BELIEF_TOL)
    for k, cells in enumerate(looks, start=1):
        rewards, term, trunc, detected = core.step(np.array([cells]))
        assert rewards.shape == (1, n_sonars) and not term[0]
        np.testing.assert_allclose(core.belief[0], want[k], **BELIEF_TOL, err_msg=f"step {k}")


def test_prob_success_is_the_cumulative_detection_probability():
    env = SubSearchEnv(**STATIONARY, action_mode="cell", travel_cost=False)
    scn = env.scenario
    _, info = env.reset(seed=0)
    near = [c for c in neighbourhood(scn) if c != info["target_cell"]][:4]
    miss = 1.0
    for k, c in enumerate(near, start=1):
        # the predicted belief at the step's time, before its look
        b = prior_ref(*scn.grid_shape, *lkp(scn), scn.t0_s + k * scn.step_s, scn.t0_s,
                      scn.poisson_mp)
        surv = np.ones_like(b)
        surv[near[: k - 1]] = 0.0
        b = b * surv / (b * surv).sum()
        miss *= 1.0 - b[c]
        _, _, _, _, info = env.step(c)
        assert info["prob_success"] == pytest.approx(1.0 - miss, rel=1e-6)
    assert 0.05 < info["prob_success"] < 1.0


# --------------------------------------------------------------------------- particles
#: The particle cloud at rest: every vehicle sinks to a shallow seabed within the first
#: minute, spread by its current perturbation (about 20 m) over many 3 m cells, then lies
#: still: from t0 on nothing moves, so the belief changes only through the searches.
RESTING = dict(
    scenario="paper-neutral",
    belief_mode="particle",
    n_particles=400,
    grid_shape=(16, 16),
    cell_size_m=3.0,
    initial_position_m=(24.0, 24.0, -1000.0),
    seabed_depth_m=1100.0,
    mass_excess=0.5,
    mean_current_ms=(0.0, 0.0),
    initial_velocity_ms=(0.0, 0.0, 0.0),
    action_mode="cell",
    travel_cost=False,
)


def test_particle_belief_is_the_histogram_with_searched_cells_removed():
    env = SubSearchEnv(**RESTING, resample_threshold=0.0)
    obs, info = env.reset(seed=1)
    h0 = obs["belief"].astype(np.float64)
    out0 = float(obs["outside"][0])
    assert (h0 > 0).sum() >= 20  # a real spread
    target = info["target_cell"]
    order = [int(c) for c in np.argsort(-h0) if c != target]
    searches = order[:5] + [order[0]] + order[5:8]
    for k, c in enumerate(searches, start=1):
        obs, r, te, tr, info = env.step(c)
        assert not te and info["target_cell"] == target  # the target lies still too
        want = h0.copy()
        want[searches[:k]] = 0.0
        want /= want.sum() + out0  # the belief is the probability of each cell
        np.testing.assert_allclose(obs["belief"], want, **BELIEF_TOL, err_msg=f"step {k}")


def test_particle_belief_with_resampling_stays_close_to_the_histogram():
    """Default threshold: once half the weight is gone the filter resamples, so the
    histogram matches only within the systematic-resampling error (each cell within two
    particles' weight), and searched cells stay empty (zero weights are never drawn)."""
    n_search = 40
    env = SubSearchEnv(**RESTING, horizon_steps=n_search + 1)
    obs, info = env.reset(seed=1)
    h0 = obs["belief"].astype(np.float64)
    target = info["target_cell"]
    order = [int(c) for c in np.argsort(-h0) if c != target]
    searches = order[:n_search]
    for k, c in enumerate(searches, start=1):
        obs, *_ = env.step(c)
        want = h0.copy()
        want[searches[:k]] = 0.0
        left = want.sum()
        want /= left
        assert obs["belief"][searches[:k]].max() == 0.0
        tol = 2.0 / (RESTING["n_particles"] * left)
        np.testing.assert_allclose(obs["belief"], want, rtol=0, atol=tol, err_msg=f"step {k}")
    assert h0[searches].sum() > 0.6  # well past the ESS threshold of one half


def test_particle_expected_reward_counts_the_mass_off_the_grid():
    """reward_mode='expected' pays the filter's probability of detection: the swept weight
    among all particles, also those that lie off the grid (the observed belief is the
    probability of each cell, and ``outside`` carries the weight off the grid)."""
    env = SubSearchEnv(**dict(RESTING, initial_position_m=(1.0, 24.0, -1000.0)),
                       resample_threshold=0.0, reward_mode="expected")
    scn = env.scenario
    obs, info = env.reset(seed=3)
    h0 = obs["belief"].astype(np.float64)
    xy = env.core.pf.position[:, :2]
    g = scn.cell_size_m
    nx, ny = scn.grid_shape
    on = (xy[:, 0] >= 0) & (xy[:, 0] <= nx * g) & (xy[:, 1] >= 0) & (xy[:, 1] <= ny * g)
    m = on.mean()  # uniform weights at reset
    assert 0.2 < m < 0.8
    assert h0.sum() == pytest.approx(m, rel=1e-6)
    assert obs["outside"][0] == pytest.approx(1.0 - m, rel=1e-6)
    order = [int(c) for c in np.argsort(-h0) if c != info["target_cell"]][:6]
    cost = scn.cost_weight * cost_ref("sk150")
    removed, miss = 0.0, 1.0
    for k, c in enumerate(order, start=1):
        _, r, te, _, info = env.step(c)
        p = h0[c] / (1.0 - removed)
        value = scn.detection_reward * (1 - k / scn.horizon_steps)
        assert r == pytest.approx(value * p - cost, rel=1e-6), k
        miss *= 1.0 - p
        assert info["prob_success"] == pytest.approx(1.0 - miss, rel=1e-6)
        removed += h0[c]


def test_particle_belief_of_a_stationary_target_is_one_cell():
    """The stationary scenario itself: no perturbation, so the whole cloud sits in the last
    known position's cell and searches elsewhere change nothing."""
    env = SubSearchEnv(**STATIONARY, belief_mode="particle", n_particles=50, action_mode="cell",
                       travel_cost=False)
    scn = env.scenario
    obs, info = env.reset(seed=0)
    nx = scn.grid_shape[0]
    c0 = lkp(scn)[0] + nx * lkp(scn)[1]
    want = np.zeros_like(obs["belief"])
    want[c0] = 1.0
    np.testing.assert_array_equal(obs["belief"], want)
    for c in neighbourhood(scn)[1:4]:
        obs, _, te, _, _ = env.step(c)
        assert not te
        np.testing.assert_array_equal(obs["belief"], want)
    _, r, te, _, info = env.step(c0)
    assert te and info["target_cell"] == c0


def test_detection_frequency_matches_q():
    """Searching the true cell once finds the target with probability q."""
    e = load_catalog()["fifish-v6"]
    n = 400
    venv = SubSearchVectorEnv(n, **STATIONARY, detection_model="exponential",
                              equipment=["fifish-v6"], action_mode="cell", travel_cost=False)
    scn = venv.scenario
    q = koopman_q(e.sweep_width_m, e.speed_ms, scn.step_s, scn.cell_size_m)
    _, info = venv.reset(seed=0)
    _, r, te, tr, info = venv.step(info["target_cell"])
    rate = te.mean()
    assert abs(rate - q) < 4 * np.sqrt(q * (1 - q) / n), (rate, q)
    value = scn.detection_reward * (1 - 1 / scn.horizon_steps)
    cost = scn.cost_weight * cost_ref("fifish-v6")
    np.testing.assert_allclose(r[te], value - cost)
    np.testing.assert_allclose(r[~te], -cost)


@pytest.mark.parametrize("reward_mode", ["sparse", "expected"])
@pytest.mark.parametrize("decay", [0.0, 0.5, 1.0])
def test_detection_decay_sets_what_a_late_find_pays(decay, reward_mode):
    """A find at step k pays detection_reward * (1 - detection_decay * k / H) (``expected``:
    times the step's detection probability, read from ``prob_success``): with decay 0 and
    no cost, a sparse return is the success (the same for a find at any step)."""
    env = SubSearchEnv(**STATIONARY, action_mode="cell", travel_cost=False, cost_weight=0.0,
                       detection_reward=2.0, detection_decay=decay, reward_mode=reward_mode)
    H = env.scenario.horizon_steps
    _, info = env.reset(seed=0)
    target, before = info["target_cell"], 0.0
    beside = (target + 1) % env.core.n_cells  # a cell that is not the target's
    for k in range(1, 6):
        _, r, terminated, _, info = env.step(target if k == 5 else beside)
        after = info["prob_success"]
        p = (after - before) / (1.0 - before) if reward_mode == "expected" else k == 5
        assert r == pytest.approx(2.0 * (1.0 - decay * k / H) * p, rel=1e-9, abs=1e-12), k
        before = after
    assert terminated


# --------------------------------------------------------------------------- time paths
@pytest.mark.parametrize("belief_mode", ["poisson", "particle"])
def test_travel_path_equals_fixed_time_path_when_nothing_moves(belief_mode):
    """Cell mode with travel cost but no transit (always the current cell) takes exactly
    t_i per step: the interpolating path must reproduce the precomputed one."""
    kw = dict(scenario="paper-drift", belief_mode=belief_mode, n_particles=200,
              action_mode="cell")
    fixed, travel = SubSearchEnv(**kw, travel_cost=False), SubSearchEnv(**kw, travel_cost=True)
    a, ia = fixed.reset(seed=5)
    b, ib = travel.reset(seed=5)
    nx, ny = fixed.scenario.grid_shape
    here = int(round(a["position"][0] * nx - 0.5)) + nx * int(round(a["position"][1] * ny - 0.5))
    for k in range(fixed.scenario.horizon_steps + 1):
        np.testing.assert_allclose(a["belief"], b["belief"], rtol=1e-6, atol=1e-9)
        assert ia.keys() == ib.keys()
        for key in ia:
            assert ia[key] == pytest.approx(ib[key], rel=1e-9), key
        if k == fixed.scenario.horizon_steps or ia["detected"]:
            break
        a, ra, ta, ua, ia = fixed.step(here)
        b, rb, tb, ub, ib = travel.step(here)
        assert (ra, ta, ua) == pytest.approx((rb, tb, ub))


def test_move_stay_equals_cell_mode_on_the_same_cell():
    kw = dict(scenario="benchmark", horizon_steps=8)
    move, cell = SubSearchEnv(**kw), SubSearchEnv(**kw, action_mode="cell", travel_cost=False)
    a, _ = move.reset(seed=2)
    b, _ = cell.reset(seed=2)
    nx, ny = move.scenario.grid_shape
    for _ in range(8):
        here = int(a["position"][0] * nx) + nx * int(a["position"][1] * ny)
        a, ra, ta, ua, ia = move.step(0)
        b, rb, tb, ub, ib = cell.step(here)
        np.testing.assert_array_equal(a["belief"], b["belief"])
        assert (ra, ta, ua) == (rb, tb, ub)
        assert ia["target_cell"] == ib["target_cell"]
        if ta or ua:
            break


# --------------------------------------------------------------------------- validation
@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(n_envs=0), "n_envs"),
        (dict(n_sonars=0), "n_sonars"),
        (dict(n_targets=2000), "n_targets"),
        (dict(n_sonars=2, equipment=["sk150"]), "equipment"),
        (dict(equipment=["divers"]), "equipment"),
        (dict(action_mode="teleport"), "action_mode"),
        (dict(reward_mode="dense"), "reward_mode"),
        (dict(travel_cost=1), "travel_cost"),
    ],
)
def test_core_validation(kwargs, name):
    with pytest.raises(ValueError, match=name):
        SearchCore(load_scenario("paper-neutral"), **kwargs)


def test_core_shapes_and_costs():
    core = SearchCore(load_scenario(**STATIONARY), n_envs=3, n_sonars=2,
                      equipment=["sk150", "remus"], action_mode="cell", travel_cost=False)
    core.seed(0, 1)
    core.seed(1, 2)
    core.seed(2, 3)
    core.reset(np.arange(3))
    assert core.belief.shape == (3, core.n_cells)
    np.testing.assert_allclose(core.belief.sum(axis=1), 1.0, rtol=1e-5)
    rewards, term, trunc, detected = core.step(np.zeros((3, 2), dtype=np.int64))
    assert rewards.shape == (3, 2) and term.shape == trunc.shape == (3,)
    assert detected.shape == (3, 1)
    w = core.scenario.cost_weight
    np.testing.assert_allclose(rewards, -w * np.array([[cost_ref("sk150"), cost_ref("remus")]] * 3))
