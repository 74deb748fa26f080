"""Does a team clone gain from another network on the same samples? The probes so far
changed what the clone sees or learns from; this one changes only the network that reads
it, through the same ``KEY=VALUE`` settings as ``subsearch train --net`` (e.g. a
convolutional local view, ``encoder=cnn``, whose weights are shared across the window,
where the plain clone's one dense layer must learn every offset apart).

    python scripts/network_probe.py ARGS --data CACHE.npz --net encoder=cnn \\
        --epochs 8 --width 256 --episodes 4000 --eval-seed 16

``ARGS`` and ``--data`` as in ``scripts/move_history_probe.py``. Two clones are fitted on
the same samples from the same initial parameters' seed (``scripts/clone_probe.py``: one
frame, cross-entropy on the teacher's moves, no value, no symmetries, no DAgger, no PPO):
the plain one, and the same with the ``--net`` settings. Both play the first episode of
each of ``--episodes`` validation seeds (never training episodes), deterministic and
masked. Printed: each clone's fit, its weights, its success rate and the paired difference
[95% bootstrap CI].
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's packages
sys.path.insert(0, str(Path(__file__).resolve().parent))

from clone_probe import add_probe_arguments  # noqa: E402


def variant_settings(plain, net: list[str]):
    """The plain clone's :class:`~agents.networks.NetworkSettings` with the ``KEY=VALUE``
    items of ``net`` (TOML values; an unknown key is a ``ValueError`` naming it)."""
    from agents.networks import NetworkSettings
    from train.play import overrides_of

    return NetworkSettings.from_dict({**plain.to_dict(), **overrides_of(net)})


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_probe_arguments(p)
    p.add_argument("--net", action="append", required=True, metavar="KEY=VALUE",
                   help="a network setting of the second clone (repeatable)")
    o = p.parse_args(argv)
    import torch
    from clone_probe import clone_settings, fit_clone, play, probe_args

    from train.cloning import teacher_data
    from train.evaluate import paired_text
    from train.play import network_moves, validation_seeds

    torch.set_num_threads(2)
    a = probe_args(o.args, bc_data=o.data)
    data = teacher_data(a)
    plain = clone_settings(data.obs, o.width)
    settings = {"plain": plain, " ".join(o.net): variant_settings(plain, o.net)}
    seeds = validation_seeds(o.eval_seed, o.episodes)
    success = {}
    for name, s in settings.items():
        t0 = time.perf_counter()
        net = fit_clone(data.obs, data.actions, data.masks, s, o.epochs, o.seed,
                        log=lambda line: print(line, flush=True))
        weights = sum(x.numel() for x in net.parameters())
        print(f"{name}: {weights:,} weights, fitted in {time.perf_counter() - t0:.0f} s",
              flush=True)
        t0 = time.perf_counter()
        success[name] = play(network_moves(net), a, seeds)
        print(f"{name}: success {success[name].mean():.2%} "
              f"({time.perf_counter() - t0:.0f} s)", flush=True)
    variant = list(settings)[1]
    print(f"{variant} - plain: {paired_text(success[variant], success['plain'])} "
          f"({o.episodes} episodes of validation seed {o.eval_seed})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
