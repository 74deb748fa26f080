"""Tests of the Stable-Baselines3 side: SB3's env checker on the single env, the SB3VecEnv
adapter (episode ends, seeding, VecMonitor) and a short PPO run."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch
from conftest import STATIONARY
from stable_baselines3 import PPO
from stable_baselines3.common.env_checker import check_env
from stable_baselines3.common.vec_env import VecMonitor

import subsearch_env
from subsearch_env import SubSearchEnv
from subsearch_env.sb3 import SB3VecEnv

OBS_KEYS = ("belief", "position", "time", "outside")


@pytest.mark.parametrize("mode", ["move", "cell"])
@pytest.mark.parametrize("preset", subsearch_env.list_scenarios())
def test_sb3_check_env(preset, mode):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(SubSearchEnv(preset, action_mode=mode), warn=True)


def test_sb3_check_env_particle_belief():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(SubSearchEnv("paper-drift", belief_mode="particle", n_particles=300), warn=True)


def test_ppo_learns_briefly_on_the_adapter():
    torch.manual_seed(0)
    venv = SB3VecEnv(num_envs=4)
    model = PPO("MultiInputPolicy", venv, n_steps=32, batch_size=64, seed=0, device="cpu")
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(256)
    assert model.num_timesteps >= 256
    after = list(model.policy.parameters())
    assert any(not torch.equal(a, b) for a, b in zip(before, after, strict=True))
    obs = venv.reset()
    actions, _ = model.predict(obs, deterministic=True)
    assert actions.shape == (4,) and venv.action_space.contains(int(actions[0]))


def test_adapter_episode_ends():
    """Truncation: terminal_observation (the last one) and TimeLimit.truncated=True, the
    returned observation is the next episode's first. Termination: TimeLimit.truncated
    False."""
    kw = dict(STATIONARY, action_mode="cell", travel_cost=False, horizon_steps=3)
    venv = SB3VecEnv(num_envs=2, **kw)
    assert venv.num_envs == 2
    venv.seed(4)
    obs = venv.reset()
    assert set(obs) == set(OBS_KEYS) and obs["belief"].shape[0] == 2
    # the same episodes in single envs (SB3 seeds env i with seed + i)
    singles = [SubSearchEnv(**kw) for _ in range(2)]
    targets = []
    for i, env in enumerate(singles):
        o, info = env.reset(seed=4 + i)
        np.testing.assert_allclose(obs["belief"][i], o["belief"], rtol=1e-6, atol=1e-9)
        targets.append(info["target_cell"])
    n_cells = venv.action_space.n
    away = [next(c for c in (0, n_cells - 1) if c != t) for t in targets]
    # env 0 searches away (truncates at step 3); env 1 finds its target at step 2
    plan = [(away[0], away[1]), (away[0], targets[1]), (away[0], away[1])]
    for t, acts in enumerate(plan):
        obs, rewards, dones, infos = venv.step(np.array(acts))
        assert rewards.dtype == np.float32 and dones.dtype == bool
        ref = [env.step(a) for env, a in zip(singles, acts, strict=True)]
        for i in range(2):
            if not dones[i]:
                assert "terminal_observation" not in infos[i]
            assert rewards[i] == pytest.approx(ref[i][1], rel=1e-6)
        if t == 1:
            assert dones.tolist() == [False, True]
            assert infos[1]["TimeLimit.truncated"] is False
            term = infos[1]["terminal_observation"]
            for k in OBS_KEYS:
                np.testing.assert_allclose(term[k], ref[1][0][k], rtol=1e-6, atol=1e-9)
            assert infos[1]["detected"] is True and infos[1]["n_found"] == 1
            assert obs["time"][1, 0] == 0.0  # already the next episode
            singles[1].reset()
        if t == 2:
            assert dones[0]
            assert infos[0]["TimeLimit.truncated"] is True
            term = infos[0]["terminal_observation"]
            assert set(term) == set(OBS_KEYS)
            assert venv.observation_space.contains(term)
            assert term["time"][0] == pytest.approx(1.0)
            for k in OBS_KEYS:
                np.testing.assert_allclose(term[k], ref[0][0][k], rtol=1e-6, atol=1e-9)
            assert infos[0]["detected"] is False
            assert infos[0]["elapsed_s"] == pytest.approx(singles[0].scenario.horizon_s)
            assert obs["time"][0, 0] == 0.0
            first = singles[0].reset()[0]
            np.testing.assert_allclose(obs["belief"][0], first["belief"], rtol=1e-6, atol=1e-9)


def test_vec_monitor_wraps_the_adapter():
    kw = dict(STATIONARY, action_mode="cell", travel_cost=False, horizon_steps=4)
    venv = VecMonitor(SB3VecEnv(num_envs=3, **kw))
    venv.seed(0)
    venv.reset()
    far = venv.action_space.n - 1
    total = np.zeros(3)
    episodes = []
    for t in range(9):
        obs, rewards, dones, infos = venv.step(np.full(3, far if t % 4 < 3 else 0))
        total += rewards
        for i in np.flatnonzero(dones):
            episodes.append(infos[i]["episode"])
            assert infos[i]["episode"]["r"] == pytest.approx(total[i], rel=1e-5)
            total[i] = 0.0
    assert len(episodes) == 6
    assert all(ep["l"] == 4 for ep in episodes)


def test_adapter_attributes_and_images():
    venv = SB3VecEnv(num_envs=2, scenario="paper-neutral", render_mode="rgb_array")
    assert venv.get_attr("render_mode") == ["rgb_array", "rgb_array"]
    assert venv.env_is_wrapped(VecMonitor) == [False, False]
    venv.reset()
    images = venv.get_images()
    assert len(images) == 2 and images[0].dtype == np.uint8 and images[0].shape[2] == 3


def test_adapter_rejects_bad_keywords():
    with pytest.raises(ValueError, match="reward_mode"):
        SB3VecEnv(num_envs=2, reward_mode="dense")
