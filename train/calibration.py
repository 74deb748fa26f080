"""Calibration of the belief a policy sees: is a predicted probability a frequency?

A belief is a probability (``DESIGN.md``): of all the looks it gives a 20% chance of finding
the target, about 20% must find it, and of all the cells it gives 1e-3, about one in a
thousand must hold the target. This module plays a policy on seeded episodes of a scenario
and measures that, from the public API only (``info["target_cell"]``, the true cell, is read
by the evaluator, never shown to the policy):

* **Looks.** Per step, the probability that the step's look(s) find the target as the
  environment predicts it, ``p = 1 - (1 - ps_new) / (1 - ps_old)`` from
  ``info["prob_success"]`` (the belief predicted to the time of the look, times q, repeated
  looks compounding: exactly the ``swept`` mass the core computes), against the true
  detection event of the step. Also ``p_seen``: the same from the belief the policy *saw*
  before the step (its observation, one step older, times the look's q); it differs from
  ``p`` by the belief's prediction over one step (Poisson mode: the prior's centre and
  lambda move; particle mode: the particles drift).
* **Reliability table** (:func:`reliability_table`): looks sorted by ``p`` and cut into
  ``n_bins`` bins of equal look counts (``binning="quantile"``, the default: most looks have
  a tiny ``p``, so fixed deciles of [0, 1] would leave the upper bins empty) or into fixed
  bins of width 1 / n_bins (``binning="uniform"``); per bin the mean predicted probability
  and the observed frequency with its Wilson 95% interval (:func:`wilson_interval`).
* **Observed / predicted** (:func:`ratio`): detections over the sum of ``p``, overall and
  in each half of predicted mass (:func:`mass_halves`: looks sorted by ``p``, split where
  the cumulative predicted detections reach half their total), with the exact Poisson
  (Garwood) 95% interval of the count divided by the prediction, and the z-score under the
  Poisson-binomial variance sum p (1 - p). Calibrated: ratio 1, inside the interval.
* **Cells** (:func:`cell_reliability`): at every snapshot (the observation at reset and
  after every step that did not find the target) the posterior of every cell against
  whether the target is in it, in log-spaced bins of predicted cell probability (plus one
  bin for probabilities below the lowest edge, zeros included): mean predicted probability
  against the fraction of the bin's cells that hold the target. Also the number of
  snapshots with the target in a cell of zero belief.
* **Off the grid.** The fraction of looks (and snapshots) with the target off the grid
  (``info["target_cell"] == -1``). If the belief carries a probability that the target is
  outside the grid (``observation["outside"]`` or ``info["p_outside"]``), it is compared with
  that fraction, and the cell probabilities are the grid's share ``(1 - outside)`` of the
  belief; without one, the belief normalised over the grid is taken at its word.

Single-sonar runs are batched over :class:`~subsearch_env.SubSearchVectorEnv` (one policy per
sub-environment, the evaluation harness's seeds: episode i is the first episode of an env
reset with ``episode_seeds(seed, N)[i]``, so a calibration and an evaluation with one seed
play the same targets); ``sonars=K > 1`` plays :func:`~subsearch_env.parallel_env` one
episode at a time, one look record per team step. One target per episode.

Which policy looks matters only through where it looks; a policy with hidden information
(``oracle``) chooses its looks by the true target, so its looks find the target far more
often than any belief predicts: calibrate with policies that see only the observation.

Outputs: :class:`Calibration` (``to_json``, ``markdown``, ``figure``, ``write``; each file
written atomically: temporary file, then ``os.replace``).
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from train.args import Subcommand, dedent

__all__ = [
    "CELL_EDGES",
    "Calibration",
    "Looks",
    "add_arguments",
    "calibrate",
    "calibration_report",
    "cell_reliability",
    "collect_looks",
    "mass_halves",
    "ratio",
    "reliability_table",
    "run",
    "wilson_interval",
]

Z95 = 1.959963984540054
#: Log-spaced edges of the cell-probability bins (two per decade, 1e-6 .. 1); a first bin
#: [0, 1e-6) holds the smaller probabilities, zeros included.
CELL_EDGES = np.concatenate([[0.0], np.logspace(-6, 0, 13)])
BINNINGS = ("quantile", "uniform")
ORACLE_LABEL = "oracle (perfect information, bound)"


# ------------------------------------------------------------------------------ statistics
def wilson_interval(k: Any, n: Any, z: float = Z95) -> tuple[Any, Any]:
    """Wilson score interval of a binomial proportion k / n (default 95%); arrays broadcast.
    n = 0 gives (0, 1)."""
    k = np.asarray(k, dtype=np.float64)
    n = np.asarray(n, dtype=np.float64)
    safe = np.maximum(n, 1.0)
    phat = k / safe
    denom = 1.0 + z * z / safe
    centre = (phat + z * z / (2.0 * safe)) / denom
    half = z / denom * np.sqrt(np.maximum(phat * (1.0 - phat) / safe + z * z / (4 * safe**2), 0))
    lo = np.where(n > 0, np.clip(centre - half, 0.0, 1.0), 0.0)
    hi = np.where(n > 0, np.clip(centre + half, 0.0, 1.0), 1.0)
    if lo.ndim == 0:
        return float(lo), float(hi)
    return lo, hi


def poisson_interval(k: int, confidence: float = 0.95) -> tuple[float, float]:
    """Exact (Garwood) interval of a Poisson mean from a count k."""
    from scipy import stats

    a = (1.0 - confidence) / 2.0
    lo = 0.0 if k == 0 else float(stats.chi2.ppf(a, 2 * k) / 2.0)
    hi = float(stats.chi2.ppf(1.0 - a, 2 * k + 2) / 2.0)
    return lo, hi


def ratio(p: np.ndarray, y: np.ndarray) -> dict[str, Any]:
    """Observed over predicted detections of looks with predicted probabilities ``p`` and
    outcomes ``y``: ``observed``, ``predicted`` (sum p), ``ratio`` with its ``ci`` (the exact
    Poisson 95% interval of the observed count over the prediction), ``z`` ((O - E) / sqrt of
    the Poisson-binomial variance sum p (1 - p)), ``looks``, ``p_range``."""
    p = np.asarray(p, dtype=np.float64)
    y = np.asarray(y, dtype=bool)
    obs = int(y.sum())
    pred = float(p.sum())
    var = float(np.sum(p * (1.0 - p)))
    lo, hi = poisson_interval(obs)
    return {
        "looks": int(p.size),
        "observed": obs,
        "predicted": pred,
        "ratio": obs / pred if pred > 0 else math.nan,
        "ci": [lo / pred, hi / pred] if pred > 0 else [math.nan, math.nan],
        "z": (obs - pred) / math.sqrt(var) if var > 0 else math.nan,
        "p_range": [float(p.min()), float(p.max())] if p.size else [math.nan, math.nan],
    }


def mass_halves(p: np.ndarray, y: np.ndarray) -> dict[str, dict[str, Any]]:
    """:func:`ratio` of the lower and the upper half of predicted mass: looks sorted by
    ``p`` (stable), the lower half the shortest prefix whose predicted detections reach
    half of their total (so each half predicts about half of the detections)."""
    p = np.asarray(p, dtype=np.float64)
    y = np.asarray(y, dtype=bool)
    order = np.argsort(p, kind="stable")
    cum = np.cumsum(p[order])
    cut = int(np.searchsorted(cum, 0.5 * cum[-1])) + 1 if p.size else 0
    lower, upper = order[:cut], order[cut:]
    return {"lower": ratio(p[lower], y[lower]), "upper": ratio(p[upper], y[upper])}


def reliability_table(
    p: np.ndarray, y: np.ndarray, n_bins: int = 10, binning: str = "quantile"
) -> list[dict[str, Any]]:
    """The reliability diagram's bins (module docstring): per bin ``lo``/``hi`` (the range of
    its predicted probabilities; ``uniform``: the bin's edges), ``looks``, ``mean_predicted``,
    ``detections``, ``observed`` (frequency) and ``ci`` (Wilson 95%). Empty bins are left out.
    """
    if binning not in BINNINGS:
        raise ValueError(f"binning={binning!r} is not one of {list(BINNINGS)}")
    if isinstance(n_bins, bool) or not isinstance(n_bins, (int, np.integer)) or n_bins < 1:
        raise ValueError(f"n_bins={n_bins!r}: expected an integer >= 1")
    p = np.asarray(p, dtype=np.float64)
    y = np.asarray(y, dtype=bool)
    if binning == "quantile":
        order = np.argsort(p, kind="stable")
        groups = [g for g in np.array_split(order, min(n_bins, max(p.size, 1))) if g.size]
        ranges = [(float(p[g].min()), float(p[g].max())) for g in groups]
    else:
        edges = np.linspace(0.0, 1.0, n_bins + 1)
        idx = np.clip(np.searchsorted(edges, p, side="right") - 1, 0, n_bins - 1)
        groups, ranges = [], []
        for i in range(n_bins):
            g = np.flatnonzero(idx == i)
            if g.size:
                groups.append(g)
                ranges.append((float(edges[i]), float(edges[i + 1])))
    rows = []
    for g, (lo, hi) in zip(groups, ranges, strict=True):
        k = int(y[g].sum())
        wlo, whi = wilson_interval(k, g.size)
        rows.append({
            "lo": lo, "hi": hi, "looks": int(g.size), "mean_predicted": float(p[g].mean()),
            "predicted": float(p[g].sum()), "detections": k, "observed": k / g.size,
            "ci": [wlo, whi],
        })
    return rows


# ------------------------------------------------------------------------------ records
@dataclass
class Looks:
    """What :func:`collect_looks` records (arrays over looks, or over snapshots).

    Looks (one per step of a team; single sonar: one per look; by episode, then step):
        episode, step: (N,) int64 episode index (in seed order) and step number (1-based).
        p: (N,) predicted detection probability of the step, from ``info["prob_success"]``.
        p_seen: (N,) the same from the belief observed before the step, times q.
        detected: (N,) bool, the true event.
        off_grid: (N,) bool, the target off the grid at the look.
        outside: (N,) the belief's outside-the-grid probability before the step (NaN: the
            belief has none).
    Snapshots (the observation at reset and after each step that did not end in a detection):
        snap_off_grid: (S,) bool; snap_outside: (S,) (NaN: none).
        cell_counts, cell_predicted, cell_targets: per bin of :data:`CELL_EDGES`, the cells
            in the bin, their summed predicted probability, and how many held the target.
        zero_belief: snapshots with the target on the grid in a cell of zero probability.
    """

    episode: np.ndarray
    step: np.ndarray
    p: np.ndarray
    p_seen: np.ndarray
    detected: np.ndarray
    off_grid: np.ndarray
    outside: np.ndarray
    snap_off_grid: np.ndarray
    snap_outside: np.ndarray
    cell_counts: np.ndarray
    cell_predicted: np.ndarray
    cell_targets: np.ndarray
    zero_belief: int
    episodes_detected: int
    settings: dict[str, Any] = field(default_factory=dict)


class _Accumulator:
    """Collects look and snapshot records batch by batch (see :class:`Looks`)."""

    def __init__(self) -> None:
        self.looks: dict[str, list[np.ndarray]] = {k: [] for k in (
            "episode", "step", "p", "p_seen", "detected", "off_grid", "outside")}
        self.snap_off: list[np.ndarray] = []
        self.snap_outside: list[np.ndarray] = []
        nb = len(CELL_EDGES) - 1  # [0, 1e-6), [1e-6, 10^-5.5), ..., [10^-0.5, 1]
        self.counts = np.zeros(nb, dtype=np.int64)
        self.pred = np.zeros(nb)
        self.targets = np.zeros(nb, dtype=np.int64)
        self.zero = 0
        self.detected_episodes = 0

    def add_looks(self, **cols: np.ndarray) -> None:
        for k, v in cols.items():
            self.looks[k].append(np.asarray(v))

    def add_snapshots(self, cells: np.ndarray, target: np.ndarray, outside: np.ndarray) -> None:
        """``cells`` (n, C) cell probabilities, ``target`` (n,) true cells (-1 off)."""
        if not len(target):
            return
        nb = len(self.counts)
        idx = np.clip(np.searchsorted(CELL_EDGES, cells, side="right") - 1, 0, nb - 1)
        self.counts += np.bincount(idx.ravel(), minlength=nb)
        self.pred += np.bincount(idx.ravel(), weights=cells.ravel(), minlength=nb)
        on = target >= 0
        rows = np.flatnonzero(on)
        tidx = idx[rows, target[rows]]
        self.targets += np.bincount(tidx, minlength=nb)
        self.zero += int(np.count_nonzero(cells[rows, target[rows]] <= 0.0))
        self.snap_off.append(~on)
        self.snap_outside.append(np.asarray(outside, dtype=np.float64))

    def result(self, settings: dict[str, Any]) -> Looks:
        def cat(parts, dtype):
            return np.concatenate(parts).astype(dtype) if parts else np.zeros(0, dtype=dtype)

        lk = self.looks
        episode, step = cat(lk["episode"], np.int64), cat(lk["step"], np.int64)
        order = np.lexsort((step, episode))  # by episode, then step, whatever the batching

        def col(key, dtype):
            return cat(lk[key], dtype)[order]

        return Looks(
            episode=episode[order], step=step[order],
            p=col("p", np.float64), p_seen=col("p_seen", np.float64),
            detected=col("detected", bool), off_grid=col("off_grid", bool),
            outside=col("outside", np.float64),
            snap_off_grid=cat(self.snap_off, bool), snap_outside=cat(self.snap_outside, float),
            cell_counts=self.counts.copy(), cell_predicted=self.pred.copy(),
            cell_targets=self.targets.copy(), zero_belief=self.zero,
            episodes_detected=self.detected_episodes, settings=settings,
        )


def _outside_of(obs: dict[str, Any], info: Any, n: int) -> np.ndarray:
    """(n,) the belief's outside-the-grid probability, NaN when the belief has none."""
    for source, key in ((obs, "outside"), (info, "p_outside")):
        try:
            v = source[key]
        except (KeyError, TypeError):
            continue
        return np.asarray(v, dtype=np.float64).reshape(n, -1)[:, 0]
    return np.full(n, np.nan)


def _cell_probabilities(belief: np.ndarray, outside: np.ndarray) -> np.ndarray:
    """(n, C) probability that the target is in each cell: the belief normalised over the
    grid, times the grid's share 1 - outside when the belief has an outside probability."""
    b = np.asarray(belief, dtype=np.float64)
    total = b.sum(axis=1, keepdims=True)
    b = np.divide(b, total, out=np.zeros_like(b), where=total > 0)
    share = np.where(np.isnan(outside), 1.0, 1.0 - outside)
    return b * share[:, None]


def _predicted(ps_old: np.ndarray, ps_new: np.ndarray) -> np.ndarray:
    """Detection probability of one step from the cumulative success probabilities."""
    ps_old = np.asarray(ps_old, dtype=np.float64)
    ps_new = np.asarray(ps_new, dtype=np.float64)
    left = 1.0 - ps_old
    out = np.divide(ps_new - ps_old, left, out=np.full_like(left, np.nan), where=left > 0)
    return np.clip(out, 0.0, 1.0)


# ------------------------------------------------------------------------------ playing
def collect_looks(
    scenario: Any = "benchmark",
    policy: str = "greedy",
    *,
    episodes: int = 200,
    seed: int = 0,
    sonars: int = 1,
    overrides: dict[str, Any] | None = None,
    policy_kwargs: dict[str, Any] | None = None,
    batch: int = 64,
    on_episode: Callable[[], None] | None = None,
) -> Looks:
    """Play ``policy`` on ``episodes`` seeded episodes (the evaluation harness's seeds) and
    record every look and snapshot (:class:`Looks`). ``overrides``: scenario fields and env
    options (``action_mode``, ``equipment``, ...)."""
    from train.evaluate import check_run, episode_seeds

    check_run(episodes, sonars)
    env_kw = dict(overrides or {})
    if int(env_kw.get("n_targets", 1)) != 1:
        raise ValueError(f"n_targets={env_kw['n_targets']!r}: calibration plays one target")
    seeds = episode_seeds(seed, int(episodes))
    acc = _Accumulator()
    if sonars == 1:
        _collect_vector(acc, policy, seeds, scenario, env_kw, policy_kwargs or {}, batch,
                        on_episode)
    else:
        _collect_team(acc, policy, seeds, scenario, int(sonars), env_kw, policy_kwargs or {},
                      on_episode)
    return acc.result({"policy": policy, "episodes": int(episodes), "seed": int(seed),
                       "sonars": int(sonars)})


def _collect_vector(acc, policy, seeds, scenario, env_kw, policy_kwargs, batch, on_episode):
    from agents import EnvSpec, make_policy
    from agents.base import _cells_from_positions
    from subsearch_env import SubSearchVectorEnv
    from train.evaluate import _SlotInfo, policy_seed

    B = max(1, min(int(batch), len(seeds)))
    venv = SubSearchVectorEnv(B, scenario=scenario, **env_kw)
    spec = EnvSpec.of(venv)
    q = float(spec.q[0])
    policies = [make_policy(policy, env=venv, spec=spec, index=b, **policy_kwargs)
                for b in range(B)]
    rows = np.arange(B)
    for start in range(0, len(seeds), B):
        chunk = seeds[start : start + B]
        n = len(chunk)
        obs, infos = venv.reset(seed=chunk + [chunk[-1]] * (B - n))
        for b in range(n):
            policies[b].reset(seed=policy_seed(chunk[b]))
        active = np.zeros(B, dtype=bool)
        active[:n] = True
        info_keys = [k for k in infos if not k.startswith("_") and k != "target_cell"]
        outside = _outside_of(obs, infos, B)
        cells = _cell_probabilities(obs["belief"], outside)
        acc.add_snapshots(cells[:n], np.asarray(infos["target_cell"])[:n], outside[:n])
        step = 0
        while active.any():
            actions = np.zeros(B, dtype=np.int64)
            for b in np.flatnonzero(active):
                ob = {k: v[b] for k, v in obs.items()}
                actions[b] = policies[b].act(ob, _SlotInfo(infos, info_keys, int(b)))
            ps_old = np.asarray(infos["prob_success"], dtype=np.float64).copy()
            found_old = np.asarray(infos["n_found"]).copy()
            cells_before, outside_before = cells, outside
            obs, _, terminated, truncated, infos = venv.step(actions)
            step += 1
            dest = np.array([_cells_from_positions(spec, obs["position"][b])[0]
                             for b in range(B)])
            p = _predicted(ps_old, infos["prob_success"])
            p_seen = cells_before[rows, dest] * q
            detected = np.asarray(infos["n_found"]) > found_old
            target = np.asarray(infos["target_cell"])
            sel = np.flatnonzero(active)
            acc.add_looks(episode=start + sel, step=np.full(sel.size, step), p=p[sel],
                          p_seen=p_seen[sel], detected=detected[sel], off_grid=target[sel] < 0,
                          outside=outside_before[sel])
            outside = _outside_of(obs, infos, B)
            cells = _cell_probabilities(obs["belief"], outside)
            snap = np.flatnonzero(active & ~detected)
            acc.add_snapshots(cells[snap], target[snap], outside[snap])
            done = active & (terminated | truncated)
            acc.detected_episodes += int(np.count_nonzero(done & detected))
            if on_episode is not None:
                for _ in range(int(done.sum())):
                    on_episode()
            active &= ~done
    venv.close()


def _collect_team(acc, policy, seeds, scenario, sonars, env_kw, policy_kwargs, on_episode):
    from agents import make_policy
    from agents.base import _cells_from_positions
    from subsearch_env import parallel_env
    from train.evaluate import _policy_info, policy_seed

    env = parallel_env(n_sonars=sonars, scenario=scenario, **env_kw)
    pol = make_policy(policy, env=env, **policy_kwargs)
    spec = pol.spec
    q = np.asarray(spec.q, dtype=np.float64)
    agents = list(env.possible_agents)
    for i, s in enumerate(seeds):
        obs, infos = env.reset(seed=s)
        pol.reset(seed=policy_seed(s))
        first = agents[0]
        outside = _outside_of(obs[first], infos[first], 1)
        cells = _cell_probabilities(obs[first]["belief"][None], outside)
        acc.add_snapshots(cells, np.array([infos[first]["target_cell"]]), outside)
        step = 0
        while env.agents:
            actions = pol.act(obs, {a: _policy_info(v) for a, v in infos.items()})
            ps_old, found_old = infos[first]["prob_success"], infos[first]["n_found"]
            cells_before, outside_before = cells, outside
            obs, _, term, trunc, infos = env.step(actions)
            step += 1
            dest = np.array([_cells_from_positions(spec, np.asarray(obs[a]["position"]))[0]
                             for a in agents])
            miss = np.ones(cells_before.shape[1])
            np.multiply.at(miss, dest, 1.0 - q)
            p_seen = float(np.sum(cells_before[0] * (1.0 - miss)))
            info = infos[first]
            detected = info["n_found"] > found_old
            target = int(info["target_cell"])
            acc.add_looks(episode=[i], step=[step], p=_predicted([ps_old], [info["prob_success"]]),
                          p_seen=[p_seen], detected=[detected], off_grid=[target < 0],
                          outside=outside_before)
            outside = _outside_of(obs[first], info, 1)
            cells = _cell_probabilities(obs[first]["belief"][None], outside)
            if not detected:
                acc.add_snapshots(cells, np.array([target]), outside)
            if term[first] or trunc[first]:
                acc.detected_episodes += int(detected)
        if on_episode is not None:
            on_episode()
    env.close()


# ------------------------------------------------------------------------------ report
def cell_reliability(looks: Looks) -> dict[str, Any]:
    """The cell bins of :class:`Looks` as a table: per non-empty bin ``lo``, ``hi``,
    ``cells``, ``mean_predicted``, ``targets``, ``observed`` (fraction of its cells holding
    the target), ``ci`` (Wilson 95%; the cells of one snapshot are not independent draws, so
    read it as a guide); and the counts of snapshots."""
    rows = []
    for i, n in enumerate(looks.cell_counts.tolist()):
        if not n:
            continue
        k = int(looks.cell_targets[i])
        lo, hi = wilson_interval(k, n)
        rows.append({
            "lo": float(CELL_EDGES[i]), "hi": float(CELL_EDGES[i + 1]), "cells": int(n),
            "mean_predicted": float(looks.cell_predicted[i] / n), "targets": k,
            "observed": k / n, "ci": [lo, hi],
        })
    snaps = int(looks.snap_off_grid.size)
    return {
        "bins": rows,
        "snapshots": snaps,
        "snapshots_on_grid": snaps - int(looks.snap_off_grid.sum()),
        "zero_belief_snapshots": int(looks.zero_belief),
    }


def calibration_report(looks: Looks, n_bins: int = 10, binning: str = "quantile") -> dict:
    """Every figure of the calibration (the JSON body, less the settings)."""
    p, y = looks.p, looks.detected
    ok = np.isfinite(p)
    p, y = p[ok], y[ok]
    report: dict[str, Any] = {
        "looks": int(p.size),
        "episodes_detected": int(looks.episodes_detected),
        "binning": binning,
        "overall": ratio(p, y),
        "halves": mass_halves(p, y),
        "reliability": reliability_table(p, y, n_bins, binning),
        "policy_view": ratio(looks.p_seen[ok], y),
        "off_grid": {
            "looks_fraction": float(looks.off_grid.mean()) if looks.off_grid.size else math.nan,
            "snapshots_fraction": (float(looks.snap_off_grid.mean())
                                   if looks.snap_off_grid.size else math.nan),
        },
        "cells": cell_reliability(looks),
        "outside": None,
    }
    have = np.isfinite(looks.snap_outside)
    if have.any():
        out, off = looks.snap_outside[have], looks.snap_off_grid[have]
        report["outside"] = {
            "snapshots": int(have.sum()),
            "mean_predicted": float(out.mean()),
            "observed": float(off.mean()),
            "ratio": ratio(out, off),
            "reliability": reliability_table(out, off, n_bins, binning),
        }
    return report


def _clean(obj: Any) -> Any:
    from train.evaluate import _clean as clean

    return clean(obj)


@dataclass
class Calibration:
    """A calibration run: its settings and :func:`calibration_report`."""

    scenario: str
    policy: str
    episodes: int
    seed: int
    sonars: int
    belief_mode: str
    q: list[float]
    report: dict[str, Any]
    settings: dict[str, Any] = field(default_factory=dict)

    @property
    def policy_label(self) -> str:
        return ORACLE_LABEL if self.policy == "oracle" else self.policy

    def to_dict(self) -> dict[str, Any]:
        return _clean({
            "scenario": self.scenario, "policy": self.policy, "policy_label": self.policy_label,
            "episodes": self.episodes, "seed": self.seed, "sonars": self.sonars,
            "belief_mode": self.belief_mode, "q": self.q, "settings": self.settings,
            **self.report,
        })

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True, indent=2, allow_nan=False) + "\n"

    def markdown(self) -> str:
        r = self.report

        def num(v, fmt="{:.3f}"):
            return "–" if v is None or not math.isfinite(v) else fmt.format(v)

        def pct(v):
            return "–" if v is None or not math.isfinite(v) else f"{100 * v:.1f}%"

        def ratio_row(name, e):
            lo, hi = e["ci"]
            return (f"| {name} | {e['looks']} | {e['observed']} | {num(e['predicted'], '{:.1f}')}"
                    f" | {num(e['ratio'])} [{num(lo)}, {num(hi)}] | {num(e['z'], '{:+.2f}')} |")

        off = r["off_grid"]
        cells = r["cells"]
        lines = [
            f"Calibration of the `{self.belief_mode}` belief on `{self.scenario}`: policy "
            f"{self.policy_label}, {self.episodes} episodes (seed {self.seed}), {self.sonars} "
            f"sonar{'s' if self.sonars > 1 else ''}, q = {', '.join(f'{v:.4g}' for v in self.q)}; "
            f"{r['looks']} looks, {r['episodes_detected']} episodes found the target."
            + (" The oracle looks where the target is: its looks do not test the belief."
               if self.policy == "oracle" else ""),
            "",
            "| looks | n | detections | predicted | observed / predicted [95% CI] | z |",
            "|---|---|---|---|---|---|",
            ratio_row("all (belief at the look)", r["overall"]),
            ratio_row("lower half of predicted mass", r["halves"]["lower"]),
            ratio_row("upper half of predicted mass", r["halves"]["upper"]),
            ratio_row("all (belief the policy saw, times q)", r["policy_view"]),
            "",
            f"Target off the grid: {pct(off['looks_fraction'])} of looks, "
            f"{pct(off['snapshots_fraction'])} of snapshots; target in a cell of zero belief "
            f"in {cells['zero_belief_snapshots']} of {cells['snapshots_on_grid']} on-grid "
            "snapshots.",
        ]
        if r["outside"] is not None:
            o = r["outside"]
            lines.append(
                f"Outside-the-grid probability: mean predicted {pct(o['mean_predicted'])}, "
                f"observed {pct(o['observed'])} of {o['snapshots']} snapshots "
                f"(ratio {num(o['ratio']['ratio'])} [{num(o['ratio']['ci'][0])}, "
                f"{num(o['ratio']['ci'][1])}])."
            )
        else:
            lines.append("The belief carries no outside-the-grid probability.")
        kind = ("equal-count bins of predicted probability" if r["binning"] == "quantile"
                else "fixed bins of predicted probability")
        lines += [
            "",
            f"Reliability of the looks ({kind}; Wilson 95% CIs):",
            "",
            "| predicted range | looks | mean predicted | detections | observed [95% CI] |",
            "|---|---|---|---|---|",
        ]
        for b in r["reliability"]:
            lines.append(
                f"| {b['lo']:.3g}–{b['hi']:.3g} | {b['looks']} | {b['mean_predicted']:.4f} "
                f"| {b['detections']} | {b['observed']:.4f} [{b['ci'][0]:.4f}, "
                f"{b['ci'][1]:.4f}] |"
            )
        lines += [
            "",
            f"Posterior of every cell against the target's cell ({cells['snapshots']} "
            "snapshots; log bins):",
            "",
            "| cell probability | cells | mean predicted | holding the target | observed "
            "[95% CI] |",
            "|---|---|---|---|---|",
        ]
        for b in cells["bins"]:
            lines.append(
                f"| {b['lo']:.0e}–{b['hi']:.0e} | {b['cells']} | {b['mean_predicted']:.2e} "
                f"| {b['targets']} | {b['observed']:.2e} [{b['ci'][0]:.2e}, "
                f"{b['ci'][1]:.2e}] |"
            )
        return "\n".join(lines) + "\n"

    def figure(self):
        """Two panels: the looks' reliability diagram and the cells' (log-log)."""
        from matplotlib.figure import Figure

        r = self.report
        fig = Figure(figsize=(10.0, 4.5))
        ax, bx = fig.subplots(1, 2)
        rel = r["reliability"]
        if rel:
            x = np.array([b["mean_predicted"] for b in rel])
            yv = np.array([b["observed"] for b in rel])
            lo = np.array([b["ci"][0] for b in rel])
            hi = np.array([b["ci"][1] for b in rel])
            top = max(float(hi.max()), float(x.max()), 1e-3) * 1.05
            ax.plot([0, top], [0, top], color="0.6", lw=1, ls="--", label="calibrated")
            err = [np.maximum(yv - lo, 0), np.maximum(hi - yv, 0)]
            ax.errorbar(x, yv, yerr=err, fmt="o-", ms=4, capsize=3,
                        label=f"looks (ratio {r['overall']['ratio']:.2f})")
            ax.set_xlim(0, top)
            ax.set_ylim(0, top)
        ax.set_xlabel("predicted detection probability of the look")
        ax.set_ylabel("observed detection frequency")
        ax.set_title("looks (Wilson 95% CIs)", fontsize=10)
        ax.legend(fontsize=8, loc="upper left")
        ax.grid(alpha=0.3)
        bins = [b for b in r["cells"]["bins"] if b["mean_predicted"] > 0]
        if bins:
            x = np.array([b["mean_predicted"] for b in bins])
            yv = np.array([b["observed"] for b in bins])
            lo = np.array([b["ci"][0] for b in bins])
            hi = np.array([b["ci"][1] for b in bins])
            floor = min(float(x.min()), 1e-7) / 2
            yplot = np.maximum(yv, floor)
            bx.plot([floor, 1], [floor, 1], color="0.6", lw=1, ls="--")
            err = [np.maximum(yplot - np.maximum(lo, floor), 0),
                   np.maximum(np.maximum(hi, floor) - yplot, 0)]
            bx.errorbar(x, yplot, yerr=err, fmt="s-", ms=4, capsize=3, color="C1")
            bx.set_xscale("log")
            bx.set_yscale("log")
            bx.set_xlim(floor, 1)
            bx.set_ylim(floor, 1)
        bx.set_xlabel("predicted probability of the cell")
        bx.set_ylabel("fraction of cells holding the target")
        bx.set_title(f"cells (log bins; target off the grid in "
                     f"{100 * r['off_grid']['snapshots_fraction']:.0f}% of snapshots)",
                     fontsize=10)
        bx.grid(alpha=0.3, which="both")
        fig.suptitle(f"{self.scenario}, {self.belief_mode} belief, {self.policy_label}, "
                     f"{self.episodes} episodes", fontsize=10)
        fig.tight_layout()
        return fig

    def write(self, json_path=None, markdown_path=None, plot_path=None) -> list[Path]:
        """Write the requested outputs atomically; returns the paths written."""
        from train.evaluate import write_report

        return write_report(self, json_path, markdown_path, plot_path)


def calibrate(
    scenario: Any = "benchmark",
    policy: str = "greedy",
    *,
    episodes: int = 200,
    seed: int = 0,
    sonars: int = 1,
    overrides: dict[str, Any] | None = None,
    policy_kwargs: dict[str, Any] | None = None,
    n_bins: int = 10,
    binning: str = "quantile",
    batch: int = 64,
    progress: bool = False,
) -> Calibration:
    """:func:`collect_looks` and :func:`calibration_report` as a :class:`Calibration`."""
    from agents import POLICIES
    from subsearch_env.gym_env import CORE_OPTIONS
    from subsearch_env.scenario import Scenario, load_scenario

    if policy not in POLICIES:
        raise ValueError(f"policy={policy!r} is not one of {sorted(POLICIES)}")
    if binning not in BINNINGS:
        raise ValueError(f"binning={binning!r} is not one of {list(BINNINGS)}")
    fields = {k: v for k, v in (overrides or {}).items() if k not in CORE_OPTIONS}
    scn = load_scenario(scenario, **fields)
    from tqdm.auto import tqdm

    with tqdm(total=int(episodes), disable=not progress, unit="ep", desc="calibration",
              dynamic_ncols=True) as bar:
        looks = collect_looks(scenario, policy, episodes=episodes, seed=seed, sonars=sonars,
                              overrides=overrides, policy_kwargs=policy_kwargs, batch=batch,
                              on_episode=bar.update)
    from subsearch_env.core import SearchCore

    env_opts = {k: v for k, v in (overrides or {}).items() if k in CORE_OPTIONS}
    core = SearchCore(scn, n_sonars=int(sonars), **env_opts)
    return Calibration(
        scenario=scenario.name if isinstance(scenario, Scenario) else str(scenario),
        policy=policy, episodes=int(episodes), seed=int(seed), sonars=int(sonars),
        belief_mode=scn.belief_mode, q=[float(v) for v in core.q],
        report=calibration_report(looks, n_bins, binning),
        settings={"overrides": {k: (list(v) if isinstance(v, tuple) else v)
                                for k, v in sorted((overrides or {}).items())},
                  "n_bins": int(n_bins)},
    )


# ------------------------------------------------------------------------------ CLI
DESCRIPTION = """
Measure how reliable the belief a policy sees is: play the policy on N seeded episodes (the
seeds of 'subsearch evaluate') and compare, per look, the detection probability the belief
predicts with the true detection (reliability table with Wilson 95% CIs; observed/predicted
overall and in each half of predicted mass, with exact Poisson CIs), the posterior of every
cell with the target's true cell (log bins), and the fraction of looks with the target off
the grid. The true target is read by the evaluator only, never shown to the policy.
"""

EPILOG = """
Outputs: the Markdown report is printed; --json FILE writes every figure and, unless
--md/--png say otherwise, FILE's .md report and .png reliability diagram beside it.

examples:
  subsearch calibration --scenario benchmark --episodes 300 --seed 0 --json calib.json
  subsearch calibration --set belief_mode=particle --episodes 300 --json calib-particle.json
  subsearch calibration --set drift_dt_s=1800 --policy sweep --binning uniform --episodes 200
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options of ``subsearch calibration``."""
    from agents import POLICIES
    from train.args import integer as _int
    from train.args import parse_override
    from train.args import positive_int as _positive_int

    p.add_argument("--scenario", default="benchmark", metavar="NAME|FILE.toml",
                   help="preset name or scenario TOML file (default: %(default)s)")
    p.add_argument("--set", dest="overrides", action="append", type=parse_override,
                   default=[], metavar="KEY=VALUE",
                   help="override a scenario field (TOML value), e.g. belief_mode=particle; "
                   "repeatable")
    p.add_argument("--policy", default="greedy", choices=sorted(POLICIES),
                   help="the policy that looks (default: %(default)s)")
    p.add_argument("--episodes", type=_positive_int, default=200, metavar="N",
                   help="seeded episodes (default: %(default)s)")
    p.add_argument("--seed", type=_int, default=0, metavar="S",
                   help="evaluation seed, as in 'subsearch evaluate' (default: %(default)s)")
    p.add_argument("--sonars", type=_positive_int, default=1, metavar="K",
                   help="number of sonars; K > 1 plays the PettingZoo env (default: 1)")
    p.add_argument("--bins", type=_positive_int, default=10, metavar="N",
                   help="bins of the reliability table (default: %(default)s)")
    p.add_argument("--binning", choices=BINNINGS, default="quantile",
                   help="'quantile': equal look counts per bin; 'uniform': bins of width "
                   "1/N of predicted probability (default: %(default)s)")
    p.add_argument("--batch", type=_positive_int, default=64, metavar="B",
                   help="vector-env batch size of single-sonar runs (default: %(default)s)")
    p.add_argument("--json", type=Path, metavar="FILE.json", help="write the figures here")
    p.add_argument("--md", type=Path, metavar="FILE.md",
                   help="write the Markdown report here (default with --json: FILE.md)")
    p.add_argument("--png", type=Path, metavar="FILE.png",
                   help="write the reliability diagram here (default with --json: FILE.png)")
    p.add_argument("--no-progress", dest="progress", action="store_false",
                   help="do not show the progress bar (stderr)")


def run(args: argparse.Namespace) -> int:
    """``subsearch calibration``."""
    from train.args import report_paths

    md, png = report_paths(args.json, args.md, args.png, "--md", "--png")
    result = calibrate(
        args.scenario, args.policy, episodes=args.episodes, seed=args.seed,
        sonars=args.sonars, overrides=dict(args.overrides), n_bins=args.bins,
        binning=args.binning, batch=args.batch, progress=args.progress,
    )
    written = result.write(args.json, md, png)
    print(result.markdown(), end="")
    for path in written:
        print(f"wrote {path}")
    return 0



CALIBRATION = Subcommand(
    name="calibration",
    help="reliability of the belief a policy sees (predicted vs observed detections)",
    description=dedent(DESCRIPTION),
    epilog=dedent(EPILOG),
    add_arguments=add_arguments,
    run=run,
)
