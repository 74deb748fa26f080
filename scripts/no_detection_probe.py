"""Does a team clone gain from teacher play that goes on past detection? Until a look finds
the target, the belief's evolution does not depend on where the target is, so an episode
can be played on to its horizon on its no-detection branch: every state it visits is one a
policy reaches in the episodes where nothing has been found yet. Such play gives the late
steps, where the clone generalises worst and its samples are rarest, about twice the
samples for the same number, at the cost of the early ones.

    python scripts/no_detection_probe.py ARGS --data CACHE.npz --no-detection-data CACHE2.npz \\
        --epochs 8 --width 256 --episodes 4000 --eval-seed 15

``ARGS`` as in ``scripts/move_history_probe.py``; ``--data`` the teacher's usual play (read,
or played and written the first time), ``--no-detection-data`` the same number of samples
of the same streams played with every look failing (each episode's detection uniforms set
to 2 at its reset, inside this process: one worker), the belief updated as always. The
same plain clone (``scripts/clone_probe.py``) is fitted on each and both play the first
episode of each of ``--episodes`` validation seeds with detections as always. Printed: the
samples by episode step, each clone's success rate and the paired difference [95% CI].
"""

from __future__ import annotations

import argparse
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's packages
sys.path.insert(0, str(Path(__file__).resolve().parent))

from clone_probe import add_probe_arguments  # noqa: E402


@contextmanager
def no_detections():
    """Every ``SearchCore`` reset in this process draws detection uniforms of 2: no look
    succeeds (q <= 1), and nothing else of the episode changes."""
    from subsearch_env.core import SearchCore

    reset = SearchCore.reset

    def reset_without_detections(self, envs):
        reset(self, envs)
        self._draws[np.atleast_1d(np.asarray(envs, dtype=np.int64))] = 2.0

    SearchCore.reset = reset_without_detections
    try:
        yield
    finally:
        SearchCore.reset = reset


def step_counts(elapsed: np.ndarray, horizon_steps: int) -> list[int]:
    """Samples at step 0, 1-5, 6-11 and 12+ of their episode (``time`` x the horizon)."""
    step = np.rint(np.asarray(elapsed).reshape(-1) * horizon_steps).astype(int)
    return [int((step == 0).sum()), int(((step >= 1) & (step <= 5)).sum()),
            int(((step >= 6) & (step <= 11)).sum()), int((step >= 12).sum())]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_probe_arguments(p)
    p.add_argument("--no-detection-data", required=True,
                   help="the same play without detections (.npz; played if absent)")
    p.add_argument("--horizon-steps", type=int, default=24, help="steps of an episode")
    o = p.parse_args(argv)
    import torch
    from clone_probe import clone_settings, fit_clone, play, probe_args

    from train.cloning import teacher_data
    from train.evaluate import paired_text
    from train.play import network_moves, validation_seeds

    torch.set_num_threads(2)
    a = probe_args(o.args, bc_data=o.data)
    data = {"usual": teacher_data(a)}
    t0 = time.perf_counter()
    with no_detections():
        data["no detection"] = teacher_data(
            probe_args(o.args, bc_data=o.no_detection_data, bc_workers=1))
    print(f"no-detection play: {time.perf_counter() - t0:.0f} s", flush=True)
    seeds = validation_seeds(o.eval_seed, o.episodes)
    success = {}
    for name, d in data.items():
        print(f"{name}: samples at step 0, 1-5, 6-11, 12+: "
              f"{step_counts(d.obs['time'], o.horizon_steps)}", flush=True)
        net = fit_clone(d.obs, d.actions, d.masks, clone_settings(d.obs, o.width), o.epochs,
                        o.seed, log=lambda s: print(s, flush=True))
        success[name] = play(network_moves(net), a, seeds)
        print(f"{name}: success {success[name].mean():.2%}", flush=True)
    print(f"no detection - usual: {paired_text(success['no detection'], success['usual'])} "
          f"({o.episodes} episodes of validation seed {o.eval_seed})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
