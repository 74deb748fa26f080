"""Episode generation: the hidden targets and the drift forecast of each episode.

An episode is fixed before any action is taken, from its own random streams: the concrete
scenario (``Scenario.sample_episode``), the true target trajectories (one Monte Carlo draw of
the drift model per target) and the forecast trajectory (the same model without the
perturbation: the predicted centre of the paper's Poisson prior). So every policy that plays
seed s faces the same targets.

Episode ``j`` of a stream seeded with ``entropy`` draws everything from
``SeedSequence(entropy, spawn_key=(j,))``, split into two streams: the episode stream
(the scenario sample, then the targets' perturbations, then one uniform per step, target
and sonar for the detection draws) and the belief stream (particle-filter cloud, noise and
resampling). An :class:`EpisodeBank` serves one such stream per environment and
simulates the episodes of many streams in one vectorised drift call when the drift model
has no stochastic forcing; with diffusion or a correlated perturbation each episode is
simulated on its own so that its noise comes from its own stream. Either way episode ``j``
of a stream is the same, whatever was simulated beside it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .drift import DriftModel, DriftState
from .scenario import Scenario


class _LazyStreams:
    """The generators of one episode, created on first use (each costs ~30 µs)."""

    __slots__ = ("_seqs", "_gens")

    def __init__(self, entropy: int, index: int) -> None:
        self._seqs = np.random.SeedSequence(entropy, spawn_key=(index,)).spawn(2)
        self._gens: list[np.random.Generator | None] = [None] * 2

    def get(self, i: int) -> np.random.Generator:
        g = self._gens[i]
        if g is None:
            g = self._gens[i] = np.random.Generator(np.random.PCG64(self._seqs[i]))
        return g


EPISODE, BELIEF = range(2)


@dataclass
class Episode:
    """Everything about one episode that no action can change.

    Attributes:
        scenario: the concrete (sampled) scenario of the episode.
        times_s: (n_times,) sample times of the trajectories: 0 (loss of contact), then
            the search-interval boundaries t0 + k t_i, k = 0..n (eq 6).
        targets_xy: (n_targets, n_times, 2) true horizontal positions of the targets.
        forecast_xy: (n_times, 2) drift forecast without perturbation (Poisson centre).
        detect_draws: (n, n_targets, n_sonars) uniforms: a look of sonar k at target j
            in step i (1-based) succeeds when ``detect_draws[i - 1, j, k] < q``.
    """

    scenario: Scenario
    times_s: np.ndarray
    targets_xy: np.ndarray
    forecast_xy: np.ndarray
    detect_draws: np.ndarray
    streams: _LazyStreams = field(repr=False)

    @property
    def belief_rng(self) -> np.random.Generator:
        """Stream for the belief (particle-filter cloud, its noise and resampling)."""
        return self.streams.get(BELIEF)



class EpisodeBank:
    """Deterministic episode streams for ``n_streams`` environments.

    Args:
        scenario: the (possibly randomised) scenario.
        drift: the shared drift model (ocean) used for the targets and the forecast.
        n_targets: hidden targets per episode.
        n_sonars: searchers (for the detection draws).
        n_streams: one stream per environment.
        max_batch: most episodes a stream simulates ahead.
    """

    def __init__(self, scenario: Scenario, drift: DriftModel, n_targets: int = 1,
                 n_sonars: int = 1, n_streams: int = 1, max_batch: int = 64) -> None:
        self.scenario = scenario
        self.drift = drift
        self.n_targets = n_targets
        self.n_sonars = n_sonars
        self.max_batch = max_batch
        k = np.arange(scenario.horizon_steps + 1)
        self.times_s = np.concatenate([[0.0], scenario.t0_s + scenario.step_s * k])
        self._stochastic = scenario.diffusivity_m2s > 0 or scenario.perturbation_correlation_s > 0
        self._entropy = [0] * n_streams
        self._next = [0] * n_streams
        self._batch = [1] * n_streams
        self._pools: list[list[Episode]] = [[] for _ in range(n_streams)]

    def seed(self, stream: int, entropy: int) -> None:
        """Restart a stream: its next episode is episode 0 of ``entropy``."""
        self._entropy[stream] = int(entropy)
        self._next[stream] = 0
        self._pools[stream].clear()
        self._batch[stream] = 1  # a seeded reset usually wants just this one episode

    def next(self, stream: int) -> Episode:
        """The next episode of a stream."""
        if not self._pools[stream]:
            self._refill(stream)
        return self._pools[stream].pop(0)

    def _refill(self, stream: int) -> None:
        """Simulate ahead for ``stream`` and, in the same call, for every stream whose pool
        is running low (so a batch of environments shares the drift computation)."""
        if self._stochastic:
            plan = [(stream, 1)]
        else:
            plan = [
                (s, self._batch[s])
                for s in range(len(self._pools))
                if s == stream or len(self._pools[s]) < max(1, self._batch[s] // 4)
            ]
        requests = []
        for s, size in plan:
            first = self._next[s]
            requests += [(s, self._entropy[s], j) for j in range(first, first + size)]
            self._next[s] += size
            self._batch[s] = min(2 * self._batch[s], self.max_batch)
        for (s, _, _), ep in zip(requests, self._simulate(requests), strict=True):
            self._pools[s].append(ep)

    def _simulate(self, requests: list[tuple[int, int, int]]) -> list[Episode]:
        scenarios, states, streams, draws = [], [], [], []
        shape = (self.scenario.horizon_steps, self.n_targets, self.n_sonars)
        for _, entropy, j in requests:
            st = _LazyStreams(entropy, j)
            rng = st.get(EPISODE)
            ep = self.scenario.sample_episode(rng)
            # The targets and, last, the forecast particle (no perturbation).
            pair = self.drift.initial_state(self.n_targets + 1, rng, scenario=ep)
            pair.perturbation[-1] = 0.0
            draws.append(rng.random(shape))
            scenarios.append(ep)
            states.append(pair)
            streams.append(st)
        state = DriftState.concatenate(states)
        # With stochastic forcing there is exactly one episode per call: its own stream.
        noise_rng = streams[0].get(EPISODE)
        xy = np.empty((len(self.times_s), len(state.position), 2))
        xy[0] = state.position[:, :2]
        for k, gap in enumerate(np.diff(self.times_s), start=1):
            self.drift.advance(state, float(gap), noise_rng)  # sub-steps of drift_dt_s
            xy[k] = state.position[:, :2]
        per = self.n_targets + 1
        xy = xy.reshape(len(self.times_s), len(scenarios), per, 2).transpose(1, 2, 0, 3)
        return [
            Episode(
                scenario=ep,
                times_s=self.times_s,
                targets_xy=np.ascontiguousarray(xy[i, : self.n_targets]),
                forecast_xy=np.ascontiguousarray(xy[i, self.n_targets]),
                detect_draws=draws[i],
                streams=streams[i],
            )
            for i, ep in enumerate(scenarios)
        ]
