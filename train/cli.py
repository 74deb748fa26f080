"""The ``subsearch`` command line: one program, one subcommand per job.

Run ``subsearch --help`` for the list and ``subsearch COMMAND --help`` for each one.

Adding a subcommand. Every subcommand is a :class:`~train.args.Subcommand` record: a name,
the help texts, ``add_arguments(parser)`` that declares its options on its own
:class:`argparse.ArgumentParser`, and ``run(args) -> int`` that does the work and returns the
exit status. One module per command holds its record next to its code (``train/simulate.py``
``SIMULATE``, ``train/economics.py``, ``train/evaluate.py``, ``train/ppo.py`` ``TRAIN``,
``train/render.py``); shared argument types and checks are in :mod:`train.args`, which
imports no command, and no command imports this module (no import loop). :data:`SUBCOMMANDS`
lists the records in the order ``--help`` shows them; append a new one there. ``run`` (and
``add_arguments``) should import heavy modules (matplotlib, torch, the drift model) inside
the function so that ``--help`` stays fast.

Errors. A ``ValueError`` (the library's way of saying "bad input": it names the field, the
value and the allowed range) or an ``OSError`` (a file that cannot be read or written) raised
by ``run`` is printed as ``subsearch: error: <message>`` on stderr with exit status 2 and no
traceback; bad command-line syntax is reported by argparse, also with status 2. Anything else
is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
from collections.abc import Sequence

from train.args import Subcommand, parse_override
from train.calibration import CALIBRATION
from train.economics import ECONOMICS
from train.evaluate import EVALUATE
from train.paper import PAPER_COMMAND
from train.ppo import TRAIN
from train.render import RENDER
from train.simulate import SIMULATE, output_times

__all__ = ["SUBCOMMANDS", "Subcommand", "build_parser", "main", "output_times", "parse_override"]

PROG = "subsearch"


class _Formatter(argparse.RawDescriptionHelpFormatter):
    """Keep the line breaks of descriptions and epilogs (they hold examples)."""


# ---------------------------------------------------------------------------------------
# the program
# ---------------------------------------------------------------------------------------
SUBCOMMANDS: list[Subcommand] = [
    SIMULATE, ECONOMICS, TRAIN, EVALUATE, CALIBRATION, RENDER, PAPER_COMMAND,
]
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
