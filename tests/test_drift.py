"""Tests of subsearch_env.drift: the Monte Carlo kinetics of the unpowered submersible."""

from __future__ import annotations

import dataclasses
import hashlib
import math
import subprocess
import sys

import numpy as np
import pytest

from subsearch_env.drift import (
    GRAVITY_MS2,
    DriftModel,
    DriftState,
    default_output_times,
    simulate,
    vehicle_rows,
)
from subsearch_env.ocean import BathymetrySeabed, UniformCurrent
from subsearch_env.scenario import load_scenario

CALM = dict(perturbation_speed_ms=(0.0, 0.0))  # no current perturbation


def _drag_k(model: DriftModel, state: DriftState, z: float) -> float:
    """k = 1/2 rho C_d A / (m + C_a rho V) [1/m] of particle 0 at height z."""
    rho = float(model.density(z))
    m_eff = state.mass[0] + state.added_mass_coefficient[0] * rho * state.volume[0]
    return state.drag_area[0] * rho / m_eff


# ---------------------------------------------------------------------------------------
# physics
# ---------------------------------------------------------------------------------------
def test_pure_diffusion_spreads_as_sqrt_2kt():
    k, t = 0.5, 7200.0
    s = load_scenario(NEUTRAL, diffusivity_m2s=k, drift_dt_s=300.0, **CALM)
    tr = simulate(s, n_particles=10_000, duration_s=t, seed=3, output_times_s=[0.0, t])
    d = tr.positions[-1] - tr.positions[0]
    expected = math.sqrt(2.0 * k * t)  # 84.85 m
    for axis in (0, 1):  # tolerance 3%; the sampling error of a std over 1e4 draws is 0.7%
        assert np.std(d[:, axis]) == pytest.approx(expected, rel=0.03)
    assert np.abs(d[:, 2]).max() < 1e-6  # a neutral vehicle stays at its depth


@pytest.mark.parametrize(
    "dt, tol_m", [(1.0, 0.15), (60.0, 0.5 * 0.2 * 60.0)], ids=["dt=1s", "dt=60s"]
)
def test_uniform_current_lag_matches_quadratic_drag(dt, tol_m):
    """Vehicle at rest in a current u: relative velocity u / (1 + k u t), so the vehicle
    lags the water by ln(1 + k u t) / k. Backward Euler is first order: the error in the
    displacement is bounded by u dt / 2 (0.1 m at dt = 1 s, 6 m at 60 s; the lag is ~19 m)."""
    u, t = 0.2, 7200.0
    s = load_scenario(NEUTRAL, mean_current_ms=(u, 0.0), drift_dt_s=dt, **CALM)
    model = DriftModel(s)
    st = model.initial_state(4, np.random.default_rng(0))
    k = _drag_k(model, st, -1000.0)
    model.advance(st, t, np.random.default_rng(1))
    x = st.position[:, 0] - 4000.0
    lag = math.log1p(k * u * t) / k
    np.testing.assert_allclose(x, u * t - lag, rtol=0, atol=tol_m)
    np.testing.assert_allclose(st.position[:, 1:], [[3000.0, -1000.0]] * 4, atol=1e-9)
    rel_u = st.velocity[:, 0] - u
    np.testing.assert_allclose(rel_u, -u / (1.0 + k * u * t), rtol=0.05 if dt > 1 else 0.005)


def test_perturbation_is_constant_per_particle_and_advects():
    s = load_scenario(NEUTRAL)
    tr = simulate(s, n_particles=2000, seed=5, output_times_s=[0.0, 3600.0, 7200.0, 10800.0])
    d1 = tr.positions[2, :, :2] - tr.positions[1, :, :2]
    d2 = tr.positions[3, :, :2] - tr.positions[2, :, :2]
    # same water velocity in the 2nd and 3rd hour; the drag lag still grows by
    # ln((1 + 3 k u h) / (1 + 2 k u h)) / k < 1.3 m in the 3rd hour (h = 3600 s)
    np.testing.assert_allclose(d2, d1, rtol=0, atol=1.5)
    speed = np.hypot(*d2.T) / 3600.0
    assert speed.min() == pytest.approx(0.05, abs=2e-3)
    assert speed.max() == pytest.approx(0.30, abs=2e-3)
    heading = np.arctan2(d2[:, 1], d2[:, 0])
    hist = np.histogram(heading, bins=8, range=(-np.pi, np.pi))[0]
    assert hist.min() > 0.8 * 2000 / 8  # uniform heading


def test_ou_perturbation_keeps_variance_and_decorrelates():
    tau = 1800.0
    s = load_scenario(NEUTRAL, perturbation_correlation_s=tau, drift_dt_s=300.0)
    model = DriftModel(s)
    rng = np.random.default_rng(11)
    st = model.initial_state(20_000, rng)
    p0 = st.perturbation.copy()
    model.advance(st, tau, rng)
    sigma = model.perturbation_std_ms  # sqrt((a^2 + ab + b^2) / 6) = 0.1354 m/s
    assert sigma == pytest.approx(math.sqrt((0.05**2 + 0.05 * 0.3 + 0.3**2) / 6.0))
    np.testing.assert_allclose(st.perturbation.std(axis=0), sigma, rtol=0.03)
    corr = np.mean(p0 * st.perturbation) / sigma**2
    assert corr == pytest.approx(math.exp(-1.0), abs=0.03)


def test_sinking_case_rests_on_flat_seabed():
    s = load_scenario(SINKING)
    tr = simulate(
        s, n_particles=500, duration_s=7200.0, seed=2, output_times_s=[0.0, 600.0, 7200.0]
    )
    assert not tr.resting[0].any() and not tr.resting[1].any()
    assert tr.resting[-1].all()
    np.testing.assert_array_equal(tr.positions[-1, :, 2], -3000.0)
    np.testing.assert_array_equal(tr.velocities[-1], 0.0)
    # at 600 s it falls at the terminal speed sqrt(g (m - rho V) / (1/2 rho C_d A)) of its
    # depth (within 1%: the horizontal slip has decayed, the linearised buoyancy is ~0.3%)
    model = DriftModel(tr.scenario)
    st = model.initial_state(1, np.random.default_rng(0))
    z = tr.positions[1, :, 2]
    rho = model.density(z)
    w_t = np.sqrt(GRAVITY_MS2 * (st.mass[0] - rho * st.volume[0]) / (st.drag_area[0] * rho))
    np.testing.assert_allclose(-tr.velocities[1, :, 2], w_t, rtol=0.01)


def test_sinking_case_rests_on_bathymetry_at_local_depth():
    s = load_scenario(SINKING)
    gx = np.linspace(0.0, 9600.0, 9)
    gy = np.linspace(0.0, 9600.0, 7)
    depth = np.random.default_rng(4).uniform(2000.0, 3500.0, (gy.size, gx.size))
    depth[3, 3:6] = 3000.0  # the start column must reach below the start depth
    bathy = BathymetrySeabed(depth, gx, gy)
    model = DriftModel(s, seabed=bathy)
    rng = np.random.default_rng(8)
    st = model.initial_state(400, rng)
    model.advance(st, 3 * 3600.0, rng)
    assert st.resting.all()
    local = bathy.depth_at(st.position[:, 0], st.position[:, 1])
    np.testing.assert_allclose(st.position[:, 2], -local, rtol=0, atol=1e-9)
    assert np.ptp(local) > 100.0  # they did land on uneven ground
    np.testing.assert_array_equal(st.velocity, 0.0)
    before = st.position.copy()
    model.advance(st, 3600.0, rng)  # resting particles do not move
    np.testing.assert_array_equal(st.position, before)


@pytest.mark.parametrize("dt", [60.0, 1800.0])
def test_neutral_case_settles_at_neutral_depth(dt):
    s = load_scenario(NEUTRAL, mass_excess=0.003, drift_dt_s=dt)
    model = DriftModel(s)
    rng = np.random.default_rng(9)
    st = model.initial_state(300, rng)
    z_n = model.density.neutral_depth(st.mass[0] / st.volume[0])  # about -1707 m
    assert z_n is not None and -1800.0 < z_n < -1600.0
    model.advance(st, 8 * 3600.0, rng)
    np.testing.assert_allclose(st.position[:, 2], z_n, rtol=0, atol=0.01)  # 1 cm
    assert not st.resting.any()
    # drifting with the water: velocity = mean current + its own perturbation
    np.testing.assert_allclose(st.velocity[:, :2], st.perturbation, atol=1e-6)


def test_light_vehicle_stops_at_the_surface():
    s = load_scenario(NEUTRAL, mass_excess=-0.01, initial_position_m=(4000, 3000, -100))
    model = DriftModel(s)
    rng = np.random.default_rng(0)
    st = model.initial_state(50, rng)
    model.advance(st, 3600.0, rng)
    np.testing.assert_array_equal(st.position[:, 2], 0.0)
    assert np.all(st.velocity[:, 2] <= 0.0)


def test_extra_uniform_current_field_adds_to_mean_current():
    s = load_scenario(NEUTRAL, mean_current_ms=(0.1, 0.0), **CALM)
    a = DriftModel(s.replace(mean_current_ms=(0.1, 0.05)))
    b = DriftModel(s, current=UniformCurrent(0.0, 0.05))
    sa = a.initial_state(3, np.random.default_rng(0))
    sb = b.initial_state(3, np.random.default_rng(0))
    a.advance(sa, 3600.0, np.random.default_rng(0))
    b.advance(sb, 3600.0, np.random.default_rng(0))
    np.testing.assert_allclose(sb.position, sa.position, rtol=0, atol=1e-9)


class _SwitchedCurrent:
    """Not uniform: u = 0.1 m/s east after t = 1800 s, at y < 3500 m only."""

    is_uniform = False

    def velocity(self, positions, t):
        out = np.zeros((len(positions), 2))
        on = (np.asarray(t) > 1800.0) & (positions[:, 1] < 3500.0)
        out[on, 0] = 0.1
        return out


def test_non_uniform_current_is_evaluated_per_step_at_particle_and_time():
    s = load_scenario(NEUTRAL, drift_dt_s=10.0, **CALM)
    model = DriftModel(s, current=_SwitchedCurrent())
    st = DriftState.concatenate(
        [
            model.initial_state(2, np.random.default_rng(0), s.replace(initial_position_m=p))
            for p in ((4000.0, 3000.0, -1000.0), (4000.0, 4000.0, -1000.0))
        ]
    )
    k = _drag_k(model, st, -1000.0)
    model.advance(st, 3600.0, np.random.default_rng(0))
    u, t_on = 0.1, 1800.0
    expected = u * t_on - math.log1p(k * u * t_on) / k  # on for the last 1800 s
    np.testing.assert_allclose(st.position[:2, 0] - 4000.0, expected, atol=0.5 * u * 10.0)
    np.testing.assert_array_equal(st.position[2:, 0], 4000.0)  # y = 4000: no current


# ---------------------------------------------------------------------------------------
# time stepping and outputs
# ---------------------------------------------------------------------------------------
def test_substeps_cover_the_duration_exactly():
    model = DriftModel(load_scenario(NEUTRAL))
    assert model.substeps(1000.0, 300.0) == [300.0, 300.0, 300.0, 100.0]
    assert model.substeps(600.0, 300.0) == [300.0, 300.0]
    assert model.substeps(0.0) == []
    st = model.initial_state(5, np.random.default_rng(0))
    model.advance(st, 1000.0, np.random.default_rng(0), dt_s=300.0)
    np.testing.assert_array_equal(st.time_s, 1000.0)


def test_default_output_times_and_shapes():
    s = load_scenario(NEUTRAL)
    times = default_output_times(s, s.horizon_s)
    np.testing.assert_array_equal(times, [0.0] + [1200.0 + 1800.0 * k for k in range(11)])
    np.testing.assert_array_equal(default_output_times(s, 2000.0), [0.0, 1200.0, 2000.0])
    tr = simulate(s, n_particles=7, seed=0)
    np.testing.assert_array_equal(tr.times_s, times)
    assert tr.positions.shape == (12, 7, 3) and tr.velocities.shape == (12, 7, 3)
    assert tr.resting.shape == (12, 7) and tr.resting.dtype == bool
    np.testing.assert_array_equal(tr.positions[0], np.tile([4000.0, 3000.0, -1000.0], (7, 1)))


# ---------------------------------------------------------------------------------------
# reproducibility
# ---------------------------------------------------------------------------------------
_RUN = (
    "import hashlib; from subsearch_env.drift import simulate; "
    "from subsearch_env.scenario import load_scenario; "
    "s = load_scenario('benchmark', diffusivity_m2s=0.2, perturbation_correlation_s=3600.0); "
    "tr = simulate(s, n_particles=300, duration_s=7200.0, seed={seed}); "
    "print(hashlib.sha256(tr.positions.tobytes() + tr.velocities.tobytes()).hexdigest())"
)

# The paper's positions in its own frame (the presets shift them onto a larger grid).
NEUTRAL = load_scenario("paper-neutral", initial_position_m=(4000.0, 3000.0, -1000.0))
SINKING = load_scenario("paper-sinking", initial_position_m=(4000.0, 5000.0, -1000.0))


def _digest(seed: int, progress: bool = False) -> str:
    s = load_scenario("benchmark", diffusivity_m2s=0.2, perturbation_correlation_s=3600.0)
    tr = simulate(s, n_particles=300, duration_s=7200.0, seed=seed, progress=progress)
    return hashlib.sha256(tr.positions.tobytes() + tr.velocities.tobytes()).hexdigest()


def test_same_seed_is_bit_identical_in_process_and_across_processes():
    a = _digest(7)
    assert _digest(7) == a
    out = subprocess.run(
        [sys.executable, "-c", _RUN.format(seed=7)], capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == a
    assert _digest(8) != a


def test_progress_bar_does_not_change_results(capsys):
    assert _digest(3, progress=True) == _digest(3, progress=False)


def _mixed_state(n: int = 700, **overrides):
    """A benchmark-episode cloud, part of it (scattered) resting on the seabed."""
    ep = load_scenario("benchmark").sample_episode(np.random.default_rng(0))
    model = DriftModel(ep.replace(**overrides) if overrides else ep)
    st = model.initial_state(n, np.random.default_rng(1))
    model.advance(st, 1200.0, np.random.default_rng(2))
    rest = np.random.default_rng(3).random(n) < 0.3
    rest[130:400] = False  # whole blocks of moving particles, and of resting ones
    rest[450:600] = True
    st.resting[rest] = True
    st.position[rest, 2] = -ep.seabed_depth_m
    st.velocity[rest] = 0.0
    return model, st


def test_a_particle_does_not_depend_on_its_neighbours_or_the_split():
    """Each particle's update is its own: the same bits whatever particles surround it
    (the kernel's blocks, resting neighbours, the remainder of a vector loop)."""
    model, st = _mixed_state()
    moving = ~st.resting
    ref = st.copy()
    model.advance(ref, 1800.0, np.random.default_rng(0), dt_s=1800.0)
    for sub in (slice(1, None), slice(5, 613), slice(131, 390)):
        part = st.take(sub)
        model.advance(part, 1800.0, np.random.default_rng(0), dt_s=1800.0)
        for name in ("position", "velocity", "resting", "time_s"):
            np.testing.assert_array_equal(getattr(part, name), getattr(ref, name)[sub])
    # the moving particles again, with all resting ones removed (dense blocks only)
    part = st.take(np.flatnonzero(moving))
    model.advance(part, 1800.0, np.random.default_rng(0), dt_s=1800.0)
    np.testing.assert_array_equal(part.position, ref.position[moving])
    np.testing.assert_array_equal(part.velocity, ref.velocity[moving])


@pytest.mark.parametrize("threads", [1, 2])
def test_thread_count_does_not_change_results(threads):
    import numba

    model, st = _mixed_state(perturbation_correlation_s=3600.0, diffusivity_m2s=0.1)
    ref = st.copy()
    model.advance(ref, 3600.0, np.random.default_rng(4), dt_s=600.0)
    before = numba.get_num_threads()
    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    try:
        model.advance(st, 3600.0, np.random.default_rng(4), dt_s=600.0)
    finally:
        numba.set_num_threads(before)
    for name in ("position", "velocity", "perturbation", "resting", "time_s"):
        np.testing.assert_array_equal(getattr(st, name), getattr(ref, name), err_msg=name)


def test_resting_particles_stay_put_while_others_move():
    model, st = _mixed_state(diffusivity_m2s=0.1)
    rest = st.resting.copy()
    before = st.copy()
    model.advance(st, 1200.0, np.random.default_rng(5), dt_s=300.0)
    for name in ("position", "velocity", "perturbation"):
        np.testing.assert_array_equal(getattr(st, name)[rest], getattr(before, name)[rest])
    np.testing.assert_array_equal(st.time_s, before.time_s + 1200.0)
    assert st.resting[rest].all()
    moved = ~rest & ~st.resting
    assert moved.sum() > 100 and (st.position[moved, 0] != before.position[moved, 0]).all()


# ---------------------------------------------------------------------------------------
# stacking states of different episodes
# ---------------------------------------------------------------------------------------
def _episodes():
    base = load_scenario("benchmark")
    model = DriftModel(base)
    rng = np.random.default_rng(21)
    eps = [base.sample_episode(rng) for _ in range(3)]
    eps.append(eps[0].replace(mass_excess=0.02))  # a sinker, to mix resting and drifting
    states = [model.initial_state(40 + 10 * i, rng, ep) for i, ep in enumerate(eps)]
    return model, states


def test_concatenate_advance_equals_separate_advance():
    model, parts = _episodes()
    stacked = DriftState.concatenate([p.copy() for p in parts])
    assert len(stacked) == sum(len(p) for p in parts)
    model.advance(stacked, 5400.0, np.random.default_rng(0))
    for p in parts:
        model.advance(p, 5400.0, np.random.default_rng(0))  # K = 0, no OU: no draws
    ref = DriftState.concatenate(parts)
    assert ref.resting.any() and not ref.resting.all()
    for name in ("position", "velocity", "perturbation", "resting", "time_s"):
        np.testing.assert_array_equal(getattr(stacked, name), getattr(ref, name), err_msg=name)


def test_take_put_advance_a_subset():
    model, parts = _episodes()
    stacked = DriftState.concatenate(parts)
    n0 = len(parts[0])
    idx = np.arange(n0, n0 + len(parts[1]))  # the second episode
    sub = stacked.take(idx)
    before_rest = stacked.take(np.setdiff1d(np.arange(len(stacked)), idx))
    model.advance(sub, 3600.0, np.random.default_rng(0))
    stacked.put(idx, sub)
    model.advance(parts[1], 3600.0, np.random.default_rng(0))
    np.testing.assert_array_equal(stacked.position[idx], parts[1].position)
    np.testing.assert_array_equal(stacked.time_s[idx], 3600.0)
    others = stacked.take(np.setdiff1d(np.arange(len(stacked)), idx))
    np.testing.assert_array_equal(others.position, before_rest.position)
    np.testing.assert_array_equal(others.time_s, 0.0)
    assert len(stacked.take(3)) == 1
    # take copies; copy is deep
    c = stacked.copy()
    c.position[:] = 0.0
    sub.position[:] = 0.0
    assert np.all(stacked.position[:, 0] > 0.0)
    with pytest.raises(ValueError, match="idx"):
        stacked.put(idx[:-1], parts[1])


def test_rows_are_views_that_advance_in_place():
    model, parts = _episodes()
    stacked = DriftState.concatenate([p.copy() for p in parts])
    n0, n1 = len(parts[0]), len(parts[1])
    view = stacked.rows(n0, n0 + n1)
    assert len(view) == n1 and np.shares_memory(view.position, stacked.position)
    model.advance(view, 3600.0, np.random.default_rng(0))
    model.advance(parts[1], 3600.0, np.random.default_rng(0))
    np.testing.assert_array_equal(stacked.position[n0 : n0 + n1], parts[1].position)
    np.testing.assert_array_equal(stacked.time_s[:n0], 0.0)
    stacked.put(slice(0, n0), parts[0])  # a slice is counted without an index array
    with pytest.raises(ValueError, match="idx"):
        stacked.put(slice(0, n0 + 1), parts[0])


# ---------------------------------------------------------------------------------------
# argument validation
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "kwargs, pattern",
    [
        (dict(n_particles=0), r"n_particles=0 .*\[1, 10000000\]"),
        (dict(n_particles=2.5), "n_particles=2.5"),
        (dict(duration_s=-1.0), r"duration_s=-1.0 .*\[0.0"),
        (dict(duration_s=float("nan")), "duration_s=nan"),
        (dict(seed=-3), "seed=-3"),
        (dict(seed=1.5), "seed=1.5"),
        (dict(output_times_s=[0.0, 20.0, 10.0]), "output_times_s"),
        (dict(output_times_s=[-1.0, 10.0]), "output_times_s"),
        (dict(output_times_s=[0.0, 100.0], duration_s=50.0), "output_times_s"),
        (dict(progress="yes"), "progress='yes'"),
    ],
)
def test_simulate_bad_arguments(kwargs, pattern):
    with pytest.raises(ValueError, match=pattern):
        simulate("paper-neutral", **kwargs)


def test_model_bad_arguments():
    s = load_scenario(NEUTRAL)
    model = DriftModel(s)
    rng = np.random.default_rng(0)
    st = model.initial_state(3, rng)
    with pytest.raises(ValueError, match=r"duration_s=-5"):
        model.advance(st, -5.0, rng)
    with pytest.raises(ValueError, match=r"dt_s=0.0 .*\(0.0"):
        model.advance(st, 10.0, rng, dt_s=0.0)
    with pytest.raises(ValueError, match="rng=42"):
        model.advance(st, 10.0, 42)
    with pytest.raises(ValueError, match="n=0"):
        model.initial_state(0, rng)
    with pytest.raises(ValueError, match="latitude_deg"):
        model.initial_state(3, rng, s.replace(latitude_deg=40.0))
    with pytest.raises(ValueError, match="randomize"):
        model.initial_state(3, rng, load_scenario("benchmark"))
    with pytest.raises(ValueError, match="current="):
        DriftModel(s, current=(0.1, 0.0))
    with pytest.raises(ValueError, match="seabed="):
        DriftModel(s, seabed=3000.0)
    with pytest.raises(ValueError, match="velocity"):
        DriftState(
            **{**{k: getattr(st, k) for k in st.__dataclass_fields__}, "velocity": np.zeros((2, 3))}
        )
    with pytest.raises(ValueError, match="states"):
        DriftState.concatenate([])


def test_states_from_rows_writes_into_a_block():
    s = load_scenario("benchmark")
    model = DriftModel(s)
    values = s.episode_values(np.random.default_rng(0).random((3, 9)))
    rows = vehicle_rows(s, values)
    u = np.random.default_rng(1).random((3, 10))
    fresh = model.states_from_rows(rows, 5, u)
    big = DriftState.concatenate([fresh, fresh])
    got = model.states_from_rows(rows, 5, u, out=big.rows(15, 30))
    for name in ("position", "velocity", "perturbation", "current", "mass", "volume",
                 "added_mass_coefficient", "drag_area", "resting", "time_s"):
        np.testing.assert_array_equal(getattr(big, name)[15:], getattr(fresh, name))
        np.testing.assert_array_equal(getattr(got, name), getattr(fresh, name))
    with pytest.raises(ValueError, match="out: expected 15"):
        model.states_from_rows(rows, 5, u, out=big.rows(0, 10))


def test_empty_state_has_every_field_in_the_constructors_layout():
    empty = DriftState.empty(7)
    made = DriftState(**{k: np.zeros_like(v) for k, v in empty._fields().items()})
    assert list(empty._fields()) == [f.name for f in dataclasses.fields(DriftState)]
    for name, value in empty._fields().items():
        ref = getattr(made, name)
        assert value.shape == ref.shape and value.dtype == ref.dtype, name
        assert value.flags.c_contiguous and value.flags.writeable, name


def test_states_from_rows_shares_one_row_of_uniforms():
    """One row of uniforms for every episode: the same states as that row repeated."""
    s = load_scenario("benchmark")
    model = DriftModel(s)
    rows = vehicle_rows(s, s.episode_values(np.random.default_rng(0).random((4, 9))))
    u = np.random.default_rng(1).random((1, 12))
    shared, repeated = model.states_from_rows(rows, 6, u), model.states_from_rows(
        rows, 6, np.repeat(u, 4, axis=0))
    for name, value in shared._fields().items():
        np.testing.assert_array_equal(value, getattr(repeated, name))
    with pytest.raises(ValueError, match=r"uniforms: expected shape \(4, 12\) or \(1, 12\)"):
        model.states_from_rows(rows, 6, u[:, :10])


def test_serial_and_parallel_kernels_agree():
    """A one-thread model and a large call of a default model (all threads): the same
    numbers."""
    model, st = _mixed_state(3000, perturbation_correlation_s=3600.0, diffusivity_m2s=0.1)
    one = DriftModel(model.scenario, threads=1)
    ref = st.copy()
    model.advance(ref, 3600.0, np.random.default_rng(4), dt_s=600.0)
    one.advance(st, 3600.0, np.random.default_rng(4), dt_s=600.0)
    for name in ("position", "velocity", "perturbation", "resting", "time_s"):
        np.testing.assert_array_equal(getattr(st, name), getattr(ref, name), err_msg=name)


def test_put_blocks_is_put_of_the_blocks_indices():
    model, st = _mixed_state(600)
    other = _mixed_state(200)[1]
    ref = st.copy()
    ref.put(np.concatenate([np.arange(400, 500), np.arange(100, 200)]), other)
    st.put_blocks(np.array([4, 1]), other, 100)
    for name, v in st._fields().items():
        np.testing.assert_array_equal(v, getattr(ref, name), err_msg=name)
    with pytest.raises(ValueError, match="expected 3 blocks"):
        st.put_blocks(np.array([0, 1, 2]), other, 100)


def test_a_copy_that_shares_the_constants_advances_as_a_deep_copy():
    """``copy(share_constants=True)``: the arrays the drift writes are new, the constants the
    same objects; advancing it gives the deep copy's bits and leaves the original as it was."""
    from subsearch_env.drift import DriftState

    model, st = _mixed_state()
    before = st.copy()
    deep, light = st.copy(), st.copy(share_constants=True)
    for name in ("current", "mass", "volume", "added_mass_coefficient", "drag_area"):
        assert getattr(light, name) is getattr(st, name)
        assert getattr(deep, name) is not getattr(st, name)
    for name in ("position", "velocity", "perturbation", "resting", "time_s"):
        assert not np.shares_memory(getattr(light, name), getattr(st, name))
    for s in (deep, light):
        model.advance(s, 3600.0, np.random.default_rng(4), dt_s=900.0)
    for f in dataclasses.fields(DriftState):
        np.testing.assert_array_equal(getattr(light, f.name), getattr(deep, f.name))
        np.testing.assert_array_equal(getattr(st, f.name), getattr(before, f.name))
    assert not np.array_equal(light.position, st.position)
