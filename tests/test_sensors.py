"""Tests for subsearch_env.sensors: the equipment catalog and the detection models."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from subsearch_env.sensors import (
    DETECTION_MODELS,
    Equipment,
    coverage,
    detection_probability,
    full_sweep_track_length,
    load_catalog,
)

# Table 2 of the paper, typed in independently of the TOML file:
# key: (name, function, C1, C2, D, S, F, printed CER)
TABLE_2 = {
    "sk150": ("Tritech SEK SK150 Side Scan Sonar", "detection", 7000, 1100, 200, 0.8, 0.8, 1.438),
    "fifish-v6": (
        "FIFISH PRO V6 PLUS Underwater Exploration Drone",
        "detection",
        6000,
        1600,
        150,
        0.8,
        0.8,
        1.429,
    ),
    "remus": ("REMUS Underwater Machines", "detection", 15000, 3000, 150, 0.9, 1.0, 0.743),
    "bluecomm-200": (
        "BlueComm 200 underwater communications equipment",
        "detection",
        11500,
        1580,
        100,
        0.7,
        0.8,
        0.804,
    ),
    "deep-diving-boat": (
        "deep-diving survival boat",
        "rescue",
        500000,
        19200,
        1000,
        0.8,
        0.8,
        2.367,
    ),
    "divers": ("Underwater rescue by divers", "rescue", 6000, 1600, 150, 0.7, 0.6, 1.555),
    "zodiac-srmn600": (
        "Zodiac Milpro SRMN 600 lifeboat",
        "rescue",
        15000,
        3000,
        150,
        0.7,
        0.9,
        0.873,
    ),
}

VALID_ENTRY = """\
[equipment.sonar]
name = "A side-scan sonar"
function = "detection"
purchase_cost_usd = 7000
maintenance_cost_usd = 1100
detection_range_m = 200
stability = 0.8
feasibility = 0.8
sensor = true
sweep_width_m = 400.0
speed_ms = 2.0
"""


# --------------------------------------------------------------------------- catalog


def test_packaged_catalog_is_table_2() -> None:
    catalog = load_catalog()
    assert list(catalog) == list(TABLE_2)
    for key, (name, function, c1, c2, d, s, f, cer) in TABLE_2.items():
        eq = catalog[key]
        assert eq.key == key
        assert eq.name == name
        assert eq.function == function
        assert (eq.purchase_cost_usd, eq.maintenance_cost_usd) == (c1, c2)
        assert (eq.detection_range_m, eq.stability, eq.feasibility) == (d, s, f)
        assert eq.printed_cer == cer
        assert eq.total_cost_usd == c1 + c2


def test_packaged_catalog_sensors() -> None:
    catalog = load_catalog()
    sensors = {k for k, eq in catalog.items() if eq.sensor}
    assert sensors == {"sk150", "fifish-v6", "remus"}
    for eq in catalog.values():
        if eq.sensor:
            assert eq.sweep_width_m is not None and eq.sweep_width_m > 0
            assert eq.speed_ms is not None and eq.speed_ms > 0
        else:
            assert eq.sweep_width_m is None and eq.speed_ms is None
    # documented assumption: side-scan swath 2R with R = D
    for key in ("sk150", "remus"):
        assert catalog[key].sweep_width_m == 2 * catalog[key].detection_range_m


def test_equipment_validates_on_construction() -> None:
    kwargs = dict(
        key="x",
        name="X",
        function="rescue",
        purchase_cost_usd=1,
        maintenance_cost_usd=2,
        detection_range_m=3,
        stability=0.5,
        feasibility=0.5,
    )
    eq = Equipment(**kwargs)
    assert eq.total_cost_usd == 3.0 and eq.sensor is False and eq.printed_cer is None
    with pytest.raises(ValueError, match=r"stability=2: outside allowed range \[0, 1\]"):
        Equipment(**{**kwargs, "stability": 2})
    with pytest.raises(ValueError, match="sweep_width_m is missing"):
        Equipment(**{**kwargs, "function": "detection", "sensor": True, "speed_ms": 1.0})


def test_equipment_is_frozen() -> None:
    eq = load_catalog()["sk150"]
    with pytest.raises(dataclasses.FrozenInstanceError):
        eq.stability = 0.1  # type: ignore[misc]


def test_load_catalog_from_path(tmp_path: Path) -> None:
    path = tmp_path / "mine.toml"
    path.write_text(VALID_ENTRY)
    for arg in (path, str(path)):
        catalog = load_catalog(arg)
        assert list(catalog) == ["sonar"]
        eq = catalog["sonar"]
        assert eq.printed_cer is None
        assert isinstance(eq.purchase_cost_usd, float) and eq.purchase_cost_usd == 7000.0
        assert eq.sweep_width_m == 400.0


def test_load_catalog_missing_file(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError):
        load_catalog(tmp_path / "absent.toml")


def _replace(text: str, old: str, new: str) -> str:
    assert old in text, old
    return text.replace(old, new)


MALFORMED = {
    "syntax": ("[equipment.sonar\nname = 1\n", ["invalid TOML"]),
    "missing-field": (
        _replace(VALID_ENTRY, "stability = 0.8\n", ""),
        ["'sonar'", "missing field", "stability"],
    ),
    "wrong-type": (
        _replace(VALID_ENTRY, "purchase_cost_usd = 7000", 'purchase_cost_usd = "7000"'),
        ["'sonar'", "purchase_cost_usd", "must be a number"],
    ),
    "bool-as-number": (
        _replace(VALID_ENTRY, "feasibility = 0.8", "feasibility = true"),
        ["feasibility", "must be a number"],
    ),
    "negative-cost": (
        _replace(VALID_ENTRY, "maintenance_cost_usd = 1100", "maintenance_cost_usd = -1"),
        ["maintenance_cost_usd=-1", "outside allowed range [0, inf)"],
    ),
    "nan-cost": (
        _replace(VALID_ENTRY, "purchase_cost_usd = 7000", "purchase_cost_usd = nan"),
        ["purchase_cost_usd=nan", "outside allowed range"],
    ),
    "stability-above-1": (
        _replace(VALID_ENTRY, "stability = 0.8", "stability = 1.5"),
        ["stability=1.5", "[0, 1]"],
    ),
    "feasibility-negative": (
        _replace(VALID_ENTRY, "feasibility = 0.8", "feasibility = -0.1"),
        ["feasibility=-0.1", "[0, 1]"],
    ),
    "unknown-function": (
        _replace(VALID_ENTRY, 'function = "detection"', 'function = "salvage"'),
        ["function='salvage'", "unknown function"],
    ),
    "sensor-without-sweep-width": (
        _replace(VALID_ENTRY, "sweep_width_m = 400.0\n", ""),
        ["'sonar'", "sweep_width_m is missing"],
    ),
    "sensor-without-speed": (
        _replace(VALID_ENTRY, "speed_ms = 2.0\n", ""),
        ["speed_ms is missing"],
    ),
    "sensor-zero-sweep-width": (
        _replace(VALID_ENTRY, "sweep_width_m = 400.0", "sweep_width_m = 0.0"),
        ["sweep_width_m=0.0", "(0, inf)"],
    ),
    "non-sensor-with-sweep-width": (
        _replace(VALID_ENTRY, "sensor = true", "sensor = false"),
        ["sweep_width_m=400.0", "sensor=false"],
    ),
    "rescue-sensor": (
        _replace(VALID_ENTRY, 'function = "detection"', 'function = "rescue"'),
        ["sensor=true", "only 'detection'"],
    ),
    "sensor-not-bool": (
        _replace(VALID_ENTRY, "sensor = true", 'sensor = "yes"'),
        ["sensor='yes'", "boolean"],
    ),
    "unknown-field": (
        _replace(VALID_ENTRY, "stability = 0.8", "stability = 0.8\nstabilty = 0.8"),
        ["unknown field", "stabilty"],
    ),
    "bad-key": (
        _replace(VALID_ENTRY, "[equipment.sonar]", '[equipment."Side Scan"]'),
        ["key='Side Scan'", "lowercase"],
    ),
    "entry-not-table": ("[equipment]\nsonar = 3\n", ["'sonar'", "must be a table"]),
    "no-equipment": ("title = 'x'\n", ["unknown top-level key", "title"]),
    "empty": ("", ["no equipment"]),
}


@pytest.mark.parametrize("case", list(MALFORMED))
def test_malformed_catalog_names_file_and_problem(tmp_path: Path, case: str) -> None:
    text, expected = MALFORMED[case]
    path = tmp_path / f"{case}.toml"
    path.write_text(text)
    with pytest.raises(ValueError) as info:
        load_catalog(path)
    message = str(info.value)
    assert str(path) in message
    for fragment in expected:
        assert fragment in message, f"{fragment!r} not in {message!r}"


def test_valid_entry_template_loads(tmp_path: Path) -> None:
    # guards the malformed cases above: each differs from a file that loads
    path = tmp_path / "ok.toml"
    path.write_text(VALID_ENTRY)
    assert load_catalog(path)["sonar"].sensor is True


def test_equipment_detection_probability() -> None:
    catalog = load_catalog()
    sk = catalog["sk150"]
    assert sk.detection_probability("exponential", 100.0, 1e5) == pytest.approx(
        1 - math.exp(-400.0 * 100.0 / 1e5)
    )
    with pytest.raises(ValueError, match="bluecomm-200.*not a sensor"):
        catalog["bluecomm-200"].detection_probability("definite", 1.0, 1.0)


# --------------------------------------------------------------------------- detection


def test_detection_models_names() -> None:
    assert DETECTION_MODELS == ("definite", "exponential")


@pytest.mark.parametrize(
    ("w", "length", "area"), [(10.0, 100.0, 1000.0), (400.0, 300.0, 90000.0), (0.0, 5.0, 1.0)]
)
def test_definite_is_one(w: float, length: float, area: float) -> None:
    q = detection_probability("definite", w, length, area)
    assert isinstance(q, float)
    assert q == 1.0


@pytest.mark.parametrize(
    ("w", "length", "area"),
    [(10.0, 100.0, 1000.0), (400.0, 300.0, 90000.0), (20.0, 4500.0, 90000.0), (3.0, 0.0, 7.0)],
)
def test_exponential_is_koopman(w: float, length: float, area: float) -> None:
    q = detection_probability("exponential", w, length, area)
    assert isinstance(q, float)
    assert q == pytest.approx(1.0 - math.exp(-w * length / area), rel=1e-12, abs=1e-15)
    assert coverage(w, length, area) == pytest.approx(w * length / area, rel=1e-12)


def test_exponential_known_value() -> None:
    # C = 1 exactly: q = 1 - 1/e
    assert detection_probability("exponential", 10, 100, 1000) == pytest.approx(0.6321205588)
    assert detection_probability("exponential", 0, 100, 1000) == 0.0


def test_vectorised_matches_scalar() -> None:
    rng = np.random.default_rng(0)
    w = rng.uniform(0, 50, size=(4, 1))
    length = rng.uniform(0, 2000, size=(1, 5))
    area = 90000.0
    q = detection_probability("exponential", w, length, area)
    assert isinstance(q, np.ndarray) and q.shape == (4, 5)
    for i in range(4):
        for j in range(5):
            expected = 1.0 - math.exp(-w[i, 0] * length[0, j] / area)
            assert q[i, j] == pytest.approx(expected, rel=1e-12)
    assert np.all((q >= 0) & (q < 1))
    ones = detection_probability("definite", w, length, area)
    assert isinstance(ones, np.ndarray) and ones.shape == (4, 5) and np.all(ones == 1.0)
    c = coverage(w, length, area)
    assert isinstance(c, np.ndarray) and c.shape == (4, 5)


def test_exponential_increases_with_track_length() -> None:
    q = detection_probability("exponential", 20.0, np.linspace(0, 10000, 50), 90000.0)
    assert np.all(np.diff(q) > 0)


@pytest.mark.parametrize(
    ("cell", "spacing", "w"),
    [(300.0, 50.0, 20.0), (300.0, 20.0, 20.0), (100.0, 7.0, 30.0), (1000.0, 400.0, 400.0)],
)
def test_full_parallel_sweep(cell: float, spacing: float, w: float) -> None:
    length = full_sweep_track_length(cell, spacing)
    assert length == pytest.approx(cell * cell / spacing, rel=1e-12)
    q = detection_probability("exponential", w, length, cell * cell)
    assert q == pytest.approx(1.0 - math.exp(-w / spacing), rel=1e-12)
    assert detection_probability("definite", w, length, cell * cell) == 1.0


def test_full_sweep_track_length_value() -> None:
    assert full_sweep_track_length(300, 50) == pytest.approx(1800.0)  # 6 legs of 300 m
    arr = full_sweep_track_length(np.array([100.0, 200.0]), 10.0)
    assert isinstance(arr, np.ndarray)
    np.testing.assert_allclose(arr, [1000.0, 4000.0])


@pytest.mark.parametrize(
    ("args", "fragments"),
    [
        (("poisson", 1.0, 1.0, 1.0), ["model='poisson'", "definite", "exponential"]),
        (("exponential", -1.0, 1.0, 1.0), ["sweep_width_m=-1.0", "[0, inf)"]),
        (("exponential", 1.0, -5.0, 1.0), ["track_length_m=-5.0", "[0, inf)"]),
        (("exponential", 1.0, 1.0, 0.0), ["cell_area_m2=0.0", "(0, inf)"]),
        (("exponential", 1.0, math.nan, 1.0), ["track_length_m=nan"]),
        (("exponential", math.inf, 1.0, 1.0), ["sweep_width_m=inf"]),
        (("definite", 1.0, 1.0, -2.0), ["cell_area_m2=-2.0", "(0, inf)"]),
        (("exponential", "wide", 1.0, 1.0), ["sweep_width_m='wide'", "number"]),
        (("exponential", [1.0, -3.0], 1.0, 1.0), ["sweep_width_m=-3.0", "shape (2,)"]),
    ],
)
def test_detection_probability_bad_arguments(args: tuple, fragments: list[str]) -> None:
    with pytest.raises(ValueError) as info:
        detection_probability(*args)
    for fragment in fragments:
        assert fragment in str(info.value), f"{fragment!r} not in {info.value}"


@pytest.mark.parametrize(
    ("args", "fragment"),
    [((0.0, 10.0), "cell_size_m=0.0"), ((100.0, -1.0), "track_spacing_m=-1.0")],
)
def test_full_sweep_track_length_bad_arguments(args: tuple, fragment: str) -> None:
    with pytest.raises(ValueError) as info:
        full_sweep_track_length(*args)
    assert fragment in str(info.value) and "(0, inf)" in str(info.value)
