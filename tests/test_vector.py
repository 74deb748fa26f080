"""Tests of the native vector env: equivalence with N single envs (both autoreset modes,
both belief modes, both action modes), seeding, caps, spaces over 100k random steps."""

from __future__ import annotations

import os
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import subsearch_env
from subsearch_env import SubSearchEnv, SubSearchVectorEnv

ENV_ID = "subsearch/SubSearch-v1"
OBS_KEYS = ("belief", "position", "time")
FLOAT_INFO = ("elapsed_s", "prob_success", "cost")
EXACT_INFO = ("step", "detected", "n_found", "off_grid", "target_cell")

#: A small grid with a slow target near the start: random searches find it now and then,
#: so the runs below cross both terminations and truncations.
SMALL = dict(
    scenario="paper-neutral",
    grid_shape=(6, 6),
    initial_position_m=(850.0, 950.0, -1000.0),
    perturbation_speed_ms=(0.0, 0.04),
    horizon_steps=6,
)
BENCH = dict(scenario="benchmark", horizon_steps=5)

CASES = [
    pytest.param(dict(SMALL, belief_mode=b, action_mode=a), id=f"small-{b}-{a}")
    for b in ("poisson", "particle")
    for a in ("move", "cell")
] + [
    pytest.param(dict(BENCH, belief_mode=b, action_mode=a), id=f"bench-{b}-{a}")
    for b in ("poisson", "particle")
    for a in ("move", "cell")
]


def _kw(case):
    return dict(case, n_particles=100) if case["belief_mode"] == "particle" else dict(case)


def assert_obs_row(vobs, i, obs, where=""):
    for k in OBS_KEYS:
        np.testing.assert_allclose(vobs[k][i], obs[k], rtol=1e-6, atol=1e-9, err_msg=where + k)


def assert_info_row(vinfo, i, info, where=""):
    assert set(info) <= set(vinfo), where
    for k in info:
        assert vinfo["_" + k][i], where + k
        if k in FLOAT_INFO:
            np.testing.assert_allclose(vinfo[k][i], info[k], rtol=1e-9, err_msg=where + k)
        else:
            np.testing.assert_array_equal(vinfo[k][i], info[k], err_msg=where + k)


def _actions(venv, steps, seed=1):
    n_actions = venv.single_action_space.n
    return np.random.default_rng(seed).integers(0, n_actions, size=(steps, venv.num_envs))


# --------------------------------------------------------------------------- equivalence
@pytest.mark.parametrize("case", CASES)
def test_next_step_autoreset_matches_single_envs(case):
    """vector reset(seed=s) == single env i reset(seed=s + i); then the same actions. After
    a done, the vector's next step is the reset: first observation, reward 0, no flags, the
    action ignored; the single env continues its stream with reset()."""
    kw, n, steps, seed = _kw(case), 3, 24, 100
    venv = SubSearchVectorEnv(n, **kw)
    assert venv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    singles = [SubSearchEnv(**kw) for _ in range(n)]
    vobs, vinfo = venv.reset(seed=seed)
    for i, env in enumerate(singles):
        obs, info = env.reset(seed=seed + i)
        assert_obs_row(vobs, i, obs, f"reset env {i}: ")
        assert_info_row(vinfo, i, info, f"reset env {i}: ")
    acts = _actions(venv, steps)
    done = np.zeros(n, dtype=bool)
    ends = {"terminated": 0, "truncated": 0}
    for t in range(steps):
        vobs, vr, vte, vtr, vinfo = venv.step(acts[t])
        assert vr.shape == (n,) and vte.dtype == bool and vtr.dtype == bool
        for i, env in enumerate(singles):
            where = f"step {t} env {i}: "
            if done[i]:
                obs, info = env.reset()
                r, te, tr = 0.0, False, False
                assert info["step"] == 0
            else:
                obs, r, te, tr, info = env.step(int(acts[t, i]))
                ends["terminated"] += te
                ends["truncated"] += tr
            assert_obs_row(vobs, i, obs, where)
            assert_info_row(vinfo, i, info, where)
            assert vr[i] == pytest.approx(r, rel=1e-9, abs=1e-12), where
            assert (bool(vte[i]), bool(vtr[i])) == (te, tr), where
            done[i] = te or tr
    assert ends["truncated"] > 0  # the run crossed episode boundaries
    if case["scenario"] == "paper-neutral" and case["action_mode"] == "move":
        assert ends["terminated"] > 0


@pytest.mark.parametrize("case", CASES)
def test_same_step_autoreset_matches_single_envs(case):
    """SAME_STEP: the step that ends an episode returns its reward and flags, the next
    episode's first observation and info, and the ending ones in final_obs/final_info."""
    kw, n, steps, seed = _kw(case), 3, 20, 40
    venv = SubSearchVectorEnv(n, autoreset_mode=AutoresetMode.SAME_STEP, **kw)
    assert venv.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    singles = [SubSearchEnv(**kw) for _ in range(n)]
    vobs, _ = venv.reset(seed=seed)
    for i, env in enumerate(singles):
        assert_obs_row(vobs, i, env.reset(seed=seed + i)[0])
    acts = _actions(venv, steps, seed=2)
    n_done = 0
    for t in range(steps):
        vobs, vr, vte, vtr, vinfo = venv.step(acts[t])
        done_any = False
        for i, env in enumerate(singles):
            where = f"step {t} env {i}: "
            obs, r, te, tr, info = env.step(int(acts[t, i]))
            assert vr[i] == pytest.approx(r, rel=1e-9, abs=1e-12), where
            assert (bool(vte[i]), bool(vtr[i])) == (te, tr), where
            if te or tr:
                done_any = True
                n_done += 1
                assert vinfo["_final_obs"][i] and vinfo["_final_info"][i], where
                assert_obs_row(vinfo["final_obs"], i, obs, where + "final ")
                assert_info_row(vinfo["final_info"], i, info, where + "final ")
                obs, info = env.reset()
            elif "_final_obs" in vinfo:
                assert not vinfo["_final_obs"][i], where
            assert_obs_row(vobs, i, obs, where)
            assert_info_row(vinfo, i, info, where)
        assert ("final_obs" in vinfo) == done_any
    assert n_done > 0


def test_same_step_final_info_keeps_the_ending_target_cell():
    """final_info is the info of the step that ended the episode: its target_cell is
    where the target was then, not the next episode's."""
    kw = dict(scenario="paper-neutral", action_mode="cell", travel_cost=False, horizon_steps=2)
    venv = SubSearchVectorEnv(1, autoreset_mode=AutoresetMode.SAME_STEP, **kw)
    env = SubSearchEnv(**kw)
    venv.reset(seed=0)
    env.reset(seed=0)
    for _ in range(2):
        _, _, _, tr, vinfo = venv.step(np.array([0]))
        _, _, _, _, info = env.step(0)
    assert tr[0]
    _, first = env.reset()
    assert vinfo["target_cell"][0] == first["target_cell"]
    assert vinfo["final_info"]["target_cell"][0] == info["target_cell"]


def test_next_step_reset_step_ignores_the_action():
    kw = dict(SMALL, action_mode="cell", travel_cost=False, horizon_steps=2)
    a, b = SubSearchVectorEnv(2, **kw), SubSearchVectorEnv(2, **kw)
    a.reset(seed=5)
    b.reset(seed=5)
    for _ in range(2):
        a.step(np.array([0, 1]))
        b.step(np.array([0, 1]))
    obs_a, r_a, te_a, tr_a, info_a = a.step(np.array([0, 1]))  # the reset step
    obs_b, r_b, te_b, tr_b, info_b = b.step(np.array([35, 7]))  # other actions
    assert r_a.tolist() == r_b.tolist() == [0.0, 0.0]
    assert not (te_a.any() or tr_a.any() or te_b.any() or tr_b.any())
    assert info_a["step"].tolist() == [0, 0]
    for k in OBS_KEYS:
        np.testing.assert_array_equal(obs_a[k], obs_b[k])
    assert obs_a["time"].tolist() == [[0.0], [0.0]]
    # the real episode continues identically afterwards
    oa, ra, *_ = a.step(np.array([3, 4]))
    ob, rb, *_ = b.step(np.array([3, 4]))
    np.testing.assert_array_equal(ra, rb)
    np.testing.assert_array_equal(oa["belief"], ob["belief"])


def test_matches_gymnasium_sync_vector_env():
    """Gymnasium's own SyncVectorEnv over SubSearchEnv (next-step autoreset, seeds s + i)
    is an independent reference for the native batch."""
    kw = dict(SMALL, action_mode="move")
    n = 3
    ref = gym.vector.SyncVectorEnv([lambda: SubSearchEnv(**kw) for _ in range(n)])
    venv = SubSearchVectorEnv(n, **kw)
    ro, _ = ref.reset(seed=9)
    vo, _ = venv.reset(seed=9)
    rng = np.random.default_rng(3)
    for _ in range(20):
        a = rng.integers(0, 9, n)
        ro, rr, rte, rtr, rinfo = ref.step(a)
        vo, vr, vte, vtr, vinfo = venv.step(a)
        for k in OBS_KEYS:
            np.testing.assert_allclose(vo[k], ro[k], rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(vr, rr, rtol=1e-9, atol=1e-12)
        np.testing.assert_array_equal(vte, rte)
        np.testing.assert_array_equal(vtr, rtr)
        np.testing.assert_array_equal(vinfo["target_cell"], rinfo["target_cell"])


# --------------------------------------------------------------------------- seeding
def test_seed_list_and_unseeded_reset_continue_streams():
    kw = dict(BENCH)
    venv = SubSearchVectorEnv(2, **kw)
    venv.reset(seed=[21, 5])
    a, b = SubSearchEnv(**kw), SubSearchEnv(**kw)
    a.reset(seed=21)
    b.reset(seed=5)
    eps = venv.core.episodes
    np.testing.assert_array_equal(eps[0].targets_xy, a.core.episodes[0].targets_xy)
    np.testing.assert_array_equal(eps[1].targets_xy, b.core.episodes[0].targets_xy)
    vobs, vinfo = venv.reset()  # no seed: the next episode of each stream
    oa, ia = a.reset()
    ob, ib = b.reset()
    assert_obs_row(vobs, 0, oa)
    assert_obs_row(vobs, 1, ob)
    assert_info_row(vinfo, 0, ia)
    assert_info_row(vinfo, 1, ib)
    np.testing.assert_array_equal(venv.core.episodes[1].targets_xy, b.core.episodes[0].targets_xy)
    with pytest.raises(ValueError, match="seed"):
        venv.reset(seed=[1, 2, 3])


def test_vector_same_seed_same_run_different_seed_differs():
    def run(seed):
        venv = SubSearchVectorEnv(4, **BENCH)
        venv.reset(seed=seed)
        rng = np.random.default_rng(0)
        out = []
        for _ in range(12):
            obs, r, te, tr, info = venv.step(rng.integers(0, 9, 4))
            out.append((obs["belief"].copy(), r, te, tr, info["target_cell"]))
        return out

    x, y, z = run(1), run(1), run(2)
    for u, v in zip(x, y, strict=True):
        for p, q in zip(u, v, strict=True):
            np.testing.assert_array_equal(p, q)
    assert any(not np.array_equal(u[4], w[4]) for u, w in zip(x, z, strict=True))


# --------------------------------------------------------------------------- caps, validation
def test_max_episode_steps_caps_the_episode():
    venv = SubSearchVectorEnv(2, **dict(SMALL, horizon_steps=10), action_mode="cell",
                              travel_cost=False, max_episode_steps=3)
    venv.reset(seed=0)
    flags = []
    for _ in range(4):
        _, r, te, tr, info = venv.step(np.array([35, 35]))
        flags.append((te.tolist(), tr.tolist(), info["step"].tolist()))
    assert flags[2][1] == [True, True] and flags[2][0] == [False, False]
    assert flags[1][1] == [False, False]
    assert flags[3] == ([False, False], [False, False], [0, 0])  # next-step reset


@pytest.mark.parametrize(
    "bad",
    [np.array([0, 1, 2]), np.array([[0], [1]]), np.array([0.0, 1.0]), np.array([0, 9]),
     np.array([-1, 0]), 0, [0.5, 1]],
)
def test_vector_invalid_actions(bad):
    venv = SubSearchVectorEnv(2, **SMALL)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        venv.step(bad)
    _, _, _, _, info = venv.step(np.array([0, 0]))
    assert info["step"].tolist() == [1, 1]


@pytest.mark.parametrize(
    "kwargs, names",
    [
        (dict(cel_size_m=3), ["cel_size_m"]),
        (dict(reward_mode="dense"), ["reward_mode", "dense"]),
        (dict(action_mode="teleport"), ["action_mode", "teleport"]),
        (dict(autoreset_mode="sometimes"), ["autoreset_mode", "sometimes"]),
        (dict(autoreset_mode=AutoresetMode.DISABLED), ["autoreset_mode"]),
        (dict(max_episode_steps=0), ["max_episode_steps"]),
        (dict(render_mode="human"), ["render_mode"]),
    ],
)
def test_vector_invalid_keywords(kwargs, names):
    kwargs = {"num_envs": 2, **kwargs}
    with pytest.raises(ValueError) as err:
        SubSearchVectorEnv(**kwargs)
    for name in names:
        assert name in str(err.value)


@pytest.mark.parametrize("autoreset", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_actions_not_aliased(autoreset):
    """The env neither keeps nor writes into the caller's action array (policies reuse
    their buffers)."""
    kw = dict(scenario="paper-neutral", action_mode="cell", travel_cost=False, horizon_steps=1)
    venv = SubSearchVectorEnv(2, autoreset_mode=autoreset, **kw)
    venv.reset(seed=0)
    a = np.array([0, 1])
    obs, *_ = venv.step(a)
    assert a.tolist() == [0, 1]  # a SAME_STEP reset must not write the start cell into it
    a[:] = [500, 600]  # reuse the buffer: no step was taken
    np.testing.assert_array_equal(venv._obs()["position"], obs["position"])


def test_single_env_action_not_aliased():
    env = SubSearchEnv("paper-neutral", action_mode="cell", travel_cost=False)
    env.reset(seed=0)
    a = np.array(5)
    obs, *_ = env.step(a)
    a[()] = 700
    np.testing.assert_array_equal(env._obs()["position"], obs["position"])
    env.reset()
    assert int(a) == 700


# --------------------------------------------------------------------------- make_vec, render
def test_make_vec_vector_entry_point():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        venv = gym.make_vec(ENV_ID, num_envs=3, vectorization_mode="vector_entry_point",
                            scenario="paper-neutral", action_mode="cell")
    assert isinstance(venv, SubSearchVectorEnv)
    assert venv.num_envs == 3 and venv.scenario.name == "paper-neutral"
    assert venv.single_action_space == gym.spaces.Discrete(int(np.prod(venv.scenario.grid_shape)))
    obs, info = venv.reset(seed=0)
    assert obs["belief"].shape == (3, int(np.prod(venv.scenario.grid_shape)))
    assert venv.observation_space.contains(obs)
    obs, r, te, tr, info = venv.step(venv.action_space.sample())
    assert venv.observation_space.contains(obs) and r.shape == (3,)


def test_vector_render():
    venv = SubSearchVectorEnv(2, **SMALL, render_mode="rgb_array")
    venv.reset(seed=0)
    frames = venv.render()
    assert len(frames) == 2
    for f in frames:
        assert f.dtype == np.uint8 and f.ndim == 3 and f.shape[2] == 3
    env = SubSearchEnv(**SMALL, render_mode="rgb_array")
    env.reset(seed=0)
    np.testing.assert_array_equal(frames[0], env.render())


# --------------------------------------------------------------------------- spaces, 100k steps
def _random_run(kwargs, n, steps, seed=0, sample_every=50):
    """Random actions; bounds and finiteness of every observation and reward, the full
    observation_space.contains on a sample of steps. Returns the number of steps."""
    venv = SubSearchVectorEnv(n, **kwargs)
    space = venv.observation_space
    lo_hi = {k: (venv.single_observation_space[k].low, venv.single_observation_space[k].high)
             for k in OBS_KEYS}
    obs, _ = venv.reset(seed=seed)
    assert space.contains(obs)
    rng = np.random.default_rng(seed)
    n_actions = venv.single_action_space.n
    for t in range(steps):
        obs, r, te, tr, info = venv.step(rng.integers(0, n_actions, n))
        for k in OBS_KEYS:
            o = obs[k]
            assert o.dtype == np.float32
            assert np.isfinite(o).all(), (t, k)
            lo, hi = lo_hi[k]
            assert (o >= lo).all() and (o <= hi).all(), (t, k)
        sums = obs["belief"].sum(axis=1) + obs["outside"][:, 0]  # a probability in all
        assert np.abs(sums - 1.0).max() < 1e-4, t
        assert np.isfinite(r).all() and r.dtype == np.float64
        assert te.dtype == np.bool_ and tr.dtype == np.bool_
        assert np.isfinite(info["prob_success"]).all()
        assert ((info["prob_success"] >= 0) & (info["prob_success"] <= 1 + 1e-12)).all()
        if t % sample_every == 0:
            assert space.contains(obs), t
    return n * steps


def test_observations_in_space_over_100k_random_steps():
    """64 envs x 1,600 steps of the RL default scenario (randomised episodes)."""
    assert _random_run(dict(scenario="benchmark"), 64, 1600) >= 100_000


SWEEP = [
    pytest.param(dict(scenario=p, action_mode=m), id=f"{p}-{m}")
    for p in subsearch_env.list_scenarios()
    for m in ("move", "cell")
] + [
    pytest.param(dict(scenario="paper-drift", belief_mode="particle", n_particles=200),
                 id="paper-drift-particle"),
    pytest.param(dict(scenario="benchmark", belief_mode="particle", n_particles=200,
                      action_mode="cell", reward_mode="expected"),
                 id="benchmark-particle-cell-expected"),
    pytest.param(dict(scenario="benchmark", action_mode="cell", travel_cost=False,
                      reward_mode="expected"), id="benchmark-cell-notravel-expected"),
]


@pytest.mark.parametrize("kwargs", SWEEP)
def test_observations_in_space_every_preset_short(kwargs):
    _random_run(kwargs, 16, 60, sample_every=10)


@pytest.mark.slow
@pytest.mark.skipif(os.environ.get("SUBSEARCH_FULL") != "1", reason="set SUBSEARCH_FULL=1")
@pytest.mark.parametrize("kwargs", SWEEP)
def test_observations_in_space_every_preset_100k(kwargs):
    assert _random_run(kwargs, 64, 1600, seed=1) >= 100_000


# --------------------------------------------------------------------------- num_envs
@pytest.mark.parametrize("n, name", [(0, "num_envs"), (2.5, "num_envs"), ("3", "num_envs"),
                                     (True, "num_envs")])
def test_num_envs_must_be_a_positive_integer(n, name):
    with pytest.raises(ValueError, match=name):
        SubSearchVectorEnv(n, scenario="paper-neutral")


@pytest.mark.parametrize("mode", ["next_step", "same_step"])
def test_returned_observations_are_never_written_again(mode):
    """The belief channel is handed out without a copy; later steps and autoresets must
    write elsewhere."""
    venv = SubSearchVectorEnv(3, "benchmark", autoreset_mode=AutoresetMode(
        "NextStep" if mode == "next_step" else "SameStep"), horizon_steps=3)
    kept = [venv.reset(seed=0)[0]]
    snapshots = [kept[0]["belief"].copy()]
    for t in range(8):
        obs, *_, infos = venv.step(np.full(3, t % 9))
        kept.append(obs)
        snapshots.append(obs["belief"].copy())
        if "final_obs" in infos:
            kept.append(infos["final_obs"])
            snapshots.append(infos["final_obs"]["belief"].copy())
    for o, snap in zip(kept, snapshots, strict=True):
        np.testing.assert_array_equal(o["belief"], snap)
    assert not np.array_equal(snapshots[0], snapshots[1])
