"""How much of a clone's fit carries to teacher play it never saw, by the data and the
passes it is fitted on: held-out agreement by episode phase.

    python scripts/clone_scaling.py runs/k4-f4/args.json k4-planner-bc-393k-f4.npz \\
        --teams 7 14 --epochs 12 24 --held-out 2

``ARGS`` is a run's ``args.json`` (``subsearch train`` writes it): the env, the network
(``--net``), the fit's settings (batch, learning rate and its schedule, threads,
``--bc-augment``) and the number of streams. ``DATA`` is the ``--bc-data`` cache that run
was cloned from (sample i is step i // S of slot i % S, S = streams x sonars; a team is one
stream's K slots). The last ``--held-out`` teams are set aside; for every ``--teams`` N and
``--epochs`` E a fresh network is fitted to the first N teams for E passes
(``train.cloning._fit_to_teacher``, as ``subsearch train`` fits its clone), then its moves on the
held-out teams' states are compared with the teacher's, by the episode step of the state.
Same pass count, more teams: what more data buys; same teams, more passes: what more fitting
buys. A teacher whose moves depend on more than the state (the planner's plan) caps the
agreement below 1.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's packages

PHASES = ((0, 1), (1, 6), (6, 12), (12, 10**6))


def phase_label(lo: int, hi: int) -> str:
    return f"{lo}+" if hi >= 10**6 else (f"{lo}" if hi == lo + 1 else f"{lo}-{hi - 1}")


def fresh_model(a):
    """An untrained SB3 model of the run's algorithm, PPO settings and network, its
    parameters drawn from ``a.seed``."""
    from stable_baselines3.common.utils import set_random_seed

    from train.play import make_train_env
    from train.ppo import new_model

    set_random_seed(a.seed)
    return new_model(a, *make_train_env(a))


def held_out_agreement(model, obs, actions, masks, idx: np.ndarray,
                       maskable: bool) -> np.ndarray:
    """(len(idx),) bool: the model's deterministic move (masked for MaskablePPO) equals the
    teacher's."""
    import torch

    from train.cloning import _policy_outputs

    out = []
    with torch.no_grad():
        for s in range(0, len(idx), 4096):
            i = idx[s : s + 4096]
            ob = {k: torch.as_tensor(v[i]) for k, v in obs.items()}
            _, _, choice = _policy_outputs(model.policy, ob, torch.as_tensor(actions[i]),
                                           masks[i] if maskable else None)
            out.append(choice.numpy() == actions[i])
    return np.concatenate(out)


def main(argv: list[str] | None = None) -> int:
    from train.cloning import TeacherData, _fit_to_teacher
    from train.play import make_train_env, use_threads
    from train.ppo import Args, check_args

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("args", help="a run's args.json")
    p.add_argument("data", help="the --bc-data cache it was cloned from")
    p.add_argument("--teams", type=int, nargs="+", required=True,
                   help="fit on the first N teams (streams), each N in turn")
    p.add_argument("--epochs", type=int, nargs="+", required=True, help="passes of each fit")
    p.add_argument("--held-out", type=int, default=2, help="last teams set aside (default 2)")
    p.add_argument("--json", help="write the rows here")
    o = p.parse_args(argv)
    a = Args(**{**json.loads(Path(o.args).read_text()), "tensorboard": False,
                "progress": False})
    check_args(a)
    S = a.num_envs * a.sonars
    if not 1 <= o.held_out < a.num_envs:
        raise ValueError(f"held_out={o.held_out}: expected an integer in [1, {a.num_envs - 1}]")
    for n in o.teams:
        if not 1 <= n <= a.num_envs - o.held_out:
            raise ValueError(f"teams={n}: expected an integer in [1, "
                             f"{a.num_envs - o.held_out}] (the teams not held out)")
    for e in o.epochs:
        if e < 1:
            raise ValueError(f"epochs={e}: expected an integer >= 1")
    use_threads(a.threads)
    with np.load(o.data, allow_pickle=False) as z:
        obs = {k[4:]: z[k] for k in z.files if k.startswith("obs/")}
        actions, masks, returns = z["actions"], z["masks"], z["returns"]
    if len(actions) % S:
        raise ValueError(f"{o.data!r} holds {len(actions)} samples, not a multiple of the "
                         f"run's {S} slots: written for other settings")
    team = (np.arange(len(actions)) % S) // a.sonars
    raw, _ = make_train_env(a)
    horizon = (getattr(raw, "core", None) or raw.venv.core).horizon  # time = step / horizon
    raw.close()
    step = np.rint(obs["time"].reshape(len(actions)) * horizon).astype(np.int64)
    held = np.flatnonzero(team >= a.num_envs - o.held_out)
    print(f"{len(actions)} samples, {a.num_envs} teams; held out: {len(held)} samples of the "
          f"last {o.held_out} teams")
    rows = []
    for n in o.teams:
        train_idx = np.flatnonzero(team < n)
        data = TeacherData({k: v[train_idx] for k, v in obs.items()}, actions[train_idx],
                           masks[train_idx], returns[train_idx])
        for e in o.epochs:
            model = fresh_model(a)
            t0 = time.perf_counter()
            fit = _fit_to_teacher(model, a, data, e, a.bc_learning_rate,
                                  np.random.default_rng(a.seed), None, "fit")
            agree = held_out_agreement(model, obs, actions, masks, held,
                                       a.algo == "maskable")
            row = {"teams": n, "samples": len(train_idx), "epochs": e,
                   "fit_s": round(time.perf_counter() - t0, 1),
                   "fit_agreement": round(fit["bc/agreement"], 4),
                   "held_out": round(float(agree.mean()), 4)}
            for lo, hi in PHASES:
                m = (step[held] >= lo) & (step[held] < hi)
                row[phase_label(lo, hi)] = round(float(agree[m].mean()), 4) if m.any() else None
            rows.append(row)
            print(json.dumps(row), flush=True)
    if o.json:  # atomically: a file that is there is whole
        out = Path(o.json)
        tmp = out.with_name(f".{out.name}.tmp")
        tmp.write_text(json.dumps(rows, indent=2) + "\n")
        os.replace(tmp, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
