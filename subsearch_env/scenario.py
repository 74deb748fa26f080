"""Scenario: every parameter of the model in one validated dataclass.

A :class:`Scenario` is immutable. Build one from a preset name, a TOML file or keyword
arguments; every field is checked in ``__post_init__`` and a bad value raises
``ValueError`` naming the field, the value and the allowed range.

Units are SI (m, s, kg, m/s); the local frame has x east, y north, z up with z = 0 at the
sea surface (depths are negative z), origin at the grid's south-west corner. Time t = 0 is
the loss of contact.

Presets live as TOML files in ``subsearch_env/scenarios/``; ``list_scenarios()`` names them
and ``load_scenario(name_or_path_or_scenario, **overrides)`` builds one. A TOML file holds
the field names of this class as top-level keys, plus an optional ``base = "preset"`` key
that starts from another preset. Unknown keys are errors, never silently ignored.

Ocean data files (``current_file``, ``bathymetry_file``, ``profile_file``) are paths. Relative
paths in a TOML file resolve against that file's directory (for the bundled presets: the
package's ``data/`` directory); in Python they resolve against the working directory. They
are stored absolute and must exist. The local frame's origin (the grid's south-west corner)
is at (``latitude_deg``, ``longitude_deg``); :mod:`subsearch_env.oceandata` reads the files.

Per-episode randomisation (the ``benchmark`` preset): when ``randomize`` is true,
:meth:`Scenario.sample_episode` draws the concrete scenario of one episode from the
``random_*`` ranges: last known position (uniform in a disc of radius
``random_position_radius_m`` around ``initial_position_m``), mean current (speed uniform in
``random_current_speed_ms``, heading uniform), initial horizontal velocity (speed uniform in
``random_initial_speed_ms``, heading uniform) and buoyancy case (mass excess fraction
f uniform in ``random_mass_excess``: m = (1 + f) · rho(z0) · V, so a small f settles near
the start depth and drifts, a large f puts the neutral point below the seabed and sinks).
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import math
import os
import sys
from collections.abc import Mapping
from dataclasses import dataclass, fields
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

BELIEF_MODES = ("poisson", "particle")
GRID_PLACEMENTS = ("fixed", "forecast")
POISSON_FORMS = ("paper", "ensemble")
DETECTION_MODELS = ("definite", "exponential")
PROFILES = ("ionian",)


@dataclass(frozen=True)
class Scenario:
    """All parameters of one search scenario (see the module docstring for units)."""

    name: str = "custom"
    description: str = ""

    # --- grid (eq 1-3) -------------------------------------------------------------------
    grid_shape: tuple[int, int] = (32, 32)
    """Number of cells (nx east, ny north)."""
    cell_size_m: float = 300.0
    """G_s, side of a square cell (paper: about 300 m)."""

    # --- time (eq 5-6) -------------------------------------------------------------------
    t0_s: float = 1200.0
    """t0: time from loss of contact to the first search (paper: 20 min)."""
    step_s: float = 1800.0
    """t_i: duration of one search interval = one environment step (paper: 30 min)."""
    horizon_steps: int = 10
    """n: number of search intervals before the episode is truncated (paper: 10)."""
    drift_dt_s: float = 60.0
    """Integration step of the drift model (implicit drag, stable for any value)."""

    # --- submersible ---------------------------------------------------------------------
    mass_kg: float | None = None
    """Mass m. ``None``: derived from ``mass_excess`` as m = (1 + f) rho(z0) V."""
    mass_excess: float = 0.0
    """f, used when ``mass_kg`` is None: 0 is neutral at the start depth, f > 0 heavier
    (settles deeper, or sinks to the seabed if the neutral point lies below it)."""
    volume_m3: float = 10.1
    """Displaced volume V (default: a Titan-class submersible, about 10 t); neutral where
    rho(z) = m / V."""
    drag_coefficient: float = 1.0
    """C_d of the quadratic drag 0.5 rho C_d A |v_rel| v_rel."""
    frontal_area_m2: float = 10.0
    """Reference area A of the drag law."""
    added_mass_coefficient: float = 0.5
    """C_a: the effective mass is m + C_a rho V (0.5 for a sphere)."""
    initial_position_m: tuple[float, float, float] = (4000.0, 3000.0, -1000.0)
    """Last known position (x, y, z) in the local frame."""
    initial_velocity_ms: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Velocity at loss of contact (u, v, w)."""

    # --- ocean ---------------------------------------------------------------------------
    mean_current_ms: tuple[float, float] = (0.0, 0.0)
    """Uniform mean current (u east, v north)."""
    perturbation_speed_ms: tuple[float, float] = (0.05, 0.30)
    """Per-particle current perturbation: speed uniform in this range, heading uniform."""
    perturbation_correlation_s: float = 0.0
    """0: the perturbation is constant per particle (paper). > 0: it is an
    Ornstein-Uhlenbeck process with this correlation time (same stationary spread)."""
    diffusivity_m2s: float = 0.0
    """Horizontal diffusivity K: random walk with sigma = sqrt(2 K t)."""
    profile: str = "ionian"
    """Temperature/salinity profile giving rho(z) through TEOS-10 (gsw)."""
    latitude_deg: float = 38.0
    """Latitude of the grid origin (gsw needs it for pressure and absolute salinity)."""
    longitude_deg: float = 19.0
    """Longitude of the grid origin."""
    seabed_depth_m: float = 3000.0
    """Depth of a flat seabed (positive metres below the surface); unused by the drift when
    ``bathymetry_file`` is given."""
    current_file: str | None = None
    """Copernicus Marine (CMEMS) NetCDF file with ``uo``/``vo`` (optional depth and time
    axes): the mean current is this field, interpolated at each particle and time, plus the
    uniform ``mean_current_ms`` offset (keep it (0, 0) for the file alone). See
    :mod:`subsearch_env.oceandata` for the frame, the NaN/land and coverage rules."""
    loss_of_contact_time: str | None = None
    """Loss of contact as an ISO 8601 date-time (no zone given: UTC), e.g.
    ``"2024-06-01T06:00:00Z"``: t = 0 in a time-dependent ``current_file``."""
    bathymetry_file: str | None = None
    """GEBCO NetCDF grid (``elevation`` on ``lat``/``lon``, negative below sea level): the
    seabed under each particle (replaces the flat ``seabed_depth_m``)."""
    profile_file: str | None = None
    """Temperature/salinity profile (CSV or CMEMS NetCDF ``thetao``/``so``) giving rho(z)
    through gsw; replaces the named ``profile``."""

    # --- belief --------------------------------------------------------------------------
    n_particles: int = 1000
    """Monte Carlo particles (paper: 1,000); also the particle-filter size."""
    belief_mode: str = "poisson"
    """'poisson': the paper's Poisson grid prior (eq 4-5) with Bayes updates;
    'particle': a particle filter (predict with the drift model, weight by non-detection)."""
    poisson_mp: float = 0.2
    """m_p of eq 5: lambda(t) = m_p + ln(t / t0)."""
    poisson_form: str = "paper"
    """The ring prior of the Poisson belief. ``"paper"``: eq 4-5 as printed (Poisson over
    Manhattan rings with lambda(t), renormalised over the grid, the searched cells'
    survival kept forever). ``"ensemble"``: calibrated by the episode's drift ensemble
    (:mod:`subsearch_env.ensemble`): the fraction of the ensemble in each Euclidean ring
    around the forecast, spread over the whole ring so that the mass off the grid is kept
    as the chance that the target is outside; the survival map relaxes toward the prior
    at the rate at which the ensemble leaves a cell."""
    resample_threshold: float = 0.5
    """Resample the particle filter when ESS / N falls below this fraction."""
    resample_jitter: float = 0.0
    """Bandwidth h of the kernel jitter after each resampling (regularised particle
    filter, Liu & West shrinkage keeping each cloud's mean and variance), as a fraction of
    the cloud's spread in position and current perturbation; 0: plain resampling, whose
    duplicates never separate again when the drift has no noise of its own."""

    # --- detection and equipment ---------------------------------------------------------
    detection_model: str = "definite"
    """'definite' (q = 1, the paper) or 'exponential' (Koopman, q = 1 - exp(-W L / A))."""
    equipment: tuple[str, ...] = ("sk150",)
    """Catalog keys of the deployed platforms; the first one searches."""

    # --- reward weights ------------------------------------------------------------------
    detection_reward: float = 1.0
    """Reward scale for a detection: detection_reward * (1 - detection_decay * elapsed /
    horizon)."""
    detection_decay: float = 1.0
    """How much a detection's reward falls over the search window, in [0, 1]: 1 (the
    default) pays nothing for a find at the horizon, 0 pays every find alike, so that with
    ``cost_weight=0`` the undiscounted return is the success (the objective the planner
    and the evaluation score)."""
    cost_weight: float = 0.02
    """Weight of the per-step equipment cost (eq 11's normalised cost per step): with the
    SK150 (C = 0.173) a 24-step search costs 0.08, against up to 1 for a detection."""

    # --- per-episode randomisation -------------------------------------------------------
    randomize: bool = False
    random_position_radius_m: float = 0.0
    random_current_speed_ms: tuple[float, float] = (0.0, 0.0)
    random_initial_speed_ms: tuple[float, float] = (0.0, 0.0)
    random_mass_excess: tuple[float, float] = (0.0, 0.0)
    random_sonar_distance_m: tuple[float, float] = (0.0, 0.0)
    """Distance of the sonar's start from the last known position (uniform, heading
    uniform, clipped to the grid): the search ship arrives from elsewhere."""

    grid_placement: str = "fixed"
    """Where the search area lies. ``"fixed"``: the local frame as given (the grid's
    south-west corner at the origin). ``"forecast"``: as a search planner places it, each
    episode is translated so that the drift forecast's path over the search window
    [t0, t0 + n t_i] (the centre of its bounding box) lies at the grid's centre; the
    targets, the last known position and the sonar's start move with it (the sonar's
    start is then clipped to the grid). Only for a uniform ocean (no ``current_file`` or
    ``bathymetry_file``), where a translation changes nothing of the drift."""

    # --- searchers -----------------------------------------------------------------------
    sonar_start_m: tuple[float, float] | None = None
    """Where the sonars start (x, y); ``None``: the cell of the last known position."""

    def __post_init__(self) -> None:
        for f in fields(self):
            coerce = _COERCE.get(f.name)
            if coerce is not None:
                object.__setattr__(self, f.name, coerce(f.name, getattr(self, f.name)))
        _validate(self)

    # ------------------------------------------------------------------------------------
    @property
    def extent_m(self) -> tuple[float, float]:
        """Width and height of the grid in metres."""
        return self.grid_shape[0] * self.cell_size_m, self.grid_shape[1] * self.cell_size_m

    @property
    def horizon_s(self) -> float:
        """Time of the end of the last search interval, t0 + n t_i."""
        return self.t0_s + self.horizon_steps * self.step_s

    def replace(self, **overrides: Any) -> Scenario:
        """A copy with some fields changed (validated again)."""
        _check_keys(overrides, "override")
        return dataclasses.replace(self, **overrides)

    def to_dict(self) -> dict[str, Any]:
        """Plain-data view (lists for tuples) suitable for TOML/JSON."""
        out: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if v is not None:
                out[f.name] = list(v) if isinstance(v, tuple) else v
        return out

    def sample_episode(self, rng: np.random.Generator) -> Scenario:
        """The concrete scenario of one episode; identity when ``randomize`` is false.

        Draws :data:`EPISODE_DRAWS` doubles from ``rng`` (nothing when not randomised) and
        returns ``episode(episode_values(u), 0)``."""
        if not self.randomize:
            return self
        return self.episode(self.episode_values(rng.random((1, EPISODE_DRAWS))), 0)

    def episode_values(self, u: np.ndarray) -> EpisodeValues:
        """What E episodes randomise, from their first ``EPISODE_DRAWS`` uniforms (E, 9).

        The draws, in order (each ``uniform(lo, hi)`` as numpy makes it, lo + (hi - lo) u):
        the start's radius (``R sqrt(u)``, uniform in the disc) and bearing, the mean
        current's speed and heading, the initial horizontal speed and heading, the mass
        excess, the sonar's distance and bearing from the start (clipped to the grid).
        A scenario that is not randomised ignores ``u`` (it may have no columns).
        """
        E = u.shape[0]
        x0, y0, z0 = self.initial_position_m
        if not self.randomize:
            sonar = self.sonar_start_m or (x0, y0)
            return EpisodeValues(
                position=np.tile(self.initial_position_m, (E, 1)),
                current=np.tile(self.mean_current_ms, (E, 1)),
                velocity=np.tile(self.initial_velocity_ms, (E, 1)),
                mass_excess=np.full(E, self.mass_excess),
                sonar_start=np.tile(sonar, (E, 1)),
            )
        two_pi = 2.0 * math.pi

        def uniform(col: int, bounds: tuple[float, float]) -> np.ndarray:
            lo, hi = bounds
            return lo + (hi - lo) * u[:, col]

        r = self.random_position_radius_m * np.sqrt(u[:, 0])
        a = two_pi * u[:, 1]
        cs, ch = uniform(2, self.random_current_speed_ms), two_pi * u[:, 3]
        vs, vh = uniform(4, self.random_initial_speed_ms), two_pi * u[:, 5]
        f = uniform(6, self.random_mass_excess)
        ds, dh = uniform(7, self.random_sonar_distance_m), two_pi * u[:, 8]
        x, y = x0 + r * np.cos(a), y0 + r * np.sin(a)
        width, height = self.extent_m
        for i, (v, hi) in enumerate(((x, width), (y, height))):
            bad = ~((v >= 0.0) & (v <= hi))
            if bad.any():
                _in_range(f"initial_position_m[{i}] (sampled)", float(v[bad][0]), 0.0, hi)
        if self.random_sonar_distance_m[1] > 0:
            sonar = np.stack([np.clip(x + ds * np.cos(dh), 0.0, width),
                              np.clip(y + ds * np.sin(dh), 0.0, height)], axis=1)
        else:
            sonar = np.tile(self.sonar_start_m, (E, 1)) if self.sonar_start_m else \
                np.stack([x, y], axis=1)
        return EpisodeValues(
            position=np.stack([x, y, np.full(E, z0)], axis=1),
            current=np.stack([cs * np.cos(ch), cs * np.sin(ch)], axis=1),
            velocity=np.stack([vs * np.cos(vh), vs * np.sin(vh),
                               np.full(E, self.initial_velocity_ms[2])], axis=1),
            mass_excess=f,
            sonar_start=sonar,
        )

    def episode(self, values: EpisodeValues, i: int) -> Scenario:
        """The concrete scenario of episode ``i`` of ``values`` (:meth:`episode_values`)."""
        if not self.randomize:
            return self
        # Every drawn value lies inside ranges validated with this scenario, so the episode
        # skips the full validation (it may run once per episode in a hot path).
        ep = object.__new__(Scenario)
        ep.__dict__.update(self.__dict__)
        ep.__dict__.update(
            randomize=False,
            initial_position_m=tuple(float(v) for v in values.position[i]),
            mean_current_ms=tuple(float(v) for v in values.current[i]),
            initial_velocity_ms=tuple(float(v) for v in values.velocity[i]),
            mass_kg=None,
            mass_excess=float(values.mass_excess[i]),
        )
        if self.random_sonar_distance_m[1] > 0:
            ep.__dict__["sonar_start_m"] = tuple(float(v) for v in values.sonar_start[i])
        return ep


#: Doubles a randomised scenario draws per episode (:meth:`Scenario.episode_values`).
EPISODE_DRAWS = 9


@dataclass(frozen=True)
class EpisodeValues:
    """What the episodes of a scenario randomise, one row per episode (SI units).

    position (E, 3) last known position; current (E, 2) mean current; velocity (E, 3)
    initial velocity; mass_excess (E,); sonar_start (E, 2) where the sonars start.
    """

    position: np.ndarray
    current: np.ndarray
    velocity: np.ndarray
    mass_excess: np.ndarray
    sonar_start: np.ndarray


# ---------------------------------------------------------------------------------------
# coercion and validation
# ---------------------------------------------------------------------------------------
def _as_tuple(length: int, kind: type):
    def coerce(name: str, value: Any) -> tuple:
        if isinstance(value, (str, bytes)) or not hasattr(value, "__len__"):
            raise ValueError(f"{name}={value!r}: expected a sequence of {length} numbers")
        if len(value) != length:
            raise ValueError(f"{name}={value!r}: expected {length} values, got {len(value)}")
        out = []
        for v in value:
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
                raise ValueError(f"{name}={value!r}: {v!r} is not a number")
            if kind is int and float(v) != int(v):
                raise ValueError(f"{name}={value!r}: {v!r} is not an integer")
            out.append(kind(v))
        return tuple(out)

    return coerce


def _as_names(name: str, value: Any) -> tuple[str, ...]:
    if isinstance(value, str):
        value = (value,)
    if not value or not all(isinstance(v, str) for v in value):
        raise ValueError(f"{name}={value!r}: expected a non-empty list of catalog keys")
    return tuple(value)


def _as_number(kind: type):
    def coerce(name: str, value: Any):
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise ValueError(f"{name}={value!r}: expected a number")
        if kind is int and float(value) != int(value):
            raise ValueError(f"{name}={value!r}: expected an integer")
        return kind(value)

    return coerce


def _as_str(name: str, value: Any) -> str:
    if not isinstance(value, str):
        raise ValueError(f"{name}={value!r}: expected a string")
    return value


def _as_bool(name: str, value: Any) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name}={value!r}: expected true or false")
    return bool(value)


def parse_utc(text: str) -> np.datetime64:
    """An ISO 8601 date-time as a naive UTC ``numpy.datetime64`` (no zone given: UTC)."""
    s = text.strip()
    if s[-1:] in ("Z", "z"):
        s = s[:-1] + "+00:00"
    moment = _dt.datetime.fromisoformat(s)
    if moment.tzinfo is not None:
        moment = moment.astimezone(_dt.timezone.utc).replace(tzinfo=None)
    return np.datetime64(moment, "us")


def _as_datetime(name: str, value: Any) -> str:
    if isinstance(value, (_dt.datetime, _dt.date)):
        value = value.isoformat()
    if not isinstance(value, str):
        raise ValueError(f"{name}={value!r}: expected an ISO 8601 date-time string")
    try:
        parse_utc(value)
    except ValueError:
        raise ValueError(
            f"{name}={value!r}: not an ISO 8601 date-time; allowed: e.g. "
            "'2024-06-01T06:00:00Z' (a zone offset or none, meaning UTC)"
        ) from None
    return value


def _as_file(name: str, value: Any) -> str:
    if not isinstance(value, (str, os.PathLike)) or not str(value).strip():
        raise ValueError(f"{name}={value!r}: expected a path to an existing file")
    path = Path(value).expanduser().absolute()
    if not path.is_file():
        raise ValueError(f"{name}={value!r}: no such file ({path})")
    return str(path)


def _optional(coerce):
    def wrapped(name: str, value: Any):
        return None if value is None else coerce(name, value)

    return wrapped


_COERCE = {
    "name": _as_str,
    "description": _as_str,
    "profile": _as_str,
    "belief_mode": _as_str,
    "detection_model": _as_str,
    "grid_placement": _as_str,
    "poisson_form": _as_str,
    "grid_shape": _as_tuple(2, int),
    "initial_position_m": _as_tuple(3, float),
    "initial_velocity_ms": _as_tuple(3, float),
    "mean_current_ms": _as_tuple(2, float),
    "perturbation_speed_ms": _as_tuple(2, float),
    "random_current_speed_ms": _as_tuple(2, float),
    "random_initial_speed_ms": _as_tuple(2, float),
    "random_mass_excess": _as_tuple(2, float),
    "random_sonar_distance_m": _as_tuple(2, float),
    "sonar_start_m": _optional(_as_tuple(2, float)),
    "equipment": _as_names,
    "horizon_steps": _as_number(int),
    "n_particles": _as_number(int),
    "randomize": _as_bool,
    "mass_kg": _optional(_as_number(float)),
    "current_file": _optional(_as_file),
    "bathymetry_file": _optional(_as_file),
    "profile_file": _optional(_as_file),
    "loss_of_contact_time": _optional(_as_datetime),
    **{
        k: _as_number(float)
        for k in (
            "cell_size_m t0_s step_s drift_dt_s mass_excess volume_m3 drag_coefficient "
            "frontal_area_m2 added_mass_coefficient perturbation_correlation_s "
            "diffusivity_m2s latitude_deg longitude_deg seabed_depth_m poisson_mp "
            "resample_threshold resample_jitter detection_reward detection_decay cost_weight "
            "random_position_radius_m"
        ).split()
    },
}


def _in_range(name: str, value: float, lo: float, hi: float, *, lo_open=False, hi_open=False):
    ok_lo = value > lo if lo_open else value >= lo
    ok_hi = value < hi if hi_open else value <= hi
    if not (math.isfinite(value) and ok_lo and ok_hi):
        lb = "(" if lo_open else "["
        rb = ")" if hi_open else "]"
        raise ValueError(f"{name}={value!r} is outside the allowed range {lb}{lo}, {hi}{rb}")


def _choice(name: str, value: str, allowed: tuple[str, ...]):
    if value not in allowed:
        raise ValueError(f"{name}={value!r} is not one of {list(allowed)}")


def _ordered_pair(name: str, pair: tuple[float, float], lo: float, hi: float):
    for v in pair:
        _in_range(name, v, lo, hi)
    if pair[0] > pair[1]:
        raise ValueError(f"{name}={list(pair)}: the lower bound exceeds the upper bound")


_INF = math.inf
MAX_DEPTH_M = 11_000.0
"""Deepest seabed a scenario allows (the density table's depth)."""


def _validate(s: Scenario) -> None:
    for i, n in enumerate(s.grid_shape):
        _in_range(f"grid_shape[{i}]", n, 1, 4096)
    _in_range("cell_size_m", s.cell_size_m, 0.0, 1e6, lo_open=True)
    _in_range("t0_s", s.t0_s, 0.0, 1e7, lo_open=True)
    _in_range("step_s", s.step_s, 0.0, 1e6, lo_open=True)
    _in_range("horizon_steps", s.horizon_steps, 1, 100_000)
    _in_range("drift_dt_s", s.drift_dt_s, 0.0, s.step_s, lo_open=True)
    if s.mass_kg is not None:
        _in_range("mass_kg", s.mass_kg, 0.0, 1e9, lo_open=True)
    _in_range("mass_excess", s.mass_excess, -0.5, 0.5)
    _in_range("volume_m3", s.volume_m3, 0.0, 1e7, lo_open=True)
    _in_range("drag_coefficient", s.drag_coefficient, 0.0, 100.0, lo_open=True)
    _in_range("frontal_area_m2", s.frontal_area_m2, 0.0, 1e6, lo_open=True)
    _in_range("added_mass_coefficient", s.added_mass_coefficient, 0.0, 10.0)
    width, height = s.extent_m
    x, y, z = s.initial_position_m
    _in_range("initial_position_m[0]", x, 0.0, width)
    _in_range("initial_position_m[1]", y, 0.0, height)
    # with a bathymetry file the local seabed is checked by the drift model (a start below
    # it starts resting on it)
    deepest = MAX_DEPTH_M if s.bathymetry_file is not None else s.seabed_depth_m
    _in_range("initial_position_m[2]", z, -deepest, 0.0)
    for i, v in enumerate(s.initial_velocity_ms):
        _in_range(f"initial_velocity_ms[{i}]", v, -20.0, 20.0)
    for i, v in enumerate(s.mean_current_ms):
        _in_range(f"mean_current_ms[{i}]", v, -5.0, 5.0)
    _ordered_pair("perturbation_speed_ms", s.perturbation_speed_ms, 0.0, 5.0)
    _in_range("perturbation_correlation_s", s.perturbation_correlation_s, 0.0, 1e9)
    _in_range("diffusivity_m2s", s.diffusivity_m2s, 0.0, 1e4)
    _choice("profile", s.profile, PROFILES)
    _in_range("latitude_deg", s.latitude_deg, -90.0, 90.0)
    _in_range("longitude_deg", s.longitude_deg, -180.0, 360.0)
    _in_range("seabed_depth_m", s.seabed_depth_m, 0.0, MAX_DEPTH_M, lo_open=True)
    _in_range("n_particles", s.n_particles, 1, 10_000_000)
    _choice("belief_mode", s.belief_mode, BELIEF_MODES)
    _in_range("poisson_mp", s.poisson_mp, 0.0, 100.0, lo_open=True)
    _in_range("resample_threshold", s.resample_threshold, 0.0, 1.0)
    _in_range("resample_jitter", s.resample_jitter, 0.0, 1.0, hi_open=True)
    _choice("detection_model", s.detection_model, DETECTION_MODELS)
    _in_range("detection_reward", s.detection_reward, 0.0, 1e6)
    _in_range("detection_decay", s.detection_decay, 0.0, 1.0)
    _in_range("cost_weight", s.cost_weight, 0.0, 1e6)
    # The disc of sampled last known positions must lie on the grid.
    room = min(x, y, width - x, height - y)
    _in_range("random_position_radius_m", s.random_position_radius_m, 0.0, room)
    _ordered_pair("random_current_speed_ms", s.random_current_speed_ms, 0.0, 5.0)
    _ordered_pair("random_initial_speed_ms", s.random_initial_speed_ms, 0.0, 20.0)
    _ordered_pair("random_mass_excess", s.random_mass_excess, -0.5, 0.5)
    _ordered_pair("random_sonar_distance_m", s.random_sonar_distance_m, 0.0, max(width, height))
    if s.sonar_start_m is not None:
        _in_range("sonar_start_m[0]", s.sonar_start_m[0], 0.0, width)
        _in_range("sonar_start_m[1]", s.sonar_start_m[1], 0.0, height)
    _choice("grid_placement", s.grid_placement, GRID_PLACEMENTS)
    _choice("poisson_form", s.poisson_form, POISSON_FORMS)
    if s.grid_placement == "forecast":
        for name in ("current_file", "bathymetry_file"):
            if getattr(s, name) is not None:
                raise ValueError(
                    f"grid_placement='forecast' with {name}={getattr(s, name)!r}: a placed "
                    "search area needs a uniform ocean (use grid_placement='fixed')"
                )
    _check_equipment(s.equipment)


def _check_equipment(keys: tuple[str, ...]) -> None:
    try:
        from .sensors import load_catalog
    except ImportError:  # sensors module not built yet
        return
    catalog = load_catalog()
    for k in keys:
        if k not in catalog:
            raise ValueError(f"equipment={list(keys)!r}: {k!r} is not one of {sorted(catalog)}")
    if not catalog[keys[0]].sensor:
        searchers = sorted(k for k, e in catalog.items() if e.sensor)
        raise ValueError(f"equipment[0]={keys[0]!r} cannot search; sensors are {searchers}")


_FIELD_NAMES = frozenset(f.name for f in fields(Scenario))


def _check_keys(mapping: Mapping[str, Any], what: str, source: str = "") -> None:
    unknown = sorted(set(mapping) - _FIELD_NAMES)
    if unknown:
        where = f" in {source}" if source else ""
        raise ValueError(
            f"unknown scenario {what}{where}: {unknown}; valid fields are {sorted(_FIELD_NAMES)}"
        )


# ---------------------------------------------------------------------------------------
# presets and TOML
# ---------------------------------------------------------------------------------------
def _preset_dir():
    return resources.files("subsearch_env") / "scenarios"


def list_scenarios() -> list[str]:
    """Names of the bundled presets."""
    names = (p.name for p in _preset_dir().iterdir())
    return sorted(n[: -len(".toml")] for n in names if n.endswith(".toml"))


def _read_toml(path: Path | Any, label: str) -> dict[str, Any]:
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{label}: malformed TOML: {exc}") from None
    except OSError as exc:
        raise ValueError(f"{label}: cannot read scenario file: {exc}") from None


FILE_FIELDS = ("current_file", "bathymetry_file", "profile_file")
"""Scenario fields that hold paths to ocean data files."""


def _data_dir():
    return resources.files("subsearch_env") / "data"


def _from_table(
    table: dict[str, Any], label: str, depth: int = 0, base_dir: Path | Any = None
) -> Scenario:
    table = dict(table)
    base = table.pop("base", None)
    _check_keys(table, "key", label)
    for key in FILE_FIELDS:  # relative paths: against the TOML file's directory
        value = table.get(key)
        if isinstance(value, str) and base_dir is not None:
            p = Path(value).expanduser()
            if not p.is_absolute():
                table[key] = str(Path(str(base_dir)) / p)
    if base is None:
        start = Scenario()
    else:
        if depth > 8:
            raise ValueError(f"{label}: 'base' chain is too deep (a cycle?)")
        start = _load_named(str(base), depth + 1)
    try:
        return dataclasses.replace(start, **table)
    except ValueError as exc:
        raise ValueError(f"{label}: {exc}") from None


def _load_named(name: str, depth: int = 0) -> Scenario:
    path = _preset_dir() / f"{name}.toml"
    if not path.is_file():
        raise ValueError(f"scenario={name!r} is not a preset; presets are {list_scenarios()}")
    label = f"preset {name!r}"
    return _from_table(_read_toml(path, label), label, depth, base_dir=_data_dir())


def load_scenario(scenario: str | Path | Scenario | None = None, **overrides: Any) -> Scenario:
    """Build a scenario from a preset name, a TOML path or a Scenario, plus keyword overrides.

    ``None`` means the RL default, ``"benchmark"``. A string ending in ``.toml`` (or any
    existing path) is read as a file; any other string is a preset name.
    """
    if scenario is None:
        scenario = "benchmark"
    if isinstance(scenario, Scenario):
        base = scenario
    elif isinstance(scenario, Path) or (
        isinstance(scenario, str) and (scenario.endswith(".toml") or Path(scenario).is_file())
    ):
        path = Path(scenario)
        base = _from_table(_read_toml(path, str(path)), str(path), base_dir=path.parent)
    elif isinstance(scenario, str):
        base = _load_named(scenario)
    else:
        raise ValueError(
            f"scenario={scenario!r}: expected a preset name, a path to a TOML file or a Scenario"
        )
    return base.replace(**overrides) if overrides else base
