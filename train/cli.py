"""The ``subsearch`` command line: one program, one subcommand per job.

Run ``subsearch --help`` for the list and ``subsearch COMMAND --help`` for each one.

Adding a subcommand. Every subcommand is a :class:`Subcommand` record: a name, the help
texts, ``add_arguments(parser)`` that declares its options on its own
:class:`argparse.ArgumentParser`, and ``run(args) -> int`` that does the work and returns the
exit status. :data:`SUBCOMMANDS` lists them in the order ``--help`` shows them; a new job
(``train``, ``evaluate``, ``paper``) writes its record, usually next to its own code, and is
appended there. ``run`` should import heavy modules (matplotlib, torch, the drift model)
inside the function so that ``--help`` stays fast.

Errors. A ``ValueError`` (the library's way of saying "bad input": it names the field, the
value and the allowed range) or an ``OSError`` (a file that cannot be read or written) raised
by ``run`` is printed as ``subsearch: error: <message>`` on stderr with exit status 2 and no
traceback; bad command-line syntax is reported by argparse, also with status 2. Anything else
is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import re
import sys
import textwrap
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["SUBCOMMANDS", "Subcommand", "build_parser", "main"]

PROG = "subsearch"


@dataclass(frozen=True)
class Subcommand:
    """One ``subsearch`` subcommand (see the module docstring)."""

    name: str
    help: str
    """One line, shown in ``subsearch --help``."""
    description: str
    """Paragraph(s) at the top of ``subsearch NAME --help``."""
    epilog: str
    """Examples and notes at the bottom of ``subsearch NAME --help`` (kept as written)."""
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]


class _Formatter(argparse.RawDescriptionHelpFormatter):
    """Keep the line breaks of descriptions and epilogs (they hold examples)."""


def _dedent(text: str) -> str:
    return textwrap.dedent(text).strip("\n")


# ---------------------------------------------------------------------------------------
# argument types (argparse turns their ValueError/ArgumentTypeError into a usage error)
# ---------------------------------------------------------------------------------------
def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer (at least 1), got {value}")
    return value


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return value


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None


_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_BARE_WORD = re.compile(r"[A-Za-z_][A-Za-z0-9_.\-]*\Z")


def parse_override(text: str) -> tuple[str, Any]:
    """Parse one ``--set KEY=VALUE``; VALUE is a TOML value (``0.5``, ``[16, 16]``, ``true``,
    ``"ionian"``). A bare word that is not TOML (``ionian``) is taken as a string.

    Raises:
        argparse.ArgumentTypeError: naming what is malformed.
    """
    key, sep, raw = text.partition("=")
    key, raw = key.strip(), raw.strip()
    if not sep:
        raise argparse.ArgumentTypeError(f"malformed override {text!r}: expected KEY=VALUE")
    if not _KEY.match(key):
        raise argparse.ArgumentTypeError(
            f"malformed override {text!r}: {key!r} is not a scenario field name"
        )
    if not raw:
        raise argparse.ArgumentTypeError(f"malformed override {text!r}: the value is empty")
    try:
        value = tomllib.loads(f"value = {raw}")["value"]
    except tomllib.TOMLDecodeError as exc:
        if _BARE_WORD.match(raw) and raw not in ("true", "false", "inf", "nan"):
            return key, raw
        raise argparse.ArgumentTypeError(
            f"malformed override {text!r}: {raw!r} is not a TOML value ({exc})"
        ) from None
    return key, value


# ---------------------------------------------------------------------------------------
# simulate
# ---------------------------------------------------------------------------------------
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
        type=_positive_int,
        metavar="N",
        help="number of Monte Carlo particles (default: the scenario's n_particles, "
        "1,000 in the paper presets)",
    )
    p.add_argument(
        "--hours",
        type=_positive_float,
        metavar="H",
        help="simulated time after the loss of contact, in hours (default: the scenario's "
        "search horizon t0 + n t_i, 5.33 h in the paper presets)",
    )
    p.add_argument(
        "--seed",
        type=_int,
        default=0,
        metavar="S",
        help="random seed; the same seed gives the same run (default: %(default)s)",
    )
    p.add_argument(
        "--dt",
        type=_positive_float,
        metavar="SECONDS",
        help="integration time step (sets the scenario's drift_dt_s; default: the "
        "scenario's, 60 s in the presets)",
    )
    p.add_argument(
        "--every",
        type=_positive_float,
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
        type=_positive_int,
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


def _check_output_path(path: Path | None, option: str) -> None:
    if path is None:
        return
    if path.is_dir():
        raise ValueError(f"{option} {os.fspath(path)!r} is a directory; give a file name")
    parent = path.parent
    if not parent.is_dir():
        raise ValueError(
            f"{option} {os.fspath(path)!r}: directory {os.fspath(parent)!r} does not exist"
        )


def _check_plot_format(path: Path | None) -> None:
    if path is None:
        return
    from matplotlib.figure import Figure

    supported = Figure().canvas.get_supported_filetypes()
    fmt = path.suffix[1:].lower() or "png"
    if fmt not in supported:
        raise ValueError(
            f"--plot {os.fspath(path)!r}: unsupported image format {fmt!r}; "
            f"use one of {sorted(supported)}"
        )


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
    _check_output_path(args.plot, "--plot")
    _check_output_path(args.save, "--save")
    _check_plot_format(args.plot)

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
    description=_dedent(
        """
        Run the Monte Carlo drift model: N particles start at the scenario's last known
        position, each with its own current perturbation (paper: speed uniform in
        [0.05, 0.30] m/s, uniform heading), and move under gravity, buoyancy, drag and added
        mass until they settle at their neutral depth or rest on the seabed. Prints a summary;
        optionally writes the figure (--plot) and the trajectories (--save), each atomically.
        """
    ),
    epilog=_dedent(_SIMULATE_EPILOG),
    add_arguments=_add_simulate_arguments,
    run=_run_simulate,
)


# ---------------------------------------------------------------------------------------
# economics
# ---------------------------------------------------------------------------------------
def _add_economics_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--catalog",
        type=Path,
        metavar="FILE",
        help="equipment catalog TOML ([equipment.<key>] tables); default: the "
        "packaged catalog, the paper's Table 2",
    )


def _run_economics(args: argparse.Namespace) -> int:
    from subsearch_env.economics import economics_table
    from subsearch_env.sensors import load_catalog

    if args.catalog is not None and not args.catalog.is_file():
        raise ValueError(f"--catalog {os.fspath(args.catalog)!r}: no such file")
    print(economics_table(load_catalog(args.catalog)))
    return 0


ECONOMICS = Subcommand(
    name="economics",
    help="equipment cost-benefit table (entropy weight method, paper eq 7-13, Table 2)",
    description=_dedent(
        """
        Rank the search and rescue equipment by cost-effectiveness ratio, CER = E / C, with
        the entropy weight method of the paper's §3.2 (eq 7-13), within each function group
        (detection, rescue). The paper's printed CER column is shown beside the computed one:
        it does not follow from the paper's own formulas and is used nowhere.
        """
    ),
    epilog=_dedent(
        """
        catalog format (TOML), one table per item:
          [equipment.sk150]
          name = "Tritech SEK SK150 Side Scan Sonar"
          function = "detection"   # or "rescue"
          ...                      # costs C1, C2, range D, stability S, feasibility F
        (see subsearch_env/data/equipment.toml for every field)

        examples:
          subsearch economics
          subsearch economics --catalog my_fleet.toml
        """
    ),
    add_arguments=_add_economics_arguments,
    run=_run_economics,
)


# ---------------------------------------------------------------------------------------
# evaluate (the harness lives in train/evaluate.py)
# ---------------------------------------------------------------------------------------
def _add_evaluate_arguments(p: argparse.ArgumentParser) -> None:
    from train.evaluate import add_arguments

    add_arguments(p)


def _run_evaluate(args: argparse.Namespace) -> int:
    from train.evaluate import run

    return run(args)


def _evaluate_epilog() -> str:
    from train.evaluate import EPILOG

    return _dedent(EPILOG)


EVALUATE = Subcommand(
    name="evaluate",
    help="compare the baselines (greedy, IAMSAR patterns, random) on the same seeded episodes",
    description=_dedent(
        """
        Play every policy on the same N seeded episodes (seed s: the same target for all) and
        report per policy the success rate (target found within the horizon), the mean and
        median time to detection, the restricted mean time (censored at the horizon), the
        mean equipment cost, the cost per success and the mean return, with 95% bootstrap CIs
        and the paired difference in success against the paper's greedy baseline. --sonars K
        plays the PettingZoo multi-sonar environment.
        """
    ),
    epilog=_evaluate_epilog(),
    add_arguments=_add_evaluate_arguments,
    run=_run_evaluate,
)


# ---------------------------------------------------------------------------------------
# train: one subcommand, one --backend per training engine
# ---------------------------------------------------------------------------------------
TRAIN_BACKENDS = ("sb3", "rllib")


def _add_train_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--backend", choices=TRAIN_BACKENDS, default="sb3",
                   help="training engine: 'sb3' (Stable-Baselines3 on the native vector env) "
                   "or 'rllib' (Ray RLlib, one machine or a cluster) (default: %(default)s)")
    from train.rllib_ppo import add_arguments

    add_arguments(p)


def _run_train(args: argparse.Namespace) -> int:
    if args.backend == "rllib":
        from train.rllib_ppo import run

        return run(args)
    raise ValueError("--backend sb3: the SB3 trainer is not in this build; use --backend rllib")


def _train_epilog() -> str:
    from train.rllib_ppo import EPILOG

    return _dedent(EPILOG)


TRAIN = Subcommand(
    name="train",
    help="train a PPO search policy (Stable-Baselines3, or Ray RLlib on one machine or a cluster)",
    description=_dedent(
        """
        Train PPO on the search environment (--sonars K >= 2: the multi-sonar env, one
        policy shared by all sonars) with the project's search network (agents.networks:
        agent-centred belief crop through a small CNN, coarse global view, position and
        time). --backend rllib runs Ray RLlib with --env-runners processes of
        --envs-per-runner environments each, writes checkpoints and resumes; --address auto
        runs the same command on a Ray cluster.
        """
    ),
    epilog=_train_epilog(),
    add_arguments=_add_train_arguments,
    run=_run_train,
)


# ---------------------------------------------------------------------------------------
# the program
# ---------------------------------------------------------------------------------------
SUBCOMMANDS: list[Subcommand] = [SIMULATE, ECONOMICS, TRAIN, EVALUATE]
"""Subcommands in ``--help`` order; later jobs (train, evaluate, paper) are appended here."""


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("subsearch-env")
    except PackageNotFoundError:  # pragma: no cover
        return "unknown"


def build_parser(subcommands: Sequence[Subcommand] | None = None) -> argparse.ArgumentParser:
    """The ``subsearch`` parser with one subparser per :class:`Subcommand`."""
    commands = SUBCOMMANDS if subcommands is None else subcommands
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Search for a lost submersible: Monte Carlo drift, Bayesian search grid, "
        "sonar search environments and equipment economics.",
        epilog="Run 'subsearch COMMAND --help' for the options and examples of a command.",
        formatter_class=_Formatter,
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for cmd in commands:
        p = sub.add_parser(
            cmd.name,
            help=cmd.help,
            description=cmd.description,
            epilog=cmd.epilog,
            formatter_class=_Formatter,
        )
        cmd.add_arguments(p)
        p.set_defaults(_run=cmd.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``subsearch`` console script; returns the exit status."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, usage errors: argparse already printed
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    try:
        return int(args._run(args))
    except BrokenPipeError:  # stdout closed early (| head): not an error of ours
        with contextlib.suppress(OSError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except (ValueError, OSError) as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # python -m train.cli
    sys.exit(main())
