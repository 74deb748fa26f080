"""Tests of the policies (agents/): protocol, what they may read, greedy's rule and
tie-breaks, the K-sonar assignment, the discount, random, and the IAMSAR geometries."""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
import pytest

from agents import POLICIES, EnvSpec, Policy, make_policy
from agents.greedy import GreedyPolicy, max_mass_move
from agents.patterns import (
    ExpandingSquarePolicy,
    SectorPolicy,
    SweepPolicy,
    expanding_square_track,
    raster_line,
    sector_track,
    sweep_track,
)
from subsearch_env import SubSearchEnv
from subsearch_env.grid import MOVES

NAMES = ("greedy", "greedy-discounted", "sweep", "expanding-square", "sector", "random")
SMALL = dict(scenario="benchmark", horizon_steps=20)


def obs_for(spec: EnvSpec, belief, cell, time=0.0):
    """A single-sonar observation as the env builds it."""
    ix, iy = spec.xy(cell)
    return {
        "belief": np.asarray(belief, dtype=np.float32),
        "position": np.array([(ix + 0.5) / spec.nx, (iy + 0.5) / spec.ny], np.float32),
        "time": np.array([time], np.float32),
    }


def cheb(spec, a, b):
    (ax, ay), (bx, by) = spec.xy(a), spec.xy(b)
    return max(abs(ax - bx), abs(ay - by))


def play_episode(env, policy, seed):
    """Cells visited (after each step), infos, actions."""
    obs, info = env.reset(seed=seed)
    policy.reset(seed=seed)
    core = env.unwrapped.core
    cells, infos, actions = [int(core.sonar_cell[0, 0])], [info], []
    done = False
    while not done:
        a = policy.act(obs, info)
        actions.append(a)
        obs, _, term, trunc, info = env.step(a)
        cells.append(int(core.sonar_cell[0, 0]))
        infos.append(info)
        done = term or trunc
    return cells, infos, actions


# ------------------------------------------------------------------------- protocol
def test_registry_has_the_documented_names():
    assert set(NAMES) <= set(POLICIES)
    env = SubSearchEnv(**SMALL)
    for name in NAMES:
        pol = make_policy(name, env=env)
        assert isinstance(pol, Policy)
    with pytest.raises(ValueError, match="not one of"):
        make_policy("nonsense", env=env)
    with pytest.raises(ValueError, match="env= or spec="):
        make_policy("greedy")
    with pytest.raises(ValueError, match="discount"):
        make_policy("greedy-discounted", env=env, discount=1.5)
    with pytest.raises(ValueError, match="path"):
        make_policy("greedy", env=env, path="zigzag")


def test_env_spec_reads_the_static_facts():
    env = SubSearchEnv(scenario="benchmark", action_mode="cell", equipment=["remus"])
    spec = EnvSpec.of(env)
    s = env.scenario
    assert (spec.nx, spec.ny) == s.grid_shape and spec.action_mode == "cell"
    assert spec.cell_size_m == s.cell_size_m and spec.step_s == s.step_s
    assert spec.horizon_steps == s.horizon_steps and spec.n_sonars == 1
    assert spec.sweep_width_m == (300.0,) and spec.speed_ms == (1.5,)
    assert spec.q == pytest.approx(tuple(env.core.q))
    # IAMSAR spacing S = W at coverage 1, whole cells, at least one.
    assert spec.spacing_cells() == 1
    assert EnvSpec(8, 8, cell_size_m=100.0, sweep_width_m=(400.0,)).spacing_cells() == 4
    assert EnvSpec(8, 8, cell_size_m=300.0, sweep_width_m=(20.0,)).spacing_cells() == 1


class SpyInfo(Mapping):
    """An info that records every key read (and any iteration over it)."""

    def __init__(self, info):
        self.info, self.read = dict(info), []

    def __getitem__(self, key):
        self.read.append(key)
        return self.info[key]

    def __iter__(self):
        self.read.append("<iter>")
        return iter(self.info)

    def __len__(self):
        return len(self.info)


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("mode", ["move", "cell"])
def test_policies_never_read_the_target(name, mode):
    """No policy reads info["target_cell"] (nor iterates over info), and the actions are
    the same whatever target_cell says."""
    env = SubSearchEnv(**SMALL, action_mode=mode)
    a, b = make_policy(name, env=env), make_policy(name, env=env)
    obs, info = env.reset(seed=3)
    a.reset(seed=1)
    b.reset(seed=1)
    for _ in range(12):
        spy = SpyInfo(info)
        liar = dict(info, target_cell=(info["target_cell"] + 7) % env.core.n_cells)
        act = a.act(obs, spy)
        assert act == b.act(obs, liar)
        assert "target_cell" not in spy.read and "<iter>" not in spy.read
        obs, _, term, trunc, info = env.step(act)
        if term or trunc:
            break


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("mode", ["move", "cell"])
def test_every_policy_plays_valid_on_grid_actions(name, mode):
    env = SubSearchEnv(**SMALL, action_mode=mode)
    pol = make_policy(name, env=env)
    for seed in range(2):
        cells, infos, actions = play_episode(env, pol, seed)
        assert all(env.action_space.contains(np.int64(a)) for a in actions)
        assert not any(i["off_grid"] for i in infos)
        if mode == "move":
            assert all(infos[t]["action_mask"][actions[t]] for t in range(len(actions)))


# --------------------------------------------------------------------------- greedy
def test_greedy_goes_to_the_maximum_and_breaks_ties_documentedly():
    spec = EnvSpec(8, 8, action_mode="cell", travel_cost=True)
    pol = GreedyPolicy(spec)
    b = np.full(64, 0.01)
    b[spec.label(6, 6)] = 0.2
    b[spec.label(1, 2)] = 0.2
    b[spec.label(3, 1)] = 0.19
    # Tied maximum: the nearer one to the sonar at (5, 5).
    assert pol.act(obs_for(spec, b, spec.label(5, 5)), {}) == spec.label(6, 6)
    assert pol.act(obs_for(spec, b, spec.label(0, 0)), {}) == spec.label(1, 2)
    # Tied in value and travel: the lowest label (southernmost row first).
    b2 = np.full(64, 0.01)
    b2[spec.label(2, 5)] = b2[spec.label(6, 3)] = 0.3
    assert pol.act(obs_for(spec, b2, spec.label(4, 4)), {}) == spec.label(6, 3)
    # Without travel cost every cell is as near: lowest label.
    free = GreedyPolicy(EnvSpec(8, 8, action_mode="cell", travel_cost=False))
    assert free.act(obs_for(spec, b, spec.label(5, 5)), {}) == spec.label(1, 2)


def test_greedy_move_mode_takes_a_shortest_path_sweeping_most_mass():
    spec = EnvSpec(8, 8)
    b = np.zeros(64)
    b[spec.label(6, 0)] = 1.0
    b[spec.label(2, 2)] = 0.3  # on a shortest path from (0, 0) to (6, 0), but off the straight one
    here = spec.label(0, 0)
    assert max_mass_move(spec, b, here, spec.label(6, 0)) == 2  # NE, towards (2, 2)
    assert spec.step_towards((0, 0), (6, 0)) == 3  # the straight step would go E
    pol = GreedyPolicy(spec)
    cells = [here]
    for _ in range(10):
        a = pol.act(obs_for(spec, b, cells[-1]), {})
        x, y = spec.xy(cells[-1])
        cells.append(spec.label(x + MOVES[a][0], y + MOVES[a][1]))
        if cells[-1] == spec.label(6, 0):
            break
    assert cells[-1] == spec.label(6, 0) and len(cells) == 7  # 6 moves: a shortest path
    assert spec.label(2, 2) in cells


def test_max_mass_move_is_always_a_shortest_path_step():
    rng = np.random.default_rng(0)
    spec = EnvSpec(9, 7)
    for _ in range(200):
        b = rng.random(spec.n_cells) ** 4
        here, goal = (int(v) for v in rng.integers(spec.n_cells, size=2))
        m = max_mass_move(spec, b, here, goal)
        x, y = spec.xy(here)
        nxt = spec.label(x + MOVES[m][0], y + MOVES[m][1])
        assert spec.on_grid(x + MOVES[m][0], y + MOVES[m][1])
        assert cheb(spec, nxt, goal) == max(cheb(spec, here, goal) - 1, 0)


def test_team_greedy_takes_distinct_cells_with_least_travel():
    spec = EnvSpec(10, 10, n_sonars=3, sweep_width_m=(400.0,) * 3, speed_ms=(2.0,) * 3,
                   q=(1.0,) * 3)
    pol = GreedyPolicy(spec, path="straight")
    b = np.full(100, 1e-4)
    top = [spec.label(1, 1), spec.label(8, 8), spec.label(1, 8)]
    for c in top:
        b[c] = 0.3
    from agents.base import TeamView

    sonars = np.array([spec.label(9, 9), spec.label(0, 9), spec.label(0, 0)])
    view = TeamView(belief=b, cells=sonars, time=0.0, masks=None)
    goals = pol.goals(view)
    assert sorted(goals.tolist()) == sorted(top)  # distinct, the three most probable
    assert goals.tolist() == [spec.label(8, 8), spec.label(1, 8), spec.label(1, 1)]
    # K = 1 through the assignment path agrees with the single-sonar rule.
    one = GreedyPolicy(EnvSpec(10, 10))
    assert one.act(obs_for(one.spec, b, spec.label(0, 0)), {}) == spec.step_towards(
        (0, 0), (1, 1)
    )


def test_discounted_greedy_prefers_near_mass_and_respects_the_horizon():
    spec = EnvSpec(16, 16, horizon_steps=10)
    b = np.full(256, 1e-5)
    b[spec.label(15, 15)] = 0.3
    b[spec.label(3, 2)] = 0.2
    here = spec.label(2, 2)
    plain = make_policy("greedy", spec=spec, path="straight")
    disc = make_policy("greedy-discounted", spec=spec, discount=0.8, path="straight")
    assert plain.act(obs_for(spec, b, here), {}) == spec.step_towards((2, 2), (15, 15))
    assert disc.act(obs_for(spec, b, here), {}) == spec.step_towards((2, 2), (3, 2))
    # discount 1 is greedy plus the horizon: 13 moves cannot be made in 10 steps.
    flat = make_policy("greedy-discounted", spec=spec, discount=1.0, path="straight")
    assert flat.act(obs_for(spec, b, here), {}) == spec.step_towards((2, 2), (3, 2))
    b[spec.label(3, 2)] = 1e-5
    b[spec.label(9, 9)] = 0.2  # 7 moves: reachable
    assert flat.act(obs_for(spec, b, here), {}) == spec.step_towards((2, 2), (9, 9))
    # ...but not with 8 of the 10 steps gone.
    assert flat.act(obs_for(spec, b, here, time=0.8), {}) != spec.step_towards((2, 2), (9, 9))


def test_random_is_seeded_and_uniform_over_allowed_moves():
    spec = EnvSpec(6, 6)
    pol = make_policy("random", spec=spec)
    b = np.full(36, 1 / 36)
    corner = obs_for(spec, b, spec.label(0, 0))
    pol.reset(seed=5)
    first = [pol.act(corner, {}) for _ in range(400)]
    pol.reset(seed=5)
    assert [pol.act(corner, {}) for _ in range(400)] == first
    counts = np.bincount(first, minlength=9)
    allowed = spec.move_mask(spec.label(0, 0)).astype(bool)
    assert counts[~allowed].sum() == 0  # only the 4 on-grid moves from the corner
    assert counts[allowed].min() > 400 / 4 * 0.7
    cell = make_policy("random", spec=EnvSpec(6, 6, action_mode="cell"))
    cell.reset(seed=1)
    assert len({cell.act(corner, {}) for _ in range(300)}) == 36


# ------------------------------------------------------------------------- patterns
def test_raster_line_is_8_connected_and_straight():
    line = raster_line((0.0, 0.0), (7.0, 3.0))
    assert line[-1] == (7, 3) and len(line) == 7
    steps = np.diff(np.array([(0, 0)] + line), axis=0)
    assert np.abs(steps).max() <= 1 and (steps[:, 0] == 1).all()
    for x, y in line:  # within half a cell of the true line
        assert abs(y - 3 / 7 * x) <= 0.5 + 1e-9


@pytest.mark.parametrize("spacing", [1, 2, 3])
def test_sweep_track_geometry(spacing):
    x0, y0, w, h = 2, 3, 9, 7
    track = sweep_track(x0, y0, w, h, spacing, along_x=True)
    arr = np.array(track)
    assert np.abs(np.diff(arr, axis=0)).max() <= 1  # one move per cell
    assert (arr[:, 0] >= x0).all() and (arr[:, 0] < x0 + w).all()
    assert (arr[:, 1] >= y0).all() and (arr[:, 1] < y0 + h).all()
    rows = sorted({y for x, y in track if sum(1 for _, yy in track if yy == y) == w})
    # full-length tracks S apart (the last one possibly closer), the first S // 2 in
    assert rows[0] == y0 + spacing // 2
    gaps = np.diff(rows)
    assert (gaps[:-1] == spacing).all() and 1 <= gaps[-1] <= spacing
    # alternating directions, joined at the ends
    for j, y in enumerate(rows):
        xs = [x for x, yy in track if yy == y]
        forward = list(range(x0, x0 + w))
        assert xs == (forward if j % 2 == 0 else forward[::-1])
    # every cell is within S/2 of a track (coverage 1)
    for y in range(y0, y0 + h):
        assert min(abs(y - r) for r in rows) <= spacing / 2


def test_expanding_square_track_geometry():
    track = expanding_square_track((10, 10), 2, extent=9)
    arr = np.array(track)
    d = np.diff(arr, axis=0)
    assert (np.abs(d).sum(axis=1) == 1).all()  # straight legs, one cell per move
    # run lengths of the directions: S, S, 2S, 2S, 3S, 3S, ...
    legs, cur, n = [], tuple(d[0]), 0
    for step in map(tuple, d):
        if step == cur:
            n += 1
        else:
            legs.append((cur, n))
            cur, n = step, 1
    legs.append((cur, n))
    assert [n for _, n in legs] == [2 * ((i + 2) // 2) for i in range(len(legs))]
    dirs = [leg[0] for leg in legs]
    assert dirs[:4] == [(0, 1), (1, 0), (0, -1), (-1, 0)]  # north first, turning right
    for a, b in zip(dirs, dirs[1:], strict=False):  # every turn is 90 degrees right
        assert (a[0] * b[1] - a[1] * b[0]) == -1
    # rotated / mirrored variants for other sonars
    rot = expanding_square_track((10, 10), 2, extent=9, rotation=1)
    assert tuple(np.array(rot[1]) - np.array(rot[0])) == (1, 0)
    mir = expanding_square_track((10, 10), 2, extent=9, mirror=True)
    assert tuple(np.array(mir[3]) - np.array(mir[2])) == (-1, 0)  # turns left: N then W


def test_sector_track_geometry():
    datum, R = (20, 20), 6.0
    track = sector_track(datum, R, heading_deg=0.0)
    arr = np.array(track)
    assert np.abs(np.diff(arr, axis=0)).max() <= 1
    at_datum = [i for i, c in enumerate(track) if c == datum]
    assert at_datum[0] == 0 and at_datum[-1] == len(track) - 1 and len(at_datum) == 4
    tips = []
    for a, b in zip(at_datum, at_datum[1:], strict=False):  # each triangle
        tri = arr[a : b + 1] - datum
        r = np.hypot(tri[:, 0], tri[:, 1])
        assert r.max() <= R + 0.75  # nothing beyond the radius
        far = tri[r >= R - 0.75]
        ang = np.degrees(np.arctan2(far[:, 0], far[:, 1])) % 360  # compass bearing
        tips.append(ang)
        assert len(tri) - 1 <= 3 * R + 3  # three legs of R
    # Equilateral triangles: vertices at bearings 0 and 60 (out on 0, across on 120), then
    # 240 and 300 (through the datum on 240, across on 0), then 120 and 180.
    def has(angles, bearing):
        return np.min(np.abs((angles - bearing + 180) % 360 - 180)) < 12

    def within(angles, lo, hi):  # every bearing in [lo - 12, hi + 12]
        off = (angles - lo + 180) % 360 - 180
        return off.min() >= -12 and off.max() <= hi - lo + 12

    for tip, (lo, hi) in zip(tips, [(0, 60), (240, 300), (120, 180)], strict=True):
        assert has(tip, lo) and has(tip, hi) and within(tip, lo, hi)
    turned = np.array(sector_track(datum, R, heading_deg=30.0)) - datum
    far = turned[np.hypot(turned[:, 0], turned[:, 1]) >= R - 0.75]
    bearings = np.degrees(np.arctan2(far[:, 0], far[:, 1])) % 360
    assert has(bearings, 30) and has(bearings, 90) and not has(bearings, 0)


@pytest.mark.parametrize("mode", ["move", "cell"])
@pytest.mark.parametrize("cls", [SweepPolicy, ExpandingSquarePolicy, SectorPolicy])
def test_patterns_follow_their_track_in_the_env(mode, cls):
    """In the env the sonar reaches the track's start (move mode: by a shortest path; cell
    mode: at once) and then visits its cells in order, never leaving the grid."""
    env = SubSearchEnv(scenario="benchmark", horizon_steps=48, action_mode=mode)
    spec = EnvSpec.of(env)
    compared = 0
    for seed in (0, 4, 5):
        pol = cls(spec)
        obs, info = env.reset(seed=seed)
        pol.reset()
        datum = int(np.argmax(obs["belief"]))
        cells = [int(env.core.sonar_cell[0, 0])]
        plans = []  # (decision index, track)
        done = False
        while not done:
            a = pol.act(obs, info)
            if pol.n_plans > len(plans):
                plans.append((len(cells) - 1, [int(c) for c in pol.tracks[0]]))
            obs, _, term, trunc, info = env.step(a)
            assert not info["off_grid"]
            cells.append(int(env.core.sonar_cell[0, 0]))
            done = term or trunc
        _, track = plans[0]
        if cls is not SweepPolicy:
            assert track[0] == datum  # these patterns start at the datum
        arrive = 1 if mode == "cell" else cheb(spec, cells[0], track[0])
        if len(cells) <= arrive:  # found on the way there
            continue
        assert cells[arrive] == track[0]
        stop = plans[1][0] if len(plans) > 1 else len(cells) - 1
        visited = cells[arrive : stop + 1]
        m = min(len(track), len(visited))
        assert visited[:m] == track[:m]
        if len(plans) > 1:  # re-drawn only when the track was finished
            assert len(visited) == len(track)
        compared += m
    assert compared >= 30  # enough of the tracks was checked


def test_sweep_area_is_the_effort_limited_rectangle_about_the_datum():
    env = SubSearchEnv(scenario="benchmark", horizon_steps=48)
    spec = EnvSpec.of(env)
    pol = SweepPolicy(spec)
    obs, _ = env.reset(seed=2)
    pol.act(obs, {})
    from agents.base import TeamView

    view = TeamView(np.asarray(obs["belief"], float), np.array([0]), 0.0, None)
    x0, y0, w, h = pol.rectangle(view)
    dx, dy = spec.xy(int(np.argmax(obs["belief"])))
    assert x0 <= dx < x0 + w and y0 <= dy < y0 + h  # about the datum
    assert abs(dx - (x0 + (w - 1) / 2)) <= 1 and abs(dy - (y0 + (h - 1) / 2)) <= 1
    # area ~ effort: 48 steps at one cell per step, less the transit to a corner
    assert 25 <= w * h <= 48
    assert len(pol.tracks[0]) == w * h  # S = 1: the track is every cell of it once
    # the start is the corner nearest the sonar
    here = spec.xy(int(env.core.sonar_cell[0, 0]))
    corners = [(x0, y0), (x0 + w - 1, y0), (x0, y0 + h - 1), (x0 + w - 1, y0 + h - 1)]
    first = spec.xy(int(pol.tracks[0][0]))
    assert first in corners
    assert max(abs(first[0] - here[0]), abs(first[1] - here[1])) == min(
        max(abs(c[0] - here[0]), abs(c[1] - here[1])) for c in corners
    )


def test_team_patterns_split_or_turn_the_geometry():
    from agents.base import TeamView

    spec = EnvSpec(24, 24, n_sonars=3, horizon_steps=40, sweep_width_m=(400.0,) * 3,
                   speed_ms=(2.0,) * 3, q=(1.0,) * 3)
    b = np.full(576, 1e-4)
    b[spec.label(12, 12)] = 0.5
    view = TeamView(b, np.array([spec.label(0, 0)] * 3), 0.0, None)
    sweep = SweepPolicy(spec)
    tracks = sweep.draw(view)
    sets = [set(t) for t in tracks]
    assert not (sets[0] & sets[1]) and not (sets[1] & sets[2]) and not (sets[0] & sets[2])
    x0, y0, w, h = sweep.rectangle(view)
    assert set().union(*sets) == {(x, y) for x in range(x0, x0 + w) for y in range(y0, y0 + h)}
    square = ExpandingSquarePolicy(spec, team="turned").draw(view)
    firsts = {tuple(np.array(t[1]) - np.array(t[0])) for t in square}
    assert firsts == {(0, 1), (1, 0), (0, -1)}  # turned by 0, 90, 180 degrees
    arcs = ExpandingSquarePolicy(spec).draw(view)  # default: one square shared in arcs
    assert arcs[0][0] == (12, 12) and not (set(arcs[0]) & set(arcs[1]))
    sector = SectorPolicy(spec, radius=5).draw(view)
    for k, t in enumerate(sector):  # first legs 120 k / K degrees apart
        p = np.array(t[4]) - (12, 12)
        bearing = math.degrees(math.atan2(p[0], p[1])) % 360
        assert abs((bearing - 40.0 * k + 180) % 360 - 180) < 15


def test_expanding_square_arcs_share_the_rings():
    from agents.patterns import expanding_square_arcs

    tracks = expanding_square_arcs((10, 10), 1, extent=4, n_sonars=3)
    for t in tracks:
        assert np.abs(np.diff(np.array(t), axis=0)).max() <= 1  # one move per cell
    cells = [c for t in tracks for c in t]
    assert len(cells) == len(set(cells))  # no cell swept twice
    square = {(10 + x, 10 + y) for x in range(-5, 6) for y in range(-5, 6)}
    assert set(cells) == square  # together: every ring up to half-side 5, once
    single = expanding_square_track((10, 10), 1, extent=5)  # half-side 5.5 > 5
    assert square <= set(single)


# ---------------------------------------------------------------------- multi-sonar
@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("mode", ["move", "cell"])
def test_team_policies_play_the_pettingzoo_env(name, mode):
    from subsearch_env import parallel_env

    env = parallel_env(n_sonars=3, scenario="benchmark", horizon_steps=16, action_mode=mode)
    pol = make_policy(name, env=env)
    assert pol.spec.n_sonars == 3 and pol.spec.agents == tuple(env.possible_agents)
    obs, infos = env.reset(seed=1)
    pol.reset(seed=1)
    steps = 0
    while env.agents:
        actions = pol.act(obs, {a: {k: v for k, v in i.items() if k != "target_cell"}
                                for a, i in infos.items()})
        assert set(actions) == set(env.agents)
        for agent, a in actions.items():
            assert env.action_space(agent).contains(np.int64(a))
        obs, _, _, _, infos = env.step(actions)
        assert not any(i["off_grid"] for i in infos.values())
        steps += 1
    assert steps >= 1


def test_team_greedy_sonars_take_distinct_cells_in_the_env():
    from subsearch_env import parallel_env

    env = parallel_env(n_sonars=3, scenario="benchmark", horizon_steps=12, action_mode="cell")
    pol = make_policy("greedy", env=env)
    obs, infos = env.reset(seed=2)
    while env.agents:
        actions = pol.act(obs, infos)
        assert len(set(actions.values())) == 3  # never two sonars on one cell
        b = obs["sonar_0"]["belief"]
        top3 = np.sort(b)[-3:]
        chosen = np.sort(b[list(actions.values())])
        np.testing.assert_allclose(chosen, top3, rtol=1e-5)  # the three most probable
        obs, _, _, _, infos = env.step(actions)
