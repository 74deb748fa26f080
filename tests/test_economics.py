"""Tests for subsearch_env.economics (paper eq 7-13).

The reference numbers are computed inside this file with plain Python loops and ``math``,
straight from Table 2 as typed in here, without calling the module under test. The paper's
printed CER column is displayed (test_print_table; run ``pytest -s`` to see it) but never
asserted: it does not follow from the paper's own formulas.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from subsearch_env.economics import (
    BENEFIT_INDICATORS,
    CostBenefit,
    cost_benefit,
    economics_table,
    entropy_weights,
)
from subsearch_env.sensors import Equipment, load_catalog

# Table 2: key -> (C1, C2, D, S, F), by function group, in the paper's order.
GROUPS = {
    "detection": {
        "sk150": (7000, 1100, 200, 0.8, 0.8),
        "fifish-v6": (6000, 1600, 150, 0.8, 0.8),
        "remus": (15000, 3000, 150, 0.9, 1.0),
        "bluecomm-200": (11500, 1580, 100, 0.7, 0.8),
    },
    "rescue": {
        "deep-diving-boat": (500000, 19200, 1000, 0.8, 0.8),
        "divers": (6000, 1600, 150, 0.7, 0.6),
        "zodiac-srmn600": (15000, 3000, 150, 0.7, 0.9),
    },
}


def reference(rows: list[list[float]], costs: list[float]) -> tuple[list, list, list, list]:
    """Eq 7-12 with loops: returns (W_j, E_i, C_i, CER_i)."""
    n, m = len(rows), len(rows[0])
    weights_num = []
    p = [[0.0] * m for _ in range(n)]
    for j in range(m):
        norm = math.sqrt(sum(rows[i][j] ** 2 for i in range(n)))  # eq 7
        z = [rows[i][j] / norm for i in range(n)]
        total = sum(z)
        for i in range(n):
            p[i][j] = z[i] / total  # eq 8
        h = sum(p[i][j] * math.log(p[i][j]) for i in range(n) if p[i][j] > 0)
        e = -h / math.log(n)  # eq 9
        weights_num.append(1.0 - e)
    weights = [d / sum(weights_num) for d in weights_num]  # eq 10
    benefit = [sum(weights[j] * p[i][j] for j in range(m)) for i in range(n)]  # eq 11/13
    cost = [c / sum(costs) for c in costs]  # eq 11
    cer = [b / c for b, c in zip(benefit, cost, strict=True)]  # eq 12
    return weights, benefit, cost, cer


def reference_group(function: str) -> tuple[list, list, list, list]:
    rows = [[d, s, f] for (_, _, d, s, f) in GROUPS[function].values()]
    costs = [c1 + c2 for (c1, c2, _, _, _) in GROUPS[function].values()]
    return reference(rows, costs)


@pytest.mark.parametrize("function", ["detection", "rescue"])
def test_cost_benefit_matches_independent_computation(function: str) -> None:
    _, benefit, cost, cer = reference_group(function)
    results = cost_benefit(load_catalog(), function)
    assert [r.key for r in results] == list(GROUPS[function])
    for i, r in enumerate(results):
        assert isinstance(r, CostBenefit)
        assert r.function == function
        assert r.benefit == pytest.approx(benefit[i], rel=1e-12)
        assert r.cost == pytest.approx(cost[i], rel=1e-12)
        assert r.cer == pytest.approx(cer[i], rel=1e-12)


def test_detection_group_values_quoted_in_design() -> None:
    # DESIGN.md quotes these formula values; the independent computation must give them
    # and so must the module.
    quoted = {"sk150": 1.80, "fifish-v6": 1.53, "remus": 0.67, "bluecomm-200": 0.65}
    _, _, _, cer = reference_group("detection")
    assert [round(c, 2) for c in cer] == list(quoted.values())
    got = {r.key: round(r.cer, 2) for r in cost_benefit(None, "detection")}
    assert got == quoted


def test_rescue_ranking_by_formulas() -> None:
    results = cost_benefit(None, "rescue")
    ranked = [r.key for r in sorted(results, key=lambda r: r.cer, reverse=True)]
    assert ranked == ["divers", "zodiac-srmn600", "deep-diving-boat"]


@pytest.mark.parametrize("function", ["detection", "rescue"])
def test_entropy_weights_match_independent_computation(function: str) -> None:
    weights_ref, _, _, _ = reference_group(function)
    x = [[d, s, f] for (_, _, d, s, f) in GROUPS[function].values()]
    weights, p, e = entropy_weights(x)
    np.testing.assert_allclose(weights, weights_ref, rtol=1e-12)
    assert weights.sum() == pytest.approx(1.0)
    assert p.shape == (len(x), 3)
    np.testing.assert_allclose(p.sum(axis=0), 1.0)
    assert np.all((e >= 0) & (e <= 1))
    np.testing.assert_allclose(1 - e, np.array(weights_ref) * (1 - e).sum(), rtol=1e-12)


def test_entropy_weights_random_matrix_matches_loops() -> None:
    rng = np.random.default_rng(7)
    x = rng.uniform(0.1, 10.0, size=(6, 4))
    weights_ref, _, _, _ = reference(x.tolist(), [1.0] * 6)
    weights, p, _ = entropy_weights(x)
    np.testing.assert_allclose(weights, weights_ref, rtol=1e-12)
    np.testing.assert_allclose(p, x / x.sum(axis=0), rtol=1e-12)  # eq 7 cancels in eq 8


def test_entropy_weights_known_small_case() -> None:
    # column 0: one alternative holds everything -> e = 0; column 1: uniform -> e = 1
    weights, p, e = entropy_weights([[1.0, 2.0], [0.0, 2.0]])
    np.testing.assert_array_equal(e, [0.0, 1.0])
    np.testing.assert_array_equal(weights, [1.0, 0.0])
    np.testing.assert_array_equal(p, [[1.0, 0.5], [0.0, 0.5]])


def test_constant_column_gets_exactly_zero_weight() -> None:
    weights, _, e = entropy_weights([[3.0, 0.7, 5.0], [1.0, 0.7, 2.0], [2.0, 0.7, 9.0]])
    assert e[1] == 1.0
    assert weights[1] == 0.0
    assert np.all(np.isfinite(weights)) and weights.sum() == pytest.approx(1.0)


def test_indicator_units_do_not_matter() -> None:
    # D in km instead of m: eq 7/8 normalise columns, so nothing changes
    catalog = load_catalog()
    in_km = {
        k: Equipment(**{**vars(eq), "detection_range_m": eq.detection_range_m / 1000})
        for k, eq in catalog.items()
    }
    for function in ("detection", "rescue"):
        a = cost_benefit(catalog, function)
        b = cost_benefit(in_km, function)
        for ra, rb in zip(a, b, strict=True):
            assert ra.cer == pytest.approx(rb.cer, rel=1e-12)


@pytest.mark.parametrize(
    ("x", "fragment"),
    [
        ([[1.0, 2.0, 3.0]], "n >= 2"),
        ([[1.0, 2.0], [1.0, 2.0]], "every indicator column is constant"),
        ([[0.0, 1.0], [0.0, 2.0]], "all zero"),
        ([[-1.0, 1.0], [2.0, 2.0]], ">= 0"),
        ([[math.nan, 1.0], [2.0, 2.0]], "finite"),
        ([1.0, 2.0, 3.0], "2-D"),
    ],
)
def test_entropy_weights_bad_input(x: list, fragment: str) -> None:
    with pytest.raises(ValueError) as info:
        entropy_weights(x)
    assert fragment in str(info.value)


def _equipment(key: str, function: str, c1: float, d: float, s: float = 0.8) -> Equipment:
    return Equipment(
        key=key,
        name=key.upper(),
        function=function,
        purchase_cost_usd=c1,
        maintenance_cost_usd=0.0,
        detection_range_m=d,
        stability=s,
        feasibility=0.5,
    )


def test_cost_benefit_edge_cases() -> None:
    single = {"a": _equipment("a", "detection", 100.0, 10.0)}
    with pytest.raises(ValueError, match="detection group.*n >= 2"):
        cost_benefit(single, "detection")
    with pytest.raises(ValueError, match="no equipment of this function"):
        cost_benefit(single, "rescue")
    with pytest.raises(ValueError, match="unknown function"):
        cost_benefit(single, "salvage")
    same = {k: _equipment(k, "rescue", 100.0, 10.0) for k in ("a", "b")}
    with pytest.raises(ValueError, match="constant"):
        cost_benefit(same, "rescue")
    free = {"a": _equipment("a", "rescue", 0.0, 10.0), "b": _equipment("b", "rescue", 5.0, 20.0)}
    with pytest.raises(ValueError, match=r"is 0 for \['a'\]"):
        cost_benefit(free, "rescue")


def test_two_entry_group_by_hand() -> None:
    # D: (10, 30) -> p = (1/4, 3/4); S: (0.8, 0.8) constant -> weight 0; F constant too
    cat = {
        "a": _equipment("a", "detection", 100.0, 10.0),
        "b": _equipment("b", "detection", 300.0, 30.0),
    }
    ra, rb = cost_benefit(cat, "detection")
    assert (ra.benefit, rb.benefit) == pytest.approx((0.25, 0.75))
    assert (ra.cost, rb.cost) == pytest.approx((0.25, 0.75))
    assert (ra.cer, rb.cer) == pytest.approx((1.0, 1.0))
    assert ra.printed_cer is None


def test_printed_cer_is_passed_through_not_used() -> None:
    catalog = load_catalog()
    for function in ("detection", "rescue"):
        for r in cost_benefit(catalog, function):
            assert r.printed_cer == catalog[r.key].printed_cer
    # changing the printed value changes nothing computed
    bumped = {k: Equipment(**{**vars(eq), "printed_cer": 99.0}) for k, eq in catalog.items()}
    for a, b in zip(cost_benefit(catalog, "rescue"), cost_benefit(bumped, "rescue"), strict=True):
        assert a.cer == b.cer


def test_print_table() -> None:
    table = economics_table()
    print("\n" + table)  # shows computed and printed CER side by side (pytest -s)
    catalog = load_catalog()
    for function in ("detection", "rescue"):
        assert f"{function} group (n = {len(GROUPS[function])})" in table
        _, _, _, cer = reference_group(function)
        for key, value in zip(GROUPS[function], cer, strict=True):
            row = next(line for line in table.splitlines() if line.strip().startswith(key + " "))
            assert f"{value:.3f}" in row
            assert f"{catalog[key].printed_cer:.3f}" in row  # displayed, not compared
    assert "CER eq12" in table and "CER paper" in table
    assert "does not follow" in table and "own formulas" in table
    assert re.search(r"\bnan\b|\binf\b", table, re.IGNORECASE) is None


def test_table_reports_undefined_group_without_nan() -> None:
    cat = {
        "a": _equipment("a", "detection", 100.0, 10.0),
        "b": _equipment("b", "detection", 300.0, 30.0),
        "r": _equipment("r", "rescue", 50.0, 5.0),
    }
    table = economics_table(cat)
    assert "rescue group: CER undefined" in table
    assert "detection group (n = 2)" in table
    assert re.search(r"\bnan\b|\binf\b", table, re.IGNORECASE) is None


def test_benefit_indicators_are_d_s_f() -> None:
    assert BENEFIT_INDICATORS == ("detection_range_m", "stability", "feasibility")
