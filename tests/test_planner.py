"""Tests of the belief planner (agents/planner.py): its beam search against a brute force
over every path, its plan against the cloud it reads, the env it needs, and that it plays
the vector and team envs deterministically."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from agents import POLICIES, EnvSpec, make_policy
from agents.oracle import move_destinations
from agents.planner import (
    PlannerPolicy,
    _beam_mass,
    _beam_miss,
    _beam_potential,
    beam_path,
    beam_search,
    look_ahead_kernel,
    path_value,
)
from subsearch_env import SubSearchEnv, SubSearchVectorEnv, parallel_env
from train.evaluate import episode_seeds, play


def _best_by_brute_force(cells, w, here, dest, q):
    H = cells.shape[0]
    best = -1.0
    for seq in itertools.product(range(9), repeat=H):
        pos, path = here, []
        for m in seq:
            pos = dest[pos, m]
            path.append(pos)
        best = max(best, path_value(cells, w, np.array(path), q))
    return best


@pytest.mark.parametrize("q", [1.0, 0.6])
def test_wide_beam_finds_the_best_path(q):
    """A beam wider than the number of paths keeps them all: its value is the optimum of a
    brute force over 9^H paths, and the value it reports is that of the path it returns."""
    rng = np.random.default_rng(3)
    nx = ny = 4
    C, H, N = nx * ny, 4, 30
    dest = move_destinations(nx, ny)
    start = rng.integers(0, C, N)
    cells = np.empty((H, N), dtype=np.int64)
    pos = start
    for i in range(H):  # particles random-walk; some leave the grid (label C)
        pos = dest[pos, rng.integers(0, 9, N)]
        cells[i] = np.where(rng.random(N) < 0.1, C, pos)
    w = rng.random(N)
    w /= w.sum()
    moves, value = beam_path(cells, w, 5, dest, (ny, nx), q, width=9**H, per_cell=9**H)
    path, p = [], 5
    for m in moves:
        p = dest[p, m]
        path.append(p)
    assert value == pytest.approx(path_value(cells, w, np.array(path), q), abs=1e-12)
    assert value == pytest.approx(_best_by_brute_force(cells, w, 5, dest, q), abs=1e-12)


def test_first_move_values_are_the_best_path_of_each_first_move():
    """``beam_search``: with a beam wider than the number of paths, each first move's value
    is the best of a brute force over the paths that start with it; its maximum is the
    value of the path returned, which is ``beam_path``'s."""
    rng = np.random.default_rng(4)
    nx = ny = 4
    C, H, N, q = nx * ny, 3, 30, 0.7
    dest = move_destinations(nx, ny)
    cells = np.where(rng.random((H, N)) < 0.1, C, rng.integers(0, C, (H, N)))
    w = rng.random(N)
    w /= w.sum()
    here = 0  # a corner: moves off the grid stay, so some first moves tie exactly
    found = beam_search(cells, w, here, dest, (ny, nx), q, width=9**H, per_cell=9**H)
    for m in range(9):
        first = dest[here, m]
        best = max(path_value(cells, w, np.array([first, *_cells_of(dest, first, seq)]), q)
                   for seq in itertools.product(range(9), repeat=H - 1))
        assert found.first_move_values[m] == pytest.approx(best, abs=1e-12)
    assert found.first_move_values.max() == found.value
    assert found.first_move_values[found.moves[0]] == found.value
    moves, value = beam_path(cells, w, here, dest, (ny, nx), q, width=9**H, per_cell=9**H)
    assert np.array_equal(moves, found.moves) and value == found.value
    narrow = beam_search(cells, w, here, dest, (ny, nx), q, width=2, per_cell=1)
    kept = np.isfinite(narrow.first_move_values)
    assert 1 <= kept.sum() <= 2 and narrow.first_move_values.max() == narrow.value


def _cells_of(dest, start, moves):
    out, pos = [], start
    for m in moves:
        pos = dest[pos, m]
        out.append(pos)
    return out


@pytest.mark.parametrize("n_sonars", [1, 2])
def test_move_values_are_those_of_the_plan_made_this_step(n_sonars):
    """``move_values``: after a step that began a plan, each sonar's value of every first
    move, highest at the move played (with one sonar, at the plan's value); None after a
    step that played an older plan's move. ``replan_every=1``: every step's."""
    env = (SubSearchEnv(scenario="benchmark") if n_sonars == 1
           else parallel_env(n_sonars=2, scenario="benchmark"))
    for R in (None, 1):
        obs, _ = env.reset(seed=5)
        pl = make_policy("planner", env=env, replan_every=R)
        pl.reset(seed=2)
        for step in range(4):
            act = pl.act(obs, {})
            acts = [act] if n_sonars == 1 else [act[a] for a in env.possible_agents]
            if R is None and step > 0:
                assert pl.move_values is None
            else:
                V = pl.move_values
                assert V.shape == (n_sonars, 9)
                assert all(V[k, m] == V[k].max() for k, m in enumerate(acts))
                if n_sonars == 1:
                    assert V[0].max() == pytest.approx(pl.planned_value, abs=1e-12)
            obs, _, term, trunc, _ = env.step(act)
            if (term or trunc) if n_sonars == 1 else not env.agents:
                break
        assert step == 3  # (the target is not found this early on this seed)


def test_compiled_beam_step_equals_its_numpy_formulas():
    """The compiled pieces of one beam step against the numpy they replaced: the mass per
    cell (``np.bincount``: equal to the bit), the parents' weights after the sweep (equal
    to the bit) and the look-ahead over the occupied cells (``einsum`` over all cells:
    equal up to the order of the sums). The kernel is symmetric, as the rows-as-columns
    read needs."""
    rng = np.random.default_rng(7)
    ny, nx, B, N, q = 8, 8, 12, 200, 0.7
    C = nx * ny
    kernel = look_ahead_kernel(ny, nx)
    assert np.array_equal(kernel, kernel.T)
    cells_i = np.where(rng.random(N) < 0.2, C, rng.integers(0, C // 2, N))  # some off grid
    W = rng.random((B, N))
    mass = _beam_mass(cells_i, W, C)
    flat = (np.arange(B)[:, None] * (C + 1) + cells_i[None, :]).ravel()
    assert np.array_equal(mass, np.bincount(flat, weights=W.ravel(),
                                            minlength=B * (C + 1)).reshape(B, C + 1))
    d = move_destinations(nx, ny)[rng.integers(0, C, B)]
    occupied = np.unique(cells_i)
    got = _beam_potential(kernel, d, mass, occupied[occupied < C])
    want = np.einsum("bmc,bc->bm", kernel[d], mass[:, :C])
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=0)
    parent, pos = rng.integers(0, B, 9), rng.integers(0, C, 9)
    hit = cells_i[None, :] == pos[:, None]
    assert np.array_equal(_beam_miss(W, parent, pos, cells_i, 1.0 - q),
                          W[parent] * np.where(hit, 1.0 - q, 1.0))


def test_plan_value_is_the_cloud_mass_it_sweeps():
    """On the benchmark the planned value is the probability that the played path finds
    the cloud's particles, and it is at least greedy's path's on the same cloud."""
    env = SubSearchEnv(scenario="benchmark")
    obs, info = env.reset(seed=11)
    spec = EnvSpec.of(env)
    planner = make_policy("planner", env=env)
    planner.reset(seed=5)
    cells, w = planner.forecast_cells(spec.horizon_steps)
    first = planner.act(obs, info)
    moves = planner._moves[0]
    assert first == moves[0]
    dest = move_destinations(spec.nx, spec.ny)
    here = int(env.unwrapped.core.sonar_cell[0, 0])
    path, p = [], here
    for m in moves:
        p = dest[p, m]
        path.append(p)
    q = float(spec.q[0])
    assert planner.planned_value == pytest.approx(path_value(cells, w, np.array(path), q))
    # greedy's path when nothing is found, played on the same cloud's forecast belief
    greedy = make_policy("greedy", spec=spec)
    W, p, gpath = w.copy(), here, []
    view_obs = {k: np.array(v) for k, v in obs.items()}
    for i in range(spec.horizon_steps):
        p = dest[p, greedy.act(view_obs, {})]
        gpath.append(p)
        W[cells[i] == p] *= 1.0 - q
        b = np.bincount(cells[i], weights=W, minlength=spec.n_cells + 1)
        view_obs["belief"] = (b[:-1] / W.sum()).astype(np.float32)
        view_obs["time"] = np.array([(i + 1) / spec.horizon_steps], np.float32)
        view_obs["position"] = np.array([(p % spec.nx + 0.5) / spec.nx,
                                         (p // spec.nx + 0.5) / spec.ny], np.float32)
    assert planner.planned_value >= path_value(cells, w, np.array(gpath), q) - 1e-9


def test_needs_the_particle_model_and_the_env():
    assert POLICIES["planner"] is PlannerPolicy
    env = SubSearchEnv(scenario="benchmark")
    with pytest.raises(ValueError, match="env="):
        PlannerPolicy(EnvSpec.of(env))
    poisson = SubSearchEnv(scenario="benchmark", belief_mode="poisson")
    with pytest.raises(ValueError, match="belief_mode='particle'"):
        make_policy("planner", env=poisson)
    cells = SubSearchEnv(scenario="benchmark", action_mode="cell")
    with pytest.raises(ValueError, match="action_mode='move'"):
        make_policy("planner", env=cells)
    for bad in ({"width": 0}, {"per_cell": 1.5}, {"alpha": -1.0}, {"alpha": float("nan")},
                {"rounds": -1}, {"rounds": 1.0}, {"rounds": True}, {"replan_every": 0},
                {"replan_every": 2.0}, {"replan_every": True}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            make_policy("planner", env=env, **bad)


def test_plays_the_same_episodes_in_any_batch_and_team():
    """Vector env: the same records whatever the batch; team env: the sonars' plans run."""
    seeds = episode_seeds(4, 6)
    a = play("planner", seeds, batch=6)
    b = play("planner", seeds, batch=4)
    assert np.array_equal(a.detected, b.detected) and np.array_equal(a.steps, b.steps)
    team = play("planner", seeds[:2], sonars=2)
    assert len(team.detected) == 2
    env = parallel_env(n_sonars=2, scenario="benchmark")
    obs, _ = env.reset(seed=3)
    pl = make_policy("planner", env=env)
    acts = pl.act(obs, {})
    assert set(acts) == set(env.agents) and pl.planned_value > 0
    venv = SubSearchVectorEnv(2, scenario="benchmark")
    with pytest.raises(ValueError, match="index"):
        make_policy("planner", env=venv, index=2)


def test_rounds_of_coordinate_descent_never_lower_the_team_plan():
    """``rounds``: on the same cloud, each round's team plan is worth at least the one before
    (a change is kept only if the joint value rises), the value is the cloud's mass the K
    paths sweep, and on some of these starts it rises."""
    gains = []
    for seed in range(6):
        env = parallel_env(n_sonars=3, scenario="benchmark")
        obs, _ = env.reset(seed=seed)
        values = []
        for rounds in (0, 1, 2):
            pl = make_policy("planner", env=env, rounds=rounds)
            pl.reset(seed=7)
            pl.act(obs, {})
            values.append(pl.planned_value)
            core = env.unwrapped.core
            cells, w = pl.forecast_cells(pl._moves.shape[1])
            left = pl._left(w, cells, core.sonar_cell[0], pl._moves)
            assert pl.planned_value == pytest.approx(w.sum() - left.sum(), abs=1e-12)
        assert values[0] <= values[1] <= values[2]
        gains.append(values[2] - values[0])
    assert max(gains) > 1e-6
    # one sonar: nothing to coordinate, the same plan
    env = SubSearchEnv(scenario="benchmark")
    obs, info = env.reset(seed=2)
    plans = []
    for rounds in (0, 2):
        pl = make_policy("planner", env=env, rounds=rounds)
        pl.reset(seed=1)
        pl.act(obs, info)
        plans.append(pl._moves.copy())
    assert np.array_equal(plans[0], plans[1])


def test_replan_every_plans_again_from_the_current_belief():
    """``replan_every=R``: a new plan every R steps, made from the belief's cloud at that
    step for the steps left; its first move is what the policy plays there. The default
    plans once; R larger than the horizon plays the same moves as the default."""
    env = parallel_env(n_sonars=2, scenario="benchmark")
    counts = {}
    for R in (None, 1, 3, 10**6):
        obs, _ = env.reset(seed=5)
        pl = make_policy("planner", env=env, replan_every=R)
        pl.reset(seed=2)
        calls = []

        def recorded(here, steps, plan_team=pl._plan_team, calls=calls):
            calls.append((here.copy(), steps))
            return plan_team(here, steps)

        pl._plan_team = recorded
        moves, steps = [], 0
        while env.agents and steps < 7:
            act = pl.act(obs, {})
            if calls[-1][1] == pl.spec.horizon_steps - steps:  # a plan made this step
                here = env.unwrapped.core.sonar_cell[0]
                assert np.array_equal(calls[-1][0], here)
                fresh = make_policy("planner", env=env)  # the plan from this state alone
                fresh.reset(seed=2)
                fresh._first = steps
                expect = fresh._plan_team(here, pl.spec.horizon_steps - steps)[:, 0]
                assert [act[a] for a in env.possible_agents] == expect.tolist()
            moves.append(act)
            obs, *_ = env.step(act)
            steps += 1
        counts[R] = [s for _, s in calls]
        if R is None:
            default = moves
        elif R == 10**6:
            assert moves == default
    H = make_policy("planner", env=env).spec.horizon_steps
    assert counts[None] == counts[10**6] == [H]
    assert counts[1] == [H - i for i in range(7)]
    assert counts[3] == [H, H - 3, H - 6]


def test_replan_probe_plays_the_same_episodes_for_every_setting(capsys):
    """scripts/replan_probe.py: R beyond the horizon plays exactly the default's episodes;
    one line per setting and one difference per later setting; bad counts are refused."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "scripts" / "replan_probe.py"
    spec = importlib.util.spec_from_file_location("replan_probe", path)
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    assert script.replan_value("none") is None and script.replan_value("3") == 3
    once, _, steps = script.play(None, 3, 1, 2)
    never, _, steps_never = script.play(10**6, 3, 1, 2)
    assert np.array_equal(once, never) and steps == steps_never > 0
    with pytest.raises(ValueError, match="episodes=0"):
        script.main(["--episodes", "0"])
    assert script.main(["--episodes", "2", "--sonars", "2", "--replan", "none", "3"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 3 and lines[2].startswith("3 - None: ")
