"""The paper's baseline: search the cell of maximum current probability."""

from __future__ import annotations

from typing import Any

import numpy as np

from .base import EnvSpec


class GreedyPolicy:
    """Go to and search the most probable cell under the current belief (paper §3.1).

    ``move`` mode: one step of a shortest 8-connected path towards it each step (every cell
    on the way is swept too), staying to search when there; ``cell`` mode: that cell
    directly. Ties: the lowest flat label N_g (eq 1), i.e. the southernmost row, then the
    westernmost column; deterministic.
    """

    def __init__(self, spec: EnvSpec) -> None:
        self.spec = spec

    def reset(self, seed: int | None = None) -> None:
        pass

    def act(self, observation: dict[str, np.ndarray], info: dict[str, Any]) -> int:
        goal = divmod(int(np.argmax(observation["belief"])), self.spec.nx)[::-1]
        here = self.spec.cell_of(observation["position"])
        return self.spec.action_for(here, goal)


class RandomPolicy:
    """Uniformly random actions from its own seeded stream (``move``: only on-grid moves)."""

    def __init__(self, spec: EnvSpec) -> None:
        self.spec = spec
        self.rng = np.random.default_rng()

    def reset(self, seed: int | None = None) -> None:
        if seed is not None:
            self.rng = np.random.default_rng(seed)

    def act(self, observation: dict[str, np.ndarray], info: dict[str, Any]) -> int:
        if self.spec.action_mode == "cell":
            return int(self.rng.integers(self.spec.nx * self.spec.ny))
        mask = info.get("action_mask")
        allowed = np.flatnonzero(mask) if mask is not None else np.arange(9)
        return int(self.rng.choice(allowed))
