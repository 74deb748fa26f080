"""Detection models and the equipment catalog.

Detection models
----------------
A searcher sweeps one grid cell of area ``A`` (m²) with a sensor of sweep width ``W`` (m),
running a track of length ``L`` (m) inside the cell. The probability ``q`` that the sweep
detects a target that is in the cell is given by one of :data:`DETECTION_MODELS`:

``"definite"``
    ``q = 1``: a swept cell is known to be empty or the target is found. This is the paper's
    assumption (its Bayes update sets a searched cell's probability to zero). It does not
    depend on ``W``, ``L`` or ``A``.

``"exponential"``
    Koopman's random-search law::

        C = W · L / A          (coverage factor, see coverage())
        q = 1 − exp(−C)

    For a full parallel sweep of a square cell of side ``G`` with track spacing ``S`` the
    track length is ``L = G² / S`` (see :func:`full_sweep_track_length`), hence ``C = W / S``
    and ``q = 1 − exp(−W/S)``. With the paper's eq (3) legs of swath ``W`` and overlap ``O_l``
    the spacing is ``S = W·(1 − O_l)``, so ``C = 1/(1 − O_l)``.

All three functions accept scalars or numpy arrays (broadcast together) and return a float for
scalar input, an ``ndarray`` otherwise. Bad arguments raise ``ValueError`` naming the argument,
the offending value and the allowed range.

Equipment catalog
-----------------
:func:`load_catalog` reads a TOML file (default: the packaged ``data/equipment.toml``, the
paper's Table 2) into ``{key: Equipment}``, in file order. The file holds one table per entry::

    [equipment.sk150]
    name = "Tritech SEK SK150 Side Scan Sonar"
    function = "detection"          # "detection" | "rescue"
    purchase_cost_usd = 7000        # C1
    maintenance_cost_usd = 1100     # C2
    detection_range_m = 200         # D
    stability = 0.8                 # S, in [0, 1]
    feasibility = 0.8               # F, in [0, 1]
    printed_cer = 1.438             # optional: the paper's printed CER, display only
    sensor = true                   # can it search cells?
    sweep_width_m = 400.0           # required for sensors, forbidden otherwise
    speed_ms = 2.0                  # required for sensors, forbidden otherwise

Sensors must belong to the ``"detection"`` function. Any problem (invalid TOML, missing or
unknown field, wrong type, negative cost, score outside [0, 1], unknown function, sensor
without sweep width, ...) raises ``ValueError`` naming the file, the entry and the problem.
"""

from __future__ import annotations

import functools
import math
import os
import re
import sys
from dataclasses import dataclass, fields
from importlib import resources
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised only on Python 3.10
    import tomli as tomllib

__all__ = [
    "DETECTION_MODELS",
    "FUNCTIONS",
    "Equipment",
    "coverage",
    "detection_probability",
    "full_sweep_track_length",
    "load_catalog",
]

DETECTION_MODELS: tuple[str, ...] = ("definite", "exponential")
"""Names accepted by :func:`detection_probability`."""

FUNCTIONS: tuple[str, ...] = ("detection", "rescue")
"""Equipment function groups of the paper's Table 2."""

_KEY_RE = re.compile(r"^[a-z0-9][a-z0-9_-]*$")
_PACKAGED_NAME = "subsearch_env/data/equipment.toml"


# --------------------------------------------------------------------------- equipment


@dataclass(frozen=True)
class Equipment:
    """One row of the equipment catalog (paper Table 2, plus our search parameters).

    Attributes:
        key: short identifier, lowercase letters, digits, ``-`` and ``_`` (e.g. ``"sk150"``).
        name: full name as printed in the paper.
        function: ``"detection"`` or ``"rescue"``; economics is computed within a group.
        purchase_cost_usd: C1, US dollars, >= 0.
        maintenance_cost_usd: C2, US dollars, >= 0.
        detection_range_m: D, metres, >= 0 (benefit indicator of eq 13).
        stability: S, score in [0, 1] (benefit indicator).
        feasibility: F, score in [0, 1] (benefit indicator).
        printed_cer: the paper's printed CER (display only; it does not follow from eq 7-13),
            or ``None``.
        sensor: whether the platform can search cells in the environment.
        sweep_width_m: Koopman sweep width W in metres (> 0) for sensors, else ``None``.
        speed_ms: survey speed in m/s (> 0) for sensors, else ``None``.
    """

    key: str
    name: str
    function: str
    purchase_cost_usd: float
    maintenance_cost_usd: float
    detection_range_m: float
    stability: float
    feasibility: float
    printed_cer: float | None = None
    sensor: bool = False
    sweep_width_m: float | None = None
    speed_ms: float | None = None

    def __post_init__(self) -> None:
        for attr in ("key", "name", "function"):
            if not isinstance(getattr(self, attr), str):
                raise ValueError(f"{attr}={getattr(self, attr)!r}: must be a string")
        if not _KEY_RE.match(self.key):
            raise ValueError(
                f"key={self.key!r}: must be lowercase letters, digits, '-' or '_' "
                "(starting with a letter or digit)"
            )
        if not self.name.strip():
            raise ValueError(f"name={self.name!r}: must not be empty")
        if self.function not in FUNCTIONS:
            raise ValueError(f"function={self.function!r}: unknown function, allowed {FUNCTIONS}")
        if not isinstance(self.sensor, bool):
            raise ValueError(f"sensor={self.sensor!r}: must be a boolean (true/false)")

        def number(attr: str, low: float, high: float, low_open: bool = False) -> None:
            value = getattr(self, attr)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"{attr}={value!r}: must be a number")
            lo_ok = value > low if low_open else value >= low
            if not (math.isfinite(value) and lo_ok and value <= high):
                bracket = "(" if low_open else "["
                hi = "inf)" if math.isinf(high) else f"{high:g}]"
                raise ValueError(f"{attr}={value!r}: outside allowed range {bracket}{low:g}, {hi}")
            object.__setattr__(self, attr, float(value))

        number("purchase_cost_usd", 0.0, math.inf)
        number("maintenance_cost_usd", 0.0, math.inf)
        number("detection_range_m", 0.0, math.inf)
        number("stability", 0.0, 1.0)
        number("feasibility", 0.0, 1.0)
        if self.printed_cer is not None:
            number("printed_cer", 0.0, math.inf)

        if self.sensor:
            if self.function != "detection":
                raise ValueError(
                    f"sensor=true with function={self.function!r}: only 'detection' "
                    "equipment can be a sensor"
                )
            for attr in ("sweep_width_m", "speed_ms"):
                if getattr(self, attr) is None:
                    raise ValueError(f"sensor=true but {attr} is missing: sensors need it")
                number(attr, 0.0, math.inf, low_open=True)
        else:
            for attr in ("sweep_width_m", "speed_ms"):
                if getattr(self, attr) is not None:
                    raise ValueError(
                        f"{attr}={getattr(self, attr)!r} given but sensor=false: only sensors "
                        "have a sweep width and survey speed"
                    )

    @property
    def total_cost_usd(self) -> float:
        """C_total = C1 + C2 (eq 11), US dollars."""
        return self.purchase_cost_usd + self.maintenance_cost_usd

    def detection_probability(
        self, model: str, track_length_m: ArrayLike, cell_area_m2: ArrayLike
    ) -> float | NDArray[np.float64]:
        """Per-sweep detection probability of this sensor; see :func:`detection_probability`.

        Raises:
            ValueError: if this equipment is not a sensor, or on bad arguments.
        """
        if not self.sensor or self.sweep_width_m is None:
            raise ValueError(f"equipment {self.key!r} is not a sensor and cannot search")
        return detection_probability(model, self.sweep_width_m, track_length_m, cell_area_m2)


_REQUIRED = (
    "name",
    "function",
    "purchase_cost_usd",
    "maintenance_cost_usd",
    "detection_range_m",
    "stability",
    "feasibility",
    "sensor",
)
_ALLOWED = frozenset(f.name for f in fields(Equipment)) - {"key"}


def _entry_from_table(key: str, table: Any) -> Equipment:
    if not isinstance(table, dict):
        raise ValueError(f"must be a table ([equipment.{key}]), got {type(table).__name__}")
    missing = [name for name in _REQUIRED if name not in table]
    if missing:
        raise ValueError(f"missing field(s) {', '.join(missing)}")
    unknown = sorted(set(table) - _ALLOWED)
    if unknown:
        raise ValueError(f"unknown field(s) {', '.join(unknown)}; allowed {sorted(_ALLOWED)}")
    return Equipment(key=key, **table)


def load_catalog(path: str | os.PathLike[str] | None = None) -> dict[str, Equipment]:
    """Load an equipment catalog from TOML.

    Args:
        path: a TOML file; ``None`` loads the packaged catalog (the paper's Table 2).

    Returns:
        ``{key: Equipment}`` in file order.

    Raises:
        FileNotFoundError: if ``path`` does not exist.
        ValueError: if the file is not valid TOML or any entry is invalid; the message names
            the file, the entry and the problem.
    """
    if path is None:
        return dict(_packaged_catalog())  # parsed once: scenarios validate against it often
    label = os.fspath(path)
    with open(path, "rb") as fh:
        raw = fh.read()
    return _parse_catalog(raw, label)


@functools.lru_cache(maxsize=1)
def _packaged_catalog() -> dict[str, Equipment]:
    resource = resources.files("subsearch_env").joinpath("data").joinpath("equipment.toml")
    return _parse_catalog(resource.read_bytes(), _PACKAGED_NAME)


def _parse_catalog(raw: bytes, label: str) -> dict[str, Equipment]:
    try:
        doc = tomllib.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ValueError(f"{label}: invalid TOML: {exc}") from exc

    unknown_top = sorted(set(doc) - {"equipment"})
    if unknown_top:
        raise ValueError(
            f"{label}: unknown top-level key(s) {', '.join(unknown_top)}; "
            "expected only [equipment.<key>] tables"
        )
    entries = doc.get("equipment")
    if not isinstance(entries, dict) or not entries:
        raise ValueError(f"{label}: no equipment: expected at least one [equipment.<key>] table")

    catalog: dict[str, Equipment] = {}
    for key, table in entries.items():
        try:
            catalog[key] = _entry_from_table(key, table)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{label}: equipment {key!r}: {exc}") from exc
    return catalog


# --------------------------------------------------------------------------- detection


def _checked(name: str, value: ArrayLike, *, positive: bool) -> NDArray[np.float64]:
    """``value`` as a float array, finite and >= 0 (or > 0); else ValueError naming it."""
    allowed = "(0, inf)" if positive else "[0, inf)"
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}={value!r}: must be a number or numeric array") from exc
    bad = ~np.isfinite(arr) | ((arr <= 0) if positive else (arr < 0))
    if np.any(bad):
        first = float(arr[bad].flat[0])
        where = "" if arr.ndim == 0 else f" (an element of an array of shape {arr.shape})"
        raise ValueError(f"{name}={first!r}{where}: outside allowed range {allowed}")
    return arr


def _out(arr: NDArray[np.float64]) -> float | NDArray[np.float64]:
    return float(arr) if arr.ndim == 0 else arr


def coverage(
    sweep_width_m: ArrayLike, track_length_m: ArrayLike, cell_area_m2: ArrayLike
) -> float | NDArray[np.float64]:
    """Koopman coverage factor ``C = W·L/A`` (dimensionless, may exceed 1).

    Args:
        sweep_width_m: W, metres, >= 0.
        track_length_m: L, metres of track inside the cell, >= 0.
        cell_area_m2: A, square metres, > 0.
    """
    w = _checked("sweep_width_m", sweep_width_m, positive=False)
    length = _checked("track_length_m", track_length_m, positive=False)
    area = _checked("cell_area_m2", cell_area_m2, positive=True)
    return _out(np.asarray(w * length / area, dtype=np.float64))


def detection_probability(
    model: str,
    sweep_width_m: ArrayLike,
    track_length_m: ArrayLike,
    cell_area_m2: ArrayLike,
) -> float | NDArray[np.float64]:
    """Probability that one sweep of a cell detects a target that is in it.

    Args:
        model: one of :data:`DETECTION_MODELS`: ``"definite"`` (q = 1, the paper) or
            ``"exponential"`` (Koopman, q = 1 − exp(−W·L/A)).
        sweep_width_m: W, metres, >= 0.
        track_length_m: L, metres of track inside the cell, >= 0.
        cell_area_m2: A, square metres, > 0.

    Returns:
        q in [0, 1], a float for scalar inputs or an array of the broadcast shape.
        The arguments are validated for both models, though ``"definite"`` ignores them.
    """
    if model not in DETECTION_MODELS:
        raise ValueError(f"model={model!r}: unknown detection model, allowed {DETECTION_MODELS}")
    c = np.asarray(coverage(sweep_width_m, track_length_m, cell_area_m2), dtype=np.float64)
    q = np.ones_like(c) if model == "definite" else -np.expm1(-c)
    return _out(q)


def full_sweep_track_length(
    cell_size_m: ArrayLike, track_spacing_m: ArrayLike
) -> float | NDArray[np.float64]:
    """Track length ``L = G²/S`` of a parallel sweep of a square cell of side G, spacing S.

    The cell is covered by ``G/S`` legs of length ``G`` (not rounded to an integer: the ideal
    sweep), so the coverage factor is ``W·L/G² = W/S``.

    Args:
        cell_size_m: G, side of the square cell in metres, > 0.
        track_spacing_m: S, distance between adjacent legs in metres, > 0.
    """
    g = _checked("cell_size_m", cell_size_m, positive=True)
    s = _checked("track_spacing_m", track_spacing_m, positive=True)
    return _out(np.asarray(g * g / s, dtype=np.float64))
