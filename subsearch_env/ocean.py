"""The ocean the submersible drifts in: density rho(z), seabed and currents.

Frame and units as everywhere in the package (see :mod:`subsearch_env.scenario`): SI, x
east, y north, z up with z = 0 at the sea surface, so depths are negative z; seabed depths
are given as positive metres below the surface.

* :class:`DensityProfile` — in-situ density rho(z) from a temperature/salinity profile
  through TEOS-10 (``gsw``), tabulated once on a fine uniform grid so that evaluating it at
  particle depths is a vectorised table look-up;
  :func:`density_profile` builds (and caches) the one a :class:`Scenario` names.
* :class:`Seabed` (flat) and :class:`BathymetrySeabed` (bilinear on a regular x/y grid).
* :class:`Current` protocol and :class:`UniformCurrent`.
* :func:`resolved_mass_kg` — the vehicle mass a scenario implies.

Real data (Copernicus currents, GEBCO bathymetry, T/S profile files) is read by
:mod:`subsearch_env.oceandata`; :meth:`Seabed.from_scenario` and :func:`density_profile` use
it when the scenario names files. The tabulated models (:class:`DensityProfile`,
:class:`Seabed`, :class:`BathymetrySeabed`, :func:`in_situ_density`,
:data:`MAX_TABLE_DEPTH_M`) are defined there, beside their readers, and importable from
here: this module imports :mod:`~subsearch_env.oceandata`, never the other way round.
"""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING, ClassVar, Protocol, runtime_checkable

import numpy as np

# The tabulated models live with their file readers; they are re-exported here, where the
# rest of the package and user code import them (the dependency runs ocean -> oceandata).
from .oceandata import (
    MAX_TABLE_DEPTH_M,
    BathymetrySeabed,
    DensityProfile,
    Seabed,
    in_situ_density,
    profile_from_scenario,
)

if TYPE_CHECKING:
    from .scenario import Scenario

__all__ = [
    "IONIAN_PROFILE",
    "MAX_TABLE_DEPTH_M",
    "PROFILES",
    "BathymetrySeabed",
    "Current",
    "DensityProfile",
    "Seabed",
    "UniformCurrent",
    "density_profile",
    "in_situ_density",
    "resolved_mass_kg",
]

# ---------------------------------------------------------------------------------------
# temperature / salinity profiles
# ---------------------------------------------------------------------------------------
#: Representative Ionian Sea profile: (depth m, in-situ temperature degC, practical
#: salinity). Written by us, not data: the values are typical of published CTD casts in the
#: central Ionian Sea (annual-mean conditions). Layers: a warm mixed surface layer
#: (~20 degC) over a seasonal thermocline; the fresher Modified Atlantic Water core near
#: 50 m (S ~38.55); Levantine Intermediate Water at 200-600 m (14-15 degC, S ~38.85-38.95);
#: Eastern Mediterranean Deep Water below ~1,500 m (S ~38.72, potential temperature
#: ~13.3-13.2 degC; the in-situ temperature, tabulated here, is 13.6-13.9 degC because of
#: adiabatic heating). Potential density increases monotonically with depth (statically
#: stable). Below the last row, temperature and salinity are held constant.
IONIAN_PROFILE: tuple[tuple[float, float, float], ...] = (
    (0.0, 20.50, 38.70),
    (10.0, 20.30, 38.70),
    (20.0, 19.60, 38.68),
    (30.0, 18.60, 38.62),
    (50.0, 16.80, 38.55),
    (75.0, 15.90, 38.58),
    (100.0, 15.50, 38.68),
    (150.0, 15.10, 38.82),
    (200.0, 14.90, 38.90),
    (300.0, 14.75, 38.95),
    (400.0, 14.55, 38.93),
    (500.0, 14.35, 38.90),
    (600.0, 14.15, 38.86),
    (700.0, 14.00, 38.83),
    (800.0, 13.90, 38.80),
    (1000.0, 13.78, 38.77),
    (1200.0, 13.70, 38.75),
    (1500.0, 13.65, 38.74),
    (2000.0, 13.62, 38.73),
    (2500.0, 13.66, 38.72),
    (3000.0, 13.72, 38.72),
    (3500.0, 13.80, 38.72),
    (4000.0, 13.88, 38.72),
)

PROFILES: dict[str, tuple[tuple[float, float, float], ...]] = {"ionian": IONIAN_PROFILE}
"""Named T/S profiles; the keys are the allowed values of ``Scenario.profile``."""

@functools.lru_cache(maxsize=32)
def _cached_profile(profile: str, latitude_deg: float, longitude_deg: float) -> DensityProfile:
    rows = np.array(PROFILES[profile], dtype=float)
    return DensityProfile(rows[:, 0], rows[:, 1], rows[:, 2], latitude_deg, longitude_deg)


def density_profile(scenario: Scenario) -> DensityProfile:
    """The density profile of ``scenario.profile_file`` if given (see
    :func:`subsearch_env.oceandata.read_profile`), else of the named ``scenario.profile``, at
    its latitude/longitude (cached)."""
    if getattr(scenario, "profile_file", None) is not None:
        return profile_from_scenario(scenario)
    if scenario.profile not in PROFILES:
        raise ValueError(f"profile={scenario.profile!r} is not one of {sorted(PROFILES)}")
    return _cached_profile(scenario.profile, scenario.latitude_deg, scenario.longitude_deg)


def resolved_mass_kg(scenario: Scenario) -> float:
    """Vehicle mass m [kg]: ``scenario.mass_kg`` if set, else (1 + f) rho(z0) V.

    f is ``scenario.mass_excess``, z0 the start depth, V ``scenario.volume_m3``.
    """
    if scenario.mass_kg is not None:
        return float(scenario.mass_kg)
    rho0 = float(density_profile(scenario)(scenario.initial_position_m[2]))
    return (1.0 + scenario.mass_excess) * rho0 * scenario.volume_m3


# ---------------------------------------------------------------------------------------
# currents
# ---------------------------------------------------------------------------------------
@runtime_checkable
class Current(Protocol):
    """A horizontal water-velocity field.

    ``velocity(positions, t)`` takes positions (n, 3) [m] and the time(s) t [s] (a float or
    an (n,) array, seconds since loss of contact) and returns (n, 2) velocities (u east,
    v north) [m/s]. ``is_uniform`` promises the field is the same everywhere and always,
    so the drift kernel evaluates it once per call instead of every sub-step.
    """

    is_uniform: bool

    def velocity(self, positions: np.ndarray, t: float | np.ndarray) -> np.ndarray: ...


class UniformCurrent:
    """The same current (u east, v north) [m/s] everywhere and at all times."""

    is_uniform: ClassVar[bool] = True

    def __init__(self, u: float, v: float) -> None:
        for name, val in (("u", u), ("v", v)):
            if not (np.isfinite(val) and -5.0 <= val <= 5.0):
                raise ValueError(f"{name}={val!r} is outside the allowed range [-5.0, 5.0] m/s")
        self.u, self.v = float(u), float(v)

    def velocity(self, positions: np.ndarray, t: float | np.ndarray) -> np.ndarray:
        out = np.empty((np.shape(positions)[0], 2))
        out[:, 0] = self.u
        out[:, 1] = self.v
        return out

    def __repr__(self) -> str:
        return f"UniformCurrent(u={self.u}, v={self.v})"
