"""Tests of the perfect-information bound (agents/oracle.py): its plan against a brute
force over all move sequences, its target path against the env's, and its dominance over
every other policy on every episode (q = 1: the detection step; q < 1: the looks on the
target along the no-detection path, hence the success probability over the draws)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from agents import POLICIES, EnvSpec, make_policy
from agents.oracle import (
    LABEL,
    OraclePolicy,
    intercept_table,
    move_destinations,
    plan_value,
    target_cells,
)
from subsearch_env import SubSearchEnv, SubSearchVectorEnv, parallel_env
from train.evaluate import episode_seeds, evaluate, play

OTHERS = ("greedy", "greedy-discounted", "sweep", "expanding-square", "sector", "random")
#: benchmark, definite detection (q = 1), a shorter horizon
DEFINITE = dict(detection_model="definite", horizon_steps=24)
#: benchmark with the FIFISH camera: q of one sweep about 0.18
WEAK = dict(equipment=["fifish-v6"], horizon_steps=24)


# ------------------------------------------------------------------------------ brute force
def _brute_force(cells, start, nx, ny, q):
    """Best (looks on target capped, first look) over all 9^H move sequences."""
    H = len(cells) - 1
    dest = move_destinations(nx, ny)
    seqs = np.array(list(itertools.product(range(9), repeat=H)), dtype=np.int64)
    pos = np.full(len(seqs), start, dtype=np.int64)
    hits = np.zeros((len(seqs), H), dtype=bool)
    for i in range(H):
        pos = dest[pos, seqs[:, i]]
        hits[:, i] = (pos == cells[i + 1]) & (cells[i + 1] >= 0)
    cap = 1 if q >= 1 else H
    n = np.minimum(hits.sum(axis=1), cap)
    first = np.where(hits.any(axis=1), hits.argmax(axis=1) + 1, H + 1)
    best = n.max()
    return int(best), (int(first[n == best].min()) if best else None)


def _follow(W, cells, start, nx, ny, q):
    """The path the table's first-maximum moves take, as (looks on target (capped at 1
    when q = 1: the first look finds the target), first look)."""
    H = len(cells) - 1
    dest = move_destinations(nx, ny)
    here, looks, first = start, 0, None
    for i in range(1, H + 1):
        here = dest[here, int(np.argmax(W[i][dest[here]]))]
        if here == cells[i] and cells[i] >= 0:
            looks += 1
            first = first or i
    return (min(looks, 1) if q >= 1 else looks), first


def _label(nx, x, y):
    return -1 if x is None else x + nx * y


HAND = [
    # (nx, ny, start, [target (ix, iy) at t0 and after each step; None = off the grid])
    (4, 4, 0, [(3, 3), (3, 3), (3, 3), (3, 3), (3, 3), (3, 3)]),  # still, 3 moves away
    (4, 4, 0, [(3, 0), (3, 1), (3, 2), (3, 3), (2, 3), (1, 3)]),  # walks the edge
    (4, 4, 5, [(0, 0), (2, 0), None, (3, 3), (1, 3), (0, 3)]),  # jumps, leaves, returns
    (5, 3, 0, [(4, 2), (4, 2), (3, 2), (2, 2), (1, 2), (0, 2)]),  # comes towards the sonar
    (4, 4, 0, [None, None, None, None, None, None]),  # never on the grid
    (4, 4, 15, [(0, 0), (0, 0), (1, 1), (3, 3), (2, 2), (3, 3)]),  # fast, then reachable
]


@pytest.mark.parametrize("q", [1.0, 0.4])
@pytest.mark.parametrize("case", range(len(HAND)))
def test_interception_equals_brute_force(case, q):
    nx, ny, start, path = HAND[case]
    cells = np.array([_label(nx, *(p or (None, None))) for p in path])
    W = intercept_table(cells, nx, ny, q)
    dest = move_destinations(nx, ny)
    promised = plan_value(W[1][dest[start]].max(), len(cells) - 1)
    expected = _brute_force(cells, start, nx, ny, q)
    assert promised == expected
    assert _follow(W, cells, start, nx, ny, q) == expected


def test_random_paths_equal_brute_force():
    rng = np.random.default_rng(7)
    nx, ny, H = 4, 3, 5
    for _ in range(20):
        # a random walk of up to two cells per step, sometimes off the grid
        ix, iy = rng.integers(0, nx), rng.integers(0, ny)
        cells = []
        for _ in range(H + 1):
            ix, iy = ix + rng.integers(-2, 3), iy + rng.integers(-2, 3)
            on = 0 <= ix < nx and 0 <= iy < ny
            cells.append(ix + nx * iy if on else -1)
            ix, iy = int(np.clip(ix, -1, nx)), int(np.clip(iy, -1, ny))
        cells = np.array(cells)
        start = int(rng.integers(nx * ny))
        for q in (1.0, 0.3):
            W = intercept_table(cells, nx, ny, q)
            assert _follow(W, cells, start, nx, ny, q) == _brute_force(cells, start, nx, ny, q)


# ------------------------------------------------------------------------------ in the env
def test_oracle_needs_the_env_and_is_labelled():
    assert POLICIES["oracle"] is OraclePolicy and OraclePolicy.hidden_information
    assert LABEL == "oracle (perfect information, bound)"
    with pytest.raises(ValueError, match="true path"):
        make_policy("oracle", spec=EnvSpec(4, 4))
    assert "HIDDEN INFORMATION" in OraclePolicy.__doc__.upper()


def test_target_path_is_the_envs_and_the_plan_is_kept():
    """The oracle's target cells are info["target_cell"] at every step, and it makes the
    looks on the target its table promises (detection draws off: the no-detection path)."""
    env = SubSearchEnv("benchmark", **WEAK)
    pol = make_policy("oracle", env=env)
    dest = move_destinations(env.core.nx, env.core.ny)
    for seed in range(4):
        obs, info = env.reset(seed=seed)
        env.core._draws[:] = 1.0  # no look succeeds: follow the whole horizon
        pol.reset(seed=0)
        cells = target_cells(env.core, 0)
        assert cells[0] == info["target_cell"]
        start = int(env.core.sonar_cell[0, 0])
        W = intercept_table(cells, env.core.nx, env.core.ny, float(env.core.q[0]))
        promised = plan_value(W[1][dest[start]].max(), len(cells) - 1)
        looks, first, done, step = 0, None, False, 0
        while not done:
            obs, _, term, trunc, info = env.step(pol.act(obs, {}))
            step += 1
            assert info["target_cell"] == cells[step]
            if int(env.core.sonar_cell[0, 0]) == info["target_cell"] >= 0:
                looks += 1
                first = first or step
            done = term or trunc
        assert (looks, first) == promised


def test_oracle_detects_first_on_every_episode_with_definite_detection():
    """q = 1: on every episode the oracle finds the target no later than any other policy."""
    seeds = episode_seeds(3, 48)
    oracle = play("oracle", seeds, overrides=DEFINITE, batch=48)
    inf = np.inf
    t_oracle = np.where(oracle.detected, oracle.time_to_detect_s, inf)
    for name in OTHERS:
        rec = play(name, seeds, overrides=DEFINITE, batch=48)
        t_other = np.where(rec.detected, rec.time_to_detect_s, inf)
        assert (t_oracle <= t_other + 1e-6).all(), name
    assert oracle.detected.mean() > 0.5


def _looks_on_target(name, seeds, overrides):
    """(episodes, H) looks on the target's cell along each policy's no-detection path."""
    venv = SubSearchVectorEnv(len(seeds), "benchmark", **overrides)
    spec = EnvSpec.of(venv)
    pols = [make_policy(name, env=venv, spec=spec, index=b) for b in range(len(seeds))]
    obs, info = venv.reset(seed=list(seeds))
    venv.core._draws[:] = 1.0  # no look succeeds
    for b, p in enumerate(pols):
        p.reset(seed=b)
    H = venv.scenario.horizon_steps
    hits = np.zeros((len(seeds), H), dtype=bool)
    for i in range(H):
        actions = [p.act({k: v[b] for k, v in obs.items()}, {}) for b, p in enumerate(pols)]
        obs, _, term, trunc, info = venv.step(np.array(actions))
        hits[:, i] = venv.core.sonar_cell[:, 0] == info["target_cell"]
        hits[:, i] &= info["target_cell"] >= 0
    assert (trunc & ~term).all()
    return hits


def test_oracle_maximises_looks_on_target_with_weak_detection():
    """q < 1: the detection uniforms are shared per (step, sonar), so a policy's success
    probability over them is 1 - (1 - q)^N, N its looks on the target's cell along its
    no-detection path. On every episode the oracle's N is at least every other policy's,
    hence so is its success probability by the horizon."""
    seeds = episode_seeds(5, 32)
    n_oracle = _looks_on_target("oracle", seeds, WEAK).sum(axis=1)
    for name in OTHERS:
        n_other = _looks_on_target(name, seeds, WEAK).sum(axis=1)
        assert (n_oracle >= n_other).all(), name
    assert (n_oracle > 1).mean() > 0.3  # with q < 1 it stays with the target


def test_team_oracle_beats_team_greedy():
    env = parallel_env(n_sonars=2, scenario="benchmark", **DEFINITE)
    oracle, greedy = make_policy("oracle", env=env), make_policy("greedy", env=env)
    for seed in range(3):
        steps = []
        for pol in (oracle, greedy):
            obs, infos = env.reset(seed=seed)
            pol.reset(seed=0)
            n = 0
            while env.agents:
                obs, _, _, _, infos = env.step(pol.act(obs, infos))
                n += 1
            steps.append(n if infos["sonar_0"]["detected"] else np.inf)
        assert steps[0] <= steps[1]


def test_cell_mode_oracle_sweeps_the_target_cell():
    env = SubSearchEnv("benchmark", action_mode="cell", travel_cost=False, **DEFINITE)
    pol = make_policy("oracle", env=env)
    found = 0
    for seed in range(6):
        obs, info = env.reset(seed=seed)
        cells = target_cells(env.core, 0)
        obs, _, term, _, info = env.step(pol.act(obs, {}))
        assert term == (cells[1] >= 0)  # q = 1 and any cell: found at the first step
        found += term
    assert found >= 1
    env = SubSearchEnv("benchmark", action_mode="cell", **DEFINITE)  # travel cost: heuristic
    obs, info = env.reset(seed=0)
    assert 0 <= make_policy("oracle", env=env).act(obs, {}) < env.core.n_cells


def test_evaluate_shows_the_oracle_as_the_bound():
    res = evaluate("benchmark", ["greedy", "oracle"], episodes=6, overrides={"horizon_steps": 8})
    md = res.markdown()
    assert f"| {LABEL} |" in md
    assert res.to_dict()["reference"] == "greedy"
    assert res.summary["oracle"]["label"] == LABEL
    assert res.summary["oracle"]["success_rate"] >= res.summary["greedy"]["success_rate"]
    labels = [t.get_text() for t in res.figure().axes[0].get_legend().get_texts()]
    assert LABEL in labels
