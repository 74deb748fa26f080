"""Learned policies: load a trained PPO network safely and act with it.

The safe format (what ``agents/pretrained/`` ships and ``subsearch train`` writes at the end):

* ``NAME.pt``: the parameters of :class:`~agents.networks.SearchActorCritic`, a plain
  ``{name: tensor}`` dict saved with ``torch.save``; it is read with
  ``torch.load(path, weights_only=True)``, which unpickles tensors and plain containers only
  and runs no code from the file;
* ``NAME.json`` beside it, the model card: ``{"format": "subsearch-ppo/1", "network":
  NetworkSettings.to_dict(), "env": {"scenario", "n_sonars", "action_mode", "reward_mode",
  "overrides"}, "decoding": "independent" | "distinct" (teams; optional, default
  "independent"), "observation_space": {key: shape}, "training": {...}, "evaluation":
  ...}``.
  The network is rebuilt from our own code (:class:`~agents.networks.NetworkSettings`).

``make_policy("ppo", env=env)`` loads the shipped policy for the env's number of sonars
(:data:`PRETRAINED`); ``make_policy("ppo", env=env, path="run/policy.pt")`` any exported
weights file (its ``.json`` card beside it). ``path="model.zip"`` loads a user's
Stable-Baselines3 checkpoint: **an SB3 zip holds pickled Python objects and loading it can
run arbitrary code: load only files you trust.** :func:`export_sb3` turns such a zip (or a
live SB3 model) into the safe format.

Acting: deterministic, the argmax of the logits over the allowed actions (``move`` mode: the
moves that stay on the grid, recomputed from the observed position, as the hand-made
policies do). One agent's observation gives an int; the PettingZoo team's observations (a
dict agent -> observation) one batched forward pass and a dict agent -> int, decoded as
the card's ``"decoding"`` says (:mod:`agents.decoding`: ``"independent"``, each sonar's
own argmax, when the card has none; ``"distinct"``, no two sonars sent to one cell). Each forward
pass runs on one torch thread (the caller's thread count is restored after): batches this
small gain little from a second thread on a quiet machine, and torch's spinning thread
pool collapses when another process keeps a core busy. ``python benchmarks/multi_speed.py
--policy --busy 1`` (2 cores, the shipped 4-sonar policy playing the env): through this
class 340 team steps/s quiet and 320 with one core busy; the same network on torch's
default pool 361 quiet and 101 busy (0.30x of one thread on the quiet machine).
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .base import EnvSpec
from .decoding import check_decoding, decode, own_cells
from .networks import NetworkSettings, SearchActorCritic, from_sb3_state_dict

__all__ = [
    "FORMAT",
    "PRETRAINED",
    "PPOPolicy",
    "export_sb3",
    "load_network",
    "observation_options",
    "save_network",
]

FORMAT = "subsearch-ppo/1"
PRETRAINED_DIR = Path(__file__).resolve().parent / "pretrained"
PRETRAINED: dict[int, str] = {1: "ppo-benchmark.pt", 4: "ppo-benchmark-k4.pt"}
"""Shipped weights by number of sonars, in ``agents/pretrained/`` (each with its card)."""


OBSERVATION_OPTIONS = ("forecast_steps", "agent_index", "last_moves")
"""Env options that only add observation keys (they change no episode): a policy trained with
one needs it in the env it plays in (:func:`observation_options`)."""


def pretrained_path(n_sonars: int) -> Path | None:
    """The shipped weights for ``n_sonars`` sonars, or None if there are none."""
    name = PRETRAINED.get(int(n_sonars))
    return None if name is None else PRETRAINED_DIR / name


def observation_options(path: str | os.PathLike[str] | None = None,
                        n_sonars: int = 1) -> dict[str, Any]:
    """The observation-only env options (:data:`OBSERVATION_OPTIONS`, e.g.
    ``forecast_steps``) that the policy at ``path`` (default: the shipped one for
    ``n_sonars``) was trained with, read from its model card; ``{}`` for an SB3 zip or a
    missing file. ``subsearch evaluate`` adds them to the env of ``ppo`` only: they add
    observation keys and change no episode (the forecast uses its own fixed draws)."""
    path = pretrained_path(n_sonars) if path is None else Path(path)
    if path is None or path.suffix == ".zip" or not card_path(path).is_file():
        return {}
    card = json.loads(card_path(path).read_text(encoding="utf-8"))
    overrides = card.get("env", {}).get("overrides", {})
    return {k: overrides[k] for k in OBSERVATION_OPTIONS if k in overrides}


def card_path(weights: str | os.PathLike[str]) -> Path:
    """The model card beside a weights file: same name, ``.json``."""
    return Path(weights).with_suffix(".json")


def save_network(net: SearchActorCritic, path: str | os.PathLike[str],
                 card: Mapping[str, Any] | None = None) -> Path:
    """Write ``net``'s parameters (``torch.save`` of a plain dict of tensors) and its model
    card beside them, each atomically (temporary file, then ``os.replace``)."""
    path = Path(path)
    body = {"format": FORMAT, **dict(card or {}), "network": net.settings.to_dict()}
    tmp = path.with_name(f".{path.name}.tmp")
    state = {k: v.detach().cpu().clone() for k, v in net.state_dict().items()}
    torch.save(state, tmp)
    os.replace(tmp, path)
    cpath = card_path(path)
    ctmp = cpath.with_name(f".{cpath.name}.tmp")
    ctmp.write_text(json.dumps(body, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    os.replace(ctmp, cpath)
    return path


def load_network(path: str | os.PathLike[str]) -> tuple[SearchActorCritic, dict[str, Any]]:
    """The network and model card of a safe weights file (``torch.load(weights_only=True)``:
    no code from the file runs)."""
    path = Path(path)
    cpath = card_path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no policy weights at {os.fspath(path)!r}")
    if not cpath.is_file():
        raise FileNotFoundError(f"no model card {os.fspath(cpath)!r} beside {os.fspath(path)!r}")
    card = json.loads(cpath.read_text(encoding="utf-8"))
    if card.get("format") != FORMAT:
        raise ValueError(f"{os.fspath(cpath)!r}: format {card.get('format')!r}, expected "
                         f"{FORMAT!r}")
    net = SearchActorCritic(NetworkSettings.from_dict(card["network"]))
    state = torch.load(path, map_location="cpu", weights_only=True)
    net.load_state_dict(state)
    net.eval()
    return net, card


def _sb3_network(model) -> SearchActorCritic:
    """Our network with the parameters of an SB3 model built with
    :class:`~agents.sb3_features.SearchFeaturesExtractor`."""
    extractor = model.policy.features_extractor
    inner = getattr(extractor, "net", None)
    settings = getattr(inner, "settings", None)
    if not isinstance(settings, NetworkSettings):
        raise ValueError("this SB3 model does not use agents.sb3_features."
                         "SearchFeaturesExtractor; it cannot be exported to the safe format")
    net = SearchActorCritic(settings)
    net.load_state_dict(from_sb3_state_dict(model.policy.state_dict()))
    net.eval()
    return net


def load_sb3(path: str | os.PathLike[str]):
    """Load an SB3 zip (PPO, or sb3-contrib's MaskablePPO). **Unpickles: trusted files
    only.**"""
    from stable_baselines3 import PPO

    try:
        return PPO.load(path, device="cpu")
    except (ValueError, KeyError, TypeError, RuntimeError):
        from sb3_contrib import MaskablePPO

        return MaskablePPO.load(path, device="cpu")


def export_sb3(model_or_path, out: str | os.PathLike[str],
               card: Mapping[str, Any] | None = None) -> Path:
    """Write an SB3 model (or zip: **unpickled, trusted files only**) in the safe format."""
    model = load_sb3(model_or_path) if isinstance(model_or_path, (str, os.PathLike)) \
        else model_or_path
    return save_network(_sb3_network(model), out, card)


def observation_tensors(obs: Mapping[str, Any], batch: bool) -> dict[str, torch.Tensor]:
    """float32 tensors of an observation dict (``batch=False``: one observation, a batch
    axis added)."""
    out = {}
    for k, v in obs.items():
        t = torch.as_tensor(np.asarray(v, dtype=np.float32))
        out[k] = t if batch else t[None]
    return out


def masked_scores(net: SearchActorCritic, t: Mapping[str, torch.Tensor],
                  allowed: torch.Tensor | None) -> np.ndarray:
    """(N, n_actions) float32 logits of ``net`` on the tensors ``t``, the actions ``allowed``
    (an (N, n_actions) bool tensor; None: all) leaves at ``-inf``: what
    :func:`agents.decoding.decode` takes."""
    with torch.no_grad():
        logits = net.logits(t)
    if allowed is not None:
        logits = logits.masked_fill(~allowed, float("-inf"))
    return logits.numpy()


@contextmanager
def one_thread() -> Iterator[None]:
    """Torch on one intra-op thread inside the block, the caller's count restored after
    (module docstring: why a policy's forward passes run so)."""
    n = torch.get_num_threads()
    if n == 1:
        yield
        return
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(n)


class PPOPolicy:
    """A trained network acting deterministically (see the module docstring).

    Args:
        spec: the env's :class:`~agents.base.EnvSpec` (checked against the model card: grid
            shape, number of sonars, actions).
        path: a safe weights file (``.pt`` with its ``.json`` card) or an SB3 ``.zip``
            (**unpickled: trusted files only**); default the shipped policy for
            ``spec.n_sonars`` (:data:`PRETRAINED`).
        network: an already built :class:`~agents.networks.SearchActorCritic` (instead of
            ``path``; used by the training script's validation).
        decoding: how a team's moves are taken from the scores
            (:data:`agents.decoding.DECODINGS`); default the card's ``"decoding"``, else
            ``"independent"``. One sonar: the same either way.
    """

    def __init__(self, spec: EnvSpec, path: str | os.PathLike[str] | None = None,
                 network: SearchActorCritic | None = None,
                 decoding: str | None = None) -> None:
        self.spec = spec
        self.card: dict[str, Any] = {}
        if network is None:
            if path is None:
                name = PRETRAINED.get(spec.n_sonars)
                if name is None or not (PRETRAINED_DIR / name).is_file():
                    raise FileNotFoundError(
                        f"no shipped PPO policy for {spec.n_sonars} sonar(s) in "
                        f"{os.fspath(PRETRAINED_DIR)!r}; train one with 'subsearch train' "
                        "and pass path=... (or --ppo-path in 'subsearch evaluate')"
                    )
                path = PRETRAINED_DIR / name
            if Path(path).suffix == ".zip":
                network = _sb3_network(load_sb3(path))
            else:
                network, self.card = load_network(path)
        self.net = network
        self.decoding = check_decoding(decoding or self.card.get("decoding", "independent"))
        s = network.settings
        if (s.nx, s.ny) != (spec.nx, spec.ny):
            raise ValueError(f"policy grid {s.nx}x{s.ny} does not match the env's "
                             f"{spec.nx}x{spec.ny}")
        if spec.n_sonars > 1 and s.n_positions != spec.n_sonars:
            raise ValueError(f"policy trained for {s.n_positions} sonar(s), env has "
                             f"{spec.n_sonars}")
        n_actions = 9 if spec.action_mode == "move" else spec.n_cells
        if s.n_actions != n_actions:
            raise ValueError(f"policy has {s.n_actions} actions, env {n_actions}")
        self._masks = None
        if spec.action_mode == "move":
            self._masks = torch.as_tensor(
                np.stack([spec.move_mask(c) for c in range(spec.n_cells)]).astype(bool)
            )

    def reset(self, seed: int | None = None) -> None:
        """Nothing to reset: the policy is deterministic and memoryless."""

    def _mask(self, position: torch.Tensor) -> torch.Tensor | None:
        if self._masks is None:
            return None
        return self._masks[torch.as_tensor(own_cells(position.numpy(), self.spec.nx,
                                                     self.spec.ny))]

    def _check_keys(self, observation: Mapping[str, Any]) -> None:
        s = self.net.settings
        missing = sorted(set(s.map_keys + s.vector_keys) - set(observation))
        if missing:
            opts = self.card.get("env", {}).get("overrides", {})
            hint = {k: opts[k] for k in OBSERVATION_OPTIONS if k in opts}
            raise KeyError(f"the observation lacks {missing}, which this policy was trained "
                           f"with: make the env with {hint or 'the options of its model card'}"
                           " (subsearch evaluate adds them itself)")

    def act_batch(self, observations: Mapping[str, Any], n_sonars: int = 1) -> np.ndarray:
        """(N,) int64 actions of a batch of observations (arrays with a leading axis). With
        ``n_sonars`` > 1 the rows are whole teams (team-major, each team's sonars in index
        order), their moves decoded as :attr:`decoding` says (:mod:`agents.decoding`)."""
        self._check_keys(observations)
        t = observation_tensors(observations, batch=True)
        mask = self._mask(t["position"])
        with one_thread():
            scores = masked_scores(self.net, t, mask)
        decoding = self.decoding if mask is not None else "independent"  # cell mode: no moves
        return decode(scores, t["position"].numpy(), self.spec.nx, self.spec.ny, n_sonars,
                      decoding)

    def act(self, observation: Mapping[str, Any], info: Any = None) -> Any:
        """Gymnasium: an int; PettingZoo team (dict agent -> observation): dict agent -> int.
        ``info`` is not read."""
        if "belief" in observation:
            self._check_keys(observation)
            t = observation_tensors(observation, batch=False)
            with one_thread():
                return int(self.net.act(t, self._mask(t["position"]))[0])
        agents = list(observation)
        keys = observation[agents[0]].keys()
        batch = {k: np.stack([np.asarray(observation[a][k]) for a in agents]) for k in keys}
        actions = self.act_batch(batch, len(agents))
        return {a: int(actions[i]) for i, a in enumerate(agents)}
