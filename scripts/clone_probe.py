"""What the BC-only probes of the team clone share (``scripts/pending_moves_probe.py``,
``move_history_probe.py``, ``no_detection_probe.py``): a plain one-frame clone of the
teacher's moves, fitted by cross-entropy, and its deterministic play on validation episodes.

The clone is a :class:`~agents.networks.SearchActorCritic` of one frame (``width`` wide, a
15 x 15 local view) fitted on the masked logits: Adam from 1e-3 on a cosine to 0,
minibatches of 1,024, gradients clipped at 0.5, PyTorch's initialisation; the teacher's
moves only, no value, no symmetries, no DAgger, no PPO. The fit is deterministic for a seed,
so two probes that fit the same clone on the same samples print the same figure.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's packages

#: vector inputs the probes add to the cached observations, after the env's own
PROBE_KEYS = ("pending", "history")


def add_probe_arguments(p) -> None:
    """The options every probe takes: the run, its teacher's play, the clones' fit and the
    validation episodes they play (argparse parser ``p``)."""
    p.add_argument("args", help="a K > 1 run's args.json or a shipped card's .json")
    p.add_argument("--data", required=True, help="the teacher's play (.npz; played if absent)")
    p.add_argument("--epochs", type=int, default=8)
    p.add_argument("--width", type=int, default=256)
    p.add_argument("--episodes", type=int, default=4000)
    p.add_argument("--eval-seed", type=int, default=15)
    p.add_argument("--seed", type=int, default=0, help="the clones' initial parameters")


def probe_args(path: str, **overrides):
    """``train.ppo.Args`` of a run's ``args.json`` or of a shipped card's ``.json`` (its
    ``training.args``), ``out`` dropped, with ``overrides``."""
    from train.ppo import Args

    card = json.loads(Path(path).read_text())
    card = card.get("training", {}).get("args", card)
    card = {k: v for k, v in card.items() if k in Args.__dataclass_fields__ and k != "out"}
    return Args(**{**card, **overrides})


def clone_settings(obs: dict[str, np.ndarray], width: int, extra: tuple[str, ...] = ()):
    """One-frame network settings for the observations: the maps ``belief`` and
    ``forecast``, every other key but ``position`` and :data:`PROBE_KEYS` a vector input in
    sorted order, then the probe keys ``extra`` in their order."""
    from agents.networks import NetworkSettings

    n = int(round(math.sqrt(obs["belief"].shape[-1])))
    maps = tuple(k for k in ("belief", "forecast") if k in obs)
    vec = sorted(k for k in obs if k not in maps + ("position",) + PROBE_KEYS)
    vec += list(extra)
    return NetworkSettings(nx=n, ny=n, map_keys=maps, map_channels=(1,) * len(maps),
                           vector_keys=tuple(vec),
                           vector_dims=tuple(int(np.prod(obs[k].shape[1:])) for k in vec),
                           n_positions=obs["position"].shape[1], crop=15, features_dim=width,
                           local_hidden=width, pi_hidden=(width, width // 2))


def fit_clone(obs, actions, masks, settings, epochs: int, seed: int, log=print):
    """The network of ``settings`` fitted to the teacher's moves (module docstring)."""
    import torch
    import torch.nn.functional as F

    from agents.networks import SearchActorCritic

    torch.manual_seed(seed)
    net = SearchActorCritic(settings)
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    rng = np.random.default_rng(seed)
    n, batch = len(actions), 1024
    per = -(-n // batch)
    for epoch in range(epochs):
        order, agree, t0 = rng.permutation(n), 0.0, time.perf_counter()
        for b, start in enumerate(range(0, n, batch)):
            for g in opt.param_groups:
                done = (epoch * per + b) / (epochs * per)
                g["lr"] = 1e-3 * 0.5 * (1.0 + math.cos(math.pi * done))
            idx = np.sort(order[start:start + batch])
            ob = {k: torch.as_tensor(v[idx]) for k, v in obs.items()
                  if k in settings.map_keys + settings.vector_keys + ("position",)}
            logits = net.logits(ob).masked_fill(~torch.as_tensor(masks[idx]), -1e9)
            act = torch.as_tensor(actions[idx])
            loss = F.cross_entropy(logits, act)
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), 0.5)
            opt.step()
            agree += float((logits.argmax(1) == act).sum())
        log(f"  epoch {epoch + 1}/{epochs}: agreement {agree / n:.4f} "
            f"({time.perf_counter() - t0:.0f} s)")
    return net.eval()


def play(act, a, seeds: list[int]) -> np.ndarray:
    """(len(seeds),) bool: the first episode of each seed, played by ``act(obs, mask)``
    (``train.play.first_episodes``), found the target."""
    import torch

    from train.play import first_episodes

    with torch.no_grad():
        return first_episodes(act, a, seeds)[0]
