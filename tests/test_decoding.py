"""agents.decoding: a team's moves from its network's scores, no two sonars to one cell."""

import json
import shutil

import numpy as np
import pytest

from agents import make_policy
from agents.decoding import distinct_destinations
from agents.ppo import PRETRAINED_DIR, PPOPolicy
from subsearch_env import parallel_env
from subsearch_env.grid import MOVES

NX = 5
INF = np.inf


def _destinations(moves, cells, nx=NX):
    return (cells % nx + MOVES[moves, 0]) + nx * (cells // nx + MOVES[moves, 1])


def test_sonars_in_one_cell_with_the_same_scores_take_their_best_free_moves_in_order():
    scores = np.tile(np.arange(9.0)[::-1], (3, 1))  # every sonar prefers move 0, then 1, ...
    cells = np.full(3, 12)  # the centre of a 5 x 5 grid: every move allowed
    moves = distinct_destinations(scores, cells, NX, 3)
    np.testing.assert_array_equal(moves, [0, 1, 2])
    assert np.argmax(scores, 1).tolist() == [0, 0, 0]  # what each would take on its own


def test_without_a_conflict_each_sonar_keeps_its_own_best_move_and_teams_are_apart():
    rng = np.random.default_rng(0)
    scores = rng.normal(size=(8, 9))
    # team 1 in the four corners of 5 x 5 (no two destinations can meet); team 2 all in one
    # cell, where the ones that follow take other moves
    cells = np.array([0, 4, 20, 24, 12, 12, 12, 12])
    x, y = cells[:, None] % NX + MOVES[:, 0], cells[:, None] // NX + MOVES[:, 1]
    scores[(x < 0) | (x >= NX) | (y < 0) | (y >= NX)] = -INF  # moves off the grid
    own = scores.argmax(1)
    moves = distinct_destinations(scores, cells, NX, 4)
    np.testing.assert_array_equal(moves[:4], own[:4])
    assert len(set(_destinations(moves[4:], cells[4:]).tolist())) == 4
    assert moves[4] == own[4]  # the first sonar of a team always keeps its own move
    # each team is decoded on its own: team 2 alone gives the same moves
    np.testing.assert_array_equal(distinct_destinations(scores[4:], cells[4:], NX, 4),
                                  moves[4:])


def test_a_disallowed_move_is_never_chosen_even_when_the_allowed_ones_are_taken():
    # a corner (cell 0 of 5 x 5): stay, east, south... only the moves with -inf off
    scores = np.zeros((4, 9))
    off = [m for m in range(9) if not (0 <= MOVES[m, 0] < NX and 0 <= MOVES[m, 1] < NX)]
    scores[:, off] = -INF
    scores[:, 0] = 1.0  # all prefer to stay
    moves = distinct_destinations(scores, np.zeros(4, dtype=int), NX, 4)
    assert not set(moves.tolist()) & set(off)
    assert len(set(_destinations(moves, np.zeros(4, dtype=int)))) == 4  # 4 allowed, 4 sonars


def test_bad_shapes_are_value_errors_naming_them():
    with pytest.raises(ValueError, match="scores \\(4, 8\\)"):
        distinct_destinations(np.zeros((4, 8)), np.zeros(4, dtype=int), NX, 4)
    with pytest.raises(ValueError, match="multiple of the team size"):
        distinct_destinations(np.zeros((6, 9)), np.zeros(6, dtype=int), NX, 4)


def _card_copy(tmp_path, **extra):
    src = PRETRAINED_DIR / "ppo-benchmark-k4.pt"
    dst = tmp_path / "k4.pt"
    shutil.copy(src, dst)
    card = json.loads(src.with_suffix(".json").read_text())
    card.update(extra)
    dst.with_suffix(".json").write_text(json.dumps(card))
    return dst, card


def test_the_shipped_team_policy_decodes_as_its_card_says(tmp_path):
    path, card = _card_copy(tmp_path, decoding="distinct")
    env = parallel_env(n_sonars=4, scenario="benchmark", **card["env"]["overrides"])
    obs, infos = env.reset(seed=3)  # every sonar starts in the same cell
    distinct = make_policy(f"ppo:{path}", env=env)
    assert distinct.decoding == "distinct"
    own = make_policy(f"ppo:{path}", env=env, decoding="independent")
    shipped = make_policy("ppo", env=env)
    assert shipped.decoding == json.loads(
        (PRETRAINED_DIR / "ppo-benchmark-k4.json").read_text()).get("decoding", "independent")
    nx = env.unwrapped.core.nx
    for _ in range(6):
        a_distinct, a_own = distinct.act(obs, infos), own.act(obs, infos)
        cells = env.unwrapped.core.sonar_cell[0]
        moves = np.array([a_distinct[a] for a in env.agents])
        assert len(set(_destinations(moves, cells, nx).tolist())) == 4
        batch = {k: np.stack([obs[a][k] for a in env.agents]) for k in obs[env.agents[0]]}
        assert [a_own[a] for a in env.agents] == own.act_batch(batch).tolist()
        obs, _, _, _, infos = env.step(a_distinct)
    with pytest.raises(ValueError, match="decoding='joint'"):
        PPOPolicy(distinct.spec, path, decoding="joint")
