"""The shared search network: shapes, the crop, settings round trip, SB3 parity."""

import json

import numpy as np
import pytest
import torch

from agents.networks import NetworkSettings, SearchActorCritic, SearchFeatures, _window


def _obs(n=3, nx=8, ny=6, k=None, forecast=0, seed=0):
    g = torch.Generator().manual_seed(seed)
    belief = torch.rand(n, nx * ny, generator=g)
    belief /= belief.sum(1, keepdim=True)
    pos = torch.rand(n, 2, generator=g) if k is None else torch.rand(n, k, 2, generator=g)
    obs = {"belief": belief, "position": pos, "time": torch.rand(n, 1, generator=g)}
    if forecast:
        obs["forecast"] = torch.rand(n, forecast, nx * ny, generator=g)
    return obs


def test_window_is_centred_and_zero_padded():
    x = torch.arange(20.0).reshape(1, 1, 5, 4)
    w, valid = _window(x, torch.tensor([0]), torch.tensor([0]), 1, 1)
    assert w[0, 0].tolist() == [[0, 0, 0], [0, 0, 1], [0, 4, 5]]
    assert valid[0, 0].tolist() == [[0, 0, 0], [0, 1, 1], [0, 1, 1]]
    w, valid = _window(x, torch.tensor([2]), torch.tensor([2]), 1, 1)
    assert w[0, 0].tolist() == [[5, 6, 7], [9, 10, 11], [13, 14, 15]]
    assert valid.all()
    w, _ = _window(x + 1, torch.tensor([3]), torch.tensor([4]), 1, 1)
    assert w[0, 0].tolist() == [[15, 16, 0], [19, 20, 0], [0, 0, 0]]


@pytest.mark.parametrize("encoder", ["cnn", "mlp"])
@pytest.mark.parametrize("frame", ["agent", "grid"])
def test_features_shapes_with_forecast_and_team(encoder, frame):
    s = NetworkSettings(nx=8, ny=6, map_keys=("belief", "forecast"), map_channels=(1, 2),
                        n_positions=4, crop=5, coarse_pool=3, encoder=encoder, coarse_frame=frame,
                        features_dim=32)
    out = SearchFeatures(s)(_obs(k=4, forecast=2))
    assert out.shape == (3, 32)


def test_settings_round_trip_through_json():
    s = NetworkSettings(nx=8, ny=6, crop=7, pi_hidden=(64, 64))
    assert NetworkSettings.from_dict(json.loads(json.dumps(s.to_dict()))) == s
    with pytest.raises(ValueError, match="crop"):
        NetworkSettings(nx=8, ny=6, crop=4)
    with pytest.raises(ValueError, match="unknown"):
        NetworkSettings.from_dict({"nx": 8, "ny": 6, "bogus": 1})


def test_from_space_and_masked_argmax():
    from subsearch_env import SubSearchEnv

    env = SubSearchEnv(scenario="paper-drift")
    obs, info = env.reset(seed=0)
    s = NetworkSettings.from_space(env.observation_space, n_actions=env.action_space.n,
                                   nx=env.unwrapped.core.nx, ny=env.unwrapped.core.ny)
    net = SearchActorCritic(s)
    t = {k: torch.as_tensor(v)[None] for k, v in obs.items()}
    mask = torch.as_tensor(info["action_mask"])[None].bool()
    a = int(net.act(t, mask)[0])
    assert mask[0, a]
    assert np.isfinite(net(t)[1].item())
