"""Tests of the evaluation harness (train/evaluate.py, ``subsearch evaluate``) and of the
search theory the baselines must reproduce: Blackwell (greedy on p q is optimal for a
stationary target), Koopman (random search), and the ranking on ``benchmark``."""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest

from subsearch_env import SubSearchVectorEnv
from train.cli import main
from train.evaluate import (
    EpisodeRecords,
    bootstrap_ci,
    episode_seeds,
    evaluate,
    paired_text,
    play,
    summarise,
)

PNG = b"\x89PNG\r\n\x1a\n"

#: A stationary target whose position is random with the belief's own distribution: it
#: sinks from 200 m above a 300 m seabed (about 5 minutes) while the current perturbation
#: (0.05-0.30 m/s, heading uniform) carries it sideways, and rests on the bottom long before
#: the first search at t0 = 10 min. The particle filter draws its particles from the same
#: model, so the belief is calibrated; with no resampling its reweighting is exact Bayes.
BLACKWELL = dict(
    mean_current_ms=(0.0, 0.0), randomize=False, initial_velocity_ms=(0.0, 0.0, 0.0),
    mass_excess=0.03, seabed_depth_m=300.0, initial_position_m=(160.0, 160.0, -100.0),
    grid_shape=(8, 8), cell_size_m=40.0, t0_s=600.0, step_s=60.0, drift_dt_s=60.0,
    horizon_steps=64, belief_mode="particle", n_particles=2000, resample_threshold=0.0,
    detection_model="definite",
)

#: Koopman's random search: a target somewhere on a 3 x 3 grid, a sensor sweeping a small
#: fraction of a cell per look (FIFISH V6: W = 20 m at 0.5 m/s, 450 s per look in a 300 m cell:
#: coverage W L / a = 0.05 per look), looks at uniformly random cells.
KOOPMAN = dict(
    mean_current_ms=(0.0, 0.0), perturbation_speed_ms=(0.0, 0.0), randomize=False,
    initial_velocity_ms=(0.0, 0.0, 0.0), mass_excess=0.0,
    initial_position_m=(450.0, 450.0, -1000.0), grid_shape=(3, 3), cell_size_m=300.0,
    step_s=450.0, horizon_steps=80, detection_model="exponential", equipment=["fifish-v6"],
)


def ci_of_mean(x, seed=0):
    return bootstrap_ci(np.asarray(x, float), seed)


# ---------------------------------------------------------------------- search theory
def test_blackwell_greedy_mean_looks_match_the_sorted_probabilities():
    """Stationary target, cell mode, no travel cost, equal costs: greedy on p q searches the
    cells in decreasing prior probability (Blackwell's optimal order), and its Monte Carlo
    mean number of looks matches sum_k k p_(k) (q = 1) within the CI."""
    n = 360
    seeds = episode_seeds(11, n)
    kw = dict(scenario="paper-neutral", action_mode="cell", travel_cost=False,
              overrides=BLACKWELL, batch=120)
    greedy = play("greedy", seeds, **kw)
    assert greedy.detected.all()  # 64 looks cover the grid
    # The analytic value of each episode from its own prior (the first observation).
    venv = SubSearchVectorEnv(n, scenario="paper-neutral", action_mode="cell",
                              travel_cost=False, **BLACKWELL)
    obs, _ = venv.reset(seed=seeds)
    p = -np.sort(-obs["belief"].astype(np.float64), axis=1)
    expected = (p * np.arange(1, p.shape[1] + 1)).sum(axis=1)
    looks = greedy.steps.astype(float)
    lo, hi = ci_of_mean(looks - expected)
    assert lo <= 0.0 <= hi, (looks.mean(), expected.mean(), lo, hi)
    assert hi - lo < 1.2  # a CI narrow enough to mean something (E[looks] ~ 7)
    assert 5.0 < expected.mean() < 10.0
    # Optimality: on the same episodes other orders take more looks.
    for other in ("sweep", "random"):
        rec = play(other, seeds[:120], **kw)
        d = rec.steps.astype(float) - looks[:120]
        assert ci_of_mean(d)[0] > 0.0, other


def test_blackwell_greedy_order_is_decreasing_prior():
    """The cells greedy searches, in order, have non-increasing prior probability."""
    from agents import make_policy
    from subsearch_env import SubSearchEnv

    env = SubSearchEnv(scenario="paper-neutral", action_mode="cell", travel_cost=False,
                       **BLACKWELL)
    pol = make_policy("greedy", env=env)
    for seed in range(5):
        obs, info = env.reset(seed=seed)
        prior = obs["belief"].astype(np.float64)
        pol.reset()
        searched = []
        done = False
        while not done:
            a = pol.act(obs, info)
            searched.append(a)
            obs, _, term, trunc, info = env.step(a)
            done = term or trunc
        assert len(set(searched)) == len(searched)  # never the same cell twice (q = 1)
        assert np.all(np.diff(prior[searched]) <= 1e-9)


def test_koopman_random_search():
    """Random search: POD = 1 - exp(-W L / A) within Monte Carlo error (L the total track,
    A the area), in the limit of small coverage per look that Koopman's law describes."""
    n = 1200
    rec = play("random", episode_seeds(5, n), scenario="paper-neutral", action_mode="cell",
               travel_cost=False, overrides=KOOPMAN, batch=600)
    W, v, t_i, looks = 20.0, 0.5, 450.0, 80
    area = 9 * 300.0**2
    pod = 1.0 - math.exp(-W * v * t_i * looks / area)
    lo, hi = ci_of_mean(rec.detected.astype(float))
    assert lo <= pod <= hi, (rec.detected.mean(), pod, lo, hi)
    assert 0.3 < pod < 0.45 and hi - lo < 0.07
    # The grid's exact value, 1 - (1 - q / 9)^n with q = 1 - exp(-c), is within the CI too.
    q = 1.0 - math.exp(-W * v * t_i / 300.0**2)
    assert lo <= 1.0 - (1.0 - q / 9) ** looks <= hi


def _separated(greedy_like, rnd):
    return greedy_like["success_ci"][0] > rnd["success_ci"][1]


@pytest.mark.parametrize("mode", ["move"])
def test_greedy_and_patterns_beat_random_on_benchmark(mode):
    ev = evaluate("benchmark", episodes=80, seed=3, action_mode=mode, batch=80)
    s = ev.summary
    for name in ("greedy", "greedy-discounted", "sweep", "expanding-square", "sector"):
        assert _separated(s[name], s["random"]), (name, s[name]["success_ci"],
                                                  s["random"]["success_ci"])


@pytest.mark.slow
@pytest.mark.skipif(os.environ.get("SUBSEARCH_FULL") != "1", reason="set SUBSEARCH_FULL=1")
@pytest.mark.parametrize("mode", ["move", "cell"])
def test_greedy_and_patterns_beat_random_on_benchmark_long(mode):
    ev = evaluate("benchmark", episodes=300, seed=4, action_mode=mode, batch=100)
    s = ev.summary
    for name in ("greedy", "greedy-discounted", "sweep", "expanding-square", "sector"):
        assert _separated(s[name], s["random"]), name


# ---------------------------------------------------------------------- protocol
def test_episode_seeds_are_prefix_stable_and_distinct():
    a, b = episode_seeds(0, 50), episode_seeds(0, 20)
    assert a[:20] == b and len(set(a)) == 50
    assert not set(episode_seeds(1, 50)) & set(a)


def test_batching_does_not_change_the_episodes():
    """Every policy plays the same episodes whatever the batch: seed s, same target."""
    seeds = episode_seeds(2, 7)
    kw = dict(scenario="benchmark", overrides={"horizon_steps": 16})
    for name in ("greedy", "random", "sweep"):
        one = play(name, seeds, batch=1, **kw)
        many = play(name, seeds, batch=3, **kw)
        for field in ("detected", "time_to_detect_s", "cost", "ret", "steps"):
            np.testing.assert_array_equal(getattr(one, field), getattr(many, field))


def test_the_evaluator_never_passes_the_target(monkeypatch):
    import agents

    seen = []

    class Spy(agents.GreedyPolicy):
        def act(self, observation, info):
            seen.append(set(info))
            return super().act(observation, info)

    monkeypatch.setitem(agents.POLICIES, "greedy", Spy)
    play("greedy", episode_seeds(0, 3), scenario="benchmark",
         overrides={"horizon_steps": 6}, batch=2)
    assert seen and all("target_cell" not in keys for keys in seen)
    assert all({"elapsed_s", "detected", "action_mask"} <= keys for keys in seen)


def test_summary_statistics_on_known_records():
    window = 10.0
    rec = EpisodeRecords(
        seeds=np.arange(4),
        detected=np.array([True, False, True, True]),
        time_to_detect_s=np.array([2.0, np.nan, 4.0, 9.0]),
        cost=np.array([1.0, 2.0, 1.0, 2.0]),
        ret=np.array([0.5, -1.0, 0.3, 0.0]),
        steps=np.array([1, 5, 2, 4]),
    )
    ref = EpisodeRecords(
        seeds=np.arange(4),
        detected=np.array([False, False, True, True]),
        time_to_detect_s=np.array([np.nan, np.nan, 3.0, 9.0]),
        cost=np.ones(4), ret=np.zeros(4), steps=np.ones(4, dtype=int),
    )
    out = summarise({"greedy": ref, "x": rec}, window, seed=0,
                    curve_times_s=np.array([0.0, 2.0, 5.0, 10.0]))
    x = out["x"]
    assert x["success_rate"] == 0.75
    assert x["mean_time_to_detect_s"] == pytest.approx(5.0)
    assert x["median_time_to_detect_s"] == pytest.approx(4.0)
    assert x["restricted_mean_time_s"] == pytest.approx((2 + 10 + 4 + 9) / 4)
    assert x["mean_cost"] == 1.5 and x["cost_per_success"] == pytest.approx(6.0 / 3)
    assert x["paired_success_diff_vs_greedy"][0] == pytest.approx(0.25)
    assert x["detection_curve"]["probability"] == [0.0, 0.25, 0.5, 0.75]
    assert out["greedy"]["paired_success_diff_vs_greedy"] == [0.0, 0.0, 0.0]
    lo, hi = x["success_ci"]
    assert 0.0 <= lo <= 0.75 <= hi <= 1.0


def test_against_pairs_every_policy_with_a_second_one_too():
    """``against``: each policy's paired differences with that policy as well as greedy's
    (the greedy ones unchanged by it); an unknown name is refused."""
    window = 10.0

    def rec(detected, ttd):
        return EpisodeRecords(seeds=np.arange(4), detected=np.array(detected),
                              time_to_detect_s=np.array(ttd), cost=np.ones(4),
                              ret=np.zeros(4), steps=np.ones(4, dtype=int))

    records = {"greedy": rec([False, False, True, True], [np.nan, np.nan, 3.0, 9.0]),
               "a": rec([True, False, True, False], [2.0, np.nan, 4.0, np.nan]),
               "b": rec([True, True, True, True], [1.0, 5.0, 4.0, 8.0])}
    plain = summarise(records, window, seed=0)
    out = summarise(records, window, seed=0, against="a")
    assert out["b"]["paired_success_diff_vs_against"][0] == pytest.approx(0.5)
    # restricted times: b (1, 5, 4, 8), a (2, 10, 4, 10)
    assert out["b"]["paired_restricted_time_diff_vs_against_s"][0] == pytest.approx(-2.0)
    assert out["a"]["paired_success_diff_vs_against"] == [0.0, 0.0, 0.0]
    # greedy (F, F, T, T) against a (T, F, T, F): one more and one fewer; times (10, 10, 3, 9)
    assert out["greedy"]["paired_success_diff_vs_against"][0] == pytest.approx(0.0)
    assert out["greedy"]["paired_restricted_time_diff_vs_against_s"][0] == pytest.approx(1.5)
    for name in records:
        assert (out[name]["paired_success_diff_vs_greedy"]
                == plain[name]["paired_success_diff_vs_greedy"])
        assert "paired_success_diff_vs_against" not in plain[name]
    with pytest.raises(ValueError, match="against='c'"):
        summarise(records, window, against="c")


def test_against_in_the_cli_adds_a_column_and_a_key(tmp_path, capsys):
    args = ["evaluate", "--episodes", "4", "--policies", "greedy,sweep,random",
            "--set", "horizon_steps=8", "--seed", "3", "--no-progress", "--batch", "4"]
    assert main(args + ["--against", "sweep", "--json", str(tmp_path / "a.json")]) == 0
    data = json.loads((tmp_path / "a.json").read_text())
    assert data["against"] == "sweep"
    assert data["policies"]["sweep"]["paired_success_diff_vs_against"] == [0.0, 0.0, 0.0]
    md = (tmp_path / "a.md").read_text()
    assert "Δ success vs sweep [95% CI]" in md
    assert all(line.count("|") == 11 for line in md.splitlines() if line.startswith("|"))
    assert main(args + ["--json", str(tmp_path / "b.json")]) == 0
    assert "against" not in json.loads((tmp_path / "b.json").read_text())
    capsys.readouterr()
    assert main(args + ["--against", "oracle"]) == 2
    assert "against='oracle'" in capsys.readouterr().err


def test_bootstrap_ci_is_deterministic_and_covers():
    rng = np.random.default_rng(0)
    x = rng.normal(3.0, 1.0, 400)
    assert bootstrap_ci(x, 7) == bootstrap_ci(x, 7)
    lo, hi = bootstrap_ci(x, 7)
    half = 1.96 / math.sqrt(400)
    assert lo < x.mean() < hi and abs((hi - lo) / 2 - half) < 0.25 * half
    assert bootstrap_ci(np.ones(5), 0) == (1.0, 1.0)


def test_same_seed_writes_identical_json_and_all_outputs(tmp_path):
    """The same evaluation twice writes the same JSON bytes; Markdown and PNG beside it."""
    args = ["evaluate", "--episodes", "6", "--policies", "greedy,sweep,random",
            "--set", "horizon_steps=12", "--seed", "9", "--no-progress", "--batch", "4"]
    paths = []
    for i in range(2):
        path = tmp_path / f"run{i}.json"
        assert main(args + ["--json", str(path)]) == 0
        paths.append(path)
    assert paths[0].read_bytes() == paths[1].read_bytes()
    data = json.loads(paths[0].read_text())
    assert data["scenario"] == "benchmark" and data["episodes"] == 6 and data["seed"] == 9
    assert set(data["policies"]) == {"greedy", "sweep", "random"}
    for entry in data["policies"].values():
        for key in ("success_rate", "success_ci", "mean_time_to_detect_s",
                    "restricted_mean_time_s", "mean_cost", "mean_return",
                    "paired_success_diff_vs_greedy"):
            assert key in entry
        assert len(entry["success_ci"]) == 2 and len(entry["paired_success_diff_vs_greedy"]) == 3
    md = (tmp_path / "run0.md").read_text()
    assert "| greedy |" in md and "| random |" in md and "success" in md
    assert (tmp_path / "run0.png").read_bytes()[:8] == PNG
    leftovers = [p for p in os.listdir(tmp_path) if ".tmp" in p]
    assert leftovers == []
    # A different seed plays other episodes.
    other = tmp_path / "other.json"
    assert main([a if a != "9" else "10" for a in args] + ["--json", str(other)]) == 0
    assert other.read_bytes() != paths[0].read_bytes()


def test_cli_errors_are_clean(capsys, tmp_path):
    assert main(["evaluate", "--policies", "greedy,nonsense"]) == 2
    assert "nonsense" in capsys.readouterr().err
    assert main(["evaluate", "--episodes", "2", "--no-progress",
                 "--json", str(tmp_path / "missing" / "x.json")]) == 2
    err = capsys.readouterr().err
    assert "does not exist" in err and "Traceback" not in err
    assert main(["evaluate", "--help"]) == 0
    out = capsys.readouterr().out
    for opt in ("--episodes", "--policies", "--sonars", "--json", "--seed", "examples:"):
        assert opt in out


# ---------------------------------------------------------------------- multi-sonar
def test_team_evaluation_with_one_sonar_matches_the_vector_env():
    """The PettingZoo path with K = 1 plays exactly the single-sonar episodes."""
    from train.evaluate import _make_env_kwargs, _play_team

    seeds = episode_seeds(6, 5)
    env_kw = _make_env_kwargs("move", None, {"horizon_steps": 16})
    for name in ("greedy", "sector", "random"):
        team = _play_team(name, seeds, "benchmark", 1, env_kw, {}, None)
        single = play(name, seeds, scenario="benchmark", overrides={"horizon_steps": 16},
                      batch=5)
        np.testing.assert_array_equal(team.detected, single.detected)
        np.testing.assert_array_equal(team.steps, single.steps)
        np.testing.assert_allclose(team.ret, single.ret)
        np.testing.assert_allclose(team.cost, single.cost)


def test_multi_sonar_evaluation(tmp_path):
    path = tmp_path / "team.json"
    code = main(["evaluate", "--sonars", "3", "--episodes", "30", "--seed", "1",
                 "--policies", "greedy,greedy-discounted,expanding-square,random",
                 "--no-progress", "--json", str(path)])
    assert code == 0
    data = json.loads(path.read_text())
    assert data["sonars"] == 3
    p = data["policies"]
    assert p["greedy"]["success_rate"] > p["random"]["success_rate"]
    # three platforms cost about three times one: the cost is the team's
    one = evaluate("benchmark", ["greedy"], episodes=30, seed=1)
    ratio = p["greedy"]["mean_cost"] / one.summary["greedy"]["mean_cost"]
    assert 2.0 < ratio < 3.5


def test_workers_play_the_same_episodes_and_write_the_same_json(tmp_path, capsys):
    """evaluate(workers=2) / --workers 2: the seeds shared among two processes, the same
    records and the same JSON to the byte as one process, for one sonar (the vector env,
    the shipped network and the planner among the policies) and for a team; a count below 1
    is refused, naming the field."""
    kw = dict(episodes=5, seed=4, overrides={"horizon_steps": 16})
    for sonars, policies in ((1, ["greedy", "random", "planner", "ppo"]),
                             (3, ["greedy", "planner"])):
        one = evaluate("benchmark", policies, sonars=sonars, batch=2, **kw)
        two = evaluate("benchmark", policies, sonars=sonars, batch=2, workers=2, **kw)
        assert one.to_json() == two.to_json()
        for name in one.records:
            for f in EpisodeRecords.__dataclass_fields__:
                np.testing.assert_array_equal(getattr(one.records[name], f),
                                              getattr(two.records[name], f))
    assert len(set(one.records["greedy"].steps.tolist())) > 1  # not all episodes alike
    with pytest.raises(ValueError, match="workers=0"):
        evaluate("benchmark", ["greedy"], episodes=2, workers=0)
    assert main(["evaluate", "--episodes", "2", "--workers", "0", "--no-progress"]) == 2
    assert "--workers" in capsys.readouterr().err


def test_default_policies_leave_out_the_planner_where_it_cannot_play():
    from subsearch_env.scenario import load_scenario
    from train.evaluate import DEFAULT_POLICIES, default_policies

    bench, paper = load_scenario("benchmark"), load_scenario("paper-drift")
    assert default_policies(bench) == list(DEFAULT_POLICIES)
    for case in ((paper,), (bench, "cell"), (bench, "move", 2)):
        assert default_policies(*case) == [n for n in DEFAULT_POLICIES if n != "planner"]


def test_paired_text_is_the_mean_difference_and_its_ci():
    """paired_text: the paired mean difference in pp with the bootstrap CI of bootstrap_ci."""
    x = np.array([1, 1, 0, 1, 0, 1, 1, 0], dtype=bool)
    y = np.array([0, 1, 0, 1, 1, 0, 0, 0], dtype=bool)
    lo, hi = bootstrap_ci(x.astype(float) - y, seed=0)
    assert paired_text(x, y) == f"+25.0 [{100 * lo:+.1f}, {100 * hi:+.1f}] pp"
    assert paired_text(y, y) == "+0.0 [+0.0, +0.0] pp"


def test_policy_set_reaches_the_constructor_and_is_recorded(tmp_path, capsys):
    """--policy-set NAME.KEY=VALUE: a constructor argument of a played policy, recorded in
    the JSON's settings and checked by the policy itself; an argument the policy does not
    take, a policy not played and a malformed option are clean errors."""
    args = ["evaluate", "--episodes", "3", "--policies", "greedy,planner", "--set",
            "horizon_steps=6", "--no-progress"]
    path = tmp_path / "p.json"
    assert main(args + ["--policy-set", "planner.width=8", "--policy-set",
                        "planner.replan_every=2", "--json", str(path)]) == 0
    settings = json.loads(path.read_text())["settings"]
    assert settings["policy_kwargs"] == {"planner": {"replan_every": 2, "width": 8}}
    capsys.readouterr()
    for option, message in [("planner.width=0", "width=0"),
                            ("planner.depth=3", "'depth' is not an option of planner"),
                            ("sweep.spacing=2", "'sweep', which is not one of the policies"),
                            ("planner=3", "expected NAME.KEY=VALUE")]:
        assert main(args + ["--policy-set", option]) == 2, option
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err, (option, err)
