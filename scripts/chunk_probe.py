"""Does a team clone gain from predicting the teacher's next moves, or from committing to
them? The team planner plays an open-loop path: the move it makes at a step is part of a
plan made before, which a clone that picks one move at a time may leave and rejoin. This
probe fits, beside the plain clone, one whose policy head also predicts the teacher's
moves 1 .. C - 1 steps later (``scripts/clone_probe.py``, ``fit_clone(future=...)``), and
plays that one two ways: its own head every step (do the later moves help as an auxiliary
target?) and in chunks of ``c`` moves, committed to at steps 0, c, 2c, ... (does
commitment help?).

    python scripts/chunk_probe.py ARGS --data CACHE.npz --chunk 4 \\
        --epochs 8 --width 256 --episodes 4000 --eval-seed 17

``ARGS`` and ``--data`` as in ``scripts/network_probe.py``: the same samples, the same
initial parameters' seed, the same validation episodes (the first episode of each of
``--episodes`` validation seeds, never training episodes), deterministic and masked.
Printed: each fit, each way of playing and its paired difference with the plain clone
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


def chunk_sizes(C: int) -> list[int]:
    """The ways the predicting clone plays: its own head (1), then chunks of 2, 4, ... up
    to ``C``."""
    sizes, c = [1], 2
    while c < C:
        sizes.append(c)
        c *= 2
    return sizes + ([C] if C > 1 else [])


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_probe_arguments(p)
    p.add_argument("--chunk", type=int, default=4,
                   help="C: the predicting clone's moves (this one and C - 1 later; >= 2)")
    p.add_argument("--future-weight", type=float, default=1.0,
                   help="the weight of the later moves' mean cross-entropy in its loss")
    o = p.parse_args(argv)
    if o.chunk < 2:
        raise ValueError(f"--chunk: {o.chunk} (allowed: >= 2)")
    import torch
    from clone_probe import chunk_moves, clone_settings, fit_clone, future_moves, play, probe_args

    from train.cloning import teacher_data
    from train.evaluate import paired_text
    from train.play import network_moves, validation_seeds

    torch.set_num_threads(2)
    a = probe_args(o.args, bc_data=o.data)
    data = teacher_data(a)
    settings = clone_settings(data.obs, o.width)
    future = future_moves(data, a.num_envs * a.sonars, o.chunk)
    print(f"later moves in the same episode: {future.valid.mean(0).round(3).tolist()} "
          f"of the samples (1 .. {o.chunk - 1} steps on)", flush=True)
    seeds = validation_seeds(o.eval_seed, o.episodes)

    def timed(name, fit, acts):
        t0 = time.perf_counter()
        net = fit()
        print(f"{name}: fitted in {time.perf_counter() - t0:.0f} s", flush=True)
        for label, act in acts(net):
            t0 = time.perf_counter()
            success[label] = play(act, a, seeds)
            print(f"{label}: success {success[label].mean():.2%} "
                  f"({time.perf_counter() - t0:.0f} s)", flush=True)

    success = {}
    log = lambda line: print(line, flush=True)  # noqa: E731
    timed("plain", lambda: fit_clone(data.obs, data.actions, data.masks, settings, o.epochs,
                                     o.seed, log=log),
          lambda net: [("plain", network_moves(net))])
    timed(f"predicting {o.chunk} moves",
          lambda: fit_clone(data.obs, data.actions, data.masks, settings, o.epochs, o.seed,
                            log=log, future=future, future_weight=o.future_weight),
          lambda net: [(f"predicting, chunks of {c}", chunk_moves(net, c))
                       for c in chunk_sizes(o.chunk)])
    for label in list(success)[1:]:
        print(f"{label} - plain: {paired_text(success[label], success['plain'])} "
              f"({o.episodes} episodes of validation seed {o.eval_seed})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
