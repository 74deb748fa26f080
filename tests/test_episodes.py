"""Tests of subsearch_env.episodes: the seeded episode streams and their batched simulation.

The reference below is the episode generation as first written, one episode at a time:
``SeedSequence(entropy, spawn_key=(j,)).spawn(2)``, the scenario drawn with nine
``uniform`` calls, ``initial_state`` with ``uniform`` speeds and headings, the detection
uniforms, then ``advance`` over every sampling interval. The bank must reproduce it bit for
bit, whatever it batches together.
"""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest

from subsearch_env.drift import DriftModel, DriftState
from subsearch_env.episodes import (
    BELIEF,
    EPISODE,
    Episode,
    EpisodeBank,
    _LazyStreams,
    _Requests,
    _run_entropy,
    _spawned_words,
)
from subsearch_env.ocean import resolved_mass_kg
from subsearch_env.scenario import Scenario, load_scenario

ENTROPIES = [0, 1, 7, 2**32 - 1, 2**32, 123456789, 2**64 + 5, 2**127 + 3, 2**128, 2**200 + 99]


# ---------------------------------------------------------------------------------------
# the reference (independent of the batched code)
# ---------------------------------------------------------------------------------------
def _ref_generators(entropy: int, j: int) -> tuple[np.random.Generator, np.random.Generator]:
    seqs = np.random.SeedSequence(entropy, spawn_key=(j,)).spawn(2)
    return tuple(np.random.Generator(np.random.PCG64(s)) for s in seqs)


def _ref_sample(t: Scenario, rng: np.random.Generator) -> dict:
    """The nine draws of a randomised episode, as numpy's uniform() makes them."""
    if not t.randomize:
        return {}
    r = t.random_position_radius_m * math.sqrt(rng.uniform())
    a = rng.uniform(0.0, 2.0 * math.pi)
    cs = rng.uniform(*t.random_current_speed_ms)
    ch = rng.uniform(0.0, 2.0 * math.pi)
    vs = rng.uniform(*t.random_initial_speed_ms)
    vh = rng.uniform(0.0, 2.0 * math.pi)
    f = rng.uniform(*t.random_mass_excess)
    ds = rng.uniform(*t.random_sonar_distance_m)
    dh = rng.uniform(0.0, 2.0 * math.pi)
    x0, y0, z0 = t.initial_position_m
    x, y = x0 + r * math.cos(a), y0 + r * math.sin(a)
    out = dict(
        initial_position_m=(x, y, z0),
        mean_current_ms=(cs * math.cos(ch), cs * math.sin(ch)),
        initial_velocity_ms=(vs * math.cos(vh), vs * math.sin(vh), t.initial_velocity_ms[2]),
        mass_excess=f,
    )
    if t.random_sonar_distance_m[1] > 0:
        w, h = t.extent_m
        out["sonar_start_m"] = (
            min(max(x + ds * math.cos(dh), 0.0), w),
            min(max(y + ds * math.sin(dh), 0.0), h),
        )
    return out


def _ref_state(model: DriftModel, s: Scenario, n: int, rng: np.random.Generator) -> DriftState:
    """initial_state as first written (uniform speeds, then uniform headings)."""
    x0, y0, z0 = s.initial_position_m
    speed = rng.uniform(*s.perturbation_speed_ms, size=n)
    heading = rng.uniform(0.0, 2.0 * math.pi, size=n)
    bottom = float(model.seabed.depth_at(np.array([x0]), np.array([y0]))[0])
    resting = z0 <= -bottom
    pos = np.tile([x0, y0, -bottom if resting else z0], (n, 1))
    vel = np.zeros((n, 3)) if resting else np.tile(s.initial_velocity_ms, (n, 1))
    return DriftState(
        position=pos,
        velocity=vel,
        perturbation=np.stack([speed * np.cos(heading), speed * np.sin(heading)], axis=1),
        current=np.tile(s.mean_current_ms, (n, 1)),
        mass=np.full(n, resolved_mass_kg(s)),
        volume=np.full(n, s.volume_m3),
        added_mass_coefficient=np.full(n, s.added_mass_coefficient),
        drag_area=np.full(n, 0.5 * s.drag_coefficient * s.frontal_area_m2),
        resting=np.full(n, resting),
        time_s=np.zeros(n),
    )


def _ref_episode(bank: EpisodeBank, entropy: int, j: int):
    rng, belief = _ref_generators(entropy, j)
    t = bank.scenario
    fields = _ref_sample(t, rng)
    ep = t.replace(randomize=False, mass_kg=None, **fields) if t.randomize else t
    st = _ref_state(bank.drift, ep, bank.n_targets + 1, rng)
    st.perturbation[-1] = 0.0
    draws = rng.random((t.horizon_steps, bank.n_targets, bank.n_sonars))
    if t.diffusivity_m2s > 0 or t.perturbation_correlation_s > 0:
        # the targets drift with the noise of the episode stream, the forecast without any
        quiet = DriftModel(ep.replace(diffusivity_m2s=0.0, perturbation_correlation_s=0.0))
        parts = [(st.take(np.arange(bank.n_targets)), bank.drift, rng),
                 (st.take([bank.n_targets]), quiet, np.random.default_rng(0))]
    else:
        parts = [(st, bank.drift, rng)]
    xy = [np.concatenate([p.position[:, :2] for p, _, _ in parts])]
    for gap in np.diff(bank.times_s):
        for part, model, gen in parts:
            model.advance(part, float(gap), gen)
        xy.append(np.concatenate([p.position[:, :2] for p, _, _ in parts]))
    xy = np.stack(xy, axis=1)  # (particles, times, 2)
    if t.grid_placement == "forecast":  # the search area centred on the forecast's path
        path = xy[-1, 1:]
        w, h = t.extent_m
        shift = np.array([w / 2, h / 2]) - (path.min(axis=0) + path.max(axis=0)) / 2
        xy = xy + shift
        x, y, z = fields["initial_position_m"]
        fields["initial_position_m"] = (x + shift[0], y + shift[1], z)
        if "sonar_start_m" in fields:
            sx, sy = fields["sonar_start_m"]
            fields["sonar_start_m"] = (min(max(sx + shift[0], 0.0), w),
                                       min(max(sy + shift[1], 0.0), h))
    return fields, xy[:-1], xy[-1], draws, belief


def _bank(preset: str = "benchmark", n_targets: int = 1, n_sonars: int = 1, n_streams: int = 3,
          **overrides) -> EpisodeBank:
    s = load_scenario(preset, **overrides)
    return EpisodeBank(s, DriftModel(s), n_targets, n_sonars, n_streams, max_batch=8)


def _simulate(bank: EpisodeBank, requests) -> list[Episode]:
    batch = bank._simulate(_Requests.of(requests))
    return [Episode(batch, i) for i in range(len(requests))]


def _assert_same_episode(a, b) -> None:
    assert a.scenario == b.scenario
    np.testing.assert_array_equal(a.targets_xy, b.targets_xy)
    np.testing.assert_array_equal(a.forecast_xy, b.forecast_xy)
    np.testing.assert_array_equal(a.detect_draws, b.detect_draws)
    assert a.belief_rng.bit_generator.state == b.belief_rng.bit_generator.state


# ---------------------------------------------------------------------------------------
# seeds
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("k", [EPISODE, BELIEF])
def test_batched_seed_words_equal_numpy_seedsequence(k):
    js = [0, 1, 2, 3, 17, 1000, 65_536, 2**31, 2**32 - 1]
    prefix = np.array([_run_entropy(e) for e in ENTROPIES for _ in js], dtype=np.uint64)
    keys = np.array([(j, k) for _ in ENTROPIES for j in js], dtype=np.uint64)
    words = _spawned_words(prefix, keys)
    ref = [np.random.SeedSequence(e, spawn_key=(j, k)).generate_state(4, np.uint64)
           for e in ENTROPIES for j in js]
    np.testing.assert_array_equal(words, np.array(ref))


def test_requests_are_runs_of_episodes():
    episodes = [(0, 5, 3), (0, 5, 4), (0, 5, 5), (1, 5, 0), (0, 5, 6), (0, 6, 7), (0, 6, 8)]
    requests = _Requests.of(episodes)
    assert requests.runs == [(0, 5, 3, 3), (1, 5, 0, 1), (0, 5, 6, 1), (0, 6, 7, 2)]
    assert len(requests) == len(episodes)
    assert [requests[i] for i in range(len(episodes))] == episodes


def test_bank_generators_are_the_spawned_children():
    """The episode and belief generators are those of SeedSequence(e, (j,)).spawn(2)."""
    bank = _bank()
    requests = [(0, e, j) for e in ENTROPIES for j in (0, 5, 2**32 + 1)]
    words = bank._seed_words(_Requests.of(requests))
    streams = [_LazyStreams(e, j, w) for (_, e, j), w in zip(requests, words, strict=True)]
    for (_, e, j), st in zip(requests, streams, strict=True):
        ref_ep, ref_belief = _ref_generators(e, j)
        np.testing.assert_array_equal(st.get(EPISODE).random(8), ref_ep.random(8))
        np.testing.assert_array_equal(st.get(BELIEF).random(8), ref_belief.random(8))
    # the batched seed behaves as numpy's for anything else a caller may ask of it
    gen = _LazyStreams(9, 4, bank._seed_words(_Requests.of([(0, 9, 4)]))[0]).get(EPISODE)
    ref = _ref_generators(9, 4)[0]
    np.testing.assert_array_equal(gen.bit_generator.seed_seq.generate_state(5),
                                  ref.bit_generator.seed_seq.generate_state(5))
    np.testing.assert_array_equal(gen.spawn(2)[1].random(3), ref.spawn(2)[1].random(3))
    np.testing.assert_array_equal(pickle.loads(pickle.dumps(gen)).random(3), ref.random(3))
    with pytest.raises(ValueError):
        # numpy's rule: entropy is a non-negative integer
        bank._seed_words(_Requests.of([(0, -1, 0)]))


# ---------------------------------------------------------------------------------------
# episodes
# ---------------------------------------------------------------------------------------
CASES = {
    "benchmark": ("benchmark", 1, 1, {}),
    "benchmark-3-targets-2-sonars": ("benchmark", 3, 2, {}),
    "nonzero-lower-bounds": ("benchmark", 2, 1, dict(random_current_speed_ms=(0.02, 0.1),
                                                     random_initial_speed_ms=(0.1, 0.3))),
    "stochastic": ("benchmark", 2, 1, dict(diffusivity_m2s=0.1,
                                           perturbation_correlation_s=3600.0)),
    "sinking-fixed": ("paper-sinking", 1, 1, {}),
    "bathymetry-randomised": ("ionian-sample", 1, 1, dict(
        randomize=True, random_position_radius_m=800.0, random_mass_excess=(-0.002, 0.03))),
}


@pytest.mark.parametrize("case", list(CASES))
def test_episodes_equal_the_one_at_a_time_reference(case):
    preset, n_targets, n_sonars, overrides = CASES[case]
    bank = _bank(preset, n_targets, n_sonars, **overrides)
    entropies = [11, 2**70 + 3, 0]
    for s, e in enumerate(entropies):
        bank.seed(s, e)
    # interleaved, so batches of different sizes mix the streams
    order = [0, 1, 2, 0, 0, 0, 2, 1, 0, 0, 0, 0, 2]
    count = [0, 0, 0]
    sank = False
    for s in order:
        ep = bank.next(s)
        fields, targets, forecast, draws, belief = _ref_episode(bank, entropies[s], count[s])
        count[s] += 1
        for name, value in fields.items():
            assert getattr(ep.scenario, name) == value, name
        np.testing.assert_array_equal(ep.targets_xy, targets)
        np.testing.assert_array_equal(ep.forecast_xy, forecast)
        np.testing.assert_array_equal(ep.detect_draws, draws)
        np.testing.assert_array_equal(ep.belief_rng.random(4), belief.random(4))
        assert ep.targets_xy.flags.c_contiguous and ep.forecast_xy.flags.c_contiguous
        sank |= bool(np.all(targets[:, -1] == targets[:, -2]))
    if case == "sinking-fixed":
        assert sank  # the shortcut for a batch that rests on the seabed was exercised


def test_episode_is_the_same_alone_or_in_any_batch():
    bank = _bank("benchmark", 2, 2)
    alone = {(e, j): _simulate(bank, [(0, e, j)])[0] for e in (3, 4) for j in range(4)}
    mixed = [(1, 4, 2), (0, 3, 0), (2, 4, 0), (0, 3, 3), (1, 4, 1), (0, 3, 1), (2, 4, 3),
             (0, 3, 2)]
    for (_, e, j), ep in zip(mixed, _simulate(bank, mixed), strict=True):
        _assert_same_episode(ep, alone[(e, j)])
    # and through the public interface, with the streams consumed in different orders
    a, b = _bank("benchmark", 2, 2), _bank("benchmark", 2, 2)
    for bk in (a, b):
        bk.seed(0, 3)
        bk.seed(1, 4)
    seq_a = [(s, a.next(s)) for s in [0] * 5 + [1] * 5]
    seq_b = [(s, b.next(s)) for s in [1, 0] * 5]
    for s in (0, 1):
        for x, y in zip([e for t, e in seq_a if t == s], [e for t, e in seq_b if t == s],
                        strict=True):
            _assert_same_episode(x, y)


def test_seeded_stream_restarts_and_entropies_differ():
    bank = _bank()
    bank.seed(0, 5)
    first = [bank.next(0) for _ in range(5)]
    bank.seed(0, 5)
    again = [bank.next(0) for _ in range(5)]
    for x, y in zip(first, again, strict=True):
        _assert_same_episode(x, y)
    other = _bank()
    other.seed(2, 5)  # the stream index does not enter the seed: only entropy and j
    _assert_same_episode(other.next(2), first[0])
    bank.seed(0, 6)
    different = bank.next(0)
    assert different.scenario.initial_position_m != first[0].scenario.initial_position_m
    assert not np.array_equal(different.detect_draws, first[0].detect_draws)
    assert first[0].scenario.initial_position_m != first[1].scenario.initial_position_m


# ---------------------------------------------------------------------------------------
# batched initial states
# ---------------------------------------------------------------------------------------
def _scenarios() -> list[Scenario]:
    base = load_scenario("benchmark")
    rng = np.random.default_rng(3)
    eps = [base.sample_episode(rng) for _ in range(6)]
    eps.append(eps[0].replace(mass_kg=10_500.0))  # mass given, not derived
    eps.append(eps[1].replace(initial_position_m=(4000.0, 4000.0, -3000.0)))  # on the seabed
    eps.append(eps[2])  # the same object twice
    return eps


@pytest.mark.parametrize("n", [1, 3, 50])
def test_initial_states_equal_initial_state_per_episode(n):
    eps = _scenarios()
    model = DriftModel(load_scenario("benchmark"))
    batch = model.initial_states(eps, n, [np.random.default_rng(100 + i) for i in range(len(eps))])
    assert len(batch) == n * len(eps)
    for i, ep in enumerate(eps):
        rows = np.arange(i * n, (i + 1) * n)
        g1, g2 = np.random.default_rng(100 + i), np.random.default_rng(100 + i)
        single, ref = model.initial_state(n, g1, scenario=ep), _ref_state(model, ep, n, g2)
        for name in ("position", "velocity", "perturbation", "current", "mass", "volume",
                     "added_mass_coefficient", "drag_area", "resting", "time_s"):
            got = getattr(batch, name)[rows]
            np.testing.assert_array_equal(got, getattr(single, name), err_msg=name)
            np.testing.assert_array_equal(got, getattr(ref, name), err_msg=name)
        assert g1.random() == g2.random()  # the same number of draws
    assert batch.resting[7 * n] and not batch.resting[: 7 * n].any()
    assert batch.position[7 * n, 2] == -3000.0


def test_initial_states_are_validated():
    model = DriftModel(load_scenario("benchmark"))
    ep = _scenarios()[0]
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="one generator per scenario"):
        model.initial_states([ep, ep], 2, [rng])
    with pytest.raises(ValueError, match="one generator per scenario"):
        model.initial_states([], 2, [])
    with pytest.raises(ValueError, match="n=0"):
        model.initial_states([ep], 0, [rng])
    with pytest.raises(ValueError, match="rng=42"):
        model.initial_states([ep], 2, [42])
    with pytest.raises(ValueError, match="randomize"):
        model.initial_states([ep, load_scenario("benchmark")], 2, [rng, rng])
    with pytest.raises(ValueError, match="latitude_deg"):
        model.initial_states([ep, ep.replace(latitude_deg=40.0)], 2, [rng, rng])
    with pytest.raises(ValueError, match="not a Scenario"):
        model.initial_states([ep, "benchmark"], 2, [rng, rng])


def test_forecast_has_no_noise_when_the_drift_has_some():
    """With diffusion and a correlated perturbation the targets' paths are noisy, but the
    forecast (the Poisson prior's centre) is the unperturbed path: the same as in the model
    without the noise."""
    noisy = _bank("benchmark", 1, 1, n_streams=1, diffusivity_m2s=0.1,
                  perturbation_correlation_s=3600.0)
    quiet = _bank("benchmark", 1, 1, n_streams=1)
    for bank in (noisy, quiet):
        bank.seed(0, 7)
    for _ in range(3):
        a, b = noisy.next(0), quiet.next(0)
        np.testing.assert_allclose(a.forecast_xy, b.forecast_xy, rtol=0, atol=1e-9)
        assert not np.allclose(a.targets_xy, b.targets_xy)
