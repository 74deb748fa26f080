"""Tests of the PettingZoo face (parallel and AEC multi-sonar env, registry) and of the
parameter-sharing SB3 adapter."""

from __future__ import annotations

import os
import subprocess
import sys
import warnings
from types import SimpleNamespace

import numpy as np
import pettingzoo
import pytest
from gymnasium.utils.env_checker import data_equivalence
from pettingzoo.test import (
    api_test,
    max_cycles_test,
    parallel_api_test,
    parallel_seed_test,
    render_test,
    seed_test,
)

os.environ.setdefault("MPLBACKEND", "Agg")

from subsearch_env import SubSearchEnv, env, parallel_env  # noqa: E402
from subsearch_env import render as render_mod  # noqa: E402
from subsearch_env.multi import MultiSonarEnv, position_order  # noqa: E402
from subsearch_env.spaces import elapsed_fraction, normalised_positions  # noqa: E402

KT = [(1, 1), (1, 2), (2, 1), (2, 2), (4, 1), (4, 2)]
MULTI_ID = "subsearch/MultiSonar-v1"
#: Warnings of pettingzoo.test that are advice about our (documented) design, not errors:
#: Dict observations, and every agent acting at once in the AEC wrapper's reset.
BENIGN = (
    "Observation space for each agent probably should be",
    "Observation is not a NumPy array",
)


def check_no_api_warnings(record) -> None:
    """PettingZoo's checkers report many API violations as warnings only: fail on them."""
    bad = [str(w.message) for w in record if not str(w.message).startswith(BENIGN)]
    assert not bad, bad


def random_actions(e: MultiSonarEnv, rng: np.random.Generator) -> dict[str, int]:
    return {a: int(rng.integers(e.core.n_actions)) for a in e.agents}


def play(e: MultiSonarEnv, rng: np.random.Generator, seed=None, max_steps=1000):
    """One episode with random actions; the list of (obs, rewards, term, trunc, infos)."""
    out = [e.reset(seed=seed)]
    while e.agents and len(out) <= max_steps:
        out.append(e.step(random_actions(e, rng)))
    return out


# --------------------------------------------------------------------------- PettingZoo tests
@pytest.mark.parametrize(("K", "T"), KT)
def test_parallel_api_test(K, T):
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        parallel_api_test(parallel_env(n_sonars=K, n_targets=T), num_cycles=1000)
    check_no_api_warnings(record)


@pytest.mark.parametrize(("K", "T"), KT)
def test_parallel_seed_test(K, T):
    parallel_seed_test(lambda: parallel_env(n_sonars=K, n_targets=T))


@pytest.mark.parametrize(("K", "T"), KT)
def test_aec_api_test_and_seed_test(K, T):
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        api_test(env(n_sonars=K, n_targets=T), num_cycles=1000)
    check_no_api_warnings(record)
    seed_test(lambda: env(n_sonars=K, n_targets=T), num_cycles=100)


@pytest.mark.parametrize(("K", "T"), KT)
def test_render_test(K, T, monkeypatch):
    shown = []
    # render_mode="human" draws in a matplotlib window; record the frames instead.
    monkeypatch.setattr(render_mod, "show_frame", lambda frame, fps: shown.append(frame))
    render_test(lambda render_mode=None: env(n_sonars=K, n_targets=T, render_mode=render_mode))
    assert shown, "human mode never drew a frame"
    nx, ny = parallel_env().scenario.grid_shape
    for frame in shown:
        assert frame.dtype == np.uint8 and frame.shape[2] == 3
        assert frame.shape[0] % ny == 0 and frame.shape[1] % nx == 0


def seeded_module(K: int, T: int, seed: int) -> SimpleNamespace:
    """``parallel_env``/``env`` factories for max_cycles_test, seeded (episode stream and
    action spaces) so that the run is deterministic, with the low-q FIFISH (q ~ 0.18): the
    test requires that no team finds every target within max_cycles (it must reach the
    cap), which these seeded runs satisfy."""

    def seed_spaces(e, agents):
        for i, a in enumerate(agents):
            e.action_space(a).seed(seed + i)

    def par(**kw):
        e = parallel_env(n_sonars=K, n_targets=T, equipment="fifish-v6", **kw)
        e.reset(seed=seed)
        seed_spaces(e, e.possible_agents)
        return e

    def aec(**kw):
        e = env(n_sonars=K, n_targets=T, equipment="fifish-v6", **kw)
        e.reset(seed=seed)
        seed_spaces(e, e.possible_agents)
        return e

    return SimpleNamespace(parallel_env=par, env=aec)


@pytest.mark.parametrize(("K", "T"), KT)
def test_max_cycles_test(K, T):
    max_cycles_test(seeded_module(K, T, seed=3))


@pytest.mark.parametrize("max_cycles", [1, 5])
def test_max_cycles_truncates_every_agent_at_that_step(max_cycles):
    e = parallel_env(n_sonars=2, max_cycles=max_cycles, action_mode="cell", travel_cost=False)
    e.reset(seed=3)
    for step in range(1, max_cycles + 1):
        # the far south-west corner cells: no target there in the first steps
        _, _, term, trunc, info = e.step({"sonar_0": 0, "sonar_1": 1})
        assert info["sonar_0"]["step"] == step
        assert not any(term.values())
        assert all(trunc.values()) == (step == max_cycles)
    assert e.agents == []


@pytest.mark.parametrize("bad", [0, -1, 2.5, True, "3"])
def test_max_cycles_validation(bad):
    with pytest.raises(ValueError, match="max_cycles"):
        parallel_env(max_cycles=bad)


def test_state_is_in_state_space():
    e = parallel_env(n_sonars=3)
    e.reset(seed=0)
    s = e.state()
    assert e.state_space.contains(s)
    c = e.core
    np.testing.assert_array_equal(s[: c.n_cells], c.belief[0].astype(np.float32))
    np.testing.assert_array_equal(s[c.n_cells : -1], normalised_positions(c)[0].ravel())


# --------------------------------------------------------------------------- registry
def test_registry_make_parallel_and_aec():
    par = pettingzoo.make("parallel", MULTI_ID, n_sonars=3, n_targets=2)
    assert isinstance(par, MultiSonarEnv)
    assert par.possible_agents == ["sonar_0", "sonar_1", "sonar_2"] and par.n_targets == 2
    aec = pettingzoo.make("aec", MULTI_ID, max_cycles=2)
    assert isinstance(aec, pettingzoo.AECEnv) and isinstance(aec.unwrapped, MultiSonarEnv)
    assert aec.unwrapped.max_cycles == 2
    default = pettingzoo.make("parallel", MULTI_ID)
    assert default.possible_agents == ["sonar_0", "sonar_1"]


def test_registration_without_prior_pettingzoo_import_and_no_torch():
    code = (
        "import sys, subsearch_env, pettingzoo;"
        "e = pettingzoo.make('parallel', 'subsearch/MultiSonar-v1');"
        "assert 'torch' not in sys.modules and 'stable_baselines3' not in sys.modules;"
        "assert callable(subsearch_env.env) and callable(subsearch_env.parallel_env);"
        "print(type(e).__name__)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "MultiSonarEnv"


# --------------------------------------------------------------------------- single-env parity
@pytest.mark.parametrize("overrides", [{}, {"belief_mode": "particle", "n_particles": 300}])
@pytest.mark.parametrize("seed", [0, 7])
def test_one_sonar_one_target_reproduces_the_single_env(seed, overrides):
    single = SubSearchEnv(**overrides)
    multi = parallel_env(n_sonars=1, n_targets=1, **overrides)
    rng = np.random.default_rng(seed)
    for episode in range(3):  # a seeded episode, then the stream continues unseeded
        s = seed if episode == 0 else None
        obs1, info1 = single.reset(seed=s)
        obs_m, info_m = multi.reset(seed=s)
        done, n = False, 0
        while True:
            o = obs_m["sonar_0"]
            np.testing.assert_array_equal(o["belief"], obs1["belief"])
            np.testing.assert_array_equal(o["position"], obs1["position"][None])
            np.testing.assert_array_equal(o["time"], obs1["time"])
            assert set(info1) <= set(info_m["sonar_0"])
            assert data_equivalence({k: info_m["sonar_0"][k] for k in info1}, info1)
            if done:
                break
            a = int(rng.integers(9))
            obs1, r1, te1, tr1, info1 = single.step(a)
            obs_m, rm, tem, trm, info_m = multi.step({"sonar_0": a})
            assert rm["sonar_0"] == r1 and tem["sonar_0"] == te1 and trm["sonar_0"] == tr1
            done = te1 or tr1
            n += 1
        assert multi.agents == [] and n >= 1


def test_full_episodes_are_deterministic_per_seed():
    def make():
        return parallel_env(n_sonars=4, n_targets=2, equipment="fifish-v6")

    runs = [play(make(), np.random.default_rng(5), seed=11) for _ in range(2)]
    assert len(runs[0]) == len(runs[1]) > 2
    assert data_equivalence(runs[0], runs[1])
    other = play(make(), np.random.default_rng(5), seed=12)
    assert not data_equivalence(runs[0][0], other[0])


# --------------------------------------------------------------------------- joint Bayes update
# The Poisson belief: every cell holds mass, so the ratios below are defined everywhere.
BAYES = dict(action_mode="cell", travel_cost=False, belief_mode="poisson", poisson_form="paper")


def beliefs_after(cells: list[int], seed: int, equipment: str = "fifish-v6"):
    """Belief (float64) after one step of a fresh team, sonar k searching ``cells[k]``."""
    e = parallel_env(n_sonars=len(cells), equipment=equipment, **BAYES)
    e.reset(seed=seed)
    _, _, _, _, info = e.step(dict(zip(e.possible_agents, cells, strict=True)))
    assert info["sonar_0"]["n_found"] == 0  # the tests below need an unsuccessful step
    assert (e.core.sonar_cell[0] == cells).all()
    return e.core.belief[0].copy(), float(e.core.q[0])


def likely_cells(seed: int) -> tuple[int, int]:
    """The most probable cell of the first step's prior and its east neighbour (a dry run
    whose look is at a far corner, so that the belief there is the prior)."""
    e = parallel_env(n_sonars=1, **BAYES)
    e.reset(seed=seed)
    e.step({"sonar_0": 0})
    c = int(np.argmax(e.core.belief[0]))
    assert c % e.core.nx < e.core.nx - 1
    return c, c + 1


@pytest.mark.parametrize("seed", [1, 2])
def test_two_sonars_on_one_cell_are_two_looks(seed):
    c, _ = likely_cells(seed)
    one, q = beliefs_after([c], seed)
    two, _ = beliefs_after([c, c], seed)
    assert 0.05 < q < 0.95  # fifish: a look that leaves mass behind
    ratio = two / one  # same episode, same prior: only the extra look differs
    others = np.delete(ratio, c)
    assert one[c] > 1e-3 and np.allclose(others, others[0], rtol=1e-5)
    # one look leaves (1 - q), two looks (1 - q)^2: the second look's factor is (1 - q)
    assert ratio[c] / others[0] == pytest.approx(1.0 - q, rel=1e-5)


@pytest.mark.parametrize("seed", [1, 2])
def test_two_sonars_on_two_cells_update_both(seed):
    c, d = likely_cells(seed)
    one, q = beliefs_after([c], seed)
    split, _ = beliefs_after([c, d], seed)
    ratio = split / one
    rest = np.delete(ratio, [c, d])
    assert one[d] > 1e-3 and np.allclose(rest, rest[0], rtol=1e-5)
    assert ratio[c] / rest[0] == pytest.approx(1.0, rel=1e-5)  # looked at once in both
    assert ratio[d] / rest[0] == pytest.approx(1.0 - q, rel=1e-5)  # the second sonar's look


# --------------------------------------------------------------------------- agents, equipment
def test_observation_positions_own_first_then_the_others():
    e = parallel_env(n_sonars=3, action_mode="cell", travel_cost=False)
    e.reset(seed=0)
    cells = [5, 40, 77]
    obs, *_ = e.step(dict(zip(e.possible_agents, cells, strict=True)))
    nx, ny = e.core.nx, e.core.ny
    xy = np.array([[(c % nx + 0.5) / nx, (c // nx + 0.5) / ny] for c in cells], np.float32)
    np.testing.assert_array_equal(obs["sonar_0"]["position"], xy[[0, 1, 2]])
    np.testing.assert_array_equal(obs["sonar_1"]["position"], xy[[1, 0, 2]])
    np.testing.assert_array_equal(obs["sonar_2"]["position"], xy[[2, 0, 1]])
    np.testing.assert_array_equal(
        obs["sonar_2"]["position"], normalised_positions(e.core)[0][position_order(3)[2]]
    )
    np.testing.assert_array_equal(obs["sonar_1"]["time"], elapsed_fraction(e.core)[0])
    for a in e.possible_agents:
        assert e.observation_space(a).contains(obs[a])
    obs["sonar_0"]["belief"][:] = 0  # each agent's arrays are its own
    assert obs["sonar_1"]["belief"].sum() == pytest.approx(1.0, abs=1e-5)


def test_each_agent_pays_its_own_equipment_cost_and_shares_the_detection_reward():
    kit = ["sk150", "fifish-v6", "remus"]
    e = parallel_env(n_sonars=3, equipment=kit)
    assert e.core.equipment == tuple(kit)
    cost = e.core.cost_per_step
    assert len(set(cost.tolist())) == 3  # three different platform costs
    e.reset(seed=4)
    total = np.zeros(3)
    while e.agents:
        _, rew, *_, info = e.step({a: 0 for a in e.agents})
        r = np.array([rew[a] for a in e.possible_agents])
        # move mode: every step lasts t_i, so each agent is charged exactly its cost_per_step
        np.testing.assert_allclose(r + cost, r[0] + cost[0], atol=1e-12)  # shared part equal
        total += cost
        np.testing.assert_allclose([info[a]["cost"] for a in e.possible_agents], total)
    one = parallel_env(n_sonars=3, equipment="remus")
    assert one.core.equipment == ("remus",) * 3


@pytest.mark.parametrize(
    "equipment", [["sk150"], ["sk150", "divers"], ["sk150", "nope"], "deep-diving-boat"]
)
def test_equipment_validation(equipment):
    with pytest.raises(ValueError, match="equipment"):
        parallel_env(n_sonars=2, equipment=equipment)


def test_step_validation_and_agents_leave_at_the_end():
    # Searching the far south-west corner: no target there in the first steps.
    e = parallel_env(n_sonars=2, max_cycles=2, action_mode="cell", travel_cost=False)
    with pytest.raises(RuntimeError, match="reset"):
        e.step({"sonar_0": 0, "sonar_1": 0})
    e.reset(seed=0)
    with pytest.raises(ValueError, match="sonar_1"):
        e.step({"sonar_0": 0})
    with pytest.raises(ValueError, match="unknown agents"):
        e.step({"sonar_0": 0, "sonar_1": 0, "sonar_9": 0})
    with pytest.raises(ValueError, match="outside the allowed range"):
        e.step({"sonar_0": 0, "sonar_1": e.core.n_cells})
    with pytest.raises(ValueError, match="integer"):
        e.step({"sonar_0": 0, "sonar_1": None})
    with pytest.raises(ValueError, match="dict"):
        e.step([0, 1])
    _, _, term, trunc, _ = e.step({"sonar_0": np.int32(1), "sonar_1": 0})
    assert e.agents == ["sonar_0", "sonar_1"] and not any(term.values())
    _, _, term, trunc, _ = e.step({"sonar_0": 0, "sonar_1": 1})
    assert e.agents == [] and all(trunc.values()) and not any(term.values())
    with pytest.raises(RuntimeError, match="reset"):
        e.step({"sonar_0": 0, "sonar_1": 0})


def test_constructor_validation():
    with pytest.raises(ValueError, match="n_sonars"):
        parallel_env(n_sonars=0)
    with pytest.raises(ValueError, match="n_targets"):
        parallel_env(n_targets=0)
    with pytest.raises(ValueError, match="render_mode"):
        parallel_env(render_mode="ansi")
    with pytest.raises(ValueError, match="target_channels"):
        parallel_env(target_channels="yes")
    with pytest.raises(ValueError, match="action_mode"):
        parallel_env(action_mode="teleport")


def test_action_mask_marks_moves_that_stay_on_the_grid():
    m = parallel_env(n_sonars=2)
    m.reset(seed=0)
    m.core.sonar_cell[0] = [0, m.core.n_cells - 1]  # SW and NE corners
    info = m._infos()
    # moves: 0 stay, 1 N, 2 NE, 3 E, 4 SE, 5 S, 6 SW, 7 W, 8 NW
    np.testing.assert_array_equal(info["sonar_0"]["action_mask"], [1, 1, 1, 1, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(info["sonar_1"]["action_mask"], [1, 0, 0, 0, 0, 1, 1, 1, 0])


# --------------------------------------------------------------------------- multiple targets
def next_target_cells(e: MultiSonarEnv) -> np.ndarray:
    """Oracle (evaluation only): each target's cell at the end of the next step."""
    c = e.core
    xy = c.episodes[0].targets_xy[:, int(c.steps[0]) + 2]  # times: 0, t0, t0 + t_i, ...
    return c.grid.label(xy[:, 0], xy[:, 1])


def oracle_env(K: int, T: int, **kw) -> MultiSonarEnv:
    e = parallel_env(
        n_sonars=K, n_targets=T, action_mode="cell", travel_cost=False,
        detection_model="definite", **kw,
    )
    e.reset(seed=21)
    return e


def test_each_target_has_its_own_draw():
    e = oracle_env(1, 3)
    xy = e.core.episodes[0].targets_xy
    assert xy.shape[0] == 3
    assert not np.allclose(xy[0, -1], xy[1, -1]) and not np.allclose(xy[1, -1], xy[2, -1])


def test_reward_per_target_and_the_episode_ends_when_all_are_found():
    e = oracle_env(1, 2)
    s = e.scenario
    cells = next_target_cells(e)
    assert (cells >= 0).all()
    _, rew, term, _, info = e.step({"sonar_0": int(cells[0])})
    value = s.detection_reward * (1 - (info["sonar_0"]["elapsed_s"] - s.t0_s) /
                                  (s.horizon_s - s.t0_s))
    assert info["sonar_0"]["n_found"] == 1 and not term["sonar_0"] and e.agents
    assert rew["sonar_0"] == pytest.approx(value - e.core.cost_per_step[0])
    cells = next_target_cells(e)
    _, rew, term, trunc, info = e.step({"sonar_0": int(cells[1])})
    assert info["sonar_0"]["n_found"] == 2 and info["sonar_0"]["detected"]
    assert term["sonar_0"] and not trunc["sonar_0"] and e.agents == []
    np.testing.assert_array_equal(info["sonar_0"]["found"], [True, True])


def test_two_targets_found_in_one_step_pay_twice():
    e = oracle_env(2, 2)
    s = e.scenario
    cells = next_target_cells(e)
    _, rew, term, _, info = e.step(dict(zip(e.possible_agents, cells.tolist(), strict=True)))
    value = s.detection_reward * (1 - (info["sonar_0"]["elapsed_s"] - s.t0_s) /
                                  (s.horizon_s - s.t0_s))
    assert term["sonar_0"] and term["sonar_1"]
    for k, a in enumerate(e.possible_agents):
        assert rew[a] == pytest.approx(2 * value - e.core.cost_per_step[k])


def test_combined_belief_and_target_channels():
    e = oracle_env(1, 2, target_channels=True, belief_mode="particle", n_particles=400)
    obs, _ = e.reset(seed=21)
    o = obs["sonar_0"]
    assert o["target_belief"].shape == (2, e.core.n_cells)
    assert e.observation_space("sonar_0").contains(o)
    assert not np.allclose(o["target_belief"][0], o["target_belief"][1])  # own filters
    np.testing.assert_allclose(o["belief"], o["target_belief"].mean(axis=0), atol=1e-6)
    cells = next_target_cells(e)
    obs, _, _, _, info = e.step({"sonar_0": int(cells[0])})
    o = obs["sonar_0"]
    assert info["sonar_0"]["found"].tolist() == [True, False]
    assert (o["target_belief"][0] == 0).all()  # found: its channel is cleared
    np.testing.assert_allclose(o["belief"], o["target_belief"][1], atol=1e-6)
    assert "target_belief" not in parallel_env().observation_space("sonar_0").spaces


# --------------------------------------------------------------------------- SB3 adapter
def test_agent_index_adds_a_one_hot_and_changes_no_episode():
    """``agent_index=True``: each agent sees the one-hot of its own index (so one shared
    policy can tell sonars in one cell apart); every other key and every step are as
    without it; the PettingZoo API test passes with it."""
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        parallel_api_test(parallel_env(n_sonars=3, agent_index=True), num_cycles=100)
    check_no_api_warnings(record)
    with_, without = parallel_env(n_sonars=3, agent_index=True), parallel_env(n_sonars=3)
    a, b = play(with_, np.random.default_rng(1), seed=4), play(without, np.random.default_rng(1),
                                                                seed=4)
    assert len(a) == len(b)
    for (oa, *_), (ob, *_) in zip(a, b, strict=True):
        for k, agent in enumerate(with_.possible_agents):
            np.testing.assert_array_equal(oa[agent]["agent"], np.eye(3, dtype=np.float32)[k])
            assert with_.observation_space(agent).contains(oa[agent])
            assert set(oa[agent]) - set(ob[agent]) == {"agent"}
            for key in ob[agent]:
                np.testing.assert_array_equal(oa[agent][key], ob[agent][key])
    with pytest.raises(ValueError, match="agent_index"):
        parallel_env(agent_index=1)


def test_last_moves_shows_every_sonars_step_and_changes_no_episode():
    """``last_moves=True``: each agent sees every sonar's displacement over the last step,
    in cells and in ``position``'s row order (0 at the start), which is what its positions
    before and after the step give; every other key and every step are as without it; the
    PettingZoo API test passes with it."""
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        parallel_api_test(parallel_env(n_sonars=3, last_moves=True), num_cycles=100)
    check_no_api_warnings(record)
    with_ = parallel_env(n_sonars=3, last_moves=True, agent_index=True)
    without = parallel_env(n_sonars=3, agent_index=True)
    a = play(with_, np.random.default_rng(2), seed=5)
    b = play(without, np.random.default_rng(2), seed=5)
    assert len(a) == len(b) > 2
    grid = np.array([with_.core.nx, with_.core.ny])
    moved = 0
    for t, ((oa, *_), (ob, *_)) in enumerate(zip(a, b, strict=True)):
        for agent in with_.possible_agents:
            got = oa[agent]["last_move"]
            assert with_.observation_space(agent).contains(oa[agent])
            assert set(oa[agent]) - set(ob[agent]) == {"last_move"}
            for key in ob[agent]:
                np.testing.assert_array_equal(oa[agent][key], ob[agent][key])
            if t == 0:
                np.testing.assert_array_equal(got, np.zeros((3, 2), np.float32))
            else:
                step = (oa[agent]["position"] - a[t - 1][0][agent]["position"]) * grid
                np.testing.assert_allclose(got, step, atol=1e-4)
                assert set(np.unique(got)) <= {-1.0, 0.0, 1.0}
                moved += int(np.abs(got).sum() > 0)
    assert moved > 0
    with pytest.raises(ValueError, match="last_moves"):
        parallel_env(last_moves="yes")


def test_parameter_sharing_vecenv_matches_the_parallel_env():
    pytest.importorskip("stable_baselines3")
    from subsearch_env.sb3_multi import ParameterSharingVecEnv

    K, teams, seed = 2, 3, 100
    venv = ParameterSharingVecEnv(n_teams=teams, n_sonars=K, n_targets=2, agent_index=True,
                                  last_moves=True)
    assert venv.num_envs == teams * K
    venv.seed(seed)
    obs = venv.reset()
    assert "agent" in obs
    refs = [parallel_env(n_sonars=K, n_targets=2, agent_index=True, last_moves=True)
            for _ in range(teams)]
    ref_obs = [r.reset(seed=seed + b * K)[0] for b, r in enumerate(refs)]
    rng = np.random.default_rng(0)
    ended = 0
    for _ in range(150):
        for b in range(teams):
            for k, a in enumerate(refs[b].possible_agents):
                for key in obs:
                    np.testing.assert_array_equal(obs[key][b * K + k], ref_obs[b][a][key])
        actions = rng.integers(0, 9, venv.num_envs)
        obs, rew, dones, infos = venv.step(actions)
        for b, r in enumerate(refs):
            o, rr, te, tr, _ = r.step(
                {a: int(actions[b * K + k]) for k, a in enumerate(r.possible_agents)}
            )
            for k, a in enumerate(r.possible_agents):
                i = b * K + k
                assert rew[i] == np.float32(rr[a]) and dones[i] == (te[a] or tr[a])
                if dones[i]:
                    term_obs = infos[i]["terminal_observation"]
                    for key in term_obs:
                        np.testing.assert_array_equal(term_obs[key], o[a][key])
                    assert infos[i]["TimeLimit.truncated"] == (tr[a] and not te[a])
            if not r.agents:
                ended += 1
                o, _ = r.reset()
            ref_obs[b] = o
    assert ended >= teams  # every team went through at least one episode end


def test_ppo_smoke_on_the_parameter_sharing_vecenv():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor

    from subsearch_env.sb3_multi import ParameterSharingVecEnv

    venv = VecMonitor(ParameterSharingVecEnv(n_teams=2, n_sonars=2, reward_mode="expected"))
    model = PPO(
        "MultiInputPolicy", venv, n_steps=256, batch_size=256, n_epochs=1, seed=0, device="cpu",
        policy_kwargs={"net_arch": [32]},
    )
    model.learn(3072)
    assert model.num_timesteps >= 3072
    obs = venv.reset()
    actions, _ = model.predict(obs, deterministic=True)
    assert actions.shape == (4,)
    assert len(model.ep_info_buffer) > 0  # episodes ended and were counted
    masks = venv.env_method("action_masks")
    assert len(masks) == 4 and masks[0].shape == (9,)
