"""Does a team clone gain when every sonar sees the team's last few moves, not only the last
one? The planner plans each sonar's whole path; the clone is memoryless and sees, through
``last_moves``, only each sonar's step before this one. Where several moves tie for the
plan's value (a third of the planner's moves do), a memoryless clone can switch between
equally good paths from one step to the next and follow neither; the heading over several
steps is what would keep it on one.

    python scripts/move_history_probe.py ARGS --data CACHE.npz --history 4 \\
        --epochs 8 --width 256 --episodes 4000 --eval-seed 15

``ARGS`` is a K > 1 run's ``args.json`` (or a shipped card's ``.json``: its
``training.args``) with ``last_moves=true``; the teacher's play is read from ``--data``, or
played (``train.cloning.teacher_data``, the run's ``--bc-*`` settings) and written there the
first time. Sample i is step i // S of slot i % S, S = streams x sonars. Two clones are
fitted on the same samples from the same initial parameters' seed
(``scripts/clone_probe.py``: one frame, cross-entropy on the teacher's moves, no value,
no symmetries, no DAgger, no PPO), identical but for one more vector key in the
second, ``history`` (K x (H - 1) x 2): the ``last_move`` rows of the H - 1 steps before
this one, zero before the episode's start (where ``time`` is 0). Both play the first
episode of each of ``--episodes`` validation seeds (never training episodes),
deterministic and masked, the history kept by the player from the observations it saw.
Printed: each clone's success rate and the paired difference [95% bootstrap CI].
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's packages
sys.path.insert(0, str(Path(__file__).resolve().parent))

from clone_probe import add_probe_arguments  # noqa: E402


def history_features(last_move: np.ndarray, elapsed: np.ndarray, slots: int,
                     history: int) -> np.ndarray:
    """(n, K, 2) ``last_move`` rows and (n,) ``time`` of samples laid out as (steps,
    ``slots``) -> (n, K * (history - 1) * 2) float32: sample (t, s) holds the ``last_move``
    rows of (t - 1, s) .. (t - history + 1, s), zero from the first step back that crosses
    an episode start (a sample whose ``time`` is 0)."""
    n = len(last_move)
    if n % slots:
        raise ValueError(f"{n} samples are not whole steps of {slots} slots")
    lm = last_move.reshape(n // slots, slots, -1)
    start = (elapsed.reshape(n // slots, slots) == 0)
    out = np.zeros((n // slots, slots, history - 1, lm.shape[-1]), dtype=np.float32)
    same = ~start  # same[t]: steps t - h + 1 .. t all follow step t - h in one episode
    for h in range(1, history):
        out[h:, :, h - 1] = lm[:-h] * same[h:, :, None]
        nxt = np.zeros_like(same)
        nxt[h:] = same[h:] & ~start[:-h]
        same = nxt
    return out.reshape(n, -1)


class HistoryPlayer:
    """``act(obs, mask)`` for ``train.play.first_episodes``: keeps each row's last
    ``history - 1`` ``last_move`` observations, cleared where ``time`` is 0."""

    def __init__(self, net, history: int):
        self.net, self.history, self.buf = net, history, None

    def __call__(self, obs, mask):
        import torch

        from agents.ppo import observation_tensors

        lm = np.asarray(obs["last_move"], dtype=np.float32).reshape(len(mask), -1)
        if self.buf is None:
            self.buf = np.zeros((len(mask), self.history - 1, lm.shape[1]), np.float32)
        self.buf[np.asarray(obs["time"]).reshape(-1) == 0] = 0.0
        t = observation_tensors(obs, batch=True)
        t["history"] = torch.as_tensor(self.buf.reshape(len(mask), -1).copy())
        moves = self.net.act(t, torch.as_tensor(np.asarray(mask, dtype=bool))).numpy()
        self.buf[:, 1:] = self.buf[:, :-1].copy()
        self.buf[:, 0] = lm
        return moves


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_probe_arguments(p)
    p.add_argument("--history", type=int, default=4, help="H: moves seen, this one included")
    o = p.parse_args(argv)
    if o.history < 2:
        raise ValueError(f"history={o.history}: expected at least 2")
    import torch
    from clone_probe import clone_settings, fit_clone, play, probe_args

    from train.cloning import teacher_data
    from train.evaluate import paired_text
    from train.play import network_moves, validation_seeds

    torch.set_num_threads(2)
    a = probe_args(o.args, bc_data=o.data)
    if a.sonars < 2 or "last_moves=true" not in [s.replace(" ", "").lower() for s in a.set]:
        raise ValueError("the probe needs a team run (sonars >= 2) with last_moves=true")
    t0 = time.perf_counter()
    data = teacher_data(a)
    print(f"teacher data: {len(data.actions)} samples ({time.perf_counter() - t0:.0f} s)",
          flush=True)
    obs = dict(data.obs)
    seeds = validation_seeds(o.eval_seed, o.episodes)
    success = {}
    for name, extra in (("plain", ()), (f"history {o.history}", ("history",))):
        if extra:
            obs["history"] = history_features(obs["last_move"], obs["time"].reshape(-1),
                                              a.num_envs * a.sonars, o.history)
        print(f"{name} clone:", flush=True)
        net = fit_clone(obs, data.actions, data.masks, clone_settings(obs, o.width, extra),
                        o.epochs, o.seed, log=lambda s: print(s, flush=True))
        t0 = time.perf_counter()
        success[name] = play(HistoryPlayer(net, o.history) if extra else network_moves(net),
                             a, seeds)
        print(f"{name}: success {success[name].mean():.2%} "
              f"({time.perf_counter() - t0:.0f} s)", flush=True)
    plain, hist = success.values()
    print(f"history {o.history} - plain: {paired_text(hist, plain)} "
          f"({o.episodes} episodes of validation seed {o.eval_seed})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
