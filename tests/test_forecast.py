"""The ``forecast`` observation: one horizon k, or several at once (one map per k)."""

import numpy as np
import pytest

from subsearch_env import SubSearchEnv, SubSearchVectorEnv, parallel_env

SHORT = dict(horizon_steps=12)


@pytest.mark.parametrize("belief_mode", ["poisson", "particle"])
def test_each_map_of_a_sequence_is_the_map_of_its_k_alone(belief_mode):
    """``forecast_steps=(1, 3, 7)``: (3, C) maps whose row i is, to the bit, the (C,) map of
    ``forecast_steps=ks[i]``, at the reset and after steps; the space holds them."""
    ks = (1, 3, 7)
    several = SubSearchEnv(forecast_steps=ks, belief_mode=belief_mode, **SHORT)
    alone = [SubSearchEnv(forecast_steps=k, belief_mode=belief_mode, **SHORT) for k in ks]
    assert several.observation_space["forecast"].shape == (3, several.unwrapped.core.n_cells)
    obs, _ = several.reset(seed=4)
    singles = [e.reset(seed=4)[0] for e in alone]
    for step in range(4):
        assert obs["forecast"].shape == (3, several.unwrapped.core.n_cells)
        assert obs["forecast"].dtype == np.float32 and several.observation_space.contains(obs)
        for i, single in enumerate(singles):
            np.testing.assert_array_equal(obs["forecast"][i], single["forecast"])
            np.testing.assert_array_equal(obs["belief"], single["belief"])
        # the maps differ: the search area moves with the drift
        assert not np.array_equal(obs["forecast"][0], obs["forecast"][2])
        action = step % 9
        obs = several.step(action)[0]
        singles = [e.step(action)[0] for e in alone]


def test_a_sequence_in_the_vector_and_team_envs():
    """The vector env batches (n, C) maps to (B, n, C); the team env gives every agent the
    (n, C) maps, the same for all; both spaces hold them."""
    vec = SubSearchVectorEnv(num_envs=3, forecast_steps=[2, 5], **SHORT)
    obs, _ = vec.reset(seed=1)
    assert obs["forecast"].shape == (3, 2, vec.single_observation_space["belief"].shape[0])
    assert vec.observation_space.contains(obs)
    obs = vec.step(np.zeros(3, dtype=np.int64))[0]
    assert obs["forecast"].shape[:2] == (3, 2) and vec.observation_space.contains(obs)

    team = parallel_env(n_sonars=3, forecast_steps=(2, 5), belief_mode="particle", **SHORT)
    obs, _ = team.reset(seed=2)
    maps = [obs[a]["forecast"] for a in team.agents]
    for a, m in zip(team.agents, maps, strict=True):
        assert m.shape == (2, team.observation_space(a)["belief"].shape[0])
        assert team.observation_space(a).contains(obs[a])
        np.testing.assert_array_equal(m, maps[0])


@pytest.mark.parametrize("bad, field", [
    ([], "non-empty"), ((4, 4), "strictly increasing"), ((5, 3), "strictly increasing"),
    ((0, 4), r"forecast_steps\[0\]=0"), ((4, 13), r"forecast_steps\[1\]=13"),
    ((True, 2), r"forecast_steps\[0\]=True"), ((1.5,), r"forecast_steps\[0\]=1.5"),
    (13, r"forecast_steps=13 is outside the allowed range \[0, 12\]"),
])
def test_bad_forecast_steps_are_refused_by_name(bad, field):
    with pytest.raises(ValueError, match=field):
        SubSearchEnv(forecast_steps=bad, **SHORT)


def test_one_k_keeps_its_flat_map():
    """An int k (and 0) keep the observation they always had: (C,) or no key."""
    env = SubSearchEnv(forecast_steps=3, **SHORT)
    obs, _ = env.reset(seed=0)
    assert obs["forecast"].shape == (env.unwrapped.core.n_cells,)
    assert "forecast" not in SubSearchEnv(forecast_steps=0, **SHORT).reset(seed=0)[0]


@pytest.mark.parametrize("belief_mode, n_targets, noise", [
    ("particle", 1, {}), ("particle", 1, {"diffusivity_m2s": 2.0}),
    ("particle", 2, {"perturbation_correlation_s": 3600.0, "diffusivity_m2s": 0.5}),
    ("poisson", 1, {}),
])
def test_the_maps_of_some_envs_are_those_rows_of_the_whole_batch(belief_mode, n_targets,
                                                                  noise):
    """``forecast_at(k, envs)`` equals, to the bit, those rows of the whole batch's maps: a
    noiseless drift drifts only their clouds, a noisy one draws the whole batch's noise."""
    from subsearch_env.multi import build_team_core

    core = build_team_core(5, 2, n_targets, "benchmark",
                           None, dict(belief_mode=belief_mode, **SHORT, **noise))
    for b in range(5):
        core.seed(b, 100 + b)
    core.reset(np.arange(5))
    rng = np.random.default_rng(0)
    for _ in range(3):
        core.step(rng.integers(9, size=(5, 2)))
    assert core.drift.draws_noise == bool(noise)
    for k in (1, 4):
        whole = core.forecast_at(k)
        for envs in ([3], [0, 4], [4, 1, 2]):
            np.testing.assert_array_equal(core.forecast_at(k, np.array(envs)), whole[envs])


@pytest.mark.parametrize("noise", [{}, {"diffusivity_m2s": 2.0}])
def test_same_step_autoreset_makes_only_the_restarted_forecasts(noise, monkeypatch):
    """In ``SAME_STEP`` autoreset the step's observation of the envs that did not end reuses
    their final forecast, and only the restarted envs' forecasts are made: observations and
    final observations equal, to the bit, those of a twin whose every forecast is of the
    whole batch (vector env and the parameter-sharing adapter)."""
    from subsearch_env.sb3_multi import ParameterSharingVecEnv
    from subsearch_env.vector import AutoresetMode

    def vector():
        return SubSearchVectorEnv(num_envs=6, forecast_steps=(1, 3), belief_mode="particle",
                                  autoreset_mode=AutoresetMode.SAME_STEP, **noise)

    def team():
        env = ParameterSharingVecEnv(n_teams=4, n_sonars=2, forecast_steps=2,
                                     belief_mode="particle", **noise)
        env._seeds = list(range(8))
        return env

    calls = []
    new_vec, old_vec, new_team, old_team = vector(), vector(), team(), team()
    for env, whole in ((new_vec, False), (old_vec, True), (new_team, False), (old_team, True)):
        made = env.core.forecast_at

        def forecast_at(k, envs=None, made=made, whole=whole):
            if whole:  # the twin: the whole batch's maps, then the rows
                return made(k) if envs is None else made(k)[envs]
            calls.append(envs)
            return made(k, envs)

        monkeypatch.setattr(env.core, "forecast_at", forecast_at)
    pairs = [(new_vec.reset(seed=3)[0], old_vec.reset(seed=3)[0]),
             (new_team.reset(), old_team.reset())]
    def greedy(core):  # each sonar to the likeliest neighbouring cell: episodes end apart
        dest = core._move_dest[core.sonar_cell]  # (B, K, 9)
        return np.take_along_axis(core.belief[:, None], dest.reshape(len(dest), 1, -1),
                                  axis=2).reshape(dest.shape).argmax(-1)

    rng = np.random.default_rng(1)
    ended = 0
    for _ in range(70):
        a = greedy(new_vec.core)[:, 0]
        (obs, _, term, trunc, info), (o2, _, _, _, i2) = new_vec.step(a), old_vec.step(a)
        pairs.append((obs, o2))
        if (term | trunc).any():
            ended += (term | trunc).sum()
            pairs.append((info["final_obs"], i2["final_obs"]))
        a = np.where(rng.random((4, 2)) < 0.5, greedy(new_team.core), rng.integers(9)).ravel()
        (obs, _, done, infos), (o2, _, _, i2) = new_team.step(a), old_team.step(a)
        pairs.append((obs, o2))
        pairs += [(infos[i]["terminal_observation"], i2[i]["terminal_observation"])
                  for i in np.flatnonzero(done)]
        ended += done.sum()
    for new, old in pairs:
        assert new.keys() == old.keys()
        for key in new:
            np.testing.assert_array_equal(new[key], old[key], err_msg=key)
    assert ended >= 12
    partial = [c for c in calls if c is not None]
    assert partial and all(len(c) < 6 for c in partial)
