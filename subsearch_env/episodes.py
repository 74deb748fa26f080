"""Episode generation: the hidden targets and the drift forecast of each episode.

An episode is fixed before any action is taken, from its own random streams: the concrete
scenario (``Scenario.sample_episode``), the true target trajectories (one Monte Carlo draw of
the drift model per target) and the forecast trajectory (the same model without the
perturbation: the predicted centre of the paper's Poisson prior). So every policy that plays
seed s faces the same targets.

Episode ``j`` of a source seeded with ``entropy`` draws everything from
``SeedSequence(entropy, spawn_key=(j,))``, split into four streams (scenario, targets,
belief, detection). Episodes are simulated in batches (one vectorised drift call for many
episodes) when the drift model has no stochastic forcing; with diffusion or a correlated
perturbation each episode is simulated on its own so that its noise comes from its own
stream. Either way episode ``j`` is the same.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .drift import DriftModel, DriftState
from .scenario import Scenario


@dataclass
class Episode:
    """Everything about one episode that no action can change.

    Attributes:
        scenario: the concrete (sampled) scenario of the episode.
        times_s: (n_times,) sample times of the trajectories: 0 (loss of contact), then
            the search-interval boundaries t0 + k t_i, k = 0..n (eq 6).
        targets_xy: (n_targets, n_times, 2) true horizontal positions of the targets.
        forecast_xy: (n_times, 2) drift forecast without perturbation (Poisson centre).
        belief_rng: stream for the belief (particle filter initial cloud and noise).
        detect_rng: stream for the detection draws (q < 1).
    """

    scenario: Scenario
    times_s: np.ndarray
    targets_xy: np.ndarray
    forecast_xy: np.ndarray
    belief_rng: np.random.Generator
    detect_rng: np.random.Generator


def _streams(entropy: int, index: int) -> list[np.random.Generator]:
    seq = np.random.SeedSequence(entropy, spawn_key=(index,))
    return [np.random.Generator(np.random.PCG64(s)) for s in seq.spawn(4)]


class EpisodeSource:
    """Deterministic stream of episodes for one environment.

    Args:
        scenario: the (possibly randomised) scenario.
        drift: the shared drift model (ocean) used for the targets and the forecast.
        n_targets: hidden targets per episode.
        max_batch: largest number of episodes simulated in one vectorised call.
    """

    def __init__(self, scenario: Scenario, drift: DriftModel, n_targets: int = 1,
                 max_batch: int = 128):
        self.scenario = scenario
        self.drift = drift
        self.n_targets = n_targets
        self.max_batch = max_batch
        k = np.arange(scenario.horizon_steps + 1)
        self.times_s = np.concatenate([[0.0], scenario.t0_s + scenario.step_s * k])
        self._stochastic = scenario.diffusivity_m2s > 0 or scenario.perturbation_correlation_s > 0
        self._entropy = 0
        self._next = 0
        self._pool: list[Episode] = []
        self._batch = 1

    def seed(self, entropy: int) -> None:
        """Restart the stream: the next episode is episode 0 of ``entropy``."""
        self._entropy = int(entropy)
        self._next = 0
        self._pool.clear()
        self._batch = 1  # a seeded reset usually wants just this one episode

    def next(self) -> Episode:
        """The next episode of the stream."""
        if not self._pool:
            size = 1 if self._stochastic else self._batch
            self._pool = self._simulate(range(self._next, self._next + size))
            self._next += size
            self._batch = min(2 * self._batch, self.max_batch)
        return self._pool.pop(0)

    def _simulate(self, indices: range) -> list[Episode]:
        scenarios, states, belief_rngs, detect_rngs, target_rngs = [], [], [], [], []
        for j in indices:
            scenario_rng, target_rng, belief_rng, detect_rng = _streams(self._entropy, j)
            ep = self.scenario.sample_episode(scenario_rng)
            targets = self.drift.initial_state(self.n_targets, target_rng, scenario=ep)
            forecast = self.drift.initial_state(1, np.random.default_rng(0), scenario=ep)
            forecast.perturbation[...] = 0.0
            scenarios.append(ep)
            states += [targets, forecast]
            belief_rngs.append(belief_rng)
            detect_rngs.append(detect_rng)
            target_rngs.append(target_rng)
        state = DriftState.concatenate(states)
        # One noise stream per call; with noise there is exactly one episode per call.
        noise_rng = target_rngs[0]
        xy = np.empty((len(self.times_s), len(state.position), 2))
        xy[0] = state.position[:, :2]
        for k, gap in enumerate(np.diff(self.times_s), start=1):
            self.drift.advance(state, float(gap), noise_rng)  # sub-steps of drift_dt_s
            xy[k] = state.position[:, :2]
        per = self.n_targets + 1
        episodes = []
        for i, ep in enumerate(scenarios):
            block = xy[:, i * per : (i + 1) * per]
            episodes.append(
                Episode(
                    scenario=ep,
                    times_s=self.times_s,
                    targets_xy=np.ascontiguousarray(block[:, : self.n_targets].transpose(1, 0, 2)),
                    forecast_xy=np.ascontiguousarray(block[:, self.n_targets]),
                    belief_rng=belief_rngs[i],
                    detect_rng=detect_rngs[i],
                )
            )
        return episodes
