"""Tests of the Gymnasium face: SubSearchEnv, its registration, checks, determinism,
validation, rendering, info, rewards and episode ends."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from conftest import STATIONARY, cost_ref, koopman_q, prior_ref
from gymnasium.utils.env_checker import check_env

import subsearch_env
from subsearch_env import SubSearchEnv
from subsearch_env.render import CELL_PX, SONAR_COLOURS

ENV_ID = "subsearch/SubSearch-v1"
PRESETS = subsearch_env.list_scenarios()
MODES = ("move", "cell")
OBS_KEYS = {"belief", "position", "time", "outside"}
INFO_KEYS = {
    "elapsed_s",
    "step",
    "prob_success",
    "cost",
    "detected",
    "n_found",
    "off_grid",
    "target_cell",
}


def lkp_cell(scn) -> tuple[int, int]:
    """(ix, iy) of the last known position, computed here from eq 1."""
    x, y, _ = scn.initial_position_m
    g = scn.cell_size_m
    return min(int(x // g), scn.grid_shape[0] - 1), min(int(y // g), scn.grid_shape[1] - 1)


def far_cell(scn, ix: int, iy: int) -> int:
    """The grid corner farthest from cell (ix, iy), as a flat label."""
    nx, ny = scn.grid_shape
    fx = 0 if ix >= nx / 2 else nx - 1
    fy = 0 if iy >= ny / 2 else ny - 1
    return fx + nx * fy


# --------------------------------------------------------------------------- checkers
def test_presets_are_the_documented_ones():
    assert {"paper-neutral", "paper-drift", "paper-sinking", "benchmark"} <= set(PRESETS)


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("preset", PRESETS)
def test_gymnasium_check_env(preset, mode):
    """check_env on the raw env made through gym.make (so the render modes are checked
    too, from its spec), with every warning an error."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = gym.make(ENV_ID, scenario=preset, action_mode=mode, render_mode="rgb_array")
        check_env(env.unwrapped)
        env.close()


def test_gymnasium_check_env_particle_belief():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = gym.make(
            ENV_ID,
            scenario="paper-drift",
            belief_mode="particle",
            n_particles=300,
            render_mode="rgb_array",
        )
        check_env(env.unwrapped)


def test_gymnasium_check_env_cell_mode_without_travel_cost():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(SubSearchEnv("benchmark", action_mode="cell", travel_cost=False),
                  skip_render_check=True)


# --------------------------------------------------------------------------- registration
def test_make_works_in_a_fresh_process_without_prior_import():
    code = (
        "import sys, gymnasium as gym\n"
        "assert 'subsearch_env' not in sys.modules\n"
        f"env = gym.make('subsearch_env:{ENV_ID}', scenario='paper-neutral')\n"
        "obs, info = env.reset(seed=0)\n"
        "obs, r, te, tr, info = env.step(env.action_space.sample())\n"
        "print(type(env.unwrapped).__name__, sorted(obs), info['step'])\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == [
        "SubSearchEnv", "['belief',", "'outside',", "'position',", "'time']", "1"
    ]


def test_registered_spec():
    spec = gym.spec(ENV_ID)
    assert spec.entry_point == "subsearch_env.gym_env:SubSearchEnv"
    assert spec.vector_entry_point == "subsearch_env.vector:SubSearchVectorEnv"
    assert spec.max_episode_steps == subsearch_env.load_scenario("benchmark").horizon_steps
    env = gym.make(ENV_ID)
    assert isinstance(env.unwrapped, SubSearchEnv)
    assert env.unwrapped.scenario.name == "benchmark"  # the RL default


def test_make_passes_overrides_and_truncates_at_the_scenario_horizon():
    env = gym.make(ENV_ID, scenario="paper-neutral", action_mode="cell", travel_cost=False,
                   horizon_steps=4)
    env.reset(seed=0)
    scn = env.unwrapped.scenario
    away = far_cell(scn, *lkp_cell(scn))
    flags = [env.step(away)[2:4] for _ in range(4)]
    assert flags == [(False, False)] * 3 + [(False, True)]


# --------------------------------------------------------------------------- determinism
DIGEST_SRC = r'''
import hashlib, json
import numpy as np
from subsearch_env import SubSearchEnv


def episode_digest(seed, n_episodes, kwargs):
    """sha256 of every observation, reward, flag and info of n_episodes episodes."""
    env = SubSearchEnv(**kwargs)
    rng = np.random.default_rng(12345)
    h = hashlib.sha256()

    def feed(obs, info, *rest):
        for k in sorted(obs):
            h.update(k.encode())
            h.update(np.ascontiguousarray(obs[k]).tobytes())
        info = {k: np.asarray(v).tolist() for k, v in info.items()}
        h.update(json.dumps(info, sort_keys=True).encode())
        h.update(repr(rest).encode())

    feed(*env.reset(seed=seed))
    for ep in range(n_episodes):
        if ep:
            feed(*env.reset())
        done = False
        while not done:
            obs, r, te, tr, info = env.step(int(rng.integers(env.action_space.n)))
            feed(obs, info, r, te, tr)
            done = te or tr
    return h.hexdigest()
'''

DIGEST_CASES = [
    dict(scenario="benchmark", horizon_steps=12),
    dict(scenario="paper-drift", belief_mode="particle", n_particles=200, action_mode="cell"),
]


def _digest(seed, n_episodes, kwargs):
    ns: dict = {}
    exec(DIGEST_SRC, ns)
    return ns["episode_digest"](seed, n_episodes, kwargs)


@pytest.mark.parametrize("kwargs", DIGEST_CASES, ids=["benchmark", "particle-cell"])
def test_same_seed_same_episodes_across_processes(kwargs):
    here = _digest(7, 2, kwargs)
    assert _digest(7, 2, kwargs) == here
    assert _digest(8, 2, kwargs) != here
    code = DIGEST_SRC + f"\nprint(episode_digest(7, 2, {json.dumps(kwargs)}))\n"
    env = {**os.environ, "PYTHONHASHSEED": "12345"}  # also a different str-hash salt
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=env,
        check=False,
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == here


def _record(obs, *rest):
    return {k: v.copy() for k, v in obs.items()}, rest


def _assert_same(a, b):
    (obs_a, rest_a), (obs_b, rest_b) = a, b
    for k in OBS_KEYS:
        np.testing.assert_array_equal(obs_a[k], obs_b[k])
    assert len(rest_a) == len(rest_b)
    for x, y in zip(rest_a, rest_b, strict=True):
        if isinstance(x, dict):
            assert x.keys() == y.keys()
            for k in x:
                np.testing.assert_array_equal(x[k], y[k], err_msg=k)
        else:
            assert x == y


@pytest.mark.parametrize("belief_mode", ["poisson", "particle"])
def test_two_instances_same_seed_interleaved(belief_mode):
    """Two envs in one process, stepped alternately: no shared state leaks between them."""
    kw = dict(scenario="benchmark", belief_mode=belief_mode, n_particles=200, horizon_steps=8)
    a, b = SubSearchEnv(**kw), SubSearchEnv(**kw)
    _assert_same(_record(*a.reset(seed=3)), _record(*b.reset(seed=3)))
    rng = np.random.default_rng(0)
    for _ in range(20):
        act = int(rng.integers(9))
        ra, rb = _record(*a.step(act)), _record(*b.step(act))
        _assert_same(ra, rb)
        if ra[1][1] or ra[1][2]:
            _assert_same(_record(*a.reset()), _record(*b.reset()))


def _target_path(seed, scn_kw):
    """True target cells over one episode of searching a far corner (never finding it)."""
    env = SubSearchEnv(**scn_kw, action_mode="cell", travel_cost=False)
    _, info = env.reset(seed=seed)
    away = far_cell(env.scenario, *lkp_cell(env.scenario))
    path, done = [info["target_cell"]], False
    while not done:
        _, _, te, tr, info = env.step(away)
        path.append(info["target_cell"])
        done = te or tr
    return tuple(path)


@pytest.mark.parametrize("preset", ["paper-neutral", "benchmark"])
def test_different_seeds_different_targets(preset):
    paths = [_target_path(s, dict(scenario=preset, horizon_steps=10)) for s in range(4)]
    assert len(set(paths)) == 4
    assert _target_path(2, dict(scenario=preset, horizon_steps=10)) == paths[2]


def test_observation_does_not_depend_on_the_target():
    """Fixed scenario, Poisson belief: the first observation is the same for every seed
    although the targets differ (the target is hidden)."""
    env = SubSearchEnv("paper-neutral")
    obs0, info0 = env.reset(seed=0)
    for seed in (1, 2, 3):
        obs, info = env.reset(seed=seed)
        for k in OBS_KEYS:
            np.testing.assert_array_equal(obs[k], obs0[k])
    assert len({_target_path(s, dict(scenario="paper-neutral")) for s in range(4)}) == 4


def test_reset_without_seed_continues_the_stream():
    a, b = SubSearchEnv("benchmark"), SubSearchEnv("benchmark")
    a.reset(seed=11)
    b.reset(seed=11)
    first = a.core.episodes[0].targets_xy.copy()
    a.reset()
    b.reset()
    np.testing.assert_array_equal(a.core.episodes[0].targets_xy, b.core.episodes[0].targets_xy)
    assert not np.array_equal(a.core.episodes[0].targets_xy, first)
    a.reset(seed=11)  # a new seed restarts the stream
    np.testing.assert_array_equal(a.core.episodes[0].targets_xy, first)


# --------------------------------------------------------------------------- validation
@pytest.mark.parametrize(
    "mode, bad",
    [
        ("move", -1),
        ("move", 9),
        ("move", np.int64(9)),
        ("move", 1.0),
        ("move", np.float32(2.0)),
        ("move", np.array([1])),
        ("move", np.array([[1]])),
        ("move", [1, 2]),
        ("move", "1"),
        ("move", None),
        ("cell", -1),
        ("cell", "n_cells"),
        ("cell", 3.0),
        ("cell", np.array([3, 4])),
    ],
)
def test_invalid_action_raises_value_error(mode, bad):
    env = SubSearchEnv("paper-neutral", action_mode=mode)
    env.reset(seed=0)
    if isinstance(bad, str) and bad == "n_cells":
        bad = env.action_space.n
    with pytest.raises(ValueError, match="action"):
        env.step(bad)
    # the env is untouched and still usable
    _, _, _, _, info = env.step(0)
    assert info["step"] == 1


def test_valid_numpy_integer_actions_are_accepted():
    env = SubSearchEnv("paper-neutral")
    env.reset(seed=0)
    for a in (np.int64(3), np.int32(3), np.uint8(3), np.array(3)):
        env.step(a)
    env = SubSearchEnv("paper-neutral", action_mode="cell")
    env.reset(seed=0)
    env.step(env.action_space.n - 1)


def test_step_before_reset_raises():
    with pytest.raises(RuntimeError, match="reset"):
        SubSearchEnv("paper-neutral").step(0)


@pytest.mark.parametrize(
    "kwargs, names",
    [
        (dict(cel_size_m=3), ["cel_size_m"]),
        (dict(reward_mode="dense"), ["reward_mode", "dense"]),
        (dict(action_mode="teleport"), ["action_mode", "teleport"]),
        (dict(belief_mode="kalman"), ["belief_mode", "kalman"]),
        (dict(detection_model="perfect"), ["detection_model", "perfect"]),
        (dict(cell_size_m=-3.0), ["cell_size_m", "-3"]),
        (dict(horizon_steps=0), ["horizon_steps"]),
        (dict(scenario="atlantis"), ["atlantis"]),
        (dict(render_mode="ascii"), ["render_mode", "ascii"]),
        (dict(travel_cost="no"), ["travel_cost"]),
        (dict(equipment=["nope"]), ["equipment", "nope"]),
        (dict(equipment=["divers"]), ["equipment", "divers"]),  # rescue, cannot search
        (dict(equipment=["sk150", "sk150"]), ["equipment"]),  # one sonar
        (dict(n_targets=0), ["n_targets"]),
    ],
)
def test_invalid_keyword_raises_value_error_naming_it(kwargs, names):
    with pytest.raises(ValueError) as err:
        SubSearchEnv(**kwargs)
    for name in names:
        assert name in str(err.value)


# --------------------------------------------------------------------------- observation, info
def test_observation_and_info_contents():
    env = SubSearchEnv("paper-neutral")
    scn = env.scenario
    nx, ny = scn.grid_shape
    obs, info = env.reset(seed=0)
    assert set(obs) == OBS_KEYS  # in particular no target_cell
    assert set(info) == INFO_KEYS | {"action_mask"}
    for k in OBS_KEYS:
        assert obs[k].dtype == np.float32
    assert obs["belief"].shape == (nx * ny,)
    assert obs["belief"].sum() == pytest.approx(1.0, abs=1e-5)
    ix, iy = lkp_cell(scn)
    np.testing.assert_allclose(obs["position"], [(ix + 0.5) / nx, (iy + 0.5) / ny], rtol=1e-6)
    assert obs["time"].tolist() == [0.0]
    assert info["elapsed_s"] == scn.t0_s and info["step"] == 0
    assert info["cost"] == 0.0 and info["prob_success"] == 0.0
    assert info["detected"] is False and info["n_found"] == 0 and info["off_grid"] is False
    assert isinstance(info["target_cell"], int) and -1 <= info["target_cell"] < nx * ny
    assert info["action_mask"].shape == (9,) and info["action_mask"].dtype == np.int8
    obs, r, te, tr, info = env.step(3)
    assert isinstance(r, float) and type(te) is bool and type(tr) is bool
    assert info["step"] == 1 and info["elapsed_s"] == scn.t0_s + scn.step_s
    assert obs["time"][0] == pytest.approx(1.0 / scn.horizon_steps, rel=1e-6)
    assert isinstance(info["elapsed_s"], float) and isinstance(info["step"], int)
    assert isinstance(info["n_found"], int)

    cell = SubSearchEnv("paper-neutral", action_mode="cell")
    assert cell.action_space.n == nx * ny
    _, info = cell.reset(seed=0)
    assert set(info) == INFO_KEYS


def test_moves_follow_the_documented_table():
    env = SubSearchEnv("paper-neutral", perturbation_speed_ms=(0.0, 0.0))
    nx, ny = env.scenario.grid_shape
    expected = {1: (0, 1), 2: (1, 1), 3: (1, 0), 4: (1, -1), 5: (0, -1), 6: (-1, -1),
                7: (-1, 0), 8: (-1, 1), 0: (0, 0)}
    for action, (dx, dy) in expected.items():
        obs, _ = env.reset(seed=0)
        before = obs["position"].copy()
        obs, *_ = env.step(action)
        np.testing.assert_allclose(obs["position"] - before, [dx / nx, dy / ny], atol=1e-6)


def test_move_off_the_grid_keeps_the_sonar_in_place():
    env = SubSearchEnv("paper-neutral", initial_position_m=(100.0, 100.0, -1000.0))
    nx, ny = env.scenario.grid_shape
    obs, info = env.reset(seed=0)
    corner = [0.5 / nx, 0.5 / ny]
    np.testing.assert_allclose(obs["position"], corner, rtol=1e-6)
    # at the south-west corner only stay, N, NE and E stay on the grid
    assert info["action_mask"].tolist() == [1, 1, 1, 1, 0, 0, 0, 0, 0]
    for action in (5, 6, 7, 4, 8):
        obs, _, te, _, info = env.step(action)
        assert te is False  # (this seed's target has left the corner cell)
        assert info["off_grid"] is True
        np.testing.assert_allclose(obs["position"], corner, rtol=1e-6)
    obs, _, te, _, info = env.step(3)
    assert info["off_grid"] is False
    np.testing.assert_allclose(obs["position"], [1.5 / nx, 0.5 / ny], rtol=1e-6)
    assert info["action_mask"].tolist() == [1, 1, 1, 1, 0, 0, 0, 1, 1]


# --------------------------------------------------------------------------- episode end
def test_episode_truncates_at_the_horizon():
    env = SubSearchEnv(**STATIONARY, action_mode="cell", travel_cost=False)
    scn = env.scenario
    _, info = env.reset(seed=0)
    away = far_cell(scn, *lkp_cell(scn))
    assert info["target_cell"] != away
    for k in range(1, scn.horizon_steps + 1):
        obs, r, te, tr, info = env.step(away)
        assert te is False
        assert tr is (k == scn.horizon_steps)
        assert r == pytest.approx(-scn.cost_weight * cost_ref("sk150"), rel=1e-9)
    assert info["elapsed_s"] == pytest.approx(scn.horizon_s)
    assert obs["time"][0] == 1.0
    assert info["cost"] == pytest.approx(scn.horizon_steps * scn.cost_weight * cost_ref("sk150"))


def _travel_episode(jump_after: int):
    """Cell mode with travel: go to the far corner, stay ``jump_after`` steps, then jump
    back to the (stationary) target's cell."""
    env = SubSearchEnv(**STATIONARY, action_mode="cell")
    scn = env.scenario
    _, info = env.reset(seed=0)
    target = info["target_cell"]
    away = far_cell(scn, *lkp_cell(scn))
    log = [env.step(away)]
    for _ in range(jump_after):
        log.append(env.step(away))
    log.append(env.step(target))
    return env, target, away, log


def test_cell_mode_travel_time_cost_and_late_sweep():
    from subsearch_env.sensors import load_catalog

    speed = load_catalog()["sk150"].speed_ms
    env, target, away, log = _travel_episode(0)
    scn = env.scenario
    nx = scn.grid_shape[0]
    d = np.hypot(target % nx - away % nx, target // nx - away // nx) * scn.cell_size_m
    transit = d / speed
    # the first jump: duration = t_i + transit, charged pro rata
    _, r, te, tr, info = log[0]
    assert info["elapsed_s"] == pytest.approx(scn.t0_s + scn.step_s + transit)
    cost = scn.cost_weight * cost_ref("sk150")
    assert r == pytest.approx(-cost * (scn.step_s + transit) / scn.step_s)
    # jumping back in time finds the target
    _, r, te, tr, info = log[-1]
    t = scn.t0_s + 2 * (scn.step_s + transit)
    assert te is True and tr is False and info["detected"] is True
    value = scn.detection_reward * (1 - (t - scn.t0_s) / (scn.horizon_s - scn.t0_s))
    assert r == pytest.approx(value - cost * (scn.step_s + transit) / scn.step_s)

    # the latest jump whose sweep still ends in time finds it; one stay later it ends after
    # the horizon and finds nothing
    n_ok = int((scn.horizon_s - scn.t0_s - 2 * (scn.step_s + transit)) // scn.step_s)
    _, _, _, log_ok = _travel_episode(n_ok)
    assert log_ok[-1][2] is True
    _, _, _, log_late = _travel_episode(n_ok + 1)
    _, r, te, tr, info = log_late[-1]
    assert te is False and tr is True and info["detected"] is False
    assert info["elapsed_s"] > scn.horizon_s
    assert r == pytest.approx(-cost * (scn.step_s + transit) / scn.step_s)
    assert all(not (x[2] or x[3]) for x in log_late[:-1])


# --------------------------------------------------------------------------- rewards
def _expected_belief_run(env, cells):
    """Closed-form prediction (eq 4-5 at each step time, searched cells times (1 - q)) and
    the rewards of reward_mode='expected' for the searches ``cells``."""
    scn = env.scenario
    nx, ny = scn.grid_shape
    cx, cy = lkp_cell(scn)
    q = env.core.q[0]
    surv = np.ones(nx * ny)
    cost = scn.cost_weight * cost_ref(env.core.equipment[0])
    out = []
    for k, c in enumerate(cells, start=1):
        t = scn.t0_s + k * scn.step_s
        pre = prior_ref(nx, ny, cx, cy, t, scn.t0_s, scn.poisson_mp) * surv
        pre /= pre.sum()
        value = scn.detection_reward * (1 - k / scn.horizon_steps)
        out.append(value * q * pre[c] - cost)
        surv[c] *= 1 - q
    return out


@pytest.mark.parametrize("equipment, model", [("sk150", "definite"), ("fifish-v6", "exponential")])
def test_expected_reward_is_swept_mass_times_q(equipment, model):
    env = SubSearchEnv(**STATIONARY, action_mode="cell", travel_cost=False,
                       reward_mode="expected", equipment=[equipment], detection_model=model,
                       cost_weight=0.05)
    scn = env.scenario
    nx = scn.grid_shape[0]
    if model == "exponential":  # q from Koopman, computed here from the catalog
        from subsearch_env.sensors import load_catalog

        e = load_catalog()[equipment]
        assert env.core.q[0] == pytest.approx(
            koopman_q(e.sweep_width_m, e.speed_ms, scn.step_s, scn.cell_size_m)
        )
        assert 0.05 < env.core.q[0] < 0.9
    _, info = env.reset(seed=0)
    target = info["target_cell"]
    cx, cy = lkp_cell(scn)
    # cells around the centre (high belief), one repeated, never the target's own cell
    ring = [cx + 1 + nx * cy, cx + nx * (cy + 1), cx - 1 + nx * cy, cx + 1 + nx * cy,
            cx + 1 + nx * (cy + 1), cx + nx * (cy - 1)]
    cells = [c for c in ring if c != target]
    want = _expected_belief_run(env, cells)
    got = [env.step(c)[1] for c in cells]
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)
    assert max(got) > 0.0  # the detection term matters here, not just the cost


def test_sparse_reward_on_detection():
    env = SubSearchEnv(**STATIONARY, action_mode="cell", travel_cost=False)
    scn = env.scenario
    _, info = env.reset(seed=0)
    target = info["target_cell"]
    away = far_cell(scn, *lkp_cell(scn))
    cost = scn.cost_weight * cost_ref("sk150")
    for _ in range(3):
        _, r, te, _, info = env.step(away)
        assert r == pytest.approx(-cost) and te is False
    _, r, te, tr, info = env.step(target)
    assert te is True and tr is False
    assert info["detected"] is True and info["n_found"] == 1
    assert r == pytest.approx(scn.detection_reward * (1 - 4 / scn.horizon_steps) - cost)


def test_two_targets_terminate_when_both_found():
    env = SubSearchEnv(**STATIONARY, action_mode="cell", travel_cost=False, n_targets=2)
    scn = env.scenario
    _, info = env.reset(seed=0)
    assert info["target_cell"].shape == (2,)
    t0, t1 = info["target_cell"]
    assert t0 == t1  # both stand still at the last known position
    _, r, te, _, info = env.step(int(t0))
    assert te is True and info["n_found"] == 2 and info["detected"] is True
    cost = scn.cost_weight * cost_ref("sk150")
    assert r == pytest.approx(2 * scn.detection_reward * (1 - 1 / scn.horizon_steps) - cost)


# --------------------------------------------------------------------------- rendering
def test_render_rgb_array():
    env = SubSearchEnv("paper-neutral", grid_shape=(20, 12),
                       initial_position_m=(100.0, 100.0, -1000.0), render_mode="rgb_array")
    nx, ny = 20, 12
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape == (ny * CELL_PX, nx * CELL_PX, 3)
    # north is up: the sonar in the south-west cell is drawn in the bottom-left corner
    colour = SONAR_COLOURS[0]
    bottom_left = frame[-CELL_PX:, :CELL_PX]
    top_left = frame[:CELL_PX, :CELL_PX]
    assert (bottom_left == colour).all(axis=-1).any()
    assert not (top_left == colour).all(axis=-1).any()
    env.step(1)
    assert not np.array_equal(env.render(), frame)


def test_render_modes():
    with pytest.warns(UserWarning, match="render_mode"):
        env = SubSearchEnv("paper-neutral")
        env.reset(seed=0)
        assert env.render() is None
    env = SubSearchEnv("paper-neutral", render_mode="human")
    env.reset(seed=0)
    assert env.render() is None
    env.step(0)
    env.close()
