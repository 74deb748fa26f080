"""How often a trained network picks its teacher's move: on fresh teacher play, and on the
data it was cloned from.

    python scripts/teacher_agreement.py --sonars 4 --set forecast_steps=2 \\
        --set agent_index=true --teacher planner --steps 6144 --seed 1 \\
        --data k4-planner-bc.npz agents/pretrained/ppo-benchmark-k4.pt runs/k4/warm-start.pt

The teacher (``--teacher``, as ``subsearch train --bc-policy``) plays about ``--steps``
agent steps on the behaviour-cloning streams of ``--seed`` (``train.cloning.teacher_rollouts``:
the training seed range; a run seeded otherwise never trained on them). Each network (a
``.pt`` with its ``.json`` card) then acts deterministically on those states, with the
teacher's action masks, and the share of its moves equal to the teacher's is printed.
With ``--data`` (a ``subsearch train --bc-data`` cache), the same on ``--steps`` samples
drawn from it: the gap between the two figures is how much of the fit does not carry to
new episodes. A teacher with ties between moves caps both figures below 1.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's packages


def agreement(path: str, obs: dict[str, np.ndarray], actions: np.ndarray,
              masks: np.ndarray) -> float:
    """Share of ``actions`` that the network at ``path`` picks (deterministic, masked)."""
    import torch

    from agents.ppo import load_network, observation_tensors

    net, _ = load_network(path)
    with torch.no_grad():
        picked = net.act(observation_tensors(obs, batch=True), torch.as_tensor(masks)).numpy()
    return float((picked == actions).mean())


def cached_sample(path: str, n: int, seed: int):
    """``n`` samples (without replacement, in file order) of a ``--bc-data`` cache."""
    with np.load(path, allow_pickle=False) as z:
        total = len(z["actions"])
        if not 1 <= n <= total:
            raise ValueError(f"steps={n}: the cache {path!r} holds {total} samples (1..{total})")
        idx = np.sort(np.random.default_rng(seed).choice(total, n, replace=False))
        obs = {k[4:]: z[k][idx] for k in z.files if k.startswith("obs/")}
        return obs, z["actions"][idx], z["masks"][idx]


def main(argv: list[str] | None = None) -> int:
    from train.cloning import teacher_rollouts
    from train.ppo import Args, check_args

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("networks", nargs="+", help="exported networks (.pt with a .json card)")
    p.add_argument("--teacher", default="planner", help="the teacher policy (default planner)")
    p.add_argument("--sonars", type=int, default=1)
    p.add_argument("--num-envs", type=int, default=16, help="teacher streams (teams) at once")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="env option or scenario override, as for subsearch train")
    p.add_argument("--scenario", default="benchmark")
    p.add_argument("--steps", type=int, default=6144, help="agent steps of teacher play")
    p.add_argument("--seed", type=int, default=1,
                   help="seed of the teacher's streams (not the training run's)")
    p.add_argument("--data", help="a --bc-data cache: also the agreement on its samples")
    a = p.parse_args(argv)
    if a.steps < 1:
        raise ValueError(f"steps={a.steps}: expected an integer >= 1")
    args = Args(out="", scenario=a.scenario, sonars=a.sonars, num_envs=a.num_envs,
                seed=a.seed, set=list(a.set), bc_policy=a.teacher)
    check_args(args)
    fresh = teacher_rollouts(args, a.steps)[:3]
    print(f"{len(fresh[1])} {a.teacher} steps on the BC streams of seed {a.seed}")
    cached = cached_sample(a.data, a.steps, a.seed) if a.data else None
    for path in a.networks:
        line = f"{path}: agreement on fresh play {agreement(path, *fresh):.3f}"
        if cached is not None:
            line += f", on {len(cached[1])} samples of {a.data} {agreement(path, *cached):.3f}"
        print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
