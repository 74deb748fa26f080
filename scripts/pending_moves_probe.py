"""Does a team clone gain when each sonar sees the moves the sonars before it chose in the
same step? The team planner plans its sonars in turn (sonar k on what sonars 0..k-1 leave);
a clone whose sonars decide at once may lose the team's coordination there.

    python scripts/pending_moves_probe.py runs/k4-v28/args.json k4-planner-bc-393k-f4.npz \\
        --epochs 8 --width 256 --episodes 1000 --eval-seed 9 \\
        --networks agents/pretrained/ppo-benchmark-k4.pt

``ARGS`` is a K > 1 run's ``args.json`` (the env it trained on); ``DATA`` the ``--bc-data``
cache of its teacher (sample i is step i // S of slot i % S, S = streams x sonars, so rows
b K .. b K + K - 1 are one team's step, sonars in index order). Two clones are fitted on the
same samples, from the same initial parameters' seed, identical but for one more vector key
in the second, ``pending`` (K x 9): the one-hot move of each sonar j < k in sonar k's row,
zero for the others (so sonar 0 sees none, sonar K - 1 all the others'). Each is a plain
:class:`~agents.networks.SearchActorCritic` of one frame (``--width`` wide, a 15 x 15 local
view), fitted by cross-entropy on the masked logits (Adam from 1e-3 on a cosine to 0,
minibatches of 1,024, torch on 2 threads): the teacher's moves only, no value, no symmetries,
no DAgger, no PPO. Both play the first episode of each of ``--episodes`` validation seeds of
``--eval-seed`` (``train.play.validation_seeds``: never training episodes), deterministic and
masked; the pending clone decides sonar by sonar, each seeing the moves already chosen.
Printed: each clone's success rate and the paired difference [95% bootstrap CI], and for
each of ``--networks`` (our own weights files) its success on the same episodes beside the
plain clone's.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's packages
sys.path.insert(0, str(Path(__file__).resolve().parent))

import clone_probe  # noqa: E402
from clone_probe import clone_settings, fit_clone  # noqa: E402

MOVES = 9


def pending_features(team_actions: np.ndarray) -> np.ndarray:
    """(S, K) actions of S team steps -> (S * K, K * 9) float32: row s K + k holds the one-hot
    move of each sonar j < k of step s at [j * 9 + move], zeros elsewhere."""
    S, K = team_actions.shape
    out = np.zeros((S, K, K, MOVES), dtype=np.float32)
    for k in range(1, K):
        for j in range(k):
            out[np.arange(S), k, j, team_actions[:, j]] = 1.0
    return out.reshape(S * K, K * MOVES)


def team_moves(net, obs, mask, K: int, pending: bool) -> np.ndarray:
    """(B K,) deterministic masked moves of a batch of teams (rows b K + k); with
    ``pending``, sonar by sonar, each row seeing the moves chosen before it."""
    import torch

    from agents.ppo import observation_tensors

    t = observation_tensors(obs, batch=True)
    m = torch.as_tensor(np.asarray(mask, dtype=bool))
    if not pending:
        return net.act(t, m).numpy()
    B = len(m) // K
    out = np.zeros(B * K, dtype=np.int64)
    chosen = np.zeros((B, K), dtype=np.int64)
    for k in range(K):
        rows = np.arange(B) * K + k
        tk = {key: v[rows] for key, v in t.items()}
        tk["pending"] = torch.as_tensor(pending_features(chosen)[k::K])  # only j < k are set
        chosen[:, k] = out[rows] = net.act(tk, m[rows]).numpy()
    return out


def play(net, a, seeds: list[int], pending: bool = False) -> np.ndarray:
    """(len(seeds),) bool: the first episode of each seed found the target."""
    return clone_probe.play(lambda obs, mask: team_moves(net, obs, mask, a.sonars, pending),
                            a, seeds)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("args", help="a K > 1 run's args.json")
    p.add_argument("data", help="its --bc-data cache (.npz)")
    p.add_argument("--epochs", type=int, default=8)
    p.add_argument("--width", type=int, default=256)
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--eval-seed", type=int, default=9)
    p.add_argument("--seed", type=int, default=0, help="the clones' initial parameters")
    p.add_argument("--networks", nargs="*", default=[], help="weights files to play too")
    o = p.parse_args(argv)
    import torch

    from agents.ppo import load_network
    from train.evaluate import paired_text
    from train.play import validation_seeds
    from train.ppo import Args

    torch.set_num_threads(2)
    card = json.loads(Path(o.args).read_text())
    card.pop("out", None)
    a = Args(**card)
    if a.sonars < 2:
        raise ValueError(f"sonars={a.sonars}: the probe needs a team run (sonars >= 2)")
    d = np.load(o.data)
    obs = {k[4:]: d[k] for k in d.files if k.startswith("obs/")}
    actions, masks = d["actions"], d["masks"]
    K = a.sonars
    if len(actions) % K or not (obs["agent"].argmax(1) == np.arange(len(actions)) % K).all():
        raise ValueError(f"{o.data}: rows are not teams of {K} sonars in index order")
    seeds = validation_seeds(o.eval_seed, o.episodes)
    success = {}
    for name in ("plain", "pending"):
        with_pending = name == "pending"
        if with_pending:
            obs["pending"] = pending_features(actions.reshape(-1, K))
        print(f"{name} clone:", flush=True)
        settings = clone_settings(obs, o.width, ("pending",) if with_pending else ())
        net = fit_clone(obs, actions, masks, settings,
                        o.epochs, o.seed, log=lambda s: print(s, flush=True))
        success[name] = play(net, a, seeds, with_pending)
        print(f"{name}: success {success[name].mean():.1%}", flush=True)
    print(f"pending - plain: {paired_text(success['pending'], success['plain'])}")
    for path in o.networks:
        net, _ = load_network(path)
        s = play(net.eval(), a, seeds)
        print(f"{path}: success {s.mean():.1%}; minus the plain clone "
              f"{paired_text(s, success['plain'])}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
