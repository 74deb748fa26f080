"""``subsearch paper``: re-run the experiments of the paper's §4 and report each result beside
the printed one (Liu, Chen & Zhang, *Probabilistic Method for Optimizing Submarine Search
and Rescue Strategy Under Environmental Uncertainty*).

:func:`write_report` writes ``DIR/report.md`` and its PNG figures:

1. §4.2, Figs 4-7: Monte Carlo drift clouds (:func:`subsearch_env.drift.simulate`, figures by
   :func:`subsearch_env.plots.plot_drift`) for the neutral cases (initial velocity 0 and
   [0.1, 0.2, 0]) and the sinking cases of Fig 7, under both readings of the paper's current
   perturbation: constant per particle (the presets' default) and redrawn every minute
   (an Ornstein-Uhlenbeck perturbation with ``perturbation_correlation_s = 60``).
2. §4.3, Fig 9 / Fig 10 left: greedy with two sonars placed at the text's [4.8, 5] and
   [4.2, 5] km, its track on the belief map, the probability of detection against the time
   allowed since the accident, and a Boltzmann fit (:func:`boltzmann_fit`, with
   :func:`scipy.optimize.curve_fit`).
3. Table 1 / Fig 10 right: greedy with 1-5 sonars on ``paper-sinking`` (the §4.3 scenario),
   played by the evaluation harness (:func:`train.evaluate.evaluate`, ``sonars=K``), with
   bootstrap CIs, the paired gain per extra sonar, the Boltzmann fit and the number of sonars
   that maximises the expected reward net of equipment cost.
4. Table 2: CER by eq 7-13 (:func:`subsearch_env.economics.cost_benefit`) beside the print.
5. The §4.3 case with the other baselines (and learned policies where shipped).
6. Differences from the paper.

Everything is seeded: the same arguments write the same report, except the line that
starts with ``Run time:`` (:data:`TIMING_PREFIX`). The only numbers typed in here are the
paper's own, in :data:`PAPER` (quoted from the paper's text and tables, labelled as such).

Frame. The presets place the paper's origin at (3.2, 4.2) km of the local frame (see
``subsearch_env/scenarios/paper-neutral.toml``), so the paper's [x, y] km is ours plus
(3.2, 4.2) km; the report quotes positions in the paper's frame and the figures of
:func:`~subsearch_env.plots.plot_drift` are in the local frame.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from train.args import Subcommand, dedent

__all__ = [
    "PAPER",
    "TIMING_PREFIX",
    "add_arguments",
    "boltzmann",
    "boltzmann_fit",
    "run",
    "write_report",
]

TIMING_PREFIX = "Run time:"
"""The report's only line that changes between two runs with the same arguments."""

PAPER_ORIGIN_M = (3200.0, 4200.0)
"""Where the paper's origin lies in the presets' local frame (paper-neutral.toml)."""

#: The paper's printed numbers (the only numbers typed by hand here), with where they are.
PAPER: dict[str, Any] = {
    "max_offset_km": 0.3,  # §4.2: "maximum offset ... in the horizontal plane of about 0.3 km"
    "drop_point_km": 1.0,  # §4.2: "largest probability of the drop point ... nearly 1 km"
    "sinking_search_km": (0.3, 0.5),  # §4.3: sinking case searched "within 0.3 to 0.5 km"
    "neutral_search_radius_km": 1.0,  # §4.3: "the search begins with a 1 km radius"
    "peak_time_h": 2.0,  # §4.3/Fig 9b: detection probability "greatest about 2 hours after"
    "drop_time_h": 8.0,  # §4.3/Fig 9b: "decreases significantly 8 hours after the accident"
    "table1": (0.0287, 0.1123, 0.1734, 0.2400, 0.2469),  # Table 1, 1-5 sonars
    "best_sonars": 4,  # §4.4 and §5: "four sonar devices for the best balance"
    "fig9_sonars_km": ((4.8, 5.0, -1.0), (4.2, 5.0, -1.0)),  # §4.3, Fig 9 sonar positions
    "fig7a_velocity": (0.0, 0.0, 3.0),  # §4.2, Fig 7(a): "velocity matrix is [0, 0, 3]"
    "fig7b_velocity": (1.0, 2.0, -3.0),  # §4.2, Fig 7(b): "[1, 2, -3]"
    "fig7b_acceleration": 2.0,  # §4.2, Fig 7(b): "the value of acceleration is set as 2"
}

#: The two readings of "a current disturbance factor ... with a velocity of [0.05, 0.30]".
READINGS: dict[str, float] = {"constant": 0.0, "redrawn": 60.0}
READING_LABEL = {
    "constant": "constant per particle (preset default)",
    "redrawn": "redrawn every minute (OU, tau = 60 s)",
}
TIMES_H = (1.0, 2.0, 4.0, 8.0)
"""Times of the position-density panels (Fig 6), hours after the loss of contact."""
FIG9_HORIZON_STEPS = 20
"""Search intervals of the Fig 9/10-left runs (10.3 h): the paper's Fig 9b reaches 8 h and
beyond, past its n = 10 (5.3 h) horizon."""
COST_WEIGHTS = (0.02, 0.05, 0.1, 0.2, 0.5)
"""Prices of sonar time for the best-team-size table (0.02 is the presets' cost_weight)."""


# ---------------------------------------------------------------------------------------
# Boltzmann fit (paper Fig 10)
# ---------------------------------------------------------------------------------------
def boltzmann(x, a1, a2, x0, dx):
    """The Boltzmann sigmoid of the paper's Fig 10 (Origin's form):
    ``a2 + (a1 - a2) / (1 + exp((x - x0) / dx))``; a1 the left, a2 the right plateau."""
    z = np.clip((np.asarray(x, dtype=np.float64) - x0) / dx, -700.0, 700.0)
    return a2 + (a1 - a2) / (1.0 + np.exp(z))


@dataclass(frozen=True)
class BoltzmannFit:
    """Least-squares Boltzmann fit: parameters (a1, a2, x0, dx), their standard errors
    (square roots of the covariance's diagonal; NaN where undetermined) and R^2."""

    params: tuple[float, float, float, float]
    stderr: tuple[float, float, float, float]
    r2: float
    ok: bool
    message: str = ""

    NAMES = ("A1", "A2", "x0", "dx")


def boltzmann_fit(x: Sequence[float], y: Sequence[float]) -> BoltzmannFit:
    """Fit :func:`boltzmann` to (x, y) with :func:`scipy.optimize.curve_fit`; starting point
    from the data (plateaus at the extremes, centre where y crosses its midpoint), bounds
    keeping the plateaus within twice the data's range of it and the centre within one span
    of the data (a curve that only shows one side of its step leaves the other plateau
    loosely determined: its standard error says so)."""
    import warnings

    from scipy.optimize import OptimizeWarning, curve_fit

    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    nan4 = (math.nan,) * 4
    if x.size < 4:
        return BoltzmannFit(nan4, nan4, math.nan, False, f"{x.size} points for 4 parameters")
    lo, hi = float(y.min()), float(y.max())
    mid = 0.5 * (lo + hi)
    x_mid = float(x[np.argmax(y >= mid)]) if hi > lo else float(np.median(x))
    span = float(x.max() - x.min()) or 1.0
    p0 = [float(y[np.argmin(x)]), float(y[np.argmax(x)]), x_mid, span / 8.0]
    # plateaus within a range or two of the data, centre within a span of it, width > 0
    pad = max(hi - lo, 1e-3)
    lower = [lo - 2 * pad, lo - 2 * pad, float(x.min()) - span, 1e-3 * span]
    upper = [hi + 2 * pad, hi + 2 * pad, float(x.max()) + span, 10.0 * span]
    p0 = [min(max(v, a), b) for v, a, b in zip(p0, lower, upper, strict=True)]
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", OptimizeWarning)
            params, cov = curve_fit(boltzmann, x, y, p0=p0, bounds=(lower, upper),
                                    maxfev=20000)
    except (RuntimeError, ValueError) as exc:
        return BoltzmannFit(nan4, nan4, math.nan, False, str(exc))
    with np.errstate(invalid="ignore"):
        se = np.sqrt(np.diag(cov))
    resid = y - boltzmann(x, *params)
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - float(np.sum(resid**2)) / ss_tot if ss_tot > 0 else math.nan
    se = tuple(float(v) if np.isfinite(v) else math.nan for v in se)
    return BoltzmannFit(tuple(float(v) for v in params), se, r2, True)


# ---------------------------------------------------------------------------------------
# formatting helpers
# ---------------------------------------------------------------------------------------
def _pct(v: float, digits: int = 1) -> str:
    return "–" if v is None or not math.isfinite(v) else f"{100 * v:.{digits}f}%"


def _num(v: float, fmt: str = "{:.3f}") -> str:
    return "–" if v is None or not math.isfinite(v) else fmt.format(v)


def _km(v_m: float) -> str:
    return _num(v_m / 1000.0, "{:.2f}")


def _paper_xy_km(x_m: float, y_m: float) -> str:
    return f"[{(x_m - PAPER_ORIGIN_M[0]) / 1000:.1f}, {(y_m - PAPER_ORIGIN_M[1]) / 1000:.1f}]"


def _fit_rows(fit: BoltzmannFit, unit: dict[str, str]) -> list[str]:
    if not fit.ok:
        return [f"Boltzmann fit failed: {fit.message}."]
    rows = ["| parameter | estimate | standard error |", "|---|---|---|"]
    for name, v, e in zip(BoltzmannFit.NAMES, fit.params, fit.stderr, strict=True):
        rows.append(f"| {name}{unit.get(name, '')} | {v:.4g} | {_num(e, '{:.3g}')} |")
    rows.append(f"| R² | {fit.r2:.4f} | |")
    return rows


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return out


# ---------------------------------------------------------------------------------------
# §4.2: Monte Carlo drift
# ---------------------------------------------------------------------------------------
def _fig7_mass_excess(scenario, acceleration: float) -> float:
    """Mass excess f whose initial sinking acceleration is ``acceleration`` (the mapping of
    paper-sinking.toml: a = g f / (1 + f + C_a) at release)."""
    from subsearch_env.drift import GRAVITY_MS2

    return acceleration * (1.0 + scenario.added_mass_coefficient) / (GRAVITY_MS2 - acceleration)


def drift_cases() -> list[tuple[str, str, str, dict[str, Any]]]:
    """(key, title, preset, overrides) of the §4.2 runs (each under both readings)."""
    from subsearch_env.scenario import load_scenario

    neutral = load_scenario("paper-neutral")
    x0, y0, z0 = neutral.initial_position_m  # the paper's [4, 3, -1] km
    f = _fig7_mass_excess(neutral, PAPER["fig7b_acceleration"])
    vz = -abs(PAPER["fig7a_velocity"][2])  # read as sinking at 3 m/s (z is up here)
    return [
        ("neutral", "Fig 4 left / 5a: neutral, initial velocity 0", "paper-neutral", {}),
        ("drift", "Fig 4 right / 5b / 6: neutral, initial velocity [0.1, 0.2, 0]",
         "paper-drift", {}),
        ("sink7a", "Fig 7a: sinking, initial velocity [0, 0, -3]", "paper-sinking",
         dict(initial_position_m=(x0, y0, z0), initial_velocity_ms=(0.0, 0.0, vz),
              mass_excess=round(f, 4))),
        ("sink7b", "Fig 7b: sinking, initial velocity [1, 2, -3], acceleration 2",
         "paper-sinking",
         dict(initial_position_m=(x0, y0, z0),
              initial_velocity_ms=tuple(float(v) for v in PAPER["fig7b_velocity"]),
              mass_excess=round(f, 4))),
        ("sink43", "§4.3 case (paper-sinking): from [4, 5, -1], velocity [-0.1, -0.2, -0.3]",
         "paper-sinking", {}),
    ]


def _drift_stats(tr, scenario, times_h: Sequence[float]) -> dict[str, Any]:
    """Spread numbers of one drift run: per requested time, rms radius about the mean,
    maximum / median distance from the start, mode of the distance (100 m bins) and the
    distance of the densest grid cell; over the run, the maximum offset."""
    from subsearch_env.plots import final_cell_counts

    t = np.asarray(tr.times_s)
    pos = np.asarray(tr.positions)
    x0, y0 = scenario.initial_position_m[:2]
    per_time = []
    for h in times_h:
        k = int(np.argmin(np.abs(t - h * 3600.0)))
        xy = pos[k, :, :2]
        d = np.hypot(xy[:, 0] - x0, xy[:, 1] - y0)
        rms = float(np.sqrt(np.mean(np.sum((xy - xy.mean(axis=0)) ** 2, axis=1))))
        bins = np.arange(0.0, d.max() + 100.0, 100.0)
        hist, edges = np.histogram(d, bins=bins)
        i = int(np.argmax(hist))
        counts, xe, ye = final_cell_counts(xy, scenario)
        ix, iy = np.unravel_index(int(np.argmax(counts)), counts.shape)
        cell_d = float(np.hypot(0.5 * (xe[ix] + xe[ix + 1]) - x0, 0.5 * (ye[iy] + ye[iy + 1]) - y0))
        per_time.append(
            dict(hours=float(t[k] / 3600.0), rms=rms, max=float(d.max()),
                 median=float(np.median(d)), mode=float(0.5 * (edges[i] + edges[i + 1])),
                 cell=cell_d, cell_p=float(counts.max()) / len(d),
                 inside=float(counts.sum()) / len(d))
        )
    all_d = np.hypot(pos[..., 0] - x0, pos[..., 1] - y0)
    rest = np.asarray(tr.resting)
    return dict(times=per_time, max_offset=float(all_d.max()),
                resting=float(rest[-1].mean()), depth=float(-pos[-1, :, 2].mean()))


def _density_figure(runs: dict[str, Any], scenario, path: Path) -> None:
    """Fig 6 analogue: position density at several times (rows: the two readings), and the
    distribution of the distance from the start."""
    from matplotlib.figure import Figure

    from subsearch_env.plots import save_figure

    n_t = len(TIMES_H)
    fig = Figure(figsize=(3.2 * (n_t + 1), 6.4), layout="constrained")
    axes = fig.subplots(2, n_t + 1, squeeze=False)
    x0, y0 = scenario.initial_position_m[:2]
    g = scenario.cell_size_m
    for r, (reading, tr) in enumerate(runs.items()):
        t = np.asarray(tr.times_s)
        pos = np.asarray(tr.positions)
        for c, h in enumerate(TIMES_H):
            k = int(np.argmin(np.abs(t - h * 3600.0)))
            dx = (pos[k, :, 0] - x0) / 1000.0  # km from the start
            dy = (pos[k, :, 1] - y0) / 1000.0
            half = max(float(np.max(np.abs(np.r_[dx, dy]))), g / 1000.0)
            half = g / 1000.0 * math.ceil(half / (g / 1000.0))
            edges = np.arange(-half, half + 1e-9, g / 1000.0)
            hist, xe, ye = np.histogram2d(dx, dy, bins=(edges, edges))
            ax = axes[r, c]
            px, py = (x0 - PAPER_ORIGIN_M[0]) / 1000.0, (y0 - PAPER_ORIGIN_M[1]) / 1000.0
            mesh = ax.pcolormesh(xe + px, ye + py, np.ma.masked_equal(hist.T / len(dx), 0),
                                 cmap="magma_r", shading="flat")
            ax.plot(px, py, "*", color="tab:cyan", mec="k", ms=10)
            ax.set_aspect("equal")
            ax.set_title(f"{READING_LABEL[reading].split(' (')[0]}, {t[k] / 3600:.3g} h",
                         fontsize=8)
            ax.set_xlabel("x (km, paper frame)", fontsize=8)
            if c == 0:
                ax.set_ylabel("y (km, paper frame)", fontsize=8)
            fig.colorbar(mesh, ax=ax, shrink=0.7, label="probability per 300 m cell")
        ax = axes[r, n_t]
        for h in TIMES_H:
            k = int(np.argmin(np.abs(t - h * 3600.0)))
            d = np.hypot(pos[k, :, 0] - x0, pos[k, :, 1] - y0) / 1000.0
            ax.hist(d, bins=40, density=True, histtype="step", label=f"{t[k] / 3600:.3g} h")
        ax.axvline(PAPER["drop_point_km"], color="k", ls="--", lw=1, label="paper: ~1 km")
        ax.set_xlabel("distance from the start (km)", fontsize=8)
        ax.set_ylabel("probability density (1/km)", fontsize=8)
        ax.set_title("distance distribution", fontsize=8)
        ax.legend(fontsize=7)
    fig.suptitle(f"Position density of '{scenario.name}' (paper Fig 6) under both readings",
                 fontsize=11)
    save_figure(fig, path)


def run_drift(out: Path, particles: int, hours: float, seed: int, bar,
              figures: bool = True) -> dict[str, Any]:
    """The §4.2 runs: every case under both readings; figures and statistics."""
    from subsearch_env.drift import simulate
    from subsearch_env.plots import plot_drift
    from subsearch_env.scenario import load_scenario
    from train.simulate import output_times

    duration = hours * 3600.0
    times = output_times(duration, 600.0)
    stats: dict[tuple[str, str], dict[str, Any]] = {}
    names: dict[tuple[str, str], str] = {}
    density_runs: dict[str, Any] = {}
    finals: dict[tuple[str, str], np.ndarray] = {}
    velocities: dict[str, np.ndarray] = {}
    for key, _title, preset, over in drift_cases():
        for reading, tau in READINGS.items():
            scn = load_scenario(preset, **over, perturbation_correlation_s=tau)
            # one seed for every case: the same perturbation draws (common random numbers),
            # so two cases differ only by their initial conditions
            tr = simulate(scn, n_particles=particles, duration_s=duration, seed=seed,
                          output_times_s=times)
            stats[key, reading] = _drift_stats(tr, scn, (*TIMES_H[:-1], hours))
            finals[key, reading] = np.asarray(tr.positions[-1, :, :2])
            if key != "sink43" and (key in ("neutral", "drift") or reading == "constant"):
                names[key, reading] = f"fig4-7_{key}_{reading}.png"
                if figures:
                    plot_drift(tr, scn, path=out / names[key, reading], seed=seed)
            if key == "drift":
                density_runs[reading] = tr
                density_scn = scn
            velocities[key] = np.asarray(scn.initial_velocity_ms[:2])
            bar.update(1)
    if figures:
        _density_figure(density_runs, density_scn, out / "fig6_density.png")
    # what an initial horizontal velocity changes, particle by particle (same draws)
    shifts = {}
    for moved, still in (("drift", "neutral"), ("sink7b", "sink7a")):
        v = velocities[moved] - velocities[still]
        u = v / np.linalg.norm(v)
        for reading in READINGS:
            d = finals[moved, reading] - finals[still, reading]
            shifts[moved, reading] = dict(mean=float(np.mean(np.hypot(d[:, 0], d[:, 1]))),
                                          along=float(np.mean(d @ u)))
    return dict(stats=stats, figures=names, hours=hours, particles=particles,
                shifts=shifts)


def drift_section(res: dict[str, Any]) -> list[str]:
    st, figs, hours = res["stats"], res["figures"], res["hours"]
    p = PAPER
    lines = [
        "## 1. §4.2 Monte Carlo drift (Figs 4-7)",
        "",
        f"{res['particles']:,} particles per run (paper: 1,000), {hours:g} h after the loss "
        "of contact, integration step 60 s, recorded every 10 min; current perturbation speed "
        "uniform in [0.05, 0.30] m/s with a uniform heading (the paper's values, read as m/s), "
        "no mean current. Distances are horizontal, from the last known position.",
        "",
        "The paper's sentence \"the current disturbance factor is introduced with a velocity "
        "of [0.05, 0.30]\" has two readings, and every run is made under both:",
        "",
        f"- **{READING_LABEL['constant']}**: each particle keeps its perturbation for the "
        "whole run (a particle moves at 0.05-0.30 m/s in a fixed direction);",
        f"- **{READING_LABEL['redrawn']}**: `perturbation_correlation_s = 60`, an "
        "Ornstein-Uhlenbeck perturbation with the same variance and a one-minute correlation "
        "time, close to a fresh draw at every 60 s step (a random walk with an effective "
        "diffusivity of about 1 m²/s).",
        "",
        f"Paper (§4.2, printed): maximum horizontal offset \"about {p['max_offset_km']} km\" "
        f"(neutral, zero initial velocity); most probable drop point at \"nearly "
        f"{p['drop_point_km']:g} km\" from the start; §4.3: the sinking case is searched "
        f"\"within {p['sinking_search_km'][0]} to {p['sinking_search_km'][1]} km\", the "
        f"neutral case from \"a {p['neutral_search_radius_km']:g} km radius\".",
        "",
        f"At {hours:g} h (max offset: over the whole run; mode: the most probable distance, "
        "100 m bins; densest cell: the 300 m cell holding the most particles, its distance "
        "and share):",
        "",
    ]
    rows = []
    for key, title, _preset, _over in drift_cases():
        for reading in READINGS:
            s = st[key, reading]
            last = s["times"][-1]
            rows.append([
                title, READING_LABEL[reading], _km(last["rms"]), _km(s["max_offset"]),
                _km(last["median"]), _km(last["mode"]),
                f"{_km(last['cell'])} ({_pct(last['cell_p'])})",
                f"{s['depth']:,.0f} m ({_pct(s['resting'], 0)} on the seabed)",
            ])
    lines += _table(
        ["case", "perturbation", "rms radius (km)", "max offset (km)", "median distance (km)",
         "mode of distance (km)", "densest cell (km)", "final depth"], rows)
    lines += [
        "",
        "The neutral case with zero initial velocity over time (distances in km):",
        "",
    ]
    rows = []
    for reading in READINGS:
        for t in st["neutral", reading]["times"]:
            rows.append([READING_LABEL[reading], f"{t['hours']:.3g}", _km(t["rms"]),
                         _km(t["max"]), _km(t["median"]), _km(t["mode"]),
                         _pct(t["inside"])])
    lines += _table(["perturbation", "time (h)", "rms radius", "max distance",
                     "median distance", "mode of distance", "inside the 14.4 km grid"], rows)
    neutral_c, neutral_r = st["neutral", "constant"], st["neutral", "redrawn"]
    sink_c, sink_r = st["sink43", "constant"], st["sink43", "redrawn"]
    lines += [
        "",
        "Figures (local frame: add (3.2, 4.2) km to the paper's coordinates; each shows a "
        "sample of 3-D tracks, the XOY and XOZ projections of every trajectory point and the "
        "final-position density on the 300 m grid):",
        "",
    ]
    for (key, reading), name in figs.items():
        title = next(t for k, t, _, _ in drift_cases() if k == key)
        lines.append(f"- {title}, {READING_LABEL[reading]}: ![{key} {reading}]({name})")
    lines += [
        "- Fig 6 analogue, the position density of the [0.1, 0.2, 0] case at "
        f"{', '.join(f'{h:g}' for h in TIMES_H[:-1])} and {hours:g} h under both readings, "
        "and the distribution of the distance from the start: ![Fig 6](fig6_density.png)",
        "",
        "**Which reading the presets use.** Under the constant reading the neutral cloud's "
        f"maximum offset is {_km(neutral_c['max_offset'])} km after {hours:g} h, "
        f"{neutral_c['max_offset'] / 1000 / p['max_offset_km']:.0f} times the paper's "
        f"{p['max_offset_km']} km; redrawn every minute it is "
        f"{_km(neutral_r['max_offset'])} km with an rms radius of "
        f"{_km(neutral_r['times'][-1]['rms'])} km, the paper's scale; the §4.3 sinking "
        f"case comes to rest within {_km(sink_c['max_offset'])} km (constant) or "
        f"{_km(sink_r['max_offset'])} km (redrawn) of its start (paper: 0.3-0.5 km). "
        "The presets nevertheless keep the constant reading as their default: it is what "
        "the paper writes (each of its 1,000 particles gets a perturbation velocity in "
        "[0.05, 0.30]; nothing says it changes), the redrawn reading's spread is set by a "
        "correlation time the paper never gives (the 60 s here is our integration step, "
        "not a measured property of the Ionian Sea), and the paper's search results "
        "(Table 1: low success that grows with every extra sonar up to four) are matched "
        "in shape only by the wide constant-reading cloud (Section 3: under the redrawn "
        "reading a single sonar almost always succeeds). The 0.3 km figure is what "
        "0.30 m/s gives in about 17 minutes; it does not follow from the paper's own "
        "parameters over its search window. Use `--set perturbation_correlation_s=60` "
        "(or the TOML field) for the other reading.",
        "",
        "**Initial velocity.** With the same perturbation draws, the initial velocity "
        "[0.1, 0.2, 0] moves each particle by "
        f"{res['shifts']['drift', 'constant']['mean']:.1f} m on average after {hours:g} h "
        f"({res['shifts']['drift', 'constant']['along']:.1f} m along the velocity; "
        f"redrawn reading: {res['shifts']['drift', 'redrawn']['mean']:.1f} m), against "
        f"a cloud of rms radius {_km(st['drift', 'constant']['times'][-1]['rms'])} km: "
        "with quadratic drag (C_d = 1, A = 10 m²) the initial velocity decays within a "
        "minute, so the paper's shift \"in the direction of the initial velocity\" (Fig 5b, "
        "6) does not follow from a model with drag. Likewise Fig 7b's horizontal [1, 2] m/s "
        f"moves the resting points by {res['shifts']['sink7b', 'constant']['mean']:.1f} m "
        f"on average ({res['shifts']['sink7b', 'constant']['along']:.1f} m along it) "
        "against Fig 7a: the "
        "drag stops it within seconds (the paper: \"the dynamic change of the horizontal "
        "direction velocity is small during the sinking time\").",
        "",
    ]
    return lines


# ---------------------------------------------------------------------------------------
# §4.3: Fig 9 (two sonars at the text's positions)
# ---------------------------------------------------------------------------------------
def play_placed(scenario, starts_m: Sequence[tuple[float, float]], seeds: Sequence[int],
                policy: str = "greedy") -> dict[str, Any]:
    """Play ``policy`` with K = len(starts_m) sonars, sonar k starting in the cell of
    ``starts_m[k]`` (the multi-sonar env starts the whole team in one cell, so the cells are
    set right after each reset, before the first observation is used). Returns the
    detection times (s since t0, NaN if missed) and the first episode's tracks, beliefs and
    target path."""
    from agents import make_policy
    from subsearch_env import parallel_env
    from subsearch_env.grid import Grid
    from train.evaluate import policy_seed

    K = len(starts_m)
    env = parallel_env(n_sonars=K, scenario=scenario)
    core = env.unwrapped.core
    grid = Grid.from_scenario(core.scenario)
    ix, iy = grid.nearest_cell([p[0] for p in starts_m], [p[1] for p in starts_m])
    cells = np.asarray(ix + core.nx * iy, dtype=np.int64)
    pol = make_policy(policy, env=env)
    t0 = core.scenario.t0_s
    ttd = np.full(len(seeds), np.nan)
    first: dict[str, Any] = {}
    for i, s in enumerate(seeds):
        env.reset(seed=int(s))
        core.sonar_cell[0, :] = cells
        core.track[0, :, :] = cells
        obs, infos = env._observations(), env._infos()
        pol.reset(seed=policy_seed(int(s)))
        tracks, beliefs = [cells.copy()], [core.belief[0].copy()]
        last = infos
        while env.agents:
            actions = pol.act(obs, {a: {k: v for k, v in inf.items() if k != "target_cell"}
                                    for a, inf in infos.items()})
            obs, _, _, _, infos = env.step(actions)
            last = infos
            tracks.append(core.sonar_cell[0].copy())
            beliefs.append(core.belief[0].copy())
        info = next(iter(last.values()))
        if info["detected"]:
            ttd[i] = float(info["elapsed_s"]) - t0
        if i == 0:
            first = dict(tracks=np.array(tracks), beliefs=np.array(beliefs),
                         target_xy=core.episodes[0].targets_xy[0].copy(),
                         times_s=np.asarray(core.episodes[0].times_s).copy(),
                         detected=bool(info["detected"]), seed=int(s))
    env.close()
    return dict(ttd=ttd, first=first, cells=cells)


def _track_figure(res: dict[str, Any], scenario, path: Path) -> None:
    """Fig 9a analogue: the prior at t0 with the sonars' greedy tracks and the target."""
    from matplotlib.figure import Figure

    from subsearch_env.plots import save_figure

    f = res["first"]
    nx, ny = scenario.grid_shape
    g = scenario.cell_size_m / 1000.0
    ox, oy = PAPER_ORIGIN_M[0] / 1000.0, PAPER_ORIGIN_M[1] / 1000.0
    fig = Figure(figsize=(12.0, 5.6), layout="constrained")
    axes = fig.subplots(1, 2)
    for ax, (label, belief) in zip(
        axes, (("prior at t0 (first search)", f["beliefs"][0]),
               (f"belief after the last step ({len(f['beliefs']) - 1} steps)", f["beliefs"][-1])),
        strict=True,
    ):
        b = belief.reshape(ny, nx)
        xe = np.arange(nx + 1) * g - ox
        ye = np.arange(ny + 1) * g - oy
        mesh = ax.pcolormesh(xe, ye, np.ma.masked_less_equal(b, 1e-6), cmap="viridis",
                             shading="flat")
        fig.colorbar(mesh, ax=ax, shrink=0.85, label="belief (probability per cell)")
        for k in range(f["tracks"].shape[1]):
            cx = (f["tracks"][:, k] % nx + 0.5) * g - ox
            cy = (f["tracks"][:, k] // nx + 0.5) * g - oy
            ax.plot(cx, cy, "-o", ms=3, lw=1.5, label=f"sonar {k + 1} track")
            ax.plot(cx[0], cy[0], "s", ms=9, mfc="none", mec="w", mew=2)
        txy = f["target_xy"]
        ax.plot(txy[:, 0] / 1000.0 - ox, txy[:, 1] / 1000.0 - oy, "r-", lw=1, label="target")
        ax.plot(txy[-1, 0] / 1000.0 - ox, txy[-1, 1] / 1000.0 - oy, "rx", ms=9)
        x0, y0 = scenario.initial_position_m[:2]
        ax.plot(x0 / 1000.0 - ox, y0 / 1000.0 - oy, "*", color="tab:cyan", mec="k", ms=12,
                label="last known position")
        xs = np.r_[f["tracks"].ravel() % nx] * g - ox
        ys = np.r_[f["tracks"].ravel() // nx] * g - oy
        ax.set_xlim(min(xs.min(), txy[:, 0].min() / 1000 - ox) - 1.0,
                    max(xs.max(), txy[:, 0].max() / 1000 - ox) + 1.5)
        ax.set_ylim(min(ys.min(), txy[:, 1].min() / 1000 - oy) - 1.0,
                    max(ys.max(), txy[:, 1].max() / 1000 - oy) + 1.5)
        ax.set_aspect("equal")
        ax.set_xlabel("x (km, paper frame)")
        ax.set_ylabel("y (km, paper frame)")
        ax.set_title(label, fontsize=10)
        ax.legend(fontsize=7, loc="upper left")
    found = "found" if f["detected"] else "not found"
    fig.suptitle(f"Greedy search with two sonars (paper Fig 9a), episode seed {f['seed']}: "
                 f"target {found}", fontsize=11)
    save_figure(fig, path)


def _time_curve(ttd_s: np.ndarray, scenario, steps: int) -> tuple[np.ndarray, ...]:
    """Times (h since the accident) of the step ends, per-step detection probability and
    the cumulative probability of detection by then."""
    t = scenario.t0_s + np.arange(steps + 1) * scenario.step_s
    n = len(ttd_s)
    done = np.sort(ttd_s[np.isfinite(ttd_s)]) + scenario.t0_s
    cum = np.searchsorted(done, t + 1e-6, side="right") / max(n, 1)
    per = np.diff(cum, prepend=0.0)
    return t / 3600.0, per, cum


def _time_figure(hours, per, cum, fit: BoltzmannFit, path: Path, title: str) -> None:
    from matplotlib.figure import Figure

    from subsearch_env.plots import save_figure

    fig = Figure(figsize=(12.0, 4.6), layout="constrained")
    a, b = fig.subplots(1, 2)
    width = (hours[1] - hours[0]) if len(hours) > 1 else 0.5
    a.bar(hours[1:] - width / 2, per[1:], width=width * 0.9, color="tab:blue")
    a.axvline(PAPER["peak_time_h"], color="k", ls="--", lw=1, label="paper: peak ~2 h")
    a.axvline(PAPER["drop_time_h"], color="k", ls=":", lw=1, label="paper: drop after 8 h")
    a.set_xlabel("time since the accident (h)")
    a.set_ylabel("probability of detection in the interval")
    a.set_title("(Fig 9b) detection probability per 30-min search interval", fontsize=10)
    a.legend(fontsize=8)
    b.plot(hours, cum, "o", label="cumulative (simulated)")
    if fit.ok:
        xs = np.linspace(0.0, hours[-1], 200)
        b.plot(xs, boltzmann(xs, *fit.params), "-", label=f"Boltzmann fit, R² = {fit.r2:.3f}")
    b.set_xlabel("allowed time since the accident (h)")
    b.set_ylabel("probability of successful search")
    b.set_ylim(0.0, 1.02)
    b.set_title("(Fig 10 left) cumulative probability and Boltzmann fit", fontsize=10)
    b.legend(fontsize=8)
    for ax in (a, b):
        ax.grid(alpha=0.3)
    fig.suptitle(title, fontsize=11)
    save_figure(fig, path)


def run_fig9(out: Path, episodes: int, seed: int, bar, figures: bool = True) -> dict[str, Any]:
    from subsearch_env.scenario import load_scenario
    from train.evaluate import episode_seeds

    res: dict[str, Any] = {}
    starts = [(x * 1000.0 + PAPER_ORIGIN_M[0], y * 1000.0 + PAPER_ORIGIN_M[1])
              for x, y, _ in PAPER["fig9_sonars_km"]]
    seeds = episode_seeds(seed, episodes)
    for reading, tau in READINGS.items():
        scn = load_scenario("paper-sinking", horizon_steps=FIG9_HORIZON_STEPS,
                            perturbation_correlation_s=tau)
        played = play_placed(scn, starts, seeds)
        hours, per, cum = _time_curve(played["ttd"], scn, FIG9_HORIZON_STEPS)
        fit = boltzmann_fit(np.r_[0.0, hours], np.r_[0.0, cum])  # t = 0: nothing found yet
        tag = f"fig9_{reading}"
        if figures:
            _track_figure(played, scn, out / f"{tag}_track.png")
            _time_figure(hours, per, cum, fit, out / f"{tag}_time.png",
                         f"paper-sinking, two greedy sonars at [4.8, 5] and [4.2, 5] km, "
                         f"{episodes} episodes, perturbation {READING_LABEL[reading]}")
        res[reading] = dict(hours=hours, per=per, cum=cum, fit=fit, tag=tag,
                            success=float(np.isfinite(played["ttd"]).mean()),
                            cells=played["cells"], n=episodes)
        bar.update(1)
    res["starts"] = starts
    return res


def fig9_section(res: dict[str, Any]) -> list[str]:
    from subsearch_env.scenario import load_scenario

    scn = load_scenario("paper-sinking")
    nx = scn.grid_shape[0]
    s0, s1 = res["starts"]
    cells = res["constant"]["cells"]
    lines = [
        "## 2. §4.3 search with two sonars (Fig 9, Fig 10 left)",
        "",
        "The §4.3 scenario is the preset `paper-sinking` (start [4, 5, -1] km, velocity "
        "[-0.1, -0.2, -0.3] m/s, sinking acceleration 0.2 m/s² at release, seabed at 3 km; "
        "grid search with t0 = 20 min, t_i = 30 min, m_p = 0.2; the Poisson prior of eq 4-5 "
        "centred on the drift forecast, Bayes updates with q = 1). Two greedy sonars start "
        f"at the text's [4.8, 5, -1] and [4.2, 5, -1] km (cells ({cells[0] % nx}, "
        f"{cells[0] // nx}) and ({cells[1] % nx}, {cells[1] // nx}) of the 300 m grid). "
        f"These runs search {FIG9_HORIZON_STEPS} intervals (to "
        f"{(scn.t0_s + FIG9_HORIZON_STEPS * scn.step_s) / 3600:.3g} h) instead of the "
        "paper's n = 10 so that the time axis reaches past the paper's 8 h.",
        "",
        f"Paper (§4.3, printed): the probability of finding the submersible \"is greatest "
        f"about {PAPER['peak_time_h']:g} hours after the failure\" and \"decreases "
        f"significantly {PAPER['drop_time_h']:g} hours after the accident\"; the cumulative "
        "probability follows a Boltzmann curve (Fig 10 left; its parameters are not printed).",
        "",
    ]
    rows = []
    for reading in READINGS:
        r = res[reading]
        peak = int(np.argmax(r["per"][1:])) + 1
        late = r["per"][r["hours"] > PAPER["drop_time_h"]]
        rows.append([READING_LABEL[reading], str(r["n"]), _pct(r["success"]),
                     f"{r['hours'][peak]:.2f} h ({_pct(r['per'][peak])})",
                     _pct(float(late.sum()) if late.size else 0.0)])
    lines += _table(["perturbation", "episodes", f"found within {FIG9_HORIZON_STEPS} "
                     "intervals", "interval of most detections (share)",
                     "detections after 8 h"], rows)
    for reading in READINGS:
        r = res[reading]
        lines += [
            "",
            f"Boltzmann fit of the cumulative probability P(t), t in hours since the "
            f"accident, perturbation {READING_LABEL[reading]} "
            "(P = A2 + (A1 - A2) / (1 + exp((t - x0) / dx)); `scipy.optimize.curve_fit`, "
            "standard errors from the covariance):",
            "",
            *_fit_rows(r["fit"], {"x0": " (h)", "dx": " (h)"}),
            "",
            f"![Fig 9a {reading}]({r['tag']}_track.png)",
            "",
            f"![Fig 9b and Fig 10 left {reading}]({r['tag']}_time.png)",
        ]
    c = res["constant"]
    peak = int(np.argmax(c["per"][1:])) + 1
    late = float(c["per"][c["hours"] > PAPER["drop_time_h"]].sum())
    by8 = float(c["cum"][c["hours"] <= PAPER["drop_time_h"]][-1])
    lines += [
        "",
        f"Under the presets' reading the interval with the most detections ends at "
        f"{c['hours'][peak]:.2f} h after the accident (paper: about "
        f"{PAPER['peak_time_h']:g} h); {_pct(by8)} of the episodes are found by 8 h and the "
        f"intervals after 8 h add {_pct(late)} (paper: the probability \"decreases "
        "significantly\" after 8 h)."
        + (" Our first search starts at t0 = 20 min beside the resting vehicle, so the "
           "first intervals carry the most detections; the paper does not say where its "
           "sonars were at t0 or how long they took to arrive."
           if c["hours"][peak] < 1.5 else ""),
        "",
    ]
    return lines


# ---------------------------------------------------------------------------------------
# Table 1 / Fig 10 right
# ---------------------------------------------------------------------------------------
def _team_value(rec, window_s: float, detection_reward: float, cost_scale: float = 1.0):
    """Per-episode team reward: the detection reward (once, however many sonars) minus the
    equipment cost of the whole team (``rec.cost`` sums the sonars), scaled."""
    ttd = np.where(rec.detected, rec.time_to_detect_s, window_s)
    reward = np.where(rec.detected, detection_reward * (1.0 - ttd / window_s), 0.0)
    return reward - cost_scale * rec.cost


def run_table1(episodes: int, seed: int, bar) -> dict[str, Any]:
    from subsearch_env.scenario import load_scenario
    from train.evaluate import evaluate

    out: dict[str, Any] = {}
    for reading, tau in READINGS.items():
        runs = {}
        for k in range(1, 6):
            runs[k] = evaluate("paper-sinking", ["greedy"], episodes=episodes, seed=seed,
                               sonars=k, overrides={"perturbation_correlation_s": tau})
            bar.update(1)
        out[reading] = runs
    out["scenario"] = load_scenario("paper-sinking")
    return out


def _sonar_figure(res: dict[str, Any], fits: dict[str, BoltzmannFit], path: Path) -> None:
    from matplotlib.figure import Figure

    from subsearch_env.plots import save_figure

    fig = Figure(figsize=(7.5, 4.8), layout="constrained")
    ax = fig.add_subplot()
    ks = np.arange(1, 6)
    ax.plot(ks, PAPER["table1"], "ks--", label="paper, Table 1 (printed)")
    for reading in READINGS:
        e = [res[reading][k].summary["greedy"] for k in ks]
        p = np.array([v["success_rate"] for v in e])
        lo = p - np.array([v["success_ci"][0] for v in e])
        hi = np.array([v["success_ci"][1] for v in e]) - p
        line = ax.errorbar(ks, p, yerr=[lo, hi], fmt="o", capsize=3,
                           label=f"greedy, {READING_LABEL[reading]}")
        fit = fits[reading]
        if fit.ok:
            xs = np.linspace(0.0, 5.0, 200)
            ax.plot(xs, boltzmann(xs, *fit.params), "-", color=line[0].get_color(), lw=1,
                    label=f"Boltzmann fit, R² = {fit.r2:.3f}")
    ax.set_xlabel("number of sonars")
    ax.set_ylabel("probability of finding the submersible")
    ax.set_xticks(range(0, 6))
    ax.set_ylim(0.0, 1.05)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("Table 1 / Fig 10 right: success against the number of sonars (95% CIs)",
                 fontsize=10)
    save_figure(fig, path)


def table1_section(res: dict[str, Any], out: Path, seed: int, figures: bool = True) -> list[str]:
    from train.evaluate import bootstrap_ci

    scn = res["scenario"]
    ev1 = res["constant"][1]
    window, episodes = ev1.window_s, ev1.episodes
    lines = [
        "## 3. Table 1 and Fig 10 right: the number of sonars",
        "",
        f"`paper-sinking` (the §4.3 scenario, n = {scn.horizon_steps} intervals of 30 min "
        f"from t0 = 20 min), K = 1-5 greedy sonars (SK150, `move` actions, all starting in "
        f"the last known position's cell; jointly planned: K distinct most probable cells), "
        f"{episodes} seeded episodes per K (the same targets for every K), 95% bootstrap CIs; "
        "Δ is the paired gain of one more sonar on the same episodes. Played by "
        "`subsearch evaluate --scenario paper-sinking --sonars K`.",
        "",
    ]
    fits: dict[str, BoltzmannFit] = {}
    best: dict[str, int] = {}
    best_by_price: dict[str, dict[float, int]] = {}
    rows = []
    for reading in READINGS:
        runs = res[reading]
        rec = {k: runs[k].records["greedy"] for k in runs}
        values = {k: _team_value(rec[k], window, scn.detection_reward) for k in runs}
        ks = list(runs)
        p = [runs[k].summary["greedy"]["success_rate"] for k in ks]
        fits[reading] = boltzmann_fit([0, *ks], [0.0, *p])
        best[reading] = max(ks, key=lambda k: (float(values[k].mean()), -k))
        for i, k in enumerate(ks):
            e = runs[k].summary["greedy"]
            lo, hi = e["success_ci"]
            if k > 1:
                d = rec[k].detected.astype(float) - rec[k - 1].detected.astype(float)
                dlo, dhi = bootstrap_ci(d, seed + 7 * k)
                delta = f"{100 * d.mean():+.1f} [{100 * dlo:+.1f}, {100 * dhi:+.1f}] pp"
                if dlo > 0:
                    delta += " (separated)"
            else:
                delta = "—"
            v = values[k]
            vlo, vhi = bootstrap_ci(v, seed + 13 * k)
            rows.append([
                READING_LABEL[reading] if i == 0 else "", str(k),
                _pct(PAPER["table1"][i], 2) if reading == "constant" else "",
                f"{_pct(e['success_rate'])} [{_pct(lo)}, {_pct(hi)}]", delta,
                _num(e["mean_time_to_detect_s"] / 3600.0, "{:.2f}"),
                _num(float(np.mean(rec[k].cost)), "{:.3f}"),
                f"{v.mean():.3f} [{vlo:.3f}, {vhi:.3f}]",
            ])
    lines += _table(["perturbation", "sonars", "paper (Table 1)", "success [95% CI]",
                     "Δ vs one sonar fewer [95% CI]", "mean time to detect (h)",
                     "team cost", "expected team reward [95% CI]"], rows)
    lines += [
        "",
        "Team reward: the detection reward 1 - (t - t0)/(horizon - t0) (once, however "
        f"many sonars) minus the team's equipment cost, cost_weight = {scn.cost_weight} "
        "times each sonar's eq-11 normalised cost per interval (the environments' reward).",
        "",
        "Number of sonars that maximises the expected team reward, by price of sonar time "
        "(cost_weight; the costs scale linearly, so one set of episodes serves every price; "
        f"paper: {PAPER['best_sonars']}):",
        "",
    ]
    rows = []
    for reading in READINGS:
        runs = res[reading]
        rec = {k: runs[k].records["greedy"] for k in runs}
        cells = []
        best_by_price[reading] = {}
        for w in COST_WEIGHTS:
            scale = w / scn.cost_weight
            vals = {k: float(_team_value(rec[k], window, scn.detection_reward, scale).mean())
                    for k in rec}
            kb = max(vals, key=lambda k: (vals[k], -k))
            best_by_price[reading][w] = kb
            cells.append(f"{kb} ({vals[kb]:.3f})")
        rows.append([READING_LABEL[reading], *cells])
    lines += _table(["perturbation", *(f"cost_weight {w:g}" for w in COST_WEIGHTS)], rows)
    for reading in READINGS:
        lines += [
            "",
            f"Boltzmann fit of success against the number of sonars K (with P(0) = 0), "
            f"perturbation {READING_LABEL[reading]}:",
            "",
            *_fit_rows(fits[reading], {"x0": " (sonars)", "dx": " (sonars)"}),
        ]
    if figures:
        _sonar_figure(res, fits, out / "fig10_sonars.png")
    c = res["constant"]
    p1 = c[1].summary["greedy"]["success_rate"]
    gains = np.diff([c[k].summary["greedy"]["success_rate"] for k in sorted(c)])
    shrinking = bool(np.all(np.diff(gains) < 0))
    fours = [w for w, kb in best_by_price["constant"].items() if kb == PAPER["best_sonars"]]
    lines += [
        "",
        "![Table 1 / Fig 10 right](fig10_sonars.png)",
        "",
        f"Our success rates are far above the printed ones (one sonar: {_pct(p1)} against "
        f"{_pct(PAPER['table1'][0], 2)}) under either reading. The paper does not give what "
        "its Table 1 counts as a success, its sonars' starting points, sweep, speed or "
        "detection probability, or the target model behind its 2.87%; with q = 1 per 300 m "
        "cell and a target that comes to rest within a kilometre of its start, the paper's "
        "own grid search finds it far more often. Under the constant reading "
        + ("each extra sonar adds less than the one before: diminishing returns, as in "
           "the paper's Table 1, which levels off from 4 to 5 sonars. " if shrinking else
           "the gains per extra sonar do not shrink steadily (the paper's Table 1 levels "
           "off from 4 to 5 sonars). ")
        + "The best team size under the environments' price (cost_weight "
        f"{scn.cost_weight}) is {best['constant']} (constant) / {best['redrawn']} "
        f"(redrawn); the paper's {PAPER['best_sonars']} is the best under the constant "
        "reading at cost_weight "
        + (", ".join(f"{w:g}" for w in fours) if fours else "none of the prices above")
        + ", and the paper does not say how it priced a sonar against a find.",
        "",
    ]
    return lines


# ---------------------------------------------------------------------------------------
# Table 2
# ---------------------------------------------------------------------------------------
def table2_section() -> list[str]:
    from subsearch_env.economics import cost_benefit
    from subsearch_env.sensors import FUNCTIONS, load_catalog

    cat = load_catalog()
    rows = []
    best = {}
    for function in FUNCTIONS:
        res = cost_benefit(cat, function)
        best[function] = (max(res, key=lambda r: r.cer), max(
            (r for r in res if r.printed_cer is not None), key=lambda r: r.printed_cer))
        for r in res:
            eq = cat[r.key]
            rows.append([eq.name, function, f"{eq.total_cost_usd:,.0f}",
                         f"{eq.detection_range_m:g}", f"{eq.stability:g}",
                         f"{eq.feasibility:g}", f"{r.benefit:.4f}", f"{r.cost:.4f}",
                         f"{r.cer:.3f}", _num(r.printed_cer)])
    lines = [
        "## 4. Table 2: equipment cost-effectiveness (eq 7-13)",
        "",
        "CER = E / C by the entropy weight method (eq 7-10) within each function group, "
        "E_i = Σ_j W_j p_ij over D, S, F, C_i = (C1 + C2)_i / Σ_group (C1 + C2) "
        "(`subsearch economics`, `subsearch_env.economics`). The last column is the "
        "paper's printed CER.",
        "",
        *_table(["equipment", "function", "C1 + C2 (USD)", "D (m)", "S", "F", "E", "C",
                 "CER (eq 7-13)", "CER (paper, printed)"], rows),
        "",
    ]
    for function, (ours, printed) in best.items():
        lines.append(f"- {function}: best by the formulas **{ours.name}** (CER {ours.cer:.3f});"
                     f" printed best {printed.name} ({printed.printed_cer:.3f}).")
    lines += [
        "",
        "The printed column does not follow from the paper's own formulas (pooling the "
        "groups, adding cost as a fourth indicator or equal weights do not reproduce it "
        "either; see `subsearch_env/economics.py`). The deep-diving survival boat, printed "
        "best for rescue at 2.367, costs 26 times the other rescue options for a benefit "
        "score that is not 26 times larger, so eq 12 ranks it last. We implement the "
        "formulas and fit nothing to the print.",
        "",
    ]
    return lines


# ---------------------------------------------------------------------------------------
# other policies on §4.3
# ---------------------------------------------------------------------------------------
def run_policies(out: Path, episodes: int, seed: int, bar,
                 figures: bool = True) -> dict[str, Any]:
    import json

    from agents import POLICIES
    from agents.ppo import card_path, pretrained_path
    from subsearch_env.scenario import load_scenario
    from train.evaluate import DEFAULT_POLICIES, evaluate

    # a learned policy plays where a shipped model of its team size fits the case's grid
    grid = list(load_scenario("paper-sinking").grid_shape)
    # the planner plans on a particle cloud: the paper's cases keep its Poisson belief
    names = [n for n in dict.fromkeys((*DEFAULT_POLICIES, "oracle"))
             if n in POLICIES and n != "planner"]
    res, learned, unfit = {}, [], {}
    for k in (1, 3):
        path = pretrained_path(k)
        fits = False
        if path is not None and path.is_file():
            net = json.loads(card_path(path).read_text())["network"]
            fits = [net["nx"], net["ny"]] == grid
            if not fits:
                unfit[k] = (net["nx"], net["ny"])
        here = names if fits else [n for n in names if n != "ppo"]
        if fits:
            learned.append(k)
        ev = evaluate("paper-sinking", here, episodes=episodes, seed=seed, sonars=k)
        if figures:
            ev.write(plot_path=out / f"policies_{k}.png")
        res[k] = ev
        bar.update(1)
    return dict(runs=res, names=names, learned=learned, unfit=unfit, grid=grid)


def policies_section(res: dict[str, Any]) -> list[str]:
    lines = [
        "## 5. The §4.3 case with the other policies",
        "",
        "The paper searches with the greedy rule alone. The same `paper-sinking` episodes "
        "with the project's other baselines (IAMSAR parallel sweep, expanding square, sector "
        "search; greedy discounted by travel; random), one sonar and the paper's three "
        "(`subsearch evaluate --scenario paper-sinking --sonars K`); Δ is the paired "
        "difference against greedy.",
        "",
    ]
    if "oracle" in res["names"]:
        lines += ["`oracle` knows the target's path: it is the perfect-information bound, "
                  "not a policy a searcher could run.", ""]
    for k, ev in res["runs"].items():
        lines += [f"### {k} sonar{'s' if k > 1 else ''}", "", ev.markdown().rstrip("\n"), "",
                  f"![policies, {k} sonar(s)](policies_{k}.png)", ""]
    g1 = res["runs"][1].summary
    others = {n: e for n, e in g1.items() if n not in ("greedy", "random", "oracle")}
    best = max(others, key=lambda n: others[n]["success_rate"])
    d = others[best]["paired_success_diff_vs_greedy"]
    lines += [
        f"With one sonar the best alternative is `{best}`, "
        f"{100 * d[0]:+.1f} [{100 * d[1]:+.1f}, {100 * d[2]:+.1f}] pp against greedy: "
        + ("the paper's choice of greedy costs nothing measurable here." if d[1] <= 0 <= d[2]
           else ("greedy is beaten here." if d[1] > 0 else "greedy is the best of them.")),
        "Learned policies: " + (
            "the shipped `ppo` policy ("
            + ", ".join(f"{k} sonar{'s' if k > 1 else ''}" for k in res["learned"])
            + ") is in the table above. It was trained on `benchmark`, not on this case (a "
            "different drift, the paper's Poisson belief instead of the particle filter it "
            "saw): read it as a policy played outside its training distribution."
            if res["learned"] else
            "not evaluated: " + ("; ".join(
                f"the shipped {k}-sonar `ppo` was trained on `benchmark`'s {nx} x {ny} grid, "
                f"this case has {res['grid'][0]} x {res['grid'][1]} cells"
                for k, (nx, ny) in res["unfit"].items()) if res["unfit"] else
                "none shipped for these team sizes (`agents/pretrained/`)") + "."),
        "",
    ]
    return lines


# ---------------------------------------------------------------------------------------
# differences
# ---------------------------------------------------------------------------------------
def differences_section(drift: dict[str, Any], table1: dict[str, Any]) -> list[str]:
    st = drift["stats"]
    nc = st["neutral", "constant"]
    p1 = table1["constant"][1].summary["greedy"]["success_rate"]
    return [
        "## 6. Differences from the paper",
        "",
        "Every place where the numbers above differ from the printed ones, and why:",
        "",
        "- **Units.** The paper writes positions in km and leaves velocities and the "
        "\"acceleration\" without units; we read velocities as m/s and the acceleration as "
        "m/s² at release (mapped to a mass excess through the added-mass equation, "
        "`paper-sinking.toml`). Fig 7(a)'s velocity [0, 0, 3] is read as sinking at "
        "3 m/s (z is up here) with Fig 7(b)'s acceleration 2, which the paper gives for (b) "
        "only. (Section 1.)",
        f"- **Offset of 0.3 km.** The paper's perturbation, constant per particle, gives "
        f"{_km(nc['max_offset'])} km after {drift['hours']:g} h; only a perturbation "
        "redrawn every minute (a reading the paper does not state) reaches its scale. "
        "The presets keep the stated reading. (Section 1, Figs 4-7 and 6.)",
        "- **Drop point at about 1 km.** Under the constant reading the distance from the "
        "start is uniform between 0.05 t and 0.30 t (no peak); under the redrawn reading "
        "it peaks at a few hundred metres. Neither has a most probable drop point near "
        "1 km at the paper's times; the paper gives neither the time nor how the point is "
        "defined. (Fig 6 analogue.)",
        "- **Initial velocity.** With quadratic drag an initial velocity decays within a "
        "minute: the clouds of [0, 0, 0] and [0.1, 0.2, 0] (and Fig 7's [1, 2, -3]) differ "
        "by metres, not by the shift the paper draws. The paper gives no drag "
        "coefficient, area or mass; ours are a Titan-class vehicle's (C_d = 1, A = 10 m², "
        "V = 10.1 m³). (Section 1.)",
        f"- **Table 1.** Our greedy finds the target in {_pct(p1)} of the episodes with one "
        f"sonar against the printed {_pct(PAPER['table1'][0], 2)}; the paper does not give "
        "the sonars' start, sweep, speed, detection probability or the definition of "
        "success. The diminishing gain per sonar is reproduced; the best team size depends "
        "on the price of sonar time, which the paper does not give. (Section 3, "
        "Fig 10 right.)",
        "- **Sonar positions.** The environments start a team in one cell; the Fig 9 "
        "runs place the two sonars in the text's cells right after each reset "
        "(`train/paper.py: play_placed`). Table 1 gives no positions: its teams start at "
        "the last known position. (Section 2.)",
        f"- **Search horizon.** Fig 9/10 left run {FIG9_HORIZON_STEPS} intervals (10.3 h) "
        "to show the paper's 8 h mark; everything else keeps n = 10 (5.3 h). (Section 2.)",
        "- **CER.** The printed Table 2 column does not follow from eq 7-13; the "
        "deep-diving boat, printed best for rescue, is the worst by the formulas. "
        "(Section 4.)",
        "- **Grid erratum.** Eq 2's y_G lacks a factor G_s; we use "
        "y_G = INT(N_g / M_g) · G_s + G_s / 2. The paper's ~300 m cells are kept.",
        "- **Frame.** The presets put the paper's origin at (3.2, 4.2) km so that its "
        "[4, 3] km start lies at the centre of a 48 × 48 grid of 300 m cells (14.4 km): a "
        "translation, no number changes.",
        "",
    ]


# ---------------------------------------------------------------------------------------
# the report
# ---------------------------------------------------------------------------------------
def write_report(out: str | Path, *, particles: int = 1000, episodes: int = 1000,
                 policy_episodes: int | None = None, hours: float = 8.0, seed: int = 0,
                 progress: bool = True, figures: bool = True) -> Path:
    """Run every experiment and write ``out/report.md`` with its figures (``figures=False``:
    the same report text without drawing them); returns the path."""
    from tqdm.auto import tqdm

    from subsearch_env.plots import atomic_output

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    policy_episodes = episodes if policy_episodes is None else policy_episodes
    start = time.perf_counter()
    n_drift = len(drift_cases()) * len(READINGS)
    total = n_drift + len(READINGS) + 5 * len(READINGS) + 2
    with tqdm(total=total, disable=not progress, desc="paper", unit="run",
              dynamic_ncols=True) as bar:
        bar.set_postfix_str("§4.2 drift")
        drift = run_drift(out, particles, hours, seed, bar, figures)
        bar.set_postfix_str("§4.3 Fig 9")
        fig9 = run_fig9(out, episodes, seed, bar, figures)
        bar.set_postfix_str("Table 1")
        table1 = run_table1(episodes, seed, bar)
        bar.set_postfix_str("policies")
        policies = run_policies(out, policy_episodes, seed, bar, figures)
    lines = [
        "# The paper's experiments, re-run",
        "",
        "Liu, Chen & Zhang, *Probabilistic Method for Optimizing Submarine Search and Rescue "
        "Strategy Under Environmental Uncertainty*, §4, re-run with subsearch-env. Every "
        "number below comes from this command; the paper's numbers are quoted from its "
        "text and tables and labelled \"paper\".",
        "",
        "```",
        f"subsearch paper --out DIR --seed {seed} --particles {particles} "
        f"--episodes {episodes} --policy-episodes {policy_episodes} --hours {hours:g}",
        "```",
        "",
        "Positions are quoted in the paper's frame (km); the presets' local frame is the "
        "paper's shifted by (3.2, 4.2) km (`subsearch_env/scenarios/paper-neutral.toml`).",
        "",
        *drift_section(drift),
        *fig9_section(fig9),
        *table1_section(table1, out, seed, figures),
        *table2_section(),
        *policies_section(policies),
        *differences_section(drift, table1),
        f"{TIMING_PREFIX} {time.perf_counter() - start:.0f} s on this machine.",
        "",
    ]
    path = out / "report.md"
    with atomic_output(path) as tmp:
        Path(tmp).write_text("\n".join(lines), encoding="utf-8")
    return path


# ---------------------------------------------------------------------------------------
# CLI
# ---------------------------------------------------------------------------------------
DESCRIPTION = """
Re-run the experiments of the paper's §4 and write DIR/report.md with PNG figures, each
result beside the paper's printed number: the Monte Carlo drift clouds of Figs 4-7 under both
readings of its current perturbation, the two-sonar search of Fig 9 with the Boltzmann fit of
Fig 10, Table 1 (1-5 sonars) with CIs and the best team size net of cost, Table 2 (CER), the
§4.3 case with the other baselines, and the differences from the paper with their reasons.
Seeded: the same options write the same report (except its "Run time:" line).
"""

EPILOG = """
examples:
  subsearch paper --out docs/paper                 # the committed report (a few minutes)
  subsearch paper --out /tmp/quick --particles 200 --episodes 50
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options of ``subsearch paper``."""
    from train.args import integer as _int
    from train.args import positive_float as _positive_float
    from train.args import positive_int as _positive_int

    p.add_argument("--out", type=Path, required=True, metavar="DIR",
                   help="directory for report.md and its figures (created if missing)")
    p.add_argument("--seed", type=_int, default=0, metavar="S",
                   help="seed of every run (default: %(default)s)")
    p.add_argument("--particles", type=_positive_int, default=1000, metavar="N",
                   help="Monte Carlo particles per drift run (default: %(default)s, the "
                   "paper's)")
    p.add_argument("--episodes", type=_positive_int, default=1000, metavar="N",
                   help="seeded episodes per team size in Table 1 and Fig 9 (default: "
                   "%(default)s)")
    p.add_argument("--policy-episodes", type=_positive_int, metavar="N",
                   help="episodes per policy in the policy comparison (default: --episodes)")
    p.add_argument("--hours", type=_positive_float, default=8.0, metavar="H",
                   help="duration of the drift runs (default: %(default)s)")
    p.add_argument("--no-progress", dest="progress", action="store_false",
                   help="do not show the progress bar (stderr)")


def run(args: argparse.Namespace) -> int:
    """``subsearch paper``."""
    if args.out.exists() and not args.out.is_dir():
        raise ValueError(f"--out {str(args.out)!r} is not a directory")
    if args.hours < max(TIMES_H[:-1]):
        raise ValueError(f"--hours {args.hours:g}: must be at least {max(TIMES_H[:-1]):g} "
                         "(the Fig 6 panels are drawn at 1, 2 and 4 h)")
    path = write_report(args.out, particles=args.particles, episodes=args.episodes,
                        policy_episodes=args.policy_episodes, hours=args.hours,
                        seed=args.seed, progress=args.progress)
    print(f"wrote {path}")
    return 0


PAPER_COMMAND = Subcommand(
    name="paper",
    help="re-run the paper's §4 experiments; write DIR/report.md beside the printed numbers",
    description=dedent(DESCRIPTION),
    epilog=dedent(EPILOG),
    add_arguments=add_arguments,
    run=run,
)
