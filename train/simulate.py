"""``subsearch simulate``: the Monte Carlo drift of the lost submersible (paper §4.2)."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

from train.args import (
    Subcommand,
    check_output_path,
    check_plot_format,
    dedent,
    integer,
    parse_override,
    positive_float,
    positive_int,
)

__all__ = ["SIMULATE", "drift_summary", "format_summary", "output_times"]


DEFAULT_OUTPUT_INTERVAL_S = 300.0
"""Positions are recorded every 5 minutes (plus at the end), a trade-off between smooth
tracks in the figure and the size of ``--save`` files: 8 h x 1,000 particles is 97 frames."""


def output_times(duration_s: float, interval_s: float = DEFAULT_OUTPUT_INTERVAL_S):
    """Output times 0, interval, 2 interval, ... and ``duration_s`` itself (always last)."""
    import numpy as np

    n = int(math.floor(duration_s / interval_s + 1e-9))
    times = np.arange(n + 1, dtype=np.float64) * interval_s
    if duration_s - times[-1] > 1e-6 * interval_s:
        times = np.append(times, duration_s)
    else:
        times[-1] = duration_s
    return times


def _add_simulate_arguments(p: argparse.ArgumentParser) -> None:
    from subsearch_env.scenario import list_scenarios

    p.add_argument(
        "--scenario",
        default="paper-neutral",
        metavar="NAME|FILE.toml",
        help=f"preset name ({', '.join(list_scenarios())}) or a scenario TOML file "
        "(default: %(default)s)",
    )
    p.add_argument(
        "--particles",
        type=positive_int,
        metavar="N",
        help="number of Monte Carlo particles (default: the scenario's n_particles, "
        "1,000 in the paper presets)",
    )
    p.add_argument(
        "--hours",
        type=positive_float,
        metavar="H",
        help="simulated time after the loss of contact, in hours (default: the scenario's "
        "search horizon t0 + n t_i, 5.33 h in the paper presets)",
    )
    p.add_argument(
        "--seed",
        type=integer,
        default=0,
        metavar="S",
        help="random seed; the same seed gives the same run (default: %(default)s)",
    )
    p.add_argument(
        "--dt",
        type=positive_float,
        metavar="SECONDS",
        help="integration time step (sets the scenario's drift_dt_s; default: the "
        "scenario's, 60 s in the presets)",
    )
    p.add_argument(
        "--every",
        type=positive_float,
        default=DEFAULT_OUTPUT_INTERVAL_S,
        metavar="SECONDS",
        help="interval between recorded positions (default: %(default)g s = 5 min; "
        "the final time is always recorded)",
    )
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        type=parse_override,
        default=[],
        metavar="KEY=VALUE",
        help="override a scenario field; VALUE is TOML (e.g. 0.5, [16,16], true, "
        '"text"); repeatable',
    )
    p.add_argument(
        "--plot",
        type=Path,
        metavar="OUT.png",
        help="write the drift figure (paper Figs 4-7) here; the format follows the "
        "suffix (png, pdf, svg, ...)",
    )
    p.add_argument(
        "--max-tracks",
        type=positive_int,
        default=200,
        metavar="K",
        help="tracks drawn in the 3-D panel of --plot (default: %(default)s)",
    )
    p.add_argument(
        "--save",
        type=Path,
        metavar="OUT.npz",
        help="write the trajectories to an .npz file (arrays times_s, positions, "
        "velocities, resting; scenario as JSON text; seed)",
    )
    p.add_argument(
        "--no-progress",
        dest="progress",
        action="store_false",
        help="do not show the progress bar (shown on stderr by default)",
    )


_SIMULATE_EPILOG = """
Output: positions are recorded every --every seconds (default 5 min) from t = 0 to the end;
the summary reports the mean final position, the horizontal spread (RMS distance of the final
positions from their mean, and per-axis standard deviations), the largest horizontal offset
from the last known position over the whole run, the fraction resting on the seabed and the
densest cell of the search grid (cell_size_m) at the end, with its distance from the start.
Units: km in the summary and the figure; SI metres and seconds in the .npz file (local frame
x east, y north, z up, z = 0 at the sea surface).

examples:
  subsearch simulate --scenario paper-drift --particles 1000 --hours 8 --plot drift.png
  subsearch simulate --scenario paper-sinking --hours 2 --save sinking.npz
  subsearch simulate --scenario my_case.toml --set diffusivity_m2s=0.5 --set grid_shape=[16,16]
  subsearch simulate --scenario paper-neutral --set 'mean_current_ms=[0.1, 0.0]' --seed 3
"""


def drift_summary(trajectories: Any, scenario: Any) -> dict[str, Any]:
    """Numbers of the ``simulate`` summary (metres, seconds), also handy in notebooks."""
    import numpy as np

    from subsearch_env.plots import final_cell_counts

    times = np.asarray(trajectories.times_s, dtype=np.float64)
    pos = np.asarray(trajectories.positions, dtype=np.float64)
    resting = np.asarray(trajectories.resting, dtype=bool)
    start = np.asarray(scenario.initial_position_m, dtype=np.float64)
    final = pos[-1]
    n = final.shape[0]
    mean_final = final.mean(axis=0)
    dxy = final[:, :2] - mean_final[:2]
    offsets_final = np.hypot(final[:, 0] - start[0], final[:, 1] - start[1])
    offsets_all = np.hypot(pos[..., 0] - start[0], pos[..., 1] - start[1])
    counts, xe, ye = final_cell_counts(final[:, :2], scenario)
    inside = int(counts.sum())
    out: dict[str, Any] = {
        "particles": n,
        "duration_s": float(times[-1] - times[0]),
        "n_times": int(times.shape[0]),
        "mean_final_position_m": mean_final,
        "mean_offset_m": float(np.hypot(*(mean_final[:2] - start[:2]))),
        "rms_spread_m": float(np.sqrt(np.mean(np.sum(dxy**2, axis=1)))),
        "std_xy_m": final[:, :2].std(axis=0),
        "median_offset_m": float(np.median(offsets_final)),
        "max_offset_m": float(offsets_all.max()),
        "max_final_offset_m": float(offsets_final.max()),
        "depth_range_m": (float(-final[:, 2].max()), float(-final[:, 2].min())),
        "resting_fraction": float(resting[-1].mean()) if resting.size else 0.0,
        "inside_fraction": inside / n,
        "densest_cell": None,
    }
    if inside:
        ix, iy = np.unravel_index(int(np.argmax(counts)), counts.shape)
        cx, cy = 0.5 * (xe[ix] + xe[ix + 1]), 0.5 * (ye[iy] + ye[iy + 1])
        out["densest_cell"] = {
            "index": (int(ix), int(iy)),
            "centre_m": (float(cx), float(cy)),
            "probability": float(counts[ix, iy]) / n,
            "distance_m": float(np.hypot(cx - start[0], cy - start[1])),
        }
    return out


def format_summary(summary: dict[str, Any], scenario: Any, seed: int, dt_s: float) -> str:
    """The text block ``simulate`` prints."""
    km = 1e-3
    mx, my, mz = (float(v) * km for v in summary["mean_final_position_m"])
    x0, y0, z0 = (float(v) * km for v in scenario.initial_position_m)
    sx, sy = (float(v) * km for v in summary["std_xy_m"])
    d_lo, d_hi = summary["depth_range_m"]
    hours = summary["duration_s"] / 3600.0
    interval = summary["duration_s"] / max(summary["n_times"] - 1, 1)
    lines = [
        f"Monte Carlo drift, scenario '{scenario.name}'"
        + (f": {scenario.description}" if scenario.description else ""),
        f"  particles              {summary['particles']:,} (seed {seed})",
        f"  duration               {hours:.4g} h ({summary['n_times']} recorded times, about every "
        f"{interval / 60:.3g} min; integration step {dt_s:g} s)",
        f"  last known position    ({x0:.3f}, {y0:.3f}, {z0:.3f}) km",
        f"  mean final position    ({mx:.3f}, {my:.3f}, {mz:.3f}) km, "
        f"{summary['mean_offset_m'] * km:.3f} km from the start horizontally",
        f"  horizontal spread      RMS {summary['rms_spread_m'] * km:.3f} km about the mean "
        f"(std x {sx:.3f} km, std y {sy:.3f} km)",
        f"  horizontal offset      max {summary['max_offset_m'] * km:.3f} km over the run, "
        f"median {summary['median_offset_m'] * km:.3f} km at the end",
        f"  final depth            {d_lo:,.0f} to {d_hi:,.0f} m",
        f"  resting on the seabed  {summary['resting_fraction']:.1%} "
        f"(seabed at {scenario.seabed_depth_m:,.0f} m)",
    ]
    cell = summary["densest_cell"]
    g = scenario.cell_size_m
    if cell is None:
        lines.append(f"  densest final cell     none: every particle left the {g:g} m grid")
    else:
        cx, cy = (v * km for v in cell["centre_m"])
        lines.append(
            f"  densest final cell     {cell['index']} of the {g:g} m grid, centre "
            f"({cx:.2f}, {cy:.2f}) km, p = {cell['probability']:.3f}, "
            f"{cell['distance_m'] * km:.3f} km from the start"
        )
    if summary["inside_fraction"] < 1.0:
        lines.append(f"  inside the grid        {summary['inside_fraction']:.1%} of the particles")
    return "\n".join(lines)


def _save_npz(path: Path, trajectories: Any, scenario: Any, seed: int) -> None:
    import numpy as np

    from subsearch_env.plots import atomic_output

    with atomic_output(path) as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(
            fh,
            times_s=np.asarray(trajectories.times_s),
            positions=np.asarray(trajectories.positions),
            velocities=np.asarray(trajectories.velocities),
            resting=np.asarray(trajectories.resting),
            scenario=np.array(json.dumps(scenario.to_dict(), ensure_ascii=False)),
            seed=np.array(seed),
        )


def _run_simulate(args: argparse.Namespace) -> int:
    from subsearch_env.scenario import load_scenario

    overrides = dict(args.overrides)
    if args.dt is not None:
        overrides["drift_dt_s"] = args.dt
    scenario = load_scenario(args.scenario, **overrides)
    n_particles = args.particles if args.particles is not None else scenario.n_particles
    duration_s = args.hours * 3600.0 if args.hours is not None else scenario.horizon_s
    # fail before a long run, not after it
    check_output_path(args.plot, "--plot")
    check_output_path(args.save, "--save")
    check_plot_format(args.plot)

    from subsearch_env.drift import simulate

    trajectories = simulate(
        scenario,
        n_particles=n_particles,
        duration_s=duration_s,
        seed=args.seed,
        output_times_s=output_times(duration_s, args.every),
        progress=args.progress,
    )
    # a randomised scenario (e.g. benchmark) is simulated as one sampled episode: report that
    scenario = getattr(trajectories, "scenario", None) or scenario
    written = []
    if args.save is not None:
        _save_npz(args.save, trajectories, scenario, args.seed)
        written.append(args.save)
    if args.plot is not None:
        from subsearch_env.plots import plot_drift

        plot_drift(trajectories, scenario, path=args.plot, max_tracks=args.max_tracks)
        written.append(args.plot)
    # files first, text last: a closed stdout (| head) cannot cost the outputs
    print(
        format_summary(
            drift_summary(trajectories, scenario), scenario, args.seed, scenario.drift_dt_s
        )
    )
    for path in written:
        print(f"wrote {path}")
    return 0


SIMULATE = Subcommand(
    name="simulate",
    help="Monte Carlo drift of the lost submersible (paper §4.2, Figs 4-7)",
    description=dedent(
        """
        Run the Monte Carlo drift model: N particles start at the scenario's last known
        position, each with its own current perturbation (paper: speed uniform in
        [0.05, 0.30] m/s, uniform heading), and move under gravity, buoyancy, drag and added
        mass until they settle at their neutral depth or rest on the seabed. Prints a summary;
        optionally writes the figure (--plot) and the trajectories (--save), each atomically.
        """
    ),
    epilog=dedent(_SIMULATE_EPILOG),
    add_arguments=_add_simulate_arguments,
    run=_run_simulate,
)
