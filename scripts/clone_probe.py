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
from typing import NamedTuple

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


def fit_clone(obs, actions, masks, settings, epochs: int, seed: int, log=print,
              future=None, future_weight: float = 1.0):
    """The network of ``settings`` fitted to the teacher's moves (module docstring).

    ``future`` (:class:`FutureMoves`, optional): the net also gets ``net.future_heads``,
    one linear head per later move on the policy head's hidden layer, fitted beside it to
    the teacher's moves 1, 2, ... steps later in the same episode (masked by those steps'
    masks; rows whose episode ends first are left out): the loss adds ``future_weight``
    times the mean of those heads' cross-entropies."""
    import torch
    import torch.nn.functional as F

    from agents.networks import SearchActorCritic

    torch.manual_seed(seed)
    net = SearchActorCritic(settings)
    if future is not None:
        hidden = settings.pi_hidden[-1] if settings.pi_hidden else settings.features_dim
        later = future.actions.shape[1]
        net.future_heads = torch.nn.Linear(hidden, later * settings.n_actions)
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
            act = torch.as_tensor(actions[idx])
            if future is None:
                logits = net.logits(ob).masked_fill(~torch.as_tensor(masks[idx]), -1e9)
                loss = F.cross_entropy(logits, act)
            else:
                logits, later = all_logits(net, ob)
                logits = logits.masked_fill(~torch.as_tensor(masks[idx]), -1e9)
                later = later.masked_fill(~torch.as_tensor(future.masks[idx]), -1e9)
                ok = torch.as_tensor(future.valid[idx])
                ce = F.cross_entropy(later.flatten(0, 1), torch.as_tensor(
                    future.actions[idx]).flatten(), reduction="none").view(ok.shape)
                per_head = (ce * ok).sum(0) / ok.sum(0).clamp(min=1)
                loss = F.cross_entropy(logits, act) + future_weight * per_head.mean()
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), 0.5)
            opt.step()
            agree += float((logits.argmax(1) == act).sum())
        log(f"  epoch {epoch + 1}/{epochs}: agreement {agree / n:.4f} "
            f"({time.perf_counter() - t0:.0f} s)")
    return net.eval()


class FutureMoves(NamedTuple):
    """The teacher's later moves of each sample (:func:`future_moves`)."""

    actions: np.ndarray
    """(n, C - 1) int64: the move ``j`` steps after the sample's, j = 1 .. C - 1."""
    masks: np.ndarray
    """(n, C - 1, n_actions) bool: the action masks of those steps."""
    valid: np.ndarray
    """(n, C - 1) bool: that step is in the sample's episode."""


def future_moves(data, slots: int, C: int) -> FutureMoves:
    """The next ``C - 1`` moves of each sample of the teacher's play ``data``
    (:class:`train.cloning.TeacherData`: rows are step-major over ``slots`` agents, each slot
    one sonar of one stream). A later row is in the same episode when its elapsed-time
    observation has gone on by exactly that many steps (a restart sets it back to 0)."""
    n, n_actions = data.masks.shape
    if C < 2 or n % slots:
        raise ValueError(f"future_moves: C={C} (allowed >= 2), {n} rows for {slots} slots "
                         "(allowed: a multiple)")
    T = n // slots
    time = data.obs["time"].reshape(T, slots)
    dt = np.diff(np.unique(time)).min()  # one step's share of the episode
    A, M = data.actions.reshape(T, slots), data.masks.reshape(T, slots, n_actions)
    fa = np.zeros((T, slots, C - 1), dtype=np.int64)
    fm = np.ones((T, slots, C - 1, n_actions), dtype=bool)
    ok = np.zeros((T, slots, C - 1), dtype=bool)
    for j in range(1, C):
        ok[:-j, :, j - 1] = np.rint((time[j:] - time[:-j]) / dt) == j
        fa[:-j, :, j - 1] = A[j:]
        fm[:-j, :, j - 1] = M[j:]
    return FutureMoves(fa.reshape(n, C - 1), fm.reshape(n, C - 1, n_actions),
                       ok.reshape(n, C - 1))


def all_logits(net, ob):
    """(N, n_actions) logits of this move and (N, C - 1, n_actions) of the later ones, from
    a net fitted with ``future`` (:func:`fit_clone`)."""
    hidden = net.mlp_extractor.policy_net(net.features_extractor(ob))
    later = net.future_heads(hidden)
    return net.action_net(hidden), later.view(len(hidden), -1, net.settings.n_actions)


def chunk_moves(net, C: int):
    """``act(obs, mask)`` for :func:`play` that commits to ``C`` moves at a time: at steps
    0, C, 2C, ... of the (lockstep) episodes the net's heads give this move and the next
    ``C - 1``, and each of the next steps takes its head's move under that step's mask. C = 1
    is the net's own head every step."""
    import torch

    from agents.ppo import observation_tensors

    state = {"t": 0, "logits": None}

    def act(obs, mask):
        j = state["t"] % C
        if j == 0:
            now, later = all_logits(net, observation_tensors(obs, batch=True))
            state["logits"] = torch.cat([now[:, None], later[:, : C - 1]], dim=1)
        state["t"] += 1
        logits = state["logits"][:, j].masked_fill(
            ~torch.as_tensor(np.asarray(mask, dtype=bool)), float("-inf"))
        return logits.argmax(1).numpy()

    return act


def play(act, a, seeds: list[int]) -> np.ndarray:
    """(len(seeds),) bool: the first episode of each seed, played by ``act(obs, mask)``
    (``train.play.first_episodes``), found the target."""
    import torch

    from train.play import first_episodes

    with torch.no_grad():
        return first_episodes(act, a, seeds)[0]
