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
4. Rewards: each target found pays ``detection_reward * (1 - (t' - t0) / (horizon - t0))``
   to every sonar (``reward_mode="expected"`` pays the belief's detection probability of the
   step instead); each sonar is charged ``cost_weight * C_i * duration / step_s`` with C_i its
   platform's normalised cost (eq 11). Terminated when every target is found; truncated when
   t' reaches the horizon t0 + n t_i (a sweep that would end after it finds nothing).

When every step lasts exactly t_i (``move`` mode, or ``cell`` mode without travel cost) the
step times are known at reset, so the targets' cells and the Poisson centres of the whole
episode are computed then and a step only looks them up.
"""

from __future__ import annotations

import numpy as np

from . import kernels
from .belief import ParticleBelief, _inverse_counts, _pmf_row, _pmf_rows, poisson_lambda
from .drift import DriftModel, DriftState
from .economics import normalised_costs
from .episodes import Episode, EpisodeBank
from .grid import MOVES, Grid
from .scenario import Scenario
from .sensors import detection_probability, load_catalog

ACTION_MODES = ("move", "cell")
REWARD_MODES = ("sparse", "expected")


def _choice(name: str, value: object, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ValueError(f"{name}={value!r} is not one of {list(allowed)}")


def check_count(name: str, value: object, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not lo <= value <= hi:
        raise ValueError(f"{name}={value!r} is outside the allowed range [{lo}, {hi}]")
    return int(value)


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
        self._setup_platforms(equipment)
        self._setup_moves()

        self.drift = DriftModel(s)
        self.bank = EpisodeBank(s, self.drift, T, n_streams=B)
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
        self.off_grid = np.zeros((B, K), dtype=bool)
        self.track = np.zeros((B, H + 1, K), dtype=np.int64)
        self.target_cell = np.full((B, T), -1, dtype=np.int64)
        self.belief = np.zeros((B, C))  # what the searchers see: mean of undetected targets'
        self.target_belief = np.zeros((B, T, C))
        self._targets_xy = np.zeros((B, T, len(self._times), 2))
        if self.fixed_time:
            self._target_seq = np.full((B, H + 1, T), -1, dtype=np.int64)
        if self.particle:
            self.n_particles = P = s.n_particles
            self._noisy = s.diffusivity_m2s > 0 or s.perturbation_correlation_s > 0
            self.pf: ParticleBelief | None = None  # built at the first reset (needs a state)
            self._unused_rng = np.random.default_rng(0)
            self._pf_rows = np.arange(B * T).reshape(B, T)
            self._ppe = P * T  # particles per environment
        else:
            self.survival = np.ones((B, C))  # product of (1 - q) over each cell's looks
            self._forecast = np.zeros((B, len(self._times), 2))
            self._inv_counts = _inverse_counts(self.nx, self.ny, limit=50_000_000)
            if self._inv_counts is None:
                raise ValueError(
                    f"grid_shape={s.grid_shape}: too large for the Poisson belief "
                    "(nx * ny * (nx + ny - 1) must be at most 5e7)"
                )
            self._n_k = self.nx + self.ny - 1
            if self.fixed_time:
                self._centre_seq = np.zeros((B, H + 1, 2), dtype=np.int64)  # (ix, iy)
                lam = poisson_lambda(self._times[1:], s.t0_s, s.poisson_mp)
                self._pmf_seq = np.stack([_pmf_row(float(v), self._n_k - 1) for v in lam])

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

    # ------------------------------------------------------------------ reset
    def seed(self, env: int, entropy: int) -> None:
        """Restart the episode stream of environment ``env``."""
        self.bank.seed(env, entropy)

    def reset(self, envs) -> None:
        """Start the next episode of each environment in ``envs``."""
        s = self.scenario
        envs = np.atleast_1d(np.asarray(envs, dtype=np.int64))
        for b in envs:
            ep = self.bank.next(int(b))
            self.episodes[b] = ep
            self._targets_xy[b] = ep.targets_xy
            start = ep.scenario.sonar_start_m or ep.scenario.initial_position_m[:2]
            self.sonar_cell[b] = self.grid.label_of(*self.grid.nearest_cell(*start))
            if self.particle:
                self._reset_particles(int(b), ep)
            else:
                self._forecast[b] = ep.forecast_xy
        self.time_s[envs] = s.t0_s
        self.steps[envs] = 0
        self.found[envs] = False
        self.cost[envs] = 0.0
        self.prob_success[envs] = 0.0
        self.off_grid[envs] = False
        self.track[envs] = self.sonar_cell[envs, None, :]
        if not self.particle:
            self.survival[envs] = 1.0
        if self.fixed_time:
            self._precompute(envs)
        self.target_cell[envs] = self._targets_at(envs)
        no_look = np.zeros((self.n_envs, self.n_sonars), dtype=np.int64)
        self._update_belief(no_look, np.ones((self.n_envs, self.n_sonars)), envs)

    def _reset_particles(self, b: int, ep: Episode) -> None:
        """A fresh cloud of P particles per target, drifted from t = 0 to t0."""
        cloud = self.drift.initial_state(self._ppe, ep.belief_rng, scenario=ep.scenario)
        self.drift.advance(cloud, self.scenario.t0_s, ep.belief_rng)
        if self.pf is None:
            state = DriftState.concatenate([cloud] * self.n_envs)
            self.pf = ParticleBelief(
                self.grid,
                state,
                batch_size=self.n_envs * self.n_targets,
                resample_threshold=self.scenario.resample_threshold,
            )
        rows = slice(b * self._ppe, (b + 1) * self._ppe)
        self.pf.state.put(np.arange(rows.start, rows.stop), cloud)
        self.pf.positions_changed()
        self.pf._w[self._pf_rows[b]] = 1.0 / self.n_particles

    def _precompute(self, envs: np.ndarray) -> None:
        """Step-aligned target cells and Poisson centres of the new episodes."""
        xy = self._targets_xy[envs, :, 1:]  # at t0 + k t_i, k = 0..n  # (E, T, H+1, 2)
        self._target_seq[envs] = self._cells_or_off(xy).transpose(0, 2, 1)
        if not self.particle:
            c = self._forecast[envs, 1:]
            cx, cy = self.grid.nearest_cell(c[..., 0], c[..., 1])
            self._centre_seq[envs] = np.stack([cx, cy], axis=-1)

    # ------------------------------------------------------------------ helpers
    def _interp_envs(self, xy: np.ndarray, envs: np.ndarray) -> np.ndarray:
        """Trajectories (E, ..., n_times, 2) of ``envs`` at each one's current time, linear
        between the samples (the eq-6 boundaries; only ``cell`` mode with travel needs
        times in between)."""
        t = np.clip(self.time_s[envs], 0.0, self._times[-1])
        i0 = np.clip(np.searchsorted(self._times, t, side="right") - 1, 0, len(self._times) - 2)
        t0, t1 = self._times[i0], self._times[i0 + 1]
        w = ((t - t0) / (t1 - t0)).reshape((-1,) + (1,) * (xy.ndim - 2))
        rows = np.arange(len(envs))
        return xy[rows, ..., i0, :] * (1.0 - w) + xy[rows, ..., i0 + 1, :] * w

    def _cells_or_off(self, xy: np.ndarray) -> np.ndarray:
        """Flat labels of positions (..., 2); -1 off the grid (such a target is never found)."""
        return self.grid.label(xy[..., 0], xy[..., 1])

    def _targets_at(self, envs: np.ndarray) -> np.ndarray:
        if self.fixed_time:
            k = np.minimum(self.steps[envs], self.horizon)
            return self._target_seq[envs, k]
        return self._cells_or_off(self._interp_envs(self._targets_xy[envs], envs))

    def _poisson_inputs(self) -> tuple[np.ndarray, np.ndarray]:
        """pmf rows (B, n_k) and centre cells (B, 2) of every env's prior at its time."""
        if self.fixed_time:
            k = np.minimum(self.steps, self.horizon)
            return self._pmf_seq[k], self._centre_seq[np.arange(self.n_envs), k]
        s = self.scenario
        envs = np.arange(self.n_envs)
        c = self._interp_envs(self._forecast, envs)
        cx, cy = self.grid.nearest_cell(c[:, 0], c[:, 1])
        lam = poisson_lambda(np.maximum(self.time_s, s.t0_s), s.t0_s, s.poisson_mp)
        pmf = np.broadcast_to(_pmf_rows(lam, self._n_k - 1), (self.n_envs, self._n_k))
        return np.ascontiguousarray(pmf), np.stack([cx, cy], axis=1)

    def _update_belief(self, dest: np.ndarray, factor: np.ndarray, envs=None) -> np.ndarray:
        """Predict every target's belief to the current times, apply the looks (cells
        ``dest`` with factors 1 - q) and store the posteriors; ``envs``: only those rows
        are stored (a reset). Returns (B, T) the probability that the looks detect each
        target under the predicted belief."""
        B, T, C = self.n_envs, self.n_targets, self.n_cells
        if self.particle:
            post = np.empty((B * T, C))
            pos = self.pf.state.position
            swept, ess = kernels.particle_step(
                pos[:, 0], pos[:, 1], self.pf._w, T, dest, factor,
                self.scenario.cell_size_m, self.nx, self.ny, post,
            )
            swept = swept.reshape(B, T)
            low = ess < self.scenario.resample_threshold * self.n_particles
            if low.any():
                rngs = [ep.belief_rng for ep in self.episodes for _ in range(T)]
                self.pf.maybe_resample(rngs)
            post = post.reshape(B, T, C)
        else:
            pmf, centres = self._poisson_inputs()
            post = np.empty((B, C))
            survival = self.survival if envs is None else self.survival.copy()
            swept = kernels.poisson_step(pmf, centres, self._inv_counts, survival, dest, factor,
                                         post)
            if envs is None:
                self.survival = survival
            swept = np.repeat(swept[:, None], T, axis=1)
            post = np.broadcast_to(post[:, None, :], (B, T, C))
        rows = slice(None) if envs is None else envs
        self.target_belief[rows] = post[rows]
        if T == 1:
            self.belief[rows] = post[rows, 0]
        else:
            alive = ~self.found[rows]
            n = np.maximum(alive.sum(axis=1, keepdims=True), 1)
            self.belief[rows] = (post[rows] * alive[..., None]).sum(axis=1) / n
        return swept

    # ------------------------------------------------------------------ step
    def action_masks(self, k: int = 0) -> np.ndarray:
        """(B, 9) int8: 1 for the moves of sonar ``k`` that stay on the grid."""
        return self.move_masks[self.sonar_cell[:, k]]

    def step(self, actions: np.ndarray):
        """Advance every environment by one search interval.

        Args:
            actions: (B, K) int64 action indices, already validated by the face.

        Returns:
            rewards (B, K), terminated (B,), truncated (B,), detected_now (B, T).
        """
        s = self.scenario
        B, K, T = self.n_envs, self.n_sonars, self.n_targets
        envs = np.arange(B)
        if self.action_mode == "move":
            dest = self._move_dest[self.sonar_cell, actions]
            self.off_grid = self._move_off[self.sonar_cell, actions]
        else:
            dest = np.array(actions, dtype=np.int64)  # a copy: the sonar state must not alias
        if self.fixed_time:
            duration = np.full(B, s.step_s)
        else:
            iy0, ix0 = np.divmod(self.sonar_cell, self.nx)
            iy1, ix1 = np.divmod(dest, self.nx)
            transit = np.hypot(ix1 - ix0, iy1 - iy0) * s.cell_size_m / self.speed_ms
            duration = s.step_s + transit.max(axis=1)
        t_new = self.time_s + duration
        in_time = t_new <= s.horizon_s + 1e-6
        self.sonar_cell = dest
        self.time_s = t_new
        self.steps += 1
        self.track[envs, np.minimum(self.steps, self.horizon)] = dest

        if self.particle:
            self._drift_particles(duration)
        self.target_cell = self._targets_at(envs)

        # Detection: target t is found if a look covers its cell and succeeds; a sweep that
        # would end after the horizon is no look.
        look_q = np.where(in_time[:, None], self.q, 0.0)
        alive = ~self.found
        hit = self.target_cell[:, :, None] == dest[:, None, :]  # (B, T, K)
        if (self.q < 1.0).any():
            u = np.stack([self.episodes[b].detect_rng.random((T, K)) for b in range(B)])
            hit &= u < look_q[:, None, :]
        else:
            hit &= in_time[:, None, None]
        detected = hit.any(axis=2) & alive
        self.found |= detected

        # The belief: predicted to t', then Bayes with every look of the team.
        p_detect = self._update_belief(dest, 1.0 - look_q) * alive
        p_any = np.minimum(p_detect.sum(axis=1), 1.0)
        self.prob_success = 1.0 - (1.0 - self.prob_success) * (1.0 - p_any)

        frac = (t_new - s.t0_s) / (s.horizon_s - s.t0_s)
        value = s.detection_reward * (1.0 - np.minimum(frac, 1.0))
        events = p_detect.sum(axis=1) if self.reward_mode == "expected" else detected.sum(axis=1)
        step_cost = self.cost_per_step[None, :] * (duration / s.step_s)[:, None]
        self.cost += step_cost
        rewards = (value * events)[:, None] - step_cost
        terminated = self.found.all(axis=1)
        truncated = ~terminated & ~(t_new < s.horizon_s - 1e-6)
        return rewards, terminated, truncated, detected

    # ------------------------------------------------------------------ particle filter
    def _drift_particles(self, duration: np.ndarray) -> None:
        """Drift every cloud (one implicit step of the drift model per search interval).

        Environments whose steps lasted differently, or whose filter noise must come from
        their own streams, are drifted separately.
        """
        dt = self.scenario.step_s
        state = self.pf.state
        if not self._noisy and (duration == duration[0]).all():
            # No stochastic forcing: the generator is required but never drawn from.
            self.drift.advance(state, float(duration[0]), self._unused_rng, dt_s=dt)
        else:
            for b in range(self.n_envs):
                idx = np.arange(b * self._ppe, (b + 1) * self._ppe)
                part = state.take(idx)
                self.drift.advance(part, float(duration[b]), self.episodes[b].belief_rng, dt_s=dt)
                state.put(idx, part)
        self.pf.positions_changed()
