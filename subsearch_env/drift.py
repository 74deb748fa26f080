"""Vectorised Monte Carlo of an unpowered submersible (paper §3.1, §4.2).

Each particle is one possible vehicle. Its equation of motion (z up, SI units) is

    (m + C_a rho V) dv/dt = (rho(z) V - m) g z_hat - 1/2 rho C_d A |v - u_w| (v - u_w)
    dx/dt = v

with m the mass [kg], V the displaced volume [m^3], rho(z) the in-situ density [kg/m^3]
(:class:`~subsearch_env.ocean.DensityProfile`), C_a the added-mass coefficient, C_d A the
drag coefficient times the reference area [m^2], g = 9.81 m/s^2, and u_w the horizontal water
velocity: the particle's mean current + the model's current field (if any) + the particle's
current perturbation. On top, a horizontal random walk x += sqrt(2 K dt) N(0, 1) per step and
component (the OpenDrift convention: a pure-diffusion run spreads as sigma = sqrt(2 K t)).
The pressure-gradient force of an accelerating current is neglected (the perturbation
changes over hours, the drag relaxes the relative velocity in about a minute).

Buoyancy and density stratification make both of the paper's cases fall out: where
rho(z) = m / V lies above the seabed, the particle settles there and drifts with the water;
otherwise it sinks and rests on the seabed (z clamped to the bottom, velocity zero, flagged
``resting``, no further motion).

**Perturbation.** Speed uniform in ``perturbation_speed_ms``, heading uniform. Constant per
particle when ``perturbation_correlation_s == 0`` (the paper); otherwise each component is an
Ornstein-Uhlenbeck process with correlation time tau and the same stationary variance
sigma^2 = E[speed^2] / 2 = (a^2 + a b + b^2) / 6 for speeds in [a, b], advanced exactly:
p <- p exp(-dt/tau) + sigma sqrt(1 - exp(-2 dt/tau)) N(0, 1). (It starts from the paper's
uniform-speed distribution and relaxes to a Gaussian of the same variance.)

**Integration** (per sub-step dt; stable for any dt, including 1800 s). With
k = 1/2 rho C_d A / m_eff, m_eff = m + C_a rho V, a_z = g (rho V - m) / m_eff and
omega^2 = -d a_z/dz = g V (d rho / d depth) / m_eff, all at the particle's depth, the
relative velocity r = v - u_w (u_w at the new time) is advanced by backward Euler with the
buoyancy linearised about z_n:

    D r' + dt k |r'| r' = r + dt a_z z_hat,   D = diag(1, 1, 1 + dt^2 omega^2)

which is solved exactly in direction and by Newton for the scalar |r'| (two iterations,
monotone from a lower bound that is exact for purely horizontal or purely vertical motion);
then v' = r' + u_w and x' = x + dt v'. Drag and the buoyancy oscillation are thus both
treated implicitly: the terminal sinking speed, the neutral depth rho(z) = m/V and the
water-following drift are fixed points at any dt.

**Randomness.** All draws come from the ``numpy.random.Generator`` passed in. Per sub-step:
2n normals for the OU perturbation (if tau > 0), then 2n for diffusion (if K > 0); sub-steps
in which every particle rests are skipped without draws. Same generator state => bit-identical
results.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import operator
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from . import threads as _threads
from .ocean import Current, DensityProfile, Seabed, density_profile
from .oceandata import current_from_scenario
from .scenario import EpisodeValues, Scenario, load_scenario

GRAVITY_MS2 = 9.81
"""Gravitational acceleration g [m/s^2] (the value the paper-sinking preset assumes)."""

NEWTON_ITERATIONS = 2
"""Newton iterations for |r'| in the implicit step. From the lower bound the iterates increase
monotonically to the root; two leave a relative error < 2e-4 over c, beta in [1e-4, 1e4]."""

_TINY = 1e-300


# ---------------------------------------------------------------------------------------
# state
# ---------------------------------------------------------------------------------------
_VEC_FIELDS = {"position": 3, "velocity": 3, "perturbation": 2, "current": 2}
_SCALAR_FIELDS = ("mass", "volume", "added_mass_coefficient", "drag_area", "time_s")
_CONSTANT_FIELDS = ("current", "mass", "volume", "added_mass_coefficient", "drag_area")
"""The per-particle constants: read by the drift, never written (``DriftModel._run``)."""


@dataclass
class DriftState:
    """The state of n particles, possibly from different episodes (arrays, SI units).

    ========================  ======  ========  ==============================================
    field                     shape   dtype     meaning
    ========================  ======  ========  ==============================================
    position                  (n, 3)  float64   x east, y north, z up [m]
    velocity                  (n, 3)  float64   [m/s]
    perturbation              (n, 2)  float64   current perturbation (u, v) [m/s]
    current                   (n, 2)  float64   the particle's mean current (u, v) [m/s]
    mass                      (n,)    float64   m [kg]
    volume                    (n,)    float64   V [m^3]
    added_mass_coefficient    (n,)    float64   C_a (effective mass m + C_a rho V)
    drag_area                 (n,)    float64   1/2 C_d A [m^2] (drag 1/2 rho C_d A |r| r)
    resting                   (n,)    bool      on the seabed, motionless
    time_s                    (n,)    float64   time since loss of contact [s]
    ========================  ======  ========  ==============================================

    The per-particle physical parameters let states of different episodes (different
    start, current, mass; see :meth:`Scenario.sample_episode`) be stacked with
    :meth:`concatenate` and advanced in one call; ``time_s`` is per particle for the same
    reason. Arrays are coerced to C-contiguous copies of the dtypes above.
    """

    position: np.ndarray
    velocity: np.ndarray
    perturbation: np.ndarray
    current: np.ndarray
    mass: np.ndarray
    volume: np.ndarray
    added_mass_coefficient: np.ndarray
    drag_area: np.ndarray
    resting: np.ndarray
    time_s: np.ndarray

    def __post_init__(self) -> None:
        n = np.shape(self.position)[0] if np.ndim(self.position) == 2 else -1
        for name, width in _VEC_FIELDS.items():
            a = np.array(getattr(self, name), dtype=np.float64, order="C")
            if a.shape != (n, width):
                raise ValueError(
                    f"{name}: expected shape (n, {width}) with n = len(position), got {a.shape}"
                )
            setattr(self, name, a)
        for name in _SCALAR_FIELDS:
            a = np.array(getattr(self, name), dtype=np.float64)
            if a.shape != (n,):
                raise ValueError(f"{name}: expected shape ({n},), got {a.shape}")
            setattr(self, name, a)
        r = np.array(self.resting, dtype=bool)
        if r.shape != (n,):
            raise ValueError(f"resting: expected shape ({n},), got {r.shape}")
        self.resting = r

    def __len__(self) -> int:
        return self.position.shape[0]

    @classmethod
    def empty(cls, n: int) -> DriftState:
        """A state of n particles whose arrays are allocated, not set (to be written); made
        without the constructor's coercing copies (the arrays already have the layout)."""
        state = object.__new__(cls)
        for name, width in _VEC_FIELDS.items():
            setattr(state, name, np.empty((n, width)))
        for name in _SCALAR_FIELDS:
            setattr(state, name, np.empty(n))
        state.resting = np.empty(n, dtype=bool)
        return state

    @property
    def n(self) -> int:
        """Number of particles."""
        return self.position.shape[0]

    def _fields(self) -> dict[str, np.ndarray]:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    def copy(self, share_constants: bool = False) -> DriftState:
        """A deep copy (the arrays already have the constructor's layout, so no second
        coercing copy). ``share_constants``: the per-particle constants (current, mass,
        volume, added-mass coefficient, drag area), which advancing a state never writes,
        are shared with this state rather than copied: a cheaper copy to advance and throw
        away (a forecast), not to edit."""
        state = object.__new__(DriftState)
        for k, v in self._fields().items():
            setattr(state, k, v if share_constants and k in _CONSTANT_FIELDS else v.copy())
        return state

    def take(self, idx: np.ndarray | slice | Sequence[int]) -> DriftState:
        """A new state of the particles ``idx`` (integer indices, boolean mask or slice)."""
        if isinstance(idx, (numbers.Integral, np.integer)):
            idx = [int(idx)]
        return DriftState(**{k: np.array(v[idx]) for k, v in self._fields().items()})

    def rows(self, start: int, stop: int) -> DriftState:
        """The particles ``start .. stop - 1`` as views: writing them writes this state."""
        view = object.__new__(DriftState)
        for k, v in self._fields().items():
            setattr(view, k, v[start:stop])
        return view

    def put(self, idx: np.ndarray | slice | Sequence[int], other: DriftState) -> None:
        """Replace the particles ``idx`` of this state by ``other``'s, in place."""
        count = len(range(len(self))[idx]) if isinstance(idx, slice) else \
            np.arange(len(self))[idx].size
        if count != len(other):
            raise ValueError(f"idx selects {count} particles but other has {len(other)}")
        for k, v in self._fields().items():
            v[idx] = getattr(other, k)

    def put_blocks(self, blocks: np.ndarray, other: DriftState, size: int) -> None:
        """Replace blocks of ``size`` particles (block b: particles b size .. b size +
        size - 1) by ``other``'s, block i of ``other`` into block ``blocks[i]``, in place: one
        block copy per field and block (:meth:`put` with the indices, ~20x faster)."""
        blocks = np.asarray(blocks, dtype=np.int64)
        if len(other) != len(blocks) * size or len(self) % size:
            raise ValueError(f"other has {len(other)} particles: expected {len(blocks)} blocks "
                             f"of {size} of a state of {len(self)}")
        for k, v in self._fields().items():
            v.reshape((-1, size) + v.shape[1:])[blocks] = getattr(other, k).reshape(
                (len(blocks), size) + v.shape[1:])

    @classmethod
    def concatenate(cls, states: Sequence[DriftState]) -> DriftState:
        """Stack states (e.g. of several episodes) along the particle axis."""
        states = list(states)
        if not states:
            raise ValueError("states: expected at least one DriftState, got none")
        names = [f.name for f in dataclasses.fields(cls)]
        return cls(**{k: np.concatenate([getattr(s, k) for s in states]) for k in names})


@dataclass(frozen=True)
class Trajectories:
    """Particle snapshots at ``times_s`` (T,): positions/velocities (T, n, 3), resting (T, n).

    ``scenario`` is the concrete scenario simulated (the sampled episode if the input
    scenario was randomised).
    """

    times_s: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    resting: np.ndarray
    scenario: Scenario | None = None


# ---------------------------------------------------------------------------------------
# model
# ---------------------------------------------------------------------------------------
_OCEAN_FIELDS = (
    "profile",
    "latitude_deg",
    "longitude_deg",
    "perturbation_speed_ms",
    "perturbation_correlation_s",
    "diffusivity_m2s",
    "profile_file",
)


_TWO_PI = 2.0 * math.pi

_VEHICLE = operator.attrgetter(
    "initial_position_m",
    "initial_velocity_ms",
    "mean_current_ms",
    "volume_m3",
    "added_mass_coefficient",
    "drag_coefficient",
    "frontal_area_m2",
    "mass_kg",
    "mass_excess",
)


VEHICLE_COLUMNS = 14
"""Columns of a vehicle row: x, y, z, u, v, w, current u, v, V, C_a, C_d, A, m (NaN:
derived from the mass excess), f."""


def _vehicle(s: Scenario) -> tuple[float, ...]:
    """The 14 numbers of a scenario the initial state is made of (mass_kg None -> NaN)."""
    p, v, c, vol, ca, cd, area, m, f = _VEHICLE(s)
    return (*p, *v, *c, vol, ca, cd, area, math.nan if m is None else m, f)


def vehicle_rows(template: Scenario, values: EpisodeValues) -> np.ndarray:
    """(E, 14) vehicle rows of the episodes ``values`` of ``template``
    (:meth:`Scenario.episode_values`): what ``_vehicle(template.episode(values, i))`` gives
    for every i, without making the scenarios."""
    E = values.position.shape[0]
    rows = np.empty((E, VEHICLE_COLUMNS))
    rows[:] = _vehicle(template)
    rows[:, 0:3] = values.position
    rows[:, 3:6] = values.velocity
    rows[:, 6:8] = values.current
    rows[:, 13] = values.mass_excess
    if template.randomize:  # an episode derives its mass from its own mass excess
        rows[:, 12] = math.nan
    return rows


class DriftModel:
    """The shared ocean of a drift simulation and the integrator.

    Parameters
    ----------
    scenario:
        Supplies the ocean: density profile (``profile``, latitude, longitude), the
        perturbation statistics, the diffusivity K, the sub-step ``drift_dt_s`` and, unless
        ``seabed`` is given, the flat seabed depth. Also the default vehicle for
        :meth:`initial_state`.
    current:
        Optional extra current field (:class:`~subsearch_env.ocean.Current`) *added* to each
        particle's own mean current (``state.current``, from its episode's
        ``mean_current_ms``). ``None``: the scenario's ``current_file`` if it names one
        (:func:`subsearch_env.oceandata.current_from_scenario`, checked to cover the grid,
        start depth and search time span), else no field.
    seabed:
        A :class:`~subsearch_env.ocean.Seabed` (flat) or
        :class:`~subsearch_env.ocean.BathymetrySeabed`; default
        :meth:`Seabed.from_scenario <subsearch_env.ocean.Seabed.from_scenario>`: the
        scenario's ``bathymetry_file`` if given, else flat at ``scenario.seabed_depth_m``.
    threads:
        Most threads the integrator uses (an attribute, ``model.threads``, settable);
        ``None``: every thread numba has, capped by ``SUBSEARCH_THREADS``
        (:mod:`subsearch_env.threads`). Results do not depend on it.
    """

    def __init__(
        self,
        scenario: Scenario | str,
        current: Current | None = None,
        seabed: Seabed | None = None,
        threads: int | None = None,
    ) -> None:
        self.threads = _threads.check_threads(threads)
        scenario = load_scenario(scenario) if not isinstance(scenario, Scenario) else scenario
        if current is not None and not isinstance(current, Current):
            raise ValueError(
                f"current={current!r}: expected an object with velocity() and "
                "is_uniform (the ocean.Current protocol) or None"
            )
        if seabed is not None and not isinstance(seabed, Seabed):
            raise ValueError(f"seabed={seabed!r}: expected an ocean.Seabed or None")
        self.scenario = scenario
        self.density: DensityProfile = density_profile(scenario)
        self._default_current = current is None
        if current is None:
            current = current_from_scenario(scenario)
        self.current = current
        self._default_seabed = seabed is None
        self.seabed = Seabed.from_scenario(scenario) if seabed is None else seabed
        if self.seabed.max_depth_m > self.density.max_depth_m:
            raise ValueError(
                f"seabed: deepest point {self.seabed.max_depth_m} m is below the "
                f"density table ({self.density.max_depth_m} m)"
            )
        a, b = scenario.perturbation_speed_ms
        self.perturbation_std_ms = math.sqrt((a * a + a * b + b * b) / 6.0)
        """Stationary std of each perturbation component [m/s] (the OU target)."""

    # ------------------------------------------------------------------------------------
    def initial_state(
        self, n: int, rng: np.random.Generator, scenario: Scenario | None = None
    ) -> DriftState:
        """n particles at the scenario's last known position and velocity, t = 0.

        ``scenario`` (default: the model's) supplies the vehicle and its initial condition:
        position, velocity, mass (:func:`~subsearch_env.ocean.resolved_mass_kg`), volume,
        drag, added mass and mean current. Its ocean fields (profile, latitude, longitude,
        perturbation statistics, diffusivity and, for the default seabed, seabed depth) must
        equal the model's. Draws n uniform speeds then n uniform headings from ``rng``.
        A start on or below the seabed starts resting on it.
        """
        if scenario is not None and not isinstance(scenario, Scenario):
            raise ValueError(f"scenario={scenario!r}: expected a Scenario or None")
        return self.initial_states([self.scenario if scenario is None else scenario], n, [rng])

    def initial_states(
        self,
        scenarios: Sequence[Scenario],
        n: int,
        rngs: Sequence[np.random.Generator],
    ) -> DriftState:
        """:meth:`initial_state` for many episodes at once: block i of n particles is
        ``initial_state(n, rngs[i], scenario=scenarios[i])`` (the same values and the same
        draws from ``rngs[i]``, episode after episode), stacked in order.

        The ocean check runs once per batch: every scenario's ocean fields must equal the
        model's (each is compared at the cost of one tuple comparison).
        """
        _check_int("n", n, 1, 10_000_000)
        scenarios, rngs = list(scenarios), list(rngs)
        if not scenarios or len(rngs) != len(scenarios):
            raise ValueError(
                f"scenarios, rngs: expected one generator per scenario and at least one "
                f"scenario, got {len(scenarios)} scenarios and {len(rngs)} generators"
            )
        ocean = operator.attrgetter(*self._ocean_names())
        ref = ocean(self.scenario)
        checked = None
        for s, rng in zip(scenarios, rngs, strict=True):
            if type(rng) is not np.random.Generator:
                _check_rng(rng)
            if s is checked:
                continue
            if not isinstance(s, Scenario):
                raise ValueError(f"scenarios: {s!r} is not a Scenario")
            if s.randomize:
                raise ValueError(
                    "scenario.randomize=True: pass concrete episodes "
                    "(Scenario.sample_episode(rng)), not the randomised template"
                )
            if ocean(s) != ref:
                self._check_same_ocean(s)  # raises, naming the field
            checked = s
        return self._build_states(scenarios, int(n), rngs)

    def _build_states(
        self, scenarios: list[Scenario], n: int, rngs: list[np.random.Generator]
    ) -> DriftState:
        """The stacked initial states of validated concrete scenarios (n particles each).

        Each generator draws exactly what :meth:`initial_state` always drew: n speeds
        (``uniform(a, b, size=n)``), then n headings (``uniform(0, 2 pi, size=n)``): 2n
        doubles, turned into perturbations by :meth:`states_from_rows`.
        """
        uniforms = np.empty((len(scenarios), 2 * n))
        for i, rng in enumerate(rngs):
            rng.random(out=uniforms[i])
        rows = np.array([_vehicle(s) for s in scenarios], dtype=np.float64)
        return self.states_from_rows(rows.reshape(len(scenarios), VEHICLE_COLUMNS), n, uniforms)

    def states_from_rows(
        self, rows: np.ndarray, n: int, uniforms: np.ndarray, out: DriftState | None = None
    ) -> DriftState:
        """The stacked initial states of E episodes given by their vehicle rows.

        rows: (E, 14) :func:`vehicle_rows` of concrete episodes of this model's ocean (not
        checked here); uniforms: (E, 2n) doubles in [0, 1): per episode, the n perturbation
        speeds' then the n headings' (a speed uniform in [a, b] is ``a + (b - a) u``, a
        heading ``2 pi u``: numpy's ``uniform`` to the bit), or (1, 2n): the same for every
        episode (computed once). Each episode's perturbation is computed on its own rows,
        so no value depends on the batch around it.
        ``out``: a state of E n particles (e.g. :meth:`DriftState.rows` of a larger one) to
        write instead of allocating one; it is returned.
        """
        E = rows.shape[0]
        z0 = rows[:, 2].copy()
        bottom = np.asarray(
            self.seabed.depth_at(rows[:, 0].copy(), rows[:, 1].copy()), dtype=np.float64
        ).reshape(E)
        # resolved_mass_kg: mass_kg if set, else (1 + f) rho(z0) V, element by element with
        # the model's density profile (the episodes' own: their ocean fields are equal).
        mass = rows[:, 12]
        derived = np.isnan(mass)
        if derived.any():
            mass = mass.copy()
            mass[derived] = (1.0 + rows[derived, 13]) * self.density(z0[derived]) * rows[derived, 8]
        if np.shape(uniforms) not in ((E, 2 * n), (1, 2 * n)):
            raise ValueError(f"uniforms: expected shape ({E}, {2 * n}) or (1, {2 * n}), got "
                             f"{np.shape(uniforms)}")
        if out is None:
            out = DriftState.empty(E * n)
        elif len(out) != E * n:
            raise ValueError(f"out: expected {E * n} particles, got {len(out)}")
        a, b = self.scenario.perturbation_speed_ms  # every episode's (same ocean)
        _fill_particles(
            rows, bottom, mass, np.ascontiguousarray(uniforms), n, a, b, out.position,
            out.velocity, out.perturbation, out.current, out.mass, out.volume,
            out.added_mass_coefficient, out.drag_area, out.resting.view(np.uint8), out.time_s,
        )
        return out

    def _ocean_names(self) -> tuple[str, ...]:
        names = _OCEAN_FIELDS
        if self._default_seabed:
            names += ("seabed_depth_m", "bathymetry_file")
        if self._default_current:
            names += ("current_file", "loss_of_contact_time")
        return names

    def _check_same_ocean(self, s: Scenario) -> None:
        for name in self._ocean_names():
            if getattr(s, name) != getattr(self.scenario, name):
                raise ValueError(
                    f"scenario.{name}={getattr(s, name)!r} differs from the model's "
                    f"{getattr(self.scenario, name)!r}: build a DriftModel for that ocean"
                )

    @property
    def draws_noise(self) -> bool:
        """Whether advancing a state draws random numbers (an OU perturbation or a
        diffusion): otherwise each particle's path depends on its own state alone."""
        sc = self.scenario
        return sc.perturbation_correlation_s > 0.0 or sc.diffusivity_m2s > 0.0

    # ------------------------------------------------------------------------------------
    def substeps(self, duration_s: float, dt_s: float | None = None) -> list[float]:
        """The sub-step lengths covering ``duration_s``: dt, ..., dt, remainder (0 < r <= dt)."""
        duration_s = _check_float("duration_s", duration_s, 0.0, 1e9)
        dt = (
            self.scenario.drift_dt_s
            if dt_s is None
            else _check_float("dt_s", dt_s, 0.0, 1e6, lo_open=True)
        )
        if duration_s == 0.0:
            return []
        n = max(1, math.ceil(duration_s / dt - 1e-9))
        last = duration_s - (n - 1) * dt
        return [dt] * (n - 1) + [last]

    def advance(
        self,
        state: DriftState,
        duration_s: float,
        rng: np.random.Generator,
        dt_s: float | None = None,
    ) -> DriftState:
        """Integrate ``state`` over ``duration_s`` [s] in place and return it.

        Sub-steps of ``dt_s`` (default ``scenario.drift_dt_s``), the last one shortened so the
        total is exact.
        """
        if not isinstance(state, DriftState):
            raise ValueError(f"state={type(state).__name__}: expected a DriftState")
        _check_rng(rng)
        self._run(state, self.substeps(duration_s, dt_s), rng)
        return state

    # ------------------------------------------------------------------------------------
    def _run(self, st: DriftState, dts: Sequence[float], rng: np.random.Generator) -> None:
        """The kernel: advance ``st`` in place through the sub-steps ``dts``.

        One compiled call per sub-step (:func:`_drift_substep`) on the state's own arrays:
        the perturbation update, the implicit step, the diffusion and the clock in one
        pass; the noise is drawn into per-call buffers just before. A bathymetry seabed is
        checked after each sub-step (with temporaries), a non-uniform current field
        evaluated before it.
        """
        n = len(st)
        if n == 0 or not dts:
            if dts:
                st.time_s += math.fsum(dts)
            return
        resting = st.resting
        if resting[resting.argmin()]:  # (argmin: the first moving particle, if any)
            st.time_s += math.fsum(dts)  # everything rests on the seabed: nothing moves or draws
            return
        n_active = -1  # particles moving at the start of the next sub-step (-1: some)
        sc = self.scenario
        dens = self.density
        tab, dtab = dens.rho_table, dens.drho_table
        inv_dz = 1.0 / dens.dz_m
        i_max = float(tab.size - 1)
        big_k = sc.diffusivity_m2s
        tau = sc.perturbation_correlation_s
        ou = tau > 0.0
        dif = big_k > 0.0
        pos, vel, pert = st.position, st.velocity, st.perturbation  # updated in place
        field = self.current
        fx = fy = 0.0
        values = _NO_FIELD
        if field is not None and field.is_uniform:  # a constant offset of the mean current
            f = field.velocity(pos[:1], st.time_s[:1])
            fx, fy = float(f[0, 0]), float(f[0, 1])
            field = None
        ou_noise = np.empty((2, n)) if ou else _NO_NOISE  # (component, particle)
        dif_noise = np.empty((2, n)) if dif else _NO_NOISE
        e = sd = dsd = 0.0
        flat = self.seabed.is_flat
        # A flat seabed is handled inside the kernel; a bathymetry grid after each sub-step.
        kernel_floor = -self.seabed.depth_m if flat else -math.inf

        # One parallel task's worth of particles runs on the calling thread alone: waking a
        # second thread costs more than it saves. Otherwise the model's ``threads`` (default:
        # :func:`subsearch_env.threads.default_threads`). Results do not depend on it.
        with _threads.limit(1 if n <= _BLOCK * _CHUNK else self.threads):
            for dt in dts:
                if n_active == 0:  # everything rests on the seabed
                    st.time_s += dt
                    continue
                if ou:  # p <- p e + sigma sqrt(1 - e^2) N(0, 1), every particle
                    e = math.exp(-dt / tau)
                    rng.standard_normal(out=ou_noise)
                    sd = self.perturbation_std_ms * math.sqrt(-math.expm1(-2.0 * dt / tau))
                if dif:  # x <- x + sqrt(2 K dt) N(0, 1), particles not resting
                    rng.standard_normal(out=dif_noise)
                    dsd = math.sqrt(2.0 * big_k * dt)
                if field is not None:
                    values = np.ascontiguousarray(
                        field.velocity(pos, st.time_s + dt), dtype=np.float64
                    )
                moving, landed = _drift_substep(
                    pos, vel, pert, st.current, values, field is not None, fx, fy, st.mass,
                    st.volume, st.added_mass_coefficient, st.drag_area, resting, st.time_s, tab,
                    dtab, inv_dz, i_max, dt, kernel_floor, ou_noise, e, sd, ou, dif_noise, dsd,
                    dif,
                )
                if not flat:  # rest where the bathymetry is reached
                    floor_z = -self.seabed.depth_at(pos[:, 0], pos[:, 1])
                    gb = (pos[:, 2] <= floor_z) & ~resting
                    if gb.any():
                        resting |= gb
                        vel[gb] = 0.0
                        pos[gb, 2] = floor_z[gb]
                        landed += int(np.count_nonzero(gb))
                n_active = moving - landed


# ---------------------------------------------------------------------------------------
# one-call simulation
# ---------------------------------------------------------------------------------------
def default_output_times(scenario: Scenario, duration_s: float) -> np.ndarray:
    """0, then the search-interval boundaries t0 + k t_i (eq 6) up to ``duration_s``, and
    ``duration_s`` itself if it is not one of them."""
    k_max = math.floor((duration_s - scenario.t0_s) / scenario.step_s + 1e-9)
    times = [0.0] + [scenario.t0_s + k * scenario.step_s for k in range(k_max + 1)]
    times = [t for t in times if t <= duration_s]
    if times[-1] < duration_s:
        times.append(duration_s)
    return np.array(times)


def simulate(
    scenario: Scenario | str,
    n_particles: int | None = None,
    duration_s: float | None = None,
    seed: int = 0,
    output_times_s: Sequence[float] | np.ndarray | None = None,
    progress: bool = False,
    threads: int | None = None,
) -> Trajectories:
    """Monte Carlo drift of ``n_particles`` vehicles from the scenario's last known position.

    Parameters
    ----------
    scenario:
        A Scenario, preset name or TOML path. A randomised scenario first draws its episode
        (:meth:`Scenario.sample_episode`) from the same generator.
    n_particles:
        Default ``scenario.n_particles``.
    duration_s:
        Simulated time [s]; default the last output time if ``output_times_s`` is given,
        else ``scenario.horizon_s`` (t0 + n t_i).
    seed:
        Seed of the one ``np.random.default_rng(seed)`` every draw comes from: the same seed
        gives bit-identical trajectories, also across processes.
    output_times_s:
        Nondecreasing snapshot times in [0, duration_s]; default
        :func:`default_output_times` (0, t0, t0 + t_i, ..., the end). The sub-steps restart
        at each output time (each interval is covered exactly).
    progress:
        Show a tqdm bar over simulated time.
    threads:
        Most threads the integrator uses; ``None``: every thread numba has, capped by the
        environment variable ``SUBSEARCH_THREADS`` (:mod:`subsearch_env.threads`). The
        trajectories do not depend on it.
    """
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    if not isinstance(seed, (numbers.Integral, np.integer)) or isinstance(seed, bool) or seed < 0:
        raise ValueError(f"seed={seed!r}: expected an integer >= 0")
    if not isinstance(progress, (bool, np.bool_)):
        raise ValueError(f"progress={progress!r}: expected true or false")
    threads = _threads.check_threads(threads)
    n = scenario.n_particles if n_particles is None else n_particles
    _check_int("n_particles", n, 1, 10_000_000)
    if output_times_s is not None:
        times = np.asarray(output_times_s, dtype=float)
        if times.ndim != 1 or times.size == 0 or not np.all(np.isfinite(times)):
            raise ValueError(
                f"output_times_s={output_times_s!r}: expected a non-empty 1-D array of finite times"
            )
        if times[0] < 0.0 or np.any(np.diff(times) < 0.0):
            raise ValueError(f"output_times_s={times.tolist()}: must be >= 0 and nondecreasing")
    if duration_s is None:
        duration_s = float(times[-1]) if output_times_s is not None else scenario.horizon_s
    duration_s = _check_float("duration_s", duration_s, 0.0, 1e9)
    if output_times_s is None:
        times = default_output_times(scenario, duration_s)
    elif times[-1] > duration_s:
        raise ValueError(
            f"output_times_s: last time {times[-1]} exceeds duration_s="
            f"{duration_s}; allowed range [0, duration_s]"
        )

    rng = np.random.default_rng(int(seed))
    episode = scenario.sample_episode(rng)
    model = DriftModel(episode, threads=threads)
    state = model.initial_state(n, rng)
    T = times.size
    pos = np.empty((T, n, 3))
    vel = np.empty((T, n, 3))
    rest = np.empty((T, n), dtype=bool)

    from tqdm.auto import tqdm

    now = 0.0
    chunk = 64  # sub-steps between progress-bar updates (results do not depend on it)
    with tqdm(total=duration_s, unit="s", disable=not progress, desc="drift") as bar:
        for k, t_out in enumerate(times):
            dts = model.substeps(float(t_out) - now)
            for i in range(0, len(dts), chunk):
                model._run(state, dts[i : i + chunk], rng)
                bar.update(math.fsum(dts[i : i + chunk]))
            now = float(t_out)
            pos[k] = state.position
            vel[k] = state.velocity
            rest[k] = state.resting
    return Trajectories(times, pos, vel, rest, episode)


@njit(cache=True, nogil=True)
def _fill_particles(  # pragma: no cover
    rows, bottom, mass, uniforms, n, a, b, pos, vel, pert, cur, m, vol, ca, hcda, resting, time_s
):
    """n particles per episode row (DriftModel.states_from_rows): its start (on the seabed,
    motionless, if at or below ``bottom``), velocity, current, vehicle and mass, and the
    perturbation speed a + (b - a) u and heading 2 pi u' of its uniforms (one row of them
    shared by every episode: the first episode's perturbations copied)."""
    shared = uniforms.shape[0] == 1
    for e in range(rows.shape[0]):
        r = rows[e]
        rest = r[2] <= -bottom[e]
        z = -bottom[e] if rest else r[2]
        for k in range(n):
            i = e * n + k
            if shared and e > 0:
                pert[i, 0], pert[i, 1] = pert[k, 0], pert[k, 1]
            else:
                speed = a + (b - a) * uniforms[e, k]
                heading = uniforms[e, n + k] * _TWO_PI
                pert[i, 0] = speed * np.cos(heading)
                pert[i, 1] = speed * np.sin(heading)
            pos[i, 0], pos[i, 1], pos[i, 2] = r[0], r[1], z
            if rest:
                vel[i, 0], vel[i, 1], vel[i, 2] = 0.0, 0.0, 0.0
            else:
                vel[i, 0], vel[i, 1], vel[i, 2] = r[3], r[4], r[5]
            cur[i, 0], cur[i, 1] = r[6], r[7]
            m[i] = mass[e]
            vol[i] = r[8]
            ca[i] = r[9]
            hcda[i] = 0.5 * r[10] * r[11]
            resting[i] = 1 if rest else 0
            time_s[i] = 0.0


# ---------------------------------------------------------------------------------------
# argument checks
# ---------------------------------------------------------------------------------------
def _check_int(name: str, value, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (numbers.Integral, np.integer)):
        raise ValueError(f"{name}={value!r}: expected an integer in the allowed range [{lo}, {hi}]")
    if not lo <= value <= hi:
        raise ValueError(f"{name}={value!r} is outside the allowed range [{lo}, {hi}]")
    return int(value)


def _check_float(name: str, value, lo: float, hi: float, *, lo_open: bool = False) -> float:
    lb = "(" if lo_open else "["
    if isinstance(value, bool) or not isinstance(value, (numbers.Real, np.floating, np.integer)):
        raise ValueError(
            f"{name}={value!r}: expected a number in the allowed range {lb}{lo}, {hi}]"
        )
    v = float(value)
    ok_lo = v > lo if lo_open else v >= lo
    if not (math.isfinite(v) and ok_lo and v <= hi):
        raise ValueError(f"{name}={value!r} is outside the allowed range {lb}{lo}, {hi}]")
    return v


def _check_rng(rng) -> None:
    if not isinstance(rng, np.random.Generator):
        raise ValueError(
            f"rng={rng!r}: expected a numpy.random.Generator (np.random.default_rng(seed))"
        )


# ---------------------------------------------------------------------------------------
# the compiled integration step
# ---------------------------------------------------------------------------------------
# The particles are taken in blocks of _BLOCK, _CHUNK blocks per parallel task (each task
# owns one scratch buffer). A block's moving particles are copied into structure-of-arrays
# rows of the scratch buffer (all of them at once when none rests, else gathered through an
# index list), and the implicit step runs as a series of short loops over those rows: the
# coefficients, the lower bound, each Newton iteration, the new state. Every loop is
# branch-free and LLVM vectorises it (<4 x double> on AVX2/AVX-512); the short bodies let
# the out-of-order core overlap the long divide/square-root latencies of many particles,
# which one long loop body does not (one fused loop ran 1.5x slower). The results are
# written back to the (n, 3) arrays. A block with every particle resting costs a scan of its
# flags (and its clock and perturbation updates). About 11 ns per moving particle and core
# (AVX-512, 2026-12): ~6 ns of it are the 5 divisions and 4 square roots.
#
# No fast-math and no FMA contraction: vector and scalar (remainder) iterations do the same
# IEEE operations, so a particle's result does not depend on where it falls in a block, the
# block split or the thread count. The kernel needs numba's noalias promise on its array
# arguments (parfor bodies get it when their arrays provably do not alias), which is why
# the bodies avoid bool-typed array reads and ``and``/``or``/``not`` (numba's alias
# analysis then gives up on the whole loop) and index with unsigned integers (no
# negative-index wraparound in the address arithmetic).
_BLOCK = 128
"""Particles per block: a block's scratch rows (13 KiB) and state (15 KiB) stay in the L1
cache between the first and the last loop (256: a few % slower, 512: ~20%)."""

_CHUNK = 8
"""Blocks per parallel task."""

_ROWS = 13
# scratch rows: x, y, z (then the new position), water u, v, relative velocity w (then
# the new velocity), |w_h|^2, c = dt k, beta = dt^2 omega^2, s = |r'|, landed (0/1)
_X, _Y, _Z, _UX, _UY, _WX, _WY, _WZ, _H2, _C, _BETA, _S, _LAND = (
    k * _BLOCK for k in range(_ROWS)
)
_u = np.uint64

_NO_FIELD = np.zeros((1, 2))  # stand-ins for the optional arrays (unused when flagged off)
_NO_NOISE = np.zeros((2, 1))


@njit(cache=True, nogil=True, parallel=True, error_model="numpy")
def _drift_substep(  # pragma: no cover
    pos, vel, pert, cur, field, has_field, fx, fy, mass, volume, ca, hcda, resting, time_s,
    tab, dtab, inv_dz, i_max, dt, floor_z, ou_noise, ou_decay, ou_sd, do_ou, dif_noise,
    dif_sd, do_dif,
):
    """One backward-Euler sub-step of every particle not resting (module docstring), the
    blocks of particles shared among the cores (each update is independent of the others,
    so the result does not depend on the split).

    pos, vel: (n, 3); pert, cur: (n, 2) the particle's perturbation and mean current; mass,
    volume, ca (C_a), hcda (1/2 C_d A): (n,); resting: (n,) bool; time_s: (n,); all C-
    contiguous, updated in place where the state changes. The water velocity is
    (cur + (fx, fy)) + pert, plus field[i] (n, 2) if ``has_field``. tab, dtab: the density
    table rho and its increment per table step (depth = -z). The surface is a lid (z <= 0);
    particles reaching ``floor_z`` (a flat seabed; -inf: none) rest there. If ``do_ou``,
    first pert <- pert ou_decay + ou_sd ou_noise (every particle; noise (2, n)); if
    ``do_dif``, last x, y += dif_sd dif_noise for the particles still moving. time_s += dt
    for every particle. Returns (the number of particles that were moving, the number of
    those that came to rest).
    """
    n = pos.shape[0]
    P3 = pos.reshape(3 * n)
    V3 = vel.reshape(3 * n)
    Q2 = pert.reshape(2 * n)
    C2 = cur.reshape(2 * n)
    F2 = field.reshape(field.size)
    R = resting.view(np.uint8)
    n_blocks = (n + _BLOCK - 1) // _BLOCK
    n_tasks = (n_blocks + _CHUNK - 1) // _CHUNK
    moving = 0
    landed = 0
    for task in prange(n_tasks):
        buf = np.empty(_ROWS * _BLOCK)
        idx = np.empty(_BLOCK, dtype=np.uint64)
        got = 0
        seen = 0
        for b in range(task * _CHUNK, min(task * _CHUNK + _CHUNK, n_blocks)):
            lo = b * _BLOCK
            hi = min(lo + _BLOCK, n)
            if do_ou:  # p <- p e + sigma sqrt(1 - e^2) N(0, 1), every particle
                for i0 in range(lo, hi):
                    i = _u(i0)
                    Q2[_u(2) * i] = Q2[_u(2) * i] * ou_decay + ou_sd * ou_noise[0, i]
                    Q2[_u(2) * i + _u(1)] = (
                        Q2[_u(2) * i + _u(1)] * ou_decay + ou_sd * ou_noise[1, i]
                    )
            for i0 in range(lo, hi):
                time_s[_u(i0)] += dt
            n_rest = 0
            for i0 in range(lo, hi):
                n_rest += R[_u(i0)]
            cnt = hi - lo - n_rest
            seen += cnt
            if cnt == 0:
                continue
            dense = cnt == hi - lo
            if dense:
                if has_field:
                    for j in range(cnt):
                        _water(buf, j, _u(lo + j), C2, Q2, fx, fy)
                        _add_field(buf, j, _u(lo + j), F2)
                else:
                    for j in range(cnt):
                        _water(buf, j, _u(lo + j), C2, Q2, fx, fy)
                for j in range(cnt):
                    _coefficients(buf, j, _u(lo + j), P3, V3, mass, volume, ca, hcda, tab,
                                  dtab, inv_dz, i_max, dt)
            else:  # the moving particles' indices
                k = 0
                for i0 in range(lo, hi):
                    idx[k] = _u(i0)
                    k += 1 - R[_u(i0)]
                for j in range(cnt):
                    _water(buf, j, idx[j], C2, Q2, fx, fy)
                if has_field:
                    for j in range(cnt):
                        _add_field(buf, j, idx[j], F2)
                for j in range(cnt):
                    _coefficients(buf, j, idx[j], P3, V3, mass, volume, ca, hcda, tab, dtab,
                                  inv_dz, i_max, dt)
            for j in range(cnt):
                _lower_bound(buf, j)
            for _ in range(NEWTON_ITERATIONS):
                for j in range(cnt):
                    _newton(buf, j)
            for j in range(cnt):
                _new_state(buf, j, dt, floor_z)
            if dense:
                if do_dif:  # x <- x + sqrt(2 K dt) N(0, 1), particles still moving
                    for j in range(cnt):
                        _diffuse(buf, j, _u(lo + j), dif_noise, dif_sd)
                for j in range(cnt):
                    got += _write(buf, j, _u(lo + j), P3, V3, R)
            else:
                if do_dif:
                    for j in range(cnt):
                        _diffuse(buf, j, idx[j], dif_noise, dif_sd)
                for j in range(cnt):
                    got += _write(buf, j, idx[j], P3, V3, R)
        moving += seen
        landed += got
    return moving, landed


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _water(buf, j, i, C2, Q2, fx, fy):  # pragma: no cover
    """Row j <- the water velocity of particle i (uint64): (cur + (fx, fy)) + pert."""
    i2 = _u(2) * i
    buf[_UX + j] = (C2[i2] + fx) + Q2[i2]
    buf[_UY + j] = (C2[i2 + _u(1)] + fy) + Q2[i2 + _u(1)]


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _add_field(buf, j, i, F2):  # pragma: no cover
    """Row j: add the current field at particle i."""
    i2 = _u(2) * i
    buf[_UX + j] += F2[i2]
    buf[_UY + j] += F2[i2 + _u(1)]


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _coefficients(  # pragma: no cover
    buf, j, i, P3, V3, mass, volume, ca, hcda, tab, dtab, inv_dz, i_max, dt
):
    """Row j <- particle i's position, right-hand side w = r + dt a_z z_hat, |w_h|^2 and
    the coefficients c = dt k, beta = dt^2 omega^2 at its depth."""
    i3 = _u(3) * i
    z = P3[i3 + _u(2)]
    # rho and d rho / d depth by table index arithmetic (f >= 0: truncation is floor)
    f = min(max(-z * inv_dz, 0.0), i_max)
    ib = _u(f)
    f -= float(ib)
    rho = tab[ib] + f * dtab[ib]
    drho = dtab[ib]
    m = mass[i]
    gv = GRAVITY_MS2 * volume[i]
    inv = 1.0 / (m + ca[i] * volume[i] * rho)  # 1 / m_eff
    az = (rho * gv - GRAVITY_MS2 * m) * inv * dt  # dt a_z
    beta = drho * gv * inv * dt * dt * inv_dz
    whx = V3[i3] - buf[_UX + j]
    why = V3[i3 + _u(1)] - buf[_UY + j]
    buf[_X + j] = P3[i3]
    buf[_Y + j] = P3[i3 + _u(1)]
    buf[_Z + j] = z
    buf[_WX + j] = whx
    buf[_WY + j] = why
    buf[_WZ + j] = V3[i3 + _u(2)] + az
    buf[_H2 + j] = whx * whx + why * why
    buf[_C + j] = rho * hcda[i] * inv * dt
    buf[_BETA + j] = beta


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _lower_bound(buf, j):  # pragma: no cover
    """Row j: the Newton start max(s_h, s_z), the exact |r'| for a purely horizontal w
    (s (1 + c s) = |w_h|) and a purely vertical one (s (1 + beta + c s) = |w_z|), where
    s = 2 w / (a + sqrt(a^2 + 4 c w)) solves s (a + c s) = w.

    The larger root is picked before taking it: s_h >= s_z iff q(s_h) >= 0 for q(s) =
    c s^2 + (1 + beta) s - |w_z| (increasing), and q(s_h) = beta s_h - d with d = |w_z| -
    |w_h|; for d > 0 (beta > 0), beta s_h >= d iff s_h >= d / beta iff (s (1 + c s)
    increasing) |w_h| beta^2 >= d (c d + beta), with the mirror case for beta < 0. So one
    square root less than computing both.
    """
    c = buf[_C + j]
    beta = buf[_BETA + j]
    wa = abs(buf[_WZ + j])
    wn = math.sqrt(abs(buf[_H2 + j]))
    d = wa - wn
    lhs = wn * (beta * beta)
    rhs = d * (c * d + beta)
    hsel = ((d <= 0.0) & ((beta >= 0.0) | (lhs <= rhs))) | ((beta > 0.0) & (lhs >= rhs))
    w = wn if hsel else wa
    a = 1.0 if hsel else 1.0 + beta
    buf[_S + j] = 2.0 * (w / (a + math.sqrt(abs(a * a + 4.0 * c * w))))


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _newton(buf, j):  # pragma: no cover
    """Row j: one Newton step on G(s) = s - sqrt(h2 q1^2 + z2 q2^2), q1 = 1/(1 + c s),
    q2 = 1/(1 + beta + c s), written with d1 = 1/q1, d2 = 1/q2 and P = d1 d2 so that it
    costs one division and one square root: with sn = sqrt(h2 d2^2 + z2 d1^2) = P R,

        s <- s - (s P - sn) sn P / (c (h2 d2^3 + z2 d1^3) + sn P^2)

    (R G'(s) = R + c (h2 q1^3 + z2 q2^3), times P^3)."""
    c = buf[_C + j]
    s = buf[_S + j]
    wz = buf[_WZ + j]
    h2 = buf[_H2 + j]
    ct = c * s
    d1 = 1.0 + ct
    d2 = ct + (1.0 + buf[_BETA + j])
    p = d1 * d2
    e1 = h2 * (d2 * d2)
    e2 = (wz * wz) * (d1 * d1)
    sn = math.sqrt(abs(e1 + e2))
    buf[_S + j] = s - (s * p - sn) * sn * p / (c * (e1 * d2 + e2 * d1) + sn * p * p + _TINY)


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _new_state(buf, j, dt, floor_z):  # pragma: no cover
    """Row j: r' = (w_h q1, w_z q2); v' = r' + u_w; x' = x + dt v'; the surface lid and a
    flat seabed (rest there: velocity zero, landed flag 1)."""
    ct = buf[_C + j] * buf[_S + j]
    d1 = 1.0 + ct
    d2 = ct + (1.0 + buf[_BETA + j])
    rp = 1.0 / (d1 * d2)
    q1 = d2 * rp
    q2 = d1 * rp
    vx = buf[_WX + j] * q1 + buf[_UX + j]
    vy = buf[_WY + j] * q1 + buf[_UY + j]
    vz = buf[_WZ + j] * q2
    pz = buf[_Z + j] + dt * vz
    vz = min(vz, 0.0) if pz > 0.0 else vz  # the surface is a lid
    pz = 0.0 if pz > 0.0 else pz
    land = pz <= floor_z  # rest on a flat seabed
    # A particle that lands moves horizontally only until it lands: the fraction of the
    # sub-step spent above the seabed (so a long sub-step does not overshoot the drift).
    z0 = buf[_Z + j]
    frac = min(max((z0 - floor_z) / (z0 - pz), 0.0), 1.0) if land and z0 > pz else 1.0
    buf[_X + j] = buf[_X + j] + frac * (dt * vx)
    buf[_Y + j] = buf[_Y + j] + frac * (dt * vy)
    buf[_Z + j] = floor_z if land else pz
    buf[_WX + j] = 0.0 if land else vx
    buf[_WY + j] = 0.0 if land else vy
    buf[_WZ + j] = 0.0 if land else vz
    buf[_LAND + j] = 1.0 if land else 0.0


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _diffuse(buf, j, i, noise, sd):  # pragma: no cover
    """Row j: x, y += sd noise[:, i] unless the particle just landed."""
    moving = buf[_LAND + j] == 0.0
    x = buf[_X + j]
    y = buf[_Y + j]
    buf[_X + j] = x + sd * noise[0, i] if moving else x
    buf[_Y + j] = y + sd * noise[1, i] if moving else y


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _write(buf, j, i, P3, V3, R):  # pragma: no cover
    """Particle i <- row j (position, velocity, resting flag); 1 if it landed, else 0."""
    i3 = _u(3) * i
    P3[i3] = buf[_X + j]
    P3[i3 + _u(1)] = buf[_Y + j]
    P3[i3 + _u(2)] = buf[_Z + j]
    V3[i3] = buf[_WX + j]
    V3[i3 + _u(1)] = buf[_WY + j]
    V3[i3 + _u(2)] = buf[_WZ + j]
    landed = int(buf[_LAND + j])
    R[i] = landed
    return landed
