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
