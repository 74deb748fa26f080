"""The Ray RLlib backend: the RLModule on our Dict observation, one PPO iteration on a local
Ray (2 CPUs) for the single env and the multi-sonar env with K = 2, a checkpoint written,
resumed, restored by the evaluation harness and scored on a few episodes.

Tests that need Ray skip, saying so, where the ``[rllib]`` extra is not installed (CI installs
it in a second virtual environment: ``.ci/run``). Batches are tiny: these check that the
pieces fit, not that PPO learns.
"""

from __future__ import annotations

import importlib.util
import json
import os

import numpy as np
import pytest

from agents import EnvSpec, is_policy_name, make_policy

HAVE_RAY = importlib.util.find_spec("ray") is not None
#: CI's rllib venv sets SUBSEARCH_REQUIRE_RAY=1: there a missing ray fails instead of skipping.
needs_ray = pytest.mark.skipif(
    not HAVE_RAY and not os.environ.get("SUBSEARCH_REQUIRE_RAY"),
    reason="Ray RLlib is not installed: pip install -e '.[rllib]' to run the RLlib backend "
    "tests (.ci/run does, in its second venv)",
)

#: One PPO iteration with tiny batches.
TINY = dict(iterations=1, env_runners=1, envs_per_runner=4, train_batch_size=128,
            minibatch_size=64, epochs=1, verbose=False)


@pytest.fixture(scope="module")
def local_ray():
    import ray

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
             runtime_env={"env_vars": {"NUMBA_NUM_THREADS": "1"}})
    yield ray
    ray.shutdown()


@pytest.fixture(scope="module")
def single_run(local_ray, tmp_path_factory):
    """One iteration on the single env through the CLI; returns the run directory."""
    from train.cli import main

    run_dir = tmp_path_factory.mktemp("rllib-single")
    rc = main(["train", "--backend", "rllib", "--iterations", "1", "--env-runners", "1",
               "--envs-per-runner", "4", "--train-batch-size", "128", "--batch-size",
               "64", "--n-epochs", "1", "--out", str(run_dir), "--num-cpus", "2",
               "--net", "crop=9", "--set", "horizon_steps=20"])
    assert rc == 0
    return run_dir


# ----------------------------------------------------------------------- without Ray
def test_policy_names():
    assert is_policy_name("greedy")
    assert is_policy_name("rllib:runs/x/checkpoint")
    assert not is_policy_name("rllib:")
    assert not is_policy_name("nope:x")


def test_rllib_policy_missing_checkpoint_is_a_clear_error(tmp_path):
    spec = EnvSpec(nx=8, ny=8)
    with pytest.raises(ValueError, match="no such directory"):
        make_policy(f"rllib:{tmp_path / 'missing'}", spec=spec)
    with pytest.raises(ValueError, match="no RLModule found"):
        make_policy(f"rllib:{tmp_path}", spec=spec)


def test_evaluate_cli_rejects_unknown_prefix(capsys):
    from train.cli import main

    assert main(["evaluate", "--policies", "greedy,nope:x", "--episodes", "1"]) == 2
    assert "rllib:PATH" in capsys.readouterr().err


# ----------------------------------------------------------------------- the module
@needs_ray
@pytest.mark.parametrize("sonars, network", [
    (1, {"crop": 9}), (2, {"crop": 9}), (2, {"crop": 9, "symmetries": "dihedral"})])
def test_module_takes_the_dict_observation_and_is_the_shared_network(sonars, network):
    """Also a dihedral network (8 frames a sample): its embeddings keep one row a sample."""
    import torch
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec

    from agents.networks import SearchActorCritic
    from agents.rllib_module import SearchPPOModule
    from subsearch_env import SubSearchEnv, parallel_env

    # three different observations (a fold that mixed samples up would show)
    if sonars == 1:
        env = SubSearchEnv()
        obs_space, act_space = env.observation_space, env.action_space
        seen = [env.reset(seed=0)[0]] + [env.step(a)[0] for a in (1, 3)]
    else:
        env = parallel_env(n_sonars=2)
        obs_space, act_space = env.observation_space("sonar_0"), env.action_space("sonar_0")
        seen = [env.reset(seed=0)[0]["sonar_1"]] + [
            env.step({"sonar_0": a, "sonar_1": a + 1})[0]["sonar_1"] for a in (1, 3)]
    core = env.unwrapped.core
    module = RLModuleSpec(
        module_class=SearchPPOModule, observation_space=obs_space, action_space=act_space,
        model_config={"nx": core.nx, "ny": core.ny, "network": network},
    ).build()
    assert module.settings.n_positions == sonars and module.settings.crop == 9
    assert module.settings.symmetries == network.get("symmetries", "none")
    batch = {"obs": {k: torch.as_tensor(np.stack([o[k] for o in seen])) for k in seen[0]}}
    out = module.forward_train(batch)
    assert out["action_dist_inputs"].shape == (3, act_space.n)
    assert out["embeddings"].shape[0] == 3
    values = module.compute_values(batch, out["embeddings"])
    assert values.shape == (3,)
    torch.testing.assert_close(values, module.compute_values(batch))
    # the same parameters as the SB3 backend's network (SB3's names under "net.")
    plain = SearchActorCritic(module.settings)
    plain.load_state_dict({k[len("net."):]: v for k, v in module.state_dict().items()})
    logits, value = plain(batch["obs"])
    torch.testing.assert_close(logits, module.forward_inference(batch)["action_dist_inputs"])
    torch.testing.assert_close(value, values)
    assert len(set(values.tolist())) == 3


# ----------------------------------------------------------------------- PPO on local Ray
@needs_ray
def test_one_iteration_single_env_writes_a_checkpoint(single_run):
    ckpt = single_run / "checkpoint"
    assert (ckpt / "learner_group" / "learner" / "rl_module" / "default_policy").is_dir()
    args = json.loads((single_run / "args.json").read_text())
    assert args["sonars"] == 1 and args["iterations"] == 1
    assert args["network"] == {"crop": 9} and args["overrides"] == {"horizon_steps": 20}


@needs_ray
def test_single_env_checkpoint_scored_by_the_harness(single_run):
    from train.evaluate import evaluate

    name = f"rllib:{single_run / 'checkpoint'}"
    result = evaluate("benchmark", ["greedy", name], episodes=3, seed=0,
                      overrides={"horizon_steps": 20})
    entry = result.summary[name]
    assert entry["episodes"] == 3
    assert 0.0 <= entry["success_rate"] <= 1.0
    assert len(entry["paired_success_diff_vs_greedy"]) == 3
    # greedy (deterministic) actions: the same episodes score the same
    again = evaluate("benchmark", ["greedy", name], episodes=3, seed=0,
                     overrides={"horizon_steps": 20})
    np.testing.assert_array_equal(again.records[name].ret, result.records[name].ret)


@needs_ray
def test_checkpoint_of_another_grid_is_refused(single_run):
    with pytest.raises(ValueError, match="grid"):
        make_policy(f"rllib:{single_run / 'checkpoint'}", spec=EnvSpec(nx=7, ny=7))


@needs_ray
def test_multi_sonar_one_iteration_resume_and_score(local_ray, tmp_path):
    from train.evaluate import evaluate
    from train.rllib_ppo import Args, train

    args = Args(sonars=2, run_dir=tmp_path, **TINY)
    out = train(args)
    assert out["iterations"] == 1 and out["env_steps"] >= 128
    module_dir = tmp_path / "checkpoint" / "learner_group" / "learner" / "rl_module"
    assert (module_dir / "shared").is_dir()
    assert not (module_dir / "default_policy").exists()  # one policy for both sonars
    # resume: the iteration count comes back from the checkpoint, training goes on to 2
    args.iterations, args.resume = 2, True
    assert train(args)["iterations"] == 2

    name = f"rllib:{tmp_path / 'checkpoint'}"
    result = evaluate("benchmark", ["greedy", name], episodes=2, seed=0, sonars=2)
    assert result.summary[name]["episodes"] == 2
    assert result.records[name].steps.min() >= 1


@needs_ray
def test_a_dihedral_network_trains_and_plays(local_ray, tmp_path):
    """--net symmetries=dihedral: the 8-frame network trains one PPO iteration (its
    embeddings one row a sample) and its checkpoint plays in the harness."""
    from train.evaluate import evaluate
    from train.rllib_ppo import Args, train

    args = Args(sonars=2, run_dir=tmp_path, network={"crop": 9, "symmetries": "dihedral"},
                **TINY)
    out = train(args)
    assert out["iterations"] == 1 and out["env_steps"] >= 128
    name = f"rllib:{tmp_path / 'checkpoint'}"
    result = evaluate("benchmark", [name], episodes=1, seed=0, sonars=2)
    assert result.records[name].steps.min() >= 1
