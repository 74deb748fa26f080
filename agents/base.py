"""The policy protocol and what every policy may know about the environment."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from subsearch_env.grid import MOVES


@runtime_checkable
class Policy(Protocol):
    """A searcher: ``reset`` at the start of an episode, then ``act`` on each observation.

    Policies see only what a learned policy sees: the observation and the documented
    ``info`` keys, never ``info["target_cell"]``.
    """

    def reset(self, seed: int | None = None) -> None: ...

    def act(self, observation: dict[str, np.ndarray], info: dict[str, Any]) -> int: ...


@dataclass(frozen=True)
class EnvSpec:
    """Static facts of the environment a policy plays (the spaces' shapes, not the state)."""

    nx: int
    ny: int
    action_mode: str = "move"

    @classmethod
    def of(cls, env) -> EnvSpec:
        """Read the grid shape and action mode from a SubSearch env (wrapped or not)."""
        core = env.unwrapped.core
        return cls(core.nx, core.ny, core.action_mode)

    def cell_of(self, position: np.ndarray) -> tuple[int, int]:
        """(ix, iy) of a normalised sonar position from the observation."""
        ix = min(int(position[0] * self.nx), self.nx - 1)
        iy = min(int(position[1] * self.ny), self.ny - 1)
        return ix, iy

    def step_towards(self, here: tuple[int, int], goal: tuple[int, int]) -> int:
        """The ``move`` action of one shortest (8-connected) path from ``here`` to ``goal``;
        0 (stay and search) when already there."""
        dx = int(np.sign(goal[0] - here[0]))
        dy = int(np.sign(goal[1] - here[1]))
        return int(np.flatnonzero((MOVES[:, 0] == dx) & (MOVES[:, 1] == dy))[0])

    def action_for(self, here: tuple[int, int], goal: tuple[int, int]) -> int:
        """The action that heads for (``move``) or picks (``cell``) the goal cell."""
        if self.action_mode == "cell":
            return goal[0] + self.nx * goal[1]
        return self.step_towards(here, goal)
