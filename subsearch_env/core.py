"""The batched search simulation: one core behind the Gymnasium, vector and PettingZoo faces.

Arrays carry a leading environment axis B, a sonar axis K and a target axis T. The single
environment is a batch of one with one sonar, the vector environment a batch of N, the
PettingZoo environment a batch of one with K sonars.

One step of environment b, at time t (the observation's time):

1. Every sonar goes to its chosen cell: ``move`` mode, one of 9 moves (stay or a neighbour;
   a move off the grid leaves the sonar where it is and is flagged); ``cell`` mode, any cell,
   with the transit at the platform's speed charged as time when ``travel_cost`` is on.
2. The step lasts ``step_s`` (the sweep of one cell, eq 6) plus the longest transit of the
   team: the new time is t' = t + step_s + transit. The targets drift; each sonar sweeps its
   cell, and a target inside a swept cell at t' is found with that look's q (two sonars on
   one cell are two looks).
3. The belief is predicted to t' (Poisson mode: the prior of eq 4-5 at t' times the
   survival map of past looks; particle mode: the particles drift) and updated with every
   look of the step (Bayes, q per look).
4. Rewards: each target found pays ``detection_reward * (1 - d (t' - t0) / (horizon - t0))``
   (d: ``detection_decay``, 1 by default) to every sonar (``reward_mode="expected"`` pays
   the belief's detection probability of the step instead); each sonar is charged
   ``cost_weight * C_i * duration / step_s`` with C_i its platform's normalised cost (eq
   11). Terminated when every target is found; truncated when t' reaches the horizon
   t0 + n t_i (a sweep that would end after it finds nothing).

When every step lasts exactly t_i (``move`` mode, or ``cell`` mode without travel cost) the
step times are known at reset, so the targets' cells and the Poisson centres of the whole
episode are computed then and a step only looks them up.
"""

from __future__ import annotations

import numpy as np

from . import kernels
from . import threads as _threads
from .belief import (
    ParticleBelief,
    _inverse_counts,
    _pmf_row,
    _pmf_rows,
    lattice_uniforms,
    poisson_lambda,
    weighted_histogram,
)
from .drift import DriftModel, DriftState
from .economics import normalised_costs
from .ensemble import euclidean_rings
from .episodes import Episode, EpisodeBank
from .fastcall import FastCall
from .grid import MOVES, Grid
from .scenario import Scenario
from .sensors import detection_probability, load_catalog
from .types import BeliefOut, EpisodeConstants, RingPrior, SearchState

ACTION_MODES = ("move", "cell")
#: From this many beliefs (environments x targets) a step's belief update uses all cores.
THREADED_BELIEFS = 8
REWARD_MODES = ("sparse", "expected")


def _choice(name: str, value: object, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ValueError(f"{name}={value!r} is not one of {list(allowed)}")


def check_count(name: str, value: object, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not lo <= value <= hi:
        raise ValueError(f"{name}={value!r} is outside the allowed range [{lo}, {hi}]")
    return int(value)


def check_forecast_steps(value: object, horizon: int) -> int | tuple[int, ...]:
    """``forecast_steps``: one k in [0, horizon] (0: no forecast), or a non-empty, strictly
    increasing sequence of k in [1, horizon] (a tuple of ints, one map each)."""
    if isinstance(value, (list, tuple)):
        ks = tuple(check_count(f"forecast_steps[{i}]", k, 1, horizon)
                   for i, k in enumerate(value))
        if not ks or any(np.diff(ks) <= 0):
            raise ValueError(f"forecast_steps={value!r}: a sequence must be non-empty and "
                             f"strictly increasing, each k in [1, {horizon}]")
        return ks
    return check_count("forecast_steps", value, 0, horizon)


class SearchCore:
    """B environments, each with K sonars searching for T hidden targets.

    Args:
        scenario: the scenario (all environments share it; randomised ones draw per episode).
        n_envs: B.
        n_sonars: K.
        n_targets: T.
        equipment: catalog key of each sonar's platform (length K); default: the scenario's
            first equipment entry for every sonar.
        action_mode: ``"move"`` (9 moves) or ``"cell"`` (any cell).
        reward_mode: ``"sparse"`` (the detection event) or ``"expected"`` (its probability).
        travel_cost: in ``cell`` mode, charge the transit time at platform speed.
        forecast_steps: k > 0 adds the belief k search intervals ahead under no detection
            (:meth:`forecast_belief`, the searchers' own model) to the observation; a
            strictly increasing sequence of such k (e.g. ``(4, 8, 16)``) adds one map for each.
        threads: most threads the kernels use (None: :mod:`subsearch_env.threads`'s default).
    """

    def __init__(
        self,
        scenario: Scenario,
        *,
        n_envs: int = 1,
        n_sonars: int = 1,
        n_targets: int = 1,
        equipment: list[str] | tuple[str, ...] | None = None,
        action_mode: str = "move",
        reward_mode: str = "sparse",
        travel_cost: bool = True,
        forecast_steps: int | tuple[int, ...] = 0,
        threads: int | None = None,
    ) -> None:
        _choice("action_mode", action_mode, ACTION_MODES)
        _choice("reward_mode", reward_mode, REWARD_MODES)
        if not isinstance(travel_cost, (bool, np.bool_)):
            raise ValueError(f"travel_cost={travel_cost!r}: expected true or false")
        self.scenario = s = scenario
        self.n_envs = B = check_count("n_envs", n_envs, 1, 1_000_000)
        self.n_sonars = K = check_count("n_sonars", n_sonars, 1, 1024)
        self.n_targets = T = check_count("n_targets", n_targets, 1, 1024)
        self.action_mode = action_mode
        self.reward_mode = reward_mode
        self.travel_cost = bool(travel_cost)
        self.fixed_time = action_mode == "move" or not travel_cost
        self.grid = Grid.from_scenario(s)
        self.nx, self.ny = s.grid_shape
        self.n_cells = C = self.nx * self.ny
        self.n_actions = len(MOVES) if action_mode == "move" else C
        self.horizon = H = s.horizon_steps
        self.forecast_steps = check_forecast_steps(forecast_steps, H)
        self.forecast_horizons: tuple[int, ...] = (
            self.forecast_steps if isinstance(self.forecast_steps, tuple)
            else (self.forecast_steps,) * bool(self.forecast_steps))
        """The k of each forecast map (empty: no ``forecast`` observation)."""
        self.forecast_shape: tuple[int, ...] = (
            (len(self.forecast_horizons), C) if isinstance(self.forecast_steps, tuple) else (C,))
        """One environment's ``forecast`` observation: (C,) for one k, (n, C) for n of them."""
        self._setup_platforms(equipment)
        self._setup_moves()

        self.threads = _threads.check_threads(threads)
        self.drift = DriftModel(s, threads=self.threads)
        self.bank = EpisodeBank(s, self.drift, T, n_sonars=K, n_streams=B)
        self.episodes: list[Episode | None] = [None] * B
        self.particle = s.belief_mode == "particle"
        self._times = self.bank.times_s

        # Per-environment state.
        self.time_s = np.zeros(B)
        self.steps = np.zeros(B, dtype=np.int64)
        self.sonar_cell = np.zeros((B, K), dtype=np.int64)
        self.found = np.zeros((B, T), dtype=bool)
        self.cost = np.zeros((B, K))
        self.prob_success = np.zeros(B)
        # The belief's probability that the target is off the grid, per env (Poisson) or
        # per target's filter (particles).
        self.outside = np.zeros(B if s.belief_mode == "poisson" else B * T)
        self.off_grid = np.zeros((B, K), dtype=bool)
        self.track = np.zeros((B, H + 1, K), dtype=np.int64)
        self.target_cell = np.full((B, T), -1, dtype=np.int64)
        # Posterior beliefs: one per env (Poisson: every target shares it) or per target.
        self._post = np.zeros((B, C) if s.belief_mode == "poisson" else (B * T, C))
        self._combined = np.zeros((B, C)) if (T > 1 and s.belief_mode == "particle") else None
        self._obs32 = np.zeros(self._post.shape, dtype=np.float32)  # the kernels' float32 copy
        self._obs32_given = False  # handed out by observed_belief(): write to a new buffer
        self._targets_xy = np.zeros((B, T, len(self._times), 2))
        self._draws = np.zeros((B, H + 1, T, K))  # the episodes' detection uniforms
        self._step_durations = np.full(B, s.step_s)
        self._step_durations.flags.writeable = False
        self._rows = np.arange(B)
        self._expected = reward_mode == "expected"
        # Batches share the belief work among the cores; a single env is faster on one.
        self._threaded = B * T >= THREADED_BELIEFS and _threads.resolve(self.threads) > 1
        self.elapsed = np.zeros((B, 1), dtype=np.float32)  # observed fraction of the window
        self.n_found = np.zeros(B, dtype=np.int64)
        # The kernels' views of the arrays above (updated in place, never rebound).
        self.state = SearchState(
            clock=self.time_s, steps=self.steps, sonar_cell=self.sonar_cell, track=self.track,
            target_cell=self.target_cell, found=self.found, n_found=self.n_found,
            elapsed=self.elapsed, cost=self.cost, prob_success=self.prob_success,
            off_grid=self.off_grid,
        )
        self.constants = EpisodeConstants(
            targets_xy=self._targets_xy, times=self._times, draws=self._draws, q=self.q,
            cost_per_step=self.cost_per_step, cell_size=float(s.cell_size_m), nx=int(self.nx),
            ny=int(self.ny), t0=float(s.t0_s), horizon_s=float(s.horizon_s),
            step_s=float(s.step_s), detection_reward=float(s.detection_reward),
            detection_decay=float(s.detection_decay), expected=bool(self._expected),
        )
        # The per-step kernels, called past numba's dispatch (their argument types are fixed
        # by this core's construction: :mod:`subsearch_env.fastcall`).
        self._reset_state = FastCall(kernels.reset_state)
        self._search_step = FastCall(
            kernels.particle_search_step if s.belief_mode == "particle"
            else kernels.poisson_search_step)
        self._no_look = np.zeros((B, K), dtype=np.int64)  # a reset's belief: no look yet
        self._no_look_factor = np.ones((B, K))
        if self.particle:
            self.n_particles = P = s.n_particles
            self._noisy = s.diffusivity_m2s > 0 or s.perturbation_correlation_s > 0
            self.pf: ParticleBelief | None = None  # built at the first reset (needs a state)
            # where the new clouds of non-adjacent environments are built (fresh pages cost)
            self._clouds: DriftState | None = None
            self._unused_rng = np.random.default_rng(0)
            self._ppe = P * T  # particles per environment
            # The filter integrates at the target's own step (drift_dt_s): the same model.
            self._filter_dts = self.drift.substeps(s.step_s)
            self._transient_dts = self.drift.substeps(s.t0_s)  # 0 -> t0 at drift_dt_s
        else:
            self.survival = np.ones((B, C))  # product of (1 - q) over each cell's looks
            self._forecast = np.zeros((B, len(self._times), 2))
            self._n_k = self.nx + self.ny - 1
            if self.nx * self.ny * self._n_k > 50_000_000:
                raise ValueError(
                    f"grid_shape={s.grid_shape}: too large for the Poisson belief "
                    "(nx * ny * (nx + ny - 1) must be at most 5e7)"
                )
            self._ensemble = s.poisson_form == "ensemble"
            if self._ensemble:  # rings and look records from the episodes' drift ensembles
                self._ring_of, self._inv_counts = euclidean_rings(self.nx, self.ny)
                self._pmf_seq = np.zeros((B, H + 1, self._n_k))
                self._relax = np.ones((B, H + 1))
            else:  # eq 4-5: Manhattan rings, lambda(t), the cells inside the grid
                self._inv_counts = _inverse_counts(self.nx, self.ny, limit=50_000_000)
                self._ring_of = np.add.outer(np.arange(self.ny), np.arange(self.nx))
                lam = poisson_lambda(self._times[1:], s.t0_s, s.poisson_mp)
                self._pmf_seq = np.stack([_pmf_row(float(v), self._n_k - 1) for v in lam])[None]
                self._relax = np.ones((1, 1))
            if self.fixed_time:
                self._centre_seq = np.zeros((B, H + 1, 2), dtype=np.int64)  # (ix, iy)
            self._fixed_prior: RingPrior | None = None  # (fixed_time: built at first use)

    # ------------------------------------------------------------------ setup
    def _setup_platforms(self, equipment) -> None:
        s, K = self.scenario, self.n_sonars
        keys = list(equipment) if equipment is not None else [s.equipment[0]] * K
        if len(keys) != K:
            raise ValueError(f"equipment={keys!r}: expected {K} entries, one per sonar")
        catalog = load_catalog()
        for k in keys:
            if k not in catalog or not catalog[k].sensor:
                sensors = sorted(key for key, e in catalog.items() if e.sensor)
                raise ValueError(f"equipment={keys!r}: {k!r} is not one of the sensors {sensors}")
        self.equipment = tuple(keys)
        platforms = [catalog[k] for k in keys]
        costs = normalised_costs(catalog)
        area = s.cell_size_m**2
        self.speed_ms = np.array([p.speed_ms for p in platforms])
        # One sweep of a cell: a track of speed * step_s inside it (Koopman, or q = 1).
        self.q = np.array(
            [
                detection_probability(
                    s.detection_model, p.sweep_width_m, p.speed_ms * s.step_s, area
                )
                for p in platforms
            ]
        )
        self.cost_per_step = s.cost_weight * np.array([costs[k] for k in keys])

    def _setup_moves(self) -> None:
        """Destination of every (cell, move) and whether the move leaves the grid."""
        iy, ix = np.divmod(np.arange(self.n_cells), self.nx)
        x, y = ix[:, None] + MOVES[:, 0], iy[:, None] + MOVES[:, 1]
        off = (x < 0) | (y < 0) | (x >= self.nx) | (y >= self.ny)
        self._move_dest = np.where(off, np.arange(self.n_cells)[:, None], x + self.nx * y)
        self._move_off = off
        self.move_masks = (~off).astype(np.int8)  # (C, 9): the moves that stay on the grid
        # (C, 2) float32 cell centres normalised to [0, 1]: the observed sonar positions
        self.cell_xy = np.stack([(ix + 0.5) / self.nx, (iy + 0.5) / self.ny], axis=1).astype(
            np.float32
        )

    # ------------------------------------------------------------------ reset
    def seed(self, env: int, entropy: int) -> None:
        """Restart the episode stream of environment ``env``."""
        self.bank.seed(env, entropy)

    @_threads.honour
    def reset(self, envs) -> None:
        """Start the next episode of each environment in ``envs``."""
        envs = np.atleast_1d(np.asarray(envs, dtype=np.int64))
        starts = np.empty((len(envs), 2))
        bank_next = self.bank.next
        for i, b in enumerate(envs.tolist()):
            self.episodes[b] = ep = bank_next(b)
            self._targets_xy[b] = ep.targets_xy
            self._draws[b, 1:] = ep.detect_draws
            starts[i] = ep.sonar_start_m
            if self.particle:
                continue
            if self.fixed_time:  # the step-aligned centres of the Poisson priors
                self._centre_seq[b] = ep.forecast_cells[1:]
            else:
                self._forecast[b] = ep.forecast_xy
            if self._ensemble:
                self._pmf_seq[b] = ep.ring_pmf
                self._relax[b] = ep.relax
        self._reset_state(envs, starts, self.state, self.constants)
        if self.particle:
            self._reset_particles(envs)
        self._reset_belief(envs)

    def _reset_particles(self, envs: np.ndarray) -> None:
        """Fresh clouds of P particles per target for the new episodes of ``envs``, drifted
        from t = 0 to t0 (at the scenario's drift_dt_s: the sinking transient happens here).

        Each target's cloud of P particles is built from a randomised lattice of
        perturbation speeds and headings (:func:`~subsearch_env.belief.lattice_uniforms`,
        two uniforms of the episode's belief stream per target): an unbiased sample of the
        drift model's perturbations that covers them evenly, so that the cloud has no
        chance holes. The clouds of all of ``envs`` are built and drifted together (in
        place when their blocks of the filter state are adjacent, else copied into them):
        each particle's result is that of its own cloud alone."""
        n = self._ppe
        if self.pf is None:  # every block is written at its environment's first reset
            vehicle = self.episodes[int(envs[0])].vehicle
            self.pf = ParticleBelief(
                self.grid,
                self.drift.states_from_rows(np.tile(vehicle, (self.n_envs, 1)), n,
                                            np.zeros((self.n_envs, 2 * n))),
                batch_size=self.n_envs * self.n_targets,
                resample_threshold=self.scenario.resample_threshold,
                jitter=self.scenario.resample_jitter,
            )
        eps = [self.episodes[b] for b in envs.tolist()]
        E, T = len(eps), self.n_targets
        # each environment's shifts, from its own stream (then, if noisy, its drift noise)
        shifts = np.array([ep.belief_rng.random((T, 2)) for ep in eps])  # (E, T, 2)
        speeds, headings = lattice_uniforms(self.n_particles, shifts)  # (E, T, P) each
        uniforms = np.concatenate([speeds.reshape(E, n), headings.reshape(E, n)], axis=1)
        rows = np.array([ep.vehicle for ep in eps])
        adjacent = E == 1 or bool((np.diff(envs) == 1).all())
        first = int(envs[0]) * n
        state = self.pf.state
        if adjacent:
            out = state.rows(first, first + E * n)
        else:
            if self._clouds is None:
                self._clouds = DriftState.empty(len(state))
            out = self._clouds.rows(0, E * n)
        cloud = self.drift.states_from_rows(rows, n, uniforms, out=out)
        if self._noisy:  # each environment's transient draws from its own stream
            for i, ep in enumerate(eps):
                self.drift._run(cloud.rows(i * n, (i + 1) * n), self._transient_dts,
                                ep.belief_rng)
        else:  # without stochastic forcing the generator is never drawn from
            self.drift._run(cloud, self._transient_dts, self._unused_rng)
        if not adjacent:
            state.put_blocks(envs, cloud, n)
        self.pf.positions_changed()

    # ------------------------------------------------------------------ helpers
    def _interp_envs(self, xy: np.ndarray, envs: np.ndarray, times: np.ndarray) -> np.ndarray:
        """Trajectories (E, ..., n_times, 2) of ``envs`` at their ``times`` (B,), linear
        between the samples (the eq-6 boundaries; only ``cell`` mode with travel needs
        times in between)."""
        t = np.clip(times[envs], 0.0, self._times[-1])
        i0 = np.clip(np.searchsorted(self._times, t, side="right") - 1, 0, len(self._times) - 2)
        t0, t1 = self._times[i0], self._times[i0 + 1]
        w = ((t - t0) / (t1 - t0)).reshape((-1,) + (1,) * (xy.ndim - 2))
        rows = np.arange(len(envs))
        return xy[rows, ..., i0, :] * (1.0 - w) + xy[rows, ..., i0 + 1, :] * w

    def _poisson_inputs(self, times: np.ndarray | None) -> RingPrior:
        """The Poisson kernel's ring prior at ``times`` (B,): pmf table and the index of each
        env's row (also of its relax factor), the centres and each env's index, the ring
        tables, whether rows are renormalised over the grid (the paper's form), and the
        survival map. By step number in ``steps`` when every step lasts t_i (looked up
        inside the kernel, after the step count advanced): then ``times`` is not read (None
        allowed)."""

        def prior(pmf, index, centres, centre_index) -> RingPrior:
            return RingPrior(pmf, index, centres, centre_index, self._inv_counts,
                             self._ring_of, not self._ensemble, self._relax, self.survival)

        if self.fixed_time:  # the same arrays every step (read at the kernel's step count)
            if self._fixed_prior is None:
                self._fixed_prior = prior(self._pmf_seq, self.steps, self._centre_seq, self.steps)
            return self._fixed_prior
        s = self.scenario
        c = self._interp_envs(self._forecast, self._rows, times)
        cx, cy = self.grid.nearest_cell(c[:, 0], c[:, 1])
        centres = np.stack([cx, cy], axis=1)[:, None, :]
        no_index = np.zeros_like(self._rows)
        if self._ensemble:  # the nearest search-interval boundary's rings
            k = np.rint((np.maximum(times, s.t0_s) - s.t0_s) / s.step_s).astype(np.int64)
            index = np.minimum(k, self.horizon)
            return prior(self._pmf_seq, index, centres, no_index)
        lam = poisson_lambda(np.maximum(times, s.t0_s), s.t0_s, s.poisson_mp)
        pmf = np.broadcast_to(_pmf_rows(lam, self._n_k - 1), (self.n_envs, self._n_k))
        return prior(np.ascontiguousarray(pmf)[:, None, :], no_index, centres, no_index)

    @property
    def belief(self) -> np.ndarray:
        """(B, C) what the searchers see: the mean belief of the undetected targets."""
        if self._combined is not None:
            return self._combined
        return self._post.reshape(self.n_envs, self.n_cells)

    @property
    def target_belief(self) -> np.ndarray:
        """(B, T, C) each target's belief (read-only in Poisson mode: they are all one)."""
        if not self.particle:
            return np.broadcast_to(self._post[:, None, :], (self.n_envs, self.n_targets,
                                                             self.n_cells))
        return self._post.reshape(self.n_envs, self.n_targets, self.n_cells)

    def observed_belief(self) -> np.ndarray:
        """(B, C) float32 :attr:`belief`, the observation's channel: a fresh array, which
        the core never writes again (its next beliefs go to a new buffer)."""
        if self._combined is not None:
            return self._combined.astype(np.float32)
        self._obs32_given = True
        return self._obs32.reshape(self.n_envs, self.n_cells)

    def forecast_belief(self, envs: np.ndarray | None = None) -> np.ndarray:
        """(B, C) float64, or (B, n, C) for n horizons (``forecast_steps`` a sequence): where
        the belief will be k intervals ahead, for each k of :attr:`forecast_horizons`
        (:meth:`forecast_at`). Each map of a sequence is the one ``forecast_steps=k`` gives.
        ``envs``: the rows of those environments only (the same values)."""
        maps = [self.forecast_at(k, envs) for k in self.forecast_horizons]
        return np.stack(maps, axis=1) if isinstance(self.forecast_steps, tuple) else maps[0]

    def forecast_at(self, k: int, envs: np.ndarray | None = None) -> np.ndarray:
        """(B, C) float64: where the belief will be ``k`` intervals ahead if no look finds
        the target in between, by the searchers' own model (never the true target): a copy
        of each particle cloud drifted on by the drift model (each filter's weights kept), or
        the ring prior of that time times the survival map relaxed as it will be (Poisson).
        Each row sums to one minus its chance of being off the grid.

        ``envs`` (indices): the rows of those environments only, equal to the bit to those
        rows of the whole batch's maps (each environment's map depends on its own state
        only); a particle belief then drifts only their clouds."""
        s = self.scenario
        if self.particle:  # a copy of the clouds, drifted on (a noisy drift: fixed draws)
            filters = None if envs is None else (
                np.asarray(envs, dtype=np.int64)[:, None] * self.n_targets
                + np.arange(self.n_targets)).ravel()
            cloud, rows = self._forecast_cloud(filters)
            self.drift._run(cloud, self.drift.substeps(k * s.step_s), np.random.default_rng(0))
            pos = cloud.position.reshape(-1, self.n_particles, 3)
            w = self.pf._w
            if filters is not None:
                pos, w = pos[rows], w[filters]
            hist, _ = weighted_histogram(self.grid, pos, w)
            out = hist.reshape(-1, self.n_cells)
            if self.n_targets == 1:
                return out
            return self._mean_over_alive(out.reshape(-1, self.n_targets, self.n_cells), envs)
        if envs is not None:  # (a cheap map: the whole batch's rows)
            return self.forecast_at(k)[np.asarray(envs, dtype=np.int64)]
        prior = self._poisson_inputs(self.time_s + k * s.step_s)
        if self.fixed_time:  # the rows k steps on (the kernel clips at the horizon)
            prior = prior._replace(pmf_index=self.steps + k, centre_index=self.steps + k)
        # every look record is kept by the k relax factors still to come
        relax = prior.relax
        cols = np.minimum(self.steps[:, None] + np.arange(1, k + 1), relax.shape[1] - 1)
        rows = np.minimum(self._rows, relax.shape[0] - 1)[:, None]
        keep = relax[rows, cols].prod(axis=1, keepdims=True)
        prior = prior._replace(relax=keep, survival=self.survival.copy())
        out = BeliefOut(np.empty((self.n_envs, self.n_cells)),
                        np.empty((self.n_envs, self.n_cells), dtype=np.float32),
                        np.empty(self.n_envs))
        kernels.poisson_step(*prior, self._no_look, self._no_look_factor, *out)
        return out.belief

    def _forecast_cloud(self, filters: np.ndarray | None):
        """The cloud a forecast advances (the constants shared: it is only advanced, then
        dropped) and, for ``filters``, the filters' rows in it. With a drift that draws no
        noise, the filters' particles alone. With a noisy one, every particle, the others
        set resting (the kernel skips them): the noise is drawn for the whole batch as
        always, so each particle gets the draws it gets in a forecast of every cloud."""
        state = self.pf.state
        if filters is None:
            return state.copy(share_constants=True), None
        N = self.n_particles
        if self.drift.draws_noise:
            cloud = state.copy(share_constants=True)
            cloud.resting = np.ones_like(state.resting)
            rest = cloud.resting.reshape(-1, N)
            rest[filters] = state.resting.reshape(-1, N)[filters]
            return cloud, filters
        return state.take((filters[:, None] * N + np.arange(N)).ravel()), np.arange(len(filters))

    def observed_forecast(self, envs: np.ndarray | None = None) -> np.ndarray:
        """(B, C) or (B, n, C) float32 :meth:`forecast_belief`, a fresh array (the
        observation's ``forecast`` channel); ``envs``: the rows of those environments."""
        return self.forecast_belief(envs).astype(np.float32)

    def observed_forecast_after_reset(self, final: np.ndarray | None,
                                      restarted: np.ndarray) -> np.ndarray:
        """:meth:`observed_forecast` after the envs ``restarted`` were reset, given
        ``final``, the one observed just before (None: none): the other envs' rows are
        taken from it (nothing of theirs changed), so only the restarted envs' maps are
        made. A fresh array."""
        if final is None or len(restarted) == self.n_envs:
            return self.observed_forecast()
        out = final.copy()
        out[restarted] = self.observed_forecast(restarted)
        return out

    def observed_outside(self) -> np.ndarray:
        """(B, 1) float32, a fresh array: the belief's probability that the target (any
        undetected one, on average) is off the grid, the complement of the observed
        belief's sum."""
        out = self.outside
        if self.particle and self.n_targets > 1:
            out = self._mean_over_alive(out.reshape(self.n_envs, self.n_targets))
        return out.astype(np.float32).reshape(self.n_envs, 1)

    def _belief_out(self, every_row: bool) -> BeliefOut:
        """Where the kernels write the next belief: the posterior, a float32 observation
        buffer (:meth:`_obs_buffer`) and the outside-the-grid probability."""
        return BeliefOut(self._post, self._obs_buffer(every_row), self.outside)

    def _obs_buffer(self, every_row: bool) -> np.ndarray:
        """The float32 buffer the kernels write next: a new one once the current one was
        handed out (a copy when only some rows will be written)."""
        if self._obs32_given:
            self._obs32 = np.empty_like(self._obs32) if every_row else self._obs32.copy()
            self._obs32_given = False
        return self._obs32

    def _reset_belief(self, envs: np.ndarray) -> None:
        """The first belief of the new episodes of ``envs``: the prior at t0 (Poisson) or
        the fresh clouds' histograms (particles), before any look."""
        if self.particle:
            pos = self.pf.state.position
            kernels.particle_reset(envs, pos, self.pf._w, self.n_targets,
                                   self._no_look, self._no_look_factor,
                                   self.scenario.cell_size_m, self.nx, self.ny,
                                   *self._belief_out(every_row=False))
        else:
            kernels.poisson_reset(envs, *self._poisson_inputs(self.time_s), self._no_look,
                                  self._no_look_factor, *self._belief_out(every_row=False))
        if self._combined is not None:
            self._combine()

    def _mean_over_alive(self, per_target: np.ndarray,
                         envs: np.ndarray | None = None) -> np.ndarray:
        """(B, ...) the mean of (B, T, ...) per-target values over each env's undetected
        targets (0 where every target was found); ``envs``: values of those envs only."""
        alive = ~self.found if envs is None else ~self.found[np.asarray(envs, dtype=np.int64)]
        weights = alive.reshape(alive.shape + (1,) * (per_target.ndim - 2))
        n = np.maximum(alive.sum(axis=1), 1).reshape((-1,) + (1,) * (per_target.ndim - 2))
        return (per_target * weights).sum(axis=1) / n

    def _combine(self) -> None:
        """The observed belief with several particle-filtered targets: their mean over the
        undetected ones."""
        self._combined[:] = self._mean_over_alive(self.target_belief)

    def _after_particle_update(self, ess: np.ndarray) -> None:
        """Resample the filters whose ESS fell low (each env from its own stream); refresh
        the combined belief."""
        T = self.n_targets
        if (ess < self.scenario.resample_threshold * self.n_particles).any():
            self.pf.maybe_resample([ep.belief_rng for ep in self.episodes for _ in range(T)])
        if self._combined is not None:
            self._combine()

    # ------------------------------------------------------------------ step
    def action_masks(self, k: int = 0) -> np.ndarray:
        """(B, 9) int8: 1 for the moves of sonar ``k`` that stay on the grid."""
        return self.move_masks[self.sonar_cell[:, k]]

    @_threads.honour
    def step(self, actions: np.ndarray):
        """Advance every environment by one search interval.

        Args:
            actions: (B, K) int64 action indices, already validated by the face.

        Returns:
            rewards (B, K), terminated (B,), truncated (B,), detected_now (B, T).
        """
        s = self.scenario
        if self.action_mode == "move":
            dest = kernels.move_destinations(self.sonar_cell, actions, self._move_dest,
                                             self._move_off, self.off_grid)
        else:
            dest = np.array(actions, dtype=np.int64)  # a copy: the sonar state must not alias
        if self.fixed_time:
            duration = self._step_durations
        else:
            iy0, ix0 = np.divmod(self.sonar_cell, self.nx)
            iy1, ix1 = np.divmod(dest, self.nx)
            transit = np.hypot(ix1 - ix0, iy1 - iy0) * s.cell_size_m / self.speed_ms
            duration = s.step_s + transit.max(axis=1)
        if not self.particle:  # one compiled call: detection, Bayes, rewards
            return self._search_step(
                dest, duration, self.state, self.constants,
                self._poisson_inputs(None if self.fixed_time else self.time_s + duration),
                self._belief_out(every_row=True), self._threaded,
            )
        self._drift_particles(duration)
        rewards, terminated, truncated, detected, ess = self._search_step(
            dest, duration, self.state, self.constants, self.pf.state.position, self.pf._w,
            self._belief_out(every_row=True), self._threaded,
        )
        self._after_particle_update(ess)
        return rewards, terminated, truncated, detected

    # ------------------------------------------------------------------ particle filter
    def _drift_particles(self, duration: np.ndarray) -> None:
        """Drift every cloud over the step, at the scenario's ``drift_dt_s`` (the sub-steps
        the targets were integrated with, so that the filter's motion model is theirs).

        Environments whose steps lasted differently, or whose filter noise must come from
        their own streams, are drifted separately.
        """
        state = self.pf.state
        if not self._noisy and self.fixed_time:  # the step's sub-steps (advance()'s checks
            self.drift._run(state, self._filter_dts, self._unused_rng)  # hold at setup)
        elif not self._noisy and (duration == duration[0]).all():
            # No stochastic forcing: the generator is required but never drawn from.
            self.drift.advance(state, float(duration[0]), self._unused_rng)
        else:
            for b in range(self.n_envs):
                idx = np.arange(b * self._ppe, (b + 1) * self._ppe)
                part = state.take(idx)
                self.drift.advance(part, float(duration[b]), self.episodes[b].belief_rng)
                state.put(idx, part)
        self.pf.positions_changed()
