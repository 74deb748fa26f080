"""subsearch train / the PPO policy / render: short CI-safe runs (a few thousand steps)."""

import dataclasses
import json
import tempfile
from pathlib import Path

import numpy as np
import pytest
import torch

from agents import make_policy
from agents.ppo import PRETRAINED_DIR, load_network, load_sb3
from subsearch_env import SubSearchEnv, parallel_env
from train.play import TRAIN_SEED_BASE, VALIDATION_SEED_BASE, train_seeds, validation_seeds
from train.ppo import Args, train

SHORT = ["horizon_steps=12"]


def _args(out, **kw):
    base = dict(out=str(out), set=SHORT, total_timesteps=1024, num_envs=8, n_steps=32,
                batch_size=128, n_epochs=1, checkpoint_every=512, eval_every=512,
                eval_episodes=8, progress=False, tensorboard=False)
    base.update(kw)
    return Args(**base)


def _script(name: str):
    """``scripts/NAME.py`` loaded as a module."""
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "scripts" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    return script


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("k1")
    return train(_args(out, tensorboard=True))


def _play(policy, env, seed=0):
    obs, info = env.reset(seed=seed)
    done, steps = False, 0
    while not done:
        a = policy.act(obs, info)
        assert env.action_space.contains(a)
        obs, _, term, trunc, info = env.step(a)
        done, steps = term or trunc, steps + 1
    return steps


def test_run_writes_checkpoint_that_loads_and_acts(run):
    assert run.num_timesteps >= 1024
    model = load_sb3(run.checkpoint)
    assert model.num_timesteps == run.num_timesteps
    env = SubSearchEnv(scenario="benchmark", horizon_steps=12)
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(int(action))
    assert _play(make_policy("ppo", env=env, path=run.checkpoint), env) == 12
    assert (run.out / "best.zip").is_file() and run.validation
    assert any((run.out / "tb").rglob("events.out.tfevents.*"))


def test_exported_weights_load_safely_and_act(run):
    state = torch.load(run.policy, weights_only=True)
    assert all(isinstance(v, torch.Tensor) for v in state.values())
    card = json.loads(Path(run.policy).with_suffix(".json").read_text())
    assert card["env"]["n_sonars"] == 1 and card["training"]["num_timesteps"] == run.num_timesteps
    env = SubSearchEnv(scenario="benchmark", horizon_steps=12)
    assert list(card["observation_space"]) == list(env.observation_space.spaces)
    policy = make_policy("ppo", env=env, path=run.policy)
    assert _play(policy, env, seed=3) == 12


def test_resume_continues_the_step_count(run, tmp_path):
    import shutil

    out = tmp_path / "resumed"
    shutil.copytree(run.out, out)
    res = train(_args(out, total_timesteps=run.num_timesteps + 512, resume=True))
    assert res.num_timesteps == run.num_timesteps + 512
    assert load_sb3(out / "checkpoint.zip").num_timesteps == res.num_timesteps


def test_interrupted_run_leaves_a_loadable_checkpoint(tmp_path):
    from stable_baselines3.common.callbacks import BaseCallback

    class Interrupt(BaseCallback):
        def _on_step(self):
            if self.model.num_timesteps >= 400:
                raise KeyboardInterrupt
            return True

    with pytest.raises(KeyboardInterrupt):
        train(_args(tmp_path, total_timesteps=100_000, eval_every=0),
              extra_callbacks=[Interrupt()])
    model = load_sb3(tmp_path / "checkpoint.zip")
    assert 400 <= model.num_timesteps < 100_000
    net, card = load_network(tmp_path / "policy.pt")
    assert card["training"]["num_timesteps"] == model.num_timesteps


def test_plain_ppo_runs(tmp_path):
    res = train(_args(tmp_path, algo="ppo", total_timesteps=256, eval_every=0))
    assert type(load_sb3(res.checkpoint)).__name__ == "PPO"


def test_team_training_and_evaluation(tmp_path):
    from train.evaluate import evaluate

    res = train(_args(tmp_path, sonars=2, num_envs=4, total_timesteps=512, eval_every=256,
                      eval_episodes=4))
    env = parallel_env(n_sonars=2, scenario="benchmark", horizon_steps=12)
    policy = make_policy("ppo", env=env, path=res.policy)
    obs, infos = env.reset(seed=0)
    actions = policy.act(obs, infos)
    assert set(actions) == set(env.agents)
    ev = evaluate("benchmark", ["greedy", "ppo"], episodes=3, sonars=2,
                  overrides={"horizon_steps": 12}, policy_kwargs={"ppo": {"path": res.policy}})
    assert ev.summary["ppo"]["episodes"] == 3
    # ppo:PATH names a checkpoint inline: several in one run, on the same episodes
    named = f"ppo:{res.policy}"
    ev2 = evaluate("benchmark", ["greedy", named], episodes=3, sonars=2,
                   overrides={"horizon_steps": 12})
    def same(summary):  # (NaN-safe; the label is the name)
        return json.dumps({k: v for k, v in summary.items() if k != "label"}, sort_keys=True)

    assert same(ev2.summary[named]) == same(ev.summary["ppo"])
    assert ev2.summary[named]["label"] == named
    assert json.loads(res.policy.with_suffix(".json").read_text())["decoding"] == "independent"
    assert policy.decoding == "independent"
    # --decoding distinct: validated so, and the exported card plays so
    res = train(_args(tmp_path / "distinct", sonars=2, num_envs=4, total_timesteps=256,
                      eval_every=256, eval_episodes=4, decoding="distinct"))
    card = json.loads(res.policy.with_suffix(".json").read_text())
    assert card["decoding"] == "distinct" and "--decoding distinct" in card["training"]["command"]
    assert make_policy("ppo", env=env, path=res.policy).decoding == "distinct"


def test_seed_ranges_are_disjoint():
    from train.evaluate import episode_seeds

    ev = episode_seeds(0, 1000)
    assert max(ev) < TRAIN_SEED_BASE
    assert TRAIN_SEED_BASE <= train_seeds(0) < VALIDATION_SEED_BASE - 10_000
    assert train_seeds(0, 0) != train_seeds(0, 1024)
    seeds = validation_seeds(0, 50)
    assert all(VALIDATION_SEED_BASE <= s < 2 * VALIDATION_SEED_BASE for s in seeds)


def test_render_writes_one_frame_per_step(tmp_path):
    from PIL import Image

    from train.cli import main

    out = tmp_path / "episode.gif"
    assert main(["render", "--policy", "greedy", "--seed", "2", "--out", str(out),
                 "--set", "horizon_steps=6"]) == 0
    env = SubSearchEnv(scenario="benchmark", horizon_steps=6)
    steps = _play(make_policy("greedy", env=env), env, seed=2)
    with Image.open(out) as im:
        assert im.n_frames == steps


@pytest.mark.parametrize("weights", sorted(PRETRAINED_DIR.glob("*.pt")), ids=lambda p: p.name)
def test_shipped_policy_loads_and_acts(weights):
    net, card = load_network(weights)
    k = card["env"]["n_sonars"]
    kw = dict(card["env"]["overrides"])
    if k == 1:
        env = SubSearchEnv(scenario=card["env"]["scenario"], **kw)
        space = env.observation_space
        assert make_policy("ppo", env=env).act(*env.reset(seed=0)) in range(9)
    else:
        env = parallel_env(n_sonars=k, scenario=card["env"]["scenario"], **kw)
        space = env.observation_space(env.possible_agents[0])
        obs, infos = env.reset(seed=0)
        assert set(make_policy("ppo", env=env).act(obs, infos)) == set(env.agents)
    assert {key: list(s.shape) for key, s in space.spaces.items()} == card["observation_space"]
    assert np.isfinite(float(next(iter(net.parameters())).detach().sum()))


def test_behaviour_cloning_warm_start_imitates_greedy(tmp_path, monkeypatch):
    """--bc-steps: the policy is fitted to greedy before PPO (which then runs as usual)."""
    from train.cloning import teacher_rollouts

    a = _args(tmp_path / "bc", bc_steps=512, bc_epochs=3, total_timesteps=512,
              set=SHORT + ["forecast_steps=2"])
    obs, actions, masks, returns = teacher_rollouts(a, 256)[:4]
    assert len(actions) == 256 and set(obs) >= {"belief", "forecast", "position"}
    assert masks[np.arange(256), actions].all() and np.isfinite(returns).all()
    res = train(a)
    stats = json.loads((res.out / "bc.json").read_text())
    assert stats["bc/samples"] == 512 and 0.0 <= stats["bc/agreement"] <= 1.0
    clone, card = load_network(res.out / "warm-start.pt")  # the warm start alone, safe format
    assert card["training"]["stage"].startswith("warm start") and card["validation"] is None
    assert res.num_timesteps >= 512
    # the card: the whole run's wall time beside the PPO stage's, the warm start's figures,
    # a command that a shell splits back into the same arguments
    t = json.loads(res.policy.with_suffix(".json").read_text())["training"]
    assert t["total_wall_time_s"] >= t["wall_time_s"] + t["bc"]["bc/wall_s"] - 0.2
    assert t["bc"]["bc/samples"] == 512
    import shlex

    assert shlex.split(t["command"])[:2] == ["subsearch", "train"]
    assert "forecast_steps=2" in shlex.split(t["command"])
    # --bc-data: the teacher's data is written once, then read back for the same settings
    from train.cloning import teacher_data

    cache = tmp_path / "teacher.npz"
    small = _args(tmp_path / "bc-c", bc_steps=64, bc_data=str(cache), set=SHORT)
    first = teacher_data(small)
    again = teacher_data(small)
    assert cache.is_file() and all(np.array_equal(x, y) for x, y in
                                   zip(first[1:], again[1:], strict=True))
    np.testing.assert_array_equal(first[0]["belief"], again[0]["belief"])
    with pytest.raises(ValueError, match="bc_data"):
        teacher_data(_args(tmp_path / "bc-c", bc_steps=64, bc_data=str(cache),
                           bc_policy="greedy-discounted", set=SHORT))
    # the planner's data records the planner's version: another version's cache is refused
    import agents.planner
    from train.cloning import _teacher_key

    plan = _args(tmp_path / "bc-p", bc_steps=64, bc_policy="planner", set=SHORT,
                 bc_data=str(tmp_path / "planner.npz"))
    assert _teacher_key(plan)["planner_version"] == agents.planner.PLANNER_VERSION
    assert "planner_version" not in _teacher_key(small)
    teacher_data(plan)  # written by this version, read back by it
    teacher_data(plan)
    monkeypatch.setattr(agents.planner, "PLANNER_VERSION", agents.planner.PLANNER_VERSION + 1)
    with pytest.raises(ValueError, match="planner_version"):
        teacher_data(plan)
    # the warm start is validated before PPO, for the record; the best is from PPO
    assert res.validation[0]["num_timesteps"] == 0
    assert json.loads((res.out / "best.json").read_text())["num_timesteps"] > 0
    env = SubSearchEnv(scenario="benchmark", horizon_steps=12, forecast_steps=2)
    assert _play(make_policy("ppo", env=env, path=res.policy), env) == 12
    with pytest.raises(ValueError, match="bc_policy='oracle'"):
        train(_args(tmp_path / "bc-oracle", bc_steps=8, bc_policy="oracle"))


def test_team_behaviour_cloning_takes_the_team_teachers_joint_actions(tmp_path):
    """K > 1: the samples are the team teacher's joint actions in the adapter PPO trains
    on, every sonar one sample; with agent_index the sonars' observations differ (one-hot
    ``agent``) though they start in one cell, and the trained policy plays the team env."""
    from subsearch_env import parallel_env
    from train.cloning import bc_seed, teacher_rollouts

    sets = SHORT + ["agent_index=true"]
    a = _args(tmp_path / "bc-team", sonars=3, num_envs=2, bc_steps=72, bc_epochs=2,
              total_timesteps=96, set=sets)
    obs, actions, masks, returns = teacher_rollouts(a, 72)[:4]
    assert len(actions) == 72 and obs["agent"].shape == (72, 3)
    np.testing.assert_array_equal(obs["agent"][:3], np.eye(3))
    # team 0 (slots 0-2) plays the parallel env's episode of its seed, greedy's joint plan
    env = parallel_env(n_sonars=3, scenario="benchmark", horizon_steps=12, agent_index=True)
    first, _ = env.reset(seed=bc_seed(a.seed))
    greedy, ob, t = make_policy("greedy", env=env), first, 0
    while env.agents:
        acts = greedy.act(ob, {})
        assert [acts[n] for n in env.possible_agents] == actions[t * 6 : t * 6 + 3].tolist()
        np.testing.assert_array_equal(ob["sonar_1"]["position"], obs["position"][t * 6 + 1])
        ob, *_ = env.step(acts)
        t += 1
    assert masks[np.arange(72), actions].all() and np.isfinite(returns).all()
    res = train(a)
    assert json.loads((res.out / "bc.json").read_text())["bc/samples"] == 72
    pol = make_policy("ppo", env=env, path=res.policy)
    assert set(pol.act(first, {})) == set(env.possible_agents)


def test_team_policy_starts_from_a_single_sonar_policy(run, tmp_path):
    """--init-policy: a K = 4 network starts as 4 copies of the single-sonar one."""
    from sb3_contrib import MaskablePPO

    from agents.ppo import load_network
    from agents.sb3_features import policy_kwargs, settings_for
    from train.cloning import init_from
    from train.play import make_train_env

    a = _args(tmp_path / "k4", sonars=4, num_envs=2)
    raw, venv = make_train_env(a)
    model = MaskablePPO("MultiInputPolicy", venv, n_steps=8, batch_size=16, device="cpu",
                        policy_kwargs=policy_kwargs(settings=settings_for(raw)))
    assert "features_extractor.net.head.0.weight" in init_from(model, run.policy)
    one, _ = load_network(run.policy)
    obs = venv.reset()
    team = {k: torch.as_tensor(np.asarray(v, dtype=np.float32)) for k, v in obs.items()}
    alone = {k: (v[:, 0] if k == "position" else v) for k, v in team.items()}
    with torch.no_grad():
        torch.testing.assert_close(model.policy.extract_features(team),  # shared extractor
                                   one.features_extractor.net(alone))


def test_dagger_rolls_in_the_clone_and_labels_with_the_teacher_from_there(tmp_path,
                                                                         monkeypatch):
    """--dagger-rounds: the clone plays up to the switch step, the planner takes over from
    the state it left (it plans again from there) and its steps are the samples; replayed
    alone in the Gymnasium env, the same student and teacher give the same samples."""
    from agents.networks import SearchActorCritic
    from agents.ppo import observation_tensors
    from agents.sb3_features import settings_for
    from train.cloning import dagger_rollouts, dagger_starts
    from train.play import make_train_env

    a = _args(tmp_path / "dagger", num_envs=1, dagger_episodes=3, bc_policy="planner",
              set=SHORT + ["forecast_steps=1"])
    torch.manual_seed(3)
    net = SearchActorCritic(settings_for(make_train_env(a)[0])).eval()
    obs, actions, masks, returns = dagger_rollouts(net, a, 0)[:4]
    seeds, switch = dagger_starts(a, 0, 12)
    assert switch.max() > 0  # a roll-in by the clone happened (uniform over 12 steps)
    env = SubSearchEnv(scenario="benchmark", horizon_steps=12, forecast_steps=1)
    planner = make_policy("planner", env=env)
    row = 0
    for s, k in zip(seeds, switch, strict=True):
        ob, info = env.reset(seed=s)
        planner.reset()
        for t in range(12):
            if t < k:
                with torch.no_grad():
                    act = int(net.act(observation_tensors(ob, batch=False),
                                      torch.as_tensor(info["action_mask"])[None])[0])
            else:
                if t == k:
                    planner.reset()
                act = planner.act(ob, info)
                np.testing.assert_array_equal(obs["belief"][row], ob["belief"])
                assert actions[row] == act and masks[row, act]
                row += 1
            ob, _, term, trunc, info = env.step(act)
            if term or trunc:
                break
    assert row == len(actions) > 0 and np.isfinite(returns).all()
    # in a training run: the rounds add their samples after the cloning stage (and without
    # TensorBoard, SB3 makes no log folder in the temp dir)
    temp = tmp_path / "temp"
    temp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(temp))
    monkeypatch.delenv("SB3_LOGDIR", raising=False)
    res = train(_args(tmp_path / "dagger-run", bc_steps=64, bc_epochs=1, dagger_rounds=1,
                      dagger_episodes=4, dagger_epochs=1, total_timesteps=256,
                      dagger_learning_rate=5e-4))
    stats = json.loads((res.out / "bc.json").read_text())
    assert stats["bc/samples"] == 64 and stats["bc/dagger_samples"] > 0
    assert not list(temp.glob("SB3-*"))
    with pytest.raises(ValueError, match="dagger_rounds=1 needs bc_steps"):
        train(_args(tmp_path / "dagger-bad", dagger_rounds=1))


def test_dagger_switch_from_draws_the_switch_in_the_episodes_end(tmp_path):
    """--dagger-switch-from f: the switch steps are uniform in [f * horizon, horizon), on the
    same seeds; f = 0 keeps the draws of before (u * horizon); a fraction outside [0, 1) is
    refused, naming the field."""
    import numpy as np

    from train.cloning import dagger_starts

    a0 = _args(tmp_path / "a", dagger_episodes=2000)
    a5 = _args(tmp_path / "b", dagger_episodes=2000, dagger_switch_from=0.5)
    seeds0, s0 = dagger_starts(a0, 1, 24)
    seeds5, s5 = dagger_starts(a5, 1, 24)
    assert seeds0 == seeds5
    ss = np.random.SeedSequence([int(a0.seed), 0xDA66E, 1])
    np.testing.assert_array_equal(s0, (np.random.default_rng(ss).random(2000) * 24).astype(int))
    assert s0.min() == 0 and s0.max() == 23
    assert s5.min() == 12 and s5.max() == 23 and set(np.unique(s5)) == set(range(12, 24))
    for bad in (1.0, -0.1, float("nan")):
        with pytest.raises(ValueError, match="dagger_switch_from"):
            train(_args(tmp_path / "bad", dagger_switch_from=bad))


def test_teacher_agreement_script_counts_the_networks_own_moves(run, tmp_path):
    """scripts/teacher_agreement.py: a network agrees with its own moves everywhere and with
    any other move nowhere; a cache sample of the wrong size is refused."""
    import torch

    from agents.ppo import observation_tensors
    from train.cloning import teacher_rollouts

    script = _script("teacher_agreement")
    obs, _, masks, _ = teacher_rollouts(_args(tmp_path / "t"), 64)[:4]
    net, _ = load_network(run.policy)
    with torch.no_grad():
        own = net.act(observation_tensors(obs, batch=True), torch.as_tensor(masks)).numpy()
    assert script.agreement(str(run.policy), obs, own, masks) == 1.0
    assert script.agreement(str(run.policy), obs, (own + 1) % masks.shape[1], masks) == 0.0
    cache = tmp_path / "c.npz"
    np.savez(cache, actions=np.zeros(4, dtype=np.int64), masks=np.ones((4, 9), dtype=bool))
    with pytest.raises(ValueError, match="steps=5"):
        script.cached_sample(str(cache), 5, 0)


def test_teacher_play_in_worker_processes_gives_the_same_data(tmp_path):
    """--bc-workers: the streams split over processes give the one-process data, bit for
    bit, in stream order."""
    from train.cloning import teacher_rollouts
    from train.ppo import check_args

    a = _args(tmp_path / "w", num_envs=4)
    one = teacher_rollouts(a, 96)
    a.bc_workers = 3  # shares of 2, 1 and 1 streams
    split = teacher_rollouts(a, 96)
    assert set(one[0]) == set(split[0])
    for k in one[0]:
        np.testing.assert_array_equal(one[0][k], split[0][k])
    for x, y in zip(one[1:], split[1:], strict=True):
        np.testing.assert_array_equal(x, y)
    a.bc_workers = 5
    with pytest.raises(ValueError, match="bc_workers=5"):
        check_args(a)


def test_clone_fit_one_pass_cosine_schedule_and_threads(tmp_path):
    """The clone's fit: one forward pass gives what evaluate_actions and get_distribution
    give; --bc-schedule cosine takes the rate from --bc-learning-rate down to ~0 over the
    fit and restores it; --bc-threads is torch's count only during the fit."""
    from sb3_contrib import MaskablePPO

    from agents.sb3_features import policy_kwargs, settings_for
    from train.cloning import _fit_to_teacher, _policy_outputs, teacher_rollouts
    from train.play import make_train_env
    from train.ppo import check_args

    a = _args(tmp_path / "fit", bc_schedule="cosine", bc_threads=2, batch_size=32,
              bc_learning_rate=2e-3)
    raw, venv = make_train_env(a)
    model = MaskablePPO("MultiInputPolicy", venv, n_steps=8, batch_size=32, seed=0,
                        policy_kwargs=policy_kwargs(settings=settings_for(raw)), device="cpu")
    data = teacher_rollouts(a, 128)
    ob = {k: torch.as_tensor(v[:32]) for k, v in data[0].items()}
    act = torch.as_tensor(data[1][:32])
    with torch.no_grad():
        values, log_prob, choice = _policy_outputs(model.policy, ob, act, data[2][:32])
        v2, lp2, _ = model.policy.evaluate_actions(ob, act, action_masks=data[2][:32])
        dist = model.policy.get_distribution(ob, action_masks=data[2][:32])
    torch.testing.assert_close(values, v2)
    torch.testing.assert_close(log_prob, lp2)
    assert torch.equal(choice, dist.distribution.probs.argmax(-1))

    rates, threads = [], []
    step = model.policy.optimizer.step

    def spy(*args, **kw):
        rates.append(model.policy.optimizer.param_groups[0]["lr"])
        threads.append(torch.get_num_threads())
        return step(*args, **kw)

    model.policy.optimizer.step = spy
    before = torch.get_num_threads()
    stats = _fit_to_teacher(model, a, data, 2, 2e-3, np.random.default_rng(0), None, "fit")
    assert len(rates) == 2 * 4 and rates[0] == pytest.approx(2e-3)
    assert all(np.diff(rates) < 0) and rates[-1] < 0.1 * 2e-3
    assert set(threads) == {2} and torch.get_num_threads() == before
    assert model.policy.optimizer.param_groups[0]["lr"] == pytest.approx(2e-3)
    assert 0.0 <= stats["bc/agreement"] <= 1.0 and np.isfinite(stats["bc/policy_loss"])
    rates.clear()  # a DAgger refit's own rate, where its schedule starts and ends
    _fit_to_teacher(model, a, data, 1, 5e-4, np.random.default_rng(0), None, "refit")
    assert rates[0] == pytest.approx(5e-4) and rates[-1] < rates[0]
    assert model.policy.optimizer.param_groups[0]["lr"] == pytest.approx(5e-4)
    for bad, match in ((dict(bc_schedule="linear"), "bc_schedule='linear'"),
                       (dict(bc_threads=-1), "bc_threads=-1"),
                       (dict(bc_learning_rate=0.0), "bc_learning_rate=0.0"),
                       (dict(dagger_learning_rate=-1e-4), "dagger_learning_rate=-0.0001"),
                       (dict(dagger_learning_rate=float("nan")), "dagger_learning_rate=nan"),
                       (dict(decoding="joint"), "decoding='joint'")):
        with pytest.raises(ValueError, match=match):
            check_args(_args(tmp_path / "bad", **bad))


def test_clone_fit_under_the_grid_symmetries(tmp_path, monkeypatch):
    """--bc-augment dihedral: every minibatch the fit sees is a batch of the teacher's
    samples under one of the grid's symmetries (maps, positions, moves and masks alike),
    and more than one symmetry is drawn; 'none' fits the samples as they are."""
    from sb3_contrib import MaskablePPO

    import train.cloning as cloning
    import train.play as play
    import train.ppo as ppo
    from agents.sb3_features import policy_kwargs, settings_for
    from agents.symmetry import dihedral

    a = _args(tmp_path / "fit", bc_augment="dihedral", batch_size=32)
    raw, venv = play.make_train_env(a)
    model = MaskablePPO("MultiInputPolicy", venv, n_steps=8, batch_size=32, seed=0,
                        policy_kwargs=policy_kwargs(settings=settings_for(raw)), device="cpu")
    data = cloning.teacher_rollouts(a, 128)
    seen = []
    outputs = cloning._policy_outputs

    def spy(policy, ob, act, masks):
        seen.append(({k: v.numpy().copy() for k, v in ob.items()}, act.numpy().copy(),
                     np.asarray(masks).copy()))
        return outputs(policy, ob, act, masks)

    monkeypatch.setattr(cloning, "_policy_outputs", spy)
    cloning._fit_to_teacher(model, a, data, 2, 1e-3, np.random.default_rng(0), None, "fit")
    rows = {(r.tobytes(), int(x), m.tobytes()) for r, x, m in
            zip(data[0]["belief"], data[1], data[2], strict=True)}
    syms = dihedral(data[0]["belief"].shape[-1])
    used = set()
    for ob, act, mask in seen:
        for i, g in enumerate(syms):
            inv = next(h for h in syms if np.array_equal(h.cell[g.cell], np.arange(len(g.cell))))
            back_ob, back_act, back_mask = inv.observations(ob), inv.actions(act), inv.masks(mask)
            if all((r.tobytes(), int(x), m.tobytes()) in rows for r, x, m in
                   zip(back_ob["belief"], back_act, back_mask, strict=True)):
                used.add(i)
                break
        else:
            raise AssertionError("a minibatch that is no symmetry of the teacher's samples")
    assert len(seen) == 8 and len(used) > 1
    seen.clear()
    a.bc_augment = "none"
    cloning._fit_to_teacher(model, a, data, 1, 1e-3, np.random.default_rng(0), None, "fit")
    assert all((r.tobytes(), int(x), m.tobytes()) in rows for ob, act, mask in seen
               for r, x, m in zip(ob["belief"], act, mask, strict=True))
    with pytest.raises(ValueError, match="bc_augment='flip'"):
        ppo.check_args(_args(tmp_path / "bad", bc_augment="flip"))
    with pytest.raises(ValueError, match="relabels the 9 moves"):
        cloning.augmentations(dataclasses.replace(a, bc_augment="dihedral"), data[0],
                          np.ones((4, 16), dtype=bool))


def test_team_gap_script_hybrids_and_self_agreement(monkeypatch):
    """scripts/team_gap.py: a hybrid that never switches plays exactly as the policy it
    starts with, on the same episodes; the self-agreement probe records one row of 0/1
    flags per planner step after the first; a bad hybrid is refused."""
    import agents
    from agents.ppo import pretrained_path
    from train.evaluate import episode_seeds

    monkeypatch.setattr(agents, "POLICIES", dict(agents.POLICIES))  # the script registers
    script = _script("team_gap")
    net = str(pretrained_path(4))
    seeds = episode_seeds(2, 3)
    run = dict(seeds=seeds, sonars=4, overrides=agents.ppo.observation_options(net, 4),
               workers=1)
    for first, alone in (("ppo", "ppo:" + net), ("planner", "planner")):
        hybrid, _ = script.play_split("_team_gap_switch", kwargs={
            "network": net, "first": first, "switch": 99}, **run)
        plain, _ = script.play_split(alone, kwargs={}, **run)
        assert np.array_equal(hybrid, plain), first
    _, rec = script.play_split("_team_gap_probe", kwargs={"network": net}, **run)
    assert rec.shape[1] == 1 + 2 * 4 and len(rec) > 0
    assert rec[:, 0].min() >= 1 and set(np.unique(rec[:, 1:])) <= {0, 1}
    with pytest.raises(ValueError, match="first='both'"):
        script.play_split("_team_gap_switch", kwargs={"network": net, "first": "both",
                                                      "switch": 6}, **run)


def test_dihedral_team_network_trains_exports_and_stays_invariant(tmp_path):
    """--net symmetries=dihedral: the clone's fit runs one frame under the symmetries, PPO
    the 8-frame average (SB3's heads replaced, parameters named as SB3's own); the export
    acts as the SB3 policy does and is invariant; a fit without the symmetries is refused."""
    import train.ppo as ppo
    from agents.networks import ViewMean
    from agents.symmetry import dihedral

    a = _args(tmp_path / "k2", sonars=2, num_envs=4, total_timesteps=256, eval_every=0,
              net=["symmetries=dihedral"], bc_steps=64, bc_epochs=1, bc_augment="dihedral",
              set=SHORT + ["agent_index=true", "last_moves=true"])
    res = train(a)
    model = load_sb3(res.checkpoint)  # MaskablePPO with SymmetricMaskablePolicy
    assert type(model.policy).__name__ == "SymmetricMaskablePolicy"
    assert isinstance(model.policy.action_net, ViewMean)
    net, card = load_network(res.policy)
    assert card["network"]["symmetries"] == "dihedral"
    env = parallel_env(n_sonars=2, scenario="benchmark", horizon_steps=12, agent_index=True,
                       last_moves=True)
    obs, _ = env.reset(seed=4)
    x = {k: torch.as_tensor(np.stack([obs[n][k] for n in env.agents])).float()
         for k in obs[env.agents[0]]}
    with torch.no_grad():
        want = model.policy.get_distribution(x).distribution.logits
        logits, value = net(x)
        torch.testing.assert_close(torch.log_softmax(logits, 1), want, atol=1e-5, rtol=1e-5)
        torch.testing.assert_close(value, model.policy.predict_values(x)[:, 0])
        for g in dihedral(env.unwrapped.core.n_cells)[1:]:
            torch.testing.assert_close(net(g.tensors(x))[0][:, torch.as_tensor(g.move)],
                                       logits, atol=1e-5, rtol=1e-5)
    actions = make_policy("ppo", env=env, path=res.policy).act(obs, None)
    assert set(actions) == set(env.agents)
    with pytest.raises(ValueError, match="bc_augment='none' must be 'dihedral'"):
        ppo.check_args(dataclasses.replace(a, bc_augment="none"))


def test_clone_scaling_script_fits_on_the_first_teams_and_scores_the_held_out(tmp_path,
                                                                              monkeypatch):
    """scripts/clone_scaling.py: each fit sees exactly the first N teams' samples, the
    held-out teams are scored by phase (the phases add up to the whole), the rows are
    written, and a team count that leaves nothing held out is refused."""
    import train.cloning as cloning

    script = _script("clone_scaling")
    a = _args(tmp_path / "run", sonars=2, num_envs=4, bc_steps=192, batch_size=32,
              bc_data=str(tmp_path / "c.npz"))
    cloning.teacher_data(a)  # writes the cache: 4 teams x 2 slots x 24 steps
    args_json = tmp_path / "args.json"
    args_json.write_text(json.dumps(dataclasses.asdict(a)))
    fitted = []
    fit = cloning._fit_to_teacher

    def spy(model, a, data, *rest):
        fitted.append(len(data[1]))
        return fit(model, a, data, *rest)

    monkeypatch.setattr(cloning, "_fit_to_teacher", spy)
    out = tmp_path / "rows.json"
    assert script.main([str(args_json), a.bc_data, "--teams", "1", "3", "--epochs", "1",
                        "--held-out", "1", "--json", str(out)]) == 0
    rows = json.loads(out.read_text())
    assert fitted == [48, 144] and [r["samples"] for r in rows] == fitted
    with np.load(a.bc_data) as z:
        step = np.rint(z["obs/time"][:, 0] * 12).astype(int)[np.arange(192) % 8 >= 6]
    for r in rows:
        parts = [(r[lab], ((step >= lo) & (step < hi)).sum())
                 for lab, (lo, hi) in zip(("0", "1-5", "6-11", "12+"), script.PHASES,
                                          strict=True)]
        assert sum(n for _, n in parts) == 48
        assert r["held_out"] == pytest.approx(
            sum(v * n for v, n in parts if n) / 48, abs=1e-3)
    with pytest.raises(ValueError, match="teams=4"):
        script.main([str(args_json), a.bc_data, "--teams", "4", "--epochs", "1"])


def test_dagger_join_grows_the_teacher_data_in_place_only_when_safe(tmp_path):
    """train.cloning._grown: the rows of a DAgger round appended as np.concatenate would, in
    place (the same root buffer, resized) for an owned array and for np.load's views of a
    whole buffer; a new array for a part of a buffer (which is left untouched) or another
    dtype."""
    from train.cloning import _grown

    rng = np.random.default_rng(0)
    extra = rng.random((3, 2, 4)).astype(np.float32)

    def root(x):
        while isinstance(x.base, np.ndarray):
            x = x.base
        return x

    owned = rng.random((5, 2, 4)).astype(np.float32)
    want = np.concatenate([owned, extra])
    out = _grown(owned, extra)
    np.testing.assert_array_equal(out, want)
    assert root(out) is owned  # its buffer, resized
    np.savez(tmp_path / "d.npz", x=want)
    with np.load(tmp_path / "d.npz") as z:
        loaded = z["x"]
    assert not loaded.flags.owndata  # a view of np.load's own buffer
    base = root(loaded)
    out = _grown(loaded, extra)
    np.testing.assert_array_equal(out, np.concatenate([want, extra]))
    assert root(out) is base
    big = rng.random((8, 2, 4)).astype(np.float32)
    before = big.copy()
    out = _grown(big[:5], extra)  # a part: copied, the whole left as it was
    np.testing.assert_array_equal(out, np.concatenate([before[:5], extra]))
    np.testing.assert_array_equal(big, before)
    assert root(out) is not big
    ints = np.arange(6).reshape(3, 2)
    out = _grown(ints, np.ones((1, 2)))
    assert out.dtype == np.float64 and root(out) is not ints


@pytest.mark.parametrize("field, attr, value, sonars", [
    ("bc_planner_rounds", "rounds", 1, 2),
    ("bc_planner_replan", "replan_every", 3, 1),
])
def test_bc_planner_settings_reach_the_planner_and_the_cache_key(tmp_path, monkeypatch, field,
                                                                  attr, value, sonars):
    """--bc-planner-rounds N (K > 1) and --bc-planner-replan R: every planner the teacher
    play builds gets the setting; the cache key records it (and the default's key is the
    one of before); a bad value, or the setting without the planner, is refused by name."""
    import agents
    from train.cloning import _teacher_key, teacher_rollouts

    built = []
    real = agents.make_policy

    def spy(name, *args, **kw):
        policy = real(name, *args, **kw)
        built.append((name, getattr(policy, attr, None)))
        return policy

    monkeypatch.setattr(agents, "make_policy", spy)
    a = _args(tmp_path / "r", sonars=sonars, num_envs=2, bc_policy="planner", **{field: value})
    obs, actions, masks, _ = teacher_rollouts(a, 32)[:4]
    assert built and all(b == ("planner", value) for b in built)
    assert masks[np.arange(len(actions)), actions].all()
    assert _teacher_key(a)[field] == value
    assert field not in _teacher_key(_args(tmp_path / "d", bc_policy="planner"))
    for bad, match in ((-1, rf"{field}=-1 is outside"), (True, field), (1.5, field)):
        with pytest.raises(ValueError, match=match):
            train(_args(tmp_path / "bad", bc_policy="planner", **{field: bad}))
    with pytest.raises(ValueError, match="needs bc_policy='planner'"):
        train(_args(tmp_path / "bad", **{field: 2}))


def test_pending_moves_probe_features_and_turn_play(tmp_path):
    """scripts/pending_moves_probe.py: sonar k's row holds the one-hot moves of sonars j < k
    only; a clone that decides sonar by sonar plays the team env to the end of every episode;
    a network that never reads ``pending`` plays the same moves either way; rows that are not
    teams in index order are refused."""
    from train.cloning import teacher_rollouts

    script = _script("pending_moves_probe")
    f = script.pending_features(np.array([[3, 7, 1], [0, 8, 2]]))
    assert f.shape == (6, 27)
    assert not f[[0, 3]].any()  # sonar 0 sees nothing
    assert np.flatnonzero(f[1]).tolist() == [3] and np.flatnonzero(f[2]).tolist() == [3, 16]
    assert np.flatnonzero(f[5]).tolist() == [0, 17]

    a = _args(tmp_path / "p", sonars=3, num_envs=2, set=SHORT + ["agent_index=true"])
    obs, actions, masks, _ = teacher_rollouts(a, 72)[:4]
    plain = script.fit_clone(obs, actions, masks, script.clone_settings(obs, 16), 1,
                             0, log=lambda s: None)
    obs["pending"] = script.pending_features(actions.reshape(-1, 3))
    turn_settings = script.clone_settings(obs, 16, ("pending",))
    assert turn_settings.vector_keys[-1] == "pending"
    assert turn_settings.vector_keys[:-1] == script.clone_settings(obs, 16).vector_keys
    turns = script.fit_clone(obs, actions, masks, turn_settings, 1, 0, log=lambda s: None)
    seeds = validation_seeds(0, 3)
    assert script.play(turns, a, seeds, pending=True).shape == (3,)
    np.testing.assert_array_equal(script.play(plain, a, seeds, pending=True),
                                  script.play(plain, a, seeds))
    np.savez(tmp_path / "d.npz", actions=actions[1:71], masks=masks[1:71],
             **{f"obs/{k}": v[1:71] for k, v in obs.items() if k != "pending"})
    (tmp_path / "args.json").write_text(json.dumps(dataclasses.asdict(a)))
    with pytest.raises(ValueError, match="not teams of 3 sonars"):
        script.main([str(tmp_path / "args.json"), str(tmp_path / "d.npz"), "--episodes", "2"])


def test_averaging_probe_groups(tmp_path, capsys):
    """scripts/averaging_probe.py: a network averaged with itself plays its own moves; one
    frame of a dihedral network is not its eight; '@1' of a one-frame network and bad
    episode counts are refused; the script prints one line per group."""
    import torch

    from agents.networks import SearchActorCritic
    from agents.ppo import observation_tensors, save_network
    from agents.sb3_features import settings_for
    from train.play import batch_env, make_train_env

    script = _script("averaging_probe")
    a = _args(tmp_path / "p", sonars=2, num_envs=2, set=SHORT + ["agent_index=true"])
    base = settings_for(make_train_env(a)[0])
    files = {}
    for i, (name, sym) in enumerate((("a", "none"), ("b", "none"), ("d", "dihedral"))):
        torch.manual_seed(i)
        net = SearchActorCritic(dataclasses.replace(base, symmetries=sym))
        files[name] = str(save_network(net, tmp_path / f"{name}.pt"))
    env, obs, mask, _ = batch_env(a, validation_seeds(0, 6))
    env.close()
    rows = np.arange(len(mask))
    with torch.no_grad():
        moves = {g: script.group_moves(script.load_group(g), obs, mask)
                 for g in (files["a"], f"{files['a']}+{files['a']}", files["d"] + "@1")}
        t = observation_tensors(obs, batch=True)
        eight = script.load_group(files["d"])[0].logits(t)
        one = script.load_group(files["d"] + "@1")[0].logits(t)
    np.testing.assert_array_equal(moves[files["a"]], moves[f"{files['a']}+{files['a']}"])
    for m in moves.values():
        assert m.shape == (len(mask),) and mask[rows, m].all()
    assert not torch.allclose(eight, one)
    with pytest.raises(ValueError, match="one frame of a dihedral"):
        script.load_group(files["a"] + "@1")
    (tmp_path / "args.json").write_text(json.dumps(dataclasses.asdict(a)))
    with pytest.raises(ValueError, match="episodes=0"):
        script.main([str(tmp_path / "args.json"), files["a"], "--episodes", "0"])
    assert script.main([str(tmp_path / "args.json"), files["a"], f"{files['a']}+{files['b']}",
                        "--episodes", "3", "--eval-seed", "1"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 2 and "minus the first group" in lines[1]
    # '#distinct': the team's moves never send two sonars to one cell, here where the
    # teams start with both sonars in one cell
    from agents.decoding import own_cells
    from train.play import network_moves

    with torch.no_grad():
        distinct = script.group_moves(script.load_group(files["a"] + "#distinct"), obs, mask,
                                      script.split_decoding(files["a"] + "#distinct")[1], 2)
        own = script.group_moves(script.load_group(files["a"]), obs, mask)
        net = script.load_group(files["a"])[0]
        assert (network_moves(net, "distinct", 2)(obs, mask) == distinct).all()
        assert (network_moves(net)(obs, mask) == own).all()
    assert mask[rows, distinct].all()
    cells = own_cells(obs["position"], base.nx, base.ny)
    from subsearch_env.grid import MOVES

    dest = cells % base.nx + MOVES[distinct, 0] + base.nx * (cells // base.nx + MOVES[distinct, 1])
    assert (dest[0::2] != dest[1::2]).all()
    assert (cells[0::2] == cells[1::2]).all()  # the test means something: stacked at the start
    with pytest.raises(ValueError, match="decoding='joint'"):
        script.split_decoding(files["a"] + "#joint")


def test_soft_labels_share_equal_values_and_drop_what_the_beam_dropped():
    """train.cloning.soft_labels: a softmax of value / T over the allowed moves with a value;
    moves of equal value share it, dropped (-inf) and masked moves get 0; a row with no
    allowed value is an error, not a NaN."""
    from train.cloning import soft_labels

    v = np.full((1, 9), -np.inf)
    v[0, :5] = [0.5, 0.5, 0.2, 0.9, 0.5]
    mask = np.ones((1, 9), dtype=bool)
    mask[0, 3] = False  # the best value, on a masked move
    p = soft_labels(v, mask, 0.1)[0]
    assert p.dtype == np.float32 and p.sum() == pytest.approx(1.0, abs=1e-6)
    assert p[0] == p[1] == p[4] and p[2] / p[0] == pytest.approx(np.exp(-3.0), rel=1e-5)
    assert p[3] == 0.0 and (p[5:] == 0.0).all()
    np.testing.assert_allclose(soft_labels(v, mask, 1e-9)[0], [1 / 3, 1 / 3, 0, 0, 1 / 3,
                                                               0, 0, 0, 0], atol=1e-7)
    with pytest.raises(ValueError, match="row 1 has no allowed move"):
        soft_labels(np.vstack([v, v]), np.vstack([mask, np.arange(9) == 6]), 0.1)


def test_soft_label_clone_fits_the_planners_values_of_each_state(tmp_path):
    """--bc-soft-labels T: the planner replanning at every step records the value of every
    move (highest at the move it played), in the teacher's data, its DAgger rounds and the
    cache; the fit's cross-entropy is to their soft labels, which for a one-hot row is the
    hard label's. Checked: T >= 0, the planner, replan 1, and a cache with the values."""
    from sb3_contrib import MaskablePPO

    import train.cloning as cloning
    import train.play as play
    import train.ppo as ppo
    from agents.networks import SearchActorCritic
    from agents.sb3_features import policy_kwargs, settings_for

    a = _args(tmp_path / "soft", sonars=2, num_envs=2, bc_policy="planner",
              bc_planner_replan=1, bc_soft_labels=0.01, batch_size=32, bc_steps=64,
              dagger_episodes=2, bc_data=str(tmp_path / "soft.npz"))
    ppo.check_args(a)
    data = cloning.teacher_data(a)  # played and cached
    V = data.move_values
    assert V.shape == (len(data.actions), 9) and V.dtype == np.float32
    assert (V[np.arange(len(V)), data.actions] == V.max(1)).all()
    again = cloning.teacher_data(a)  # read back
    np.testing.assert_array_equal(again.move_values, V)
    assert cloning.teacher_data(dataclasses.replace(a, bc_soft_labels=0.0)).move_values is None
    raw, venv = play.make_train_env(a)
    torch.manual_seed(0)
    new = cloning.dagger_rollouts(SearchActorCritic(settings_for(raw)).eval(), a, 0)
    assert (new.move_values[np.arange(len(new.actions)), new.actions]
            == new.move_values.max(1)).all()
    model = MaskablePPO("MultiInputPolicy", venv, n_steps=8, batch_size=32, seed=0,
                        policy_kwargs=policy_kwargs(settings=settings_for(raw)), device="cpu")
    seen = []
    outputs = cloning._policy_outputs

    def spy(policy, ob, label, masks):
        seen.append(label.numpy().copy())
        return outputs(policy, ob, label, masks)

    cloning._policy_outputs = spy
    try:
        stats = cloning._fit_to_teacher(model, a, data, 1, 1e-3, np.random.default_rng(0), None,
                                    "fit")
    finally:
        cloning._policy_outputs = outputs
    assert np.isfinite(stats["bc/policy_loss"]) and 0.0 <= stats["bc/agreement"] <= 1.0
    rows = {r.tobytes() for r in cloning.soft_labels(V, data.masks, a.bc_soft_labels)}
    assert len(seen) == 2 and all(lab.shape == (32, 9) and {r.tobytes() for r in lab} <= rows
                                  for lab in seen)
    ob = {k: torch.as_tensor(v[:32]) for k, v in data.obs.items()}
    act = torch.as_tensor(data.actions[:32])
    with torch.no_grad():
        hard = outputs(model.policy, ob, act, data.masks[:32])[1]
        one_hot = outputs(model.policy, ob, torch.nn.functional.one_hot(act, 9).float(),
                          data.masks[:32])[1]
    torch.testing.assert_close(one_hot, hard)
    stats = cloning.behaviour_clone(model, dataclasses.replace(a, dagger_rounds=1, bc_epochs=1,
                                                           dagger_epochs=1, eval_every=0))
    assert stats["bc/dagger_samples"] > 0 and np.isfinite(stats["bc/policy_loss"])
    plain = dataclasses.replace(a, bc_soft_labels=0.0, bc_data=str(tmp_path / "hard.npz"))
    cloning.teacher_data(plain)  # a cache of the same key without the values
    with pytest.raises(ValueError, match="holds no planner values"):
        cloning.teacher_data(dataclasses.replace(plain, bc_soft_labels=0.01))
    for bad, match in ((dict(bc_soft_labels=-0.1), "bc_soft_labels=-0.1"),
                       (dict(bc_soft_labels=float("nan")), "bc_soft_labels=nan"),
                       (dict(bc_soft_labels=True), "bc_soft_labels=True"),
                       (dict(bc_planner_replan=2), "bc_planner_replan=1"),
                       (dict(bc_policy="greedy", bc_planner_replan=0), "bc_policy='planner'")):
        with pytest.raises(ValueError, match=match):
            ppo.check_args(dataclasses.replace(a, **bad))


def test_no_ortho_init_keeps_pytorchs_default_initialisation(tmp_path):
    """--no-ortho-init: the new network keeps each layer's PyTorch initialisation (SB3's
    default re-draws them orthogonal, the policy head at gain 0.01); the card's command
    records the flag."""
    from train.play import make_train_env
    from train.ppo import _argv_of, new_model

    a = _args(tmp_path / "o")
    raw, venv = make_train_env(a)
    torch.manual_seed(0)
    on = new_model(a, raw, venv).policy
    torch.manual_seed(0)
    off = new_model(dataclasses.replace(a, ortho_init=False), raw, venv).policy
    assert on.ortho_init and not off.ortho_init
    fan_in = off.action_net.weight.shape[1]
    assert on.action_net.weight.abs().max() <= 0.01 + 1e-6  # orthogonal rows of norm 0.01
    assert off.action_net.weight.abs().max() > 0.5 / fan_in**0.5  # uniform in +-1/sqrt(fan_in)
    assert "--no-ortho-init" in _argv_of(dataclasses.replace(a, ortho_init=False))
    assert "--no-ortho-init" not in _argv_of(a)


def test_move_history_probe_features_match_its_player(tmp_path):
    """scripts/move_history_probe.py: sample (t, s) holds the last_move rows of steps t - 1 ..
    t - H + 1 of slot s, zero across an episode start; the player, fed the same play step
    by step, sees the same history."""
    import torch

    from train.cloning import teacher_rollouts

    script = _script("move_history_probe")
    # one slot, one sonar: episodes start at steps 0 and 3
    lm = np.zeros((6, 1, 1, 2), np.float32)
    lm[[1, 2, 4, 5], 0, 0, 0] = [11, 12, 14, 15]
    f = script.history_features(lm, np.array([0, .1, .2, 0, .1, .2]), 1, 3).reshape(6, 2, 2)
    assert f[..., 0].tolist() == [[0, 0], [0, 0], [11, 0], [0, 0], [0, 0], [14, 0]]
    with pytest.raises(ValueError, match="not whole steps"):
        script.history_features(lm, np.zeros(6), 4, 3)

    a = _args(tmp_path / "h", sonars=2, num_envs=2, set=SHORT + ["last_moves=true"])
    data = teacher_rollouts(a, 2 * 2 * 30)  # 30 steps of 4 slots: more than one episode
    S = a.num_envs * a.sonars
    assert (data.obs["time"].reshape(-1, S)[1:] == 0).any()  # an episode restarted
    want = script.history_features(data.obs["last_move"], data.obs["time"], S, 4)
    assert want.any()

    class Recorder:
        def act(self, t, mask):
            self.seen = t["history"].numpy().copy()
            return torch.zeros(len(mask), dtype=torch.int64)

    net = Recorder()
    player = script.HistoryPlayer(net, 4)
    for t in range(len(data.actions) // S):
        rows = slice(t * S, (t + 1) * S)
        player({k: v[rows] for k, v in data.obs.items()}, data.masks[rows])
        np.testing.assert_array_equal(net.seen, want[rows])


def test_no_detection_probe_plays_the_no_detection_branch():
    """scripts/no_detection_probe.py: inside ``no_detections`` no look succeeds and the
    episode runs to its horizon, with the observations of the usual episode up to its
    detection; outside it, detections are back."""
    script = _script("no_detection_probe")

    def play(seed: int):
        env = SubSearchEnv(scenario="benchmark")
        greedy = make_policy("greedy", env=env)
        obs, info = env.reset(seed=seed)
        greedy.reset(seed)
        seen, done, ended = [obs["belief"].copy()], False, None
        while not done:
            obs, _, terminated, truncated, info = env.step(greedy.act(obs, info))
            seen.append(obs["belief"].copy())
            done, ended = terminated or truncated, "found" if terminated else "horizon"
        env.close()
        return seen, ended

    found = next(s for s in range(50) if play(s)[1] == "found")  # a seed that finds it
    usual, _ = play(found)
    with script.no_detections():
        branch, ended = play(found)
    assert ended == "horizon" and len(branch) > len(usual)
    for u, b in zip(usual[:-1], branch[:len(usual) - 1], strict=True):  # up to the detection
        np.testing.assert_array_equal(u, b)
    assert play(found)[1] == "found"
    assert script.step_counts(np.array([0, 1 / 24, 6 / 24, 0.5, 0.9]), 24) == [1, 1, 1, 2]


def test_network_probe_fits_both_clones_and_refuses_unknown_settings(tmp_path, capsys):
    """scripts/network_probe.py: the second clone is the plain one with the ``--net``
    settings (and only those); a run end to end prints both clones and their difference; an
    unknown setting is a ValueError naming it."""
    script = _script("network_probe")
    a = _args(tmp_path / "n", sonars=2, num_envs=2, set=SHORT + ["agent_index=true"],
              bc_policy="greedy", bc_steps=64, bc_data=str(tmp_path / "d.npz"))
    (tmp_path / "args.json").write_text(json.dumps(dataclasses.asdict(a)))
    argv = [str(tmp_path / "args.json"), "--data", str(tmp_path / "d.npz"), "--epochs", "1",
            "--width", "16", "--episodes", "2", "--net", "encoder=cnn",
            "--net", "conv_channels=[4, 8]"]
    assert script.main(argv) == 0
    out = capsys.readouterr().out
    assert "plain: success" in out and "encoder=cnn conv_channels=[4, 8]: success" in out
    assert "encoder=cnn conv_channels=[4, 8] - plain:" in out
    assert (tmp_path / "d.npz").is_file()  # the teacher's play, written for the next probe

    from train.cloning import teacher_data
    plain = _script("clone_probe").clone_settings(teacher_data(a).obs, 16)
    cnn = script.variant_settings(plain, ["encoder=cnn", "conv_channels=[4, 8]"])
    assert (cnn.encoder, cnn.conv_channels) == ("cnn", (4, 8))
    assert dataclasses.replace(cnn, encoder="mlp", conv_channels=plain.conv_channels) == plain
    with pytest.raises(ValueError, match="unknown network settings \\['convs'\\]"):
        script.variant_settings(plain, ["convs=2"])


def test_chunk_probe_labels_later_moves_within_episodes_and_plays_in_chunks(tmp_path, capsys):
    """scripts/chunk_probe.py: the later moves of a sample are the same slot's moves on the
    following rows while its episode lasts, and none after a restart; a run end to end fits
    both clones and plays the predicting one by its own head and in chunks."""
    probe = _script("clone_probe")
    script = _script("chunk_probe")
    a = _args(tmp_path / "c", sonars=2, num_envs=2, set=SHORT + ["agent_index=true"],
              bc_policy="greedy", bc_steps=96, bc_data=str(tmp_path / "d.npz"))
    from train.cloning import teacher_data

    data = teacher_data(a)
    slots = a.num_envs * a.sonars
    f = probe.future_moves(data, slots, 3)
    T = len(data.actions) // slots
    time_ = data.obs["time"].reshape(T, slots)
    A = data.actions.reshape(T, slots)
    restarts = 0
    for t in range(T - 2):
        for s in range(slots):
            for j in (1, 2):
                row = t * slots + s
                same = all(time_[t + i + 1, s] > time_[t + i, s] for i in range(j))
                assert f.valid[row, j - 1] == same
                restarts += not same
                if same:
                    assert f.actions[row, j - 1] == A[t + j, s]
                    assert (f.masks[row, j - 1] == data.masks[(t + j) * slots + s]).all()
    assert restarts and f.valid.any()  # both cases met
    assert not f.valid[-slots:].any()  # nothing after the data's end
    with pytest.raises(ValueError, match="C=1"):
        probe.future_moves(data, slots, 1)
    assert script.chunk_sizes(4) == [1, 2, 4] and script.chunk_sizes(6) == [1, 2, 4, 6]

    (tmp_path / "args.json").write_text(json.dumps(dataclasses.asdict(a)))
    argv = [str(tmp_path / "args.json"), "--data", str(tmp_path / "d.npz"), "--epochs", "1",
            "--width", "16", "--episodes", "2", "--chunk", "3"]
    assert script.main(argv) == 0
    out = capsys.readouterr().out
    for label in ("plain", "predicting, chunks of 1", "predicting, chunks of 2",
                  "predicting, chunks of 3"):
        assert f"{label}: success" in out
    assert "predicting, chunks of 3 - plain:" in out
    with pytest.raises(ValueError, match="--chunk: 1"):
        script.main(argv[:-1] + ["1"])


def test_team_spread_counts_stacked_sonars_and_the_decoded_policy_never_stacks(capsys):
    """scripts/team_spread.py: distinct cells and nearest-teammate distances of a cell
    track; end to end, the shipped team policy decoded 'distinct' has no stacked step."""
    script = _script("team_spread")
    nx = 10
    track = np.array([[0, 0, 0, 0], [0, 1, 0, 12], [5, 7, 27, 99]])  # (T = 3, K = 4)
    distinct, nearest = script.spread(track, nx)
    assert distinct.tolist() == [1, 3, 4]
    # step 1: cells (0,0) (1,0) (0,0) (2,1): each one's nearest 0, 1, 0, 1
    assert nearest.tolist() == [0.0, 0.5, pytest.approx((2 + 2 + 2 + 7) / 4)]
    assert script.main(["--episodes", "1", "--policies", "greedy,ppo"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].startswith("greedy: success") and "ppo: success" in lines[1]
    assert "steps with sonars stacked 0.0%" in lines[1]
    with pytest.raises(ValueError, match="'sweep' is not one of"):
        script.main(["--episodes", "1", "--policies", "greedy",
                     "--policy-set", "sweep.lane=2"])


def test_late_distinct_probe_plays_the_own_argmax_before_its_start_step(capsys):
    """scripts/late_distinct_probe.py: before the start step each sonar plays its own
    argmax, from it on the team is decoded 'distinct'; end to end it prints each start and
    the paired difference."""
    from subsearch_env.scenario import load_scenario
    from train.play import batch_env, network_moves

    script = _script("late_distinct_probe")
    card = PRETRAINED_DIR / "ppo-benchmark-k4.json"
    a = _script("clone_probe").probe_args(str(card))
    net, _ = load_network(card.with_suffix(".pt"))
    env, obs, mask, step = batch_env(a, validation_seeds(3, 4))
    own, distinct = network_moves(net, "independent", 4), network_moves(net, "distinct", 4)
    horizon = load_scenario(a.scenario).horizon_steps
    with torch.no_grad():
        for t in range(3):  # the team starts stacked: the decodings differ at step 0
            late = script.late_distinct_moves(net, 4, horizon, 1)(obs, mask)
            ref = (own if t < 1 else distinct)(obs, mask)
            np.testing.assert_array_equal(late, ref)
            if t == 0:
                assert (own(obs, mask) != distinct(obs, mask)).any()
            obs, mask, *_ = step(late)
    env.close()
    assert script.main([str(card), "--episodes", "2", "--eval-seed", "3",
                        "--starts", "0,99"]) == 0
    out = capsys.readouterr().out
    assert "distinct from step 0: success" in out and "from step 99 - from step 0:" in out
    with pytest.raises(ValueError, match="--starts"):
        script.main([str(card), "--episodes", "2", "--eval-seed", "3", "--starts", "-1"])
