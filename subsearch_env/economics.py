"""Equipment economics: cost-benefit analysis with the entropy weight method (paper §3.2).

Equations (numbered as in the paper). ``X`` is the n×m indicator matrix of one function group
(n pieces of equipment, m benefit indicators)::

    z_ij = x_ij / sqrt(Σ_i x_ij²)                      (7)  vector normalisation
    p_ij = z_ij / Σ_i z_ij                             (8)  probability matrix P
    e_j  = −(1 / ln n) Σ_i p_ij ln p_ij, 0·ln 0 = 0    (9)  entropy of indicator j, in [0, 1]
    W_j  = (1 − e_j) / Σ_j (1 − e_j)                   (10) entropy weight
    E_i  = Σ_j W_j p_ij ;  C_i = C_total(i) / Σ_k C_total(k),  C_total = C1 + C2   (11)
    CER_i = E_i / C_i                                  (12)
    E = W_1·D + W_2·S + W_3·F                          (13) indicators: D, S, F

How we read them (the paper is terse; these choices are ours and are the only ones made):

* **Groups.** Everything is computed within one function group ("detection" or "rescue"):
  n is the group size and Σ_k C_total(k) runs over the group. Comparing a lifeboat with a
  sonar is not meaningful, and the paper ranks within groups.
* **Indicators.** The benefit indicators are D, S and F (eq 13), all larger-is-better, so no
  direction flip is needed; cost enters only through C_i. Eq 9/10 write ``j = 1, ..., 4``
  and §3.2 mentions "cost indicators" in X_0, but eq 13 names three benefits; we use three.
* **Eq 13 is eq 11.** ``D``, ``S``, ``F`` in eq 13 stand for their columns of the probability
  matrix P (eq 11's P_ij), not the raw values: raw metres would swamp the [0, 1] scores.
* **Eq 7 cancels in eq 8.** p_ij = x_ij / Σ_i x_ij whatever the normalisation of eq 7; we
  still compute eq 7 as written.
* **Weights.** Eq 10 gives a low-entropy (more discriminating) indicator a large weight, the
  standard entropy weight method; the paper's prose around eq 9 states the opposite direction,
  we follow the equation.

With the paper's Table 2 these formulas give, for the detection group, W = (0.760, 0.105,
0.134) for (D, S, F) and CER SK150 1.80, FIFISH 1.53, REMUS 0.67, BlueComm 0.65 (printed:
1.438, 1.429, 0.743, 0.804); for the rescue group, divers 8.69, Zodiac 3.80, deep-diving boat
0.79 (printed: 1.555, 0.873, 2.367: the boat, printed best, is the worst by the formulas).
**The printed CER column does not follow from the paper's own formulas.** To rule out a
misreading on our side we also tried pooling all seven entries, adding cost as a fourth
indicator (eq 9's j = 1..4) and equal weights: none reproduces the printed column. We show the
printed values beside ours (:func:`economics_table`) and never fit anything to them.

Edge cases, all ``ValueError`` with a message saying why (never NaN): a group of one (eq 9
divides by ln 1 = 0), an all-zero indicator column (eq 7 divides by 0), every indicator column
constant within the group (all e_j = 1, so eq 10 is 0/0), an entry with zero total cost (CER is
infinite). A single constant column is fine: its entropy is exactly 1 (set explicitly, not left
to rounding) and its weight exactly 0.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from subsearch_env.sensors import FUNCTIONS, Equipment, load_catalog

__all__ = [
    "BENEFIT_INDICATORS",
    "CostBenefit",
    "cost_benefit",
    "economics_table",
    "normalised_costs",
    "entropy_weights",
]

BENEFIT_INDICATORS: tuple[str, ...] = ("detection_range_m", "stability", "feasibility")
"""The :class:`~subsearch_env.sensors.Equipment` fields used as D, S, F (eq 13), in order."""


def entropy_weights(
    x: ArrayLike,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Entropy weight method, eq 7-10.

    Args:
        x: n×m indicator matrix (rows: alternatives, columns: larger-is-better indicators),
            finite and >= 0, n >= 2, each column with at least one non-zero entry.

    Returns:
        ``(weights, p, e)``: weights W_j, shape (m,), summing to 1 (eq 10); the probability
        matrix p_ij, shape (n, m) (eq 8); the entropies e_j in [0, 1], shape (m,) (eq 9).

    Raises:
        ValueError: on a bad shape or values, n < 2, an all-zero column, or when every column
            is constant (all e_j = 1 and the weights are undefined).
    """
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim != 2:
        raise ValueError(f"x: expected a 2-D n×m matrix, got shape {arr.shape}")
    n, m = arr.shape
    if n < 2:
        raise ValueError(
            f"x has n={n} alternative(s): the entropy weight method needs n >= 2 "
            "(eq 9 divides by ln n)"
        )
    if m < 1:
        raise ValueError("x has no indicator columns (m=0)")
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise ValueError("x: every entry must be finite and >= 0 (larger-is-better indicators)")
    norm = np.sqrt(np.sum(arr * arr, axis=0))
    zero = np.flatnonzero(norm == 0)
    if zero.size:
        raise ValueError(f"x: column(s) {zero.tolist()} are all zero (eq 7 divides by zero)")

    z = arr / norm  # eq 7
    p = z / np.sum(z, axis=0)  # eq 8
    safe = np.where(p > 0, p, 1.0)
    plogp = np.where(p > 0, p * np.log(safe), 0.0)  # 0·ln 0 = 0
    e = -np.sum(plogp, axis=0) / np.log(n)  # eq 9
    e[np.all(arr == arr[0], axis=0)] = 1.0  # a constant column carries no information
    e = np.clip(e, 0.0, 1.0)

    d = 1.0 - e
    total = float(np.sum(d))
    if total <= 0.0:
        raise ValueError(
            "x: every indicator column is constant across the alternatives, so all e_j = 1 "
            "and the weights of eq 10 are 0/0 (undefined)"
        )
    return d / total, p, e  # eq 10


@dataclass(frozen=True)
class CostBenefit:
    """Cost-benefit result for one piece of equipment within its function group.

    Attributes:
        key: catalog key.
        name: full name.
        function: the function group the numbers were computed in.
        benefit: E_i = Σ_j W_j p_ij over D, S, F (eq 11/13).
        cost: C_i = (C1 + C2)_i / Σ_group (C1 + C2) (eq 11).
        cer: E_i / C_i computed by eq 12.
        printed_cer: the paper's printed CER (display only), or ``None``.
    """

    key: str
    name: str
    function: str
    benefit: float
    cost: float
    cer: float
    printed_cer: float | None


def _normalised(group: list[Equipment], function: str) -> NDArray[np.float64]:
    """C_i = C_total(i) / sum of C_total over the group (eq 11)."""
    totals = np.array([eq.total_cost_usd for eq in group], dtype=np.float64)
    free = [eq.key for eq, t in zip(group, totals, strict=True) if t <= 0]
    if free:
        raise ValueError(
            f"{function} group: total cost C1 + C2 is 0 for {free}, so CER = E/C is infinite"
        )
    return totals / np.sum(totals)


def normalised_costs(catalog: Mapping[str, Equipment] | None = None) -> dict[str, float]:
    """Eq 11's normalised cost C_i of every entry, within its own function group.

    The environments charge each deployed platform ``cost_weight * C_i`` per search step.
    """
    cat = load_catalog() if catalog is None else catalog
    out: dict[str, float] = {}
    for function in FUNCTIONS:
        group = [eq for eq in cat.values() if eq.function == function]
        if group:
            costs = _normalised(group, function).tolist()
            out.update(zip((eq.key for eq in group), costs, strict=True))
    return out


def _group(
    catalog: Mapping[str, Equipment] | None, function: str
) -> tuple[list[Equipment], NDArray[np.float64], list[CostBenefit]]:
    """Entries, entropy weights and results of one function group."""
    if function not in FUNCTIONS:
        raise ValueError(f"function={function!r}: unknown function, allowed {FUNCTIONS}")
    cat = load_catalog() if catalog is None else catalog
    group = [eq for eq in cat.values() if eq.function == function]
    if not group:
        raise ValueError(f"function={function!r}: no equipment of this function in the catalog")
    x = [[float(getattr(eq, attr)) for attr in BENEFIT_INDICATORS] for eq in group]
    try:
        weights, p, _ = entropy_weights(x)
    except ValueError as exc:
        raise ValueError(f"{function} group ({len(group)} entries): {exc}") from exc

    cost = _normalised(group, function)  # eq 11
    benefit = p @ weights  # eq 11 / 13
    cer = benefit / cost  # eq 12
    results = [
        CostBenefit(
            key=eq.key,
            name=eq.name,
            function=function,
            benefit=float(b),
            cost=float(c),
            cer=float(r),
            printed_cer=eq.printed_cer,
        )
        for eq, b, c, r in zip(group, benefit, cost, cer, strict=True)
    ]
    return group, weights, results


def cost_benefit(catalog: Mapping[str, Equipment] | None, function: str) -> list[CostBenefit]:
    """CER of every entry of one function group (eq 7-13), in catalog order.

    Args:
        catalog: ``{key: Equipment}`` (e.g. from :func:`~subsearch_env.sensors.load_catalog`);
            ``None`` uses the packaged catalog (the paper's Table 2).
        function: ``"detection"`` or ``"rescue"``.

    Raises:
        ValueError: unknown function, empty group, group of one, all indicators constant
            within the group, or an entry with zero total cost (see the module docstring).
    """
    return _group(catalog, function)[2]


def _fmt(value: float | None, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def economics_table(catalog: Mapping[str, Equipment] | None = None) -> str:
    """Plain-text table of eq 7-13 per function group, with the paper's printed CER beside.

    Args:
        catalog: ``{key: Equipment}``; ``None`` uses the packaged catalog (Table 2).

    Returns:
        The table as one string (no trailing newline). A group whose CER is undefined (e.g. a
        single entry) is listed with the reason instead of numbers.
    """
    cat = load_catalog() if catalog is None else catalog
    lines = [
        "Equipment cost-benefit analysis: entropy weight method, paper eq 7-13,",
        "computed within each function group (indicators D, S, F; C = C1 + C2).",
    ]
    for function in FUNCTIONS:
        members = [eq for eq in cat.values() if eq.function == function]
        if not members:
            continue
        lines.append("")
        try:
            group, weights, results = _group(cat, function)
        except ValueError as exc:
            lines.append(f"{function} group: CER undefined: {exc}")
            continue
        w_d, w_s, w_f = (float(w) for w in weights)
        lines.append(
            f"{function} group (n = {len(group)}): "
            f"W_D = {w_d:.4f}, W_S = {w_s:.4f}, W_F = {w_f:.4f}"
        )
        name_w = max(len("name"), *(len(eq.name) for eq in group))
        key_w = max(len("key"), *(len(eq.key) for eq in group))
        header = (
            f"  {'key':<{key_w}}  {'name':<{name_w}}  {'C1+C2 USD':>10}  {'D m':>6}  "
            f"{'S':>4}  {'F':>4}  {'E':>6}  {'C':>6}  {'CER eq12':>8}  {'CER paper*':>10}"
        )
        lines.append(header)
        lines.append("  " + "-" * (len(header) - 2))
        best = max(results, key=lambda r: r.cer).key
        for eq, r in zip(group, results, strict=True):
            mark = " <- best" if r.key == best else ""
            lines.append(
                f"  {eq.key:<{key_w}}  {eq.name:<{name_w}}  {eq.total_cost_usd:>10,.0f}  "
                f"{eq.detection_range_m:>6g}  {eq.stability:>4.2f}  {eq.feasibility:>4.2f}  "
                f"{r.benefit:>6.4f}  {r.cost:>6.4f}  {r.cer:>8.3f}  "
                f"{_fmt(r.printed_cer, '.3f'):>10}{mark}"
            )
    lines += [
        "",
        "* CER paper: the CER column as printed in the paper's Table 2. It does not follow",
        "  from the paper's own formulas (eq 7-13); it is shown for comparison only and is used",
        "  nowhere. 'CER eq12' is computed from the formulas; '<- best' marks its maximum.",
    ]
    return "\n".join(lines)
