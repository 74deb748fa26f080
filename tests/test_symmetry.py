"""The grid's symmetries (agents.symmetry): each one moves cells, moves, masks, positions and
displacements consistently with the env's own move table; the dihedral network built on them
is invariant by construction."""

from __future__ import annotations

import numpy as np
import pytest

from agents.oracle import move_destinations
from agents.symmetry import dihedral
from subsearch_env import parallel_env


@pytest.fixture(scope="module")
def team():
    env = parallel_env(n_sonars=2, agent_index=True, last_moves=True, forecast_steps=1)
    env.reset(seed=3)
    return env


def test_eight_distinct_symmetries_identity_first():
    syms = dihedral(25)
    assert len(syms) == 8
    assert np.array_equal(syms[0].cell, np.arange(25))
    assert np.array_equal(syms[0].move, np.arange(9))
    assert len({tuple(g.cell) for g in syms}) == 8
    assert len({tuple(g.move) for g in syms}) == 8
    for g in syms:  # each is a permutation, and the stay move is kept
        assert sorted(g.cell) == list(range(25)) and g.move[0] == 0


def test_moves_follow_the_cells_on_the_env_grid(team):
    core = team.unwrapped.core
    dest = move_destinations(core.nx, core.ny)
    for g in dihedral(core.n_cells):
        # a move from c to dest[c, m] becomes move g.move[m] from g.cell[c] to g.cell[dest]
        assert np.array_equal(dest[g.cell][:, g.move], g.cell[dest])
        # the moves that stay on the grid, relabelled, are those of the new cell
        assert np.array_equal(g.masks(core.move_masks), core.move_masks[g.cell])


def test_maps_positions_and_displacements_move_with_the_cells(team):
    core = team.unwrapped.core
    C = core.n_cells
    cells = np.array([0, 7, C - 1, 3 * core.nx + 11])
    onehot = np.zeros((len(cells), C), dtype=np.float32)
    onehot[np.arange(len(cells)), cells] = 1.0
    pos = core.cell_xy[cells]
    prev = cells - 1  # one cell west (all but cell 0 stay on their row)
    iy, ix = np.divmod(np.arange(C), core.nx)
    for g in dihedral(C):
        obs = g.observations({"belief": onehot, "position": pos, "time": pos[:, :1],
                              "last_move": np.stack([ix[cells] - ix[prev],
                                                     iy[cells] - iy[prev]], 1).astype(np.float32)})
        assert np.array_equal(obs["belief"].argmax(1), g.cell[cells])
        np.testing.assert_allclose(obs["position"], core.cell_xy[g.cell[cells]], atol=1e-6)
        new, old = g.cell[cells], g.cell[prev]
        assert np.array_equal(obs["last_move"], np.stack([ix[new] - ix[old], iy[new] - iy[old]],
                                                         1))
        assert np.array_equal(obs["time"], pos[:, :1])  # not a direction: unchanged


def test_real_team_observation_round_trip(team):
    """Every key of the team env's observation is known, and a symmetry then its inverse
    gives the observation back."""
    obs, infos = team.reset(seed=5)
    batch = {k: np.stack([obs[a][k] for a in team.possible_agents]) for k in obs["sonar_0"]}
    syms = dihedral(batch["belief"].shape[-1])
    for g in syms:
        inverse = next(h for h in syms if np.array_equal(h.cell[g.cell], np.arange(len(g.cell))))
        back = inverse.observations(g.observations(batch))
        for k, v in batch.items():
            np.testing.assert_allclose(back[k], v, atol=1e-6, err_msg=k)
        assert np.array_equal(inverse.actions(g.actions(np.arange(9))), np.arange(9))


def test_refuses_unknown_keys_and_grids_that_are_not_square():
    with pytest.raises(ValueError, match="no known symmetry"):
        dihedral(16)[1].observations({"heading": np.zeros((1, 2))})
    with pytest.raises(ValueError, match="square grid"):
        dihedral(12)


def _team_batch(env, steps: int = 3) -> dict[str, np.ndarray]:
    """A batch of real team observations (both sonars, a few steps into an episode)."""
    obs, _ = env.reset(seed=5)
    rng = np.random.default_rng(0)
    for _ in range(steps):
        obs, *_ = env.step({a: int(rng.integers(1, 9)) for a in env.agents})
    return {k: np.stack([np.asarray(obs[a][k], dtype=np.float32) for a in obs])
            for k in obs[env.agents[0]]}


def test_torch_transform_equals_the_numpy_one_to_the_bit(team):
    import torch

    batch = _team_batch(team)
    for g in dihedral(team.unwrapped.core.n_cells):
        want = g.observations(batch)
        got = g.tensors({k: torch.as_tensor(v) for k, v in batch.items()})
        assert set(got) == set(want)
        for k in want:
            assert np.array_equal(got[k].numpy(), want[k]), (k, g.swap, g.flip_x, g.flip_y)


def test_dihedral_network_is_invariant_and_its_single_frame_is_not(team):
    import torch

    from agents.networks import NetworkSettings, SearchActorCritic, set_symmetrise

    space = team.observation_space(team.possible_agents[0])
    net = SearchActorCritic(NetworkSettings.from_space(space, n_actions=9,
                                                       symmetries="dihedral"))
    batch = _team_batch(team)
    x = {k: torch.as_tensor(v) for k, v in batch.items()}
    with torch.no_grad():
        logits, value = net(x)
        assert logits.shape == (len(batch["belief"]), 9) and value.shape == (len(logits),)
        for g in dihedral(team.unwrapped.core.n_cells):
            lg, v = net(g.tensors(x))
            # move a here is move g.move[a] in the transformed state
            torch.testing.assert_close(lg[:, torch.as_tensor(g.move)], logits,
                                       atol=1e-5, rtol=1e-5)
            torch.testing.assert_close(v, value, atol=1e-5, rtol=1e-5)
        set_symmetrise(net, False)  # one frame: a plain network, not invariant
        one = net(x)[0]
        g = dihedral(team.unwrapped.core.n_cells)[5]
        moved = net(g.tensors(x))[0][:, torch.as_tensor(g.move)]
        assert not torch.allclose(moved, one, atol=1e-3)


def test_dihedral_settings_refuse_what_has_no_symmetry():
    from agents.networks import NetworkSettings

    with pytest.raises(ValueError, match="symmetries"):
        NetworkSettings(nx=4, ny=4, symmetries="cyclic")
    with pytest.raises(ValueError, match="nx"):
        NetworkSettings(nx=4, ny=5, symmetries="dihedral")
    with pytest.raises(ValueError, match="n_actions"):
        NetworkSettings(nx=4, ny=4, n_actions=16, symmetries="dihedral")
    with pytest.raises(ValueError, match="wind"):
        NetworkSettings(nx=4, ny=4, vector_keys=("time", "wind"), vector_dims=(1, 2),
                        symmetries="dihedral")
