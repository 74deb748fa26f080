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

The episode stream's numbers are all doubles (``random`` and ``uniform``), so a batch draws
them at once with :func:`~subsearch_env.pcg64.pcg64_doubles` (numpy's PCG64, bit for bit)
instead of creating a ``Generator`` per episode; a numpy ``Generator`` is made only for what
needs one (the belief stream, and the drift noise of a stochastic episode).
"""

from __future__ import annotations

from bisect import bisect_right
from collections import deque

import numpy as np
from numba import njit
from numpy.random import PCG64, Generator, SeedSequence
from numpy.random.bit_generator import ISpawnableSeedSequence

from .drift import DriftModel, DriftState, vehicle_rows
from .ensemble import ENSEMBLE_SIZE, ensemble_rings, ensemble_rings_threads, ensemble_uniforms
from .grid import Grid
from .pcg64 import pcg64_doubles
from .scenario import EPISODE_DRAWS, Scenario

EPISODE, BELIEF = range(2)

#: Most episodes drifted together: their particles (and the ensemble's) stay in the cache.
TRACE_CHUNK = 64


class _LazyStreams:
    """The generators of one episode: ``SeedSequence(entropy, spawn_key=(index, k))`` for
    k = EPISODE, BELIEF (the two children ``SeedSequence(entropy, spawn_key=(index,))
    .spawn(2)`` would give), each created on first use, at the start of its stream.
    ``words``: (2, 4) the PCG64 seed words of both sequences when already computed."""

    __slots__ = ("_entropy", "_index", "_words", "_gens")

    def __init__(self, entropy: int, index: int, words: np.ndarray | None = None) -> None:
        self._entropy = entropy
        self._index = index
        self._words = words
        self._gens: list[np.random.Generator | None] = [None, None]

    def get(self, i: int) -> np.random.Generator:
        g = self._gens[i]
        if g is None:
            key = (self._index, i)
            if self._words is not None:
                seq = _SpawnedSeed(self._entropy, key, self._words[i])
            else:
                seq = SeedSequence(self._entropy, spawn_key=key)
            g = self._gens[i] = Generator(PCG64(seq))
        return g


# ---------------------------------------------------------------------------------------
# SeedSequence(entropy, spawn_key=(j, k)) for many j at once
# ---------------------------------------------------------------------------------------
# numpy's SeedSequence hashes the run entropy (padded to the pool size when there is a
# spawn key) into a pool of 4 uint32 words, then mixes each spawn-key word into every pool
# word, and PCG64 is seeded with generate_state(4, uint64). The pool after the run entropy
# is SeedSequence(entropy).pool (hashing an absent word is hashing 0), and the hash constant
# then has been multiplied once per hashmix: 16 + 4 (L - 4)^+ times for L entropy words. So a
# stream's episodes share that prefix and only the spawn words (j, k) are mixed per episode,
# in one compiled loop. Every value equals numpy's (tests/test_episodes.py).
_M32 = np.uint64(0xFFFFFFFF)
_S16 = np.uint64(16)
_INIT_A, _MULT_A = 0x43B0D7E5, 0x931E8875
_INIT_B, _MULT_B = np.uint64(0x8B51F9DD), np.uint64(0x58F38DED)
_MIX_L, _MIX_R = np.uint64(0xCA01F9DD), np.uint64(0x4973F715)
_MULT_A64 = np.uint64(_MULT_A)


def _run_entropy(entropy: int) -> tuple[int, int, int, int, int]:
    """The pool words after hashing ``entropy`` and the hash constant that comes next."""
    pool = SeedSequence(entropy).pool  # validates entropy (a non-negative int) like numpy
    n_words = max(1, (int(entropy).bit_length() + 31) // 32)
    n_hashes = 16 + 4 * max(0, n_words - 4)
    h = (_INIT_A * pow(_MULT_A, n_hashes, 1 << 32)) & 0xFFFFFFFF
    return int(pool[0]), int(pool[1]), int(pool[2]), int(pool[3]), h


@njit(cache=True, nogil=True)
def _spawned_words(prefix, keys):  # pragma: no cover (compiled)
    """PCG64 seed words (E, 4) of SeedSequence(entropy_e, spawn_key=keys[e]).

    prefix: (E, 5) uint64, the pool words and next hash constant of each run entropy
    (:func:`_run_entropy`); keys: (E, W) uint64, the spawn-key words (each < 2**32)."""
    n = prefix.shape[0]
    out = np.empty((n, 4), dtype=np.uint64)
    pool = np.empty(4, dtype=np.uint64)
    state = np.empty(8, dtype=np.uint64)
    for e in range(n):
        for d in range(4):
            pool[d] = prefix[e, d]
        h = prefix[e, 4]
        for w in range(keys.shape[1]):
            value = keys[e, w]
            for d in range(4):
                x = (value ^ h) & _M32  # hashmix(value, h)
                h = (h * _MULT_A64) & _M32
                x = (x * h) & _M32
                x ^= x >> _S16
                r = ((_MIX_L * pool[d]) - (_MIX_R * x)) & _M32  # mix(pool[d], x)
                r ^= r >> _S16
                pool[d] = r
        hb = _INIT_B
        for i in range(8):  # generate_state(8 uint32 words)
            x = (pool[i % 4] ^ hb) & _M32
            hb = (hb * _MULT_B) & _M32
            x = (x * hb) & _M32
            x ^= x >> _S16
            state[i] = x
        for i in range(4):  # little-endian pairs -> uint64
            out[e, i] = state[2 * i] | (state[2 * i + 1] << np.uint64(32))
    return out


class _SpawnedSeed(ISpawnableSeedSequence):
    """``SeedSequence(entropy, spawn_key=spawn_key)`` whose PCG64 seed (the only state a
    BitGenerator asks of it) was computed in a batch; anything else is delegated."""

    def __init__(self, entropy: int, spawn_key: tuple[int, ...], words: np.ndarray) -> None:
        self.entropy = entropy
        self.spawn_key = spawn_key
        self._words = words
        self._seq: SeedSequence | None = None

    def _full(self) -> SeedSequence:
        if self._seq is None:
            self._seq = SeedSequence(self.entropy, spawn_key=self.spawn_key)
        return self._seq

    def generate_state(self, n_words, dtype=np.uint32):
        if n_words == 4 and (dtype is np.uint64 or np.dtype(dtype) == np.uint64):
            return self._words.copy()
        return self._full().generate_state(n_words, dtype)

    def spawn(self, n_children):
        return self._full().spawn(n_children)


class _Requests:
    """The episodes of one batch, in batch order, as runs of consecutive episodes of one
    stream: ``(stream, entropy, first j, count)`` (a few per batch, rather than a tuple
    per episode that Python's garbage collector would walk)."""

    __slots__ = ("runs", "_offsets")

    def __init__(self, runs: list[tuple[int, int, int, int]]) -> None:
        self.runs = runs
        self._offsets = [0]
        for run in runs:
            self._offsets.append(self._offsets[-1] + run[3])

    @classmethod
    def of(cls, episodes: list[tuple[int, int, int]]) -> _Requests:
        """From ``(stream, entropy, j)`` per episode (consecutive ones merged into runs)."""
        runs: list[tuple[int, int, int, int]] = []
        for s, e, j in episodes:
            if runs and runs[-1][:2] == (s, e) and runs[-1][2] + runs[-1][3] == j:
                runs[-1] = (s, e, runs[-1][2], runs[-1][3] + 1)
            else:
                runs.append((s, e, j, 1))
        return cls(runs)

    def __len__(self) -> int:
        return self._offsets[-1]

    def __getitem__(self, i: int) -> tuple[int, int, int]:
        """``(stream, entropy, j)`` of the batch's episode i."""
        r = bisect_right(self._offsets, i) - 1
        s, e, first, _ = self.runs[r]
        return s, e, first + i - self._offsets[r]


class _Batch:
    """The arrays of E episodes simulated together (one row each) and their streams."""

    __slots__ = ("template", "values", "times_s", "xy", "cells", "draws", "vehicles",
                 "n_targets", "requests", "words", "rings", "relax")

    def __init__(self, template, values, times_s, xy, cells, draws, vehicles, n_targets,
                 requests, words, rings=None, relax=None) -> None:
        self.template, self.values, self.times_s = template, values, times_s
        self.xy, self.cells, self.draws, self.vehicles = xy, cells, draws, vehicles
        self.n_targets, self.requests, self.words = n_targets, requests, words
        self.rings, self.relax = rings, relax


class Episode:
    """Everything about one episode that no action can change (views of its batch).

    Attributes:
        scenario: the concrete (sampled) scenario of the episode (made on first use).
        times_s: (n_times,) sample times of the trajectories: 0 (loss of contact), then
            the search-interval boundaries t0 + k t_i, k = 0..n (eq 6).
        targets_xy: (n_targets, n_times, 2) true horizontal positions of the targets.
        forecast_xy: (n_times, 2) drift forecast without perturbation (Poisson centre).
        forecast_cells: (n_times, 2) int64 cell indices (ix, iy) of the forecast, clipped
            to the grid (``Grid.nearest_cell``).
        ring_pmf: (n + 1, n_k) the calibrated ring prior at t0 + k t_i (``poisson_form =
            "ensemble"``, :mod:`subsearch_env.ensemble`; else None).
        relax: (n + 1,) the share of the look record kept into each interval (likewise).
        detect_draws: (n, n_targets, n_sonars) uniforms: a look of sonar k at target j
            in step i (1-based) succeeds when ``detect_draws[i - 1, j, k] < q``.
        sonar_start_m: (2,) where the sonars start.
        vehicle: (14,) the vehicle row of the drift model (``drift.vehicle_rows``).
        streams: the episode's generators (``streams.get(EPISODE)`` at its start).
    """

    __slots__ = ("_batch", "_i", "_scenario", "_streams")

    def __init__(self, batch: _Batch, i: int) -> None:
        self._batch, self._i = batch, i
        self._scenario: Scenario | None = None
        self._streams: _LazyStreams | None = None

    @property
    def scenario(self) -> Scenario:
        if self._scenario is None:
            self._scenario = self._batch.template.episode(self._batch.values, self._i)
        return self._scenario

    @property
    def times_s(self) -> np.ndarray:
        return self._batch.times_s

    @property
    def targets_xy(self) -> np.ndarray:
        return self._batch.xy[self._i, : self._batch.n_targets]

    @property
    def forecast_xy(self) -> np.ndarray:
        return self._batch.xy[self._i, self._batch.n_targets]

    @property
    def forecast_cells(self) -> np.ndarray:
        return self._batch.cells[self._i]

    @property
    def ring_pmf(self) -> np.ndarray | None:
        return None if self._batch.rings is None else self._batch.rings[self._i]

    @property
    def relax(self) -> np.ndarray | None:
        return None if self._batch.relax is None else self._batch.relax[self._i]

    @property
    def detect_draws(self) -> np.ndarray:
        return self._batch.draws[self._i]

    @property
    def sonar_start_m(self) -> np.ndarray:
        return self._batch.values.sonar_start[self._i]

    @property
    def vehicle(self) -> np.ndarray:
        return self._batch.vehicles[self._i]

    @property
    def streams(self) -> _LazyStreams:
        if self._streams is None:
            _, entropy, j = self._batch.requests[self._i]
            self._streams = _LazyStreams(entropy, j, self._batch.words[self._i])
        return self._streams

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
        self.grid = Grid.from_scenario(scenario)
        self.n_targets = n_targets
        self.n_sonars = n_sonars
        self.max_batch = max_batch
        k = np.arange(scenario.horizon_steps + 1)
        self.times_s = np.concatenate([[0.0], scenario.t0_s + scenario.step_s * k])
        # The drift sub-steps of each sampling interval (what advance() would compute).
        self._substeps = [drift.substeps(float(gap)) for gap in np.diff(self.times_s)]
        self._stochastic = scenario.diffusivity_m2s > 0 or scenario.perturbation_correlation_s > 0
        self._ensemble = scenario.belief_mode == "poisson" and scenario.poisson_form == "ensemble"
        self._no_noise = np.random.default_rng(0)  # required by the drift, never drawn from
        # With stochastic forcing the forecast particle runs apart, in the same model
        # without its noise (the forecast is the unperturbed path).
        self._forecast_drift = DriftModel(scenario.replace(
            diffusivity_m2s=0.0, perturbation_correlation_s=0.0)) if self._stochastic else None
        self._entropy = [0] * n_streams
        self._next = [0] * n_streams
        self._batch = [1] * n_streams
        # Per stream: [batch, next row, end row] ranges and how many episodes they hold.
        # (Episode objects are made when taken: a pool of thousands of small objects
        # would make Python's garbage collector slow.)
        self._pools: list[deque[list]] = [deque() for _ in range(n_streams)]
        self._left = [0] * n_streams
        self._prefix: dict[int, tuple[int, ...]] = {}  # stream -> (entropy, _run_entropy)

    def seed(self, stream: int, entropy: int) -> None:
        """Restart a stream: its next episode is episode 0 of ``entropy``."""
        self._entropy[stream] = int(entropy)
        self._next[stream] = 0
        self._pools[stream].clear()
        self._left[stream] = 0
        self._batch[stream] = 1  # a seeded reset usually wants just this one episode

    def next(self, stream: int) -> Episode:
        """The next episode of a stream."""
        if not self._left[stream]:
            self._refill(stream)
        pool = self._pools[stream]
        entry = pool[0]
        i = entry[1]
        entry[1] += 1
        if entry[1] == entry[2]:
            pool.popleft()
        self._left[stream] -= 1
        return Episode(entry[0], i)

    def _refill(self, stream: int) -> None:
        """Simulate ahead for ``stream`` and, in the same call, for every stream whose pool
        is running low (so a batch of environments shares the drift computation)."""
        if self._stochastic:
            plan = [(stream, 1)]
        else:
            plan = [
                (s, self._batch[s])
                for s in range(len(self._pools))
                if s == stream or self._left[s] < max(1, self._batch[s] // 4)
            ]
        runs = []
        for s, size in plan:
            runs.append((s, self._entropy[s], self._next[s], size))
            self._next[s] += size
            self._batch[s] = min(2 * self._batch[s], self.max_batch)
        batch = self._simulate(_Requests(runs))
        i = 0
        for s, size in plan:
            self._pools[s].append([batch, i, i + size])
            self._left[s] += size
            i += size

    def _place(self, xy: np.ndarray, vehicles: np.ndarray, position: np.ndarray,
               sonar_start: np.ndarray) -> np.ndarray:
        """``grid_placement="forecast"``: translate each episode (in place) so that the
        forecast's path over the search window (its bounding box) is centred on the grid;
        the sonar's start, shifted too, is clipped to the grid. ``position`` and
        ``sonar_start``: the episodes' rows of their ``EpisodeValues``. Returns the shifts
        (E, 2)."""
        path = xy[:, self.n_targets, 1:]  # (E, n + 1, 2): the forecast at t0 .. horizon
        centre = 0.5 * (path.min(axis=1) + path.max(axis=1))
        width, height = self.scenario.extent_m
        shift = np.array([0.5 * width, 0.5 * height]) - centre  # (E, 2)
        xy += shift[:, None, None, :]
        vehicles[:, 0:2] += shift
        position[:, 0:2] += shift
        start = sonar_start + shift
        np.clip(start[:, 0], 0.0, width, out=sonar_start[:, 0])
        np.clip(start[:, 1], 0.0, height, out=sonar_start[:, 1])
        return shift

    def _seed_words(self, requests: _Requests) -> np.ndarray:
        """The PCG64 seed words (E, 2, 4) of the requested episodes' EPISODE and BELIEF
        streams, ``SeedSequence(entropy, spawn_key=(j, k))``, computed for the whole batch
        at once (:func:`_spawned_words`)."""
        prefixes, js = [], []
        for s, entropy, first, count in requests.runs:
            cached = self._prefix.get(s)
            if cached is None or cached[0] != entropy:
                cached = self._prefix[s] = (entropy, *_run_entropy(entropy))
            prefixes.append(cached[1:])
            js.append(np.arange(first, first + count, dtype=np.uint64))
        sizes = [run[3] for run in requests.runs]
        table = np.repeat(np.array(prefixes, dtype=np.uint64), np.array(sizes) * 2, axis=0)
        j = np.repeat(np.concatenate(js), 2)  # rows (j, k)
        wide = j >= np.uint64(1 << 32)
        keys = np.empty((len(table), 2), dtype=np.uint64)
        keys[:, 0] = np.where(wide, np.uint64(0), j)
        keys[:, 1] = np.tile(np.array([EPISODE, BELIEF], dtype=np.uint64), len(requests))
        words = _spawned_words(table, keys).reshape(-1, 2, 4)
        for i in np.flatnonzero(wide[::2]).tolist():  # a two-word spawn key: numpy's path
            _, entropy, ji = requests[i]
            for k in (EPISODE, BELIEF):
                words[i, k] = SeedSequence(entropy, spawn_key=(ji, k)).generate_state(
                    4, np.uint64)
        return words

    def _trace(self, state: DriftState, n_main: int, forecast: DriftState | None,
               xy: np.ndarray, ens: np.ndarray | None, noise_rng: np.random.Generator) -> None:
        """Drift the particles of some episodes through the sample times, in place, writing
        ``xy`` (E, per, n_times, 2) and ``ens`` (n_times, 2, E M: the x row, the y row).

        ``state``: first the ``n_main`` targets (and, when ``forecast`` is None, the
        forecast particles) of the episodes, episode-major, then their ensembles, drifted
        as one state (so that a noisy drift draws its noise as one call would);
        ``forecast``: the forecast particles drifted apart without noise, or None."""
        E, per = xy.shape[0], xy.shape[1]

        def sample(k: int) -> None:
            pos = state.position
            if forecast is None:
                xy[:, :, k] = pos[:n_main, :2].reshape(E, per, 2)
            else:
                xy[:, : per - 1, k] = pos[:n_main, :2].reshape(E, per - 1, 2)
                xy[:, per - 1, k] = forecast.position[:, :2]
            if ens is not None:
                ens[k, 0] = pos[n_main:, 0]
                ens[k, 1] = pos[n_main:, 1]

        sample(0)
        run = self.drift._run  # what advance() does after its argument checks
        for k, dts in enumerate(self._substeps, start=1):
            run(state, dts, noise_rng)
            if forecast is not None:
                self._forecast_drift._run(forecast, dts, self._no_noise)
            sample(k)
            if forecast is None and state.resting.all():  # nothing moves or draws any more
                xy[:, :, k + 1 :] = xy[:, :, k, None]  # (drift module doc)
                if ens is not None:
                    ens[k + 1 :] = ens[k]
                break

    def _simulate(self, requests: _Requests) -> _Batch:
        """The episodes of ``requests``, simulated together."""
        E, T, K = len(requests), self.n_targets, self.n_sonars
        H, s = self.scenario.horizon_steps, self.scenario
        per = T + 1  # the targets and, last, the forecast particle (no perturbation)
        M = ENSEMBLE_SIZE if self._ensemble else 0  # the ensemble, after all of them
        words = self._seed_words(requests)
        # Each episode's stream, in order: its scenario's draws, its particles'
        # perturbations (per speeds, then per headings), its detection uniforms (then,
        # with stochastic forcing, the drift noise: one episode per call).
        n_sample = EPISODE_DRAWS if s.randomize else 0
        n_draws = n_sample + 2 * per + H * T * K
        u = pcg64_doubles(np.ascontiguousarray(words[:, EPISODE]), n_draws)
        values = s.episode_values(u[:, :n_sample])
        vehicles = vehicle_rows(s, values)
        pert_u = u[:, n_sample : n_sample + 2 * per]
        ens_u = ensemble_uniforms()  # one row: the same lattice for every episode

        def initial_state(lo: int, hi: int, out: DriftState | None = None) -> DriftState:
            """Episodes lo .. hi - 1 at loss of contact: their targets and forecast
            particles (no perturbation), episode-major, then their ensembles."""
            n = hi - lo
            if out is None:
                out = DriftState.empty(n * (per + M))
            self.drift.states_from_rows(vehicles[lo:hi], per, pert_u[lo:hi],
                                        out=out.rows(0, n * per))
            out.perturbation[per - 1 : n * per : per] = 0.0
            if M:
                self.drift.states_from_rows(vehicles[lo:hi], M, ens_u,
                                            out=out.rows(n * per, n * (per + M)))
            return out

        draws = u[:, n_sample + 2 * per :].reshape(E, H, T, K)
        n_times = len(self.times_s)
        xy = np.empty((E, per, n_times, 2))
        cells = np.empty((E, n_times, 2), dtype=np.int64)
        shift = np.zeros((E, 2))
        n_k = self.grid.nx + self.grid.ny - 1
        rings = np.empty((E, n_times - 1, n_k)) if M else None
        relax = np.empty((E, n_times - 1)) if M else None

        # (the serial kernel for one thread or a handful of episodes; the values are the same)
        threaded = self.drift.threads != 1 and min(E, TRACE_CHUNK) >= 8
        rings_kernel = ensemble_rings_threads if threaded else ensemble_rings

        def finish(lo: int, hi: int, ens: np.ndarray | None) -> None:
            """Episodes lo .. hi - 1: placement, forecast cells and, from their ensemble
            ``ens`` (n_times, 2, (hi - lo) M), the calibrated ring prior at the
            search-interval boundaries (t0 ...)."""
            if s.grid_placement == "forecast":
                shift[lo:hi] = self._place(xy[lo:hi], vehicles[lo:hi], values.position[lo:hi],
                                           values.sonar_start[lo:hi])
            cells[lo:hi] = np.stack(
                self.grid.nearest_cell(xy[lo:hi, T, :, 0], xy[lo:hi, T, :, 1]), axis=-1)
            if M:
                rings_kernel(ens[1:], shift[lo:hi], np.ascontiguousarray(cells[lo:hi, 1:]),
                             s.cell_size_m, rings[lo:hi], relax[lo:hi])

        # One time-major history buffer, reused by every chunk (fresh pages cost).
        most = E if self._stochastic else min(E, TRACE_CHUNK)  # episodes traced at once
        history = np.empty(n_times * 2 * most * M) if M else None

        def ensemble_buffer(n: int) -> np.ndarray | None:
            return history[: n_times * 2 * n * M].reshape(n_times, 2, n * M) if M else None

        if self._stochastic:  # (one episode) the targets drift with noise, the forecast not
            _, entropy, j = requests[0]
            noise_rng = _LazyStreams(entropy, j, words[0]).get(EPISODE)
            noise_rng.bit_generator.advance(n_draws)  # past the doubles drawn above
            state = initial_state(0, E)
            targets = np.arange(len(state)) % per != per - 1
            targets[E * per :] = True  # (the ensemble drifts with the targets)
            ens = ensemble_buffer(E)
            self._trace(state.take(targets), E * T, state.take(~targets), xy, ens, noise_rng)
            finish(0, E, ens)
        else:  # chunks of episodes small enough for their particles to stay in the cache
            chunk = DriftState.empty(min(E, TRACE_CHUNK) * (per + M))  # reused
            for lo in range(0, E, TRACE_CHUNK):
                hi = min(lo + TRACE_CHUNK, E)
                state = initial_state(lo, hi, chunk.rows(0, (hi - lo) * (per + M)))
                ens = ensemble_buffer(hi - lo)
                self._trace(state, (hi - lo) * per, None, xy[lo:hi], ens, self._no_noise)
                finish(lo, hi, ens)
        # Each episode's arrays are contiguous views of its row of the batch.
        return _Batch(s, values, self.times_s, xy, cells, draws, vehicles, T, requests, words,
                      rings, relax)
