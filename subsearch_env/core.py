"""The batched search simulation: one core behind the Gymnasium, vector and PettingZoo faces.

Arrays carry a leading environment axis B, a sonar axis K and a target axis T. The single
environment is a batch of one with one sonar, the vector environment a batch of N, the
PettingZoo environment a batch of one with K sonars.

One step of environment b, at time t (the observation's time):

1. Every sonar goes to its chosen cell: ``move`` mode, one of 9 moves (stay or a neighbour;
   a move off the grid leaves the sonar where it is and is flagged); ``cell`` mode, any cell,
   with the transit at the platform's speed charged as time when ``travel_cost`` is on.
2. The step lasts ``step_s`` (the sweep, eq 6) plus the longest transit of the team, so the
   new time is t' = t + step_s + transit. The targets move with the drift model; each sonar
   sweeps its cell, and a target inside a swept cell at t' is found with that look's q
   (two sonars on one cell are two looks).
3. The belief is predicted to t' (Poisson mode: the prior of eq 4-5 at t'; particle mode:
   the particles drift) and updated with every look of the step (Bayes, q per look).
4. Rewards: each target found pays ``detection_reward * (1 - (t' - t0) / (horizon - t0))``
   to every sonar (``reward_mode="expected"`` pays the belief's detection probability of the
   step instead); each sonar is charged ``cost_weight * C_i * duration / step_s`` with C_i its
   platform's normalised cost (eq 11). Terminated when every target is found; truncated when
   t' reaches the horizon t0 + n t_i (a sweep that would end after it finds nothing).
"""

from __future__ import annotations

import numpy as np

from .belief import poisson_lambda, poisson_prior, systematic_resample
from .drift import DriftModel, DriftState
from .economics import normalised_costs
from .episodes import Episode, EpisodeSource
from .grid import Grid
from .scenario import Scenario
from .sensors import detection_probability, load_catalog

ACTION_MODES = ("move", "cell")
REWARD_MODES = ("sparse", "expected")

#: (dx, dy) of the ``move`` actions: stay, N, NE, E, SE, S, SW, W, NW.
MOVES = np.array(
    [[0, 0], [0, 1], [1, 1], [1, 0], [1, -1], [0, -1], [-1, -1], [-1, 0], [-1, 1]], dtype=np.int64
)


def _choice(name: str, value: object, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ValueError(f"{name}={value!r} is not one of {list(allowed)}")


def _count(name: str, value: object, lo: int, hi: int) -> int:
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
        if not isinstance(travel_cost, bool):
            raise ValueError(f"travel_cost={travel_cost!r}: expected true or false")
        self.scenario = s = scenario
        self.n_envs = B = _count("n_envs", n_envs, 1, 1_000_000)
        self.n_sonars = K = _count("n_sonars", n_sonars, 1, 1024)
        self.n_targets = T = _count("n_targets", n_targets, 1, 1024)
        self.action_mode = action_mode
        self.reward_mode = reward_mode
        self.travel_cost = travel_cost
        self.nx, self.ny = s.grid_shape
        self.n_cells = C = self.nx * self.ny
        self.n_actions = len(MOVES) if action_mode == "move" else C
        self._setup_platforms(equipment)

        self.drift = DriftModel(s)
        self.sources = [EpisodeSource(s, self.drift, T) for _ in range(B)]
        self.episodes: list[Episode | None] = [None] * B
        self.particle = s.belief_mode == "particle"
        self.grid = Grid.from_scenario(s)

        # Per-environment state.
        self.time_s = np.zeros(B)
        self.steps = np.zeros(B, dtype=np.int64)
        self.sonar_cell = np.zeros((B, K), dtype=np.int64)
        self.found = np.zeros((B, T), dtype=bool)
        self.cost = np.zeros((B, K))
        self.prob_success = np.zeros(B)
        self.off_grid = np.zeros((B, K), dtype=bool)
        self.track = np.zeros((B, s.horizon_steps + 1, K), dtype=np.int64)
        self.target_cell = np.full((B, T), -1, dtype=np.int64)
        self.belief = np.zeros((B, C))  # combined belief of the undetected targets
        self.target_belief = np.zeros((B, T, C))
        self._target_xy = np.zeros((B, T, s.horizon_steps + 1, 2))
        if self.particle:
            self.n_particles = P = s.n_particles
            self.weights = np.full((B, T, P), 1.0 / P)
            self.particles: DriftState | None = None
            self._filter_dt = s.step_s  # the filter's motion model: one implicit step per search
            self._noise = np.random.default_rng(0)  # replaced per episode (see reset)
        else:
            self.survival = np.ones((B, T, C))
            self._forecast = np.zeros((B, len(self.sources[0].times_s), 2))
        self._on_grid = np.ones((B, T))  # particle mode: weight fraction on the grid
        self._times = self.sources[0].times_s
        self._env_rows = np.arange(B)

    # ------------------------------------------------------------------ setup
    def _setup_platforms(self, equipment) -> None:
        s, K = self.scenario, self.n_sonars
        keys = list(equipment) if equipment is not None else [s.equipment[0]] * K
        if len(keys) != K:
            raise ValueError(f"equipment={keys!r}: expected {K} entries, one per sonar")
        catalog = load_catalog()
        costs = normalised_costs(catalog)
        for k in keys:
            if k not in catalog or not catalog[k].sensor:
                sensors = sorted(key for key, e in catalog.items() if e.sensor)
                raise ValueError(f"equipment={keys!r}: {k!r} is not one of the sensors {sensors}")
        self.equipment = tuple(keys)
        platforms = [catalog[k] for k in keys]
        area = s.cell_size_m**2
        self.speed_ms = np.array([p.speed_ms for p in platforms])
        # One sweep of a cell: a track of speed * step_s inside it (Koopman, or q = 1).
        self.q = np.array(
            [
                detection_probability(s.detection_model, p.sweep_width_m, p.speed_ms * s.step_s,
                                      area)
                for p in platforms
            ]
        )
        self.cost_per_step = s.cost_weight * np.array([costs[k] for k in keys])

    # ------------------------------------------------------------------ reset
    def seed(self, env: int, entropy: int) -> None:
        """Restart the episode stream of environment ``env``."""
        self.sources[env].seed(entropy)

    def reset(self, envs) -> None:
        """Start the next episode of each environment in ``envs``."""
        s = self.scenario
        for b in np.atleast_1d(envs):
            ep = self.sources[b].next()
            self.episodes[b] = ep
            self.time_s[b] = s.t0_s
            self.steps[b] = 0
            self.found[b] = False
            self.cost[b] = 0.0
            self.prob_success[b] = 0.0
            self.off_grid[b] = False
            x0, y0, _ = ep.scenario.initial_position_m
            start = self._cell_of(np.array([x0]), np.array([y0]))[0]
            self.sonar_cell[b] = start
            self.track[b] = start
            if self.particle:
                self._reset_particles(b, ep)
            else:
                self._forecast[b] = ep.forecast_xy
                self.survival[b] = 1.0
        envs = np.atleast_1d(envs)
        self._update_targets(envs)
        self._predict(envs)
        self._combine(envs)

    def _reset_particles(self, b: int, ep: Episode) -> None:
        s, P, T = self.scenario, self.n_particles, self.n_targets
        cloud = self.drift.initial_state(P * T, ep.belief_rng, scenario=ep.scenario)
        self.drift.advance(cloud, s.t0_s, ep.belief_rng)
        if self.particles is None:
            self.particles = DriftState.concatenate([cloud] * self.n_envs)
        self.particles.put(np.arange(b * P * T, (b + 1) * P * T), cloud)
        self.weights[b] = 1.0 / P

    # ------------------------------------------------------------------ helpers
    def _cell_of(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Flat cell index of points, clipped to the grid (eq 1)."""
        g = self.scenario.cell_size_m
        ix = np.clip((x // g).astype(np.int64), 0, self.nx - 1)
        iy = np.clip((y // g).astype(np.int64), 0, self.ny - 1)
        return ix + self.nx * iy

    def _interp(self, xy: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Positions of trajectories ``xy`` (E, ..., n_times, 2) at times ``t`` (E,)."""
        dt = self.scenario.drift_dt_s
        u = np.clip(t / dt, 0.0, len(self._times) - 1.0)
        i0 = np.minimum(u.astype(np.int64), len(self._times) - 2)
        w = (u - i0)[:, None]
        rows = np.arange(len(t))
        if xy.ndim == 4:
            w = w[:, None]
            return xy[rows, :, i0] * (1 - w) + xy[rows, :, i0 + 1] * w
        return xy[rows, i0] * (1 - w) + xy[rows, i0 + 1] * w

    def _update_targets(self, envs: np.ndarray) -> None:
        eps = [self.episodes[b] for b in envs]
        xy = np.stack([ep.targets_xy for ep in eps])  # (E, T, n_times, 2)
        pos = self._interp(xy, self.time_s[envs])
        inside = (
            (pos[..., 0] >= 0)
            & (pos[..., 1] >= 0)
            & (pos[..., 0] < self.nx * self.scenario.cell_size_m)
            & (pos[..., 1] < self.ny * self.scenario.cell_size_m)
        )
        cells = self._cell_of(pos[..., 0], pos[..., 1])
        self.target_cell[envs] = np.where(inside, cells, -1)  # off the grid: cannot be found

    def _predict(self, envs: np.ndarray) -> None:
        """Belief of each target at the environments' current times (before this step's looks)."""
        if self.particle:
            self._histogram(envs)
            return
        s = self.scenario
        t = self.time_s[envs]
        centre = self._interp(self._forecast[envs], t)
        cy, cx = np.divmod(self._cell_of(centre[:, 0], centre[:, 1]), self.nx)
        lam = poisson_lambda(t, s.t0_s, s.poisson_mp)  # eq 5
        prior = poisson_prior(self.grid, cx, cy, lam).reshape(len(envs), 1, self.n_cells)
        post = prior * self.survival[envs]
        self.target_belief[envs] = _normalise(post, prior)

    def _histogram(self, envs: np.ndarray) -> None:
        P, T, C = self.n_particles, self.n_targets, self.n_cells
        idx = (envs[:, None] * (P * T) + np.arange(P * T)).ravel()
        pos = self.particles.position[idx]
        cells = self._particle_cells(pos).reshape(len(envs), T, P)
        w = self.weights[envs]
        offset = (np.arange(len(envs) * T) * (C + 1)).reshape(len(envs), T, 1)
        flat = np.where(cells >= 0, cells, C) + offset
        hist = np.bincount(flat.ravel(), weights=w.ravel(), minlength=len(envs) * T * (C + 1))
        hist = hist.reshape(len(envs), T, C + 1)[..., :C]
        inside = hist.sum(axis=2)
        self._on_grid[envs] = inside / np.maximum(w.sum(axis=2), 1e-300)
        self.target_belief[envs] = _normalise(hist, None)
        self._pcells = (envs, cells)

    def _particle_cells(self, pos: np.ndarray) -> np.ndarray:
        g = self.scenario.cell_size_m
        ix = np.floor(pos[:, 0] / g).astype(np.int64)
        iy = np.floor(pos[:, 1] / g).astype(np.int64)
        inside = (ix >= 0) & (iy >= 0) & (ix < self.nx) & (iy < self.ny)
        return np.where(inside, ix + self.nx * iy, -1)

    def _combine(self, envs: np.ndarray) -> None:
        """Observation belief: mean over the undetected targets' beliefs."""
        if self.n_targets == 1:
            self.belief[envs] = self.target_belief[envs, 0]
            return
        alive = ~self.found[envs]
        n = np.maximum(alive.sum(axis=1, keepdims=True), 1)
        self.belief[envs] = (self.target_belief[envs] * alive[..., None]).sum(axis=1) / n

    # ------------------------------------------------------------------ step
    def action_masks(self, k: int = 0) -> np.ndarray:
        """(B, 9) int8: 1 for the moves of sonar ``k`` that stay on the grid."""
        iy, ix = np.divmod(self.sonar_cell[:, k : k + 1], self.nx)
        x, y = ix + MOVES[:, 0], iy + MOVES[:, 1]
        return ((x >= 0) & (y >= 0) & (x < self.nx) & (y < self.ny)).astype(np.int8)

    def destinations(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Cells the sonars go to (B, K) and whether a move was off the grid."""
        if self.action_mode == "cell":
            return actions, np.zeros(actions.shape, dtype=bool)
        iy, ix = np.divmod(self.sonar_cell, self.nx)
        d = MOVES[actions]
        nx_, ny_ = ix + d[..., 0], iy + d[..., 1]
        off = (nx_ < 0) | (ny_ < 0) | (nx_ >= self.nx) | (ny_ >= self.ny)
        dest = np.where(off, self.sonar_cell, nx_ + self.nx * ny_)
        return dest, off

    def step(self, actions: np.ndarray):
        """Advance every environment by one search interval.

        Args:
            actions: (B, K) int64 action indices, already validated by the face.

        Returns:
            rewards (B, K), terminated (B,), truncated (B,), detected_now (B, T).
        """
        s = self.scenario
        B = self.n_envs
        envs = self._env_rows
        dest, off = self.destinations(actions)
        if self.action_mode == "cell" and self.travel_cost:
            iy0, ix0 = np.divmod(self.sonar_cell, self.nx)
            iy1, ix1 = np.divmod(dest, self.nx)
            dist = np.hypot(ix1 - ix0, iy1 - iy0) * s.cell_size_m
            transit = (dist / self.speed_ms).max(axis=1)
        else:
            transit = np.zeros(B)
        duration = s.step_s + transit
        t_new = self.time_s + duration
        in_time = t_new <= s.horizon_s + 1e-9
        self.sonar_cell = dest
        self.off_grid = off
        self.time_s = t_new
        self.steps += 1
        self.track[envs, np.minimum(self.steps, s.horizon_steps)] = dest

        if self.particle:
            self._advance_particles(duration)
        self._update_targets(envs)
        self._predict(envs)

        # Looks: (B, K) cells with q; the belief mass swept by the team (for "expected").
        q = np.broadcast_to(self.q, dest.shape)
        miss = np.ones((B, self.n_cells))
        np.multiply.at(miss, (np.repeat(envs, self.n_sonars), dest.ravel()), (1.0 - q).ravel())
        alive = ~self.found
        swept = (self.target_belief * (1.0 - miss)[:, None, :]).sum(axis=2)  # (B, T)
        p_detect = swept * self._on_grid * alive
        p_detect *= in_time[:, None]

        # Detection draws: target t of env b is found if a look covers its cell and succeeds.
        hit = self.target_cell[:, :, None] == dest[:, None, :]  # (B, T, K)
        draws = np.stack([self.episodes[b].detect_rng.random((self.n_targets, self.n_sonars))
                          for b in range(B)]) if (self.q < 1).any() else np.zeros(hit.shape)
        detected = (hit & (draws < self.q)).any(axis=2) & alive & in_time[:, None]
        self.found |= detected

        # Bayes update with every look (only of sweeps finished in time).
        miss = np.where(in_time[:, None], miss, 1.0)
        if self.particle:
            self._weigh_particles(miss)
        else:
            self.survival *= miss[:, None, :]
        p_any = p_detect.sum(axis=1).clip(0.0, 1.0)
        self.prob_success = 1.0 - (1.0 - self.prob_success) * (1.0 - p_any)
        self._after_looks(miss)
        self._combine(envs)

        frac = (t_new - s.t0_s) / (s.horizon_s - s.t0_s)
        value = s.detection_reward * (1.0 - np.minimum(frac, 1.0))
        events = p_detect.sum(axis=1) if self.reward_mode == "expected" else detected.sum(axis=1)
        step_cost = self.cost_per_step[None, :] * (duration / s.step_s)[:, None]
        self.cost += step_cost
        rewards = (value * events)[:, None] - step_cost
        terminated = self.found.all(axis=1)
        truncated = ~terminated & (t_new >= s.horizon_s - 1e-9)
        return rewards, terminated, truncated, detected

    def _after_looks(self, miss: np.ndarray) -> None:
        """Posterior belief after this step's looks.

        Exact in both modes: in particle mode every particle of a cell gets that cell's
        factor, so the histogram of the reweighted particles is the old one times ``miss``.
        """
        self.target_belief *= miss[:, None, :]
        self.target_belief[:] = _normalise(self.target_belief, None)

    def _advance_particles(self, duration: np.ndarray) -> None:
        """Drift the particle clouds; environments whose step lasted differently move apart."""
        per_env = self.n_particles * self.n_targets
        for d in np.unique(duration):
            envs = np.flatnonzero(duration == d)
            if len(envs) == self.n_envs:
                self.drift.advance(self.particles, float(d), self._noise, dt_s=self._filter_dt)
                return
            idx = (envs[:, None] * per_env + np.arange(per_env)).ravel()
            part = self.particles.take(idx)
            self.drift.advance(part, float(d), self._noise, dt_s=self._filter_dt)
            self.particles.put(idx, part)

    def _weigh_particles(self, miss: np.ndarray) -> None:
        """Multiply particle weights by the miss factor of their cell; resample if ESS is low."""
        envs, cells = self._pcells
        miss_ext = np.concatenate([miss, np.ones((len(envs), 1))], axis=1)
        rows = envs[:, None, None]
        self.weights *= miss_ext[rows, np.where(cells >= 0, cells, self.n_cells)]
        total = self.weights.sum(axis=2, keepdims=True)
        self.weights /= np.where(total > 0, total, 1.0)
        ess = 1.0 / np.maximum((self.weights**2).sum(axis=2), 1e-300)
        low = np.argwhere(ess < self.scenario.resample_threshold * self.n_particles)
        for b, t in low:
            self._resample(int(b), int(t))

    def _resample(self, b: int, t: int) -> None:
        P = self.n_particles
        w = self.weights[b, t]
        if not w.sum() > 0:  # every particle ruled out: keep the cloud, weights uniform
            self.weights[b, t] = 1.0 / P
            return
        start = (b * self.n_targets + t) * P
        picks = systematic_resample(w, self.episodes[b].belief_rng)
        self.particles.put(np.arange(start, start + P), self.particles.take(start + picks))
        self.weights[b, t] = 1.0 / P


def _normalise(values: np.ndarray, fallback: np.ndarray | None) -> np.ndarray:
    """Normalise over the last axis; rows with no mass take ``fallback`` (or stay zero)."""
    total = values.sum(axis=-1, keepdims=True)
    out = values / np.where(total > 0, total, 1.0)
    if fallback is not None and not (total > 0).all():
        fb = np.broadcast_to(fallback, values.shape)
        out = np.where(total > 0, out, fb / fb.sum(axis=-1, keepdims=True))
    return out
