"""Is the team clone's gap to its teacher variance or bias? Average several networks, or
one dihedral network's eight frames, and see whether the average plays better than its
parts.

    python scripts/averaging_probe.py runs/k4-v33/args.json --episodes 4000 --eval-seed 12 \\
        runs/k4-v33/policy.pt runs/k4-v33s1/policy.pt \\
        runs/k4-v33/policy.pt+runs/k4-v33s1/policy.pt agents/pretrained/ppo-benchmark-k4.pt@1

``ARGS`` is a run's ``args.json`` or a shipped card's ``.json`` (the env it trained on).
Each further argument is a **group**: weights files of ours
(:func:`agents.ppo.load_network`) joined by ``+``, whose logits are averaged (the mean of
the members' log-probabilities: each member's log-softmax differs from its logits by one
number per row, so the argmax and the softmax are the same); a file ending in ``@1`` plays
a dihedral network on its first frame only (its heads' average over the 8 frames switched
off); a group ending in ``#DECODING`` takes the team's moves from the mean logits by that
decoding (:mod:`agents.decoding`, e.g. ``#distinct``: no two sonars sent to one cell;
default each sonar's own argmax). Every group plays the first episode of each of
``--episodes`` validation seeds of ``--eval-seed`` (``train.play.validation_seeds``: never
training episodes), deterministic and masked, in one batch. Printed: each group's success
rate and its paired difference from the first group's [95% bootstrap CI].
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's packages
sys.path.insert(0, str(Path(__file__).resolve().parent))

ONE_FRAME = "@1"
DECODING = "#"


def split_decoding(spec: str) -> tuple[str, str]:
    """A group's files and its decoding (module docstring; ValueError for an unknown one)."""
    from agents.decoding import check_decoding

    files, sep, decoding = spec.partition(DECODING)
    return files, check_decoding(decoding) if sep else "independent"


def load_group(spec: str) -> list:
    """The networks of one group (module docstring), in evaluation mode."""
    from agents.networks import set_symmetrise
    from agents.ppo import load_network

    nets = []
    for path in split_decoding(spec)[0].split("+"):
        one = path.endswith(ONE_FRAME)
        net, _ = load_network(path[: -len(ONE_FRAME)] if one else path)
        if one:
            if net.settings.symmetries != "dihedral":
                raise ValueError(f"{path!r}: '{ONE_FRAME}' plays one frame of a dihedral "
                                 f"network; this one has symmetries={net.settings.symmetries!r}")
            set_symmetrise(net, False)
        nets.append(net.eval())
    if len({(n.settings.nx, n.settings.ny, n.settings.n_actions) for n in nets}) > 1:
        raise ValueError(f"group {spec!r}: its networks differ in grid or actions")
    return nets


def group_moves(nets: list, obs, mask, decoding: str = "independent",
                n_sonars: int = 1) -> np.ndarray:
    """Deterministic masked moves of the group's mean logits, teams of ``n_sonars`` decoded
    by ``decoding``."""
    import torch

    from agents.decoding import decode
    from agents.ppo import observation_tensors

    t = observation_tensors(obs, batch=True)
    logits = sum(net.logits(t) for net in nets) / len(nets)
    allowed = torch.as_tensor(np.asarray(mask, dtype=bool))
    s = nets[0].settings
    return decode(logits.masked_fill(~allowed, float("-inf")).numpy(), obs["position"],
                  s.nx, s.ny, n_sonars, decoding)


def play(nets: list, a, seeds: list[int], decoding: str = "independent") -> np.ndarray:
    """(len(seeds),) bool: the first episode of each seed found the target."""
    import torch

    from train.play import first_episodes

    with torch.no_grad():
        return first_episodes(
            lambda obs, mask: group_moves(nets, obs, mask, decoding, a.sonars), a, seeds)[0]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("args", help="a run's args.json")
    p.add_argument("groups", nargs="+", help="weights files joined by '+'; '@1': one frame; "
                   "'#distinct': the team's moves decoded so")
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--eval-seed", type=int, default=9)
    o = p.parse_args(argv)
    if o.episodes < 1:
        raise ValueError(f"--episodes={o.episodes} is outside the allowed range [1, inf)")
    import torch
    from clone_probe import probe_args

    from train.evaluate import paired_text
    from train.play import validation_seeds

    torch.set_num_threads(2)
    a = probe_args(o.args)
    seeds = validation_seeds(o.eval_seed, o.episodes)
    groups = [load_group(g) for g in o.groups]  # every file checked before any play
    first = None
    for spec, nets in zip(o.groups, groups, strict=True):
        t0 = time.perf_counter()
        s = play(nets, a, seeds, split_decoding(spec)[1])
        line = f"{spec}: success {s.mean():.1%} ({time.perf_counter() - t0:.0f} s)"
        if first is None:
            first = s
        else:
            line += f"; minus the first group {paired_text(s, first)}"
        print(line, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
