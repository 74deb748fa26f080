"""A policy restored from an RLlib checkpoint: ``make_policy("rllib:PATH", spec=...)``.

``PATH`` is what ``subsearch train --backend rllib`` writes (``RUN_DIR/checkpoint``, an
``Algorithm.save_to_path`` directory), or any directory inside it down to one module's
(``.../learner_group/learner/rl_module/<module id>``). The module id is found by itself:
``shared`` (the multi-sonar run's one policy) or ``default_policy`` (a single-env run), or
the only module there is; ``module_id=`` picks another.

The restored :class:`~agents.rllib_module.SearchPPOModule` acts greedily (deterministic):
the argmax of its logits, from the observation alone (``info`` is not read). In the team
env every agent acts on its own observation with the same module (decentralised, as it was
trained). The module is loaded once per path and process and shared by every policy
instance (the evaluation harness builds one per sub-environment).

Safety: an RLlib checkpoint is a set of pickles (RLlib's format); restoring one runs code
named in it, like ``torch.load`` without ``weights_only``. Load only checkpoints you trust
(your own runs). Needs ``ray[rllib]`` (``pip install -e '.[rllib]'``); no Ray cluster is
started.
"""

from __future__ import annotations

import os
import threading
from pathlib import Path
from typing import Any

import numpy as np

from .base import EnvSpec

__all__ = ["RLlibPolicy", "load_module", "module_dir"]

#: Module ids tried in order when a checkpoint holds several and none is named.
PREFERRED_IDS = ("shared", "default_policy")

_CACHE: dict[tuple[str, str | None], Any] = {}
_LOCK = threading.Lock()


def _is_module_dir(p: Path) -> bool:
    return (p / "module_state.pkl").is_file() and (p / "class_and_ctor_args.pkl").is_file()


def module_dir(path: str | os.PathLike[str], module_id: str | None = None) -> Path:
    """The directory of one ``RLModule`` inside an RLlib checkpoint ``path`` (module
    docstring); ValueError naming what is missing."""
    p = Path(path).expanduser()
    if not p.is_dir():
        raise ValueError(f"rllib checkpoint {os.fspath(path)!r}: no such directory")
    for sub in ("learner_group", "learner", "rl_module"):
        if (p / sub).is_dir():
            p = p / sub
    if module_id is not None:
        if (p / module_id).is_dir():
            p = p / module_id
        if not _is_module_dir(p):
            raise ValueError(f"rllib checkpoint {os.fspath(path)!r}: no module {module_id!r}")
        return p
    if _is_module_dir(p) and p.name not in ("rl_module",):
        return p
    ids = sorted(c.name for c in p.iterdir() if c.is_dir() and _is_module_dir(c))
    for name in PREFERRED_IDS:
        if name in ids:
            return p / name
    if len(ids) == 1:
        return p / ids[0]
    if not ids:
        raise ValueError(
            f"rllib checkpoint {os.fspath(path)!r}: no RLModule found (expected an "
            "Algorithm checkpoint of `subsearch train --backend rllib`)"
        )
    raise ValueError(f"rllib checkpoint {os.fspath(path)!r} holds modules {ids}: "
                     "pass module_id=")


def load_module(path: str | os.PathLike[str], module_id: str | None = None):
    """The ``RLModule`` of checkpoint ``path`` in eval mode, on the CPU (cached per path)."""
    d = module_dir(path, module_id).resolve()
    key = (os.fspath(d), module_id)
    with _LOCK:
        if key not in _CACHE:
            try:
                from ray.rllib.core.rl_module.rl_module import RLModule
            except ImportError:
                raise ValueError(
                    "rllib: policies need Ray RLlib: pip install -e '.[rllib]'"
                ) from None
            module = RLModule.from_checkpoint(d)
            module.eval()
            _CACHE[key] = module
        return _CACHE[key]


class RLlibPolicy:
    """Greedy (argmax) actions of an RLModule restored from an RLlib checkpoint.

    Args:
        spec: the environment's :class:`~agents.base.EnvSpec` (checked against the module:
            the same grid and number of actions).
        checkpoint: the checkpoint directory (module docstring).
        module_id: which module of a checkpoint with several.
    """

    def __init__(self, spec: EnvSpec, checkpoint: str | os.PathLike[str],
                 module_id: str | None = None) -> None:
        import torch

        self._torch = torch
        self.spec = spec
        self.checkpoint = os.fspath(checkpoint)
        self.module = load_module(checkpoint, module_id)
        s = getattr(self.module, "settings", None)
        n_actions = int(self.module.action_space.n)
        expected = spec.n_cells if spec.action_mode == "cell" else 9
        if n_actions != expected:
            raise ValueError(f"rllib checkpoint {self.checkpoint!r}: the module has "
                             f"{n_actions} actions, the env {expected}")
        if s is not None and (s.nx, s.ny) != (spec.nx, spec.ny):
            raise ValueError(f"rllib checkpoint {self.checkpoint!r}: trained on a "
                             f"{s.nx}x{s.ny} grid, the env's is {spec.nx}x{spec.ny}")
        if s is not None and s.n_positions != spec.n_sonars:
            raise ValueError(f"rllib checkpoint {self.checkpoint!r}: trained with "
                             f"{s.n_positions} sonar(s), the env has {spec.n_sonars}")

    def reset(self, seed: int | None = None) -> None:
        """Nothing to reset: the policy is deterministic and memoryless."""

    def _actions(self, observations: list[dict[str, Any]]) -> np.ndarray:
        torch = self._torch
        batch = {
            key: torch.as_tensor(np.stack([np.asarray(o[key], dtype=np.float32)
                                           for o in observations]))
            for key in observations[0]
        }
        with torch.no_grad():
            out = self.module.forward_inference({"obs": batch})
        return out["action_dist_inputs"].argmax(dim=-1).numpy()

    def act(self, observation: dict[str, Any], info: dict[str, Any] | None = None) -> Any:
        """An int for a single env's observation; a dict agent -> int for the team env's
        dict of observations (each agent on its own observation)."""
        if "belief" in observation:
            return int(self._actions([observation])[0])
        agents = list(observation)
        actions = self._actions([observation[a] for a in agents])
        return {a: int(actions[i]) for i, a in enumerate(agents)}
